"""Cost, sweep and tuner."""

import dataclasses
import functools
import io
import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dajax
from dajax import CostWeights, cost, cost_terms, damping_grid, stack_gains, sweep, tune
from dajax.tuning import tune_steps

# (also the quick scenario of notebooks/02_gradient_tuning.ipynb, which shares its compiled step)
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


@pytest.mark.slow
def test_sweep_equals_a_loop_of_single_rollouts():
    scheme, system = "force_position", dajax.paper_system()
    sets = [
        dajax.Gains.from_damping((10.0, 1.0), (w, z), scheme="force_position")
        for w, z in [(20, 1), (50, 0.3), (80, 2)]
    ]
    result = sweep(system, stack_gains(sets), SHORT, scheme, chunk_size=2)
    for i, g in enumerate(sets):
        tr = dajax.rollout(system, g, SHORT, scheme)
        assert result.cost[i] == pytest.approx(float(cost(tr, w_d=SHORT.w_d)), rel=1e-12)
        assert bool(result.diverged[i]) == bool(tr.diverged)
    assert bool(result.diverged[0]) and not bool(result.diverged[1])  # both kinds are covered


def peak_wrench(tr):
    """A custom cost of a trajectory: the peak |fx| [N], with the moment's mean as a term."""
    return jnp.max(jnp.abs(tr.wrench[:, 0])), {"moment": jnp.mean(tr.wrench[:, 2])}


@pytest.mark.slow
def test_sweep_of_a_custom_cost_equals_the_cost_of_each_rollout():
    scheme, system = "position_position", dajax.paper_system("position_position")
    sets = [dajax.paper_gains(case, scheme) for case in dajax.DAMPING_CASES]
    result = sweep(system, stack_gains(sets), SHORT, scheme, cost=peak_wrench)
    assert set(result.terms) == {"moment", "divergence"}
    for i, g in enumerate(sets):
        tr = dajax.rollout(system, g, SHORT, scheme)
        value, terms = peak_wrench(tr)
        # (vmapped and single rollouts may round a mean differently)
        assert result.cost[i] == pytest.approx(float(value), rel=1e-12)
        assert result.terms["moment"][i] == pytest.approx(float(terms["moment"]), rel=1e-12)
        assert result.terms["divergence"][i] == 0.0


@pytest.mark.slow
def test_a_custom_cost_may_be_a_callable_instance_that_cannot_be_hashed():
    """A cost as a plain dataclass with ``__call__``: swept (each set's cost that of its
    rollout) and fingerprinted by its fields, where sweep failed on its missing __qualname__."""

    @dataclasses.dataclass
    class Scaled:
        weight: float

        def __call__(self, tr):
            return self.weight * jnp.mean(tr.wrench**2)

    scheme, system = "force_position", dajax.paper_system()
    sets = [dajax.paper_gains(case) for case in dajax.DAMPING_CASES]
    result = sweep(system, stack_gains(sets), SHORT, scheme, cost=Scaled(2.0))
    for i, g in enumerate(sets):
        expected = float(Scaled(2.0)(dajax.rollout(system, g, SHORT, scheme)))
        assert result.cost[i] == pytest.approx(expected, rel=1e-12)
    prints = {
        dajax.objective(system, SHORT, scheme, cost=Scaled(w)).fingerprint for w in (2.0, 2.0, 3.0)
    }
    assert len(prints) == 2
    # (names that hold in another process too: no memory address, as a plain repr has)
    partial = functools.partial(Scaled.__call__, Scaled(2.0))
    name = dajax.tuning.objectives._scheme_name(partial)
    assert "Scaled(weight=2.0)" in name and " at 0x" not in name
    assert " at 0x" not in dajax.tuning.objectives._scheme_name(
        type("Plain", (), {"__call__": id})()
    )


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
        sweep(dajax.paper_system(), bad, SHORT, "force_position")


SHARDED = textwrap.dedent(
    """
    import json, os, jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np, dajax
    sc = dajax.paper_scenario(horizon=0.2, motion_time=0.2)
    g, _ = dajax.damping_grid([10.0], [1.0], [20.0, 40.0, 60.0], [0.3, 1.0, 3.0])
    r = dajax.sweep(dajax.paper_system(), g, sc, "force_position", chunk_size=4)
    # (an objective whose arrays a user put on one device: tune keeps its start there too)
    mine = dajax.objective(jax.device_put(dajax.paper_system(), jax.devices()[0]), sc,
                           "force_position")
    tuned = dajax.tune(mine, dajax.paper_gains("critical"), steps=1, certify=False)
    print(json.dumps({"devices": jax.local_device_count(), "cost": r.cost.tolist(),
                      "diverged": r.diverged.tolist(), "tuned": tuned.final_cost}))
    """
)


