"""jit against no-jit, and no retracing when only values change."""

import jax
import numpy as np
import pytest

import dajax
import dajax.simulation.rollouts as simulation


@pytest.mark.slow
def test_jit_matches_no_jit():
    scenario = dajax.paper_scenario(horizon=0.002, motion_time=0.002)
    for scheme in dajax.SCHEMES:
        system, gains = dajax.paper_system(scheme), dajax.paper_gains("underdamped", scheme)
        jitted = dajax.rollout(system, gains, scenario, scheme)
        with jax.disable_jit():
            eager = dajax.rollout(system, gains, scenario, scheme)
        for field, a, b in zip(dajax.Trajectory._fields, jitted, eager):
            # Rounding differs between fused (jit) and op-by-op code; it scales with the size
            # of the terms summed, so the bound is relative to the field's largest entry
            # (tau_b reaches 1.6e6 N m in this 2 ms move; its 5 N m entries cancel such terms).
            scale = max(1.0, float(np.max(np.abs(np.asarray(b, float)))))
            np.testing.assert_allclose(
                np.asarray(a),
                np.asarray(b),
                rtol=1e-12,
                atol=1e-12 * scale,
                err_msg=f"{scheme} {field}",
            )


def test_no_retrace_when_only_gain_values_change(monkeypatch):
    # A max_wrench no other test uses (a static field): the first call here must trace afresh.
    scenario = dajax.paper_scenario(horizon=0.2, motion_time=0.2, max_wrench=1.2345e4)
    system = dajax.paper_system()
    traces = []
    original = simulation.continuous_stepper

    def counting(*args):
        traces.append(1)
        return original(*args)

    monkeypatch.setattr(simulation, "continuous_stepper", counting)
    user_jit = jax.jit(lambda g: dajax.rollout(system, g, scenario, "force_position").wrench)
    for call in (lambda g: dajax.rollout(system, g, scenario, "force_position").q_a, user_jit):
        call(
            dajax.Gains.from_damping(dajax.LEADER_PRESET, (50.0, 1.0), scheme="force_position")
        ).block_until_ready()
        assert len(traces) == 1  # traced once, on the very first call (then cached, also
        after_first_call = len(traces)  # as a trace inside the user's jit)
        for omega in (30.0, 45.0, 60.0, 80.0):
            call(
                dajax.Gains.from_damping((12.0, 0.9), (omega, 0.7), scheme="force_position")
            ).block_until_ready()
        assert len(traces) == after_first_call
