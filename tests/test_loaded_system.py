"""Two arms from a model file: the paper's planar cell, read from the MJCF that dajax.mjcf
writes, gives the closed forms' contact offset, wrench, Jacobians and dynamics; on the two
7-DOF Pandas the task is SE(3), the offset and Jacobians are MuJoCo's sites', and a payload
merged into the leader's tool body gives the dynamics of the same payload welded there as a
body (both against MuJoCo); the sensor's force is the gradient of its energy in the plane;
bad files and arguments are refused naming the file and the key."""

from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dajax.model.dynamics import (
    contact_jacobian,
    contact_offset,
    follower_dynamics,
    leader_dynamics,
)
from dajax.model.kinematics import pose_jacobian
from dajax.model.loaded_system import (
    RigidPayload,
    contact_wrench,
    joint_forces,
    load_system,
    task_jacobian,
)
from dajax.model.loaded_system import contact_offset as loaded_offset
from dajax.model.mjcf import dual_arm_mjcf
from dajax.model.rigid_body import kinematics
from dajax.model.system import paper_system

PANDAS = Path(__file__).resolve().parents[1] / "docs" / "cells" / "panda_pair.xml"
K6 = np.array([2e3, 2e3, 3e3, 50.0, 50.0, 60.0])
RNG = np.random.default_rng(11)
#: The box that test_a_merged_payload_is_the_welded_body's file welds to the leader's tool.
BOX = RigidPayload(
    mass=1.5,
    com=np.array([0.05, -0.01, 0.02]),
    inertia=np.array([[0.02, 0.001, -0.002], [0.001, 0.015, 0.0005], [-0.002, 0.0005, 0.01]]),
)


@pytest.fixture(scope="module")
def planar(tmp_path_factory):
    system = paper_system()
    path = tmp_path_factory.mktemp("planar") / "paper.xml"
    path.write_text(dual_arm_mjcf(system))
    loaded = load_system(path, "a_tip", "b_tip", system.K_pp, contact="contact_point")
    return system, loaded


def test_the_papers_cell_is_the_plane_case_of_its_closed_forms(planar):
    system, loaded = planar
    assert loaded.task == "plane" and loaded.n_task == 3
    assert loaded.follower_dofs == (0, 1, 2) and loaded.leader_dofs == (3, 4, 5)
    np.testing.assert_allclose(loaded.plane, np.eye(3), atol=1e-15)
    for _ in range(10):
        q, qd = RNG.uniform(-np.pi, np.pi, 6), RNG.normal(size=6)
        q_a, q_b = jnp.asarray(q[:3]), jnp.asarray(q[3:])
        scale = 1 + np.abs(np.asarray(contact_offset(system, q_a, q_b))).max()
        np.testing.assert_allclose(
            loaded_offset(loaded, kinematics(loaded.tree, jnp.asarray(q))),
            contact_offset(system, q_a, q_b),
            atol=1e-13 * scale,
        )
        kin = kinematics(loaded.tree, jnp.asarray(q))
        J_a, J_c = task_jacobian(loaded, kin, 0), task_jacobian(loaded, kin, 2)
        np.testing.assert_allclose(
            J_a[:, :3], pose_jacobian(system.follower.lengths, q_a), atol=1e-13
        )
        np.testing.assert_allclose(J_c[:, 3:], contact_jacobian(system, q_b), atol=1e-13)
        assert not np.asarray(J_a[:, 3:]).any() and not np.asarray(J_c[:, :3]).any()
        M, bias, _ = joint_forces(loaded, jnp.asarray(q), jnp.asarray(qd))
        H_a, b_a = follower_dynamics(system, q_a, jnp.asarray(qd[:3]))
        H_b, b_b = leader_dynamics(system, q_b, jnp.asarray(qd[3:]))
        np.testing.assert_allclose(M[:3, :3], H_a, atol=1e-12)
        np.testing.assert_allclose(M[3:, 3:], H_b, atol=1e-12)
        np.testing.assert_allclose(bias, np.concatenate([b_a, b_b]), atol=1e-11)


def test_the_sensors_force_is_the_gradient_of_its_energy_in_the_plane(planar):
    _, loaded = planar
    K = jnp.asarray(loaded.stiffness)

    def energy(q):
        e = loaded_offset(loaded, kinematics(loaded.tree, q))
        return 0.5 * jnp.sum(K * e * e)

    for _ in range(5):
        q = jnp.asarray(RNG.uniform(-1.0, 1.0, 6))
        _, _, tau = joint_forces(loaded, q, jnp.zeros(6))
        np.testing.assert_allclose(tau, -jax.grad(energy)(q), rtol=1e-10, atol=1e-9)


def _mujoco(path):
    model = mujoco.MjModel.from_xml_path(str(path))
    return model, mujoco.MjData(model)