def _run_sweep_subprocess(devices):
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={devices}"
    env = dict(os.environ, XLA_FLAGS=flags.strip())
    proc = subprocess.run(
        [sys.executable, "-c", SHARDED], capture_output=True, text=True, env=env, timeout=600
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_sharded_sweep_equals_unsharded():
    """A sweep over 4 host devices equals one device's; so does a tuning step of an
    objective whose arrays a user put on device 0 (which tune must not move)."""
    sharded, single = _run_sweep_subprocess(4), _run_sweep_subprocess(1)
    assert sharded["devices"] == 4 and single["devices"] == 1
    np.testing.assert_allclose(sharded["cost"], single["cost"], rtol=1e-12)
    assert sharded["diverged"] == single["diverged"]
    assert np.isfinite(sharded["tuned"])
    assert sharded["tuned"] == pytest.approx(single["tuned"], rel=1e-12)


def _objective(scheme="force_position", **options):
    return dajax.objective(dajax.paper_system(scheme), SHORT, scheme, **options)


@pytest.mark.slow
def test_lbfgs_tuner_lowers_the_cost_from_a_diverging_start():
    """force_position at omega_f = 20 rad/s diverges (at 0.35 s); the tuner must stay finite
    and find gains that do not."""
    system = dajax.paper_system()
    start = dajax.Gains.from_damping((10.0, 1.0), (20.0, 1.0), scheme="force_position")
    assert bool(dajax.rollout(system, start, SHORT, "force_position").diverged)
    result = tune(_objective(), start, steps=8)
    leaves = [
        np.asarray(x)
        for x in (result.gains.K_pb, result.gains.K_db, result.gains.K_pf, result.gains.K_df)
    ]
    assert all(np.all(np.isfinite(x)) and np.all(x > 0) for x in leaves)
    assert np.all(np.isfinite(result.history["cost"]))
    assert result.final_cost < 0.5 * result.initial_cost
    assert result.start_diverged is True and result.diverged is False
    assert not bool(dajax.rollout(system, result.gains, SHORT, "force_position").diverged)
    # The reported cost is the cost of the returned gains.
    tr = dajax.rollout(system, result.gains, SHORT, "force_position")
    assert result.final_cost == pytest.approx(float(cost(tr, w_d=SHORT.w_d)), rel=1e-12)


@pytest.mark.slow
def test_adam_tuner_lowers_the_cost_at_every_step():
    # (the problem of the CLI's adam tune in test_cli.py and test_interruption.py: its
    # compiled step is reused)
    scenario = dajax.paper_scenario(horizon=0.1, motion_time=0.1)
    result = tune(
        dajax.objective(dajax.paper_system(), scenario, "force_position"),
        dajax.paper_gains("overdamped"),
        dajax.Adam(),
        steps=8,
    )
    history = result.history["cost"]
    assert len(history) == 8 and np.all(np.diff(history) < 0), history
    assert result.final_cost < 0.8 * result.initial_cost  # measured: 0.70
    assert list(result.history["evaluations"]) == list(range(1, 9))


def test_tune_minimises_a_plain_function_of_the_gains():
    """Any differentiable function works; here the distance to known gains in log space. The
    step compiles once for the whole run (a fresh optimiser state typed unlike the step's output
    once compiled it twice)."""
    target = dajax.Gains.from_damping((7.0, 0.8), (33.0, 0.4), scheme="force_position")

    def distance(g):
        return sum(
            jnp.sum((jnp.log(a) - jnp.log(b)) ** 2)
            for a, b in zip(jax.tree.leaves(g), jax.tree.leaves(target))
        )

    compiled = tune_steps.optax_tune_step._cache_size()
    result = tune(distance, dajax.paper_gains("critical"), steps=30)
    assert tune_steps.optax_tune_step._cache_size() == compiled + 1
    assert result.final_cost < 1e-10 and result.converged
    for a, b in zip(jax.tree.leaves(result.gains), jax.tree.leaves(target)):
        np.testing.assert_allclose(a, b, rtol=1e-5)
    assert list(result.history) == ["cost", "grad_norm", "evaluations"]
    assert result.start_diverged is None and result.diverged is None


@pytest.mark.slow
def test_tune_takes_an_objective_that_cannot_be_hashed_and_sees_it_mutated():
    """A callable instance of a plain dataclass (unhashable: jit cannot key a program on it)
    is tuned with a program compiled for that call; mutated, the next tune compiles again
    and minimises the new function (a cached program would have kept the old target)."""

    @dataclasses.dataclass
    class Distance:
        target: float

        def __call__(self, g):
            return sum(jnp.sum((jnp.log(x) - self.target) ** 2) for x in jax.tree.leaves(g))

    objective = Distance(target=1.0)
    with pytest.raises(TypeError):
        hash(objective)
    for target in (1.0, 2.0):
        objective.target = target
        result = tune(objective, dajax.paper_gains("critical"), steps=60)
        assert result.final_cost < 1e-6, (target, result.final_cost)
        for x in jax.tree.leaves(result.gains):
            np.testing.assert_allclose(np.log(x), target, atol=1e-3)


@pytest.mark.slow
def test_resumed_run_equals_an_uninterrupted_one(tmp_path):
    # Same problem as the L-BFGS test above, so the compiled step is reused.
    objective, start = _objective(), dajax.paper_gains("overdamped")
    common = dict(optimizer=dajax.LBFGS(rtol=0.0))
    full = tune(objective, start, steps=4, **common)
    path = tmp_path / "checkpoint.npz"
    tune(objective, start, steps=2, **common, on_step=lambda ck: dajax.save_checkpoint(path, ck))
    loaded = dajax.load_checkpoint(path, dajax.TuneCheckpoint)
    assert loaded.step == 2
    compiled = tune_steps.optax_tune_step._cache_size()
    resumed = tune(objective, start, steps=4, **common, resume=loaded)
    assert (
        tune_steps.optax_tune_step._cache_size() == compiled
    )  # a loaded state is typed like a live one
    for name in ("K_pb", "K_db", "K_pf", "K_df"):
        np.testing.assert_array_equal(getattr(full.gains, name), getattr(resumed.gains, name))
    for key, values in full.history.items():
        np.testing.assert_array_equal(values, resumed.history[key], err_msg=key)
    assert len(full.history["cost"]) == 4
    # Another problem (other weights), or another optimiser, is refused.
    other = _objective(weights=CostWeights(force=2.0))
    with pytest.raises(ValueError, match="belongs to another problem"):
        tune(other, start, steps=4, **common, resume=loaded)
    with pytest.raises(ValueError, match="another problem"):
        tune(objective, start, dajax.Adam(), steps=4, resume=loaded)


@pytest.mark.slow
def test_a_tampered_or_truncated_checkpoint_is_refused_and_nothing_else_is_lost(tmp_path):
    objective, start = _objective(), dajax.paper_gains("overdamped")
    path = tmp_path / "checkpoint.npz"
    tune(objective, start, steps=1, on_step=lambda ck: dajax.save_checkpoint(path, ck))
    (tmp_path / "gains.json").write_text("{}")
    good = path.read_bytes()
    arrays, meta = dajax.core.storage.read_arrays(path)
    folder_before = sorted(p.name for p in tmp_path.iterdir())

    path.write_bytes(good[: len(good) // 2])  # truncated
    with pytest.raises(ValueError, match="corrupt checkpoint"):
        dajax.load_checkpoint(path, dajax.TuneCheckpoint)
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="corrupt checkpoint"):
        dajax.load_checkpoint(path, dajax.TuneCheckpoint)
    # Tampered: a pickled object array in place of an entry must not be unpickled.
    arrays["params/K_pb"] = np.array([object()], dtype=object)
    buffer = io.BytesIO()
    np.savez(
        buffer, **arrays, **{"__meta__.json": np.frombuffer(json.dumps(meta).encode(), np.uint8)}
    )
    path.write_bytes(buffer.getvalue())
    with pytest.raises(ValueError, match="corrupt checkpoint"):
        dajax.load_checkpoint(path, dajax.TuneCheckpoint)
    # Tampered metadata: a history of the wrong shape, or a sweep read as a tuning run.
    meta_bad = dict(meta, history={**meta["history"], "cost": []})
    dajax.core.storage.write_arrays(path, {**arrays, "params/K_pb": np.ones(3)}, meta_bad)
    with pytest.raises(ValueError, match="history columns differ"):
        dajax.load_checkpoint(path, dajax.TuneCheckpoint)
    with pytest.raises(ValueError, match="not a SweepCheckpoint"):
        dajax.load_checkpoint(path, dajax.SweepCheckpoint)
    assert sorted(p.name for p in tmp_path.iterdir()) == folder_before
    assert (tmp_path / "gains.json").read_text() == "{}"


def test_best_cell_says_when_the_best_lies_on_the_grids_edge():
    cost = np.array([[5.0, 4.0, 6.0], [3.0, 1.0, 2.0], [9.0, 8.0, 7.0]])
    inside = dajax.best_cell(cost, ("omega", "zeta"))
    assert inside.index == (1, 1) and inside.edges == () and inside.note == ""
    cost[2, 2] = 0.5  # the corner: both axes' highest values
    corner = dajax.best_cell(cost, ("omega", "zeta"))
    assert corner.index == (2, 2) and corner.edges == ("highest omega", "highest zeta")
    assert "highest omega, highest zeta" in corner.note and "beyond" in corner.note
    # A diverged cell is never the best, unless every cell diverged (then the least bad).
    diverged = np.zeros(cost.shape, bool)
    diverged[2, 2] = True
    assert dajax.best_cell(cost, ("omega", "zeta"), diverged).index == (1, 1)
    assert dajax.best_cell(cost, ("omega", "zeta"), np.ones(cost.shape, bool)).index == (2, 2)
    # The low edge, and an axis of one value, which is no edge.
    column = np.array([[0.1], [2.0], [3.0]])
    assert dajax.best_cell(column, ("omega", "zeta")).edges == ("lowest omega",)
    with pytest.raises(ValueError, match="2 axis names for a cost of shape"):
        dajax.best_cell(np.ones((2, 2, 2)), ("omega", "zeta"))
    with pytest.raises(ValueError, match="no cell has a finite cost"):
        dajax.best_cell(np.full((2, 2), np.nan), ("omega", "zeta"))
