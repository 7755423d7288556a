"""Torque limits, measurement noise and digital (sampled, zero-order-hold) control.

Each feature is checked against the independent NumPy reference with the feature on, plus
the properties that define it. Rollouts are 0.2 s and share a few compiled configurations.
"""

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import numpy_reference as reference
import pytest

import dajax
from dajax.simulation.plant import noise_draws, saturate

PARITY_ATOL = 1e-8  # as tests/test_parity.py, relative to max(1, field size)
FLOAT32_REL = 2e-3  # as tests/test_float32.py

# A short move keeps torques moderate; 0.2 s = 200 steps.
SCENARIO = dajax.paper_scenario(horizon=0.2, motion_time=0.2, x_end=(1.4, 0.02, 0.0))
NOISE = dict(sigma_q=1e-4, sigma_qd=1e-3, sigma_w=0.1, sigma_w_rate=1.0)
# Unlimited torques reach about (85, 37, 8) N m (follower) and (35, 35, 7) N m (leader) here.
LIMITS = dict(tau_max_a=(60.0, 30.0, np.inf), tau_max_b=(30.0, 30.0, 5.0))


def assert_parity(tr, ref):
    for name in dajax.Trajectory._fields:
        a, b = np.asarray(getattr(tr, name), float), np.asarray(getattr(ref, name), float)
        scale = max(1.0, float(np.max(np.abs(b))))
        assert np.max(np.abs(a - b)) <= PARITY_ATOL * scale, (name, np.max(np.abs(a - b)))


def assert_equal(tr_a, tr_b):
    for name, a, b in zip(dajax.Trajectory._fields, tr_a, tr_b):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)


def draws(key, scenario):
    return np.asarray(noise_draws(key, scenario.n_steps), float)


def test_saturate_is_exact_below_the_knee_bounded_and_the_identity_without_a_limit():
    limit = jnp.array([50.0, 50.0, jnp.inf])
    # Exactly the command up to the knee (0.9 of the limit), on both sides of zero.
    for t in (0.0, 1e-300, 3.0, 20.0, 44.999, 45.0):
        for sign in (1.0, -1.0):
            tau = jnp.array([sign * t, -sign * t, 250.0])
            assert np.array_equal(np.asarray(saturate(tau, limit)), np.asarray(tau))
    # Strictly inside the limit beyond the knee, monotone, and as the reference says.
    tau = np.concatenate([np.linspace(-5e4, 5e4, 2001), np.geomspace(45.0, 5e7, 200)])
    out = np.asarray(jax.vmap(lambda t: saturate(jnp.array([t, t, t]), limit))(tau))
    assert np.all(np.abs(out[:, :2]) < 50.0) and np.array_equal(out[:, 2], tau)
    assert np.all(np.diff(out[:2001, 0]) > 0)
    for t, row in zip(tau[::50], out[::50]):
        np.testing.assert_allclose(reference.saturate([t, t, t], limit), row, rtol=1e-14)
    np.testing.assert_allclose(out[-1, 0], 50.0, rtol=1e-12)  # it approaches the limit
    # Reverse mode through an inf limit: finite, d/dtau = 1 and d/dlimit = 0 there.
    tau = jnp.array([-400.0, 3.0, 250.0])
    d_tau, d_limit = jax.jacrev(saturate, argnums=(0, 1))(tau, limit)
    assert np.all(np.isfinite(d_tau)) and np.all(np.isfinite(d_limit))
    assert float(d_tau[2, 2]) == 1.0 and float(d_limit[2, 2]) == 0.0
    assert float(d_tau[1, 1]) == 1.0 and float(d_limit[1, 1]) == 0.0  # below the knee


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_saturate_and_its_first_two_derivatives_are_continuous_at_the_knee(sign):
    """From either side of the knee (45 N m of a 50 N m limit), the value, the slope (1) and
    the curvature (0) agree, by finite differences of the values and by autodiff: C²."""

    def f(t):  # the applied torque for a command t on the side ``sign`` of zero
        return sign * saturate(jnp.array([sign * t, 0.0, 0.0]), jnp.full(3, 50.0))[0]

    knee = 45.0
    for side in (-1.0, 1.0):
        x, h = knee + side * 1e-3, 1e-5
        values = np.array([float(f(x - h)), float(f(x)), float(f(x + h))])
        np.testing.assert_allclose(values[1], knee + side * 1e-3, atol=1e-9)  # value
        np.testing.assert_allclose((values[2] - values[0]) / (2 * h), 1.0, atol=1e-6)  # slope
        curvature = (values[2] - 2 * values[1] + values[0]) / h**2
        assert abs(curvature) < 1e-3, curvature  # exact: 0 below, -1.2e-4 at 1 mN m above
    grad, hess = jax.grad(f), jax.grad(jax.grad(f))
    for x in (knee - 1e-9, knee + 1e-9):
        assert abs(float(grad(x)) - 1.0) < 1e-12 and abs(float(hess(x))) < 1e-9


