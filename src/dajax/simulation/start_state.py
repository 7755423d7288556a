"""The start of a rollout: both arms at rest, the leader at the inverse kinematics of the
scenario's start, the follower preloading the contact; and its checks."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core._trig import sin, sincos
from ..core._validate import is_concrete
from ..model.dynamics import contact_pose
from ..model.kinematics import REACH_TOLERANCE, inverse_kinematics
from ..model.scenario import Scenario
from ..model.system import DualArm

#: A follower start with |sin q_a2| below this is singular (its Jacobian has no inverse).
SINGULAR_SIN_Q2 = 1e-3


def _leader_end_pose(system: DualArm, x_obj: jax.Array) -> jax.Array:
    """The leader's end pose that puts the payload's centre at ``x_obj``."""
    phi = x_obj[2]
    sin_phi, cos_phi = sincos(phi)
    offset = 0.5 * system.payload.length * jnp.stack([cos_phi, sin_phi])
    return jnp.concatenate([x_obj[:2] - offset, x_obj[2:]])


def _follower_start_pose(system: DualArm, scenario: Scenario, q_b0: jax.Array) -> jax.Array:
    """Follower pose that preloads the contact with ``w0``: ``x_c(q_b0) + K_pp^-1 w0``."""
    return contact_pose(system, q_b0) + scenario.w0 / system.K_pp


class _Start(NamedTuple):
    """Initial state (12,), the reference's end joints (3,) each, the four IK problems'
    target poses (4, 3) and reach |cos q2| (4,), and whether the start is valid."""

    x0: jax.Array
    qr0: jax.Array
    qrf: jax.Array
    poses: jax.Array
    reach: jax.Array
    ok: jax.Array


_START_POSES = (
    "the leader's start pose (plant)",
    "the follower's start pose (plant)",
    "the leader's start pose (model)",
    "the leader's end pose (model)",
)


def _start(system: DualArm, model: DualArm, scenario: Scenario) -> _Start:
    """Traceable start: both arms at rest, the leader at the IK of ``x_start``, the
    follower preloading the contact with ``w0``; the reference from the model's IK."""
    leader, follower, ml = system.leader, system.follower, model.leader
    pose_b0 = _leader_end_pose(system, scenario.x_start)
    q_b0, r0 = inverse_kinematics(leader.lengths, leader.base, pose_b0)
    pose_a0 = _follower_start_pose(system, scenario, q_b0)
    q_a0, r1 = inverse_kinematics(follower.lengths, follower.base, pose_a0)
    pose_r0 = _leader_end_pose(model, scenario.x_start)
    qr0, r2 = inverse_kinematics(ml.lengths, ml.base, pose_r0)
    pose_rf = _leader_end_pose(model, scenario.x_end)
    qrf, r3 = inverse_kinematics(ml.lengths, ml.base, pose_rf)
    reach = jnp.stack([r0, r1, r2, r3])
    ok = jnp.all(reach <= 1.0 + REACH_TOLERANCE) & (jnp.abs(sin(q_a0[1])) >= SINGULAR_SIN_Q2)
    zero = jnp.zeros_like(q_a0)
    x0 = jnp.concatenate([q_a0, zero, q_b0, zero])
    return _Start(x0, qr0, qrf, jnp.stack([pose_b0, pose_a0, pose_r0, pose_rf]), reach, ok)


_start_jit = jax.jit(_start)


def check_start(system: DualArm, scenario: Scenario, model: DualArm | None = None) -> None:
    """Check that a rollout's start and end poses are in reach and the start not singular.

    Does nothing for traced inputs.

    Args:
        system: the plant.
        scenario: the scenario, whose ``x_start``, ``x_end`` and ``w0`` set the poses.
        model: the system the controllers believe in, whose inverse kinematics gives the
            reference (default: the plant).

    Raises:
        ValueError: if a start or end pose is out of reach, or the follower starts at a
            singular configuration (``|sin q_a2| < SINGULAR_SIN_Q2``).
    """
    model = system if model is None else model
    if not all(is_concrete(x) for x in jax.tree_util.tree_leaves((system, model, scenario))):
        return
    with jax.ensure_compile_time_eval():  # concrete values stay concrete inside a jit trace
        start = jax.device_get(_start_jit(system, model, scenario))
    for what, pose, reach in zip(_START_POSES, start.poses, start.reach):
        if reach > 1.0 + REACH_TOLERANCE:
            raise ValueError(
                f"{what} {np.round(pose, 6).tolist()} is out of reach (|cos q2| = {reach:.6g} > 1); "
                f"object centre start {np.asarray(scenario.x_start).tolist()}, "
                f"end {np.asarray(scenario.x_end).tolist()}"
            )
    q_a0 = start.x0[:3]
    if abs(np.sin(q_a0[1])) < SINGULAR_SIN_Q2:
        raise ValueError(
            f"the follower starts at a singular configuration q_a = {np.round(q_a0, 6).tolist()} "
            f"(|sin q_a2| < {SINGULAR_SIN_Q2}), where its Jacobian cannot be inverted"
        )


class InitialState(NamedTuple):
    """Where a rollout starts.

    Attributes:
        x: the state ``(q_a, qd_a, q_b, qd_b)``, shape (12,), (rad, rad/s): both arms at
            rest, the leader at the inverse kinematics of ``scenario.x_start`` and the
            follower preloading the contact with ``scenario.w0``.
        q_ref_start: the leader's joint reference at the start of the move (the model's
            inverse kinematics), shape (3,), rad.
        q_ref_end: the leader's joint reference at the end of the move, shape (3,), rad.
    """

    x: jax.Array
    q_ref_start: jax.Array
    q_ref_end: jax.Array


def initial_state(
    system: DualArm, scenario: Scenario, model: DualArm | None = None
) -> InitialState:
    """The state a rollout starts from, and the ends of its reference, without simulating.

    Args:
        system: the plant.
        scenario: the scenario.
        model: the system the controllers believe in (default: the plant).

    Returns:
        The [`InitialState`][dajax.InitialState].

    Raises:
        ValueError: for an argument of the wrong type, or an unreachable or singular start.
    """
    for name, value, cls in (("system", system, DualArm), ("scenario", scenario, Scenario)):
        if not isinstance(value, cls):
            raise ValueError(f"{name} must be a {cls.__name__}, got {type(value).__name__}")
    if model is not None and not isinstance(model, DualArm):
        raise ValueError(f"model must be a DualArm or None, got {type(model).__name__}")
    check_start(system, scenario, model)
    start = _start_jit(system, system if model is None else model, scenario)
    return InitialState(start.x0, start.qr0, start.qrf)
