"""Forward- and reverse-mode derivatives of the rollout against finite differences of the
NumPy reference (so the check does not trust the JAX code it tests)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import numpy_reference as reference
import pytest

import dajax
from dajax.simulation.plant import noise_draws

GAIN_NAMES = ("K_pb", "K_db", "K_pf", "K_df")
# Short horizon, every wrench component excited, so that all 12 gains matter.
SCENARIO = dajax.paper_scenario(horizon=0.3, motion_time=0.3, w0=(10.0, 10.0, 0.5))
REL_TOL = 1e-4


def objective(tr, np_=jnp):
    """A scalar of the rollout: mean squared wrench plus weighted object tracking error."""
    return np_.mean(tr.wrench**2) + 1e3 * np_.mean((tr.x_obj - tr.x_obj_ref) ** 2)


def _central_difference(f, x, rel_step=1e-4):
    h = rel_step * abs(x)
    return (f(x + h) - f(x - h)) / (2 * h)


#: Directions in the 12 log-gains: the gains move as g exp(t d). Three random ones (fixed
#: seed) check every gain's derivative in combination, at a quarter of the reference rollouts
#: that one central difference per gain needs.
DIRECTIONS = np.random.default_rng(11).normal(size=(3, 12))

#: The gain-derivative check runs with every feature on: torque limits, measurement noise
#: and (in two schemes) digital control, on the move above.
LIMITS = dict(tau_max_a=np.array([40.0, 20.0, 8.0]), tau_max_b=np.array([150.0, 60.0, 15.0]))
NOISE = dict(sigma_q=np.full(3, 1e-4), sigma_w=np.array([0.5, 0.5, 0.05]))
WEIGHTS = dajax.CostWeights(effort=0.3, torque_rate=2.0)  # (every term weighted)


def _along(gains, d, t):
    """The gains moved by ``t`` along the log-direction ``d`` (12,)."""
    scale = np.exp(t * np.asarray(d)).reshape(4, 3)
    return dajax.Gains(*(np.asarray(getattr(gains, n)) * s for n, s in zip(GAIN_NAMES, scale)))


def _relative(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300))


@pytest.mark.slow
@pytest.mark.parametrize(
    "scheme, period",
    [
        ("force_position", 0),
        ("force_position_decoupled", 5),
        ("position_position", 5),
        ("position_position_feedforward", 0),
    ],
)
def test_gain_gradients_match_reference_finite_differences(scheme, period):
    """The tuner's objective (the cost accumulated in the scan) with limits and noise on, and
    digital control in two schemes, against ``cost()`` of the stacked trajectory:

    * equal in value and in each term, to 1e-12 relative;
    * the objective's reverse-mode gradient against the stacked cost's forward-mode
      derivatives along three random directions of all 12 log-gains: equal to 1e-12 of the
      size of the terms each sums;
    * both against central differences of ``cost()`` of the NumPy reference's rollouts, to
      1e-4 relative (the reference's dynamics are independent of the JAX code; ``cost``'s
      values are checked on their own in tests/test_tuning.py)."""
    system = dataclasses.replace(dajax.paper_system(scheme), **LIMITS)
    scenario = dataclasses.replace(SCENARIO, control_period_steps=period, **NOISE)
    key, gains = jax.random.key(4), dajax.paper_gains("underdamped", scheme)
    running = dajax.objective(system, scenario, scheme, weights=WEIGHTS, key=key)

    def stacked(g):
        tr = dajax.rollout(system, g, scenario, scheme, key=key)
        return dajax.cost(tr, WEIGHTS, scenario.w_d), dajax.cost_terms(tr, WEIGHTS, scenario.w_d)

    # (built as pytrees: a tangent has negative entries, which a Gains refuses)
    tangents = jax.tree.unflatten(
        jax.tree.structure(gains),
        [
            np.asarray(getattr(gains, n))[None] * DIRECTIONS[:, 3 * i : 3 * i + 3]
            for i, n in enumerate(GAIN_NAMES)
        ],
    )

    @jax.jit  # (one program: reverse mode of the one, forward mode of the other)
    def derivatives(g, ts):
        return (
            jax.value_and_grad(running, has_aux=True)(g),
            jax.vmap(lambda t: jax.jvp(stacked, (g,), (t,)))(ts),
        )

    ((v1, terms1), reverse), ((v2, terms2), (forward, _)) = derivatives(gains, tangents)
    v2, terms2 = v2[0], {name: t[0] for name, t in terms2.items()}  # (the same in each row)
    assert _relative(v1, v2) <= 1e-12
    for name in dajax.TERMS:
        assert abs(float(terms1[name]) - float(terms2[name])) <= 1e-12 * abs(float(v2)), name
    assert all(np.all(np.asarray(g) != 0) for g in jax.tree.leaves(reverse))

    noise = np.asarray(noise_draws(key, scenario.n_steps), float)
    reference_cost = jax.jit(lambda tr: dajax.cost(tr, WEIGHTS, scenario.w_d))
    for i, d in enumerate(DIRECTIONS):
        tangent = jax.tree.map(lambda t, i=i: t[i], tangents)
        products = [
            np.asarray(a) * np.asarray(b)
            for a, b in zip(jax.tree.leaves(reverse), jax.tree.leaves(tangent))
        ]
        rev, size = (
            sum(float(p.sum()) for p in products),
            sum(float(abs(p).sum()) for p in products),
        )
        fwd = float(forward[i])
        assert abs(rev - fwd) <= 1e-12 * size, ("reverse against forward", rev, fwd, size)

        def ref_loss(t, d=d):
            tr = reference.rollout(system, _along(gains, d, t), scenario, scheme, noise=noise)
            return float(reference_cost(tr))

        h = 1e-4
        fd = (ref_loss(h) - ref_loss(-h)) / (2 * h)
        assert abs(fd) > 0
        assert abs(rev - fd) <= REL_TOL * abs(fd), ("reverse", rev, fd)
        assert abs(fwd - fd) <= REL_TOL * abs(fd), ("forward", fwd, fd)


@pytest.mark.slow
def test_gradients_in_plant_and_model_parameters():
    """d/d(payload mass) of the plant and of the controllers' model, in both modes."""
    scheme, gains = "force_position", dajax.paper_gains("critical")
    plant = dajax.paper_system()

    def with_mass(system, m):
        return dataclasses.replace(system, payload=dataclasses.replace(system.payload, mass=m))

    def loss(m_plant, m_model):
        tr = dajax.rollout(
            with_mass(plant, m_plant), gains, SCENARIO, scheme, model=with_mass(plant, m_model)
        )
        return objective(tr)

    m0 = 0.5
    # (one program for both modes)
    rev, fwd = jax.jit(
        lambda a, b: (jax.grad(loss, argnums=(0, 1))(a, b), jax.jacfwd(loss, argnums=(0, 1))(a, b))
    )(m0, m0)
    for arg in (0, 1):

        def ref_loss(m, a=arg):
            m_plant, m_model = (m, m0) if a == 0 else (m0, m)
            tr = reference.rollout(
                with_mass(plant, m_plant), gains, SCENARIO, scheme, model=with_mass(plant, m_model)
            )
            return objective(tr, np)

        fd = _central_difference(ref_loss, m0)
        assert abs(fd) > 0
        assert abs(float(rev[arg]) - fd) <= REL_TOL * abs(fd)
        assert abs(float(fwd[arg]) - fd) <= REL_TOL * abs(fd)