def test_two_pandas_are_an_se3_task_with_mujocos_frames():
    loaded = load_system(PANDAS, "a_tool", "b_tool", K6)
    assert loaded.task == "se3" and loaded.n_task == 6
    assert len(loaded.follower_dofs) == 7 and len(loaded.leader_dofs) == 7
    model, data = _mujoco(PANDAS)
    for _ in range(5):
        q = RNG.uniform(-1.5, 1.5, model.nq)
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        a, b = data.site("a_tool"), data.site("b_tool")
        R_a, R_b = a.xmat.reshape(3, 3), b.xmat.reshape(3, 3)
        expected = np.concatenate([a.xpos - b.xpos, Rotation.from_matrix(R_a @ R_b.T).as_rotvec()])
        np.testing.assert_allclose(
            loaded_offset(loaded, kinematics(loaded.tree, jnp.asarray(q))), expected, atol=1e-12
        )
        np.testing.assert_allclose(
            contact_wrench(loaded, kinematics(loaded.tree, jnp.asarray(q))),
            K6 * expected,
            atol=1e-8,
        )
        for which, site in ((0, "a_tool"), (1, "b_tool")):
            jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
            mujoco.mj_jacSite(model, data, jacp, jacr, model.site(site).id)
            np.testing.assert_allclose(
                task_jacobian(loaded, kinematics(loaded.tree, jnp.asarray(q)), which),
                np.vstack([jacp, jacr]),
                atol=1e-12,
            )


def test_a_merged_payload_is_the_welded_body(tmp_path):
    I = BOX.inertia
    welded = PANDAS.read_text().replace(
        '<site name="b_tool" pos="0 0 0.1034"/>',
        '<site name="b_tool" pos="0 0 0.1034"/><body name="box" pos="0 0 0.1034">'
        f'<inertial pos="{" ".join(repr(float(c)) for c in BOX.com)}" mass="{BOX.mass!r}" fullinertia="'
        f'{" ".join(repr(float(I[i, j])) for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)))}"/></body>',
    )
    assert welded != PANDAS.read_text()
    path = tmp_path / "welded.xml"
    path.write_text(welded)
    merged = load_system(PANDAS, "a_tool", "b_tool", K6, payload=BOX)
    model, data = _mujoco(path)
    for _ in range(5):
        q, qd = RNG.uniform(-1.5, 1.5, model.nq), RNG.normal(size=model.nv)
        data.qpos[:], data.qvel[:] = q, qd
        mujoco.mj_forward(model, data)
        M_mj = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M_mj)
        M, bias, _ = joint_forces(merged, jnp.asarray(q), jnp.asarray(qd))
        scale = max(1.0, np.abs(M_mj).max(), np.abs(data.qfrc_bias).max())
        np.testing.assert_allclose(M, M_mj, atol=1e-10 * scale)
        np.testing.assert_allclose(bias, data.qfrc_bias, atol=1e-10 * scale)


def _spinner(text: str) -> str:  # (a hinge of neither arm)
    body = (
        '<body name="spinner" pos="0 0.4 0"><joint name="spin"/>'
        '<inertial pos="0 0 0" mass="0.2" diaginertia="0.01 0.01 0.01"/></body>'
    )
    return text.replace("<!-- arm a: the follower -->", body, 1)


def _slide(text: str) -> str:
    return text.replace('<joint name="a_joint3"', '<joint name="a_joint3" type="slide"', 1)


@pytest.mark.parametrize(
    ("edit", "kwargs", "message"),
    [
        (None, {"path": "missing.xml"}, "missing.xml: no such model file"),
        (lambda t: t[: len(t) // 2], {}, "not a model MuJoCo can read"),
        (
            None,
            {"follower_tool": "a_gripper"},
            "follower_tool 'a_gripper' is neither a site nor a body",
        ),
        (_slide, {}, "joint 'a_joint3' is of type mjJNT_SLIDE"),
        (_spinner, {}, "joints 'spin' move neither arm's tool"),
        (None, {"payload": RigidPayload(0.0, np.zeros(3), np.eye(3))}, "payload.mass must be > 0"),
        (None, {"stiffness": [1.0, 2.0, 3.0]}, "stiffness must be 6 finite values > 0"),
        (None, {"task": "plane"}, "task 'plane' needs every joint axis parallel"),
        (None, {"contact": "a_tool"}, "contact 'a_tool' is not fixed to the leader's tool"),
        (None, {"leader_tool": "a_link7"}, "the follower's and the leader's tools share joints"),
    ],
)
def test_bad_files_and_arguments_are_refused_naming_them(tmp_path, edit, kwargs, message):
    path = PANDAS
    if edit is not None:
        path = tmp_path / "edited.xml"
        path.write_text(edit(PANDAS.read_text()))
    args = {"path": path, "follower_tool": "a_tool", "leader_tool": "b_tool", "stiffness": K6}
    args.update(kwargs)
    if args["path"] == "missing.xml":
        args["path"] = tmp_path / "missing.xml"
    with pytest.raises(ValueError, match=message.replace("(", r"\(")) as err:
        load_system(**args)
    assert str(Path(args["path"])) in str(err.value) or "stiffness" in message
