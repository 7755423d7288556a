"""Cost, sweep and tuner."""

import json
import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

import dajax
from dajax.cost import CostWeights, cost, cost_terms
from dajax.sweep import damping_grid, stack_gains, sweep
from dajax.tune import tune

SHORT = dajax.paper_scenario(horizon=0.5, motion_time=0.5)


def _fake_trajectory(n=11, diverged_step=-1):
    """Constant errors: 2 mm in x, 0.01 rad, wrench (3, 4, 0.2), feedback torque 10 N m."""
    z = jnp.zeros((n, 3))
    x_ref = z.at[:, 0].set(1.0)
    return dajax.Trajectory(
        t=jnp.linspace(0, 1, n),
        q_a=z,
        qd_a=z,
        q_b=z,
        qd_b=z,
        q_ref=z,
        wrench=jnp.tile(jnp.array([3.0, 4.0, 0.2]), (n, 1)),
        tau_a=z,
        tau_b=z,
        tau_fb_a=z.at[:, 0].set(10.0),
        tau_fb_b=z,
        x_obj=x_ref + jnp.array([2e-3, 0.0, 0.01]),
        x_obj_ref=x_ref,
        diverged=jnp.asarray(diverged_step >= 0),
        diverged_step=jnp.asarray(diverged_step),
    )


def test_cost_terms_on_a_hand_computable_trajectory():
    terms = cost_terms(_fake_trajectory())
    # (2 mm / 1 mm)^2 + (0.01 / 0.01)^2 = 5; |(3, 4)|^2 / 1 N^2 = 25; (0.2 / 0.1)^2 = 4;
    # (10 / 10)^2 = 1; no divergence.
    expected = {
        "tracking": 5.0,
        "force": 25.0,
        "moment": 4.0,
        "effort": 1.0,
        "torque_rate": 0.0,
        "divergence": 0.0,
    }
    for name, value in expected.items():
        assert float(terms[name]) == pytest.approx(value, rel=1e-9), name
    weights = CostWeights(tracking=2.0, force=0.5, moment=1.0, effort=3.0)
    assert float(cost(_fake_trajectory(), weights)) == pytest.approx(10 + 12.5 + 4 + 3)
    # Desired wrench (3, 4, 0.2) removes the force and moment terms.
    terms = cost_terms(_fake_trajectory(), w_d=jnp.array([3.0, 4.0, 0.2]))
    assert float(terms["force"]) == 0.0 and float(terms["moment"]) == 0.0
    # A leader feedback torque ramping at 300 N m/s is one unit of torque_rate.
    ramp = _fake_trajectory()
    ramp = ramp._replace(tau_fb_b=jnp.zeros((11, 3)).at[:, 1].set(300.0 * ramp.t))
    assert float(cost_terms(ramp)["torque_rate"]) == pytest.approx(1.0, rel=1e-9)
    # Diverged at sample 3 of 11: 8/11 of the horizon lost.
    assert float(cost_terms(_fake_trajectory(diverged_step=3))["divergence"]) == pytest.approx(
        8 / 11
    )


def test_sweep_equals_a_loop_of_single_rollouts():
    scheme, system = "force_position", dajax.paper_system()
    sets = [dajax.Gains.from_damping((10.0, 1.0), (w, z)) for w, z in [(20, 1), (50, 0.3), (80, 2)]]
    result = sweep(system, SHORT, stack_gains(sets), scheme, chunk_size=2)
    for i, g in enumerate(sets):
        tr = dajax.rollout(system, g, SHORT, scheme)
        assert result.cost[i] == pytest.approx(float(cost(tr, w_d=SHORT.w_d)), rel=1e-12)
        assert bool(result.diverged[i]) == bool(tr.diverged)


def test_damping_grid_and_bad_batches():
    gains, shape = damping_grid([10.0], [1.0], [20.0, 50.0], [0.5, 1.0, 2.0])
    assert shape == (1, 1, 2, 3) and gains.K_pf.shape == (6, 3)
    np.testing.assert_allclose(gains.K_df[1], 2 * 1.0 * 20.0)
    with pytest.raises(ValueError, match="follower_zeta must be a non-empty"):
        damping_grid([10.0], [1.0], [20.0], [])
    with pytest.raises(ValueError, match="follower_omega must be finite and > 0"):
        damping_grid([10.0], [1.0], [-20.0], [1.0])
    with pytest.raises(ValueError, match="empty sequence"):
        stack_gains([])
    bad = stack_gains([dajax.paper_gains("critical")] * 2)
    bad = type(bad).__new__(type(bad))  # a batch with a negative entry
    object.__setattr__(bad, "K_pb", jnp.array([[1.0, 1, 1], [1, -1, 1]]))
    for name in ("K_db", "K_pf", "K_df"):
        object.__setattr__(bad, name, jnp.ones((2, 3)))
    with pytest.raises(ValueError, match="Gains.K_pb must be finite and > 0; gain set 1"):
        sweep(dajax.paper_system(), SHORT, bad, "force_position")


