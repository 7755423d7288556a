"""Kinematics: Jacobians against autodiff, inverse kinematics round trips and reach errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dajax.model.kinematics import (
    end_pose,
    inverse_kinematics,
    joint_positions,
    pose_jacobian,
    pose_jdot_qdot,
    solve_pose,
)

LENGTHS = jnp.array([1.0, 0.8, 0.5])
BASE = jnp.array([0.3, -0.2])


def test_jacobian_and_jdot_match_autodiff():
    rng = np.random.default_rng(0)
    for _ in range(10):
        q, qd = jnp.asarray(rng.uniform(-3, 3, 3)), jnp.asarray(rng.uniform(-2, 2, 3))
        J_auto = jax.jacfwd(end_pose, argnums=2)(LENGTHS, BASE, q)
        np.testing.assert_allclose(pose_jacobian(LENGTHS, q), J_auto, atol=1e-14)
        jdot = jax.jvp(lambda x: pose_jacobian(LENGTHS, x), (q,), (qd,))[1] @ qd
        np.testing.assert_allclose(pose_jdot_qdot(LENGTHS, q, qd), jdot, atol=1e-13)


def test_joint_positions_are_the_ends_of_the_partial_chains():
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = jnp.asarray(rng.uniform(-3, 3, 3))
        points = joint_positions(LENGTHS, BASE, q)
        assert points.shape == (4, 2)
        np.testing.assert_array_equal(points[0], BASE)
        for j in range(1, 4):  # joint j + 1 (the tip for j = 3) ends the first j links
            np.testing.assert_allclose(
                points[j], end_pose(LENGTHS[:j], BASE, q[:j])[:2], rtol=0, atol=1e-15
            )


@pytest.mark.parametrize("reach_right", [True, False])
def test_ik_round_trip_is_elbow_up(reach_right):
    rng = np.random.default_rng(1)
    for _ in range(20):
        # Poses made by forward kinematics of elbow-up configurations are reachable.
        q2 = rng.uniform(0.2, 2.5) * (-1 if reach_right else 1)
        q1 = rng.uniform(-0.5, 0.5) + (0.0 if reach_right else np.pi)
        q = jnp.array([q1, q2, rng.uniform(-2, 2)])
        pose = end_pose(LENGTHS, BASE, q)
        wrist = pose[:2] - LENGTHS[2] * jnp.array([jnp.cos(pose[2]), jnp.sin(pose[2])]) - BASE
        if (wrist[0] >= 0) != reach_right:
            continue  # elbow-up is defined relative to the side the wrist is on
        q_ik = solve_pose(LENGTHS, BASE, pose)
        np.testing.assert_allclose(end_pose(LENGTHS, BASE, q_ik), pose, atol=1e-12)
        elbow = BASE + LENGTHS[0] * jnp.array([jnp.cos(q_ik[0]), jnp.sin(q_ik[0])])
        # The elbow lies above the base-to-wrist line.
        t = (elbow[0] - BASE[0]) / wrist[0]
        assert elbow[1] > BASE[1] + t * wrist[1]


def test_unreachable_pose_raises_and_names_it():
    with pytest.raises(ValueError, match=r"out of reach.*\|cos q2\|"):
        solve_pose(LENGTHS, BASE, jnp.array([3.0, 1.0, 0.0]), "target")
    _, reach = inverse_kinematics(LENGTHS, BASE, jnp.array([3.0, 1.0, 0.0]))
    assert reach > 1.0
