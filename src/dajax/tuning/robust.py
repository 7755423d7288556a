"""Gains that survive model mismatch: sampled plants, risk measures over them, and their report.

The controllers always use one ``model`` (what the engineer believes); the plant is drawn
around it. :func:`sample_systems` perturbs the masses and inertias of the links and of the
payload and the contact stiffness multiplicatively, and leaves the geometry (lengths, bases)
and gravity alone: those are measured well on a real cell, masses and stiffness are not.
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

#: The parameter groups :func:`sample_systems` perturbs, each with its own relative spread.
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
    """``n`` plants around ``nominal``: a batched DualArm whose leaves have a leading axis n.

    Every perturbed entry is multiplied by its own independent factor ``U[1 - s, 1 + s]``,
    ``s`` the relative spread of its group: ``"links"`` (both arms' link masses and
    inertias), ``"payload"`` (the object's mass and inertia), ``"K_pp"`` (contact stiffness,
    each axis). ``spread`` is one number for all groups or a dict per group (missing = 0).
    Lengths, bases and gravity are not perturbed. Reproducible for a given ``key``.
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
    """``(measure, alpha)`` checked: measure one of :data:`RISKS`, alpha in [0, 1)."""
    if measure not in RISKS:
        raise ValueError(f"unknown risk measure {measure!r}; valid: {', '.join(RISKS)}")
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not (0.0 <= alpha < 1.0):
        raise ValueError(f"alpha must be a number in [0, 1), got {alpha!r}")
    return measure, float(alpha)


def risk_measure(costs: jax.Array, measure: str = "mean", alpha: float = 0.9) -> jax.Array:
    """Reduce per-plant ``costs`` (n,) to one number: "mean", "cvar" (the mean of the
    ``ceil((1 - alpha) n)`` largest costs) or "worst" (the largest)."""
    measure, alpha = check_risk(measure, alpha)
    if measure == "mean":
        return jnp.mean(costs)
    if measure == "worst":
        return jnp.max(costs)
    k = max(1, int(np.ceil((1.0 - alpha) * costs.shape[0])))
    return jnp.mean(jax.lax.top_k(costs, k)[0])


def batch_count(plants: DualArm, keys=None) -> int:
    """The number n of samples in a batched DualArm (leaves with a leading axis n), checked
    against ``keys`` (n,) when given; raises ``ValueError`` otherwise."""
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
    """``objective(gains) -> (risk, terms)``: the ``risk`` measure (at level ``alpha``) of the
    costs of one :class:`~dajax.tuning.objectives.Objective` per plant (its leaves batched over the
    plants, and the noise keys when there are some), with the terms' means over the plants.
    Build it with :func:`robust_objective`; ``evaluate(gains)`` gives the per-plant
    :class:`~dajax.tuning.objectives.Evaluation` (arrays of shape (n,))."""

    per_plant: Objective
    risk: str = "mean"
    alpha: float = 0.9

    def _per_plant(self, method: str, gains: Gains):
        """``method`` of the per-plant objective, vmapped over the plants (and keys), which a
        multi-process job splits over its devices (:func:`~dajax.core.jobs.spread`); the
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
        """Whether it splits its plants over several devices (then :func:`~dajax.tune` starts
        from gains placed on every device, where its step returns them)."""
        return jax.device_count() > 1

    def evaluate(self, gains: Gains) -> Evaluation:
        # (gathered: in a job every process holds every plant's, and reduces them alike)
        return everywhere(self._per_plant("evaluate", gains))

    def certify(self, gains: Gains) -> Certificate:
        """The stability :class:`~dajax.Certificate` of ``gains`` on the plant where it is
        least stable: :func:`~dajax.certify` on each plant in turn (one compiled program
        serves them all), the one with the smallest margin returned."""
        o = self.per_plant
        plants = (jax.tree.map(lambda x, i=i: x[i], o.system) for i in range(batch_count(o.system)))
        certificates = [certify(p, gains, o.scenario, o.scheme, model=o.model) for p in plants]
        return min(certificates, key=lambda c: c.margin if np.isfinite(c.margin) else -np.inf)

    @property
    def has_residuals(self) -> bool:
        """Whether :meth:`residuals` exists: the mean risk of objectives that have them."""
        return self.risk == "mean" and self.per_plant.has_residuals

    def residuals(self, gains: Gains) -> jax.Array:
        """For the mean risk, the residuals (n m,) whose sum of squares is the mean cost: each
        plant's, divided by sqrt(n), stacked (for ``tune(..., optimizer="lm")``). The CVaR and
        the worst case are not sums of squares: ``ValueError``."""
        self._check_sum_of_squares()
        return _stacked(self._per_plant("residuals", gains))

    def residuals_and_value(self, gains: Gains):
        """For the mean risk, ``(residuals, (mean cost, mean terms))`` from one rollout per
        plant: :meth:`residuals` and the objective's value (to rounding), for a least-squares
        tuner that linearises both in one pass."""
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
        e = self.evaluate(gains)
        terms = {k: jnp.mean(v) for k, v in e.terms.items()}
        return risk_measure(e.cost, self.risk, self.alpha), terms

    @property
    def fingerprint(self) -> str:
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
    """The objective over a batch of ``plants`` (e.g. :func:`sample_systems`): the ``risk``
    measure ("mean", "cvar" at level ``alpha``, or "worst") of their costs, in one vmapped
    rollout. The controllers believe ``model`` (None: each plant is its own model). Plant
    ``i`` draws its noise with ``keys[i]`` when the scenario has measurement noise.
    ``weights``, ``cost`` and ``grad_checkpoint`` as in :func:`~dajax.objective`."""
    batch_count(plants, keys)
    first = jax.tree.map(lambda x: x[0], plants)
    weights = check_problem(first, scenario, scheme, model, weights, cost)
    risk, alpha = check_risk(risk, alpha)
    keys = noise_key(scenario, keys)
    grad_checkpoint = check_grad_checkpoint(grad_checkpoint)
    per_plant = Objective(plants, scenario, model, weights, keys, scheme, grad_checkpoint, cost)
    return RobustObjective(per_plant, risk, alpha)


class PlantReport(NamedTuple):
    """Costs of one gain set on a batch of plants: ``cost`` and ``diverged`` (n,) NumPy arrays,
    and their ``mean``, 90th ``p90`` percentile and ``diverged_fraction``."""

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
    """The cost of ``gains`` (the controllers believing ``model``; None: each plant its own)
    on every plant of the batch, plant ``i`` with noise key ``keys[i]`` when the scenario has
    measurement noise, in one vmapped call."""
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


#: The keyword arguments of :func:`robust_tune` that go to :func:`~dajax.tune`.
_TUNE_OPTIONS = frozenset(inspect.signature(tune).parameters) - {"objective", "init_gains"}


def robust_tune(plants: DualArm, init_gains: Gains, scenario: Scenario, scheme, **options):
    """:func:`~dajax.tune` of :func:`robust_objective` from ``init_gains``: gains for a batch
    of plants. ``options``: those of ``tune`` (steps, optimizer, progress, on_step, resume,
    ...) go to it, the rest (model, weights, cost, keys, risk, alpha, grad_checkpoint) to
    ``robust_objective``. Returns tune's TuneResult; its costs are the risk measure, its terms
    means over the plants."""
    tune_options = {k: v for k, v in options.items() if k in _TUNE_OPTIONS}
    objective_options = {k: v for k, v in options.items() if k not in _TUNE_OPTIONS}
    objective = robust_objective(plants, scenario, scheme, **objective_options)
    return tune(objective, init_gains, **tune_options)
