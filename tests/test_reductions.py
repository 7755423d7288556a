"""Reduced rollouts (running sums, every k-th row) equal the stacked computation."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dajax

SLOW_FORCE_LOOP = dajax.Gains.from_damping(
    (10.0, 1.0), (20.0, 1.0), scheme="force_position"
)  # diverges at 0.353 s


def _relative(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300))


@pytest.mark.slow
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
    # Equal to issue 16's 1e-12, relative to each field's size: the rows and the stacked
    # trajectory come from two programs that XLA compiles apart, and it may fuse the same
    # arithmetic differently in each, which moves the last bits (a row's object_pose against
    # the stacked rows'; and, since the plant and the controllers share their terms, the
    # last steps before 0.353 s, where this loop blows up and amplifies them: seen 1.2e-15
    # in qd_a).
    for field in dajax.Trajectory._fields[:-2]:
        expected = np.asarray(getattr(tr, field))[::7]
        scale = max(1.0, float(np.max(np.abs(expected))))
        np.testing.assert_allclose(
            getattr(rows, field), expected, rtol=0, atol=1e-12 * scale, err_msg=field
        )


@pytest.mark.slow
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


@pytest.mark.slow
def test_a_reduction_that_cannot_be_hashed_is_folded_as_it_is_now():
    """A user's reduction as a plain dataclass (unhashable): folded with a program of its
    own for each call, so a mutated one gives its new result (the peak of |wrench| over
    the rows, scaled)."""

    @dataclasses.dataclass
    class ScaledPeak:
        scale: float

        def init(self, template, n_rows):
            return jnp.zeros((), template.wrench.dtype)

        def update(self, acc, row):
            return jnp.maximum(acc, jnp.max(jnp.abs(row.wrench)))

        def finish(self, acc, n_rows):
            return self.scale * acc

    system, gains = dajax.paper_system(), dajax.paper_gains("critical")
    scenario = dajax.paper_scenario(horizon=0.05, motion_time=0.05)
    peak = float(np.max(np.abs(dajax.rollout(system, gains, scenario, "force_position").wrench)))
    reduction = ScaledPeak(scale=1.0)
    for scale in (1.0, 2.0):
        reduction.scale = scale
        out = dajax.reduce_rollout(system, gains, scenario, "force_position", reduction)
        assert float(out.value) == pytest.approx(scale * peak, rel=1e-12)
