"""Gains that survive model mismatch: sampled plants, risk measures over them, and their report.

The controllers always use one ``model`` (what the engineer believes); the plant is drawn
around it. [`sample_systems`][dajax.sample_systems] perturbs the masses and inertias of the links
and of the payload and the contact stiffness multiplicatively, and leaves the geometry (lengths,
bases) and gravity alone: those are measured well on a real cell, masses and stiffness are not.
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core._pytree import pytree_dataclass
from ..core.jobs import everywhere, spread
from ..core.storage import fingerprint
from ..model.gains import Gains, check_gain_set
from ..model.scenario import Scenario
from ..model.system import DualArm
from ..simulation.rollouts import check_grad_checkpoint, noise_key
from .certificates import Certificate, certify
from .costs import CostWeights
from .objectives import Evaluation, Objective, check_problem
from .tuner import tune

#: The parameter groups [`sample_systems`][dajax.sample_systems] perturbs, each with its own
#: relative spread.
SPREAD_GROUPS = ("links", "payload", "K_pp")
#: Risk measures of the cost over plants: the mean, the CVaR (mean of the worst ``1 - alpha``
#: fraction) and the worst case.
RISKS = ("mean", "cvar", "worst")


def _group(path) -> str | None:
    """Which spread group a DualArm leaf belongs to, or None if it is never perturbed."""
    names = [k.name for k in path if isinstance(k, jax.tree_util.GetAttrKey)]
    if names[-1] in ("masses", "inertias") and names[0] in ("leader", "follower"):
        return "links"
    if names[0] == "payload" and names[-1] in ("mass", "inertia"):
        return "payload"
    if names == ["K_pp"]:
        return "K_pp"
    return None


def _spreads(spread) -> dict[str, float]:
    if isinstance(spread, dict):
        unknown = set(spread) - set(SPREAD_GROUPS)
        if unknown:
            raise ValueError(f"unknown spread group(s) {sorted(unknown)}; valid: {SPREAD_GROUPS}")
        spreads = {g: float(spread.get(g, 0.0)) for g in SPREAD_GROUPS}
    else:
        spreads = dict.fromkeys(SPREAD_GROUPS, float(spread))
    for g, s in spreads.items():
        if not (0.0 <= s < 1.0):
            raise ValueError(f"spread for {g!r} must be in [0, 1), got {s}")
    return spreads


def sample_systems(nominal: DualArm, key: jax.Array, n: int, spread=0.2) -> DualArm:
    """Sample plants around a nominal one, with masses, inertias and stiffness perturbed.

    Every perturbed entry is multiplied by its own independent factor ``U[1 - s, 1 + s]``,
    ``s`` the relative spread of its group ([`SPREAD_GROUPS`][dajax.SPREAD_GROUPS]): ``"links"``
    (both arms' link masses and inertias), ``"payload"`` (the object's mass and inertia) and
    ``"K_pp"`` (the contact stiffness, each axis). Lengths, bases and gravity are not perturbed.

    Args:
        nominal: the plant to sample around (a [`DualArm`][dajax.DualArm]).
        key: a JAX PRNG key; the same key gives the same plants.
        n: the number of plants, >= 1.
        spread: the relative spread in [0, 1) [-], one number for all groups or a dict by
            group (a missing group: 0).

    Returns:
        A batched [`DualArm`][dajax.DualArm]: each leaf with a leading axis of size n.

    Raises:
        ValueError: if ``n`` is not a positive int, ``nominal`` not a DualArm, or ``spread``
            names an unknown group or holds a value outside [0, 1).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive int, got {n!r}")
    if not isinstance(nominal, DualArm):
        raise ValueError(f"nominal must be a DualArm, got {type(nominal).__name__}")
    spreads = _spreads(spread)
    leaves, treedef = jax.tree_util.tree_flatten_with_path(nominal)
    keys = jax.random.split(key, len(leaves))
    out = []
    for (path, leaf), k in zip(leaves, keys):
        leaf = jnp.asarray(leaf)
        s = spreads.get(_group(path), 0.0)
        factor = jax.random.uniform(k, (n, *leaf.shape), leaf.dtype, 1.0 - s, 1.0 + s)
        out.append(leaf[None] * factor if s > 0 else jnp.broadcast_to(leaf, (n, *leaf.shape)))
    return jax.tree_util.tree_unflatten(treedef, out)


