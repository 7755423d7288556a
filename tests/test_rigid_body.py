"""dajax.model.rigid_body against MuJoCo: kinematics, Jacobians, M(q) and qfrc_bias.

Models: the two Pandas of ``docs/cells/panda_pair.xml``; a 6-DOF arm of random geometry
(offsets, axes, hinge anchors and refs, inertias, armature, a welded tool, a tilted
gravity) written here; and the planar cell that ``dajax.model.mjcf`` writes, whose mass
matrix and bias must also equal dajax's closed forms.

Tolerance, as in tests/test_mujoco_dynamics.py: ``|dajax - MuJoCo| <= 1e-10 * max(1, max
|MuJoCo|)`` entrywise, in float64.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from dajax.model import rigid_body as rb
from dajax.model.body_tree import tree_from_mujoco
from dajax.model.dynamics import follower_dynamics, leader_dynamics
from dajax.model.mjcf import FOLLOWER_QPOS, LEADER_QPOS, dual_arm_mjcf
from dajax.model.system import paper_system

TOL = 1e-10
N_STATES = 10
PANDA_PAIR = Path(__file__).parents[1] / "docs" / "cells" / "panda_pair.xml"


def _error(actual, expected):
    """Largest entrywise error, in units of the tolerance's scale max(1, max |expected|)."""
    expected = np.asarray(expected)
    return np.max(np.abs(np.asarray(actual) - expected)) / max(1.0, np.max(np.abs(expected)))


def _vec(xs) -> str:
    return " ".join(repr(float(x)) for x in xs)


def _random_arm_mjcf(seed: int) -> str:
    """A serial 6-DOF arm: random offsets, axes, anchors, refs, inertias and armature."""
    rng = np.random.default_rng(seed)
    bodies = []
    for i in range(6):
        principal = rng.uniform(0.01, 0.2, 3)
        principal[2] = rng.uniform(abs(principal[0] - principal[1]), principal[0] + principal[1])
        bodies.append(
            f'<body name="link{i}" pos="{_vec(rng.uniform(-0.3, 0.3, 3))}"'
            f' quat="{_vec(rng.normal(size=4))}">'
            f'<joint name="j{i}" type="hinge" axis="{_vec(rng.normal(size=3))}"'
            f' pos="{_vec(rng.uniform(-0.1, 0.1, 3))}" ref="{rng.uniform(-1, 1)!r}"'
            f' armature="{rng.uniform(0, 0.05)!r}"/>'
            f'<inertial pos="{_vec(rng.uniform(-0.2, 0.2, 3))}" mass="{rng.uniform(0.2, 5)!r}"'
            f' quat="{_vec(rng.normal(size=4))}" diaginertia="{_vec(principal)}"/>'
        )
    tool = (
        f'<body name="tool" pos="{_vec(rng.uniform(-0.2, 0.2, 3))}"'
        f' quat="{_vec(rng.normal(size=4))}">'
        f'<inertial pos="0.01 0.02 0.05" mass="0.4" diaginertia="0.002 0.003 0.004"/>'
        f'<site name="tool" pos="{_vec(rng.uniform(-0.1, 0.1, 3))}"'
        f' quat="{_vec(rng.normal(size=4))}"/></body>'
    )
    gravity = _vec(rng.normal(size=3) * 5)
    return (
        f'<mujoco><option gravity="{gravity}"/><worldbody>'
        f'{"".join(bodies)}<site name="mid" pos="0.1 0 0"/>{tool}{"</body>" * 6}'
        f"</worldbody></mujoco>"
    )


MODELS = {
    "panda_pair": lambda: mujoco.MjModel.from_xml_path(str(PANDA_PAIR)),
    "random_6dof": lambda: mujoco.MjModel.from_xml_string(_random_arm_mjcf(3)),
}


@pytest.fixture(scope="module", params=list(MODELS))
def model(request):
    return MODELS[request.param]()


def _mujoco_state(model, q, qd):
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = q, qd
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    return data, M


@jax.jit
def _all_terms(tree, q, qd):
    sites = range(len(tree.site_names))
    kin = rb.kinematics(tree, q)
    return (
        rb.mass_matrix(tree, kin),
        rb.bias_forces(tree, kin, qd),
        [rb.site_pose(tree, kin, s) for s in sites],
        [rb.site_jacobian(tree, kin, s) for s in sites],
    )


