"""The controllers of a loaded system in its task space: the paper's laws for any two arms.

The follower's two schemes and their variants, as in ``dajax.model.controllers`` but with
the task-space Jacobians of a ``LoadedSystem`` (3 axes in the plane, 6 in SE(3)) in place
of the planar closed forms, and the leader's computed torque, in joint space (the paper's,
for an arm with as many joints as task axes) or on its tool's pose error (any arm).

An arm with more joints than task axes is redundant: a task acceleration ``a`` is met by
``q'' = Jbar a + N z``, with ``Jbar = M^-1 J^T (J M^-1 J^T)^-1`` (the inverse that is
consistent with the arm's inertia), ``N = I - Jbar J`` its null space, and ``z`` a posture
PD, ``-k_p (q - q_posture) - k_d q'``, which keeps the spare joints near a posture and the
arm away from singular poses. With as many joints as axes ``Jbar = J^-1``, ``N = 0`` and the
laws are the closed forms' (tests/test_task_control.py).

Gains are duck-typed here: any pytree with ``K_pb``, ``K_db``, ``K_pf``, ``K_df``, each of
shape (n_task,): a [`Gains`][dajax.Gains] in the plane, a ``TaskGains`` in SE(3).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .loaded_system import LoadedSystem, contact_offset, task_jacobian
from .rigid_body import bias_forces, kinematics, mass_matrix


class TaskTerms(NamedTuple):
    """What the controllers read of a loaded system at one state, per arm.

    Attributes:
        M_a: the follower's mass matrix, shape (nf, nf), kg m^2.
        b_a: its bias, shape (nf,), N m.
        J_a: its tool's task Jacobian, shape (n, nf).
        Jd_a: ``J_a' q_a'``, shape (n,).
        M_b: the leader's mass matrix, object included, shape (nl, nl), kg m^2.
        b_b: its bias, shape (nl,), N m.
        J_b: its tool's task Jacobian, shape (n, nl).
        Jd_b: ``J_b' q_b'``, shape (n,).
        J_c: the contact frame's task Jacobian, shape (n, nl).
        Jd_c: ``J_c' q_b'``, shape (n,).
        e: the follower tool's offset from the contact frame, shape (n,) (m, rad).
    """

    M_a: jax.Array
    b_a: jax.Array
    J_a: jax.Array
    Jd_a: jax.Array
    M_b: jax.Array
    b_b: jax.Array
    J_b: jax.Array
    Jd_b: jax.Array
    J_c: jax.Array
    Jd_c: jax.Array
    e: jax.Array


def task_terms(system: LoadedSystem, q: jax.Array, qd: jax.Array) -> TaskTerms:
    """The ``TaskTerms`` at the joint angles and rates of the whole model.

    Args:
        system: the system.
        q: every joint angle, shape (nv,), rad.
        qd: every joint rate, shape (nv,), rad/s.

    Returns:
        The ``TaskTerms``.
    """
    F, L = np.asarray(system.follower_dofs), np.asarray(system.leader_dofs)

    def jacobians(y):
        kin = kinematics(system.tree, y)
        return jnp.stack([task_jacobian(system, kin, which) for which in range(3)]), kin

    (J, kin), (J_rate, _) = jax.jvp(jacobians, (q,), (qd,))  # (J' = dJ/dq . q')
    Jd = J_rate @ qd  # (3, n): J' q' of the follower's tool, the leader's, the contact's
    M, bias = mass_matrix(system.tree, kin), bias_forces(system.tree, kin, qd)
    return TaskTerms(
        M_a=M[jnp.ix_(F, F)],
        b_a=bias[F],
        J_a=J[0][:, F],
        Jd_a=Jd[0],
        M_b=M[jnp.ix_(L, L)],
        b_b=bias[L],
        J_b=J[1][:, L],
        Jd_b=Jd[1],
        J_c=J[2][:, L],
        Jd_c=Jd[2],
        e=contact_offset(system, kin),
    )


class TaskGains(NamedTuple):
    """The four gain diagonals of a loaded system's controllers, unchecked (until
    [`Gains`][dajax.Gains] takes six axes).

    Attributes:
        K_pb: the leader's proportional gains, per joint (joint-space law) or per task axis
            (pose law), 1/s^2.
        K_db: its derivative gains, same shape, 1/s.
        K_pf: the follower's proportional gains, shape (n_task,).
        K_df: its derivative gains, shape (n_task,).
    """

    K_pb: jax.Array
    K_db: jax.Array
    K_pf: jax.Array
    K_df: jax.Array


class Posture(NamedTuple):
    """The null-space posture PD of a redundant arm (no effect on a square one).

    Attributes:
        q: the posture, shape (joints,), rad.
        k_p: its stiffness, scalar or shape (joints,), 1/s^2.
        k_d: its damping, scalar or shape (joints,), 1/s.
    """

    q: jax.Array
    k_p: jax.Array
    k_d: jax.Array


def task_inverse(M: jax.Array, J: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The inertia-consistent inverse of a task Jacobian, and its null-space projector.

    Args:
        M: the arm's mass matrix, shape (k, k).
        J: its task Jacobian, shape (n, k), n <= k, full rank.

    Returns:
        ``(Jbar, N)``: ``M^-1 J^T (J M^-1 J^T)^-1``, shape (k, n), and ``I - Jbar J``,
        shape (k, k). ``Jbar = J^-1`` and ``N = 0`` when J is square.
    """
    if J.shape[0] == J.shape[1]:
        return jnp.linalg.inv(J), jnp.zeros_like(M)
    MinvJT = jnp.linalg.solve(M, J.T)
    Jbar = MinvJT @ jnp.linalg.inv(J @ MinvJT)
    return Jbar, jnp.eye(M.shape[0], dtype=M.dtype) - Jbar @ J


