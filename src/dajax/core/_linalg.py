"""Small dense linear algebra for the hot loop: closed-form 3x3 solves, and products written
as broadcast-multiply-and-sum.

On a CPU each ``dot`` is its own kernel, while elementwise products and reductions fuse with
their neighbours; at 3x3 the kernel count, not the arithmetic, sets the speed of a rollout,
so the simulator's products go through ``mv``, ``mm`` and
``vdot`` rather than ``@``. All accept leading batch dimensions."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def vdot(a: jax.Array, b: jax.Array) -> jax.Array:
    """``a . b`` over the last axis, with leading batch dimensions.

    Args:
        a: shape (..., n).
        b: shape (..., n).

    Returns:
        ``a . b``, shape (...).
    """
    return jnp.sum(a * b, axis=-1)


def mv(a: jax.Array, x: jax.Array) -> jax.Array:
    """Matrix-vector product ``a x``, with leading batch dimensions.

    Args:
        a: shape (..., m, n).
        x: shape (..., n).

    Returns:
        ``a x``, shape (..., m).
    """
    return jnp.sum(a * x[..., None, :], axis=-1)


def mm(a: jax.Array, b: jax.Array) -> jax.Array:
    """Matrix product ``a b``, with leading batch dimensions.

    Args:
        a: shape (..., m, k).
        b: shape (..., k, n).

    Returns:
        ``a b``, shape (..., m, n).
    """
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def det3(a: jax.Array) -> jax.Array:
    """The determinant of a 3x3 matrix.

    Args:
        a: shape (3, 3).

    Returns:
        ``det a``, scalar.
    """
    return (
        a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
        - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
        + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0])
    )


def _inverse_times_det(a: jax.Array):
    """``(det(a) a^-1, det(a))`` of a (3, 3) matrix: the cofactors' rows, and ``det``."""
    cof = jnp.stack(
        [
            jnp.cross(a[:, 1], a[:, 2]),
            jnp.cross(a[:, 2], a[:, 0]),
            jnp.cross(a[:, 0], a[:, 1]),
        ]
    )
    return cof, vdot(a[:, 0], cof[0])


@jax.custom_jvp
def solve3(a: jax.Array, b: jax.Array) -> jax.Array:
    """Solve ``a x = b`` for a (3, 3) matrix ``a`` and a (3,) vector ``b`` by Cramer's rule.

    Its derivative is written by hand: ``dx = a^-1 (db - da x)``, with the cofactors that the
    value computed, rather than the derivative of the cofactors themselves (half the work
    per tangent).

    Args:
        a: shape (3, 3), invertible.
        b: shape (3,).

    Returns:
        ``x``, shape (3,).
    """
    cof, det = _inverse_times_det(a)
    return mv(cof, b) / det


@solve3.defjvp
def _solve3_jvp(primals, tangents):
    (a, b), (da, db) = primals, tangents
    cof, det = _inverse_times_det(a)
    x = mv(cof, b) / det
    return x, mv(cof, db - mv(da, x)) / det
