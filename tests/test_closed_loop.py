"""Closed-loop behaviour that the equations promise (model.md sections 5 and 7)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dajax
from dajax.model.controllers import leader_reference
from dajax.model.dynamics import contact_jacobian, leader_dynamics


def second_order_free_response(t, k_p, k_d, y0):
    """Closed form of y'' + k_d y' + k_p y = 0 with y(0) = y0, y'(0) = 0."""
    omega, zeta = np.sqrt(k_p), k_d / (2 * np.sqrt(k_p))
    if np.isclose(zeta, 1.0):
        return y0 * (1 + omega * t) * np.exp(-omega * t)
    if zeta < 1:
        wd = omega * np.sqrt(1 - zeta**2)
        return (
            y0 * np.exp(-zeta * omega * t) * (np.cos(wd * t) + zeta * omega / wd * np.sin(wd * t))
        )
    r1, r2 = -omega * (zeta - np.sqrt(zeta**2 - 1)), -omega * (zeta + np.sqrt(zeta**2 - 1))
    return y0 * (r2 * np.exp(r1 * t) - r1 * np.exp(r2 * t)) / (r2 - r1)


@pytest.mark.parametrize("case", ["overdamped", "critical", "underdamped"])
def test_decoupled_force_loop_matches_closed_form(case):
    system, scenario = dajax.paper_system(), dajax.paper_scenario(w0=(10.0, -6.0, 0.5))
    gains = dajax.paper_gains(case)
    tr = dajax.rollout(system, gains, scenario, "force_position_decoupled")
    assert not tr.diverged
    t = np.asarray(tr.t)
    for i in range(3):
        exact = second_order_free_response(
            t, float(gains.K_pf[i]), float(gains.K_df[i]), float(scenario.w0[i])
        )
        assert np.max(np.abs(np.asarray(tr.wrench[:, i]) - exact)) <= 1e-5


@pytest.mark.slow
def test_coupled_force_loop_departs_from_closed_form():
    """In the paper's force_position scheme the leader's motion drives the force loop."""
    gains = dajax.paper_gains("critical")
    tr = dajax.rollout(dajax.paper_system(), gains, dajax.paper_scenario(), "force_position")
    exact = second_order_free_response(
        np.asarray(tr.t), float(gains.K_pf[0]), float(gains.K_df[0]), 10.0
    )
    assert np.max(np.abs(np.asarray(tr.wrench[:, 0]) - exact)) > 1e-2


@pytest.mark.slow
@pytest.mark.parametrize("scheme", dajax.SCHEMES)
def test_leader_error_obeys_eq_12(scheme):
    """e'' + K_db e' + K_pb e = H*^-1 J_c^T w along a rollout, with e'' from a fourth-order
    central difference of the simulated joint rates."""
    system, scenario = dajax.paper_system(scheme), dajax.paper_scenario()
    gains = dajax.paper_gains("critical", scheme)
    tr = dajax.rollout(system, gains, scenario, scheme)
    dt = scenario.dt
    q0, qf = tr.q_ref[0], tr.q_ref[-1]
    ref = jax.vmap(lambda t: leader_reference(q0, qf, scenario.motion_time, t))(tr.t)
    e, e_dot = tr.q_b - ref.q, tr.qd_b - ref.qd
    v = tr.qd_b
    qdd_b = (-v[4:] + 8 * v[3:-1] - 8 * v[1:-3] + v[:-4]) / (12 * dt)
    inner = slice(2, -2)
    lhs = qdd_b - ref.qdd[inner] + gains.K_db * e_dot[inner] + gains.K_pb * e[inner]

    def disturbance(q_b, w):
        H, _ = leader_dynamics(system, q_b, jnp.zeros(3))
        return jnp.linalg.solve(H, contact_jacobian(system, q_b).T @ w)

    rhs = jax.vmap(disturbance)(tr.q_b[inner], tr.wrench[inner])
    # Skip the samples next to the reference's acceleration step at the end of the motion.
    k_end = int(round(float(scenario.motion_time) / dt))
    keep = np.abs(np.arange(2, len(tr.t) - 2) - k_end) > 3
    scale = np.max(np.abs(np.asarray(rhs)))
    assert scale > 1.0  # the contact really disturbs the leader
    assert (
        np.max(np.abs(np.asarray(lhs - rhs))[keep]) <= 1e-5 * scale
    )  # fourth-order difference error, ~dt^4 omega_f^4