SHARDED = textwrap.dedent(
    """
    import json, os, jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np, dajax
    from dajax.sweep import damping_grid, sweep
    sc = dajax.paper_scenario(horizon=0.2, motion_time=0.2)
    g, _ = damping_grid([10.0], [1.0], [20.0, 40.0, 60.0], [0.3, 1.0, 3.0])
    r = sweep(dajax.paper_system(), sc, g, "force_position", chunk_size=4)
    print(json.dumps({"devices": jax.local_device_count(), "cost": r.cost.tolist(),
                      "diverged": r.diverged.tolist()}))
    """
)


def _run_sweep_subprocess(devices):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    proc = subprocess.run(
        [sys.executable, "-c", SHARDED], capture_output=True, text=True, env=env, timeout=600
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_sharded_sweep_equals_unsharded():
    sharded, single = _run_sweep_subprocess(4), _run_sweep_subprocess(1)
    assert sharded["devices"] == 4 and single["devices"] == 1
    np.testing.assert_allclose(sharded["cost"], single["cost"], rtol=1e-12)
    assert sharded["diverged"] == single["diverged"]


def test_lbfgs_tuner_lowers_the_cost_from_a_diverging_start():
    """force_position at omega_f = 20 rad/s diverges (at 0.35 s); the tuner must stay finite
    and find gains that do not."""
    system = dajax.paper_system()
    start = dajax.Gains.from_damping((10.0, 1.0), (20.0, 1.0))
    assert bool(dajax.rollout(system, start, SHORT, "force_position").diverged)
    result = tune(system, SHORT, start, "force_position", steps=8)
    leaves = [
        np.asarray(x)
        for x in (result.gains.K_pb, result.gains.K_db, result.gains.K_pf, result.gains.K_df)
    ]
    assert all(np.all(np.isfinite(x)) and np.all(x > 0) for x in leaves)
    assert np.all(np.isfinite(result.history["cost"]))
    assert result.final_cost < 0.5 * result.initial_cost
    assert not bool(dajax.rollout(system, result.gains, SHORT, "force_position").diverged)


def test_adam_tuner_lowers_the_cost():
    scenario = dajax.paper_scenario(horizon=0.2, motion_time=0.2)
    system = dajax.paper_system("position_position")
    result = tune(
        system,
        scenario,
        dajax.paper_gains("overdamped", "position_position"),
        "position_position",
        steps=5,
        optimizer="adam",
        learning_rate=0.1,
    )
    assert result.final_cost < result.initial_cost
    assert len(result.history["cost"]) >= 1


def test_resumed_run_equals_an_uninterrupted_one(tmp_path):
    from dajax.runs import load_checkpoint, save_checkpoint

    # Same problem as the L-BFGS test above, so the compiled step is reused.
    scenario, system = SHORT, dajax.paper_system()
    start = dajax.paper_gains("overdamped")
    common = dict(optimizer="lbfgs", rtol=0.0)
    full = tune(system, scenario, start, "force_position", steps=4, **common)
    path = tmp_path / "checkpoint.pkl"
    tune(
        system,
        scenario,
        start,
        "force_position",
        steps=2,
        **common,
        on_step=lambda ck: save_checkpoint(path, ck),
    )
    resumed = tune(
        system, scenario, start, "force_position", steps=4, **common, resume=load_checkpoint(path)
    )
    for name in ("K_pb", "K_db", "K_pf", "K_df"):
        np.testing.assert_array_equal(getattr(full.gains, name), getattr(resumed.gains, name))
    for key, values in full.history.items():
        np.testing.assert_array_equal(values, resumed.history[key], err_msg=key)
    assert len(full.history["cost"]) == 4
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="corrupt checkpoint"):
        load_checkpoint(path)
