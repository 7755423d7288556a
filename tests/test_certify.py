"""Stability certificates (dajax.certify) against the presets, the force scheme's threshold,
and long simulations on both sides of the boundary."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dajax
from dajax.model.stability import force_position_threshold

LONG = 10.0  # s: the simulations that check a verdict


def _gains(scheme, omega, zeta=1.0):
    K = dajax.paper_system(scheme).K_pp
    return dajax.Gains.from_damping(dajax.LEADER_PRESET, (omega, zeta), scheme=scheme, K_pp=K)


@pytest.mark.slow
@pytest.mark.parametrize(
    "scheme, margins",
    [
        # (measured: the least damping ratio, overdamped / critical / underdamped)
        ("force_position", (0.8855, 0.7115, 0.2039)),
        ("position_position", (0.9828, 0.7909, 0.1943)),
    ],
)
def test_the_presets_are_certified_stable_at_every_pose(scheme, margins):
    # (the long run's scenario: a certificate does not depend on the horizon, and the
    # force_position program is then the one the grid test below compiles)
    system, scenario = dajax.paper_system(scheme), dajax.paper_scenario(horizon=LONG)
    for case, margin in zip(dajax.DAMPING_CASES, margins):
        c = dajax.certify(system, dajax.paper_gains(case, scheme), scenario, scheme)
        assert c.stable and c.margin == pytest.approx(margin, abs=1e-4), (case, c.margin)
        assert c.times[0] == 0.0 and c.times[-1] == scenario.motion_time
        assert np.all(c.residual < 1e-9)  # (an equilibrium was found at every pose)
        assert np.all(c.growth < 0) and not c.digital and c.abscissa == c.growth.max()
        assert c.damping[c.worst] == c.margin == c.zeta and c.omega > 0
        if scheme == "force_position":
            # The presets' force loop (omega_f = 50 rad/s) against the threshold at the hold.
            q_b = dajax.initial_state(system, scenario).q_ref_end
            expected = 1.0 - (force_position_threshold(system, q_b) / 50.0) ** 2
            assert c.coupling_margin == pytest.approx(expected, rel=1e-6)
            # (a system of NumPy arrays, as a user may build one, is certified the same)
            numpy_system = jax.tree.map(np.asarray, system)
            again = dajax.certify(numpy_system, dajax.paper_gains(case), scenario, scheme)
            assert (again.margin, again.coupling_margin) == (c.margin, c.coupling_margin)
        else:
            assert c.coupling_margin is None


def _boundary(system, scenario, scheme, low, high, stable_above):
    """The force loop's omega_f [rad/s] where certify's verdict flips, by bisection."""
    for _ in range(30):
        mid = 0.5 * (low + high)
        stable = dajax.certify(system, _gains(scheme, mid), scenario, scheme).stable
        if stable == stable_above:
            high = mid
        else:
            low = mid
    return 0.5 * (low + high)


@pytest.mark.slow
@pytest.mark.parametrize(
    "scheme, period, bracket, stable_above",
    [
        ("force_position", 0, (20.0, 60.0), True),  # the coupling (dajax.model.stability)
        ("force_position", 5, (20.0, 60.0), True),  # the same, with 5 ms control
        ("position_position", 10, (40.0, 200.0), False),  # 10 ms control, too fast a loop
    ],
)
def test_verdicts_hold_over_a_long_run_on_a_grid_across_the_boundary(
    scheme, period, bracket, stable_above
):
    """On an omega_f grid from 0.7 to 1.4 times the boundary (zeta_f = 1, the leader's
    preset): gains certified stable do not diverge over 10 s, and gains 10 % or more on the
    unstable side diverge."""
    system = dajax.paper_system(scheme)
    scenario = dajax.paper_scenario(horizon=LONG, control_period_steps=period)
    boundary = _boundary(system, scenario, scheme, *bracket, stable_above)
    if scheme == "force_position" and period == 0:  # (measured: 37.33 against 37.33 rad/s)
        q_b = dajax.initial_state(system, scenario).q_ref_end
        assert boundary == pytest.approx(force_position_threshold(system, q_b), rel=2e-3)
    factors = np.array([0.7, 0.8, 0.9, 1.1, 1.2, 1.4])
    gains = dajax.stack_gains([_gains(scheme, f * boundary) for f in factors])
    diverged = np.asarray(dajax.sweep(system, gains, scenario, scheme).diverged)
    for f, lost in zip(factors, diverged):
        c = dajax.certify(system, _gains(scheme, f * boundary), scenario, scheme)
        assert c.stable == ((f > 1) == stable_above), (f, c.margin)
        assert c.digital == (period > 0)
        assert lost == (not c.stable), (f, c.margin, lost)
        assert (c.abscissa > 0) == (not c.stable), (f, c.abscissa)  # (a growing mode)


def test_bad_arguments_are_refused():
    system, scenario = dajax.paper_system(), dajax.paper_scenario()
    gains = dajax.paper_gains("critical")
    with pytest.raises(ValueError, match="poses must be an integer >= 2"):
        dajax.certify(system, gains, scenario, "force_position", poses=1)
    with pytest.raises(ValueError, match="unknown scheme"):
        dajax.certify(system, gains, scenario, "force")


@pytest.mark.slow
def test_dajax_certify_prints_the_presets_and_refuses_unstable_gains(run_cli, tmp_path):
    done = run_cli("certify", "--schemes", "force_position", "--horizon", LONG)  # (as above)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == "frozen poses along the 2 s move, continuous control:"
    assert [line.split()[:3] for line in lines[1:]] == [
        ["force_position", case, "preset"] for case in dajax.DAMPING_CASES
    ]
    assert all(" stable " in line and "coupling margin +0.443" in line for line in lines[1:])
    # A gains file of a force loop below the threshold: not stable, exit status 3.
    gains = {k: np.asarray(v).tolist() for k, v in _gains("force_position", 30.0).to_dict().items()}
    path = tmp_path / "slow.json"
    path.write_text(json.dumps({**gains, "scheme": "force_position"}))
    slow = run_cli("certify", path, "--horizon", LONG)
    assert slow.returncode == 3, slow.stderr
    assert "slow.json" in slow.stdout and "NOT stable" in slow.stdout


@pytest.mark.slow
def test_tune_reports_the_certificate_and_require_stable_keeps_a_margin():
    """The tuner's result carries its gains' certificate; with ``require_stable`` every step
    keeps the margin (measured, LM from the critical preset on the 0.5 s move: unconstrained,
    cost 345 -> 27.4 at margin 0.213; keeping 0.6, 345 -> 260 at 0.601, steps halved)."""
    system, scenario = dajax.paper_system(), dajax.paper_scenario(horizon=0.5, motion_time=0.5)
    objective = dajax.objective(system, scenario, "force_position")
    start = dajax.paper_gains("critical")
    free = dajax.tune(objective, start, steps=10)
    c = dajax.certify(system, free.gains, scenario, "force_position")
    assert free.certificate.margin == c.margin and free.certificate.margin < 0.3
    assert free.shortened == 0
    path = []
    kept = dajax.tune(
        objective, start, steps=10, require_stable=0.6, on_step=lambda ck: path.append(ck.params)
    )
    assert kept.certificate.margin >= 0.6 and kept.shortened >= 1
    for log_gains in path:  # (every step kept the margin, not only the last)
        gains = dajax.Gains(**vars(jax.tree.map(jnp.exp, log_gains)))
        assert dajax.certify(system, gains, scenario, "force_position").margin >= 0.6
    assert "halved 10 times, still loses the stability margin 0.6" in kept.message
    assert free.final_cost < kept.final_cost < 0.9 * kept.initial_cost
    assert "to keep the stability margin 0.6" in kept.message
    assert dajax.tune(objective, start, steps=1, certify=False).certificate is None
    plain = dajax.tune(lambda g: jnp.sum(jnp.log(g.K_pf) ** 2), start, steps=1)
    assert plain.certificate is None  # (a function of the gains alone: nothing to certify)
    with pytest.raises(ValueError, match=r"init_gains' margin is \+0.711"):
        dajax.tune(objective, start, require_stable=0.75)
    with pytest.raises(ValueError, match="require_stable needs an objective with certify"):
        dajax.tune(lambda g: objective(g)[0], start, require_stable=0.1)
    with pytest.raises(ValueError, match="require_stable is a damping ratio below 1"):
        dajax.tune(objective, start, require_stable=1.0)
