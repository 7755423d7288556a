"""Can the gradient be trusted? Reverse mode, forward mode and central differences of an
objective, compared along random directions in log-gain space.

Near divergence and in stiff force loops a gradient through a long rollout can be wrong or
chaotic, and a tuner that follows it gives confident nonsense.
[`gradient_check`][dajax.gradient_check] takes ``phi(y) = objective(exp(y))`` in the 12
log-gains ``y`` (the tuner's own coordinates) and, along each of a few random unit directions
``v``, compares the directional derivative three ways: reverse mode (``grad phi . v``),
forward mode (``jax.jvp``) and central differences
``D(h) = (phi(y + h v) - phi(y - h v)) / (2 h)``. The step follows the classic rule for central
differences, ``h = eps^(1/3)`` (eps the dtype's machine epsilon: about 6e-6 in float64, 5e-3 in
float32; the log-gains are of order one), which balances truncation (O(h^2)) against rounding
(O(eps / h)). The rule is checked with a Richardson estimate ``R = (4 D(h/2) - D(h)) / 3``:
``|D(h) - R|`` estimates the error of ``D(h)``, and ``R`` is the reference the two modes are
measured against. Where the differences do not settle at that step (``|D(h) - R|`` beyond the
tolerance: an objective whose own rounding is far above eps, as a long rollout's cost near a
stationary point), 10 and then 100 times the step are tried (``STEP_FACTORS``), and the
step used is reported.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..core._pytree import Static, bind_static, combine, partition
from ..core._validate import check_number
from ..model.gains import Gains, check_gain_set

#: The steps tried, in units of eps^(1/3): the first whose differences settle (``|D(h) - R|``
#: within the tolerance) is used. Ten and a hundred times the rule's step serve an objective
#: whose own rounding is far above eps (a long rollout's cost), where the rule's step leaves
#: differences dominated by that noise, as at a near-stationary point, where the derivatives
#: are small.
STEP_FACTORS = (1.0, 10.0, 100.0)
#: The relative disagreement between a mode and the Richardson estimate beyond which a
#: gradient is called untrustworthy (float64; in float32, 100 times this: its rounding of
#: about 1e-7 over h = 5e-3 leaves differences good to about 1e-4 at best).
TOLERANCE = 1e-4


class GradientWarning(UserWarning):
    """A gradient that its check does not trust (issued by ``gradient_check``)."""


class GradientCheck(NamedTuple):
    """The three derivatives along each direction, and the verdict (from ``gradient_check``).

    k is the number of directions; derivatives are of the objective's value per unit of
    log-gain, in the objective's units.

    Attributes:
        directions: unit directions in log-gains, shape (k, 12) (``Gains`` flattening order:
            K_pb, K_db, K_pf, K_df).
        reverse: the directional derivatives by reverse mode, shape (k,).
        forward: the directional derivatives by forward mode, shape (k,).
        central: the central differences ``D(h)``, shape (k,).
        richardson: the Richardson estimates ``R = (4 D(h/2) - D(h)) / 3``, shape (k,).
        step: the step ``h`` used, in log-gain [-].
        fd_error: ``|D(h) - R|``, shape (k,).
        mismatch: the larger disagreement of the two modes with ``R``, relative to
            ``max(|R|, |phi| eps^(1/3))``, shape (k,) [-].
        tolerance: the relative mismatch allowed [-].
        ok: whether every mismatch is within ``tolerance`` and every number finite.
        cosine: for each pair of "reverse", "forward" and "central" (``R``), keyed
            ``"a/b"``, the cosine between their k derivatives [-].
        relative_error: for the same pairs, ``|a - b| / |b|`` (Euclidean norms over the
            directions) [-].
        lost: the fraction of the horizon lost to divergence at each differenced point
            ``y +- h v``, ``y +- h v / 2``, shape (k, 4) [-]; zeros for an objective without a
            ``"divergence"`` term.
        warning: None when ``ok``, else what disagrees and the likely reason.
    """

    directions: np.ndarray
    reverse: np.ndarray
    forward: np.ndarray
    central: np.ndarray
    richardson: np.ndarray
    step: float
    fd_error: np.ndarray
    mismatch: np.ndarray
    tolerance: float
    ok: bool
    cosine: dict
    relative_error: dict
    lost: np.ndarray
    warning: str | None

    def table(self) -> str:
        """The check as text: one line per direction, then the pairs' agreement.

        Returns:
            The lines, joined, ending with the verdict.
        """
        lines = [
            f"{'direction':>9} {'reverse':>13} {'forward':>13} {'central R':>13} "
            f"{'mismatch':>9} {'|D(h) - R|':>11}"
        ]
        for i in range(len(self.reverse)):
            lines.append(
                f"{i + 1:>9} {self.reverse[i]:>13.6g} {self.forward[i]:>13.6g} "
                f"{self.richardson[i]:>13.6g} {self.mismatch[i]:>9.2g} {self.fd_error[i]:>11.2g}"
            )
        for pair, c in self.cosine.items():
            lines.append(f"{pair}: cosine {c:.9f}, relative error {self.relative_error[pair]:.2g}")
        verdict = f"trusted (mismatch <= {self.tolerance:g})" if self.ok else self.warning
        return "\n".join([*lines, f"verdict: {verdict}"])


def _value_and_lost(objective: Callable, gains):
    """The objective's value and the fraction of the horizon lost (its aux's "divergence"
    term; 0 when it has none)."""
    out = objective(gains)
    value, aux = out if isinstance(out, tuple) else (out, {})
    lost = aux.get("divergence", 0.0) if isinstance(aux, dict) else 0.0
    return value, jnp.asarray(lost, jnp.result_type(value))


def _phi(arrays, static: Static, gains: Gains):
    """``phi(y) = (value, lost)`` of the objective ``combine(arrays, static)`` at the
    log-gains ``y`` (flat, shaped like ``gains``'), and ``y0 = log(gains)``."""
    objective = combine(arrays, static)
    y0, unravel = ravel_pytree(jax.tree.map(jnp.log, gains))

    def phi(y):
        return _value_and_lost(objective, jax.tree.map(jnp.exp, unravel(y)))

    return phi, y0


@partial(jax.jit, static_argnames="static")
def _modes(arrays, gains: Gains, v: jax.Array, *, static: Static):
    """``((value, lost), grad, forward)`` at ``gains``: reverse mode's gradient (n,) and
    forward mode's derivatives along the rows of ``v`` (d, n), in one program. Module-level,
    so that a later check of an objective of the same structure reuses it."""
    phi, y0 = _phi(arrays, static, gains)
    at_start, grad = jax.value_and_grad(phi, has_aux=True)(y0)
    forward = jax.vmap(lambda d: jax.jvp(lambda y: phi(y)[0], (y0,), (d,))[1])(v)
    return at_start, grad, forward


@partial(jax.jit, static_argnames="static")
def _values(arrays, gains: Gains, ys: jax.Array, *, static: Static):
    """``(values, lost)`` (m,) of the objective at the log-gains ``ys`` (m, n)."""
    phi, _ = _phi(arrays, static, gains)
    return jax.vmap(phi)(ys)


def _pairs(reverse, forward, central) -> tuple[dict, dict]:
    vectors = {"reverse": reverse, "forward": forward, "central": central}
    cosine, error = {}, {}
    for a, b in (("reverse", "forward"), ("reverse", "central"), ("forward", "central")):
        u, w = vectors[a], vectors[b]
        norms = np.linalg.norm(u) * np.linalg.norm(w)
        cosine[f"{a}/{b}"] = float(u @ w / norms) if norms > 0 else float("nan")
        size = np.linalg.norm(w)
        error[f"{a}/{b}"] = float(np.linalg.norm(u - w) / size) if size > 0 else float("nan")
    return cosine, error


def _diagnosis(finite, lost, fd_error, modes, mismatch, scale, tolerance, step) -> str:
    """Why a check failed, in words: which derivatives disagree and the likely reason."""
    if not finite:
        return "not finite: the objective or a derivative overflowed (a diverging rollout?)"
    worst = float(np.max(mismatch))
    if np.ptp(lost) > 0:
        return (
            f"near divergence (mismatch {worst:.2g}): the rollout diverges at some of the "
            "points differenced and not at others, and the cost jumps where the step at which "
            "divergence is detected changes; reverse and forward mode differentiate the "
            "smooth pieces and see no jump"
        )
    if np.any(fd_error > tolerance * scale):
        return (
            f"the finite differences do not settle at h = {step:.2g} (|D(h) - R| up to "
            f"{float(np.max(fd_error / scale)):.2g} relative): the objective is rough or "
            "chaotic at this scale, e.g. a horizon long enough for the coupled loop to amplify"
        )
    if np.any(modes > tolerance * scale):
        return (
            f"reverse and forward mode disagree (up to {float(np.max(modes / scale)):.2g} "
            "relative): a derivative rule (custom_jvp / custom_vjp) is wrong"
        )
    return (
        f"reverse and forward mode agree with each other but not with the finite differences, "
        f"which settle (mismatch {worst:.2g}): a derivative rule (custom_jvp / custom_vjp) is "
        "wrong, or the objective is not differentiable here"
    )


def _checked(objective, gains, directions, seed, tolerance):
    """The arguments of ``gradient_check``, checked: ``(directions, seed, tolerance,
    y0)``, with the tolerance's default and ``y0`` the flat log-gains."""
    if not callable(objective):
        raise ValueError(f"objective must be a callable objective(gains), got {objective!r}")
    check_gain_set(gains, "gains", "check one gain set at a time")
    directions = check_number("directions", directions, low=1, strict=False, integer=True)
    seed = check_number("seed", seed, low=0, strict=False, integer=True)
    y0, _ = ravel_pytree(jax.tree.map(jnp.log, gains))
    if tolerance is None:
        tolerance = TOLERANCE * (100.0 if y0.dtype == jnp.float32 else 1.0)
    tolerance = check_number("tolerance", tolerance, low=0, strict=True)
    return directions, seed, tolerance, y0


def _settled_differences(values_at, arrays, gains, y0, v, floor, tolerance):
    """Central differences and Richardson estimates along the rows of ``v`` at the first step
    of ``STEP_FACTORS`` whose differences settle, or else at the one that came closest.

    Returns:
        ``(h, lost, central, richardson, scale, fd_error)``, as in
        [`GradientCheck`][dajax.GradientCheck] (``scale``: what the mismatch is relative to).
    """
    eps = float(jnp.finfo(y0.dtype).eps)
    directions = v.shape[0]
    tried = []  # (the differences at each step; the first that settles is used)
    for h in (eps ** (1 / 3) * factor for factor in STEP_FACTORS):
        offsets = jnp.asarray([h, -h, h / 2, -h / 2], y0.dtype)
        ys = y0 + (offsets[:, None, None] * v[None]).reshape(-1, y0.size)
        values, lost = values_at(arrays, gains, ys)
        values = np.asarray(values, float).reshape(4, directions)
        lost = np.asarray(lost, float).reshape(4, directions).T
        central = (values[0] - values[1]) / (2 * h)
        richardson = (4 * (values[2] - values[3]) / h - central) / 3
        scale = np.maximum(np.abs(richardson), floor)
        fd_error = np.abs(central - richardson)
        tried.append((h, lost, central, richardson, scale, fd_error))
        if np.all(fd_error <= tolerance * scale):  # (settled: R is good to the tolerance)
            return tried[-1]
    # (none settled: the step whose differences came closest)
    unsettled = [float(np.max(t[5] / t[4])) for t in tried]
    return tried[int(np.nanargmin(unsettled))]


def gradient_check(
    objective: Callable,
    gains: Gains,
    *,
    directions: int = 3,
    seed: int = 0,
    tolerance: float | None = None,
    warn: bool = True,
) -> GradientCheck:
    """Check a gradient: reverse mode, forward mode and central differences of an objective.

    The derivatives are of ``phi(y) = objective(exp(y))`` in the log-gains ``y`` (the
    tuners' coordinates), along random unit directions. A check that fails says where: near
    divergence, finite differences that do not settle (a rough or chaotic objective), or a
    wrong derivative rule.

    Args:
        objective: any function of a [`Gains`][dajax.Gains] that returns a scalar or
            ``(scalar, aux)``, as [`tune`][dajax.tune] takes.
        gains: one gain set (unbatched) to check at.
        directions: the number of random directions, >= 1.
        seed: the seed of the directions, >= 0.
        tolerance: the relative mismatch allowed [-]; default ``TOLERANCE``, times 100 in
            float32.
        warn: whether a check that fails issues a [`GradientWarning`][dajax.GradientWarning].

    Returns:
        The [`GradientCheck`][dajax.GradientCheck].

    Raises:
        ValueError: if ``objective`` is not callable, ``gains`` is not one gain set,
            ``directions`` or ``seed`` is not an integer in range, or ``tolerance`` not a
            number > 0.
    """
    directions, seed, tolerance, y0 = _checked(objective, gains, directions, seed, tolerance)
    eps = float(jnp.finfo(y0.dtype).eps)
    arrays, static = partition(objective)
    v = np.random.default_rng(seed).standard_normal((directions, y0.size))
    v = jnp.asarray(v / np.linalg.norm(v, axis=1, keepdims=True), y0.dtype)
    (value, lost0), grad, forward = bind_static(_modes, static)(arrays, gains, v)
    reverse = np.asarray(v @ grad, float)
    forward = np.asarray(forward, float)
    floor = abs(float(value)) * eps ** (1 / 3)
    values_at = bind_static(_values, static)
    h, lost, central, richardson, scale, fd_error = _settled_differences(
        values_at, arrays, gains, y0, v, floor, tolerance
    )
    mismatch = np.maximum(np.abs(reverse - richardson), np.abs(forward - richardson)) / scale
    numbers = np.concatenate([reverse, forward, central, richardson, [float(value)]])
    finite = bool(np.all(np.isfinite(numbers)))
    ok = finite and bool(np.all(mismatch <= tolerance))
    cosine, relative_error = _pairs(reverse, forward, richardson)
    warning = None
    if not ok:
        lost_any = np.concatenate([lost.ravel(), [float(lost0)]])
        modes = np.abs(reverse - forward)
        warning = _diagnosis(finite, lost_any, fd_error, modes, mismatch, scale, tolerance, h)
        if warn:
            warnings.warn(f"gradient check: {warning}", GradientWarning, stacklevel=2)
    return GradientCheck(
        directions=np.asarray(v),
        reverse=reverse,
        forward=forward,
        central=central,
        richardson=richardson,
        step=h,
        fd_error=fd_error,
        mismatch=mismatch,
        tolerance=tolerance,
        ok=ok,
        cosine=cosine,
        relative_error=relative_error,
        lost=lost,
        warning=warning,
    )
