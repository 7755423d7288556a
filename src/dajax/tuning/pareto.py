"""The trade between tracking and force regulation, made visible: a Pareto front traced by
re-tuning along a sequence of weightings.

[`pareto_front`][dajax.pareto_front] multiplies the weights of the cost's force terms (by default
``force`` and ``moment``) by a *trade* factor ``t`` and re-tunes the gains at each ``t``: ``t = 1``
is the default weighting, ``t > 1`` buys force regulation with tracking, ``t < 1`` the
reverse. The walk starts at ``t = 1`` from the user's gains, then goes up and down the
sequence, each point warm-started from its neighbour's optimum (a small change of the
weights moves the optimum a little, so each re-tuning is short). Each optimum is scored by
its tracking RMS [m], force RMS [N] and effort RMS [N m]; the points no other point beats in
all three are the front.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from ..core._validate import check_number
from ..model.gains import DAMPING_CASES, Gains, paper_gains
from ..model.scenario import Scenario
from ..model.system import DualArm
from ..simulation.metrics import trajectory_metrics
from ..simulation.rollouts import rollout
from .costs import TERMS, CostWeights, check_weights
from .objectives import objective
from .sweeping import stack_gains
from .tuner import tune

#: The default trade factors: 9 points, 1/100 to 100, evenly spaced in log, 1 included.
DEFAULT_TRADES = tuple(float(t) for t in np.geomspace(1e-2, 1e2, 9))
#: The cost terms whose weights may be traded.
TRADED_TERMS = tuple(t for t in TERMS if t != "divergence")


class ParetoPoint(NamedTuple):
    """One weighting's optimum, on or off the front (a point of [`ParetoFront`][dajax.ParetoFront]).

    Attributes:
        trade: the factor on the traded weights [-].
        weights: the [`CostWeights`][dajax.CostWeights] it was tuned at.
        gains: the tuned gains (one gain set).
        cost: the objective's value at its own weights [-].
        tracking_rms: the RMS object-centre tracking error [m].
        force_rms: the RMS contact-force error [N].
        effort_rms: the RMS norm of both arms' six feedback torques [N m].
        diverged: whether its rollout diverged.
        tune_message: the tuner's message, or "known (not re-tuned)".
        evaluations: the tuner's objective evaluations; 0 for a point passed in as known.
    """

    trade: float
    weights: CostWeights
    gains: Gains
    cost: float
    tracking_rms: float
    force_rms: float
    effort_rms: float
    diverged: bool
    tune_message: str
    evaluations: int


class ParetoFront(NamedTuple):
    """The points of ``pareto_front``, sorted by trade, and which of them are the front.

    Attributes:
        points: the n [`ParetoPoint`][dajax.ParetoPoint], a list sorted by trade.
        on_front: which points are on the front, shape (n,) bool: not diverged, and no other
            such point has tracking, force and effort RMS all at most its own with one of them
            lower (effort counts: a higher force weight can buy both tracking and force with
            feedback effort).
        default: the index of ``trade = 1``, the default weighting's optimum.
    """

    points: list
    on_front: np.ndarray
    default: int

    @property
    def gains(self) -> Gains:
        """The points' gains as one batch of n gain sets (leaves of shape (n, 3))."""
        return stack_gains([p.gains for p in self.points])

    def column(self, name: str) -> np.ndarray:
        """One field of every point, as an array.

        Args:
            name: a field of [`ParetoPoint`][dajax.ParetoPoint], e.g. ``"tracking_rms"``.

        Returns:
            The field's values, shape (n,), in the points' order.
        """
        return np.array([getattr(p, name) for p in self.points])


def effort_rms(tr) -> float:
    """The RMS over the rows of the norm of both arms' six feedback torques.

    Args:
        tr: a rollout (a [`Trajectory`][dajax.Trajectory]).

    Returns:
        The RMS [N m].
    """
    tau = np.concatenate([np.asarray(tr.tau_fb_a), np.asarray(tr.tau_fb_b)], axis=-1)
    return float(np.sqrt(np.mean(np.sum(tau**2, axis=-1))))


