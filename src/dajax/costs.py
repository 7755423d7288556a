"""The tuning objective: a dimensionless weighted sum of tracking, force and effort terms.

Every term is a time average of a squared error divided by the square of a *scale*: the size
of error a user would call "one unit of bad". With the default scales one unit of each term
is 1 mm of object-centre position error, 10 mrad of object orientation error, 1 N of contact
force error, 0.1 N m of contact moment error and 10 N m of feedback torque (summed over both
arms' six joints). The weights then say how many units of one trade for a unit of another.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ._pytree import pytree_dataclass
from ._validate import is_concrete

TERMS = ("tracking", "force", "moment", "effort", "torque_rate", "divergence")


@pytree_dataclass
class CostWeights:
    """Weights (dimensionless) and scales (SI units) of :func:`cost`. All leaves, so new
    values do not recompile a tuner.

    Checked when built: every weight a finite number >= 0, every scale (``*_scale``) one
    > 0, else ``ValueError``; values under a JAX transform (tracers) are not checked."""

    tracking: float = 1.0
    force: float = 1.0
    moment: float = 1.0
    effort: float = 1.0
    torque_rate: float = 1.0
    divergence: float = 1e3
    position_scale: float = 1e-3  # m
    orientation_scale: float = 1e-2  # rad
    force_scale: float = 1.0  # N
    moment_scale: float = 0.1  # N m
    torque_scale: float = 10.0  # N m
    torque_rate_scale: float = 300.0  # N m / s

    def __post_init__(self):
        # (Unflattening a pytree bypasses __init__: this runs only when a user builds one.)
        for name, value in vars(self).items():
            if not is_concrete(value):
                continue
            scale = name.endswith("_scale")
            arr = None if isinstance(value, bool) else np.asarray(value)
            ok = arr is not None and arr.shape == () and arr.dtype.kind in "iuf"
            ok = ok and bool(np.isfinite(arr)) and bool(arr > 0 if scale else arr >= 0)
            if not ok:
                raise ValueError(
                    f"CostWeights.{name} must be a finite number {'>' if scale else '>='} 0, "
                    f"got {value!r}"
                )


def lost_fraction(trajectory) -> jax.Array:
    """The fraction of the horizon lost to divergence (scalar; 0 for a clean run)."""
    n = trajectory.t.shape[0]
    lost = jnp.where(trajectory.diverged, (n - jnp.maximum(trajectory.diverged_step, 0)) / n, 0.0)
    return lost.astype(trajectory.t.dtype)


def cost_terms(trajectory, weights: CostWeights | None = None, w_d=None) -> dict[str, jax.Array]:
    """Each unweighted term of the cost, as a dict of scalars (see :data:`TERMS`).

    tracking: mean |p_obj - p_ref|^2 / position_scale^2 + mean (phi - phi_ref)^2 / orientation_scale^2
    force: mean |(fx, fy) - (fx, fy)_d|^2 / force_scale^2;  moment: likewise for m.
    effort: mean (|tau_fb_a|^2 + |tau_fb_b|^2) / torque_scale^2, the feedback torque beyond the
    model-based feedforward (what the gains add).
    torque_rate: mean |d tau_fb / dt|^2 / torque_rate_scale^2 over both arms (forward
    differences between samples): what a motor's bandwidth pays for fast feedback.
    divergence: the fraction of the horizon lost to divergence (0 for a clean run).
    ``w_d`` is the desired wrench (3,), default zero.
    """
    weights = CostWeights() if weights is None else weights
    tr = trajectory
    dp = tr.x_obj[:, :2] - tr.x_obj_ref[:, :2]
    dphi = tr.x_obj[:, 2] - tr.x_obj_ref[:, 2]
    dw = tr.wrench if w_d is None else tr.wrench - w_d
    fb = jnp.concatenate([tr.tau_fb_a, tr.tau_fb_b], axis=1)
    fb_rate = jnp.diff(fb, axis=0) / (tr.t[1] - tr.t[0])
    return {
        "tracking": jnp.mean(jnp.sum(dp**2, axis=1)) / weights.position_scale**2
        + jnp.mean(dphi**2) / weights.orientation_scale**2,
        "force": jnp.mean(jnp.sum(dw[:, :2] ** 2, axis=1)) / weights.force_scale**2,
        "moment": jnp.mean(dw[:, 2] ** 2) / weights.moment_scale**2,
        "effort": jnp.mean(jnp.sum(tr.tau_fb_a**2 + tr.tau_fb_b**2, axis=1))
        / weights.torque_scale**2,
        "torque_rate": jnp.mean(jnp.sum(fb_rate**2, axis=1)) / weights.torque_rate_scale**2,
        "divergence": lost_fraction(tr),
    }


def weighted_sum(terms: dict[str, jax.Array], weights: CostWeights) -> jax.Array:
    """``sum(weights.<name> * terms[name])`` over :data:`TERMS`: the cost from its terms."""
    return sum(getattr(weights, name) * terms[name] for name in TERMS)


def cost(trajectory, weights: CostWeights | None = None, w_d=None) -> jax.Array:
    """The weighted sum of :func:`cost_terms` (a scalar; lower is better)."""
    weights = CostWeights() if weights is None else weights
    return weighted_sum(cost_terms(trajectory, weights, w_d), weights)


def check_weights(weights) -> CostWeights:
    """Default :class:`CostWeights` for None; else check that it is one (a CostWeights checks
    its values when built)."""
    if weights is None:
        return CostWeights()
    if not isinstance(weights, CostWeights):
        raise ValueError(f"weights must be a CostWeights, got {type(weights).__name__}")
    return weights
