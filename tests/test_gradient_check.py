"""dajax.gradient_check: reverse mode, forward mode and central differences, compared."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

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


def _rough(g, amplitude):
    """``_smooth`` plus a term rough at the differences' scale that autodiff does not see
    (stop_gradient): as a long rollout's rounding is to the differences."""
    phase = 1e8 * (jnp.sum(jnp.log(g.K_pb)) + jnp.sum(jnp.log(g.K_df)))
    return _smooth(g) + jax.lax.stop_gradient(amplitude * jnp.sin(phase))


@pytest.mark.parametrize("amplitude, factor", [(0.0, 1.0), (5e-6, 10.0), (2e-5, 100.0)])
def test_the_step_grows_where_the_differences_do_not_settle(amplitude, factor):
    """Noise of ``amplitude`` spoils the differences at eps^(1/3) (measured: 5e-6 leaves
    |D(h) - R| at 4.6e-5 of R only at 10 h; 2e-5 needs 100 h), and the check moves to the
    first step where they settle, and trusts the gradient there."""
    c = dajax.gradient_check(lambda g: _rough(g, amplitude), dajax.paper_gains("critical"))
    assert c.ok and c.step == pytest.approx(factor * np.finfo(float).eps ** (1 / 3))
    assert np.all(c.fd_error <= c.tolerance * np.abs(c.richardson))


def test_a_wrong_derivative_is_caught_and_named():
    with pytest.warns(dajax.GradientWarning, match="a derivative rule .* is wrong"):
        c = dajax.gradient_check(lambda g: _scaled(g.K_pf), dajax.paper_gains("critical"))
    assert not c.ok and "finite differences, which settle" in c.warning
    np.testing.assert_allclose(c.reverse, 1.1 * c.richardson, rtol=1e-6)
    assert np.all(c.mismatch > 0.05)
    # The two modes agree with each other, both 10 % off the differences.
    assert c.relative_error["reverse/forward"] < 1e-12
    assert c.relative_error["reverse/central"] == pytest.approx(0.1, rel=1e-5)
    assert c.cosine["reverse/central"] == pytest.approx(1.0, abs=1e-12)  # (same direction)
    assert "verdict: " + c.warning in c.table()


@pytest.mark.slow
def test_the_rollout_gradient_passes_at_a_preset_and_at_a_diverging_start():
    """(measured, 0.5 s move: mismatch at most 3e-7 at the critical preset, 1.4e-6 from a
    force loop that diverges at 0.35 s)"""
    scenario = dajax.paper_scenario(horizon=0.5, motion_time=0.5)
    objective = dajax.objective(dajax.paper_system(), scenario, "force_position")
    slow = dajax.Gains.from_damping((10.0, 1.0), (20.0, 1.0), scheme="force_position")
    for gains in (dajax.paper_gains("critical"), slow):
        c = dajax.gradient_check(objective, gains)
        assert c.ok and c.warning is None, c.mismatch
        np.testing.assert_allclose(c.reverse, c.forward, rtol=1e-10)
        assert all(abs(x - 1) < 1e-9 for x in c.cosine.values()), c.cosine
    assert np.all(c.lost > 0.25)  # (the slow force loop diverges at every point differenced)


@pytest.mark.slow
def test_a_check_of_an_objective_of_the_same_structure_compiles_nothing_new():
    """The check's derivatives and differences are module-level programs taking the
    objective's arrays: other weights and other gains reuse them (as tune's step does);
    before, every call traced and compiled its own."""
    from dajax.tuning import gradient_quality

    scenario = dajax.paper_scenario(horizon=0.5, motion_time=0.5)
    system = dajax.paper_system()
    first = dajax.gradient_check(
        dajax.objective(system, scenario, "force_position"), dajax.paper_gains("critical")
    )
    programs = gradient_quality._modes._cache_size(), gradient_quality._values._cache_size()
    assert min(programs) >= 1  # (the first check compiled them where they are kept)
    heavier = dajax.objective(
        system, scenario, "force_position", weights=dajax.CostWeights(force=3.0)
    )
    second = dajax.gradient_check(heavier, dajax.paper_gains("underdamped"))
    assert first.ok and second.ok
    assert not np.allclose(first.reverse, second.reverse)
    assert (gradient_quality._modes._cache_size(), gradient_quality._values._cache_size()) == (
        programs
    )


