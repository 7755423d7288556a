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

from ..core._pytree import pytree_dataclass
from ..core._validate import is_concrete

TERMS = ("tracking", "force", "moment", "effort", "torque_rate", "divergence")
#: The scales a CostWeights accepts [SI units], and its largest weight. A term is
#: ``weight * mean(e**2) / scale**2``: these keep ``scale**2`` (1e-18 to 1e18) inside float32's
#: normal range (1.2e-38 to 3.4e38; a smaller square flushes to 0, a larger one is inf, and
#: Python's own ``**`` raises OverflowError past 1.3e154) and the factor ``weight / scale**2``
#: at most 1e27. So the cost, a sum over the 18 error components of a row (position 2,
#: orientation 1, force 2, moment 1, feedback torque 6, torque rate 6), stays finite in float32
#: for rms errors up to 1e5 SI units in every component (past a non-diverged rollout's: 1e4 N
#: is ``Scenario.max_wrench``'s default), in float64 up to 1e140.
SCALE_RANGE = (1e-9, 1e9)
MAX_WEIGHT = 1e9


@pytree_dataclass
class CostWeights:
    """Weights and scales of [`cost`][dajax.cost].

    A term is ``weight * mean(error**2) / scale**2``: a scale is the size of error that counts
    as one unit of its term, and the weights say how many units of one term trade for a unit of
    another. Every field is a scalar pytree leaf, so new values do not recompile a tuner.
    Values under a JAX transform (tracers) are not checked.

    Attributes:
        tracking: weight of the object's tracking term [-].
        force: weight of the contact-force term [-].
        moment: weight of the contact-moment term [-].
        effort: weight of the feedback-torque term [-].
        torque_rate: weight of the feedback-torque-rate term [-].
        divergence: weight of the fraction of the horizon lost to divergence [-].
        position_scale: one unit of object-centre position error [m].
        orientation_scale: one unit of object orientation error [rad].
        force_scale: one unit of contact-force error [N].
        moment_scale: one unit of contact-moment error [N m].
        torque_scale: one unit of feedback torque, over both arms' six joints [N m].
        torque_rate_scale: one unit of feedback-torque rate, over both arms [N m / s].

    Raises:
        ValueError: if a weight is not a finite number in [0, 1e9] (``MAX_WEIGHT``) or a
            scale not one in [1e-9, 1e9] (``SCALE_RANGE``): the bounds that keep the cost
            finite in float32.
    """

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
            low, high = SCALE_RANGE if scale else (0.0, MAX_WEIGHT)
            if not low <= float(arr) <= high:
                what = (
                    "a scale in SI units: the cost divides by its square"
                    if scale
                    else "a weight: the cost multiplies by it"
                )
                raise ValueError(
                    f"CostWeights.{name} must be within [{low:g}, {high:g}] ({what}), so that "
                    f"the cost stays finite in float32, got {value!r}"
                )


def lost_fraction(trajectory) -> jax.Array:
    """The fraction of the horizon lost to divergence.

    Args:
        trajectory: a rollout (a [`Trajectory`][dajax.Trajectory]).

    Returns:
        A scalar in [0, 1] [-], 0 for a clean run.
    """
    n = trajectory.t.shape[0]
    lost = jnp.where(trajectory.diverged, (n - jnp.maximum(trajectory.diverged_step, 0)) / n, 0.0)
    return lost.astype(trajectory.t.dtype)


def _feedback(row) -> jax.Array:
    """Both arms' feedback torques (..., 6) [N m] of a row or of stacked rows."""
    return jnp.concatenate([row.tau_fb_a, row.tau_fb_b], axis=-1)


def _errors(row, w_d) -> dict[str, jax.Array]:
    """The signed errors of a row, or of stacked rows (leading axes kept), each (..., c):
    ``position`` p_obj - p_ref (c = 2) [m], ``orientation`` phi - phi_ref (1) [rad], ``force``
    (fx, fy) - (fx, fy)_d (2) [N], ``moment`` m - m_d (1) [N m], ``effort`` tau_fb_a and
    tau_fb_b (6) [N m]. ``row``: anything with a Trajectory's fields."""
    dw = row.wrench if w_d is None else row.wrench - w_d
    return {
        "position": row.x_obj[..., :2] - row.x_obj_ref[..., :2],
        "orientation": row.x_obj[..., 2:] - row.x_obj_ref[..., 2:],
        "force": dw[..., :2],
        "moment": dw[..., 2:],
        "effort": _feedback(row),
    }


