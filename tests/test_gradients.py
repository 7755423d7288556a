"""Forward- and reverse-mode derivatives of the rollout against finite differences of the
NumPy reference (so the check does not trust the JAX code it tests)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dajax
from dajax import reference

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


def _along(gains, d, t):
    """The gains moved by ``t`` along the log-direction ``d`` (12,)."""
    scale = np.exp(t * np.asarray(d)).reshape(4, 3)
    return dajax.Gains(*(np.asarray(getattr(gains, n)) * s for n, s in zip(GAIN_NAMES, scale)))


@pytest.mark.parametrize("scheme", dajax.SCHEMES)
def test_gain_gradients_match_reference_finite_differences(scheme):
    system, gains = dajax.paper_system(scheme), dajax.paper_gains("underdamped", scheme)

    def loss(g):
        return objective(dajax.rollout(system, g, SCENARIO, scheme))

    # (built as pytrees: a tangent has negative entries, which a Gains refuses)
    tangents = jax.tree.unflatten(
        jax.tree.structure(gains),
        [
            np.asarray(getattr(gains, n))[None] * DIRECTIONS[:, 3 * i : 3 * i + 3]
            for i, n in enumerate(GAIN_NAMES)
        ],
    )

    @jax.jit  # (one program for both modes: reverse, and forward along the three directions)
    def derivatives(g, ts):
        return jax.grad(loss)(g), jax.vmap(lambda t: jax.jvp(loss, (g,), (t,))[1])(ts)

    reverse, forward = derivatives(gains, tangents)
    for i, d in enumerate(DIRECTIONS):
        tangent = jax.tree.map(lambda t, i=i: t[i], tangents)
        rev = sum(
            float(jnp.vdot(a, b))
            for a, b in zip(jax.tree.leaves(reverse), jax.tree.leaves(tangent))
        )
        fwd = float(forward[i])

        def ref_loss(t, d=d):
            return objective(reference.rollout(system, _along(gains, d, t), SCENARIO, scheme), np)

        h = 1e-4
        fd = (ref_loss(h) - ref_loss(-h)) / (2 * h)
        assert abs(fd) > 0
        assert abs(rev - fd) <= REL_TOL * abs(fd), ("reverse", rev, fd)
        assert abs(fwd - fd) <= REL_TOL * abs(fd), ("forward", fwd, fd)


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
