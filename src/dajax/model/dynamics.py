"""Rigid-body dynamics of the two arms in closed form (model.md section 4), and the contact.

Every function takes a [`DualArm`][dajax.DualArm] and joint states of shape (3,), and
returns joint-space quantities: ``H q'' + bias = tau + (contact term)`` with
``bias = C(q, q') q' + g(q)``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core._linalg import mm, mv
from ..core._trig import cos, sin, sincos
from .kinematics import end_pose, pose_jacobian, pose_jdot_qdot
from .system import Arm, DualArm


@jax.custom_jvp
def _angle_differences(theta: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``cos`` and ``sin`` of ``theta_i - theta_j``, shape (n, n) each, from the n(n-1)/2
    distinct pairs only (the cosines are symmetric with a unit diagonal, the sines
    antisymmetric with a zero one), fewer than the full matrix's (docs/performance.md)."""
    n = theta.shape[0]
    i, j = np.triu_indices(n, 1)
    # (entry (i, j) takes position pick[i, j] of [1, cos] and [0, sin], times sign[i, j])
    pick = np.zeros((n, n), int)
    pick[i, j] = pick[j, i] = np.arange(1, i.size + 1)
    sign = np.zeros((n, n))
    sign[i, j], sign[j, i] = 1.0, -1.0
    d = theta[i] - theta[j]
    sin_d, cos_d = sincos(d)
    cos_full = jnp.concatenate([jnp.ones((1,), theta.dtype), cos_d])[pick]
    sin_full = jnp.concatenate([jnp.zeros((1,), theta.dtype), sin_d])[pick] * sign
    return cos_full, sin_full


@_angle_differences.defjvp
def _angle_differences_jvp(primals, tangents):
    """The derivative written on the full (n, n) differences: the pairs' indexing stays in
    the primal, so reverse mode transposes products and broadcasts, never a scatter."""
    (theta,), (theta_dot,) = primals, tangents
    cos_d, sin_d = _angle_differences(theta)
    rate = theta_dot[:, None] - theta_dot[None, :]
    return (cos_d, sin_d), (-sin_d * rate, cos_d * rate)


def _levers(lengths: jax.Array) -> jax.Array:
    """``A`` (n, n) of a chain of n links: link i's centre is ``sum_j A_ij u(theta_j)``, with
    ``A_ij = l_j`` for j < i and ``A_ii = l_i / 2``."""
    n = lengths.shape[0]
    idx = jnp.arange(n)
    return jnp.where(idx[:, None] > idx[None, :], lengths[None, :], 0.0) + jnp.diag(lengths / 2)


def _chain_terms(A, masses, inertias, theta, thetad, gravity):
    """Mass matrix ``M``, velocity term ``c`` and gravity ``g`` in absolute angles ``theta``
    (n,) of a chain of bodies: body i is a point mass ``masses[i]`` at ``sum_j A_ij
    u(theta_j)`` (``A``: (bodies, n)), and angle j carries the rotational inertia
    ``inertias[j]`` (of every body that turns with it). Shapes: (n, n), (n,), (n,).
    """
    B = mm(A.T, masses[:, None] * A)
    cos_d, sin_d = _angle_differences(theta)
    M = B * cos_d + jnp.diag(inertias)
    c = mv(B * sin_d, thetad**2)
    g = gravity * cos(theta) * mv(A.T, masses)
    return M, c, g


def _joint_space(A, masses, inertias, q, qd, gravity):
    """Chain terms mapped through ``theta = cumsum(q)`` to ``(H, bias)`` in joints (3,)."""
    T = jnp.tril(jnp.ones((3, 3), q.dtype))
    M, c, g = _chain_terms(A, masses, inertias, mv(T, q), mv(T, qd), gravity)
    return mm(T.T, mm(M, T)), mv(T.T, c + g)


def follower_dynamics(system: DualArm, q_a: jax.Array, qd_a: jax.Array):
    """The follower's (arm a's) mass matrix and bias: ``H q'' + bias = tau + (contact term)``.

    Args:
        system: the system.
        q_a: the follower's joint angles, shape (3,), rad.
        qd_a: the follower's joint rates, shape (3,), rad/s.

    Returns:
        ``(H, bias)``: the mass matrix, shape (3, 3), kg m^2, and ``C(q, q') q' + g(q)``,
        shape (3,), N m.
    """
    arm = system.follower
    return _joint_space(_levers(arm.lengths), arm.masses, arm.inertias, q_a, qd_a, system.gravity)


