"""Rotations against independent references: SciPy's ``Rotation`` for the exponential and
log maps and roll-pitch-yaw, MuJoCo's ``mju_quat2Mat`` for quaternions; the maps invert each
other at small angles, generic angles and half turns; derivatives stay finite at the
identity; float32 keeps its dtype."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dajax.model.rotations import (
    exp_map,
    log_map,
    orientation_error,
    quat_to_matrix,
    rpy_to_matrix,
    skew,
)

RNG = np.random.default_rng(7)
AXES = RNG.normal(size=(40, 3))
AXES /= np.linalg.norm(AXES, axis=1, keepdims=True)
#: Angles from the identity to a half turn, the Taylor branch and the half-turn branch in.
ANGLES = np.array([0.0, 1e-9, 3e-5, 1e-4, 2e-4, 0.3, 1.0, 2.0, 2.6, 2.8, 3.1, np.pi - 1e-7, np.pi])


def _vectors():
    return [a * t for t in ANGLES for a in AXES[:8]] + [
        RNG.uniform(-1.7, 1.7, 3) for _ in range(20)
    ]


def test_exp_map_is_scipys_rotation_vector():
    for v in _vectors():
        expected = Rotation.from_rotvec(v).as_matrix()
        np.testing.assert_allclose(exp_map(jnp.asarray(v)), expected, atol=1e-14)


def test_log_map_inverts_exp_map_up_to_a_half_turn():
    for v in _vectors():
        got = np.asarray(log_map(jnp.asarray(Rotation.from_rotvec(v).as_matrix())))
        theta = np.linalg.norm(v)
        if np.pi - theta < 1e-6:  # (at a half turn, v and -v are the same rotation)
            assert np.linalg.norm(got) == pytest.approx(theta, abs=1e-6)
            np.testing.assert_allclose(np.abs(got), np.abs(v), atol=2e-6)
        else:
            np.testing.assert_allclose(got, v, atol=1e-12)


def test_log_map_of_random_rotations_is_scipys():
    for R in Rotation.random(50, random_state=3).as_matrix():
        np.testing.assert_allclose(
            exp_map(log_map(jnp.asarray(R))), R, atol=1e-12
        )  # (the vector may differ in sign only at exactly pi)
        expected = Rotation.from_matrix(R).as_rotvec()
        np.testing.assert_allclose(log_map(jnp.asarray(R)), expected, atol=1e-10)


def test_quaternions_are_mujocos():
    for q in RNG.normal(size=(30, 4)):
        expected = np.zeros(9)
        mujoco.mju_quat2Mat(expected, q / np.linalg.norm(q))
        np.testing.assert_allclose(
            quat_to_matrix(jnp.asarray(q)), expected.reshape(3, 3), atol=1e-14
        )


def test_roll_pitch_yaw_is_urdfs_fixed_axis_convention():
    for rpy in RNG.uniform(-np.pi, np.pi, size=(30, 3)):
        expected = Rotation.from_euler("xyz", rpy).as_matrix()  # (extrinsic x, then y, then z)
        np.testing.assert_allclose(rpy_to_matrix(jnp.asarray(rpy)), expected, atol=1e-14)


def test_orientation_error_turns_the_frame_into_the_desired_one():
    R, R_d = Rotation.random(2, random_state=5).as_matrix()
    e = orientation_error(jnp.asarray(R), jnp.asarray(R_d))
    np.testing.assert_allclose(exp_map(e) @ R, R_d, atol=1e-12)
    np.testing.assert_allclose(orientation_error(jnp.asarray(R), jnp.asarray(R)), 0.0, atol=1e-15)


def test_derivatives_are_finite_and_exact_at_the_identity():
    """d log(exp(v)) / dv = I at v = 0 (both Taylor branches), and skew is the map's
    derivative there."""
    zero = jnp.zeros(3)
    np.testing.assert_allclose(
        jax.jacfwd(lambda v: log_map(exp_map(v)))(zero), np.eye(3), atol=1e-15
    )
    np.testing.assert_allclose(
        jax.jacrev(lambda v: log_map(exp_map(v)))(zero), np.eye(3), atol=1e-15
    )
    d = jax.jacfwd(exp_map)(zero)  # (3, 3, 3): d exp / d v_k = skew(e_k)
    for k in range(3):
        np.testing.assert_allclose(d[:, :, k], skew(jnp.eye(3)[k]), atol=1e-15)
    v = jnp.asarray([0.3, -1.2, 0.5])
    jac = jax.jacfwd(lambda v: log_map(exp_map(v)))(v)
    np.testing.assert_allclose(jac, np.eye(3), atol=1e-10)


def test_float32_keeps_its_dtype():
    with jax.enable_x64(False):
        v = jnp.asarray([0.1, 0.2, -0.3], jnp.float32)
        R = exp_map(v)
        assert R.dtype == jnp.float32 and log_map(R).dtype == jnp.float32
        np.testing.assert_allclose(log_map(R), v, atol=1e-6)
