"""Sine and cosine in float64 from multiply-adds, so that XLA's CPU backend vectorises them.

XLA's CPU backend calls the C library's scalar ``sin`` and ``cos`` for float64, one element at
a time, far slower than a multiply-add (``python benchmarks/batching.py``). ``sincos``
computes both from one range reduction and two short polynomials, which XLA fuses and
vectorises with the rest of the field.

Method: ``x = k pi/2 + r`` with ``k`` the nearest integer to ``2x/pi`` and ``r`` in
``[-pi/4, pi/4]``, ``pi/2`` split into three parts of 33 bits and a tail (Cody and Waite),
so that ``r`` keeps its relative accuracy even next to a multiple of ``pi/2`` while
``|k| < 2^20`` (``|x| < 1.6e6`` rad); then fdlibm's minimax polynomials for ``sin r`` and
``cos r`` (degree 13 and 14, error below ``2^-58``), and the quadrant ``k mod 4`` picks and
signs them. Against NumPy's ``sin`` and ``cos`` the results agree to 2 units in the last
place (tests/test_trig.py). Beyond ``|x| = LIMIT`` (1.6e6 rad, 250,000 turns) the reduction
would lose digits, so both results are NaN there, as for NaN and infinity: only a diverging
rollout reaches such angles, and the simulator rejects a step to a state that is not finite
(``dajax.simulation.rollouts``). The derivative is written by hand, ``(cos x dx, -sin x dx)``.

Other dtypes (float32 and below) keep ``jnp.sin`` and ``jnp.cos``: the split of ``pi/2`` and
the polynomials here are float64's.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

# pi/2 as three 33-bit parts and a tail (fdlibm's pio2_1, pio2_2, pio2_3, pio2_3t): k * part
# is exact for the first three while |k| < 2^20
_PIO2 = (
    1.57079632673412561417e00,
    6.07710050630396597660e-11,
    2.02226624871116645580e-21,
    8.47842766036889956997e-32,
)
_TWO_OVER_PI = 6.36619772367581382433e-01
#: Largest |x| [rad] that ``sincos`` reduces exactly (|k| < 2^20); NaN beyond
LIMIT = 2.0**20 * 1.5
# fdlibm's __kernel_sin: sin r = r + r^3 (S1 + z S2 + ... + z^5 S6), z = r^2
_SIN = (
    -1.66666666666666324348e-01,
    8.33333333332248946124e-03,
    -1.98412698298579493134e-04,
    2.75573137070700676789e-06,
    -2.50507602534068634195e-08,
    1.58969099521155010221e-10,
)
# fdlibm's __kernel_cos: cos r = 1 - z/2 + z^2 (C1 + z C2 + ... + z^5 C6)
_COS = (
    4.16666666666666019037e-02,
    -1.38888888888741095749e-03,
    2.48015872894767294178e-05,
    -2.75573143513906633035e-07,
    2.08757232129817482790e-09,
    -1.13596475577881948265e-11,
)


def _horner(z: jax.Array, coefficients) -> jax.Array:
    """``c_0 + c_1 z + c_2 z^2 + ...`` of ``coefficients`` ``(c_0, c_1, ...)``, by Horner's rule."""
    acc = jnp.full_like(z, coefficients[-1])
    for c in coefficients[-2::-1]:
        acc = acc * z + c
    return acc


@jax.jit
def _sincos64(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    # (jitted: traced once per shape, and lowered once per program, however often the field
    # calls it, which keeps the tracing and compile time of a rollout's programs down)
    k = jnp.round(x * _TWO_OVER_PI)
    reducible = jnp.abs(x) <= LIMIT
    r = (((x - k * _PIO2[0]) - k * _PIO2[1]) - k * _PIO2[2]) - k * _PIO2[3]
    r = jnp.where(reducible, r, jnp.nan)
    z = r * r
    s = r + r * z * _horner(z, _SIN)
    c = (1.0 - 0.5 * z) + z * z * _horner(z, _COS)
    # quadrant k mod 4 (0 where x is not reducible: r is NaN there, and so are both results)
    quadrant = jnp.where(reducible, k, 0.0).astype(jnp.int32) & 3
    odd = (quadrant & 1) == 1
    sin = jnp.where(odd, c, s)
    cos = jnp.where(odd, s, c)
    sin = jnp.where(quadrant >= 2, -sin, sin)
    cos = jnp.where((quadrant == 1) | (quadrant == 2), -cos, cos)
    return sin, cos


@jax.custom_jvp
def sincos(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The sine and cosine of ``x``, elementwise; see the module's docstring.

    Args:
        x: angles, any shape, rad.

    Returns:
        ``(sin x, cos x)``, each shaped as ``x``; NaN where ``|x| > LIMIT``.
    """
    x = jnp.asarray(x)
    if x.dtype == jnp.float64:
        return _sincos64(x)
    return jnp.sin(x), jnp.cos(x)


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    sin, cos = sincos(x)
    return (sin, cos), (cos * dx, -sin * dx)


def sin(x: jax.Array) -> jax.Array:
    """The sine of ``x``, elementwise: ``sincos``'s first half.

    Args:
        x: angles, any shape, rad.

    Returns:
        ``sin x``, shaped as ``x``.
    """
    return sincos(x)[0]


def cos(x: jax.Array) -> jax.Array:
    """The cosine of ``x``, elementwise: ``sincos``'s second half.

    Args:
        x: angles, any shape, rad.

    Returns:
        ``cos x``, shaped as ``x``.
    """
    return sincos(x)[1]