def leader_dynamics(system: DualArm, q_b: jax.Array, qd_b: jax.Array):
    """The mass matrix and bias of the leader with the welded payload (paper eq. 9).

    The payload is rigid with link 3: a fourth body, its centre at
    ``l_1 u(theta_1) + l_2 u(theta_2) + (l_3 + L_o / 2) u(theta_3)``, whose rotational inertia
    turns with link 3's. This is the 4-link chain with its last joint locked at 0
    (docs/model.md 3.2).

    Args:
        system: the system.
        q_b: the leader's joint angles, shape (3,), rad.
        qd_b: the leader's joint rates, shape (3,), rad/s.

    Returns:
        ``(H_star, bias)``: the mass matrix, shape (3, 3), kg m^2, and
        ``C(q, q') q' + g(q)``, shape (3,), N m.
    """
    arm, obj = system.leader, system.payload
    payload_row = _leader_with(arm, obj.length / 2)  # (l_1, l_2, l_3 + L_o / 2)
    A = jnp.concatenate([_levers(arm.lengths), payload_row[None]])
    masses = jnp.concatenate([arm.masses, obj.mass[None]])
    inertias = arm.inertias.at[2].add(obj.inertia)
    return _joint_space(A, masses, inertias, q_b, qd_b, system.gravity)


def _leader_with(arm: Arm, extra: jax.Array) -> jax.Array:
    """The leader's link lengths with ``extra`` added to the last one."""
    return arm.lengths.at[2].add(extra)


def contact_pose(system: DualArm, q_b: jax.Array) -> jax.Array:
    """The pose of the payload's far end, ``x_c = (p_b + L_o u(theta_b3), theta_b3 + pi)``.

    Args:
        system: the system.
        q_b: the leader's joint angles, shape (3,), rad.

    Returns:
        ``(px, py, phi)``, shape (3,), (m, m, rad).
    """
    lengths = _leader_with(system.leader, system.payload.length)
    return end_pose(lengths, system.leader.base, q_b) + jnp.array([0.0, 0.0, jnp.pi], q_b.dtype)


def contact_jacobian(system: DualArm, q_b: jax.Array) -> jax.Array:
    """The contact Jacobian ``J_c = d x_c / d q_b`` of the payload's far end.

    Args:
        system: the system.
        q_b: the leader's joint angles, shape (3,), rad.

    Returns:
        ``J_c``, shape (3, 3): rows (px, py, phi), columns the joints; m/rad, m/rad, 1.
    """
    return pose_jacobian(_leader_with(system.leader, system.payload.length), q_b)


def contact_jdot_qdot(system: DualArm, q_b: jax.Array, qd_b: jax.Array) -> jax.Array:
    """The velocity-product term ``J_c' q_b'`` of the payload's far end.

    Args:
        system: the system.
        q_b: the leader's joint angles, shape (3,), rad.
        qd_b: the leader's joint rates, shape (3,), rad/s.

    Returns:
        ``J_c' q_b'``, shape (3,), (m/s^2, m/s^2, rad/s^2).
    """
    return pose_jdot_qdot(_leader_with(system.leader, system.payload.length), q_b, qd_b)


def object_pose(system: DualArm, q_b: jax.Array) -> jax.Array:
    """The pose of the payload's centre, ``(p_b + (L_o/2) u(theta_b3), theta_b3)``.

    Args:
        system: the system.
        q_b: the leader's joint angles, shape (3,), rad.

    Returns:
        ``(px, py, phi)``, shape (3,), (m, m, rad).
    """
    lengths = _leader_with(system.leader, system.payload.length / 2)
    return end_pose(lengths, system.leader.base, q_b)


def wrap_angle(a: jax.Array) -> jax.Array:
    """Wrap an angle into (-pi, pi].

    Args:
        a: angles, any shape, rad.

    Returns:
        The wrapped angles, shaped as ``a``, rad.
    """
    sin_a, cos_a = sincos(a)
    return jnp.arctan2(sin_a, cos_a)


def contact_offset(system: DualArm, q_a: jax.Array, q_b: jax.Array) -> jax.Array:
    """The contact offset ``x_a - x_c``: the follower's end pose less the payload's far end.

    Args:
        system: the system.
        q_a: the follower's joint angles, shape (3,), rad.
        q_b: the leader's joint angles, shape (3,), rad.

    Returns:
        The offset, shape (3,), (m, m, rad), the angle wrapped into (-pi, pi].
    """
    d = end_pose(system.follower.lengths, system.follower.base, q_a) - contact_pose(system, q_b)
    return d.at[2].set(wrap_angle(d[2]))


def contact_wrench(system: DualArm, q_a: jax.Array, q_b: jax.Array) -> jax.Array:
    """The wrench the follower applies to the payload, ``w = K_pp (x_a - x_c)``.

    Args:
        system: the system.
        q_a: the follower's joint angles, shape (3,), rad.
        q_b: the leader's joint angles, shape (3,), rad.

    Returns:
        ``(fx, fy, m)``, shape (3,), (N, N, N m).
    """
    return system.K_pp * contact_offset(system, q_a, q_b)


