"""Independent NumPy implementation of the dual-arm model, used as a test oracle.

This module restates the equations of ``shared/design/model.md`` and the numerical contract of
``docs/reference_spec.md`` in plain NumPy (float64 throughout, small arrays, Python loops over
time). It does not import anything from ``dajax``: the tests compare the JAX simulator against it,
so it must stand on its own.

Inputs are read by attribute only (see the spec), and every array is converted with
``np.asarray(..., dtype=np.float64)``, so NumPy arrays, JAX arrays and plain sequences all work:

- ``system.leader`` / ``system.follower``: ``.lengths``, ``.masses``, ``.inertias`` (3,),
  ``.base`` (2,)
- ``system.payload``: ``.length``, ``.mass``, ``.inertia`` (scalars)
- ``system.K_pp`` (3,), diagonal contact stiffness; ``system.gravity`` (scalar, m/s^2 along -y)
- ``system.tau_max_a``, ``.tau_max_b`` (3,) N m, per-joint torque limits, inf = none (optional:
  a system without them is unlimited)
- ``gains.K_pb``, ``.K_db``, ``.K_pf``, ``.K_df`` (3,) each, diagonals
- ``scenario.dt``, ``.horizon``, ``.motion_time``, ``.x_start``, ``.x_end``, ``.w0``, ``.w_d``,
  ``.max_joint_speed``, ``.max_wrench``; optional (default: off): ``.control_period_steps`` (int),
  ``.sigma_q``, ``.sigma_qd``, ``.sigma_w``, ``.sigma_w_rate`` (3,) noise standard deviations

Conventions: joint angles ``q`` are relative (rad), absolute link angles are ``theta = cumsum(q)``;
a pose is ``(px, py, phi)`` in metres and radians; a wrench is ``(fx, fy, m)`` in N and N*m.
Arm b is the leader (holds the object rigidly), arm a the follower (touches the far end of the
object through a compliant sensor). The state is ``x = (q_a, qd_a, q_b, qd_b)``, shape (12,).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

__all__ = [
    "SCHEMES",
    "Trajectory",
    "wrap_angle",
    "chain_end_pose",
    "chain_jacobian",
    "chain_jdot_qdot",
    "chain_dynamics",
    "chain_potential_energy",
    "inverse_kinematics_3r",
    "elbow_sign",
    "follower_pose",
    "follower_jacobian",
    "follower_jdot_qdot",
    "contact_pose",
    "contact_jacobian",
    "contact_jdot_qdot",
    "object_pose",
    "pose_difference",
    "leader_dynamics",
    "follower_dynamics",
    "contact_wrench",
    "contact_wrench_rate",
    "total_energy",
    "saturate",
    "leader_joint_endpoints",
    "reference_trajectory",
    "initial_state",
    "rollout",
]

#: The four control schemes, in the order the spec lists them.
SCHEMES = (
    "force_position",
    "force_position_decoupled",
    "position_position",
    "position_position_feedforward",
)

_FORCE_SCHEMES = ("force_position", "force_position_decoupled")

#: IK: a pose is unreachable when ``|cos q2| > 1 + IK_TOLERANCE``.
IK_TOLERANCE = 1e-12

#: A follower start with ``|sin q_a2|`` below this is singular.
SINGULAR_SIN_Q2 = 1e-3


# --------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------


def _f64(x) -> np.ndarray:
    """Any array-like (NumPy, JAX, sequence) as a float64 NumPy array."""
    return np.asarray(x, dtype=np.float64)


def _scalar(x) -> float:
    """Any scalar-like (Python, NumPy or JAX scalar) as a Python float."""
    return float(np.asarray(x, dtype=np.float64))


class _Arm(NamedTuple):
    lengths: np.ndarray  # (3,) m
    masses: np.ndarray  # (3,) kg
    inertias: np.ndarray  # (3,) kg m^2 about each link's centre
    base: np.ndarray  # (2,) m


class _Payload(NamedTuple):
    length: float  # m
    mass: float  # kg
    inertia: float  # kg m^2 about the object's centre


class _ChainModel(NamedTuple):
    """Constant dynamics data of one chain: ``B = A^T diag(m) A`` and ``mA_j = sum_i m_i A_ij``."""

    inertias: np.ndarray  # (n,)
    B: np.ndarray  # (n, n)
    mA: np.ndarray  # (n,)


class _System(NamedTuple):
    """A system with every parameter converted to float64, plus derived chains."""

    leader: _Arm
    follower: _Arm
    payload: _Payload
    K_pp: np.ndarray  # (3,) N/m, N/m, N m/rad
    gravity: float  # m/s^2
    tau_max_a: np.ndarray  # (3,) N m, follower torque limits (inf: none)
    tau_max_b: np.ndarray  # (3,) N m, leader torque limits (inf: none)
    # The leader with the object welded on: a 4-link chain (lengths, masses, inertias).
    leader4_lengths: np.ndarray
    leader4_masses: np.ndarray
    leader4_inertias: np.ndarray
    # The leader's kinematics to the object's far end (the contact point): last length l3 + L_o.
    contact_lengths: np.ndarray
    # Precomputed dynamics data of the follower and of the 4-link leader chain.
    follower_chain: _ChainModel
    leader4_chain: _ChainModel


def _arm(arm) -> _Arm:
    return _Arm(
        lengths=_f64(arm.lengths).reshape(3),
        masses=_f64(arm.masses).reshape(3),
        inertias=_f64(arm.inertias).reshape(3),
        base=_f64(arm.base).reshape(2),
    )


def _per_joint(x) -> np.ndarray:
    """A scalar or (3,) array-like as a float64 (3,) array."""
    return np.array(np.broadcast_to(_f64(x), (3,)))


def _prepare(system) -> _System:
    """Read a system by attribute into float64 NumPy arrays (idempotent)."""
    if isinstance(system, _System):
        return system
    leader = _arm(system.leader)
    follower = _arm(system.follower)
    payload = _Payload(
        length=_scalar(system.payload.length),
        mass=_scalar(system.payload.mass),
        inertia=_scalar(system.payload.inertia),
    )
    leader4_lengths = np.append(leader.lengths, payload.length)
    leader4_masses = np.append(leader.masses, payload.mass)
    leader4_inertias = np.append(leader.inertias, payload.inertia)
    return _System(
        leader=leader,
        follower=follower,
        payload=payload,
        K_pp=_f64(system.K_pp).reshape(3),
        gravity=_scalar(system.gravity),
        tau_max_a=_per_joint(getattr(system, "tau_max_a", math.inf)),
        tau_max_b=_per_joint(getattr(system, "tau_max_b", math.inf)),
        leader4_lengths=leader4_lengths,
        leader4_masses=leader4_masses,
        leader4_inertias=leader4_inertias,
        contact_lengths=leader.lengths + np.array([0.0, 0.0, payload.length]),
        follower_chain=_chain_model(follower.lengths, follower.masses, follower.inertias),
        leader4_chain=_chain_model(leader4_lengths, leader4_masses, leader4_inertias),
    )


class _Gains(NamedTuple):
    K_pb: np.ndarray
    K_db: np.ndarray
    K_pf: np.ndarray
    K_df: np.ndarray


def _prepare_gains(gains) -> _Gains:
    return _Gains(
        K_pb=_f64(gains.K_pb).reshape(3),
        K_db=_f64(gains.K_db).reshape(3),
        K_pf=_f64(gains.K_pf).reshape(3),
        K_df=_f64(gains.K_df).reshape(3),
    )


class _Scenario(NamedTuple):
    dt: float
    horizon: float
    motion_time: float
    x_start: np.ndarray
    x_end: np.ndarray
    w0: np.ndarray
    w_d: np.ndarray
    max_joint_speed: float
    max_wrench: float
    n_steps: int
    control_period_steps: int  # 0: continuous control
    sigma: np.ndarray  # (18,) noise std of (q_a, qd_a, q_b, qd_b, w, w_rate)


def _prepare_scenario(scenario) -> _Scenario:
    if isinstance(scenario, _Scenario):
        return scenario
    dt = _scalar(scenario.dt)
    horizon = _scalar(scenario.horizon)
    period = getattr(scenario, "control_period_steps", 0)
    if isinstance(period, bool) or not isinstance(period, int | np.integer) or period < 0:
        raise ValueError(f"control_period_steps must be an integer >= 0, got {period!r}")
    s_q, s_qd, s_w, s_wr = (
        _per_joint(getattr(scenario, name, 0.0))
        for name in ("sigma_q", "sigma_qd", "sigma_w", "sigma_w_rate")
    )
    return _Scenario(
        dt=dt,
        horizon=horizon,
        motion_time=_scalar(scenario.motion_time),
        x_start=_f64(scenario.x_start).reshape(3),
        x_end=_f64(scenario.x_end).reshape(3),
        w0=_f64(scenario.w0).reshape(3),
        w_d=_f64(scenario.w_d).reshape(3),
        max_joint_speed=_scalar(scenario.max_joint_speed),
        max_wrench=_scalar(scenario.max_wrench),
        n_steps=int(round(horizon / dt)),
        control_period_steps=int(period),
        sigma=np.concatenate([s_q, s_qd, s_q, s_qd, s_w, s_wr]),
    )


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a^-1 b``; NaN (never an exception) when ``a`` is exactly singular or not finite."""
    try:
        return np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        return np.full(np.shape(b), np.nan)