def check_risk(measure: str = "mean", alpha: float = 0.9) -> tuple[str, float]:
    """A risk measure and its level, checked.

    Args:
        measure: one of [`RISKS`][dajax.RISKS].
        alpha: the CVaR's level, in [0, 1) [-].

    Returns:
        ``(measure, alpha)``, alpha as a float.

    Raises:
        ValueError: if ``measure`` is not one of [`RISKS`][dajax.RISKS] or ``alpha`` not a number in
            [0, 1).
    """
    if measure not in RISKS:
        raise ValueError(f"unknown risk measure {measure!r}; valid: {', '.join(RISKS)}")
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not (0.0 <= alpha < 1.0):
        raise ValueError(f"alpha must be a number in [0, 1), got {alpha!r}")
    return measure, float(alpha)


def risk_measure(costs: jax.Array, measure: str = "mean", alpha: float = 0.9) -> jax.Array:
    """Reduce per-plant costs to one number: their mean, CVaR or worst case.

    Args:
        costs: the cost on each plant, shape (n,) [-].
        measure: "mean", "cvar" (the mean of the ``ceil((1 - alpha) n)`` largest costs) or
            "worst" (the largest).
        alpha: the CVaR's level, in [0, 1) [-].

    Returns:
        The risk, a scalar [-].

    Raises:
        ValueError: if ``measure`` is not one of [`RISKS`][dajax.RISKS] or ``alpha`` not a number in
            [0, 1).
    """
    measure, alpha = check_risk(measure, alpha)
    if measure == "mean":
        return jnp.mean(costs)
    if measure == "worst":
        return jnp.max(costs)
    k = max(1, int(np.ceil((1.0 - alpha) * costs.shape[0])))
    return jnp.mean(jax.lax.top_k(costs, k)[0])


def batch_count(plants: DualArm, keys=None) -> int:
    """The number of plants in a batched DualArm, checked against their noise keys.

    Args:
        plants: a batched [`DualArm`][dajax.DualArm] (each leaf with a leading axis of size n).
        keys: None, or one JAX PRNG key per plant, shape (n,).

    Returns:
        n.

    Raises:
        ValueError: if ``plants`` is not a batched DualArm with one leading size, or
            ``keys`` does not hold one key per plant.
    """
    if not isinstance(plants, DualArm):
        raise ValueError(f"plants must be a batched DualArm, got {type(plants).__name__}")
    sizes = {np.shape(x)[0] if np.ndim(x) else None for x in jax.tree_util.tree_leaves(plants)}
    if len(sizes) != 1 or None in sizes:
        raise ValueError(
            "plants must be a batched DualArm (every leaf with one leading axis n, e.g. from "
            f"sample_systems), got leading sizes {sorted(map(str, sizes))}"
        )
    n = sizes.pop()
    if keys is not None and np.shape(keys)[:1] != (n,):
        raise ValueError(f"keys must hold one key per plant ({n}), got shape {np.shape(keys)}")
    return n


def _statics(o: Objective) -> tuple:
    return o.scheme, o.grad_checkpoint, o.cost


