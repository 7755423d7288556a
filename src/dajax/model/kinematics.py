"""Planar chain kinematics: poses (px, py, phi), Jacobians and inverse kinematics.

Angles are relative joint angles ``q``, counter-clockwise positive, the first from +x.
Absolute link angles are ``theta = cumsum(q)``. Shapes: ``q`` (n,), lengths (n,), base (2,).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core._linalg import vdot
from ..core._trig import sincos

#: |cos q2| may exceed 1 by this much (rounding) before a pose counts as unreachable.
REACH_TOLERANCE = 1e-12


def end_pose(lengths: jax.Array, base: jax.Array, q: jax.Array) -> jax.Array:
    """The pose of a chain's end point.

    Args:
        lengths: link lengths, shape (n,), m.
        base: position of joint 1, shape (2,), m.
        q: relative joint angles, shape (n,), rad.

    Returns:
        ``(px, py, phi)``, shape (3,), (m, m, rad).
    """
    theta = jnp.cumsum(q)
    sin, cos = sincos(theta)
    p = base + jnp.stack([vdot(lengths, cos), vdot(lengths, sin)])
    return jnp.concatenate([p, theta[-1:]])


def joint_positions(lengths: jax.Array, base: jax.Array, q: jax.Array) -> jax.Array:
    """The positions of a chain's base, of each joint after it and of its end point.

    For a 3R arm: the base (joint 1), joints 2 and 3, and the tip. The last row is the
    position part of ``end_pose``.

    Args:
        lengths: link lengths, shape (n,), m.
        base: position of joint 1, shape (2,), m.
        q: relative joint angles, shape (n,), rad.

    Returns:
        The positions in order along the chain, shape (n + 1, 2), m.
    """
    sin, cos = sincos(jnp.cumsum(q))
    links = lengths[:, None] * jnp.stack([cos, sin], axis=1)
    return base + jnp.concatenate([jnp.zeros_like(links[:1]), jnp.cumsum(links, axis=0)])


def pose_jacobian(lengths: jax.Array, q: jax.Array) -> jax.Array:
    """The Jacobian of a chain's end pose with respect to its joint angles.

    Args:
        lengths: link lengths, shape (n,), m.
        q: relative joint angles, shape (n,), rad.

    Returns:
        ``d(px, py, phi)/dq``, shape (3, n), (m/rad, m/rad, 1); column k sums the links from
        k outwards.
    """
    sin, cos = sincos(jnp.cumsum(q))
    tail_x = jnp.cumsum((lengths * cos)[::-1])[::-1]
    tail_y = jnp.cumsum((lengths * sin)[::-1])[::-1]
    return jnp.stack([-tail_y, tail_x, jnp.ones_like(q)])


def pose_jdot_qdot(lengths: jax.Array, q: jax.Array, qd: jax.Array) -> jax.Array:
    """The velocity-product term ``J'(q, qd) qd`` of a chain's end pose.

    Args:
        lengths: link lengths, shape (n,), m.
        q: relative joint angles, shape (n,), rad.
        qd: joint rates, shape (n,), rad/s.

    Returns:
        ``J' qd``, shape (3,), (m/s^2, m/s^2, rad/s^2).
    """
    sin, cos = sincos(jnp.cumsum(q))
    centripetal = lengths * jnp.cumsum(qd) ** 2
    return jnp.stack(
        [
            -vdot(centripetal, cos),
            -vdot(centripetal, sin),
            jnp.zeros((), q.dtype),
        ]
    )


def elbow_up_sign(wrist: jax.Array) -> jax.Array:
    """The sign of q2 that puts the elbow above the line from the base to the wrist.

    Args:
        wrist: the wrist's position relative to the base, shape (2,), m.

    Returns:
        -1.0 when reaching right (``wrist[0] >= 0``), +1.0 when reaching left; scalar.
    """
    return jnp.where(wrist[0] >= 0, -1.0, 1.0)


def inverse_kinematics(lengths: jax.Array, base: jax.Array, pose: jax.Array):
    """The elbow-up joint angles of a 3R arm for an end pose.

    Pure and traceable; ``solve_pose`` is the checked, eager version.

    Args:
        lengths: link lengths, shape (3,), m.
        base: position of joint 1, shape (2,), m.
        pose: the end pose ``(px, py, phi)``, shape (3,), (m, m, rad).

    Returns:
        ``(q, reach)``: joint angles, shape (3,), rad, and ``reach = |cos q2|``, scalar; a
        pose with ``reach > 1 + REACH_TOLERANCE`` is out of reach, and ``q`` is then no
        solution.
    """
    l1, l2, l3 = lengths[0], lengths[1], lengths[2]
    phi = pose[2]
    sin_phi, cos_phi = sincos(phi)
    wrist = pose[:2] - l3 * jnp.stack([cos_phi, sin_phi]) - base
    r2 = wrist @ wrist
    c2 = (r2 - l1**2 - l2**2) / (2.0 * l1 * l2)
    q2 = elbow_up_sign(wrist) * jnp.arccos(jnp.clip(c2, -1.0, 1.0))
    sin_q2, cos_q2 = sincos(q2)
    q1 = jnp.arctan2(wrist[1], wrist[0]) - jnp.arctan2(l2 * sin_q2, l1 + l2 * cos_q2)
    return jnp.stack([q1, q2, phi - q1 - q2]), jnp.abs(c2)


def solve_pose(lengths, base, pose, what: str = "pose") -> jax.Array:
    """The elbow-up joint angles of a 3R arm for an end pose, checked to be in reach.

    Args:
        lengths: link lengths, shape (3,), m.
        base: position of joint 1, shape (2,), m.
        pose: the end pose ``(px, py, phi)``, shape (3,), (m, m, rad); concrete.
        what: what the pose is called in the error message.

    Returns:
        The joint angles, shape (3,), rad.

    Raises:
        ValueError: if the pose is out of reach.
    """
    q, reach = inverse_kinematics(lengths, base, pose)
    if float(reach) > 1.0 + REACH_TOLERANCE:
        raise ValueError(
            f"{what} {[round(float(v), 6) for v in pose]} is out of reach of the arm with base "
            f"{[float(v) for v in base]} and lengths {[float(v) for v in lengths]} "
            f"(|cos q2| = {float(reach):.6g} > 1)"
        )
    return q
