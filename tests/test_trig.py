"""dajax.core._trig.sincos: float64 sine and cosine from multiply-adds, against NumPy's."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dajax
from dajax.core._trig import LIMIT, cos, sin, sincos

sincos_jit = jax.jit(sincos)


def _ulps(got, want):
    """|got - want| in units of the last place of ``want`` (of the smallest normal near 0)."""
    return np.abs(got - want) / np.spacing(np.maximum(np.abs(want), np.finfo(float).tiny))


@pytest.mark.parametrize("scale", [1.0, 40.0, 1e4, LIMIT])
def test_sincos_is_within_two_units_in_the_last_place_of_numpy(scale):
    x = np.random.default_rng(0).uniform(-scale, scale, 100_000)
    # and next to multiples of pi/2, where the reduced argument (and a result) is tiny
    near = np.concatenate([np.arange(-40, 41) * (np.pi / 4), np.arange(-2000, 2001) * (np.pi / 2)])
    x = np.concatenate([x, near, [0.0, -0.0, 1e-300, -5e-324]])
    s, c = map(np.asarray, sincos_jit(jnp.asarray(x)))
    assert _ulps(s, np.sin(x)).max() <= 2 and _ulps(c, np.cos(x)).max() <= 2
    assert np.all(np.abs(s - np.sin(x)) <= 2.3e-16) and np.all(np.abs(c - np.cos(x)) <= 2.3e-16)


def test_sincos_is_nan_where_it_cannot_reduce_and_for_nan_and_infinity():
    x = jnp.array([np.nan, np.inf, -np.inf, np.nextafter(LIMIT, np.inf), -1e300, LIMIT])
    s, c = map(np.asarray, sincos_jit(x))
    assert np.all(np.isnan(s[:5])) and np.all(np.isnan(c[:5]))
    assert np.isfinite(s[5]) and np.isfinite(c[5])


def test_sincos_derivatives_are_cos_and_minus_sin():
    x = jnp.linspace(-7.0, 7.0, 29)
    assert np.allclose(jax.vmap(jax.grad(sin))(x), np.cos(x), rtol=0, atol=3e-16)
    assert np.allclose(jax.vmap(jax.grad(cos))(x), -np.sin(x), rtol=0, atol=3e-16)
    assert np.allclose(jax.vmap(jax.hessian(sin))(x), -np.sin(x), rtol=0, atol=3e-16)
    _, tangent = jax.jvp(sincos, (x,), (2.0 * jnp.ones_like(x),))
    assert np.allclose(tangent[0], 2 * np.cos(x), atol=5e-16)
    assert np.allclose(tangent[1], -2 * np.sin(x), atol=5e-16)


def test_float32_uses_jax_sine_and_cosine():
    x = jnp.linspace(-7.0, 7.0, 29, dtype=jnp.float32)
    s, c = sincos_jit(x)
    assert s.dtype == c.dtype == jnp.float32
    assert np.array_equal(s, jnp.sin(x)) and np.array_equal(c, jnp.cos(x))


@pytest.mark.slow
def test_the_float64_closed_loop_has_no_library_sine_or_cosine():
    """The rollout's field, its jvp and its vjp: every sine and cosine is sincos's
    polynomial, which XLA vectorises, none a call to the C library's scalar functions."""
    system, scenario = (
        dajax.paper_system("force_position"),
        dajax.paper_scenario(horizon=0.01, motion_time=0.01),
    )
    gains = dajax.paper_gains("critical", "force_position")
    field = dajax.closed_loop_field(system, gains, scenario, "force_position")
    x = dajax.initial_state(system, scenario).x
    programs = {
        "field": jax.jit(field).lower(0.0, x),
        "jvp": jax.jit(lambda x, v: jax.jvp(lambda y: field(0.0, y), (x,), (v,))).lower(x, x),
        "vjp": jax.jit(lambda x: jax.grad(lambda y: field(0.0, y).sum())(x)).lower(x),
    }
    for name, lowered in programs.items():
        text = lowered.as_text()
        assert "stablehlo.sine" not in text and "stablehlo.cosine" not in text, name
