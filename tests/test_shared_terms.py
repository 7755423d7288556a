"""The plant and the controllers share one evaluation of the model's terms at a state
(``dajax.model.dynamics.state_terms``) when the controllers read the plant's own state with the
plant as their model; sharing must change no value, and every law must give the same torques
whether it is handed the terms or computes them."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dajax
from dajax.model.controllers import FOLLOWER_LAWS, Measurement, measured_terms, takes_terms
from dajax.model.dynamics import (
    contact_jacobian,
    contact_jdot_qdot,
    contact_offset,
    follower_dynamics,
    leader_dynamics,
    state_terms,
)
from dajax.model.kinematics import pose_jacobian, pose_jdot_qdot


def an_equal_model(system):
    """The same plant as a distinct object: the controllers then compute their own terms."""
    return jax.tree.map(lambda a: a, system)


def assert_close(a, b, what, rtol=1e-12):
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(1.0, float(np.max(np.abs(a))))
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * scale, err_msg=what)


@pytest.mark.slow
@pytest.mark.parametrize("scheme", dajax.SCHEMES)
def test_sharing_the_plants_terms_changes_no_value_or_gradient(scheme):
    system, gains = dajax.paper_system(scheme), dajax.paper_gains("underdamped", scheme)
    scenario = dajax.paper_scenario(horizon=0.4, motion_time=0.4, w0=(5.0, -8.0, 0.3))
    model = an_equal_model(system)
    assert model is not system
    shared = dajax.rollout(system, gains, scenario, scheme)
    separate = dajax.rollout(system, gains, scenario, scheme, model=model)
    for field, a, b in zip(dajax.Trajectory._fields, shared, separate):
        assert_close(a, b, field)

    def value_and_grad(model):
        objective = dajax.objective(system, scenario, scheme, model=model)
        return jax.jit(jax.value_and_grad(lambda g: objective(g)[0]))(gains)

    (v1, g1), (v2, g2) = value_and_grad(None), value_and_grad(model)
    assert_close(v1, v2, "cost")
    for i, (a, b) in enumerate(zip(jax.tree.leaves(g1), jax.tree.leaves(g2))):
        assert_close(a, b, f"d cost / d gains, leaf {i}", rtol=1e-10)


def test_state_terms_are_the_dynamics_and_kinematics_at_the_state():
    system = dajax.paper_system()
    rng = np.random.default_rng(3)
    q_a, qd_a, q_b, qd_b = (jnp.asarray(rng.normal(size=3)) for _ in range(4))
    terms = state_terms(system, q_a, qd_a, q_b, qd_b)
    lengths = system.follower.lengths
    expected = {
        "H_a": follower_dynamics(system, q_a, qd_a)[0],
        "b_a": follower_dynamics(system, q_a, qd_a)[1],
        "J_a": pose_jacobian(lengths, q_a),
        "Jd_a": pose_jdot_qdot(lengths, q_a, qd_a),
        "H_b": leader_dynamics(system, q_b, qd_b)[0],
        "b_b": leader_dynamics(system, q_b, qd_b)[1],
        "J_c": contact_jacobian(system, q_b),
        "Jd_c": contact_jdot_qdot(system, q_b, qd_b),
        "dx": contact_offset(system, q_a, q_b),
    }
    assert set(expected) == set(terms._fields)
    for name, value in expected.items():
        np.testing.assert_array_equal(getattr(terms, name), value, err_msg=name)


@pytest.mark.parametrize("scheme", dajax.SCHEMES)
def test_a_law_handed_the_terms_gives_the_torques_it_computes_without_them(scheme):
    model, gains = dajax.paper_system(scheme), dajax.paper_gains("critical", scheme)
    rng = np.random.default_rng(5)
    m = Measurement(*(jnp.asarray(rng.normal(size=3)) for _ in Measurement._fields))
    w_d, v = jnp.asarray([1.0, -2.0, 0.1]), jnp.asarray(rng.normal(size=3))
    law = FOLLOWER_LAWS[scheme]
    assert takes_terms(law)
    alone = jax.jit(lambda m: law(model, gains, w_d, v, m))(m)
    handed = jax.jit(lambda m: law(model, gains, w_d, v, m, terms=measured_terms(model, m)))(m)
    for a, b in zip(alone, handed):
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_a_users_law_is_called_with_five_arguments():
    def users_law(model, gains, w_d, v, m):
        return FOLLOWER_LAWS["position_position"](model, gains, w_d, v, m)

    assert not takes_terms(users_law)
    scheme = "position_position"
    system, gains = dajax.paper_system(scheme), dajax.paper_gains("critical", scheme)
    scenario = dajax.paper_scenario(horizon=0.2, motion_time=0.2)
    built_in = dajax.rollout(system, gains, scenario, scheme)
    users = dajax.rollout(system, gains, scenario, users_law)
    for field, a, b in zip(dajax.Trajectory._fields, built_in, users):
        assert_close(a, b, field)