def _joint_acceleration(inverse, a, q, qd, posture: Posture | None):
    """``Jbar a + N z``: the joint acceleration that meets the task acceleration ``a`` with
    the posture PD ``z`` in the null space (none when ``posture`` is None); ``inverse`` is
    ``task_inverse``'s ``(Jbar, N)``."""
    Jbar, N = inverse
    qdd = Jbar @ a
    if posture is not None and Jbar.shape[0] > Jbar.shape[1]:  # (a square arm: N = 0)
        qdd = qdd + N @ (-posture.k_p * (q - posture.q) - posture.k_d * qd)
    return qdd


def _contact_acceleration(t: TaskTerms, w, v):
    """The predicted contact acceleration from the leader's motion under the wrench ``w``,
    plus its commanded joint acceleration ``v`` unless None."""
    a_b = jnp.linalg.solve(t.M_b, t.J_c.T @ w) + (0.0 if v is None else v)
    return t.J_c @ a_b + t.Jd_c


def force_position(
    system, t: TaskTerms, gains, w_d, v, w, w_rate, q_a, qd_a, *, decoupled=False, posture=None
):
    """The force/position law (the paper's eq. 18) in the task space: a force PD on the
    sensor's wrench, the leader's motion predicted from the wrench (and, ``decoupled``,
    from its commanded acceleration ``v`` too).

    Args:
        system: the system the controller believes in.
        t: its ``TaskTerms`` at the measurement.
        gains: with ``K_pf`` (1/s^2) and ``K_df`` (1/s), shape (n,) each.
        w_d: the desired wrench, shape (n,) (N, N m).
        v: the leader's commanded joint acceleration, shape (nl,), rad/s^2.
        w: the measured wrench, shape (n,).
        w_rate: its rate, shape (n,).
        q_a: the follower's joint angles, shape (nf,), rad (for the posture).
        qd_a: its joint rates, shape (nf,), rad/s.
        decoupled: the decoupled variant.
        posture: the null-space posture PD of a redundant follower, or None.

    Returns:
        ``(tau_a, tau_fb_a)``, shape (nf,) each, N m: the torque and its feedback part.
    """
    K = jnp.asarray(system.stiffness, w.dtype)
    xdd_c = _contact_acceleration(t, w, v if decoupled else None)
    feedback = -(gains.K_df * w_rate + gains.K_pf * (w - w_d)) / K
    inverse = task_inverse(t.M_a, t.J_a)
    qdd = _joint_acceleration(inverse, xdd_c + feedback - t.Jd_a, q_a, qd_a, posture)
    tau = t.M_a @ qdd + t.b_a + t.J_a.T @ w
    return tau, t.M_a @ (inverse[0] @ feedback)


