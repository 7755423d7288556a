"""Reduced rollouts (running sums, every k-th row) equal the stacked computation."""

import dataclasses

import jax
import numpy as np
import pytest

import dajax

LIMITS = dict(tau_max_a=np.array([40.0, 20.0, 8.0]), tau_max_b=np.array([150.0, 60.0, 15.0]))
NOISE = dict(sigma_q=np.full(3, 1e-4), sigma_w=np.array([0.5, 0.5, 0.05]))
SLOW_FORCE_LOOP = dajax.Gains.from_damping(
    (10.0, 1.0), (20.0, 1.0), scheme="force_position"
)  # diverges at 0.353 s


def _relative(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300))


@pytest.mark.parametrize(
    "scheme, period",
    [
        ("force_position", 0),
        ("force_position_decoupled", 5),
        ("position_position", 5),
        ("position_position_feedforward", 0),
    ],
)
def test_running_cost_equals_the_cost_of_the_stacked_trajectory(scheme, period):
    """Values and gradients in the 12 gains, with limits and noise on, under digital control
    (period 5) in two schemes and continuous control in the other two: the objective's
    running sums against cost() of the full trajectory."""
    system = dataclasses.replace(dajax.paper_system(scheme), **LIMITS)
    scenario = dajax.paper_scenario(horizon=0.05, motion_time=0.05, control_period_steps=period)
    scenario = dataclasses.replace(scenario, **NOISE)
    key, gains = jax.random.key(4), dajax.paper_gains("underdamped", scheme)
    weights = dajax.CostWeights(effort=0.3, torque_rate=2.0)  # (every term weighted)
    running = dajax.objective(system, scenario, scheme, weights=weights, key=key)

    def stacked(g):
        tr = dajax.rollout(system, g, scenario, scheme, key=key)
        return dajax.cost(tr, weights, scenario.w_d), dajax.cost_terms(tr, weights, scenario.w_d)

    @jax.jit  # (one program for both)
    def both(g):
        return jax.value_and_grad(running, has_aux=True)(g), jax.value_and_grad(
            stacked, has_aux=True
        )(g)

    ((v1, terms1), g1), ((v2, terms2), g2) = both(gains)
    assert _relative(v1, v2) <= 1e-12
    for name in dajax.TERMS:
        assert abs(float(terms1[name]) - float(terms2[name])) <= 1e-12 * abs(float(v2)), name
    for a, b in zip(jax.tree.leaves(g1), jax.tree.leaves(g2)):
        assert _relative(a, b) <= 1e-12
    assert all(np.all(np.asarray(g) != 0) for g in jax.tree.leaves(g2))


def test_reductions_of_a_diverging_rollout_equal_its_trajectory():
    system, scenario = dajax.paper_system(), dajax.paper_scenario()
    tr = dajax.rollout(system, SLOW_FORCE_LOOP, scenario, "force_position")
    assert bool(tr.diverged)
    running = dajax.RunningCost(dajax.CostWeights(), scenario.w_d, scenario.dt)
    out = dajax.reduce_rollout(system, SLOW_FORCE_LOOP, scenario, "force_position", running)
    assert bool(out.diverged) and int(out.diverged_step) == int(tr.diverged_step)
    full = dajax.cost_terms(tr, w_d=scenario.w_d)
    assert float(out.value["divergence"]) == float(full["divergence"]) > 0
    for name in dajax.TERMS:
        assert _relative(out.value[name], full[name]) <= 1e-12, name
    final = np.concatenate([tr.q_a[-1], tr.qd_a[-1], tr.q_b[-1], tr.qd_b[-1]])
    np.testing.assert_array_equal(out.x_final, final)
    # Every 7th row, the frozen ones past divergence included.
    kept = dajax.reduce_rollout(system, SLOW_FORCE_LOOP, scenario, "force_position", dajax.Every(7))
    rows = kept.value
    np.testing.assert_array_equal(rows.k, np.arange(0, scenario.n_steps + 1, 7))
    np.testing.assert_array_equal(rows.lost, rows.k >= int(tr.diverged_step))
    for field in dajax.Trajectory._fields[:-2]:
        expected = np.asarray(getattr(tr, field))[::7]
        if field in ("x_obj", "x_obj_ref"):  # (a row's object_pose against the stacked rows':
            scale = np.max(np.abs(expected))  # rounding, relative to the field's size)
            np.testing.assert_allclose(getattr(rows, field), expected, rtol=0, atol=1e-15 * scale)
        else:
            np.testing.assert_array_equal(getattr(rows, field), expected, err_msg=field)


def test_forward_memory_of_a_reduced_rollout_does_not_grow_with_the_horizon():
    """XLA's own accounting of the compiled programs (no timing): the stacked rollout's
    buffers grow with the number of steps, the running cost's do not."""
    system, gains = dajax.paper_system(), dajax.paper_gains("critical")
    running = dajax.RunningCost(dajax.CostWeights(), np.zeros(3), 1e-3)
    sizes = {}
    for horizon in (0.1, 1.0):
        scenario = dajax.paper_scenario(horizon=horizon, motion_time=0.1)

        def reduced(g, scenario=scenario):
            return dajax.reduce_rollout(system, g, scenario, "force_position", running).value

        def stacked(g, scenario=scenario):
            return dajax.rollout(system, g, scenario, "force_position")

        for name, f in (("reduced", reduced), ("stacked", stacked)):
            m = jax.jit(f).lower(gains).compile().memory_analysis()
            sizes[name, horizon] = m.temp_size_in_bytes + m.output_size_in_bytes
    assert sizes["reduced", 1.0] == sizes["reduced", 0.1]
    assert sizes["stacked", 1.0] > 5 * sizes["stacked", 0.1]


@pytest.mark.parametrize("bad", [0, -1, 2.5, True])
def test_bad_stride_is_a_clear_error(bad):
    with pytest.raises(ValueError, match="stride"):
        dajax.Every(bad)


def test_an_object_that_is_no_reduction_is_refused():
    with pytest.raises(ValueError, match="init, update and finish"):
        dajax.reduce_rollout(
            dajax.paper_system(),
            dajax.paper_gains("critical"),
            dajax.paper_scenario(horizon=0.05, motion_time=0.05),
            "force_position",
            object(),
        )
