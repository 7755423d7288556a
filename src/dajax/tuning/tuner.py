"""Gain tuning: minimise any objective of the gains on log-gains (so that gains stay
positive), one compiled step reused across calls. ``tune`` checks its inputs, sets the
run up (``dajax.tuning.tune_loop``), hands the loop to it, and reports."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from ..core._progress import Progress
from ..core._validate import check_number
from ..model.gains import Gains, check_gain_set
from .certificates import Certificate
from .checkpoints import TuneCheckpoint
from .optimizers import as_optimizer
from .tune_loop import Loop, MarginGuard, Run, iterate, resumed, set_up
from .tune_steps import exp_gains


class TuneResult(NamedTuple):
    """What ``tune`` returns.

    Attributes:
        gains: the best gains found (finite and > 0).
        history: per step, 1-D NumPy arrays: "cost", each scalar term of the objective's aux
            dict (for [`objective`][dajax.objective], every cost term), "grad_norm" and
            "evaluations" (cumulative: value-and-grads with line searches; for
            Levenberg-Marquardt, values and Jacobians). Row 0 is the start.
        initial_cost: the start's cost (inf if not finite).
        final_cost: the returned gains' cost (inf if no finite cost was met).
        converged: whether the optimiser's stop rule was met.
        message: what happened, in words.
        skipped: steps whose cost, gradient or new gains were not finite (the run stops at
            the first).
        start_diverged: whether the start gains diverge, when the objective reports a
            "divergence" term; else None.
        diverged: whether the returned gains diverge, as ``start_diverged``.
        optimizer: the optimiser's name: "lm", "lbfgs", "adam" or "custom".
        certificate: the returned gains' stability [`Certificate`][dajax.Certificate], for an
            objective with ``certify(gains)`` and ``certify=True``; else None.
        shortened: steps that ``require_stable`` halved to keep its margin.
    """

    gains: Gains
    history: dict
    initial_cost: float
    final_cost: float
    converged: bool
    message: str
    skipped: int = 0
    start_diverged: bool | None = None
    diverged: bool | None = None
    optimizer: str = ""
    certificate: Certificate | None = None
    shortened: int = 0


def tune(
    objective: Callable,
    init_gains: Gains,
    optimizer=None,
    *,
    steps: int = 50,
    progress: bool | str = False,
    on_step: Callable | None = None,
    resume: TuneCheckpoint | None = None,
    certify: bool = True,
    require_stable: float | None = None,
) -> TuneResult:
    """Minimise ``objective(gains)`` over the 12 gains, from ``init_gains``.

    The search runs on log-gains. A step whose cost, gradient or new gains are not finite
    ends the run, which returns the best gains met. An objective with a ``fingerprint``
    string stores it in the checkpoints, and ``resume`` refuses another problem's.

    Args:
        objective: a differentiable JAX function of a [`Gains`][dajax.Gains] returning a
            scalar or ``(scalar, aux dict)``; the aux dict's scalars are recorded. Build the
            standard one with [`objective`][dajax.objective], the robust one with
            [`robust_objective`][dajax.robust_objective].
        init_gains: the start.
        optimizer: None (Levenberg-Marquardt when the objective has ``residuals`` and the
            start does not diverge, else L-BFGS; the message says which), an optimiser
            object ([`LevenbergMarquardt`][dajax.LevenbergMarquardt], [`LBFGS`][dajax.LBFGS],
            [`Adam`][dajax.Adam], [`Optax`][dajax.Optax]), or any
            ``optax.GradientTransformation``. Its options hold the stop rule. A name of
            [`OPTIMIZERS`][dajax.OPTIMIZERS] stands for that optimiser at its defaults.
        steps: the most steps to take, >= 1.
        progress: a progress bar on stderr: True, or its label.
        on_step: called with a [`TuneCheckpoint`][dajax.TuneCheckpoint] after every step.
        resume: a checkpoint of this problem to continue from, exactly where it stopped.
        certify: report the returned gains' certificate, for an objective with
            ``certify(gains)``.
        require_stable: a margin (least damping ratio, in [0, 1)) that every step keeps: a
            step that loses it is halved, up to ``dajax.tuning.tune_loop.HALVINGS``
            times, or the run stops. Needs an objective with ``certify``; the start must
            keep it.

    Returns:
        The [`TuneResult`][dajax.TuneResult].

    Raises:
        ValueError: an objective that is not callable, bad gains, ``steps`` < 1, an unknown
            optimiser, Levenberg-Marquardt for an objective without residuals, a bad
            ``resume``, or a ``require_stable`` that the objective or the start cannot meet.
    """
    if not callable(objective):
        raise ValueError(f"objective must be a callable objective(gains), got {objective!r}")
    check_gain_set(init_gains, "init_gains", "tune the sets of a batch one at a time")
    # (>= 1, as the command line's --steps: to score gains without tuning, call the objective)
    steps = check_number("steps", steps, low=1, strict=False, integer=True)
    guard = MarginGuard.of(objective, init_gains, require_stable)
    run = set_up(objective, init_gains, as_optimizer(optimizer), guard)
    loop = resumed(run, resume)
    label = progress if isinstance(progress, str) else "tune"
    with Progress(steps - loop.step, label, enabled=bool(progress)) as bar:
        iterate(run, loop, steps, guard, on_step, bar)
    return _result(run, loop, guard, certify)


def _result(run: Run, loop: Loop, guard: MarginGuard | None, certify: bool) -> TuneResult:
    """The result of a finished loop: the last parameters scored, the best returned."""
    # (the loop scores each step's parameters before the update; Levenberg-Marquardt's state
    # holds the last ones' value and aux already, unless no step was taken or the last
    # linearised its trial, whose value then came from the Jacobian's pass)
    state = loop.opt_state
    if run.tx is None and bool(state.known) and not bool(state.linear):
        final_value, final_lost = run.scored(state.value, state.extra)
    else:
        final_value, final_lost = run.evaluate(loop.params)
    if final_value <= loop.best_cost:  # (on a tie too: best_params is then params, scored)
        loop.best_cost, loop.best_params = final_value, loop.params
    best_lost = final_lost if loop.best_params is loop.params else run.evaluate(loop.best_params)[1]
    history = loop.history
    if "divergence" not in history:  # (the objective reports none: nothing to evaluate)
        start_lost = None
    elif history["divergence"]:
        start_lost = history["divergence"][0]
    else:
        start_lost = run.evaluate(run.start)[1]
    initial = history["cost"][0] if history["cost"] else final_value
    gains = Gains(**vars(exp_gains(loop.best_params)))  # validated: finite and > 0
    certifier = getattr(run.objective, "certify", None)
    return TuneResult(
        gains=gains,
        history={k: np.asarray(v) for k, v in history.items()},
        initial_cost=float(initial),
        final_cost=float(loop.best_cost),
        converged=loop.converged,
        message=_message(run, loop, guard, initial, start_lost, best_lost),
        skipped=loop.skipped,
        start_diverged=None if start_lost is None else start_lost > 0,
        diverged=None if best_lost is None else best_lost > 0,
        optimizer=run.solver.name,
        certificate=certifier(gains) if certify and callable(certifier) else None,
        shortened=loop.shortened,
    )


def _stop_reason(run: Run, loop: Loop, steps: int) -> str:
    """Why the run ended, in words."""
    solver = run.solver
    if loop.stop is not None:
        return loop.stop
    if loop.converged and loop.quiet < solver.patience:
        return (
            f"converged (the Gauss-Newton model predicts less than "
            f"model_rtol={solver.model_rtol:g} of the cost left to gain)"
        )
    if loop.converged:
        return f"converged (cost flat within rtol={solver.rtol:g} for {solver.patience} steps)"
    return f"stopped after {steps} steps"


def _message(run: Run, loop: Loop, guard, initial, start_lost, best_lost) -> str:
    """The result's message: the stop, the costs, and what the reader should know."""
    msg = f"{_stop_reason(run, loop, loop.steps)}; cost {initial:.4g} -> {loop.best_cost:.4g}"
    if run.chosen is not None:
        msg = f"{run.solver.name} (auto: {run.chosen}); {msg}"
    if not np.isfinite(loop.best_cost):
        msg += "; no gains met had a finite cost, so these are the start gains"
    if loop.shortened and guard is not None:
        msg += f"; {loop.shortened} steps halved to keep the stability margin {guard.margin:g}"
    if start_lost is not None and (start_lost > 0 or best_lost > 0):
        msg += "; the start gains diverge" if start_lost > 0 else "; the start gains do not diverge"
        msg += (
            f", the returned ones do too (they lose {best_lost:.0%} of the horizon)"
            if best_lost > 0
            else ", the returned ones do not"
        )
    return msg
