"""trajectory_metrics on a hand-made trajectory whose every metric is known in closed form."""

import jax.numpy as jnp
import numpy as np
import pytest

import dajax
from dajax.simulation.metrics import UNITS, move_end


def _trajectory():
    """1 s at 10 ms. The reference moves the payload from (0, 0) to (1, 0) until t = 0.5 s,
    then holds; the payload follows 2 mm behind (in x) while moving, overshoots by 20 mm at
    t = 0.6 s, and is on its end point from t = 0.7 s. The force error is 3 N up to 0.1 s
    (the preload), 1 N while moving, 0.5 N until 0.8 s and 0 after; tau_a steps by 5 N m at
    t = 0.3 s, tau_b ramps at 40 N m/s."""
    t = np.round(np.arange(101) * 0.01, 10)
    s = np.clip(t / 0.5, 0.0, 1.0)
    x_ref = np.stack([s, np.zeros_like(t), np.zeros_like(t)], axis=1)
    x_obj = x_ref.copy()
    x_obj[t < 0.5, 0] -= 2e-3
    x_obj[np.isclose(t, 0.6), 0] += 0.02
    x_obj[(t > 0.5) & (t < 0.6), 0] += 0.01
    q_ref = np.stack([s, 2 * s, -s], axis=1)
    fx = np.where(t <= 0.1, 3.0, np.where(t <= 0.5, 1.0, np.where(t < 0.8, 0.5, 0.0)))
    wrench = np.stack([fx + 2.0, np.zeros_like(t), np.zeros_like(t)], axis=1)  # w_d = (2, 0, 0)
    tau_a = np.zeros((101, 3))
    tau_a[t >= 0.3, 1] = 5.0
    tau_b = np.stack([40.0 * t, np.zeros_like(t), np.zeros_like(t)], axis=1)
    z = jnp.zeros((101, 3))
    return dajax.Trajectory(
        t=jnp.asarray(t), q_a=z, qd_a=z, q_b=z, qd_b=z, q_ref=jnp.asarray(q_ref),
        wrench=jnp.asarray(wrench), tau_a=jnp.asarray(tau_a), tau_b=jnp.asarray(tau_b),
        tau_fb_a=z, tau_fb_b=z, x_obj=jnp.asarray(x_obj), x_obj_ref=jnp.asarray(x_ref),
        diverged=jnp.asarray(False), diverged_step=jnp.asarray(-1),
    )  # fmt: skip


def test_every_metric_of_a_known_trajectory():
    tr = _trajectory()
    t = np.asarray(tr.t)
    assert move_end(tr) == 0.5
    m = dajax.trajectory_metrics(tr, w_d=(2.0, 0.0, 0.0))
    assert set(m) == set(UNITS) | {"diverged", "diverged_step"}
    moving, holding = t <= 0.5, t > 0.5
    force = np.where(t <= 0.1, 3.0, np.where(t <= 0.5, 1.0, np.where(t < 0.8, 0.5, 0.0)))
    expected = {
        "overshoot": 0.02,
        "tracking_peak": 0.02,
        "tracking_settling": 0.61,  # the 10 mm rows end at 0.59, the 20 mm row at 0.6
        "force_peak": 3.0,
        "force_peak_late": 1.0,  # after the 0.2 s transient: the move's 1 N
        "force_rms_move": float(np.sqrt(np.mean(force[moving] ** 2))),
        "force_rms_hold": float(np.sqrt(np.mean(force[holding] ** 2))),
        "force_rms": float(np.sqrt(np.mean(force**2))),
        "force_settling": 0.8,
        "moment_rms": 0.0,
        "torque_peak_a": 5.0,
        "torque_peak_b": 40.0,
        "torque_rate_peak_a": 500.0,  # 5 N m in one 10 ms sample
        "torque_rate_peak_b": 40.0,
        "orientation_peak": 0.0,
    }
    for name, value in expected.items():
        assert m[name] == pytest.approx(value, rel=1e-9, abs=1e-12), name
    assert m["diverged"] is False and m["diverged_step"] == -1
    # A later transient leaves out more; a run shorter than it has no late peak.
    assert dajax.trajectory_metrics(tr, (2.0, 0.0, 0.0), transient=0.55)["force_peak_late"] == 0.5
    assert np.isnan(dajax.trajectory_metrics(tr, (2.0, 0.0, 0.0), transient=2.0)["force_peak_late"])


@pytest.mark.slow
def test_metrics_tell_the_presets_apart_where_the_old_ones_did_not():
    """The paper's 3 s case: force_peak (the preload step) is the same for every preset; the
    settling of the tracking error, the late force peak and the torque rate are not.
    Measured: tracking_settling 1.35 / 0.78 / 0.53 s, force_peak_late 4.71 / 1.38 / 1.37 N,
    torque_rate_peak_a 30,700 / 11,300 / 2,420 N m/s (overdamped / critical / underdamped)."""
    system, scenario = dajax.paper_system(), dajax.paper_scenario()
    m = {
        case: dajax.trajectory_metrics(
            dajax.rollout(system, dajax.paper_gains(case), scenario, "force_position"),
            scenario.w_d,
        )
        for case in dajax.DAMPING_CASES
    }
    over, critical, under = (m[c] for c in ("overdamped", "critical", "underdamped"))
    peaks = [x["force_peak"] for x in (over, critical, under)]
    assert max(peaks) - min(peaks) < 1e-6 * max(peaks)
    settling = [x["tracking_settling"] for x in (over, critical, under)]
    assert settling[0] > settling[1] + 0.2 > settling[2] + 0.4
    assert over["force_peak_late"] > 2 * critical["force_peak_late"]
    rates = [x["torque_rate_peak_a"] for x in (over, critical, under)]
    assert rates[0] > 2 * rates[1] > 4 * rates[2]
    assert all(0 < x["force_rms_hold"] < x["force_rms_move"] for x in (over, critical, under))