@pytree_dataclass(static=("risk", "alpha"))
class RobustObjective:
    """A risk measure of the cost over plants: ``objective(gains) -> (risk, terms)``.

    Build it with [`robust_objective`][dajax.robust_objective]. The terms are their means over the
    plants.

    Attributes:
        per_plant: one [`Objective`][dajax.Objective] per plant: its system (and its noise keys,
            when there are some) batched over the n plants.
        risk: the risk measure, one of [`RISKS`][dajax.RISKS].
        alpha: the CVaR's level, in [0, 1) [-].
    """

    per_plant: Objective
    risk: str = "mean"
    alpha: float = 0.9

    def _per_plant(self, method: str, gains: Gains):
        """``method`` of the per-plant objective, vmapped over the plants (and keys), which a
        multi-process job splits over its devices (``spread``); the
        scenario, model and weights are shared. With several devices the gains go in as one
        copy per plant, split alike, so that a reverse pass sums their cotangent over the
        plants once, after its loop, and not with a collective at every step of it; with
        one device, as they are (the bits of a one-process run are kept)."""
        o = self.per_plant
        o = dataclasses.replace(o, system=spread(o.system), key=spread(o.key))
        axes = Objective(0, None, None, None, None if o.key is None else 0, *_statics(o))
        gain_axis = None
        if self.splits_over_devices:
            n = batch_count(o.system)
            gains = spread(jax.tree.map(lambda g: jnp.broadcast_to(g, (n, *jnp.shape(g))), gains))
            gain_axis = 0
        return jax.vmap(lambda obj, g: getattr(obj, method)(g), in_axes=(axes, gain_axis))(o, gains)

    @property
    def splits_over_devices(self) -> bool:
        """Whether it splits its plants over several devices (then [`tune`][dajax.tune] starts
        from gains placed on every device, where its step returns them)."""
        return jax.device_count() > 1

    def evaluate(self, gains: Gains) -> Evaluation:
        """The per-plant results at ``gains``.

        Args:
            gains: one gain set.

        Returns:
            An [`Evaluation`][dajax.Evaluation] whose fields have a leading axis of size n.
        """
        # (gathered: in a job every process holds every plant's, and reduces them alike)
        return everywhere(self._per_plant("evaluate", gains))

    def certify(self, gains: Gains) -> Certificate:
        """The stability certificate of ``gains`` on the plant where it is least stable.

        [`certify`][dajax.certify] runs on each plant in turn (one compiled program serves them
        all).

        Args:
            gains: one gain set.

        Returns:
            The [`Certificate`][dajax.Certificate] with the smallest margin (a NaN margin counts as
            the smallest).
        """
        o = self.per_plant
        plants = (jax.tree.map(lambda x, i=i: x[i], o.system) for i in range(batch_count(o.system)))
        certificates = [certify(p, gains, o.scenario, o.scheme, model=o.model) for p in plants]
        return min(certificates, key=lambda c: c.margin if np.isfinite(c.margin) else -np.inf)

    @property
    def has_residuals(self) -> bool:
        """Whether ``residuals`` exists: the mean risk of objectives that have them."""
        return self.risk == "mean" and self.per_plant.has_residuals

    def residuals(self, gains: Gains) -> jax.Array:
        """For the mean risk, the residuals whose sum of squares is the mean cost.

        Args:
            gains: one gain set.

        Returns:
            Each plant's residuals divided by sqrt(n), stacked, shape (n m,).

        Raises:
            ValueError: if the risk is not "mean" (the CVaR and the worst case are not sums
                of squares).
        """
        self._check_sum_of_squares()
        return _stacked(self._per_plant("residuals", gains))

    def residuals_and_value(self, gains: Gains):
        """For the mean risk, the residuals and the objective's value, from one rollout per plant.

        Args:
            gains: one gain set.

        Returns:
            ``(residuals, (mean cost, mean terms))``: ``residuals`` and the objective's
            value (to rounding).

        Raises:
            ValueError: if the risk is not "mean".
        """
        self._check_sum_of_squares()
        r, (costs, terms) = self._per_plant("residuals_and_value", gains)
        costs, terms = everywhere((costs, terms))
        return _stacked(r), (jnp.mean(costs), {k: jnp.mean(v) for k, v in terms.items()})

    def _check_sum_of_squares(self):
        if self.risk != "mean":
            raise ValueError(
                f'optimizer="lm" needs a sum of squares, and the {self.risk!r} risk measure is '
                'not one; use risk="mean", or the lbfgs or adam optimizer'
            )

    def __call__(self, gains: Gains):
        """The risk of the plants' costs at ``gains``, and the terms' means.

        Args:
            gains: one gain set.

        Returns:
            ``(risk, terms)``: a scalar [-] and a dict of scalars.
        """
        e = self.evaluate(gains)
        terms = {k: jnp.mean(v) for k, v in e.terms.items()}
        return risk_measure(e.cost, self.risk, self.alpha), terms

    @property
    def fingerprint(self) -> str:
        """A hash of everything the objective depends on (for checkpoints), a hex string."""
        return fingerprint(self.per_plant.fingerprint, self.risk, self.alpha)


def _stacked(r: jax.Array) -> jax.Array:
    """Per-plant residuals (n, m) as one vector (n m,) whose sum of squares is the mean of the
    plants' sums."""
    return jnp.ravel(r) / jnp.sqrt(jnp.asarray(r.shape[0], r.dtype))


def robust_objective(
    plants: DualArm,
    scenario: Scenario,
    scheme,
    *,
    model: DualArm | None = None,
    weights: CostWeights | None = None,
    cost=None,
    keys: jax.Array | None = None,
    risk: str = "mean",
    alpha: float = 0.9,
    grad_checkpoint: int | None = None,
) -> RobustObjective:
    """The objective over a batch of plants: a risk measure of their costs, in one vmapped rollout.

    Args:
        plants: a batched [`DualArm`][dajax.DualArm] of n plants (e.g. from
            [`sample_systems`][dajax.sample_systems]).
        scenario: the move and the simulation settings (a [`Scenario`][dajax.Scenario]).
        scheme: a name of [`SCHEMES`][dajax.SCHEMES], or a follower law.
        model: the system the controllers believe in; None: each plant is its own model.
        weights: as in [`objective`][dajax.objective].
        cost: as in [`objective`][dajax.objective].
        keys: one JAX PRNG key per plant, shape (n,): plant ``i`` draws its measurement
            noise with ``keys[i]``; needed when the scenario has noise.
        risk: the risk measure, one of [`RISKS`][dajax.RISKS] ("mean", "cvar" or "worst").
        alpha: the CVaR's level, in [0, 1) [-].
        grad_checkpoint: as in [`objective`][dajax.objective].

    Returns:
        The [`RobustObjective`][dajax.RobustObjective].

    Raises:
        ValueError: for a ``plants`` that is not a batch, ``keys`` of the wrong length, a bad
            risk or ``alpha``, and the arguments [`objective`][dajax.objective] refuses.
    """
    batch_count(plants, keys)
    first = jax.tree.map(lambda x: x[0], plants)
    weights = check_problem(first, scenario, scheme, model, weights, cost)
    risk, alpha = check_risk(risk, alpha)
    keys = noise_key(scenario, keys)
    grad_checkpoint = check_grad_checkpoint(grad_checkpoint)
    per_plant = Objective(plants, scenario, model, weights, keys, scheme, grad_checkpoint, cost)
    return RobustObjective(per_plant, risk, alpha)


