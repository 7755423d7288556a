"""Closed-form 3x3 linear algebra (cheaper than LAPACK calls inside a scan, and vmap-friendly)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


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
    return cof @ b / jnp.dot(a[:, 0], cof[0])
