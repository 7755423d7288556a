"""Divergence is reported, the state freezes, nothing is NaN, and gradients stay finite."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dajax

SLOW_FORCE_LOOP = dajax.Gains.from_damping(
    (10.0, 1.0), (20.0, 1.0), scheme="force_position"
)  # omega_f = 20 rad/s


def _all_finite(tree):
    return all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(tree))


@pytest.mark.slow
def test_paper_scheme_diverges_at_low_force_gain_and_decoupled_does_not():
    system, scenario = dajax.paper_system(), dajax.paper_scenario()
    bad = dajax.rollout(system, SLOW_FORCE_LOOP, scenario, "force_position")
    good = dajax.rollout(system, SLOW_FORCE_LOOP, scenario, "force_position_decoupled")
    assert bool(bad.diverged) and 0 < int(bad.diverged_step) <= scenario.n_steps
    assert not bool(good.diverged) and int(good.diverged_step) == -1
    assert _all_finite(bad) and _all_finite(good)
    k = int(bad.diverged_step)
    for field in ("q_a", "qd_a", "q_b", "qd_b", "wrench", "tau_a", "tau_b", "x_obj"):
        frozen = np.asarray(getattr(bad, field)[k:])
        np.testing.assert_array_equal(frozen, np.broadcast_to(frozen[0], frozen.shape))
        np.testing.assert_array_equal(frozen[0], np.asarray(getattr(bad, field)[k - 1]))
    # The reference keeps going.
    assert not np.allclose(bad.q_ref[k], bad.q_ref[-1])
    # It really was growing before it stopped: the wrench left its 10 N start far behind.
    assert np.max(np.abs(np.asarray(bad.wrench))) > 100.0


@pytest.mark.slow
def test_gradient_through_a_diverged_rollout_is_finite():
    system, scenario = dajax.paper_system(), dajax.paper_scenario()

    def loss(gains):
        tr = dajax.rollout(system, gains, scenario, "force_position")
        return jnp.mean(tr.wrench**2) + jnp.mean((tr.x_obj - tr.x_obj_ref) ** 2)

    value, grad = jax.jit(jax.value_and_grad(loss))(SLOW_FORCE_LOOP)
    assert np.isfinite(float(value)) and _all_finite(grad)
    assert any(float(jnp.max(jnp.abs(g))) > 0 for g in jax.tree_util.tree_leaves(grad))


@pytest.mark.slow
def test_non_finite_state_is_caught_even_with_bounds_disabled():
    """With bounds out of the way, the finiteness check alone must still stop the rollout."""
    scenario = dajax.paper_scenario(max_joint_speed=1e300, max_wrench=1e300)
    tr = dajax.rollout(dajax.paper_system(), SLOW_FORCE_LOOP, scenario, "force_position")
    assert bool(tr.diverged)
    assert _all_finite(tr)


def test_a_discarded_step_evaluates_every_stage_at_its_start():
    """Past a divergence the step is thrown away: its four stages stay at x (so a wild
    closed loop never takes sines of huge angles), which makes it an Euler step there."""
    from dajax.simulation.stepping import _rk4_step

    def field(t, x):
        return jnp.stack([x[1], -(x[0] ** 3)]), x

    x, dt = jnp.asarray([1.5, -0.5]), 0.1
    euler = x + dt * field(0.0, x)[0]
    kept, _ = _rk4_step(field, 0.0, x, dt, jnp.asarray(False))
    dropped, _ = _rk4_step(field, 0.0, x, dt, jnp.asarray(True))
    np.testing.assert_array_equal(np.asarray(dropped), np.asarray(euler))
    np.testing.assert_array_equal(np.asarray(kept), np.asarray(_rk4_step(field, 0.0, x, dt)[0]))
    assert not np.allclose(np.asarray(kept), np.asarray(euler))


@pytest.mark.slow
def test_wild_gains_diverge_with_a_finite_cost():
    """A tuner's rejected trial may scale a gain by e^300: the rollout diverges at once, and
    its cost stays finite, so the trial is simply rejected."""
    system, scenario = dajax.paper_system(), dajax.paper_scenario(horizon=0.5, motion_time=0.5)
    objective = dajax.objective(system, scenario, "force_position")
    preset = dajax.paper_gains("critical", "force_position")
    scale = jnp.asarray([np.exp(300.0), 1.0, 1.0])
    wild = dajax.Gains(preset.K_pb * scale, preset.K_db, preset.K_pf, preset.K_df)
    value, aux = jax.jit(lambda g: objective(g))(wild)
    assert float(aux["divergence"]) > 0.99
    assert np.isfinite(float(value)) and float(value) > 100 * float(objective(preset)[0])