# --------------------------------------------------------------------------------------------
# Kinematics of a planar chain
# --------------------------------------------------------------------------------------------


def wrap_angle(angle):
    """Wrap an angle (rad, scalar or array) into (-pi, pi] via ``atan2(sin, cos)``.

    ``atan2`` can return exactly ``-pi``; that value is mapped to ``+pi`` so the interval is
    half-open as stated.
    """
    a = np.arctan2(np.sin(angle), np.cos(angle))
    return np.where(a <= -np.pi, np.pi, a) if np.ndim(a) else (math.pi if a <= -math.pi else a)


def chain_end_pose(base, lengths, q) -> np.ndarray:
    """End pose ``(px, py, phi)`` (m, m, rad) of a planar chain; ``phi`` is the last absolute angle.

    base (2,) m, lengths (n,) m, q (n,) relative joint angles (rad). Returns (3,).
    """
    base, lengths, q = _f64(base), _f64(lengths), _f64(q)
    theta = np.cumsum(q)
    return np.array(
        [base[0] + lengths @ np.cos(theta), base[1] + lengths @ np.sin(theta), theta[-1]]
    )


def _suffix_sum(v: np.ndarray) -> np.ndarray:
    """``s_k = sum_{j >= k} v_j``."""
    return np.cumsum(v[::-1])[::-1]


