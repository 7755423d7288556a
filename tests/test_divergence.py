"""Divergence is reported, the state freezes, nothing is NaN, and gradients stay finite."""

import jax
import jax.numpy as jnp
import numpy as np

import dajax

SLOW_FORCE_LOOP = dajax.Gains.from_damping(
    (10.0, 1.0), (20.0, 1.0), scheme="force_position"
)  # omega_f = 20 rad/s


def _all_finite(tree):
    return all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(tree))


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


def test_gradient_through_a_diverged_rollout_is_finite():
    system, scenario = dajax.paper_system(), dajax.paper_scenario()

    def loss(gains):
        tr = dajax.rollout(system, gains, scenario, "force_position")
        return jnp.mean(tr.wrench**2) + jnp.mean((tr.x_obj - tr.x_obj_ref) ** 2)

    value, grad = jax.jit(jax.value_and_grad(loss))(SLOW_FORCE_LOOP)
    assert np.isfinite(float(value)) and _all_finite(grad)
    assert any(float(jnp.max(jnp.abs(g))) > 0 for g in jax.tree_util.tree_leaves(grad))


def test_non_finite_state_is_caught_even_with_bounds_disabled():
    """With bounds out of the way, the finiteness check alone must still stop the rollout."""
    scenario = dajax.paper_scenario(max_joint_speed=1e300, max_wrench=1e300)
    tr = dajax.rollout(dajax.paper_system(), SLOW_FORCE_LOOP, scenario, "force_position")
    assert bool(tr.diverged)
    assert _all_finite(tr)