def scores(system, gains, scenario, scheme, *, model=None, key=None) -> dict:
    """The scores of one rollout: its tracking, force and effort RMS, and divergence.

    Args:
        system: the plant.
        gains: one gain set.
        scenario: the move and the simulation settings.
        scheme: a name of [`SCHEMES`][dajax.SCHEMES], or a follower law.
        model: the system the controllers believe in; default the plant.
        key: a JAX PRNG key for the measurement noise, as in [`rollout`][dajax.rollout].

    Returns:
        A dict: ``tracking_rms`` [m], ``force_rms`` [N], ``effort_rms`` [N m] and
        ``diverged`` (bool).
    """
    tr = rollout(system, gains, scenario, scheme, model=model, key=key)
    m = trajectory_metrics(tr, scenario.w_d)
    return {
        "tracking_rms": m["tracking_rms"],
        "force_rms": m["force_rms"],
        "effort_rms": effort_rms(tr),
        "diverged": m["diverged"],
    }


def preset_scores(system, scenario, scheme, *, key=None) -> dict:
    """The ``scores`` of each of the paper's presets: what a front is drawn against.

    Args:
        system: the plant; the presets are for its contact stiffness.
        scenario: the move and the simulation settings.
        scheme: a name of [`SCHEMES`][dajax.SCHEMES].
        key: a JAX PRNG key for the measurement noise, as in [`rollout`][dajax.rollout].

    Returns:
        A dict from each preset's name ([`DAMPING_CASES`][dajax.DAMPING_CASES]) to its scores.
    """
    return {
        case: scores(system, paper_gains(case, scheme, system.K_pp), scenario, scheme, key=key)
        for case in DAMPING_CASES
    }


def traded_weights(base: CostWeights, trade: float, terms: Sequence[str]) -> CostWeights:
    """Weights with some of them multiplied by a trade factor.

    Args:
        base: the weights to start from.
        trade: the factor [-].
        terms: the names of the weights to multiply (of [`TERMS`][dajax.TERMS]).

    Returns:
        ``base`` with the weight of each of ``terms`` multiplied by ``trade``.
    """
    return dataclasses.replace(base, **{k: getattr(base, k) * trade for k in terms})


