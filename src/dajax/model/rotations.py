"""Rotations in 3-D: quaternions, rotation vectors (SO(3)'s exponential and log maps),
roll-pitch-yaw, and the orientation error that a controller on SE(3) feeds back.

Every function is pure JAX, differentiable everywhere it is defined (the small-angle and
half-turn cases included), and keeps the dtype of its input. Conventions:

- a quaternion is ``(w, x, y, z)``, MuJoCo's order; it need not be normalised;
- a rotation vector is ``theta * axis`` [rad], ``theta`` in ``[0, pi]``;
- roll-pitch-yaw ``(r, p, y)`` [rad] is ``R = Rz(y) Ry(p) Rx(r)``, URDF's convention;
- the orientation error of ``R`` against ``R_d`` is ``log(R_d R^T)``, in the world frame:
  the rotation vector that turns the current frame into the desired one (not a difference
  of Euler angles, which is not a rotation).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

#: Below this angle [rad] the maps use their Taylor series (the closed forms divide 0 by 0).
SMALL_ANGLE = 1e-4


def skew(v: jax.Array) -> jax.Array:
    """The cross-product matrix of ``v``: ``skew(v) @ u == cross(v, u)``.

    Args:
        v: a vector, shape (3,).

    Returns:
        The skew-symmetric matrix, shape (3, 3).
    """
    x, y, z = v[0], v[1], v[2]
    zero = jnp.zeros_like(x)
    return jnp.stack([jnp.stack([zero, -z, y]), jnp.stack([z, zero, -x]), jnp.stack([-y, x, zero])])


def quat_to_matrix(q: jax.Array) -> jax.Array:
    """The rotation matrix of a quaternion.

    Args:
        q: ``(w, x, y, z)``, shape (4,), any nonzero length.

    Returns:
        The rotation matrix, shape (3, 3).
    """
    w, x, y, z = q / jnp.linalg.norm(q)
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
        ]
    )


def _safe_angle(v: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(theta, small)``: the norm of ``v`` and whether it is below ``SMALL_ANGLE``, with a
    theta whose derivative stays finite at 0 (the closed forms only see it when not small)."""
    squared = jnp.sum(v * v)
    small = squared < SMALL_ANGLE**2
    theta = jnp.sqrt(jnp.where(small, 1.0, squared))
    return theta, small


def exp_map(v: jax.Array) -> jax.Array:
    """The rotation matrix of a rotation vector (Rodrigues' formula).

    Args:
        v: ``theta * axis`` [rad], shape (3,).

    Returns:
        The rotation matrix, shape (3, 3).
    """
    theta, small = _safe_angle(v)
    t2 = jnp.sum(v * v)
    a = jnp.where(small, 1 - t2 / 6 + t2 * t2 / 120, jnp.sin(theta) / theta)
    b = jnp.where(small, 0.5 - t2 / 24 + t2 * t2 / 720, (1 - jnp.cos(theta)) / theta**2)
    k = skew(v)
    return jnp.eye(3, dtype=v.dtype) + a * k + b * (k @ k)


def log_map(R: jax.Array) -> jax.Array:
    """The rotation vector of a rotation matrix: the inverse of ``exp_map``.

    Near a half turn, where ``sin theta`` vanishes, the axis comes from the symmetric part
    of ``R`` instead (its column of largest diagonal), signed by the skew part.

    Args:
        R: a rotation matrix, shape (3, 3).

    Returns:
        ``theta * axis`` [rad] with ``theta`` in ``[0, pi]``, shape (3,).
    """
    w = 0.5 * jnp.stack([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # sin * axis
    cos = jnp.clip(0.5 * (jnp.trace(R) - 1), -1.0, 1.0)
    sin_sq = jnp.sum(w * w)
    small = (sin_sq < SMALL_ANGLE**2) & (cos > 0)
    near_pi = cos < -0.9  # (theta > 2.69 rad, where theta / sin theta loses digits)
    sin = jnp.sqrt(jnp.where(small | near_pi, 1.0, sin_sq))  # (only read where neither)
    generic = w * jnp.where(small, 1 + sin_sq / 6, jnp.arctan2(sin, cos) / sin)
    # The half turn: (R + R^T) / 2 - cos I = (1 - cos) a a^T; its column of largest
    # diagonal is a multiple of the axis a, signed so that a . w >= 0.
    s = (R + R.T) / 2 - cos * jnp.eye(3, dtype=R.dtype)
    column = s[:, jnp.argmax(jnp.diagonal(s))]
    axis = column / jnp.sqrt(jnp.maximum(jnp.sum(column * column), jnp.finfo(R.dtype).tiny))
    axis = jnp.where(jnp.dot(axis, w) < 0, -axis, axis)
    sin_pi = jnp.sqrt(jnp.where(near_pi, sin_sq, 0.0) + jnp.finfo(R.dtype).tiny)
    return jnp.where(near_pi, jnp.arctan2(sin_pi, cos) * axis, generic)


def rpy_to_matrix(rpy: jax.Array) -> jax.Array:
    """The rotation matrix of roll, pitch and yaw: ``Rz(yaw) Ry(pitch) Rx(roll)``.

    Args:
        rpy: ``(roll, pitch, yaw)`` [rad], shape (3,).

    Returns:
        The rotation matrix, shape (3, 3).
    """
    (cr, cp, cy), (sr, sp, sy) = jnp.cos(rpy), jnp.sin(rpy)
    return jnp.stack(
        [
            jnp.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr]),
            jnp.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr]),
            jnp.stack([-sp, cp * sr, cp * cr]),
        ]
    )


def orientation_error(R: jax.Array, R_desired: jax.Array) -> jax.Array:
    """The rotation vector that turns ``R`` into ``R_desired``, in the world frame.

    Args:
        R: the current orientation, shape (3, 3).
        R_desired: the desired one, shape (3, 3).

    Returns:
        ``log(R_desired R^T)`` [rad], shape (3,): zero when they agree.
    """
    return log_map(R_desired @ R.T)