def test_an_objective_that_cannot_be_hashed_is_checked_as_it_is_now():
    """An unhashable callable (a plain dataclass instance) gets programs of its own for each
    check, so a mutated one is checked as it is now, never with a stale program."""

    @dataclasses.dataclass
    class Scaled:
        scale: float

        def __call__(self, g):
            return self.scale * _smooth(g)

    objective, gains = Scaled(scale=1.0), dajax.paper_gains("critical")
    first = dajax.gradient_check(objective, gains)
    objective.scale = 3.0
    second = dajax.gradient_check(objective, gains)
    assert first.ok and second.ok
    np.testing.assert_allclose(second.reverse, 3.0 * first.reverse, rtol=1e-12)


@pytest.mark.slow
def test_an_objective_with_a_cost_that_cannot_be_hashed_is_never_served_a_stale_program():
    """dajax.objective(cost=...) with a plain dataclass as the cost: the objective's own
    hash leaves its static fields out, and jit matches them by ==, so a shared program
    would keep the old weight after the cost is mutated; checked and tuned afresh instead."""

    @dataclasses.dataclass
    class Weighted:
        weight: float

        def __call__(self, tr):
            return self.weight * jnp.mean(tr.wrench**2)

    scenario = dajax.paper_scenario(horizon=0.05, motion_time=0.05)
    cost, gains = Weighted(1.0), dajax.paper_gains("critical")
    objective = dajax.objective(dajax.paper_system(), scenario, "force_position", cost=cost)
    checks, starts = [], []
    for weight in (1.0, 3.0):
        cost.weight = weight
        checks.append(dajax.gradient_check(objective, gains, directions=1))
        starts.append(dajax.tune(objective, gains, dajax.Adam(), steps=1).initial_cost)
    np.testing.assert_allclose(checks[1].reverse, 3.0 * checks[0].reverse, rtol=1e-12)
    assert starts[1] == pytest.approx(3.0 * starts[0], rel=1e-12)


@pytest.mark.slow
def test_the_warning_fires_where_the_divergence_step_changes():
    """A diverging rollout's cost is piecewise smooth: it jumps where the step at which
    the divergence is detected changes. Found by bisection along the check's direction,
    with the differenced points on both sides of the jump: the differences see it, reverse
    and forward mode do not, and the check says so (measured: mismatch 1.0, the differences
    -3e9 against a derivative of 3.7e4)."""
    scenario = dajax.paper_scenario(horizon=0.5, motion_time=0.5)
    objective = dajax.objective(dajax.paper_system(), scenario, "force_position")
    slow = dajax.Gains.from_damping((10.0, 1.0), (20.0, 1.0), scheme="force_position")
    y0, unravel = ravel_pytree(jax.tree.map(jnp.log, slow))
    # (three directions, as the test above: the same compiled programs; the jump is sought
    # along the first)
    v = dajax.gradient_check(objective, slow).directions[0]

    @jax.jit
    def lost(t):
        return objective(jax.tree.map(jnp.exp, unravel(y0 + t * v)))[1]["divergence"]

    a, b = 0.0, -0.05  # (lost 0.304 and 0.302 of the horizon: measured)
    assert lost(a) != lost(b)
    while abs(b - a) > 1e-7:  # (< h / 2 = 3e-6: the jump between y - h/2 v and y + h/2 v)
        middle = (a + b) / 2
        a, b = (middle, b) if lost(middle) == lost(a) else (a, middle)
    at_jump = dajax.Gains(**vars(jax.tree.map(jnp.exp, unravel(y0 + (a + b) / 2 * v))))
    with pytest.warns(dajax.GradientWarning, match="near divergence"):
        c = dajax.gradient_check(objective, at_jump)
    assert not c.ok and c.mismatch[0] > 0.5
    np.testing.assert_allclose(c.reverse, c.forward, rtol=1e-10)  # (the modes agree)
    assert len(set(c.lost[0])) == 2  # (the differenced points lie on both sides)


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