class StateTerms(NamedTuple):
    """What the plant and the controllers read of a model at one state.

    Attributes:
        H_a: the follower's mass matrix ([`follower_dynamics`][dajax.follower_dynamics]),
            shape (3, 3), kg m^2.
        b_a: the follower's bias, shape (3,), N m.
        J_a: the follower's pose Jacobian, shape (3, 3).
        Jd_a: ``J_a' q_a'``, shape (3,), (m/s^2, m/s^2, rad/s^2).
        H_b: the leader's mass matrix with the payload ([`leader_dynamics`][dajax.leader_dynamics]),
            shape (3, 3), kg m^2.
        b_b: the leader's bias, shape (3,), N m.
        J_c: the contact Jacobian ([`contact_jacobian`][dajax.contact_jacobian]), shape (3, 3).
        Jd_c: ``J_c' q_b'``, shape (3,), (m/s^2, m/s^2, rad/s^2).
        dx: the contact offset ``x_a - x_c`` ([`contact_offset`][dajax.contact_offset]), shape (3,),
            (m, m, rad); ``K_pp dx`` is the wrench.
    """

    H_a: jax.Array
    b_a: jax.Array
    J_a: jax.Array
    Jd_a: jax.Array
    H_b: jax.Array
    b_b: jax.Array
    J_c: jax.Array
    Jd_c: jax.Array
    dx: jax.Array


def state_terms(system: DualArm, q_a, qd_a, q_b, qd_b) -> StateTerms:
    """The ``StateTerms`` of ``system`` at one state.

    Computed once per field evaluation for the plant and the controllers alike, they give
    reverse mode one chain to transpose instead of one per caller.

    Args:
        system: the system.
        q_a: the follower's joint angles, shape (3,), rad.
        qd_a: the follower's joint rates, shape (3,), rad/s.
        q_b: the leader's joint angles, shape (3,), rad.
        qd_b: the leader's joint rates, shape (3,), rad/s.

    Returns:
        The StateTerms.
    """
    H_a, b_a = follower_dynamics(system, q_a, qd_a)
    H_b, b_b = leader_dynamics(system, q_b, qd_b)
    lengths = system.follower.lengths
    return StateTerms(
        H_a,
        b_a,
        pose_jacobian(lengths, q_a),
        pose_jdot_qdot(lengths, q_a, qd_a),
        H_b,
        b_b,
        contact_jacobian(system, q_b),
        contact_jdot_qdot(system, q_b, qd_b),
        contact_offset(system, q_a, q_b),
    )


def total_energy(system: DualArm, q_a, qd_a, q_b, qd_b) -> jax.Array:
    """The total energy of both arms and the payload: kinetic, gravitational and spring.

    Args:
        system: the system.
        q_a: the follower's joint angles, shape (3,), rad.
        qd_a: the follower's joint rates, shape (3,), rad/s.
        q_b: the leader's joint angles, shape (3,), rad.
        qd_b: the leader's joint rates, shape (3,), rad/s.

    Returns:
        The energy, scalar, J.
    """
    H_a, _ = follower_dynamics(system, q_a, qd_a)
    H_b, _ = leader_dynamics(system, q_b, qd_b)
    kinetic = 0.5 * (qd_a @ H_a @ qd_a + qd_b @ H_b @ qd_b)
    potential = system.gravity * (
        _mass_heights(system.follower, q_a)
        + _mass_heights(system.leader, q_b)
        + system.payload.mass * object_pose(system, q_b)[1]
    )
    d = contact_offset(system, q_a, q_b)
    return kinetic + potential + 0.5 * d @ (system.K_pp * d)


def _mass_heights(arm: Arm, q: jax.Array) -> jax.Array:
    """Sum of m_i * y_i over the arm's link centres [kg m]."""
    rise = arm.lengths * sin(jnp.cumsum(q))
    y_centre = arm.base[1] + jnp.cumsum(rise) - 0.5 * rise
    return arm.masses @ y_centre


def coriolis_matrix(dynamics, system: DualArm, q: jax.Array, qd: jax.Array) -> jax.Array:
    """The Coriolis matrix ``C(q, q')`` from the Christoffel symbols of ``H``, by autodiff.

    With this ``C``, ``H' - 2 C`` is skew-symmetric. Meant for checks, not for the hot path.

    Args:
        dynamics: [`leader_dynamics`][dajax.leader_dynamics] or
            [`follower_dynamics`][dajax.follower_dynamics].
        system: the system.
        q: the arm's joint angles, shape (3,), rad.
        qd: the arm's joint rates, shape (3,), rad/s.

    Returns:
        ``C``, shape (3, 3), kg m^2/s.
    """
    dH = jax.jacfwd(lambda x: dynamics(system, x, qd)[0])(q)  # dH[i, j, k] = dH_ij / dq_k
    christoffel = 0.5 * (dH + jnp.einsum("ikj->ijk", dH) - jnp.einsum("jki->ijk", dH))
    return christoffel @ qd