def non_dominated(objectives: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The valid points that no other valid point beats (<= in every column, < in one).

    Args:
        objectives: the points, shape (n, k), each column to be minimised.
        valid: which points take part, shape (n,) bool.

    Returns:
        Which points are not beaten, shape (n,) bool (False for the invalid ones).
    """
    objectives, out = np.asarray(objectives, float), np.zeros(len(valid), bool)
    for i in np.flatnonzero(valid):
        at_most = np.all(objectives <= objectives[i], axis=1)
        better = valid & at_most & np.any(objectives < objectives[i], axis=1)
        out[i] = not better.any()
    return out


def trade_factors(trades) -> tuple[float, ...]:
    """The factors [`pareto_front`][dajax.pareto_front] tunes at.

    Args:
        trades: a non-empty sequence of factors, each a finite number > 0.

    Returns:
        ``trades`` with 1 added, sorted, without repeats.

    Raises:
        ValueError: if ``trades`` is empty, not one-dimensional, or holds a factor that is
            not a finite number > 0.
    """
    values = np.asarray(trades, dtype=float)
    if values.ndim != 1 or values.size == 0:
        raise ValueError(f"trades must be a non-empty sequence of numbers, got {trades!r}")
    for t in values:
        check_number("a trade factor", t, low=0, strict=True)
    values = np.unique(np.append(values, 1.0))  # (sorted; the default weighting always in)
    return tuple(float(t) for t in values)


def _walk(trades: tuple[float, ...]) -> list[tuple[int, int | None]]:
    """(index to tune, index to start from; None: the user's gains), from ``t = 1`` up the
    sequence, then from ``t = 1`` down."""
    one = trades.index(1.0)
    up = [(i, i - 1) for i in range(one + 1, len(trades))]
    down = [(i, i + 1) for i in range(one - 1, -1, -1)]
    return [(one, None), *up, *down]


def pareto_front(
    system: DualArm,
    scenario: Scenario,
    scheme,
    init_gains: Gains,
    *,
    trades: Sequence[float] = DEFAULT_TRADES,
    terms: Sequence[str] = ("force", "moment"),
    weights: CostWeights | None = None,
    model: DualArm | None = None,
    key=None,
    known: dict | None = None,
    on_point: Callable | None = None,
    **tune_options,
) -> ParetoFront:
    """Trace the Pareto front: re-tune the gains at each trade factor and score each optimum.

    The walk starts at ``t = 1`` from ``init_gains``, then goes up and down the factors, each
    point warm-started from its neighbour's optimum.

    Args:
        system: the plant (a [`DualArm`][dajax.DualArm]).
        scenario: the move and the simulation settings (a [`Scenario`][dajax.Scenario]).
        scheme: a name of [`SCHEMES`][dajax.SCHEMES], or a follower law.
        init_gains: one gain set, where the tuning at ``t = 1`` starts.
        trades: the factors (each > 0; 1 is added if absent) that multiply the weights of
            ``terms``.
        terms: the names of the traded weights, of [`TRADED_TERMS`][dajax.TRADED_TERMS].
        weights: the weights traded from; default ``CostWeights()``.
        model: the system the controllers believe in; default the plant.
        key: a JAX PRNG key for the measurement noise, as in [`objective`][dajax.objective].
        known: ``{trade: gains}`` already tuned (a resumed run): those points are scored,
            not re-tuned.
        on_point: a function that receives each [`ParetoPoint`][dajax.ParetoPoint] as it is done.
        **tune_options: keyword arguments of [`tune`][dajax.tune] (default ``steps=30``).

    Returns:
        The [`ParetoFront`][dajax.ParetoFront].

    Raises:
        ValueError: for bad ``trades``, ``terms`` or ``weights``, and for the arguments
            [`objective`][dajax.objective] and [`tune`][dajax.tune] refuse.
    """
    trades = trade_factors(trades)
    if isinstance(terms, str) or not terms or any(k not in TRADED_TERMS for k in terms):
        raise ValueError(
            f"terms must be a list of cost terms to trade, from {', '.join(TRADED_TERMS)}; "
            f"got {terms!r}"
        )
    base = check_weights(weights)
    known = {float(t): g for t, g in (known or {}).items()}
    tune_options = {"steps": 30, **tune_options}
    points: list[ParetoPoint | None] = [None] * len(trades)
    for index, start in _walk(trades):
        trade = trades[index]
        w = traded_weights(base, trade, terms)
        problem = objective(system, scenario, scheme, weights=w, model=model, key=key)
        if trade in known:
            gains, message, evaluations = known[trade], "known (not re-tuned)", 0
        else:
            begin = init_gains if start is None else points[start].gains
            result = tune(problem, begin, **tune_options)
            gains, message = result.gains, result.message
            evaluations = int(result.history["evaluations"][-1])
        # (every point scored by the one program, so that a resumed front's known points
        # equal the uninterrupted front's bit for bit: tune's final cost comes from another
        # program, which may differ in the last bit)
        value = float(problem(gains)[0])
        score = scores(system, gains, scenario, scheme, model=model, key=problem.key)
        points[index] = ParetoPoint(
            trade, w, gains, value, **score, tune_message=message, evaluations=evaluations
        )
        if on_point is not None:
            on_point(points[index])
    measured = np.array([(p.tracking_rms, p.force_rms, p.effort_rms) for p in points])
    valid = ~np.array([p.diverged for p in points]) & np.all(np.isfinite(measured), axis=1)
    return ParetoFront(points, non_dominated(measured, valid), trades.index(1.0))