def _position_command(system, t: TaskTerms, gains, w_d, qd_a, qd_b):
    """The position schemes' task acceleration ``P*`` (the paper's eq. 20)."""
    K = jnp.asarray(system.stiffness, t.e.dtype)
    e_rate = t.J_a @ qd_a - t.J_c @ qd_b
    return -gains.K_pf * (K * t.e - w_d) - gains.K_df * K * e_rate


def position_position(
    system, t: TaskTerms, gains, w_d, v, q_a, qd_a, qd_b, *, feedforward=False, posture=None
):
    """The position/position law (the paper's eq. 21) in the task space: a PD on the
    sensor's deflection; ``feedforward``: with the force schemes' model feedforward, the
    wrench estimated as ``K e``.

    Args:
        system: the system the controller believes in.
        t: its ``TaskTerms`` at the measurement.
        gains: with ``K_pf`` (m/(N s^2)) and ``K_df`` (m/(N s)), shape (n,) each.
        w_d: the desired wrench, shape (n,).
        v: the leader's commanded joint acceleration, shape (nl,), rad/s^2.
        q_a: the follower's joint angles, shape (nf,), rad.
        qd_a: its joint rates, shape (nf,), rad/s.
        qd_b: the leader's joint rates, shape (nl,), rad/s.
        feedforward: the variant with the model feedforward.
        posture: the null-space posture PD of a redundant follower, or None.

    Returns:
        ``(tau_a, tau_fb_a)``, shape (nf,) each, N m.
    """
    P = _position_command(system, t, gains, w_d, qd_a, qd_b)
    inverse = task_inverse(t.M_a, t.J_a)
    fb = t.M_a @ (inverse[0] @ P)
    if not feedforward:
        qdd = _joint_acceleration(inverse, P, q_a, qd_a, posture)
        return t.M_a @ qdd + t.b_a, fb
    w_hat = jnp.asarray(system.stiffness, t.e.dtype) * t.e
    a = _contact_acceleration(t, w_hat, v) + P - t.Jd_a
    qdd = _joint_acceleration(inverse, a, q_a, qd_a, posture)
    return t.M_a @ qdd + t.b_a + t.J_a.T @ w_hat, fb


def leader_pose_torque(
    t: TaskTerms, gains, pose_error, velocity_error, a_ref, q_b, qd_b, posture=None
):
    """The leader's computed torque on its tool's pose error, in the task space.

    Args:
        t: the ``TaskTerms`` at the measurement.
        gains: with ``K_pb`` (1/s^2) and ``K_db`` (1/s), shape (n,) each.
        pose_error: the reference pose less the tool's, shape (n,): the position
            difference (m) and the rotation vector ``log(R_r R^T)`` (rad).
        velocity_error: the reference's task velocity less the tool's, shape (n,).
        a_ref: the reference's task acceleration, shape (n,).
        q_b: the leader's joint angles, shape (nl,), rad (for the posture).
        qd_b: its joint rates, shape (nl,), rad/s.
        posture: the null-space posture PD of a redundant leader, or None.

    Returns:
        ``(tau_b, v)``: the torque, shape (nl,), N m, and the commanded joint acceleration
        ``v`` (which the force schemes' prediction reads), shape (nl,), rad/s^2. The
        contact's wrench is not cancelled, as in the paper.
    """
    a = a_ref + gains.K_db * velocity_error + gains.K_pb * pose_error
    v = _joint_acceleration(task_inverse(t.M_b, t.J_b), a - t.Jd_b, q_b, qd_b, posture)
    return t.M_b @ v + t.b_b, v
