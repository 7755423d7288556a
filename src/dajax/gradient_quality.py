"""Can the gradient be trusted? Reverse mode, forward mode and central differences of an
objective, compared along random directions in log-gain space.

Near divergence and in stiff force loops a gradient through a long rollout can be wrong or
chaotic, and a tuner that follows it gives confident nonsense. :func:`gradient_check` takes
``phi(y) = objective(exp(y))`` in the 12 log-gains ``y`` (the tuner's own coordinates) and,
along each of a few random unit directions ``v``, compares the directional derivative three
ways: reverse mode (``grad phi . v``), forward mode (``jax.jvp``) and central differences
``D(h) = (phi(y + h v) - phi(y - h v)) / (2 h)``. The step follows the classic rule for central
differences, ``h = eps^(1/3)`` (eps the dtype's machine epsilon: about 6e-6 in float64, 5e-3 in
float32; the log-gains are of order one), which balances truncation (O(h^2)) against rounding
(O(eps / h)). The rule is checked with a Richardson estimate ``R = (4 D(h/2) - D(h)) / 3``:
``|D(h) - R|`` estimates the error of ``D(h)``, and ``R`` is the reference the two modes are
measured against.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ._validate import check_number
from .gains import Gains, check_gain_set

#: The relative disagreement between a mode and the Richardson estimate beyond which a
#: gradient is called untrustworthy (float64; in float32, 100 times this: its rounding of
#: about 1e-7 over h = 5e-3 leaves differences good to about 1e-4 at best).
TOLERANCE = 1e-4


class GradientCheck(NamedTuple):
    """The three derivatives along each direction and the verdict.

    ``directions`` (k, 12): unit directions in log-gains (``Gains`` flattening order:
    K_pb, K_db, K_pf, K_df). ``reverse``, ``forward``, ``central``, ``richardson`` (k,): the
    directional derivatives by reverse mode, forward mode, ``D(h)`` and ``R``. ``step``: ``h``.
    ``fd_error`` (k,): ``|D(h) - R|``. ``mismatch`` (k,): the larger relative disagreement of
    the two modes with ``R`` (relative to ``max(|R|, |phi| eps^(1/3))``). ``ok``: every
    mismatch within ``tolerance``, every number finite."""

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


def _value(objective: Callable, gains):
    out = objective(gains)
    return out[0] if isinstance(out, tuple) else out


def gradient_check(
    objective: Callable,
    gains: Gains,
    *,
    directions: int = 3,
    seed: int = 0,
    tolerance: float | None = None,
) -> GradientCheck:
    """Compare reverse mode, forward mode and central differences of ``objective`` (any
    function of a :class:`~dajax.Gains` returning a scalar or ``(scalar, aux)``, as
    :func:`~dajax.tune` takes) at ``gains``, along ``directions`` random unit directions in
    log-gain space (drawn with ``seed``). ``tolerance``: the relative mismatch allowed
    (default :data:`TOLERANCE`, times 100 in float32). Bad arguments raise ``ValueError``."""
    if not callable(objective):
        raise ValueError(f"objective must be a callable objective(gains), got {objective!r}")
    check_gain_set(gains, "gains", "check one gain set at a time")
    directions = check_number("directions", directions, low=1, strict=False, integer=True)
    seed = check_number("seed", seed, low=0, strict=False, integer=True)
    y0, unravel = ravel_pytree(jax.tree.map(jnp.log, gains))
    eps = float(jnp.finfo(y0.dtype).eps)
    if tolerance is None:
        tolerance = TOLERANCE * (100.0 if y0.dtype == jnp.float32 else 1.0)
    tolerance = check_number("tolerance", tolerance, low=0, strict=True)

    def phi(y):
        return _value(objective, jax.tree.map(jnp.exp, unravel(y)))

    v = np.random.default_rng(seed).standard_normal((directions, y0.size))
    v = jnp.asarray(v / np.linalg.norm(v, axis=1, keepdims=True), y0.dtype)
    h = eps ** (1 / 3)
    value, grad = jax.jit(jax.value_and_grad(phi))(y0)
    forward = jax.jit(jax.vmap(lambda d: jax.jvp(phi, (y0,), (d,))[1]))(v)
    at = jax.jit(jax.vmap(phi))
    offsets = jnp.asarray([h, -h, h / 2, -h / 2], y0.dtype)
    values = at(y0 + (offsets[:, None, None] * v[None]).reshape(-1, y0.size))
    values = np.asarray(values, float).reshape(4, directions)
    central = (values[0] - values[1]) / (2 * h)
    half = (values[2] - values[3]) / h
    richardson = (4 * half - central) / 3
    reverse = np.asarray(v @ grad, float)
    forward = np.asarray(forward, float)
    scale = np.maximum(np.abs(richardson), abs(float(value)) * eps ** (1 / 3))
    mismatch = np.maximum(np.abs(reverse - richardson), np.abs(forward - richardson)) / scale
    numbers = np.concatenate([reverse, forward, central, richardson, [float(value)]])
    ok = bool(np.all(np.isfinite(numbers)) and np.all(mismatch <= tolerance))
    return GradientCheck(
        directions=np.asarray(v),
        reverse=reverse,
        forward=forward,
        central=central,
        richardson=richardson,
        step=h,
        fd_error=np.abs(central - richardson),
        mismatch=mismatch,
        tolerance=tolerance,
        ok=ok,
    )