def test_matches_mujoco(model):
    tree = tree_from_mujoco(model)
    assert tree.nv == model.nv and len(tree.site_names) == model.nsite >= 2
    rng = np.random.default_rng(model.nv)
    for i in range(N_STATES):
        q, qd = rng.uniform(-np.pi, np.pi, model.nv), rng.uniform(-3, 3, model.nv)
        data, M_mj = _mujoco_state(model, q, qd)
        M, bias, poses, jacobians = _all_terms(tree, q, qd)
        where = f"state {i}: q={q}, qd={qd}"
        assert M.dtype == jnp.float64
        assert _error(M, M_mj) <= TOL, where
        assert _error(bias, data.qfrc_bias) <= TOL, where
        for s, ((x, R), J) in enumerate(zip(poses, jacobians)):
            jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
            mujoco.mj_jacSite(model, data, jacp, jacr, s)
            assert _error(x, data.site_xpos[s]) <= TOL, where
            assert _error(R.reshape(9), data.site_xmat[s]) <= TOL, where
            assert _error(J, np.vstack([jacp, jacr])) <= TOL, where


def test_inverse_dynamics_is_m_qdd_plus_bias():
    model = MODELS["random_6dof"]()
    tree = tree_from_mujoco(model)
    rng = np.random.default_rng(5)
    q, qd, qdd = (rng.uniform(-2, 2, model.nv) for _ in range(3))
    data, M = _mujoco_state(model, q, qd)
    tau = jax.jit(lambda q, qd, qdd: rb.inverse_dynamics(tree, rb.kinematics(tree, q), qd, qdd))(
        q, qd, qdd
    )
    assert _error(tau, M @ qdd + data.qfrc_bias) <= TOL


def test_planar_cell_matches_closed_forms():
    """The planar MJCF read as a tree gives the closed forms' H and bias (payload included)."""
    system = paper_system()
    tree = tree_from_mujoco(mujoco.MjModel.from_xml_string(dual_arm_mjcf(system)))
    dynamics = jax.jit(lambda q, qd: _all_terms(tree, q, qd)[:2])
    rng = np.random.default_rng(17)
    for i in range(N_STATES):
        q, qd = rng.uniform(-np.pi, np.pi, 6), rng.uniform(-3, 3, 6)
        M, bias = dynamics(q, qd)
        for closed_form, sl in ((follower_dynamics, FOLLOWER_QPOS), (leader_dynamics, LEADER_QPOS)):
            H, b = closed_form(system, q[sl], qd[sl])
            assert _error(M[sl, sl], H) <= TOL, f"state {i}, {closed_form.__name__}"
            assert _error(bias[sl], b) <= TOL, f"state {i}, {closed_form.__name__}"
        assert not np.asarray(M[FOLLOWER_QPOS, LEADER_QPOS]).any()


def test_float32_follows_inputs():
    model = MODELS["panda_pair"]()
    tree = tree_from_mujoco(model)
    rng = np.random.default_rng(1)
    q, qd = rng.uniform(-2, 2, model.nv), rng.uniform(-2, 2, model.nv)
    M64, b64, _, J64 = _all_terms(tree, q, qd)
    M32, b32, _, J32 = _all_terms(tree, q.astype(np.float32), qd.astype(np.float32))
    for x32, x64 in ((M32, M64), (b32, b64), (J32[0], J64[0])):
        assert x32.dtype == jnp.float32
        assert np.all(np.isfinite(x32))
        assert _error(x32, x64) <= 1e-4


@pytest.mark.parametrize(
    "joints, message",
    [
        ('<joint name="rail" type="slide"/>', "joint 'rail' is of type mjJNT_SLIDE"),
        ('<joint name="j1"/><joint name="j2" axis="1 0 0"/>', "more than one joint"),
    ],
)
def test_refuses_other_joints(joints, message):
    xml = (
        '<mujoco><worldbody><body name="cart">'
        f'{joints}<inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>'
        "</body></worldbody></mujoco>"
    )
    with pytest.raises(ValueError, match=message):
        tree_from_mujoco(mujoco.MjModel.from_xml_string(xml))
