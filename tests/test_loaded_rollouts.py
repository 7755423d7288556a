"""The paper's cell as a model file is one case of the general model: read from the MJCF
that dajax.mjcf writes, its loaded rollout (rigid-body dynamics, task-space laws) from the
same start gives dajax.rollout's closed-form trajectories in all four schemes, over the
paper's 3 s (measured: 1e-13 relative and below, against the 1e-9 asked)."""

import jax.numpy as jnp
import numpy as np
import pytest
from test_loaded_system import K6, PANDAS

import dajax
from dajax.model.loaded_system import load_system, tool_pose_ik
from dajax.model.mjcf import dual_arm_mjcf
from dajax.model.rigid_body import kinematics, site_pose
from dajax.model.rotations import exp_map, rpy_to_matrix
from dajax.model.task_control import Posture, TaskGains
from dajax.simulation.loaded_rollouts import LOADED_SCHEMES, loaded_rollout
from dajax.simulation.start_state import _start


@pytest.fixture(scope="module")
def paper_cell(tmp_path_factory):
    path = tmp_path_factory.mktemp("cell") / "paper.xml"
    system = dajax.paper_system()
    path.write_text(dual_arm_mjcf(system))
    return load_system(path, "a_tip", "b_tip", system.K_pp, contact="contact_point")


def _relative(a, b) -> float:
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))))


def _compare(paper_cell, scheme: str, horizon: float):
    system = dajax.paper_system(scheme)
    loaded = paper_cell
    if scheme.startswith("position"):  # (the position schemes' softer sensor)
        loaded = load_system(loaded.source, "a_tip", "b_tip", system.K_pp, contact="contact_point")
    scenario = dajax.paper_scenario(horizon=horizon, motion_time=min(2.0, horizon))
    gains = dajax.paper_gains("underdamped", scheme)
    closed = dajax.rollout(system, gains, scenario, scheme)
    start = _start(system, system, scenario)
    general = loaded_rollout(
        loaded, gains, scheme, start.x0[np.array([0, 1, 2, 6, 7, 8, 3, 4, 5, 9, 10, 11])],
        start.qr0, start.qrf, motion_time=scenario.motion_time, dt=scenario.dt,
        n_steps=scenario.n_steps, w_d=scenario.w_d,
    )  # fmt: skip
    assert not bool(closed.diverged)
    return {
        "q_a": _relative(general.q[:, :3], closed.q_a),
        "q_b": _relative(general.q[:, 3:], closed.q_b),
        "qd": _relative(general.qd, jnp.concatenate([closed.qd_a, closed.qd_b], axis=1)),
        "wrench": _relative(general.wrench, closed.wrench),
        "tau": _relative(general.tau, jnp.concatenate([closed.tau_a, closed.tau_b], axis=1)),
    }


def test_a_short_rollout_of_the_paper_cell_is_the_closed_forms(paper_cell):
    """(The fast tier's: one scheme, the one whose law reads the most, over 0.2 s.)"""
    errors = _compare(paper_cell, "force_position_decoupled", horizon=0.2)
    assert max(errors.values()) <= 1e-9, errors


@pytest.mark.slow
@pytest.mark.parametrize("scheme", list(LOADED_SCHEMES))
def test_the_papers_3_s_rollout_is_the_closed_forms(paper_cell, scheme):
    errors = _compare(paper_cell, scheme, horizon=3.0)
    assert max(errors.values()) <= 1e-9, errors


def test_two_pandas_regulate_the_wrench_as_the_decoupled_law_promises():
    """Spatial, redundant arms: the leader's tool held with its axis toward arm a, the
    follower's tool put by IK at the contact frame offset by its preload; the decoupled
    force/position law then gives each wrench axis the critically damped response
    w(t) = w_d + (w_0 - w_d)(1 + omega t) exp(-omega t), exact for the forces (its
    prediction of the leader's motion is exact: 1e-6 N) and to first order in the rotation
    for the moments."""
    loaded = load_system(PANDAS, "a_tool", "b_tool", K6, contact="b_contact")
    assert loaded.task == "se3"
    q = jnp.asarray(np.tile([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785], 2))
    R_b = rpy_to_matrix(jnp.array([0.0, -np.pi / 2, 0.0]))  # (the tool's z axis along -x)
    q, residual_b = tool_pose_ik(loaded, q, 1, (jnp.array([0.1, 0.0, 0.5]), R_b))
    p_c, R_c = site_pose(loaded.tree, kinematics(loaded.tree, q), loaded.sites[2])
    w0 = jnp.array([8.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    e0 = w0 / K6
    q, residual_a = tool_pose_ik(loaded, q, 0, (p_c + e0[:3], exp_map(e0[3:]) @ R_c))
    assert max(float(residual_a), float(residual_b)) < 1e-12
    omega = 20.0
    gains = TaskGains(
        jnp.full(7, 400.0), jnp.full(7, 40.0), jnp.full(6, omega**2), jnp.full(6, 2 * omega)
    )
    w_d = jnp.array([5.0, 1.0, -2.0, 0.1, 0.0, 0.05])
    F, L = np.asarray(loaded.follower_dofs), np.asarray(loaded.leader_dofs)
    tr = loaded_rollout(
        loaded, gains, "force_position_decoupled", jnp.concatenate([q, jnp.zeros(14)]), q[L], q[L],
        motion_time=1.0, dt=1e-3, n_steps=400, w_d=w_d, posture=Posture(q[F], 25.0, 10.0),
    )  # fmt: skip
    s = omega * np.asarray(tr.t)[:, None]
    expected = np.asarray(w_d) + np.asarray(w0 - w_d) * (1 + s) * np.exp(-s)
    got = np.asarray(tr.wrench)
    np.testing.assert_allclose(got[:, :3], expected[:, :3], atol=1e-6)  # [N]
    # (The moments: the law takes the rotation vector's rate for the tools' relative angular
    # velocity, true to first order in the rotation; measured 1.2e-3 N m of a 0.1 N m step.)
    np.testing.assert_allclose(got[:, 3:], expected[:, 3:], atol=2e-3)  # [N m]
    assert float(jnp.max(jnp.abs(tr.q[:, L] - q[L]))) > 1e-3  # (the leader does yield)
