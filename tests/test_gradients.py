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


def _replace_entry(gains, name, i, value):
    vec = np.asarray(getattr(gains, name)).copy()
    vec[i] = value
    return dataclasses.replace(gains, **{name: vec})


def _central_difference(f, x, rel_step=1e-4):
    h = rel_step * abs(x)
    return (f(x + h) - f(x - h)) / (2 * h)


def _assert_close(ad, fd, what):
    # Relative per entry, with a floor of 1e-6 of the largest entry for near-zero ones.
    floor = 1e-6 * np.max(np.abs(fd))
    err = np.abs(ad - fd) / np.maximum(np.abs(fd), floor)
    assert np.max(err) <= REL_TOL, (what, ad, fd, err)


@pytest.mark.parametrize("scheme", dajax.SCHEMES)
def test_gain_gradients_match_reference_finite_differences(scheme):
    system, gains = dajax.paper_system(scheme), dajax.paper_gains("underdamped", scheme)

    def loss(g):
        return objective(dajax.rollout(system, g, SCENARIO, scheme))

    reverse = jax.grad(loss)(gains)
    forward = jax.jacfwd(loss)(gains)  # one forward pass carrying all 12 tangents
    fd = []
    for name in GAIN_NAMES:
        for i in range(3):
            x0 = float(getattr(gains, name)[i])

            def ref_loss(x, name=name, i=i):
                g = _replace_entry(gains, name, i, x)
                return objective(reference.rollout(system, g, SCENARIO, scheme), np)

            fd.append(_central_difference(ref_loss, x0))
    rev = np.concatenate([np.asarray(getattr(reverse, n)) for n in GAIN_NAMES])
    fwd = np.concatenate([np.asarray(getattr(forward, n)) for n in GAIN_NAMES])
    fd = np.array(fd)
    assert np.all(np.abs(fd) > 0)
    _assert_close(rev, fd, "reverse")
    _assert_close(fwd, fd, "forward")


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
    rev = jax.grad(loss, argnums=(0, 1))(m0, m0)
    fwd = jax.jacfwd(loss, argnums=(0, 1))(m0, m0)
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