def _squared_errors(row, w_d) -> dict[str, jax.Array]:
    """|e|^2 (...) of each of ``_errors``, before any average or scale."""
    return {name: jnp.sum(e**2, axis=-1) for name, e in _errors(row, w_d).items()}


def _terms_from_sums(sums, rate_sum, lost, n_rows: int, dt, weights: CostWeights) -> dict:
    """The terms of [`cost_terms`][dajax.cost_terms] from the sums over the ``n_rows`` rows of
    ``_squared_errors``, the sum ``rate_sum`` over the ``n_rows - 1`` intervals of
    |d tau_fb|^2 [N^2 m^2], and the fraction ``lost`` of the horizon."""
    w, n = weights, n_rows
    return {
        "tracking": sums["position"] / n / w.position_scale**2
        + sums["orientation"] / n / w.orientation_scale**2,
        "force": sums["force"] / n / w.force_scale**2,
        "moment": sums["moment"] / n / w.moment_scale**2,
        "effort": sums["effort"] / n / w.torque_scale**2,
        "torque_rate": rate_sum / dt**2 / (n - 1) / w.torque_rate_scale**2,
        "divergence": lost,
    }


def cost_terms(trajectory, weights: CostWeights | None = None, w_d=None) -> dict[str, jax.Array]:
    """Each unweighted term of the cost of a rollout.

    Means are over the rollout's samples.

    - tracking: mean |p_obj - p_ref|^2 / position_scale^2 + mean (phi - phi_ref)^2 /
      orientation_scale^2.
    - force: mean |(fx, fy) - (fx, fy)_d|^2 / force_scale^2; moment: likewise for m.
    - effort: mean (|tau_fb_a|^2 + |tau_fb_b|^2) / torque_scale^2, the feedback torque beyond
      the model-based feedforward (what the gains add).
    - torque_rate: mean |d tau_fb / dt|^2 / torque_rate_scale^2 over both arms (forward
      differences between samples): what a motor's bandwidth pays for fast feedback.
    - divergence: the fraction of the horizon lost to divergence (0 for a clean run).

    [`RunningCost`][dajax.RunningCost] computes the same terms inside the rollout's scan, without
    storing the trajectory.

    Args:
        trajectory: one rollout (a [`Trajectory`][dajax.Trajectory] of N + 1 >= 2 samples).
        weights: the scales of the terms (its weights are not used); default ``CostWeights()``.
        w_d: the desired contact wrench (fx, fy, m), shape (3,) [N, N, N m]; default zero.

    Returns:
        A dict of scalars [-], one for each name in [`TERMS`][dajax.TERMS].
    """
    weights = CostWeights() if weights is None else weights
    tr = trajectory
    sums = {name: jnp.sum(e) for name, e in _squared_errors(tr, w_d).items()}
    rate_sum = jnp.sum(jnp.diff(_feedback(tr), axis=0) ** 2)
    return _terms_from_sums(
        sums, rate_sum, lost_fraction(tr), tr.t.shape[0], tr.t[1] - tr.t[0], weights
    )


#: The scale of each error of ``_errors``, as a CostWeights field, and the term it is in.
_SCALES = {
    "position": ("position_scale", "tracking"),
    "orientation": ("orientation_scale", "tracking"),
    "force": ("force_scale", "force"),
    "moment": ("moment_scale", "moment"),
    "effort": ("torque_scale", "effort"),
}


def cost_residuals(trajectory, weights: CostWeights | None = None, w_d=None) -> jax.Array:
    """The residuals ``r`` of the cost, whose ``sum(r**2)`` equals [`cost`][dajax.cost] to rounding.

    Each is a sample's scaled error times ``sqrt(weight / samples)``: per sample the position
    (2), orientation, force (2), moment and feedback torques (6), per interval the torque
    rates (6), and last ``sqrt(divergence weight * lost fraction)``. A least-squares tuner
    differentiates these.

    Args:
        trajectory: one rollout (a [`Trajectory`][dajax.Trajectory] of N + 1 >= 2 samples).
        weights: the weights and scales of the cost; default ``CostWeights()``.
        w_d: the desired contact wrench (fx, fy, m), shape (3,) [N, N, N m]; default zero.

    Returns:
        The residuals, shape (18 N + 13,) [-].
    """
    weights = CostWeights() if weights is None else weights
    tr = trajectory
    n = tr.t.shape[0]
    parts = []
    for name, e in _errors(tr, w_d).items():
        scale, term = _SCALES[name]
        parts.append(jnp.sqrt(getattr(weights, term) / n) * e.ravel() / getattr(weights, scale))
    rate = jnp.diff(_feedback(tr), axis=0) / (tr.t[1] - tr.t[0])
    parts.append(jnp.sqrt(weights.torque_rate / (n - 1)) * rate.ravel() / weights.torque_rate_scale)
    lost = weights.divergence * lost_fraction(tr)
    # (sqrt has no derivative at 0: the lost fraction's own is 0, so use 0 there)
    safe = jnp.sqrt(jnp.where(lost > 0, lost, 1.0))
    parts.append(jnp.where(lost > 0, safe, 0.0)[None])
    return jnp.concatenate(parts)