def test_a_gain_gradient_over_a_short_move_matches_reference_differences():
    """The fast tier's gradient check (``pytest -m "not slow"``): the reverse-mode gradient
    of :func:`objective` over a 50-step rollout (force_position, no limits, noise or digital
    control), along one random direction of the 12 log-gains, against a central difference
    of the NumPy reference's rollouts, to REL_TOL."""
    system, scheme = dajax.paper_system(), "force_position"
    scenario = dajax.paper_scenario(horizon=0.05, motion_time=0.05, w0=(10.0, 10.0, 0.5))
    gains, d = dajax.paper_gains("underdamped"), DIRECTIONS[0]
    loss = jax.jit(jax.grad(lambda g: objective(dajax.rollout(system, g, scenario, scheme))))
    grad = loss(gains)
    along = sum(
        float(np.sum(np.asarray(getattr(grad, n)) * np.asarray(getattr(gains, n)) * d[3 * i :][:3]))
        for i, n in enumerate(GAIN_NAMES)
    )

    def ref_loss(t):
        return objective(reference.rollout(system, _along(gains, d, t), scenario, scheme), np)

    h = 1e-4
    difference = (ref_loss(h) - ref_loss(-h)) / (2 * h)
    assert abs(along - difference) <= REL_TOL * abs(difference), (along, difference)
