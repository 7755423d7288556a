"""Structure of the dynamics and the passive energy invariant."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dajax
from dajax.model.dynamics import coriolis_matrix, follower_dynamics, leader_dynamics, total_energy
from dajax.simulation.stepping import passive_rollout

DYNAMICS = {"leader": leader_dynamics, "follower": follower_dynamics}


def _states(n, seed):
    rng = np.random.default_rng(seed)
    return [
        (jnp.asarray(rng.uniform(-np.pi, np.pi, 3)), jnp.asarray(rng.uniform(-3, 3, 3)))
        for _ in range(n)
    ]


@pytest.mark.parametrize("which", DYNAMICS)
@pytest.mark.parametrize("params", ["paper", "random"])
def test_inertia_spd_and_skew_symmetry(which, params, random_system):
    system = dajax.paper_system() if params == "paper" else random_system
    dyn = DYNAMICS[which]
    for q, qd in _states(10, 3):
        H, bias = dyn(system, q, qd)
        np.testing.assert_allclose(H, H.T, atol=1e-14)
        assert np.linalg.eigvalsh(np.asarray(H)).min() > 0
        C = coriolis_matrix(dyn, system, q, qd)
        H_dot = jax.jvp(lambda x: dyn(system, x, qd)[0], (q,), (qd,))[1]
        N = H_dot - 2 * C
        np.testing.assert_allclose(N, -N.T, atol=1e-12)
        # The closed-form bias is the Christoffel C q' plus gravity (the bias at rest).
        g = dyn(system, q, jnp.zeros(3))[1]
        np.testing.assert_allclose(bias, C @ qd + g, atol=1e-12)


def _energy_drift(system, x0, dt=1e-3, n_steps=3000):
    xs = passive_rollout(system, x0, dt, n_steps)
    energy = jax.vmap(lambda x: total_energy(system, x[0:3], x[3:6], x[6:9], x[9:12]))(xs)
    return float(jnp.max(jnp.abs(energy - energy[0])) / jnp.abs(energy[0]))


@pytest.mark.slow
@pytest.mark.parametrize("params", ["paper", "random"])
def test_passive_energy_is_conserved(params, random_system):
    system = dajax.paper_system() if params == "paper" else random_system
    start = dajax.initial_state(system, dajax.paper_scenario()).x
    # Start from the paper's preloaded pose with both arms moving; no torques, 3 s at 1 ms.
    x0 = jnp.concatenate(
        [start[0:3], jnp.array([0.5, -1.0, 0.3]), start[6:9], jnp.array([-0.4, 0.8, 1.0])]
    )
    assert _energy_drift(system, x0) <= 1e-6


@pytest.mark.slow
def test_energy_check_detects_a_wrong_sign(monkeypatch):
    """The energy test can fail: flipping the contact force on the leader breaks it."""
    import dajax.simulation.plant as ro

    system = dajax.paper_system()
    x0 = dajax.initial_state(system, dajax.paper_scenario()).x
    good = _energy_drift(system, x0)
    real = ro.state_terms

    def flipped(*args):
        terms = real(*args)
        return terms._replace(J_c=-terms.J_c)  # the contact force on the leader, reversed

    monkeypatch.setattr(ro, "state_terms", flipped)
    # A step count no other test uses (a static argument): traced afresh with the flipped sign.
    bad = _energy_drift(system, x0, n_steps=2999)
    assert good <= 1e-6 < bad


@pytest.mark.slow
def test_the_3x3_solve_and_its_derivatives_are_those_of_cramers_rule_differentiated():
    """solve3's hand-written derivative (forward, reverse and second order) equals the
    derivative of Cramer's rule itself, and its value solves the system."""
    from dajax.core._linalg import _inverse_times_det, mv, solve3

    def cramer(a, b):
        cof, det = _inverse_times_det(a)
        return mv(cof, b) / det

    rng = np.random.default_rng(3)
    a = jnp.asarray(rng.normal(size=(3, 3)) + 3.0 * np.eye(3))
    b, db, w = (jnp.asarray(rng.normal(size=3)) for _ in range(3))
    da = jnp.asarray(rng.normal(size=(3, 3)))

    def scalar(f):
        return lambda a, b: jnp.sum(w * f(a, b) ** 2)

    np.testing.assert_allclose(a @ solve3(a, b), b, rtol=1e-13, atol=1e-13)
    for got, expected in [
        (jax.jvp(solve3, (a, b), (da, db)), jax.jvp(cramer, (a, b), (da, db))),
        (jax.grad(scalar(solve3), (0, 1))(a, b), jax.grad(scalar(cramer), (0, 1))(a, b)),
        (jax.hessian(scalar(solve3), (0, 1))(a, b), jax.hessian(scalar(cramer), (0, 1))(a, b)),
        (
            jax.vmap(lambda t: jax.jvp(solve3, (a, b), (t, db))[1])(jnp.stack([da, 2 * da])),
            jax.vmap(lambda t: jax.jvp(cramer, (a, b), (t, db))[1])(jnp.stack([da, 2 * da])),
        ),
    ]:
        for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(expected)):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-13)