@pytest.mark.slow
def test_torque_limits_match_the_reference_bound_the_torques_and_vanish_when_huge():
    system, gains = dajax.paper_system(), dajax.paper_gains("critical")
    limited = dataclasses.replace(system, **LIMITS)
    tr = dajax.rollout(limited, gains, SCENARIO, "force_position")
    assert not bool(tr.diverged)
    assert_parity(tr, reference.rollout(limited, gains, SCENARIO, "force_position"))
    free = dajax.rollout(system, gains, SCENARIO, "force_position")
    for name in ("tau_a", "tau_b"):
        limit = np.asarray(LIMITS[name.replace("tau", "tau_max")])
        finite = np.isfinite(limit)
        peak = np.max(np.abs(np.asarray(getattr(tr, name))), axis=0)
        commanded = np.max(np.abs(np.asarray(getattr(free, name))), axis=0)
        assert np.all(peak[finite] < limit[finite]), name
        assert np.all(commanded[finite] > limit[finite]), name  # the limits do bite
    # Limits that no torque reaches 0.9 of change nothing: the run is the free one exactly.
    huge = dataclasses.replace(system, tau_max_a=1e9, tau_max_b=1e9)
    assert_equal(dajax.rollout(huge, gains, SCENARIO, "force_position"), free)


@pytest.mark.slow
def test_noise_matches_the_reference_and_is_reproducible_by_key():
    system, gains = dajax.paper_system(), dajax.paper_gains("critical")
    noisy = dataclasses.replace(SCENARIO, **NOISE)
    key = jax.random.key(3)
    tr = dajax.rollout(system, gains, noisy, "force_position", key=key)
    assert_parity(
        tr, reference.rollout(system, gains, noisy, "force_position", noise=draws(key, noisy))
    )
    assert_equal(tr, dajax.rollout(system, gains, noisy, "force_position", key=jax.random.key(3)))
    other = dajax.rollout(system, gains, noisy, "force_position", key=jax.random.key(4))
    assert np.max(np.abs(np.asarray(other.tau_a) - np.asarray(tr.tau_a))) > 1.0
    # The noise moves the torques, not the sample times or the reference.
    free = dajax.rollout(system, gains, SCENARIO, "force_position")
    np.testing.assert_array_equal(np.asarray(tr.q_ref), np.asarray(free.q_ref))
    assert np.max(np.abs(np.asarray(tr.tau_a) - np.asarray(free.tau_a))) > 1.0
    # Zero standard deviations with a key: exactly the noise-free rollout.
    assert_equal(dajax.rollout(system, gains, SCENARIO, "force_position", key=key), free)


@pytest.mark.slow
def test_digital_control_matches_the_reference_and_holds_the_torques():
    system, gains = dajax.paper_system(), dajax.paper_gains("critical")
    p = 5
    scenario = dataclasses.replace(SCENARIO, control_period_steps=p)
    tr = dajax.rollout(system, gains, scenario, "force_position")
    assert_parity(tr, reference.rollout(system, gains, scenario, "force_position"))
    for name in ("tau_a", "tau_b", "tau_fb_a", "tau_fb_b"):
        rows = np.asarray(getattr(tr, name))[:200].reshape(40, p, 3)
        np.testing.assert_array_equal(rows, np.broadcast_to(rows[:, :1], rows.shape), err_msg=name)
        assert np.all(np.any(rows[1:, 0] != rows[:-1, 0], axis=1)), name  # new value each sample
    # The plant keeps moving between samples, and row 0 is the continuous controller's.
    assert np.all(np.any(np.diff(np.asarray(tr.wrench), axis=0) != 0, axis=1))
    free = dajax.rollout(system, gains, SCENARIO, "force_position")
    # (the same arithmetic in two compiled programs: equal up to rounding)
    np.testing.assert_allclose(np.asarray(tr.tau_a[0]), np.asarray(free.tau_a[0]), rtol=1e-13)


