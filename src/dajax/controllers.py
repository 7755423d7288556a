"""The leader's computed-torque controller and the follower's four control schemes.

Every function here is what the controller computes: it uses the ``model`` (a
:class:`~dajax.system.DualArm` the controller believes in), the measured joint states and,
in the force schemes, the sensor's wrench and wrench rate. Equations: model.md section 5.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._linalg import mv, solve3
from .dynamics import (
    contact_jacobian,
    contact_jdot_qdot,
    contact_offset,
    follower_dynamics,
    leader_dynamics,
)
from .gains import Gains
from .kinematics import pose_jacobian, pose_jdot_qdot
from .system import DualArm


class Reference(NamedTuple):
    """Leader joint reference at one instant: angle, rate, acceleration, each (3,)."""

    q: jax.Array
    qd: jax.Array
    qdd: jax.Array


class Measurement(NamedTuple):
    """What the controllers read: joint states (3,) each, and the force sensor's
    wrench ``w`` and its rate ``w_rate`` (3,) each (used only by the force schemes); with
    measurement noise on, each reading includes its noise."""

    q_a: jax.Array
    qd_a: jax.Array
    q_b: jax.Array
    qd_b: jax.Array
    w: jax.Array
    w_rate: jax.Array


def leader_reference(q0: jax.Array, qf: jax.Array, motion_time, t) -> Reference:
    """Cubic joint-space move from ``q0`` to ``qf`` over ``motion_time`` [s], then a hold."""
    s = t / motion_time
    moving = s < 1.0
    s = jnp.where(moving, s, 1.0)
    dq = qf - q0
    return Reference(
        q=q0 + (3 * s**2 - 2 * s**3) * dq,
        qd=jnp.where(moving, (6 * s - 6 * s**2) / motion_time, 0.0) * dq,
        qdd=jnp.where(moving, (6 - 12 * s) / motion_time**2, 0.0) * dq,
    )


def leader_command(gains: Gains, ref: Reference, q_b, qd_b) -> jax.Array:
    """Commanded leader acceleration ``v = q''_r - K_db e' - K_pb e`` (eq. 10), (3,)."""
    return ref.qdd - gains.K_db * (qd_b - ref.qd) - gains.K_pb * (q_b - ref.q)


def leader_torque(model: DualArm, v: jax.Array, ref: Reference, q_b, qd_b):
    """Computed torque ``tau_b = H*_hat v + b*_hat`` [N m], (3,), and its feedback part
    ``H*_hat (v - q''_r)``: what the PD adds to the reference's feedforward."""
    H, bias = leader_dynamics(model, q_b, qd_b)
    return mv(H, v) + bias, mv(H, v - ref.qdd)


def follower_torque(
    scheme: str, model: DualArm, gains: Gains, w_d: jax.Array, v: jax.Array, m: Measurement
) -> jax.Array:
    """The follower's torque ``tau_a`` [N m], (3,), for one of the four schemes (static),
    and its feedback part: the gains' term (force PD or ``P*``) mapped to joint torque."""
    H_a, b_a = follower_dynamics(model, m.q_a, m.qd_a)
    J_a = pose_jacobian(model.follower.lengths, m.q_a)
    Jd_a = pose_jdot_qdot(model.follower.lengths, m.q_a, m.qd_a)
    J_c = contact_jacobian(model, m.q_b)

    def contact_acceleration(w, with_command):
        """Predicted ``x''_c*`` from the leader's predicted acceleration ``a_b``."""
        H_b, _ = leader_dynamics(model, m.q_b, m.qd_b)
        a_b = solve3(H_b, mv(J_c.T, w)) + (v if with_command else 0.0)
        return mv(J_c, a_b) + contact_jdot_qdot(model, m.q_b, m.qd_b)

    def torque(xdd_a, w):
        """Computed torque that yields task acceleration ``xdd_a`` against wrench ``w``."""
        return mv(H_a, solve3(J_a, xdd_a - Jd_a)) + b_a + mv(J_a.T, w)

    def joint_torque(task_acceleration):
        return mv(H_a, solve3(J_a, task_acceleration))

    if scheme in ("force_position", "force_position_decoupled"):
        xdd_c = contact_acceleration(m.w, scheme == "force_position_decoupled")
        feedback = -(gains.K_df * m.w_rate + gains.K_pf * (m.w - w_d)) / model.K_pp
        return torque(xdd_c + feedback, m.w), joint_torque(feedback)

    dx = contact_offset(model, m.q_a, m.q_b)
    dxd = mv(J_a, m.qd_a) - mv(J_c, m.qd_b)
    P = -gains.K_pf * (model.K_pp * dx - w_d) - gains.K_df * model.K_pp * dxd
    if scheme == "position_position":
        return joint_torque(P) + b_a, joint_torque(P)
    if scheme == "position_position_feedforward":
        w_hat = model.K_pp * dx
        return torque(contact_acceleration(w_hat, True) + P, w_hat), joint_torque(P)
    raise ValueError(f"unknown scheme {scheme!r}")