@pytest.mark.slow
@pytest.mark.parametrize("n", [3, 4])
def test_angle_differences_and_their_derivatives_are_those_of_the_full_matrix(n):
    """The pairs-only cosines and sines, and their hand-written derivative (forward, reverse
    and second order), equal those of cos and sin of the full (n, n) difference matrix."""
    from dajax.model.dynamics import _angle_differences

    def full(theta):
        diff = theta[:, None] - theta[None, :]
        return jnp.cos(diff), jnp.sin(diff)

    rng = np.random.default_rng(n)
    theta, tangent = (jnp.asarray(rng.uniform(-4, 4, n)) for _ in range(2))
    weights = jnp.asarray(rng.normal(size=(2, n, n)))

    def scalar(f):
        return lambda x: jnp.sum(weights[0] * f(x)[0] + weights[1] * f(x)[1])

    for got, expected in [
        (_angle_differences(theta), full(theta)),
        (jax.jvp(_angle_differences, (theta,), (tangent,)), jax.jvp(full, (theta,), (tangent,))),
        (jax.grad(scalar(_angle_differences))(theta), jax.grad(scalar(full))(theta)),
        (jax.hessian(scalar(_angle_differences))(theta), jax.hessian(scalar(full))(theta)),
    ]:
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(expected)):
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


@pytest.mark.slow
@pytest.mark.parametrize("params", ["paper", "random"])
def test_the_leader_is_the_four_link_chain_with_its_last_joint_locked(params, random_system):
    """``leader_dynamics`` (three angles, the payload a fourth body on link 3) equals the
    4-link chain of the leader's links and the payload, its 4th joint locked at 0 (the
    3x3 block and the first 3 entries, at q4 = qd4 = 0): values and forward derivatives."""
    from dajax.model.dynamics import _chain_terms, _levers

    system = dajax.paper_system() if params == "paper" else random_system
    arm, obj = system.leader, system.payload

    def locked_chain(q, qd):
        lengths = jnp.concatenate([arm.lengths, obj.length[None]])
        masses = jnp.concatenate([arm.masses, obj.mass[None]])
        inertias = jnp.concatenate([arm.inertias, obj.inertia[None]])
        S = jnp.tril(jnp.ones((4, 4)))[:, :3]  # theta = S q with q4 = 0
        M, c, g = _chain_terms(_levers(lengths), masses, inertias, S @ q, S @ qd, system.gravity)
        return S.T @ M @ S, S.T @ (c + g)

    for q, qd in _states(10, 5):
        tangent = jnp.asarray(np.random.default_rng(1).normal(size=3))
        for got, expected in [
            (leader_dynamics(system, q, qd), locked_chain(q, qd)),
            (
                jax.jvp(lambda x: leader_dynamics(system, x, qd), (q,), (tangent,))[1],
                jax.jvp(lambda x: locked_chain(x, qd), (q,), (tangent,))[1],
            ),
        ]:
            for a, b in zip(got, expected):
                scale = max(1.0, float(jnp.max(jnp.abs(b))))
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * scale)