@pytest.mark.slow
def test_all_three_features_together_match_the_reference_with_a_partial_last_period():
    scheme = "position_position_feedforward"
    system = dataclasses.replace(dajax.paper_system(scheme), **LIMITS)
    gains = dajax.paper_gains("critical", scheme)
    scenario = dataclasses.replace(SCENARIO, control_period_steps=7, **NOISE)  # 200 = 28*7 + 4
    key = jax.random.key(11)
    tr = dajax.rollout(system, gains, scenario, scheme, key=key)
    assert not bool(tr.diverged)
    assert_parity(
        tr, reference.rollout(system, gains, scenario, scheme, noise=draws(key, scenario))
    )
    tau = np.asarray(tr.tau_a)
    np.testing.assert_array_equal(tau[196:], np.broadcast_to(tau[196], (5, 3)))  # t = 0.196 s on
    # A position scheme has no force sensor: its noise changes nothing.
    sensor_only = dataclasses.replace(
        SCENARIO, control_period_steps=7, sigma_w=5.0, sigma_w_rate=50.0
    )
    tr = dajax.rollout(system, gains, sensor_only, scheme, key=key)
    quiet = dataclasses.replace(SCENARIO, control_period_steps=7)
    assert_parity(tr, reference.rollout(system, gains, quiet, scheme))


@pytest.mark.slow
def test_gradients_through_limits_and_digital_control_match_reference_differences():
    """Forward mode (it compiles in a third of reverse mode's time); reverse mode through an
    inf limit is checked on ``saturate`` above."""
    system, base = dajax.paper_system(), dajax.paper_gains("critical")
    scenario = dataclasses.replace(SCENARIO, control_period_steps=5)

    def problem(theta, stack):
        """theta = (the leader's joint-1 torque limit [N m], a factor on K_pb); joint 2 unlimited."""
        limits = dict(tau_max_a=LIMITS["tau_max_a"], tau_max_b=stack([theta[0], np.inf, 5.0]))
        return dataclasses.replace(system, **limits), dataclasses.replace(
            base, K_pb=theta[1] * base.K_pb
        )

    def loss(theta):
        tr = dajax.rollout(*problem(theta, jnp.stack), scenario, "force_position")
        return jnp.mean(tr.wrench**2) + jnp.mean(tr.tau_b**2)

    def ref_loss(theta):
        tr = reference.rollout(*problem(theta, np.stack), scenario, "force_position")
        return np.mean(tr.wrench**2) + np.mean(tr.tau_b**2)

    theta = np.array([30.0, 1.0])
    directional = jax.jit(lambda v: jax.jvp(loss, (jnp.asarray(theta),), (v,))[1])
    h = 1e-4  # central differences are best near here: 1e-8 relative (rounding below)
    for i in range(2):
        d = float(directional(jnp.eye(2)[i]))
        fd = (ref_loss(theta + h * np.eye(2)[i]) - ref_loss(theta - h * np.eye(2)[i])) / (2 * h)
        assert np.isfinite(d) and abs(fd) > 1e-1
        assert abs(d - fd) <= 1e-6 * abs(fd), (i, d, fd)


@pytest.mark.slow
def test_zero_order_hold_each_step_departs_from_continuous_control_at_first_order():
    """Holding the control over a step instead of evaluating it at every RK4 stage is a
    first-order (in dt) change: halving dt halves the gap. On the reference, which the JAX
    simulator matches (above), so that no extra shapes need compiling."""
    system, gains = dajax.paper_system(), dajax.paper_gains("critical")
    gaps = []
    for dt in (1e-3, 5e-4):
        scenario = dajax.paper_scenario(
            dt=dt, horizon=0.05, motion_time=0.05, x_end=(1.4, 0.02, 0.0)
        )
        held = dataclasses.replace(scenario, control_period_steps=1)
        a = reference.rollout(system, gains, scenario, "force_position")
        b = reference.rollout(system, gains, held, "force_position")
        gaps.append(
            [
                np.max(np.abs(getattr(a, f)[-1] - getattr(b, f)[-1]))
                for f in ("q_a", "qd_a", "q_b", "qd_b", "wrench")
            ]
        )
    ratio = np.array(gaps[0]) / np.array(gaps[1])
    assert np.all((ratio > 1.9) & (ratio < 2.1)), ratio
    assert np.all(np.array(gaps[0]) > 1e-4)