def chain_jacobian(lengths, q) -> np.ndarray:
    """Pose Jacobian ``d(px, py, phi)/dq`` of a planar chain, shape (3, n).

    Column k is ``(-sum_{j>=k} l_j sin theta_j, sum_{j>=k} l_j cos theta_j, 1)``.
    """
    lengths, q = _f64(lengths), _f64(q)
    theta = np.cumsum(q)
    return np.array(
        [
            -_suffix_sum(lengths * np.sin(theta)),
            _suffix_sum(lengths * np.cos(theta)),
            np.ones_like(theta),
        ]
    )


def chain_jdot_qdot(lengths, q, qd) -> np.ndarray:
    """Velocity-product term ``Jdot(q, qd) qd`` of a planar chain, shape (3,) (m/s^2, rad/s^2)."""
    lengths, q, qd = _f64(lengths), _f64(q), _f64(qd)
    theta = np.cumsum(q)
    w2 = lengths * np.cumsum(qd) ** 2
    return np.array([-(w2 @ np.cos(theta)), -(w2 @ np.sin(theta)), 0.0])


def inverse_kinematics_3r(base, lengths, pose, elbow: float) -> np.ndarray:
    """Joint angles (3,) rad of a 3R arm reaching ``pose = (px, py, phi)``.

    The wrist is ``p - l3 u(phi)``; the 2R sub-arm reaches it with ``q2 = elbow * arccos(c2)``
    (``elbow`` is +1 or -1), and ``q3 = phi - q1 - q2``. Raises ``ValueError`` naming the pose when
    ``|c2| > 1 + IK_TOLERANCE``; otherwise ``c2`` is clipped to [-1, 1].
    """
    base, lengths, pose = _f64(base), _f64(lengths), _f64(pose)
    l1, l2, l3 = lengths
    px, py, phi = pose
    wx = px - l3 * math.cos(phi) - base[0]
    wy = py - l3 * math.sin(phi) - base[1]
    c2 = (wx * wx + wy * wy - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    if not abs(c2) <= 1.0 + IK_TOLERANCE:
        raise ValueError(
            f"pose (px, py, phi) = ({float(px)!r}, {float(py)!r}, {float(phi)!r}) is unreachable "
            f"for an arm with base {tuple(base.tolist())} and lengths {tuple(lengths.tolist())} "
            f"(cos q2 = {float(c2)!r})"
        )
    q2 = float(elbow) * math.acos(min(1.0, max(-1.0, c2)))
    q1 = math.atan2(wy, wx) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
    q3 = phi - q1 - q2
    return np.array([q1, q2, q3])


def elbow_sign(base, lengths, pose) -> float:
    """Elbow-up sign for a 3R arm reaching ``pose``: ``-sign(wrist_x - base_x)``.

    A wrist to the right of the base gives -1 (``q2 < 0``), to the left +1. A wrist exactly above
    or below the base (sign 0) is given -1.
    """
    base, lengths, pose = _f64(base), _f64(lengths), _f64(pose)
    wrist_x = pose[0] - lengths[2] * math.cos(pose[2])
    return 1.0 if wrist_x - base[0] < 0.0 else -1.0


# --------------------------------------------------------------------------------------------
# Dynamics of a planar chain (model.md section 4)
# --------------------------------------------------------------------------------------------


def _lever_matrix(lengths: np.ndarray) -> np.ndarray:
    """``A_ij = l_j`` (j < i), ``A_ii = l_i / 2``: link i's centre is ``sum_j A_ij u(theta_j)``."""
    n = lengths.shape[0]
    return np.tril(np.broadcast_to(lengths, (n, n)), -1) + np.diag(lengths / 2.0)


def _chain_model(lengths: np.ndarray, masses: np.ndarray, inertias: np.ndarray) -> _ChainModel:
    """The configuration-independent part of a chain's dynamics."""
    A = _lever_matrix(lengths)
    return _ChainModel(inertias=inertias, B=A.T @ (masses[:, None] * A), mA=masses @ A)


_TRIANGLES: dict[int, np.ndarray] = {}


def _triangle(n: int) -> np.ndarray:
    """``T`` (n, n), the lower-triangular matrix of ones: ``theta = T q``."""
    if n not in _TRIANGLES:
        _TRIANGLES[n] = np.tril(np.ones((n, n)))
    return _TRIANGLES[n]


def _chain_dynamics(chain: _ChainModel, gravity: float, q, qd) -> tuple[np.ndarray, np.ndarray]:
    """``(H, b)`` of a chain from its precomputed ``B`` and ``mA`` (see ``chain_dynamics``)."""
    theta = np.cumsum(q)
    thetad = np.cumsum(qd)
    diff = theta[:, None] - theta[None, :]
    M = chain.B * np.cos(diff) + np.diag(chain.inertias)
    coriolis = (chain.B * np.sin(diff)) @ (thetad * thetad)
    grav = gravity * np.cos(theta) * chain.mA
    T = _triangle(theta.shape[0])
    return T.T @ M @ T, T.T @ (coriolis + grav)


def chain_dynamics(lengths, masses, inertias, gravity, q, qd) -> tuple[np.ndarray, np.ndarray]:
    """Joint-space mass matrix and bias of a planar chain of point masses plus rotational inertias.

    lengths (n,) m, masses (n,) kg, inertias (n,) kg m^2 (about each link's centre), gravity m/s^2
    along -y, q (n,) rad, qd (n,) rad/s. Returns ``H (n, n)`` (kg m^2) and ``b (n,)`` (N m) with
    ``H qdd + b = tau``:
    ``B = A^T diag(m) A``, ``M_jk = B_jk cos(theta_j - theta_k) + delta_jk I_j``,
    ``c_j = sum_k B_jk sin(theta_j - theta_k) thetad_k^2``, ``g_j = g cos(theta_j) sum_i m_i A_ij``,
    ``H = T^T M T``, ``b = T^T (c + g)``.
    """
    chain = _chain_model(_f64(lengths), _f64(masses), _f64(inertias))
    return _chain_dynamics(chain, float(gravity), _f64(q), _f64(qd))


def chain_potential_energy(base, lengths, masses, gravity, q) -> float:
    """Gravity potential ``g sum_i m_i y_i`` (J) of a chain's link centres, zero at y = 0."""
    base, lengths, masses, q = _f64(base), _f64(lengths), _f64(masses), _f64(q)
    y = base[1] + _lever_matrix(lengths) @ np.sin(np.cumsum(q))
    return float(gravity) * float(masses @ y)


# --------------------------------------------------------------------------------------------
# The two arms, the object and the contact
# --------------------------------------------------------------------------------------------


def follower_pose(system, q_a) -> np.ndarray:
    """Follower end pose ``x_a`` (3,) from its joints ``q_a`` (3,)."""
    s = _prepare(system)
    return chain_end_pose(s.follower.base, s.follower.lengths, q_a)


def follower_jacobian(system, q_a) -> np.ndarray:
    """Follower pose Jacobian ``J_a`` (3, 3)."""
    return chain_jacobian(_prepare(system).follower.lengths, q_a)


def follower_jdot_qdot(system, q_a, qd_a) -> np.ndarray:
    """Follower ``Jdot_a qd_a`` (3,)."""
    return chain_jdot_qdot(_prepare(system).follower.lengths, q_a, qd_a)


def contact_pose(system, q_b) -> np.ndarray:
    """Pose ``x_c`` (3,) of the object's far end: ``(p_b + L_o u(theta_b3), theta_b3 + pi)``."""
    s = _prepare(system)
    x = chain_end_pose(s.leader.base, s.contact_lengths, q_b)
    x[2] += math.pi
    return x


def contact_jacobian(system, q_b) -> np.ndarray:
    """Contact Jacobian ``J_c = dx_c/dq_b`` (3, 3)."""
    return chain_jacobian(_prepare(system).contact_lengths, q_b)


def contact_jdot_qdot(system, q_b, qd_b) -> np.ndarray:
    """Contact ``Jdot_c qd_b`` (3,)."""
    return chain_jdot_qdot(_prepare(system).contact_lengths, q_b, qd_b)


def object_pose(system, q_b) -> np.ndarray:
    """Object-centre pose ``(p_b + (L_o/2) u(theta_b3), theta_b3)`` (3,) from leader joints."""
    s = _prepare(system)
    lengths = s.leader.lengths + np.array([0.0, 0.0, 0.5 * s.payload.length])
    return chain_end_pose(s.leader.base, lengths, q_b)


def pose_difference(system, q_a, q_b) -> np.ndarray:
    """``dx = x_a - x_c`` (3,) with the angle wrapped into (-pi, pi]."""
    dx = follower_pose(system, q_a) - contact_pose(system, q_b)
    dx[2] = wrap_angle(dx[2])
    return dx


def contact_wrench(system, q_a, q_b) -> np.ndarray:
    """Contact wrench ``w = K_pp (x_a - x_c)`` (3,) (N, N, N m) that arm a applies to the object."""
    s = _prepare(system)
    return s.K_pp * pose_difference(s, q_a, q_b)


def contact_wrench_rate(system, q_a, qd_a, q_b, qd_b) -> np.ndarray:
    """``wdot = K_pp (J_a qd_a - J_c qd_b)`` (3,)."""
    s = _prepare(system)
    dxd = follower_jacobian(s, q_a) @ _f64(qd_a) - contact_jacobian(s, q_b) @ _f64(qd_b)
    return s.K_pp * dxd


def leader_dynamics(system, q_b, qd_b) -> tuple[np.ndarray, np.ndarray]:
    """Leader plus welded object: ``(H_b* (3, 3), b_b* (3,))``.

    The top-left 3x3 block and first 3 entries of the 4-link chain (leader links + object) at
    ``q4 = qd4 = 0``.
    """
    s = _prepare(system)
    q4 = np.append(_f64(q_b), 0.0)
    qd4 = np.append(_f64(qd_b), 0.0)
    H, b = _chain_dynamics(s.leader4_chain, s.gravity, q4, qd4)
    return H[:3, :3], b[:3]


def follower_dynamics(system, q_a, qd_a) -> tuple[np.ndarray, np.ndarray]:
    """Follower arm: ``(H_a (3, 3), b_a (3,))``."""
    s = _prepare(system)
    return _chain_dynamics(s.follower_chain, s.gravity, _f64(q_a), _f64(qd_a))


def total_energy(system, q_a, qd_a, q_b, qd_b) -> float:
    """Total energy (J): both arms' kinetic energy (payload included), gravity, contact spring.

    The spring energy is ``1/2 dx^T K_pp dx`` with the wrapped angle difference.
    """
    s = _prepare(system)
    q_a, qd_a, q_b, qd_b = _f64(q_a), _f64(qd_a), _f64(q_b), _f64(qd_b)
    H_a, _ = follower_dynamics(s, q_a, qd_a)
    H_b, _ = leader_dynamics(s, q_b, qd_b)
    kinetic = 0.5 * float(qd_a @ H_a @ qd_a) + 0.5 * float(qd_b @ H_b @ qd_b)
    f = s.follower
    gravity = chain_potential_energy(f.base, f.lengths, f.masses, s.gravity, q_a)
    gravity += chain_potential_energy(
        s.leader.base, s.leader4_lengths, s.leader4_masses, s.gravity, np.append(q_b, 0.0)
    )
    dx = pose_difference(s, q_a, q_b)
    spring = 0.5 * float(dx @ (s.K_pp * dx))
    return kinetic + gravity + spring


# --------------------------------------------------------------------------------------------
# Scenario: reference and start state
# --------------------------------------------------------------------------------------------


def _leader_ik_for_object(s: _System, x_obj: np.ndarray) -> np.ndarray:
    """Leader joints that put the object's centre at ``x_obj = (px, py, phi)``."""
    phi = x_obj[2]
    half = 0.5 * s.payload.length
    pose = np.array([x_obj[0] - half * math.cos(phi), x_obj[1] - half * math.sin(phi), phi])
    elbow = elbow_sign(s.leader.base, s.leader.lengths, pose)
    return inverse_kinematics_3r(s.leader.base, s.leader.lengths, pose, elbow)


def leader_joint_endpoints(system, scenario) -> tuple[np.ndarray, np.ndarray]:
    """Leader joints ``(q0, qf)`` (3,) each: IK of ``scenario.x_start`` and ``scenario.x_end``.

    Uses the kinematics of ``system`` (the controllers' model, for the reference).
    """
    s = _prepare(system)
    sc = _prepare_scenario(scenario)
    return _leader_ik_for_object(s, sc.x_start), _leader_ik_for_object(s, sc.x_end)


def reference_trajectory(q0, qf, motion_time, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cubic joint-space reference ``(q_r, qd_r, qdd_r)`` (3,) each at time ``t`` (s).

    ``s = t / T_m``, ``dq = qf - q0``; for ``t < T_m``: ``q_r = q0 + (3s^2 - 2s^3) dq``,
    ``qd_r = (6s - 6s^2) dq / T_m``, ``qdd_r = (6 - 12s) dq / T_m^2``; for ``t >= T_m``:
    ``q_r = qf`` and zero rates.
    """
    q0, qf = _f64(q0), _f64(qf)
    T_m = float(motion_time)
    t = float(t)
    if t < T_m:
        s = t / T_m
        dq = qf - q0
        return (
            q0 + (3.0 * s * s - 2.0 * s * s * s) * dq,
            (6.0 * s - 6.0 * s * s) * dq / T_m,
            (6.0 - 12.0 * s) * dq / (T_m * T_m),
        )
    return qf.copy(), np.zeros(3), np.zeros(3)


def initial_state(system, scenario) -> np.ndarray:
    """Start state ``x0 = (q_a, 0, q_b0, 0)`` (12,) of the plant ``system``.

    The leader is at the IK of ``scenario.x_start``; the follower at the IK of
    ``x_c(q_b0) + K_pp^-1 w0``, so that ``w(0) = w0`` and ``wdot(0) = 0``. Raises ``ValueError``
    when a pose is unreachable or the follower start is singular (``|sin q_a2| < 1e-3``).
    """
    s = _prepare(system)
    sc = _prepare_scenario(scenario)
    q_b0 = _leader_ik_for_object(s, sc.x_start)
    pose_a = contact_pose(s, q_b0) + sc.w0 / s.K_pp
    f = s.follower
    q_a0 = inverse_kinematics_3r(f.base, f.lengths, pose_a, elbow_sign(f.base, f.lengths, pose_a))
    if abs(math.sin(q_a0[1])) < SINGULAR_SIN_Q2:
        raise ValueError(
            f"the follower start for pose {tuple(pose_a.tolist())} is singular "
            f"(q_a = {tuple(q_a0.tolist())}, |sin q_a2| < {SINGULAR_SIN_Q2})"
        )
    zeros = np.zeros(3)
    return np.concatenate([q_a0, zeros, q_b0, zeros])


# --------------------------------------------------------------------------------------------
# Controllers (model.md section 5, spec "Controllers")
# --------------------------------------------------------------------------------------------


class _Terms(NamedTuple):
    """The model quantities of one system at one state (everything a control law or plant needs)."""

    H_a: np.ndarray  # (3, 3) follower mass matrix
    b_a: np.ndarray  # (3,) follower bias
    H_b: np.ndarray  # (3, 3) leader + object mass matrix H_b*
    b_b: np.ndarray  # (3,) leader + object bias b_b*
    J_a: np.ndarray  # (3, 3) follower Jacobian
    Jd_a: np.ndarray  # (3,) Jdot_a qd_a
    J_c: np.ndarray  # (3, 3) contact Jacobian
    Jd_c: np.ndarray  # (3,) Jdot_c qd_b
    dx: np.ndarray  # (3,) x_a - x_c, angle wrapped
    dxd: np.ndarray  # (3,) J_a qd_a - J_c qd_b


def _split(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return x[0:3], x[3:6], x[6:9], x[9:12]


def _terms(s: _System, x: np.ndarray) -> _Terms:
    """All of ``_Terms`` for system ``s`` at state ``x`` (12,)."""
    q_a, qd_a, q_b, qd_b = _split(x)
    H_a, b_a = follower_dynamics(s, q_a, qd_a)
    H_b, b_b = leader_dynamics(s, q_b, qd_b)
    J_a = follower_jacobian(s, q_a)
    J_c = contact_jacobian(s, q_b)
    return _Terms(
        H_a=H_a,
        b_a=b_a,
        H_b=H_b,
        b_b=b_b,
        J_a=J_a,
        Jd_a=follower_jdot_qdot(s, q_a, qd_a),
        J_c=J_c,
        Jd_c=contact_jdot_qdot(s, q_b, qd_b),
        dx=pose_difference(s, q_a, q_b),
        dxd=J_a @ qd_a - J_c @ qd_b,
    )


#: A control law ``(t, y, w_s, wd_s, model_terms) -> (tau_a, tau_b, fb_a, fb_b)``: ``y`` is the
#: measured state (12,), ``w_s``, ``wd_s`` the force sensor's wrench and rate (3,), the model
#: terms are evaluated at ``y``; ``fb_*`` is the feedback part of each commanded torque (the
#: gains' term mapped to joint torque).
_Control = Callable[[float, np.ndarray, np.ndarray, np.ndarray, _Terms], tuple[np.ndarray, ...]]


def _make_controller(
    plant: _System, model: _System, gains: _Gains, scenario: _Scenario, scheme: str
) -> _Control:
    """The control law of one scheme.

    Model quantities (H, b, Jacobians, Jdot qd, reference IK, K_pp) come from ``model``, at the
    measured joints; the force schemes read the sensor's wrench and rate.
    """
    q0, qf = leader_joint_endpoints(model, scenario)
    T_m = scenario.motion_time
    w_d = scenario.w_d
    K_pp_hat = model.K_pp
    g = gains

    def control(t: float, y: np.ndarray, w_s, wd_s, mt: _Terms) -> tuple[np.ndarray, ...]:
        _, _, q_b, qd_b = _split(y)
        q_r, qd_r, qdd_r = reference_trajectory(q0, qf, T_m, t)
        e = q_b - q_r
        ed = qd_b - qd_r
        v = qdd_r - g.K_db * ed - g.K_pb * e
        tau_b = mt.H_b @ v + mt.b_b
        fb_b = mt.H_b @ (-g.K_db * ed - g.K_pb * e)

        if scheme in _FORCE_SCHEMES:
            w, wd = w_s, wd_s  # the force sensor
            a_b = _solve(mt.H_b, mt.J_c.T @ w)
            if scheme == "force_position_decoupled":
                a_b = a_b + v
            xdd_c = mt.J_c @ a_b + mt.Jd_c
            force_pd = -(g.K_df * wd + g.K_pf * (w - w_d)) / K_pp_hat
            xdd_a = xdd_c + force_pd
            tau_a = mt.H_a @ _solve(mt.J_a, xdd_a - mt.Jd_a) + mt.b_a + mt.J_a.T @ w
            fb_a = mt.H_a @ _solve(mt.J_a, force_pd)
        else:
            w_hat = K_pp_hat * mt.dx  # a position sensor instead of a force sensor
            p_star = -g.K_pf * (w_hat - w_d) - g.K_df * (K_pp_hat * mt.dxd)
            fb_a = mt.H_a @ _solve(mt.J_a, p_star)
            if scheme == "position_position":
                tau_a = mt.H_a @ _solve(mt.J_a, p_star) + mt.b_a
            else:  # position_position_feedforward
                a_b = v + _solve(mt.H_b, mt.J_c.T @ w_hat)
                xdd_c = mt.J_c @ a_b + mt.Jd_c
                tau_a = (
                    mt.H_a @ _solve(mt.J_a, xdd_c + p_star - mt.Jd_a) + mt.b_a + mt.J_a.T @ w_hat
                )
        return tau_a, tau_b, fb_a, fb_b

    return control


def _zero_control(t: float, y: np.ndarray, w_s, wd_s, mt: _Terms) -> tuple[np.ndarray, ...]:
    """Both arms unactuated."""
    return np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)


# --------------------------------------------------------------------------------------------
# Plant and integration
# --------------------------------------------------------------------------------------------


def _state_derivative(plant: _System, x: np.ndarray, pt: _Terms, tau_a, tau_b) -> np.ndarray:
    """State derivative ``xdot`` (12,) of the plant under torques ``tau_a``, ``tau_b`` (3,) N m.

    ``H_a qdd_a + b_a = tau_a - J_a^T w`` and ``H_b* qdd_b + b_b* = tau_b + J_c^T w``.
    """
    w = plant.K_pp * pt.dx
    qdd_a = _solve(pt.H_a, tau_a - pt.J_a.T @ w - pt.b_a)
    qdd_b = _solve(pt.H_b, tau_b + pt.J_c.T @ w - pt.b_b)
    return np.concatenate([x[3:6], qdd_a, x[9:12], qdd_b])


def saturate(tau, tau_max) -> np.ndarray:
    """Torque (3,) N m that motors with limits ``tau_max`` (3,) deliver for a command ``tau``.

    Per joint with a finite limit L: commands up to 0.9 L in magnitude pass as they are; a
    larger one, e = |tau| - 0.9 L beyond the knee, gives 0.9 L + e / sqrt(1 + (e / (0.1 L))^2)
    with the command's sign (slope 1 and no curvature at the knee, never reaching L). A joint
    whose limit is inf passes its command."""
    out = _f64(tau).copy()
    tau_max = _f64(tau_max)
    for j in range(3):
        limit = tau_max[j]
        if not math.isfinite(limit):
            continue
        excess = abs(out[j]) - 0.9 * limit
        if excess > 0:
            out[j] = math.copysign(
                0.9 * limit + excess / math.sqrt(1.0 + (excess / (0.1 * limit)) ** 2), out[j]
            )
    return out


class _Samples(NamedTuple):
    states: np.ndarray  # (N+1, 12)
    wrench: np.ndarray  # (N+1, 3)
    tau_a: np.ndarray  # (N+1, 3)
    tau_b: np.ndarray  # (N+1, 3)
    fb_a: np.ndarray  # (N+1, 3)
    fb_b: np.ndarray  # (N+1, 3)
    diverged: bool
    diverged_step: int


def _simulate(
    plant: _System,
    model: _System,
    control: _Control,
    x0: np.ndarray,
    dt: float,
    n_steps: int,
    max_joint_speed: float = math.inf,
    max_wrench: float = math.inf,
    period: int = 0,
    noise: np.ndarray | None = None,
) -> _Samples:
    """Classic RK4; freeze at the first rejected state.

    Stage times ``t_k, t_k + dt/2, t_k + dt/2, t_k + dt`` with ``t_k = k dt``. With ``period``
    0 the control is evaluated inside the vector field, at every stage; with ``period = p > 0``
    it is evaluated at ``(t_k, x_k)`` for k a multiple of p and held until the next such k.
    ``noise`` (N+1, 18), if given, is added to what the controllers read at sample k: row k, in
    the order (q_a, qd_a, q_b, qd_b, w, wd); over all four stages of step k when continuous.
    Torques pass through ``saturate`` with the plant's limits. Row k holds ``x_k``, the plant
    wrench at ``x_k`` and the torques in effect from ``t_k`` on. A new state is rejected when it
    is not finite, ``max |qd| > max_joint_speed`` or ``max |w| > max_wrench``; from then on
    the state stays at the last accepted one; its outputs too.
    """

    def command(k: int, t: float, x: np.ndarray, pt: _Terms) -> tuple[np.ndarray, ...]:
        """Applied torques and feedback parts of the controllers run at (t, x), sample k."""
        y, w_s, wd_s = x, plant.K_pp * pt.dx, plant.K_pp * pt.dxd
        if noise is not None:
            y, w_s, wd_s = x + noise[k, :12], w_s + noise[k, 12:15], wd_s + noise[k, 15:18]
        mt = pt if (model is plant and y is x) else _terms(model, y)
        tau_a, tau_b, fb_a, fb_b = control(t, y, w_s, wd_s, mt)
        return saturate(tau_a, plant.tau_max_a), saturate(tau_b, plant.tau_max_b), fb_a, fb_b

    def accept(x: np.ndarray) -> bool:
        if not np.all(np.isfinite(x)):
            return False
        if max(np.max(np.abs(x[3:6])), np.max(np.abs(x[9:12]))) > max_joint_speed:
            return False
        w = contact_wrench(plant, x[0:3], x[6:9])
        return bool(np.all(np.isfinite(w))) and not np.max(np.abs(w)) > max_wrench

    states = np.empty((n_steps + 1, 12))
    wrench = np.empty((n_steps + 1, 3))
    tau_a = np.empty((n_steps + 1, 3))
    tau_b = np.empty((n_steps + 1, 3))
    fb_a = np.empty((n_steps + 1, 3))
    fb_b = np.empty((n_steps + 1, 3))
    x = np.array(x0, dtype=np.float64)
    diverged, diverged_step = False, -1
    half = dt / 2.0
    for k in range(n_steps + 1):
        if diverged:  # frozen: the last accepted row, state and outputs alike
            for rows in (states, wrench, tau_a, tau_b, fb_a, fb_b):
                rows[k] = rows[k - 1]
            continue
        t_k = k * dt
        pt = _terms(plant, x)
        if period == 0 or k % period == 0:
            u = command(k, t_k, x, pt)
        tau_a[k], tau_b[k], fb_a[k], fb_b[k] = u
        wrench[k] = plant.K_pp * pt.dx
        states[k] = x
        if k == n_steps:
            continue

        def field(t: float, y: np.ndarray, k: int = k, u: tuple = u) -> np.ndarray:
            py = _terms(plant, y)
            applied = command(k, t, y, py) if period == 0 else u
            return _state_derivative(plant, y, py, applied[0], applied[1])

        k1 = _state_derivative(plant, x, pt, u[0], u[1])
        k2 = field(t_k + half, x + half * k1)
        k3 = field(t_k + half, x + half * k2)
        k4 = field(t_k + dt, x + dt * k3)
        x_new = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if accept(x_new):
            x = x_new
        else:
            diverged, diverged_step = True, k + 1
    return _Samples(states, wrench, tau_a, tau_b, fb_a, fb_b, diverged, diverged_step)


def _passive_rollout(system, x0, dt: float, n_steps: int) -> np.ndarray:
    """States (n_steps + 1, 12) of the unactuated plant from ``x0`` (for energy checks)."""
    plant = _prepare(system)
    with np.errstate(all="ignore"):
        samples = _simulate(plant, plant, _zero_control, _f64(x0), float(dt), int(n_steps))
    return samples.states


# --------------------------------------------------------------------------------------------
# Rollout
# --------------------------------------------------------------------------------------------


class Trajectory(NamedTuple):
    """A sampled rollout: row k is time ``t_k = k dt``, k = 0 .. n_steps (N + 1 rows)."""

    t: np.ndarray  # (N+1,) s
    q_a: np.ndarray  # (N+1, 3) rad
    qd_a: np.ndarray  # (N+1, 3) rad/s
    q_b: np.ndarray  # (N+1, 3) rad
    qd_b: np.ndarray  # (N+1, 3) rad/s
    q_ref: np.ndarray  # (N+1, 3) rad, q_r(t_k)
    wrench: np.ndarray  # (N+1, 3) N, N, N m (plant)
    tau_a: np.ndarray  # (N+1, 3) N m, applied to the plant (saturated)
    tau_b: np.ndarray  # (N+1, 3) N m, applied to the plant (saturated)
    tau_fb_a: np.ndarray  # (N+1, 3) N m, feedback part of the commanded tau_a (unsaturated)
    tau_fb_b: np.ndarray  # (N+1, 3) N m, feedback part of the commanded tau_b (unsaturated)
    x_obj: np.ndarray  # (N+1, 3) object-centre pose from the plant's q_b
    x_obj_ref: np.ndarray  # (N+1, 3) object-centre pose of q_r(t_k), plant kinematics
    diverged: np.ndarray  # () bool
    diverged_step: np.ndarray  # () int64, -1 if it never diverged


def rollout(system, gains, scenario, scheme: str, *, model=None, noise=None) -> Trajectory:
    """Simulate the dual-arm system under one control scheme (see ``SCHEMES``).

    ``system`` is the plant; ``model`` (default: the plant) is what the controllers believe in.
    Integrates with RK4 at ``scenario.dt`` for ``round(horizon / dt)`` steps, freezing the state at
    the first step that is non-finite, too fast (``max |qd| > max_joint_speed``) or too forceful
    (``max |w| > max_wrench``). Raises ``ValueError`` for an unknown scheme, an unreachable pose or
    a singular follower start.

    Digital control (``scenario.control_period_steps``), torque limits (``system.tau_max_*``) and
    measurement noise follow the spec. ``noise`` is an (n_steps + 1, 18) array of standard-normal
    draws, row k for sample k, columns (q_a, qd_a, q_b, qd_b, w, wd); each column is scaled by
    its ``scenario.sigma_*``. ``None``: no noise (then every sigma must be zero).
    """
    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}; valid schemes are: {', '.join(SCHEMES)}")
    plant = _prepare(system)
    model_s = plant if model is None else _prepare(model)
    sc = _prepare_scenario(scenario)
    control = _make_controller(plant, model_s, _prepare_gains(gains), sc, scheme)
    x0 = initial_state(plant, sc)
    q0, qf = leader_joint_endpoints(model_s, sc)
    n = sc.n_steps
    if noise is None:
        if np.any(sc.sigma != 0):
            raise ValueError("the scenario's noise standard deviations are not zero: pass noise=")
        scaled = None
    else:
        draws = _f64(noise)
        if draws.shape != (n + 1, 18):
            raise ValueError(f"noise must have shape {(n + 1, 18)}, got {draws.shape}")
        scaled = draws * sc.sigma

    with np.errstate(all="ignore"):
        samples = _simulate(
            plant,
            model_s,
            control,
            x0,
            sc.dt,
            n,
            sc.max_joint_speed,
            sc.max_wrench,
            sc.control_period_steps,
            scaled,
        )
        t = np.arange(n + 1) * sc.dt
        q_ref = np.empty((n + 1, 3))
        x_obj = np.empty((n + 1, 3))
        x_obj_ref = np.empty((n + 1, 3))
        for k in range(n + 1):
            q_ref[k] = reference_trajectory(q0, qf, sc.motion_time, k * sc.dt)[0]
            x_obj[k] = object_pose(plant, samples.states[k, 6:9])
            x_obj_ref[k] = object_pose(plant, q_ref[k])

    states = samples.states
    return Trajectory(
        t=t,
        q_a=states[:, 0:3].copy(),
        qd_a=states[:, 3:6].copy(),
        q_b=states[:, 6:9].copy(),
        qd_b=states[:, 9:12].copy(),
        q_ref=q_ref,
        wrench=samples.wrench,
        tau_a=samples.tau_a,
        tau_b=samples.tau_b,
        tau_fb_a=samples.fb_a,
        tau_fb_b=samples.fb_b,
        x_obj=x_obj,
        x_obj_ref=x_obj_ref,
        diverged=np.asarray(samples.diverged, dtype=bool),
        diverged_step=np.asarray(samples.diverged_step, dtype=np.int64),
    )
