"""Gains that survive model mismatch: sampled plants, risk measures over them, and their report.

The controllers always use one ``model`` (what the engineer believes); the plant is drawn
around it. :func:`sample_systems` perturbs the masses and inertias of the links and of the
payload and the contact stiffness multiplicatively, and leaves the geometry (lengths, bases)
and gravity alone: those are measured well on a real cell, masses and stiffness are not.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .cost import TERMS, CostWeights, cost_terms
from .gains import Gains
from .scenario import Scenario
from .simulation import _rollout, check_start, noise_key
from .system import DualArm, check_scheme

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


def sample_costs(plants, model, gains, scenario, weights, scheme, keys=None, grad_checkpoint=None):
    """Traceable: per sample (plant ``i``, noise key ``keys[i]`` or none), the total cost (n,),
    the cost terms (dict of (n,)) and ``diverged`` (n,), in one vmapped rollout."""

    def one(plant, key):
        tr = _rollout(plant, gains, scenario, model, scheme, grad_checkpoint, key)
        terms = cost_terms(tr, weights, scenario.w_d)
        return sum(getattr(weights, n) * terms[n] for n in TERMS), terms, tr.diverged

    return (
        jax.vmap(one)(plants, keys)
        if keys is not None
        else jax.vmap(lambda p: one(p, None))(plants)
    )


@partial(jax.jit, static_argnames=("scheme",))
def _sample_costs_jit(plants, model, gains, scenario, weights, scheme, keys):
    cost, _, diverged = sample_costs(plants, model, gains, scenario, weights, scheme, keys)
    return cost, diverged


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


class PlantReport(NamedTuple):
    """Costs of one gain set on a batch of plants: ``cost`` and ``diverged`` (n,) NumPy arrays,
    and their ``mean``, 90th ``p90`` percentile and ``diverged_fraction``."""

    cost: np.ndarray
    diverged: np.ndarray
    mean: float
    p90: float
    diverged_fraction: float


def evaluate_on_plants(
    plants: DualArm,
    model: DualArm,
    gains: Gains,
    scenario: Scenario,
    scheme: str,
    *,
    weights: CostWeights | None = None,
    keys: jax.Array | None = None,
) -> PlantReport:
    """The cost of ``gains`` (controllers believing ``model``) on every plant of the batch,
    plant ``i`` with noise key ``keys[i]`` when the scenario has measurement noise."""
    check_scheme(scheme)
    check_start(model, scenario)
    batch_count(plants, keys)
    keys = noise_key(scenario, keys)
    weights = CostWeights() if weights is None else weights
    cost, diverged = jax.device_get(
        _sample_costs_jit(plants, model, gains, scenario, weights, scheme, keys)
    )
    cost, diverged = np.asarray(cost, float), np.asarray(diverged, bool)
    return PlantReport(
        cost, diverged, float(np.mean(cost)), float(np.percentile(cost, 90)), float(diverged.mean())
    )


def robust_tune(
    model: DualArm,
    plants: DualArm,
    scenario: Scenario,
    init_gains: Gains,
    scheme: str,
    *,
    risk: str = "mean",
    alpha: float = 0.9,
    keys: jax.Array | None = None,
    **tune_options,
):
    """Tune the gains for a batch of ``plants`` (e.g. :func:`sample_systems`), the controllers
    believing ``model``: minimise the ``risk`` measure ("mean", "cvar" at level ``alpha``, or
    "worst") of the plants' costs, each plant ``i`` with noise key ``keys[i]`` when the
    scenario has measurement noise. ``tune_options`` go to :func:`dajax.tune.tune` (steps,
    optimizer, weights, progress, on_step, resume, ...). Returns its TuneResult; its costs
    are the risk measure, its terms means over the plants."""
    from .tune import tune

    return tune(
        plants,
        scenario,
        init_gains,
        scheme,
        model=model,
        key=keys,
        risk=(risk, alpha),
        **tune_options,
    )