FLOAT32_SCRIPT = textwrap.dedent(
    """
    import dataclasses, json, jax, numpy as np, dajax
    import numpy_reference as reference
    from dajax.simulation.plant import noise_draws
    assert not jax.config.jax_enable_x64
    # motion_time off the sample grid: float32 time cannot resolve t = T_m exactly.
    sc = dajax.paper_scenario(horizon=0.2, motion_time=0.1503, x_end=(1.4, 0.02, 0.0),
                              control_period_steps=5, **NOISE)
    system = dataclasses.replace(dajax.paper_system(), **LIMITS)
    gains, key = dajax.paper_gains("critical"), jax.random.key(5)
    tr = dajax.rollout(system, gains, sc, "force_position", key=key)
    z = noise_draws(key, sc.n_steps)
    ref = reference.rollout(system, gains, sc, "force_position", noise=np.asarray(z, float))
    errs = {f: float(np.max(np.abs(np.asarray(getattr(tr, f), float) - getattr(ref, f))))
            / max(1.0, float(np.max(np.abs(getattr(ref, f))))) for f in dajax.Trajectory._fields}
    print(json.dumps({"dtype": str(tr.q_a.dtype), "noise": str(z.dtype), "errors": errs}))
    """
)


@pytest.mark.slow
def test_float32_with_all_features_on():
    script = f"from math import inf\nNOISE = {NOISE!r}\nLIMITS = {LIMITS!r}\n" + FLOAT32_SCRIPT
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    # (the NumPy oracle lives beside this file, outside the package)
    here = str(Path(__file__).resolve().parent)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (here, env.get("PYTHONPATH")) if p)
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["dtype"] == "float32" and out["noise"] == "float32"
    assert max(out["errors"].values()) <= FLOAT32_REL, out["errors"]


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("tau_max_a", (50.0, 0.0, 10.0), r"DualArm.tau_max_a must be > 0 \(inf for no limit\)"),
        ("tau_max_b", (50.0, -1.0, 10.0), r"DualArm.tau_max_b must be > 0"),
        ("tau_max_b", (50.0, np.nan, 10.0), r"DualArm.tau_max_b must be > 0"),
        ("tau_max_a", (50.0, 10.0), r"DualArm.tau_max_a must have shape \(3,\)"),
        ("tau_max_a", "big", r"DualArm.tau_max_a must be real numbers"),
    ],
)
def test_bad_torque_limits(field, value, match):
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(dajax.paper_system(), **{field: value})


def test_torque_limits_accept_inf_and_scalars():
    system = dataclasses.replace(
        dajax.paper_system(), tau_max_a=40.0, tau_max_b=(np.inf, 30.0, np.inf)
    )
    np.testing.assert_array_equal(np.asarray(system.tau_max_a), [40.0, 40.0, 40.0])
    assert np.all(np.isinf(np.asarray(dajax.paper_system().tau_max_b)))


@pytest.mark.parametrize(
    "overrides, match",
    [
        (dict(sigma_q=-1e-3), r"Scenario.sigma_q is a standard deviation and must be >= 0"),
        (dict(sigma_w=(0.1, np.nan, 0.1)), r"Scenario.sigma_w is a standard deviation"),
        (dict(sigma_qd=np.inf), r"Scenario.sigma_qd must be finite"),
        (dict(sigma_w_rate=(1.0, 1.0)), r"Scenario.sigma_w_rate must have shape \(3,\)"),
        (dict(control_period_steps=-1), r"Scenario.control_period_steps must be an int >= 0.*-1"),
        (dict(control_period_steps=2.0), r"Scenario.control_period_steps must be an int"),
        (dict(control_period_steps=True), r"Scenario.control_period_steps must be an int"),
        (dict(control_period_steps="5"), r"Scenario.control_period_steps must be an int"),
    ],
)
def test_bad_noise_and_control_period(overrides, match):
    with pytest.raises(ValueError, match=match):
        dajax.paper_scenario(**overrides)


def test_bad_keys_and_missing_key_are_clear_errors():
    system, gains = dajax.paper_system(), dajax.paper_gains("critical")
    for key in (3, np.zeros(2, np.uint32), jnp.zeros(3, jnp.uint32), jnp.zeros(2)):
        with pytest.raises(ValueError, match=r"key must be None or a JAX PRNG key"):
            dajax.rollout(system, gains, SCENARIO, "force_position", key=key)
    noisy = dataclasses.replace(SCENARIO, sigma_w=0.1)
    with pytest.raises(
        ValueError, match=r"Scenario.sigma_w=\[0.1, 0.1, 0.1\] asks for measurement noise"
    ):
        dajax.rollout(system, gains, noisy, "force_position")
    with pytest.raises(ValueError, match=r"noise must have shape \(201, 18\)"):
        reference.rollout(system, gains, noisy, "force_position", noise=np.zeros((200, 18)))
    with pytest.raises(ValueError, match=r"noise standard deviations are not zero"):
        reference.rollout(system, gains, noisy, "force_position")
