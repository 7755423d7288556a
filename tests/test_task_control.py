"""The controllers in the task space of a loaded system: on the paper's cell, read from its
MJCF, the four follower laws give the closed forms' torques (dajax.model.controllers) at
random states and measurements; on two 7-DOF Pandas (redundant: 7 joints, 6 axes) each law's
joint acceleration meets its task acceleration, the posture PD stays in the null space, and
the pose leader's meets its own."""

import jax.numpy as jnp
import numpy as np
import pytest
from test_loaded_system import K6, PANDAS

from dajax.model import controllers
from dajax.model.controllers import Measurement
from dajax.model.dynamics import state_terms
from dajax.model.gains import paper_gains
from dajax.model.loaded_system import load_system
from dajax.model.mjcf import dual_arm_mjcf
from dajax.model.system import paper_system
from dajax.model.task_control import (
    Posture,
    force_position,
    leader_pose_torque,
    position_position,
    task_inverse,
    task_terms,
)

RNG = np.random.default_rng(23)


@pytest.fixture(scope="module")
def planar(tmp_path_factory):
    system = paper_system()
    path = tmp_path_factory.mktemp("planar") / "paper.xml"
    path.write_text(dual_arm_mjcf(system))
    return system, load_system(path, "a_tip", "b_tip", system.K_pp, contact="contact_point")


@pytest.mark.parametrize(
    "scheme",
    [
        "force_position",
        "force_position_decoupled",
        "position_position",
        "position_position_feedforward",
    ],
)
def test_the_plane_case_is_the_closed_forms_law(planar, scheme):
    system, loaded = planar
    gains = paper_gains("underdamped", scheme)
    law = controllers.FOLLOWER_LAWS[scheme]
    for _ in range(5):
        q, qd = RNG.uniform(-1.5, 1.5, 6), RNG.normal(size=6)
        w, w_rate, w_d, v = (jnp.asarray(RNG.normal(size=3) * s) for s in (10, 50, 5, 2))
        m = Measurement(*(jnp.asarray(x) for x in (q[:3], qd[:3], q[3:], qd[3:])), w, w_rate)
        expected = law(system, gains, w_d, v, m, state_terms(system, m.q_a, m.qd_a, m.q_b, m.qd_b))
        t = task_terms(loaded, jnp.asarray(q), jnp.asarray(qd))
        if scheme.startswith("force"):
            got = force_position(
                loaded,
                t,
                gains,
                w_d,
                v,
                w,
                w_rate,
                m.q_a,
                m.qd_a,
                decoupled=scheme.endswith("decoupled"),
            )
        else:
            got = position_position(
                loaded,
                t,
                gains,
                w_d,
                v,
                m.q_a,
                m.qd_a,
                m.qd_b,
                feedforward=scheme.endswith("feedforward"),
            )
        for g, e in zip(got, expected):
            np.testing.assert_allclose(g, e, rtol=1e-9, atol=1e-9 * (1 + np.abs(e).max()))


@pytest.fixture(scope="module")
def pandas():
    return load_system(PANDAS, "a_tool", "b_tool", K6)


def _state(loaded):
    q = jnp.asarray(RNG.uniform(-1.0, 1.0, loaded.tree.nv) + 0.3)
    qd = jnp.asarray(RNG.normal(size=loaded.tree.nv) * 0.5)
    return q, qd, task_terms(loaded, q, qd)


def test_a_redundant_followers_laws_meet_their_task_acceleration(pandas):
    F, L = np.asarray(pandas.follower_dofs), np.asarray(pandas.leader_dofs)
    gains = type("G", (), dict(K_pf=jnp.full(6, 40.0), K_df=jnp.full(6, 9.0)))
    posture = Posture(jnp.zeros(7), 25.0, 10.0)
    for _ in range(3):
        q, qd, t = _state(pandas)
        w, w_rate, w_d, v = (jnp.asarray(RNG.normal(size=n)) for n in (6, 6, 6, 7))
        tau, _ = force_position(pandas, t, gains, w_d, v, w, w_rate, q[F], qd[F], posture=posture)
        qdd = jnp.linalg.solve(t.M_a, tau - t.b_a - t.J_a.T @ w)  # (the plant, under -J^T w)
        a_c = t.J_c @ jnp.linalg.solve(t.M_b, t.J_c.T @ w) + t.Jd_c
        feedback = -(gains.K_df * w_rate + gains.K_pf * (w - w_d)) / K6
        np.testing.assert_allclose(t.J_a @ qdd + t.Jd_a, a_c + feedback, atol=1e-9)
        tau, _ = position_position(pandas, t, gains, w_d, v, q[F], qd[F], qd[L])
        qdd = jnp.linalg.solve(t.M_a, tau - t.b_a)
        e_rate = t.J_a @ qd[F] - t.J_c @ qd[L]
        P = -gains.K_pf * (K6 * t.e - w_d) - gains.K_df * K6 * e_rate
        np.testing.assert_allclose(t.J_a @ qdd, P, atol=1e-9)  # (eq. 21 has no J' q' term)


def test_the_posture_stays_in_the_null_space_and_the_pose_leader_meets_its_task(pandas):
    L = np.asarray(pandas.leader_dofs)
    q, qd, t = _state(pandas)
    Jbar, N = task_inverse(t.M_b, t.J_b)
    np.testing.assert_allclose(t.J_b @ Jbar, np.eye(6), atol=1e-10)
    np.testing.assert_allclose(t.J_b @ N, 0.0, atol=1e-10)
    gains = type("G", (), dict(K_pb=jnp.full(6, 100.0), K_db=jnp.full(6, 20.0)))
    error, rate_error, a_ref = (jnp.asarray(RNG.normal(size=6) * 0.1) for _ in range(3))
    posture = Posture(jnp.zeros(7), 25.0, 10.0)
    tau, v = leader_pose_torque(t, gains, error, rate_error, a_ref, q[L], qd[L], posture)
    qdd = jnp.linalg.solve(t.M_b, tau - t.b_b)  # (no contact here)
    np.testing.assert_allclose(qdd, v, atol=1e-10)
    np.testing.assert_allclose(
        t.J_b @ qdd + t.Jd_b, a_ref + 20.0 * rate_error + 100.0 * error, atol=1e-9
    )
    without_posture = leader_pose_torque(t, gains, error, rate_error, a_ref, q[L], qd[L], None)[1]
    assert float(jnp.max(jnp.abs(without_posture - v))) > 1e-6  # (the posture acts, off the task)
