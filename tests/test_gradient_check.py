"""dajax.gradient_check: reverse mode, forward mode and central differences, compared."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dajax


def _smooth(g):
    """A smooth function of the gains with a known gradient."""
    return jnp.sum(g.K_pb**2) + jnp.sum(jnp.sqrt(g.K_pf)) + jnp.sum(g.K_db * g.K_df)


@jax.custom_jvp
def _scaled(x):
    return jnp.sum(x**2)


@_scaled.defjvp
def _scaled_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    return _scaled(x), 2.2 * jnp.sum(x * dx)  # (a wrong derivative: 1.1 times the true one)


def test_a_correct_gradient_passes_and_the_three_derivatives_agree():
    c = dajax.gradient_check(_smooth, dajax.paper_gains("critical"), directions=4)
    assert c.ok and c.directions.shape == (4, 12)
    np.testing.assert_allclose(np.linalg.norm(c.directions, axis=1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(c.reverse, c.forward, rtol=1e-12)
    assert np.all(c.mismatch < 1e-8) and c.step == pytest.approx(np.finfo(float).eps ** (1 / 3))
    assert np.all(c.fd_error < 1e-6 * np.abs(c.richardson))


def test_a_wrong_derivative_is_caught():
    c = dajax.gradient_check(lambda g: _scaled(g.K_pf), dajax.paper_gains("critical"))
    assert not c.ok
    np.testing.assert_allclose(c.reverse, 1.1 * c.richardson, rtol=1e-6)
    assert np.all(c.mismatch > 0.05)


def test_the_rollout_gradient_passes_at_a_preset_and_at_a_diverging_start():
    """(measured, 0.5 s move: mismatch at most 3e-7 at the critical preset, 1.4e-6 from a
    force loop that diverges at 0.35 s)"""
    scenario = dajax.paper_scenario(horizon=0.5, motion_time=0.5)
    objective = dajax.objective(dajax.paper_system(), scenario, "force_position")
    slow = dajax.Gains.from_damping((10.0, 1.0), (20.0, 1.0), scheme="force_position")
    for gains in (dajax.paper_gains("critical"), slow):
        c = dajax.gradient_check(objective, gains)
        assert c.ok, c.mismatch
        np.testing.assert_allclose(c.reverse, c.forward, rtol=1e-10)


@pytest.mark.parametrize(
    "options, match",
    [
        (dict(directions=0), "directions must be an integer >= 1"),
        (dict(seed=-1), "seed must be an integer >= 0"),
        (dict(tolerance=0.0), "tolerance must be a finite number > 0"),
    ],
)
def test_bad_arguments_are_refused(options, match):
    with pytest.raises(ValueError, match=match):
        dajax.gradient_check(_smooth, dajax.paper_gains("critical"), **options)
    with pytest.raises(ValueError, match="objective must be a callable"):
        dajax.gradient_check(3, dajax.paper_gains("critical"))


def test_float32_uses_its_own_step_and_tolerance():
    gains = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), dajax.paper_gains("critical"))
    c = dajax.gradient_check(_smooth, gains)
    assert c.ok and c.tolerance == pytest.approx(1e-2)  # (measured mismatch: at most 7e-4)
    assert c.step == pytest.approx(float(np.finfo(np.float32).eps) ** (1 / 3))
