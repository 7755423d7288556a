"""dajax.pole_report: a divergence told apart as the gains' or the integrator's (RK4 at dt)."""

import jax.numpy as jnp
import numpy as np
import pytest

import dajax

SCHEME = "force_position"
SLOW = dajax.Gains.from_damping(dajax.LEADER_PRESET, (20.0, 1.0), scheme=SCHEME)  # unstable
FAST = dajax.Gains.from_damping(dajax.LEADER_PRESET, (500.0, 10.0), scheme=SCHEME)  # ~1e4 1/s
# (one move for every rollout here: the step changes, the program's shape does not)
MOVE = dict(horizon=0.5, motion_time=0.5)


def test_rk4_growth_is_one_on_the_stability_region_edge():
    assert float(dajax.rk4_growth(jnp.asarray(0.0))) == 1.0
    # RK4's stability interval on the real axis ends at -2.7853, on the imaginary at 2 sqrt(2).
    assert float(dajax.rk4_growth(jnp.asarray(-2.7853))) == pytest.approx(1.0, abs=1e-4)
    assert float(dajax.rk4_growth(jnp.asarray(-2.9))) > 1.0 > float(dajax.rk4_growth(-2.7))
    assert float(dajax.rk4_growth(jnp.asarray(2j * np.sqrt(2)))) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.slow
def test_an_integrator_failure_diverges_at_its_step_and_not_at_a_shorter_one():
    system = dajax.paper_system()
    coarse, fine = dajax.paper_scenario(**MOVE), dajax.paper_scenario(**MOVE, dt=2.5e-4)
    report = dajax.pole_report(system, FAST, coarse, SCHEME)
    assert not bool(report.unstable) and bool(report.integrator_limited)
    assert float(report.fastest) * coarse.dt > 2.8 and float(report.growth) > 1.0
    assert bool(dajax.rollout(system, FAST, coarse, SCHEME).diverged)
    # At a step with |lambda| dt inside RK4's region the same gains run clean.
    shorter = dajax.pole_report(system, FAST, fine, SCHEME)
    assert not bool(shorter.integrator_limited) and float(shorter.growth) <= 1.0
    assert not bool(dajax.rollout(system, FAST, fine, SCHEME).diverged)


@pytest.mark.slow
def test_a_control_failure_diverges_whatever_the_step():
    system = dajax.paper_system()
    for dt in (1e-3, 2.5e-4):
        scenario = dajax.paper_scenario(**MOVE, dt=dt)
        report = dajax.pole_report(system, SLOW, scenario, SCHEME)
        assert bool(report.unstable) and not bool(report.integrator_limited)
        assert float(jnp.max(report.poles.real)) > 1.0  # measured: 11.1 1/s
        assert bool(dajax.rollout(system, SLOW, scenario, SCHEME).diverged)


@pytest.mark.slow
def test_the_presets_are_neither_and_digital_control_checks_the_plant_between_samples():
    scenario = dajax.paper_scenario(**MOVE)
    for scheme in ("force_position", "position_position"):
        for case in dajax.DAMPING_CASES:
            report = dajax.pole_report(
                dajax.paper_system(scheme), dajax.paper_gains(case, scheme), scenario, scheme
            )
            assert not bool(report.unstable) and not bool(report.integrator_limited), case
    # Under digital control RK4 integrates the plant with held torques: the fast force loop's
    # poles are not what it integrates, so the step is not the limit there.
    digital = dajax.paper_scenario(**MOVE, control_period_steps=5)
    report = dajax.pole_report(dajax.paper_system(), FAST, digital, SCHEME)
    assert not bool(report.integrator_limited) and float(report.growth) <= 1.0 + 1e-9
    # The held-torque plant is undamped: its growth is 1 to rounding, which is no verdict.
    fine = dajax.paper_scenario(**MOVE, dt=1e-4, control_period_steps=5)
    for scheme in ("force_position", "position_position"):
        gains = dajax.Gains.from_damping(dajax.LEADER_PRESET, (336.0, 1.171), scheme=scheme)
        report = dajax.pole_report(dajax.paper_system(scheme), gains, fine, scheme)
        assert not bool(report.integrator_limited), (scheme, float(report.growth) - 1)


def test_pole_report_refuses_what_rollout_refuses():
    with pytest.raises(ValueError, match="gains must be a Gains"):
        dajax.pole_report(dajax.paper_system(), {"K_pb": 1}, dajax.paper_scenario(), SCHEME)
    with pytest.raises(ValueError, match="unknown scheme"):
        dajax.pole_report(dajax.paper_system(), FAST, dajax.paper_scenario(), "hybrid")
