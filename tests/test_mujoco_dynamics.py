"""dajax's arm dynamics against MuJoCo's, on the MJCF model that dajax.model.mjcf writes.

For each arm, MuJoCo's mass matrix and ``qfrc_bias`` (= C(q, q̇) q̇ + g(q)) restricted to that arm's
joints must equal ``H`` and ``bias`` from ``leader_dynamics`` / ``follower_dynamics``. Both the JAX
implementation (``dajax``) and the NumPy oracle (``numpy_reference``) are checked, on Table 1 and on
two random parameter sets with other gravities and bases.

Tolerance: ``|dajax - MuJoCo| <= 1e-10 * max(1, max |MuJoCo|)`` entrywise, i.e. absolute 1e-10 for
entries of order one and relative to the largest entry of the matrix (or vector) beyond that.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from dajax.model.mjcf import FOLLOWER_QPOS, JOINT_NAMES, LEADER_QPOS, dual_arm_mjcf
from dajax.model.system import Arm, DualArm, Payload, paper_system

TOL = 1e-10
N_STATES = 20
IMPLEMENTATIONS = {"jax": "dajax", "reference": "numpy_reference"}


def _random_arm(rng, base_box):
    return Arm(
        lengths=rng.uniform(0.2, 1.5, 3),
        masses=rng.uniform(0.3, 4.0, 3),
        inertias=rng.uniform(0.01, 0.6, 3),
        base=rng.uniform(-base_box, base_box, 2),
    )


def _random_system(seed, gravity):
    rng = np.random.default_rng(seed)
    return DualArm(
        leader=_random_arm(rng, 2.0),
        follower=_random_arm(rng, 3.0),
        payload=Payload(
            length=rng.uniform(0.05, 0.6),
            mass=rng.uniform(0.1, 2.0),
            inertia=rng.uniform(0.005, 0.2),
        ),
        K_pp=rng.uniform(10.0, 1000.0, 3),
        gravity=gravity,
    )


SYSTEMS = {
    "table1": paper_system,
    "random_mars_g": lambda: _random_system(101, 3.71),
    "random_strong_g": lambda: _random_system(202, 15.0),
}


def _states(seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (N_STATES, 6))
    qd = rng.uniform(-3.0, 3.0, (N_STATES, 6))
    return list(zip(q, qd))


def _load(system):
    model = mujoco.MjModel.from_xml_string(dual_arm_mjcf(system))
    return model, mujoco.MjData(model)


def _mujoco_dynamics(model, data, q, qd):
    """Dense mass matrix and bias forces at (q, qd).

    The matrix is assembled from mj_mulM on unit vectors, which has the same signature across
    MuJoCo 3.x and 4.x (mj_fullM's changed).
    """
    data.qpos[:] = q
    data.qvel[:] = qd
    mujoco.mj_forward(model, data)
    M = np.empty((model.nv, model.nv))
    column = np.zeros(model.nv)
    for k, unit in enumerate(np.eye(model.nv)):
        mujoco.mj_mulM(model, data, column, unit)
        M[:, k] = column
    return M, data.qfrc_bias.copy()


def _error(actual, expected):
    """Largest entrywise error, in units of the tolerance's scale max(1, max |expected|)."""
    return np.max(np.abs(actual - expected)) / max(1.0, np.max(np.abs(expected)))


@pytest.mark.parametrize("system_name", SYSTEMS)
def test_mjcf_structure(system_name):
    system = SYSTEMS[system_name]()
    model, data = _load(system)
    assert (model.nq, model.nv, model.nu) == (6, 6, 0)
    assert tuple(model.joint(j).name for j in range(model.njnt)) == JOINT_NAMES
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    np.testing.assert_array_equal(model.opt.gravity, [0.0, -float(system.gravity), 0.0])
    assert not model.jnt_limited.any()
    assert not (model.dof_damping.any() or model.dof_armature.any() or model.dof_frictionloss.any())
    assert not (model.geom_contype.any() or model.geom_conaffinity.any())

    payload = model.body("payload")
    assert payload.jntnum[0] == 0
    assert model.body(payload.parentid[0]).name == "b3"
    total = sum(float(np.sum(np.asarray(arm.masses))) for arm in (system.leader, system.follower))
    total += float(system.payload.mass)
    assert abs(model.body_subtreemass[0] - total) <= 1e-12 * total

    # At q = 0 each arm points along +x from its base; the payload extends link b3.
    mujoco.mj_forward(model, data)
    for arm, site, extra in (
        (system.follower, "a_tip", 0.0),
        (system.leader, "contact_point", float(system.payload.length)),
    ):
        reach = float(np.sum(np.asarray(arm.lengths))) + extra
        base = np.asarray(arm.base, dtype=float)
        expected = [base[0] + reach, base[1], 0.0]
        np.testing.assert_allclose(data.site(site).xpos, expected, rtol=0, atol=1e-12)

    # The two arms are separate trees: no inertial coupling between them.
    for q, qd in _states(7)[:5]:
        M, _ = _mujoco_dynamics(model, data, q, qd)
        assert not M[FOLLOWER_QPOS, LEADER_QPOS].any()
        assert not M[LEADER_QPOS, FOLLOWER_QPOS].any()


@pytest.mark.slow
@pytest.mark.parametrize("system_name", SYSTEMS)
@pytest.mark.parametrize("implementation", IMPLEMENTATIONS)
def test_dynamics_match_mujoco(implementation, system_name):
    module = importlib.import_module(IMPLEMENTATIONS[implementation])
    system = SYSTEMS[system_name]()
    model, data = _load(system)
    arms = (
        ("follower", module.follower_dynamics, FOLLOWER_QPOS),
        ("leader", module.leader_dynamics, LEADER_QPOS),
    )
    for i, (q, qd) in enumerate(_states(list(SYSTEMS).index(system_name))):
        M, bias = _mujoco_dynamics(model, data, q, qd)
        for arm, dynamics, sl in arms:
            H, b = (np.asarray(x, np.float64) for x in dynamics(system, q[sl], qd[sl]))
            assert H.shape == (3, 3) and b.shape == (3,)
            where = f"{arm} arm, state {i}: q={q[sl]}, qd={qd[sl]}"
            H_mj, b_mj = M[sl, sl], bias[sl]
            assert _error(H, H_mj) <= TOL, f"H differs, {where}\n{H}\nvs MuJoCo\n{H_mj}"
            assert _error(b, b_mj) <= TOL, f"bias differs, {where}\n{b}\nvs MuJoCo\n{b_mj}"


@pytest.mark.parametrize("system_name", SYSTEMS)
def test_payload_changes_leader_mass_matrix(system_name):
    """Guards against a payload that is lost or attached to the wrong body."""
    system = SYSTEMS[system_name]()
    with_payload, data = _load(system)
    without, data_without = _load(system)
    body = without.body("payload").id
    without.body_mass[body] = 0.0
    without.body_inertia[body] = 0.0
    for q, qd in _states(11)[:5]:
        M, _ = _mujoco_dynamics(with_payload, data, q, qd)
        M0, _ = _mujoco_dynamics(without, data_without, q, qd)
        assert np.max(np.abs(M[LEADER_QPOS, LEADER_QPOS] - M0[LEADER_QPOS, LEADER_QPOS])) > 1e-3
        follower = (FOLLOWER_QPOS, FOLLOWER_QPOS)
        np.testing.assert_array_equal(M[follower], M0[follower])


@pytest.mark.slow
def test_mjcf_module_does_not_import_mujoco():
    import dajax.model.mjcf

    src = os.path.dirname(os.path.dirname(os.path.abspath(dajax.model.mjcf.__file__)))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([src, os.environ.get("PYTHONPATH", "")]))
    code = "import sys, dajax.model.mjcf; sys.exit('mujoco' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], env=env).returncode == 0
