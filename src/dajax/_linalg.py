"""Small dense linear algebra for the hot loop: closed-form 3x3 solves, and products written
as broadcast-multiply-and-sum.

On a CPU each ``dot`` is its own kernel, while elementwise products and reductions fuse with
their neighbours; at 3x3 the kernel count, not the arithmetic, sets the speed of a rollout
(benchmarks/run.py), so the simulator's products go through :func:`mv`, :func:`mm` and
:func:`vdot` rather than ``@``. All accept leading batch dimensions."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def vdot(a: jax.Array, b: jax.Array) -> jax.Array:
    """``a . b`` over the last axis: (..., n), (..., n) -> (...)."""
    return jnp.sum(a * b, axis=-1)


def mv(a: jax.Array, x: jax.Array) -> jax.Array:
    """Matrix-vector product ``a x``: (..., m, n), (..., n) -> (..., m)."""
    return jnp.sum(a * x[..., None, :], axis=-1)


def mm(a: jax.Array, b: jax.Array) -> jax.Array:
    """Matrix product ``a b``: (..., m, k), (..., k, n) -> (..., m, n)."""
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def det3(a: jax.Array) -> jax.Array:
    """Determinant of a (3, 3) matrix."""
    return (
        a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
        - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
        + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0])
    )


def solve3(a: jax.Array, b: jax.Array) -> jax.Array:
    """Solve ``a x = b`` for a (3, 3) matrix ``a`` and a (3,) vector ``b`` by Cramer's rule."""
    cof = jnp.stack(
        [
            jnp.cross(a[:, 1], a[:, 2]),
            jnp.cross(a[:, 2], a[:, 0]),
            jnp.cross(a[:, 0], a[:, 1]),
        ]
    )  # rows of the inverse times det
    return mv(cof, b) / vdot(a[:, 0], cof[0])