class PlantReport(NamedTuple):
    """The costs of one gain set on a batch of plants (from ``evaluate_on_plants``).

    Attributes:
        cost: the cost on each plant, a NumPy array of shape (n,) [-].
        diverged: whether each plant's rollout diverged, a NumPy array of shape (n,) bool.
        mean: the mean cost [-].
        p90: the 90th percentile of the costs [-].
        diverged_fraction: the fraction of the plants whose rollout diverged [-].
    """

    cost: np.ndarray
    diverged: np.ndarray
    mean: float
    p90: float
    diverged_fraction: float


@jax.jit
def _evaluate_jit(objective: RobustObjective, gains: Gains):
    e = objective.evaluate(gains)
    return e.cost, e.diverged


def evaluate_on_plants(
    plants: DualArm,
    gains: Gains,
    scenario: Scenario,
    scheme,
    *,
    model: DualArm | None = None,
    weights: CostWeights | None = None,
    cost=None,
    keys: jax.Array | None = None,
) -> PlantReport:
    """The cost of one gain set on every plant of a batch, in one vmapped call.

    Args:
        plants: a batched [`DualArm`][dajax.DualArm] of n plants.
        gains: one gain set.
        scenario: the move and the simulation settings (a [`Scenario`][dajax.Scenario]).
        scheme: a name of [`SCHEMES`][dajax.SCHEMES], or a follower law.
        model: the system the controllers believe in; None: each plant is its own model.
        weights: as in [`objective`][dajax.objective].
        cost: as in [`objective`][dajax.objective].
        keys: one JAX PRNG key per plant, shape (n,), when the scenario has measurement
            noise.

    Returns:
        The [`PlantReport`][dajax.PlantReport].

    Raises:
        ValueError: for a batch of gains, and the arguments
            [`robust_objective`][dajax.robust_objective] refuses.
    """
    check_gain_set(gains)
    objective = robust_objective(
        plants, scenario, scheme, model=model, weights=weights, cost=cost, keys=keys
    )
    cost_, diverged = jax.device_get(_evaluate_jit(objective, gains))
    cost_, diverged = np.asarray(cost_, float), np.asarray(diverged, bool)
    return PlantReport(
        cost_,
        diverged,
        float(np.mean(cost_)),
        float(np.percentile(cost_, 90)),
        float(diverged.mean()),
    )


#: The keyword arguments of [`robust_tune`][dajax.robust_tune] that go to [`tune`][dajax.tune].
_TUNE_OPTIONS = frozenset(inspect.signature(tune).parameters) - {"objective", "init_gains"}


def robust_tune(plants: DualArm, init_gains: Gains, scenario: Scenario, scheme, **options):
    """Tune gains for a batch of plants: ``tune`` of ``robust_objective``.

    Args:
        plants: a batched [`DualArm`][dajax.DualArm] of n plants.
        init_gains: one gain set to start from.
        scenario: the move and the simulation settings (a [`Scenario`][dajax.Scenario]).
        scheme: a name of [`SCHEMES`][dajax.SCHEMES], or a follower law.
        **options: the keyword arguments of [`tune`][dajax.tune] go to it, the rest (model,
            weights, cost, keys, risk, alpha, grad_checkpoint) to
            [`robust_objective`][dajax.robust_objective].

    Returns:
        [`tune`][dajax.tune]'s [`TuneResult`][dajax.TuneResult]: its costs are the risk measure, its
        terms means over the plants.

    Raises:
        ValueError: for the arguments [`robust_objective`][dajax.robust_objective] or
            [`tune`][dajax.tune] refuses.
    """
    tune_options = {k: v for k, v in options.items() if k in _TUNE_OPTIONS}
    objective_options = {k: v for k, v in options.items() if k not in _TUNE_OPTIONS}
    objective = robust_objective(plants, scenario, scheme, **objective_options)
    return tune(objective, init_gains, **tune_options)