@pytree_dataclass
class RunningCost:
    """A reduction that accumulates the terms of ``cost_terms`` inside a rollout's scan.

    Pass it to [`reduce_rollout`][dajax.reduce_rollout]: no trajectory is stored, and its result,
    the dict of terms, equals ``cost_terms`` of the full trajectory to rounding (the sums are
    taken in another order).

    Attributes:
        weights: the scales of the terms (a [`CostWeights`][dajax.CostWeights]; its weights are not
            used).
        w_d: the desired contact wrench (fx, fy, m), shape (3,) [N, N, N m], or None for zero.
        dt: the scenario's sample step [s].
    """

    weights: CostWeights
    w_d: jax.Array | None
    dt: float

    def init(self, template, n_rows: int) -> dict:
        """The accumulator before the first row.

        Args:
            template: a row of the rollout (its shapes and dtypes).
            n_rows: the number of rows the rollout will give.

        Returns:
            A dict of zero sums and the template's feedback torques.
        """
        zero = jnp.zeros((), template.t.dtype)
        sums = {name: zero for name in _squared_errors(template, self.w_d)}
        return {"sums": sums, "rate": zero, "lost": zero, "previous": _feedback(template)}

    def update(self, acc: dict, row) -> dict:
        """The accumulator after one more row.

        Args:
            acc: the accumulator so far.
            row: the rollout's next row.

        Returns:
            The new accumulator.
        """
        errors = _squared_errors(row, self.w_d)
        fb = _feedback(row)
        rate = jnp.where(row.k > 0, jnp.sum((fb - acc["previous"]) ** 2), 0.0)
        return {
            "sums": {name: acc["sums"][name] + e for name, e in errors.items()},
            "rate": acc["rate"] + rate,
            "lost": acc["lost"] + row.lost,
            "previous": fb,
        }

    def finish(self, acc: dict, n_rows: int) -> dict:
        """The terms from the accumulator after the last row.

        Args:
            acc: the accumulator after the last row.
            n_rows: the number of rows accumulated.

        Returns:
            A dict of scalars [-], one for each name in [`TERMS`][dajax.TERMS].
        """
        lost = acc["lost"] / n_rows
        return _terms_from_sums(acc["sums"], acc["rate"], lost, n_rows, self.dt, self.weights)


def weighted_sum(terms: dict[str, jax.Array], weights: CostWeights) -> jax.Array:
    """The cost from its terms: ``sum(weights.<name> * terms[name])`` over [`TERMS`][dajax.TERMS].

    Args:
        terms: a scalar (or array, of any one shape) for each name in [`TERMS`][dajax.TERMS] [-], as
            [`cost_terms`][dajax.cost_terms] gives.
        weights: the weights of the terms.

    Returns:
        The weighted sum, of the terms' shape [-].
    """
    return sum(getattr(weights, name) * terms[name] for name in TERMS)


def cost(trajectory, weights: CostWeights | None = None, w_d=None) -> jax.Array:
    """The cost of a rollout: the weighted sum of ``cost_terms`` (lower is better).

    Args:
        trajectory: one rollout (a [`Trajectory`][dajax.Trajectory] of N + 1 >= 2 samples).
        weights: the weights and scales of the cost; default ``CostWeights()``.
        w_d: the desired contact wrench (fx, fy, m), shape (3,) [N, N, N m]; default zero.

    Returns:
        The cost, a scalar [-].
    """
    weights = CostWeights() if weights is None else weights
    return weighted_sum(cost_terms(trajectory, weights, w_d), weights)


def check_weights(weights) -> CostWeights:
    """The weights a function was given, checked, or the default ones for None.

    Args:
        weights: a [`CostWeights`][dajax.CostWeights] (which checked its values when built), or
            None.

    Returns:
        ``weights``, or ``CostWeights()`` for None.

    Raises:
        ValueError: if ``weights`` is neither None nor a CostWeights.
    """
    if weights is None:
        return CostWeights()
    if not isinstance(weights, CostWeights):
        raise ValueError(f"weights must be a CostWeights, got {type(weights).__name__}")
    return weights
