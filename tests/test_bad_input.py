"""Bad input, everywhere: every row of docs/bad_input.md is a case here.

API cases are Python expressions, evaluated in ``NS`` in a temporary working folder holding
``FILES``; each must raise the given exception with a message matching the pattern. CLI cases run ``dajax.cli.main`` in-process in a
temporary folder (after an optional setup) and must print exactly one line on stderr and
return 2. Cases marked ``xfail`` are known gaps in modules this file's author does not own;
the pattern is the error they should give (the proposed fix is in docs/bad_input.md).

Nearly all cases fail in validation, before anything is compiled. The table in
docs/bad_input.md is generated from this file: ``python tests/test_bad_input.py``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import re
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dajax
from dajax import pictures as plot
from dajax.cli import main

if __name__ == "__main__":  # (as the suite runs it: float64, before any object is built)
    jax.config.update("jax_enable_x64", True)
ARM = dict(lengths=(1.0, 1.0, 0.5), masses=(2.0, 2.0, 1.0), inertias=(0.2, 0.2, 0.1), base=(0, 0))
ONES = dict(K_pb=(1.0,) * 3, K_db=(1.0,) * 3, K_pf=(1.0,) * 3, K_df=(1.0,) * 3)
SYSTEM = dajax.paper_system()
G = dajax.paper_gains("critical")
SC = dajax.paper_scenario(horizon=0.05, motion_time=0.05)
NS = dict(
    dajax=dajax,
    jax=jax,
    np=np,
    jnp=jnp,
    Arm=dajax.Arm,
    Payload=dajax.Payload,
    Scenario=dajax.Scenario,
    Gains=dajax.Gains,
    CostWeights=dajax.CostWeights,
    rollout=dajax.rollout,
    replace=dataclasses.replace,
    damping_grid=dajax.damping_grid,
    stack_gains=dajax.stack_gains,
    sweep=dajax.sweep,
    objective=dajax.objective,
    tune=dajax.tune,
    TuneCheckpoint=dajax.TuneCheckpoint,
    SweepCheckpoint=dajax.SweepCheckpoint,
    ARM=ARM,
    ONES=ONES,
    ONES2=np.ones((2, 3)),
    SYSTEM=SYSTEM,
    G=G,
    SC=SC,
    BATCH=dajax.damping_grid([10.0], [1.0], [20.0, 30.0], [1.0])[0],
    FP="force_position",
    OBJ=dajax.objective(SYSTEM, SC, "force_position"),
    PLANTS=dajax.sample_systems(SYSTEM, jax.random.key(0), 2),
    plot=plot,
    TR=dajax.rollout(SYSTEM, G, SC, "force_position"),
)


def _saved(checkpoint) -> bytes:
    """The bytes of ``checkpoint`` as ``dajax.save_checkpoint`` writes it."""
    with tempfile.TemporaryDirectory() as tmp:
        return dajax.save_checkpoint(Path(tmp) / "checkpoint.npz", checkpoint).read_bytes()


def _npz(meta, **arrays) -> bytes:
    """A valid ``.npz`` holding ``arrays`` and, unless ``meta`` is None, ``meta`` as the JSON
    document a checkpoint keeps (but not written by ``save_checkpoint``)."""
    if meta is not None:
        arrays["__meta__.json"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


# Checkpoints of another problem: real ones, whose fingerprint is "another".
_FOREIGN_TUNE = _saved(dajax.TuneCheckpoint(1, G, (), {}, G, 1.0, 0, 0, "another"))
_FOREIGN_SWEEP = _saved(
    dajax.SweepCheckpoint(
        1, dajax.SweepResult(np.zeros(1), {}, np.zeros(1, bool), np.zeros(1, int)), "another"
    )
)
# Files in the working folder of every API case.
FILES = {
    "truncated.npz": _FOREIGN_TUNE[:20],
    "text.npz": b'{"step": 1}',
    "sweep.npz": _FOREIGN_SWEEP,
}


class gap(tuple):
    """A case that still fails: a gap outside the modules this file's author owns (cli,
    tuning, sweeping, runs). Its pattern is the error it should give; docs/bad_input.md has the
    proposed fix. Strict xfail: once fixed, the marker must go."""

    def __new__(cls, *case):
        return super().__new__(cls, case)


XFAIL = pytest.mark.xfail(strict=True, reason="known gap, fix proposed in docs/bad_input.md")


# fmt: off
# (what, expression, exception, pattern). Patterns name the bad value.
API = [
    # Arm, Payload, DualArm
    ("Arm.lengths None", "Arm(**{**ARM, 'lengths': None})", ValueError, r"Arm.lengths must have shape \(3,\), got shape \(\): None"),
    ("Arm.lengths 2-D", "Arm(**{**ARM, 'lengths': [[1.0, 1.0, 0.5]]})", ValueError, r"Arm.lengths must have shape \(3,\), got shape \(1, 3\)"),
    ("Arm.lengths complex", "Arm(**{**ARM, 'lengths': (1 + 1j, 1, 1)})", ValueError, r"Arm.lengths must be real numbers"),
    ("Arm.lengths a dict", "Arm(**{**ARM, 'lengths': {'a': 1}})", ValueError, r"Arm.lengths must be real numbers"),
    ("Arm.lengths booleans", "Arm(**{**ARM, 'lengths': (True, True, True)})", ValueError, r"Arm.lengths must be real numbers"),
    ("Arm.lengths numeric strings", "Arm(**{**ARM, 'lengths': ['1', '1', '0.5']})", ValueError, r"Arm.lengths must be real numbers"),
    ("Arm.base inf", "Arm(**{**ARM, 'base': (np.inf, 0)})", ValueError, r"Arm.base must be finite, got array\(\[inf,"),
    ("Arm field missing", "Arm(lengths=(1, 1, 1))", TypeError, r"missing 3 required positional arguments: 'masses', 'inertias', and 'base'"),
    ("Payload.length shape (1,)", "Payload(length=(0.1,), mass=1, inertia=1)", ValueError, r"Payload.length must have shape \(\), got shape \(1,\)"),
    ("Payload.length string", "Payload(length='x', mass=1, inertia=1)", ValueError, r"Payload.length must be real numbers of shape \(\), got 'x'"),
    ("Payload.length None", "Payload(length=None, mass=1, inertia=1)", ValueError, r"Payload.length must be real numbers of shape \(\), got None"),
    ("Payload.mass NaN", "Payload(length=0.1, mass=np.nan, inertia=1)", ValueError, r"Payload.mass must be finite, got array\(nan\)"),
    ("Payload.inertia 0", "Payload(length=0.1, mass=1, inertia=0)", ValueError, r"Payload.inertia must be > 0, got array\(0\.\)"),
    ("DualArm.payload None", "replace(SYSTEM, payload=None)", ValueError, r"DualArm.payload must be a Payload, got None"),
    ("DualArm.K_pp shape (2,)", "replace(SYSTEM, K_pp=(1, 1))", ValueError, r"DualArm.K_pp must have shape \(3,\), got shape \(2,\)"),
    ("DualArm.K_pp None", "replace(SYSTEM, K_pp=None)", ValueError, r"DualArm.K_pp must have shape \(3,\), got shape \(\): None"),
    ("DualArm.gravity NaN", "replace(SYSTEM, gravity=np.nan)", ValueError, r"DualArm.gravity must be finite, got array\(nan\)"),
    ("DualArm.gravity string", "replace(SYSTEM, gravity='g')", ValueError, r"DualArm.gravity must be real numbers of shape \(\), got 'g'"),
    ("DualArm.gravity a vector", "replace(SYSTEM, gravity=(0, 9.81))", ValueError, r"DualArm.gravity must have shape \(\), got shape \(2,\)"),
    # Scenario
    ("Scenario.horizon not whole steps", "Scenario(dt=0.7)", ValueError, r"Scenario.horizon=3.0 s is not a whole number of steps dt=0.7 s \(4.28571 steps\); a rollout would simulate 2.8 s. Use horizon=2.8 or 3.5, or another dt"),
    ("Scenario.dt NaN", "Scenario(dt=np.nan)", ValueError, r"Scenario.dt must be finite and > 0, got nan"),
    ("Scenario.dt inf", "Scenario(dt=np.inf)", ValueError, r"Scenario.dt must be finite and > 0, got inf"),
    ("Scenario.dt string", "Scenario(dt='0.001')", ValueError, r"Scenario.dt must be a Python float, got '0.001'"),
    ("Scenario.dt None", "Scenario(dt=None)", ValueError, r"Scenario.dt must be a Python float, got None"),
    ("Scenario.dt a bool", "Scenario(dt=True)", ValueError, r"Scenario.dt must be a Python float, got True"),
    ("Scenario.dt a NumPy float32", "Scenario(dt=np.float32(1e-3))", ValueError, r"Scenario.dt must be a Python float, got np.float32\(0.001\)"),
    ("Scenario.dt subnormal", "Scenario(dt=5e-324)", ValueError, r"Scenario.dt=5e-324 s is too small: horizon / dt = 3.0 / 5e-324 overflows to inf steps"),
    ("Scenario.horizon 0", "Scenario(horizon=0.0)", ValueError, r"Scenario.horizon must be finite and > 0, got 0.0"),
    ("Scenario.horizon inf", "Scenario(horizon=np.inf)", ValueError, r"Scenario.horizon must be finite and > 0, got inf"),
    ("horizon shorter than one step", "Scenario(horizon=1e-4, motion_time=1e-4)", ValueError, r"Scenario.horizon=0.0001 is shorter than one step dt=0.001"),
    ("Scenario.motion_time 0", "Scenario(motion_time=0.0)", ValueError, r"Scenario.motion_time must be > 0, got array\(0\.\)"),
    ("Scenario.motion_time NaN", "Scenario(motion_time=np.nan)", ValueError, r"Scenario.motion_time must be finite, got array\(nan\)"),
    ("Scenario.motion_time inf", "Scenario(motion_time=np.inf)", ValueError, r"Scenario.motion_time must be finite, got array\(inf\)"),
    ("Scenario.max_joint_speed 0", "Scenario(max_joint_speed=0.0)", ValueError, r"Scenario.max_joint_speed must be finite and > 0, got 0.0"),
    ("Scenario.max_wrench negative", "Scenario(max_wrench=-1.0)", ValueError, r"Scenario.max_wrench must be finite and > 0, got -1.0"),
    ("Scenario.max_wrench inf", "Scenario(max_wrench=np.inf)", ValueError, r"Scenario.max_wrench must be finite and > 0, got inf"),
    ("Scenario.x_start None", "Scenario(x_start=None)", ValueError, r"Scenario.x_start must have shape \(3,\), got shape \(\): None"),
    ("Scenario.x_start inf", "Scenario(x_start=(np.inf, 0, 0))", ValueError, r"Scenario.x_start must be finite, got array\(\[inf,"),
    ("Scenario.w_d NaN", "Scenario(w_d=(0, 0, np.nan))", ValueError, r"Scenario.w_d must be finite, got array\(\[ 0.,  0., nan\]\)"),
    ("Scenario.w0 string", "Scenario(w0='abc')", ValueError, r"Scenario.w0 must be real numbers of shape \(3,\), got 'abc'"),
    ("unknown Scenario field", "dajax.paper_scenario(foo=1)", TypeError, r"unexpected keyword argument 'foo'"),
    ("start out of reach (rollout)", "rollout(SYSTEM, G, Scenario(x_start=(10.0, 0, 0), horizon=0.05, motion_time=0.05), FP)", ValueError, r"the leader's start pose \(plant\) \[9.933, 0.0, 0.0\] is out of reach"),
    # Gains
    ("Gains entry 0", "Gains(**{**ONES, 'K_pb': (0, 1, 1)})", ValueError, r"Gains.K_pb must be > 0, got array\(\[0., 1., 1.\]\)"),
    ("Gains entry NaN", "Gains(**{**ONES, 'K_pf': (np.nan, 1, 1)})", ValueError, r"Gains.K_pf must be finite, got array\(\[nan,"),
    ("Gains entry inf", "Gains(**{**ONES, 'K_db': (np.inf, 1, 1)})", ValueError, r"Gains.K_db must be finite, got array\(\[inf,"),
    ("Gains string", "Gains(**{**ONES, 'K_db': 'a'})", ValueError, r"Gains.K_db must be real numbers of shape \(3,\), got 'a'"),
    ("Gains None", "Gains(**{**ONES, 'K_db': None})", ValueError, r"Gains.K_db must have shape \(3,\), got shape \(\): None"),
    ("Gains scalar", "Gains(**{**ONES, 'K_db': 1.0})", ValueError, r"Gains.K_db must have shape \(3,\), got shape \(\): 1.0"),
    ("Gains shape (3, 3)", "Gains(**{**ONES, 'K_db': np.ones((3, 3))})", ValueError, r"Gains.K_db must have shape \(3,\), got shape \(3, 3\)"),
    ("Gains booleans", "Gains(**{**ONES, 'K_df': (True, True, True)})", ValueError, r"Gains.K_df must be real numbers"),
    ("from_damping without a scheme", "Gains.from_damping((10, 1), (50, 1))", ValueError, r"Gains.from_damping needs scheme=: the follower's gains for a damping pair differ by the factor K_pp"),
    ("from_damping omega < 0", "Gains.from_damping((-10, 1), (50, 1), scheme='force_position')", ValueError, r"omega must be > 0, got array\(-10\.\)"),
    ("from_damping zeta 0", "Gains.from_damping((10, 0), (50, 1), scheme='force_position')", ValueError, r"zeta must be > 0, got array\(0\.\)"),
    ("from_damping omega NaN", "Gains.from_damping((10, 1), (np.nan, 1), scheme='force_position')", ValueError, r"omega must be finite, got array\(nan\)"),
    ("from_damping string", "Gains.from_damping(('a', 1), (50, 1), scheme='force_position')", ValueError, r"omega must be real numbers of shape \(\), got 'a'"),
    ("from_damping None", "Gains.from_damping((None, 1), (50, 1), scheme='force_position')", ValueError, r"leader omega must be real numbers .*got None"),
    ("from_damping shape (2,)", "Gains.from_damping((10, 1), ((50, 50), 1), scheme='force_position')", ValueError, r"follower omega must have shape \(\) or \(3,\), got shape \(2,\)"),
    ("from_damping not a pair", "Gains.from_damping(10, (50, 1), scheme='force_position')", ValueError, r"leader must be a pair \(omega, zeta\), got 10"),
    ("from_damping a triple", "Gains.from_damping((10, 1, 1), (50, 1), scheme='force_position')", ValueError, r"leader must be a pair \(omega, zeta\), got \(10, 1, 1\)"),
    ("from_damping unknown scheme", "Gains.from_damping((10, 1), (50, 1), scheme='x')", ValueError, r"unknown scheme 'x'; valid schemes are force_position"),
    ("from_damping K_pp < 0", "Gains.from_damping((10, 1), (50, 1), scheme='position_position', K_pp=(-1, 1, 1))", ValueError, r"K_pp must be > 0, got array\(\[-1.,  1.,  1.\]\)"),
    ("from_dict a list", "Gains.from_dict([1, 2])", ValueError, r"gains need exactly the keys \['K_db', 'K_df', 'K_pb', 'K_pf'\], got list"),
    ("from_dict None", "Gains.from_dict(None)", ValueError, r"gains need exactly the keys .*, got NoneType"),
    ("from_dict extra key", "Gains.from_dict({**ONES, 'x': 1})", ValueError, r"gains need exactly the keys .*, got \['K_db', 'K_df', 'K_pb', 'K_pf', 'x'\]"),
    ("from_dict mixed key types", "Gains.from_dict({**ONES, 1: 2})", ValueError, r"gains need exactly the keys"),
    ("from_dict entry too short", "Gains.from_dict({**ONES, 'K_pb': [1, 1]})", ValueError, r"Gains.K_pb must have shape \(3,\), got shape \(2,\)"),
    ("from_dict strings", "Gains.from_dict({**ONES, 'K_pb': ['a', 'b', 'c']})", ValueError, r"Gains.K_pb must be real numbers of shape \(3,\)"),
    ("from_dict None entry", "Gains.from_dict({**ONES, 'K_pb': None})", ValueError, r"Gains.K_pb must have shape \(3,\), got shape \(\): None"),
    ("paper_gains None", "dajax.paper_gains(None)", ValueError, r"unknown damping case None; valid cases are overdamped, critical, underdamped"),
    # rollout
    ("rollout scheme None", "rollout(SYSTEM, G, SC, None)", ValueError, r"unknown scheme None; valid schemes are"),
    ("rollout system a string", "rollout('sys', G, SC, FP)", ValueError, r"system must be a DualArm, got str"),
    ("rollout scenario a dict", "rollout(SYSTEM, G, {}, FP)", ValueError, r"scenario must be a Scenario, got dict"),
    ("rollout model a string", "rollout(SYSTEM, G, SC, FP, model='m')", ValueError, r"model must be a DualArm, got str"),
    ("rollout grad_checkpoint 0", "rollout(SYSTEM, G, SC, FP, grad_checkpoint=0)", ValueError, r"grad_checkpoint must be a positive int or None, got 0"),
    ("rollout grad_checkpoint 1.5", "rollout(SYSTEM, G, SC, FP, grad_checkpoint=1.5)", ValueError, r"grad_checkpoint must be a positive int or None, got 1.5"),
    ("rollout grad_checkpoint True", "rollout(SYSTEM, G, SC, FP, grad_checkpoint=True)", ValueError, r"grad_checkpoint must be a positive int or None, got True"),
    ("rollout of batched gains", "rollout(SYSTEM, BATCH, SC, FP)", ValueError, r"gains must be one gain set"),
    ("rollout scheme a number", "rollout(SYSTEM, G, SC, 3)", ValueError, r"unknown scheme 3; valid schemes are force_position, .*, or a follower law: a callable law\(model, gains, w_d, v, measurement\)"),
    ("initial_state system a string", "dajax.initial_state('s', SC)", ValueError, r"system must be a DualArm, got str"),
    ("rollout too long for memory", "rollout(SYSTEM, G, Scenario(horizon=1e9), FP)", ValueError, r"a rollout of Scenario.horizon=1e\+09 s at dt=0.001 s \(1e\+12 steps\) needs about 4.1e\+05 GiB for its trajectory, more than this machine's .* GiB; use a shorter horizon, or dajax.reduce_rollout"),
    ("reduce_rollout of no reduction", "dajax.reduce_rollout(SYSTEM, G, SC, FP, object())", ValueError, r"reduction must have init, update and finish methods, got object without a callable init"),
    ("reduce_rollout Every(0)", "dajax.Every(0)", ValueError, r"Every.stride must be a positive int, got 0"),
    ("reduce_rollout Every(2.5)", "dajax.Every(2.5)", ValueError, r"Every.stride must be a positive int, got 2.5"),
    # damping_grid, stack_gains
    ("damping_grid strings", "damping_grid(['a'], [1.0], [20.0], [1.0])", ValueError, r"leader_omega must be real numbers, got \['a'\]"),
    ("damping_grid None", "damping_grid([10.0], None, [20.0], [1.0])", ValueError, r"leader_zeta must be real numbers, got None"),
    ("damping_grid 2-D", "damping_grid([[10.0, 20.0]], [1.0], [20.0], [1.0])", ValueError, r"leader_omega must be a non-empty 1-D range, got array\(\[\[10., 20.\]\]\)"),
    ("damping_grid inf", "damping_grid([10.0], [np.inf], [20.0], [1.0])", ValueError, r"leader_zeta must be finite and > 0, got array\(\[inf\]\)"),
    ("damping_grid unknown scheme", "damping_grid([10.0], [1.0], [20.0], [1.0], scheme='x')", ValueError, r"unknown scheme 'x'"),
    ("damping_grid K_pp 0", "damping_grid([10.0], [1.0], [20.0], [1.0], scheme='position_position', K_pp=(0, 1, 1))", ValueError, r"K_pp must be > 0, got array\(\[0., 1., 1.\]\)"),
    ("stack_gains of numbers", "stack_gains([1, 2])", ValueError, r"stack_gains: item 0 must be a Gains, got int"),
    ("stack_gains of a batch", "stack_gains([G, BATCH])", ValueError, r"stack_gains: item 1 must be one gain set \(leaves of shape \(3,\)\), got shapes \[\(2, 3\)\]"),
    # sweep
    ("sweep of one gain set", "sweep(SYSTEM, G, SC, FP)", ValueError, r"batched Gains.K_pb must have shape \(B, 3\) with B >= 1, got shape \(3,\)"),
    ("Gains.batch of batch sizes that differ", "Gains.batch(ONES2, ONES2, np.ones((3, 3)), ONES2)", ValueError, r"batched Gains need the same number of gain sets in every field: K_pf has 3, the others 2"),
    ("Gains.batch of sizes that all differ", "Gains.batch(np.ones((1, 3)), ONES2, np.ones((3, 3)), np.ones((4, 3)))", ValueError, r"batched Gains need the same number of gain sets in every field: K_pb has 1, K_db has 2, K_pf has 3, K_df has 4$"),
    ("sweep of a dict", "sweep(SYSTEM, {'K_pb': np.ones((2, 3))}, SC, FP)", ValueError, r"gains_batch must be a batched Gains .*, got dict"),
    ("sweep chunk_size 0", "sweep(SYSTEM, BATCH, SC, FP, chunk_size=0)", ValueError, r"chunk_size must be an integer >= 1, got 0"),
    ("sweep chunk_size -1", "sweep(SYSTEM, BATCH, SC, FP, chunk_size=-1)", ValueError, r"chunk_size must be an integer >= 1, got -1"),
    ("sweep chunk_size 1.5", "sweep(SYSTEM, BATCH, SC, FP, chunk_size=1.5)", ValueError, r"chunk_size must be an integer >= 1, got 1.5"),
    ("sweep chunk_size a string", "sweep(SYSTEM, BATCH, SC, FP, chunk_size='a')", ValueError, r"chunk_size must be an integer >= 1, got 'a'"),
    ("sweep unknown scheme", "sweep(SYSTEM, BATCH, SC, 'hybrid')", ValueError, r"unknown scheme 'hybrid'"),
    ("sweep system a string", "sweep('s', BATCH, SC, FP)", ValueError, r"system must be a DualArm, got str"),
    ("sweep scenario None", "sweep(SYSTEM, BATCH, None, FP)", ValueError, r"scenario must be a Scenario, got NoneType"),
    ("sweep model a string", "sweep(SYSTEM, BATCH, SC, FP, model='m')", ValueError, r"model must be a DualArm or None, got str"),
    ("sweep weights a dict", "sweep(SYSTEM, BATCH, SC, FP, weights={'tracking': 1})", ValueError, r"weights must be a CostWeights, got dict"),
    ("sweep weight NaN", "sweep(SYSTEM, BATCH, SC, FP, weights=CostWeights(tracking=np.nan))", ValueError, r"CostWeights.tracking must be a finite number >= 0, got nan"),
    ("sweep scale 0", "sweep(SYSTEM, BATCH, SC, FP, weights=CostWeights(position_scale=0.0))", ValueError, r"CostWeights.position_scale must be a finite number > 0, got 0.0"),
    ("sweep end out of reach", "sweep(SYSTEM, BATCH, Scenario(x_end=(5.0, 0, 0), horizon=0.05, motion_time=0.05), FP)", ValueError, r"the leader's end pose \(model\) \[4.933, 0.0, 0.0\] is out of reach"),
    ("sweep of a noisy scenario", "sweep(SYSTEM, BATCH, Scenario(sigma_q=1e-3, horizon=0.05, motion_time=0.05), FP)", ValueError, r"Scenario.sigma_q=\[0.001, 0.001, 0.001\] asks for measurement noise, which needs a PRNG key: key=jax.random.key\(seed\) \(rollout, objective, sweep\), or keys= with one key per plant"),
    ("sweep cost not callable", "sweep(SYSTEM, BATCH, SC, FP, cost=3)", ValueError, r"cost must be a callable cost\(trajectory\) or None, got 3"),
    ("sweep resume a dict", "sweep(SYSTEM, BATCH, SC, FP, resume={'done': 1})", ValueError, r"resume must be a SweepCheckpoint or None, got dict"),
    ("sweep resume of another sweep", "sweep(SYSTEM, BATCH, SC, FP, resume=SweepCheckpoint(1, None, 'another'))", ValueError, r"resume: the checkpoint belongs to another sweep"),
    # CostWeights
    ("CostWeights weight a string", "CostWeights(tracking='a')", ValueError, r"CostWeights.tracking must be a finite number"),
    ("CostWeights weight < 0", "CostWeights(force=-1.0)", ValueError, r"CostWeights.force must be a finite number >= 0"),
    ("CostWeights scale 1e300", "CostWeights(force_scale=1e300)", ValueError, r"CostWeights.force_scale must be within \[1e-09, 1e\+09\] \(a scale in SI units: the cost divides by its square\), so that the cost stays finite in float32, got 1e\+300"),
    ("CostWeights scale 1e-300", "CostWeights(position_scale=1e-300)", ValueError, r"CostWeights.position_scale must be within \[1e-09, 1e\+09\] .*, got 1e-300"),
    ("CostWeights scale just under 1e-9", "CostWeights(torque_scale=0.99e-9)", ValueError, r"CostWeights.torque_scale must be within \[1e-09, 1e\+09\] .*, got 9.9e-10"),
    ("CostWeights weight 1e300", "CostWeights(divergence=1e300)", ValueError, r"CostWeights.divergence must be within \[0, 1e\+09\] \(a weight: the cost multiplies by it\), so that the cost stays finite in float32, got 1e\+300"),
    ("CostWeights weight 2e9", "CostWeights(tracking=2e9)", ValueError, r"CostWeights.tracking must be within \[0, 1e\+09\] .*, got 2000000000.0"),
    # objective (what tune minimises)
    ("objective unknown scheme", "objective(SYSTEM, SC, 'hybrid')", ValueError, r"unknown scheme 'hybrid'; valid schemes are force_position, .*, or a follower law"),
    ("objective system a string", "objective('s', SC, FP)", ValueError, r"system must be a DualArm, got str"),
    ("objective scenario None", "objective(SYSTEM, None, FP)", ValueError, r"scenario must be a Scenario, got NoneType"),
    ("objective model a string", "objective(SYSTEM, SC, FP, model='m')", ValueError, r"model must be a DualArm or None, got str"),
    ("objective weight < 0", "objective(SYSTEM, SC, FP, weights=CostWeights(effort=-1.0))", ValueError, r"CostWeights.effort must be a finite number >= 0, got -1.0"),
    ("objective weight a string", "objective(SYSTEM, SC, FP, weights=CostWeights(tracking='a'))", ValueError, r"CostWeights.tracking must be a finite number >= 0, got 'a'"),
    ("objective scale inf", "objective(SYSTEM, SC, FP, weights=CostWeights(force_scale=np.inf))", ValueError, r"CostWeights.force_scale must be a finite number > 0, got inf"),
    ("objective scale 1e300", "objective(SYSTEM, SC, FP, weights=CostWeights(moment_scale=1e300))", ValueError, r"CostWeights.moment_scale must be within \[1e-09, 1e\+09\] .*, got 1e\+300"),
    ("objective of a noisy scenario", "objective(SYSTEM, Scenario(sigma_w=0.1, horizon=0.05, motion_time=0.05), FP)", ValueError, r"Scenario.sigma_w=\[0.1, 0.1, 0.1\] asks for measurement noise, which needs a PRNG key: key=jax.random.key\(seed\) \(rollout, objective, sweep\), or keys= with one key per plant"),
    ("objective start out of reach", "objective(SYSTEM, Scenario(x_start=(10.0, 0, 0), horizon=0.05, motion_time=0.05), FP)", ValueError, r"the leader's start pose \(plant\) \[9.933, 0.0, 0.0\] is out of reach"),
    ("objective grad_checkpoint 0", "objective(SYSTEM, SC, FP, grad_checkpoint=0)", ValueError, r"grad_checkpoint must be a positive int or None, got 0"),
    ("objective cost not callable", "objective(SYSTEM, SC, FP, cost=3)", ValueError, r"cost must be a callable cost\(trajectory\) or None, got 3"),
    ("objective residuals without a cost", "objective(SYSTEM, SC, FP, residuals=lambda tr: tr.wrench)", ValueError, r"residuals= goes with a custom cost= and must be a callable residuals\(trajectory\), got .* without a cost"),
    # tune
    ("tune objective not callable", "tune(3, G)", ValueError, r"objective must be a callable objective\(gains\), got 3"),
    ("tune start a dict", "tune(OBJ, {'K_pb': 1})", ValueError, r"init_gains must be a Gains, got dict"),
    ("tune start a batch", "tune(OBJ, BATCH)", ValueError, r"init_gains must be one gain set \(leaves of shape \(3,\)\), got shapes \[\(2, 3\)\]"),
    ("tune require_stable 1", "tune(OBJ, G, require_stable=1.0)", ValueError, r"require_stable is a damping ratio below 1, got 1.0"),
    ("tune require_stable negative", "tune(OBJ, G, require_stable=-0.1)", ValueError, r"require_stable must be a finite number >= 0, got -0.1"),
    ("tune require_stable, nothing to certify", "tune(lambda g: 0.0, G, require_stable=0.1)", ValueError, r"require_stable needs an objective with certify\(gains\) \(dajax.objective's and dajax.robust_objective's have one\); got function"),
    ("tune steps 0 (as --steps 0)", "tune(OBJ, G, steps=0)", ValueError, r"steps must be an integer >= 1, got 0"),
    ("tune steps -1", "tune(OBJ, G, steps=-1)", ValueError, r"steps must be an integer >= 1, got -1"),
    ("tune steps 1.5", "tune(OBJ, G, steps=1.5)", ValueError, r"steps must be an integer >= 1, got 1.5"),
    ("tune steps a string", "tune(OBJ, G, steps='2')", ValueError, r"steps must be an integer >= 1, got '2'"),
    ("tune steps None", "tune(OBJ, G, steps=None)", ValueError, r"steps must be an integer >= 1, got None"),
    ("tune unknown optimizer", "tune(OBJ, G, optimizer='sgd')", ValueError, r"unknown optimizer 'sgd'; valid: None \(auto\), dajax.LevenbergMarquardt\(\), dajax.LBFGS\(\), dajax.Adam\(\), dajax.Optax\(\.\.\.\), an optax.GradientTransformation, or a name: auto, lbfgs, adam, lm"),
    ("tune lm of an objective without residuals", "tune(lambda g: jnp.sum(g.K_pb), G, dajax.LevenbergMarquardt())", ValueError, r"LevenbergMarquardt needs an objective with residuals\(gains\)"),
    ("tune lm of a custom cost without residuals", "tune(objective(SYSTEM, SC, FP, cost=lambda tr: jnp.sum(tr.wrench ** 2)), G, dajax.LevenbergMarquardt())", ValueError, r"this objective's custom cost has no residuals: pass objective\(\.\.\., residuals=f\)"),
    ("tune optimizer a list", "tune(OBJ, G, optimizer=['adam'])", ValueError, r"unknown optimizer \['adam'\]"),
    ("Adam learning_rate < 0", "dajax.Adam(learning_rate=-1.0)", ValueError, r"learning_rate must be a finite number > 0, got -1.0"),
    ("Adam learning_rate NaN", "dajax.Adam(learning_rate=np.nan)", ValueError, r"learning_rate must be a finite number > 0, got nan"),
    ("LBFGS max_step 0", "dajax.LBFGS(max_step=0.0)", ValueError, r"max_step must be a finite number > 0, got 0.0"),
    ("LevenbergMarquardt rtol NaN", "dajax.LevenbergMarquardt(rtol=np.nan)", ValueError, r"rtol must be a finite number >= 0, got nan"),
    ("LBFGS patience 0", "dajax.LBFGS(patience=0)", ValueError, r"patience must be an integer >= 1, got 0"),
    ("LevenbergMarquardt model_rtol < 0", "dajax.LevenbergMarquardt(model_rtol=-1.0)", ValueError, r"model_rtol must be a finite number >= 0, got -1.0"),
    ("Optax of a string", "dajax.Optax('adam')", ValueError, r"Optax takes an optax.GradientTransformation, got 'adam'"),
    ("tune resume a dict", "tune(OBJ, G, resume={'step': 1})", ValueError, r"resume must be a TuneCheckpoint or None, got dict"),
    ("tune resume of another problem", "tune(OBJ, G, resume=TuneCheckpoint(1, None, None, {}, None, 1.0, 0, 0, 'another'))", ValueError, r"resume: the checkpoint belongs to another problem"),
    ("tune resume of another optimiser", "tune(OBJ, G, resume=TuneCheckpoint(1, None, None, {}, None, 1.0, 0, 0))", ValueError, r"resume: the checkpoint was written by another optimiser"),
    # robust: a batch of plants
    ("robust_objective of one system", "dajax.robust_objective(SYSTEM, SC, FP)", ValueError, r"plants must be a batched DualArm \(every leaf with one leading axis n, e.g. from sample_systems\), got leading sizes"),
    ("robust_objective keys for 3 of 2 plants", "dajax.robust_objective(PLANTS, SC, FP, keys=jax.random.split(jax.random.key(0), 3))", ValueError, r"keys must hold one key per plant \(2\), got shape \(3,\)"),
    ("robust_objective unknown risk", "dajax.robust_objective(PLANTS, SC, FP, risk='median')", ValueError, r"unknown risk measure 'median'; valid: mean, cvar, worst"),
    ("evaluate_on_plants of one system", "dajax.evaluate_on_plants(SYSTEM, G, SC, FP)", ValueError, r"plants must be a batched DualArm .*, got leading sizes"),
    ("evaluate_on_plants keys for 1 of 2 plants", "dajax.evaluate_on_plants(PLANTS, G, SC, FP, keys=jax.random.split(jax.random.key(0), 1))", ValueError, r"keys must hold one key per plant \(2\), got shape \(1,\)"),
    ("robust_tune of one system", "dajax.robust_tune(SYSTEM, G, SC, FP)", ValueError, r"plants must be a batched DualArm .*, got leading sizes"),
    ("robust_tune unknown risk", "dajax.robust_tune(PLANTS, G, SC, FP, risk='max')", ValueError, r"unknown risk measure 'max'; valid: mean, cvar, worst"),
    # animations (TR: a rollout of SYSTEM over SC)
    ("animate a trajectory of another payload", "plot.animate(replace(SYSTEM, payload=Payload(length=0.3, mass=0.5, inertia=0.04)), TR)", ValueError, r"trajectory 'rollout' is not a rollout of this system: at sample 0, its x_obj \(the object centre\) is 83 mm from what the system's kinematics give for its joint angles \(tolerance 0.1 mm\)"),
    ("animate a trajectory of another stiffness", "plot.animate(replace(SYSTEM, K_pp=(500.0, 500.0, 50.0)), TR)", ValueError, r"trajectory 'rollout' is not a rollout of this system: at sample 0, its wrench / K_pp \(the contact deflection\) is 14.14 mm from"),
    ("animate a trajectory without samples", "plot.animate(SYSTEM, jax.tree.map(lambda x: x[:0] if x.ndim else x, TR))", ValueError, r"trajectory 'rollout' has no samples \(t has shape \(0,\)\): there is no frame to draw"),
    ("animate a batch of rollouts", "plot.animate(SYSTEM, jax.tree.map(lambda x: x[None], TR))", ValueError, r"trajectory 'rollout': t must be 1-D \(one rollout\), got shape \(1, 51\)"),
    ("animate rollouts sampled apart", "plot.animate(SYSTEM, [TR, TR._replace(t=2 * TR.t)])", ValueError, r"trajectory 'rollout 2' is sampled at other times than 'rollout 1' \(51 samples to 0.1 s, against 51 to 0.05 s\): overlaid rollouts need the same scenario"),
    ("animate a string", "plot.animate(SYSTEM, 'TR')", ValueError, r"trajectory must be a Trajectory or a non-empty sequence of them, got str 'TR'"),
    ("animate no trajectories", "plot.animate(SYSTEM, [])", ValueError, r"trajectory must be a Trajectory or a non-empty sequence of them, got list \[\]"),
    ("animate one label for two", "plot.animate(SYSTEM, [TR, TR], labels=['tuned'])", ValueError, r"labels must be 2 string\(s\), one per trajectory, got \['tuned'\]"),
    ("animate fps 0", "plot.animate(SYSTEM, TR, fps=0)", ValueError, r"fps must be a finite number > 0, got 0"),
    ("animate system a string", "plot.animate('s', TR)", ValueError, r"system must be a DualArm, got str"),
    ("save_animation to .png", "plot.save_animation(plot.animate(SYSTEM, TR), 'a.png')", ValueError, r"a.png: an animation is written as .gif or .mp4, by the file's suffix"),
    ("save_animation of a figure", "plot.save_animation(plot.trajectory_figure(TR), 'a.gif')", ValueError, r"animation must be an ArmsAnimation \(from animate\), got Figure"),
    # checkpoint files (FILES)
    ("load_checkpoint: no such file", "dajax.load_checkpoint('missing.npz', TuneCheckpoint)", ValueError, r"no checkpoint at missing.npz"),
    ("load_checkpoint: truncated", "dajax.load_checkpoint('truncated.npz', TuneCheckpoint)", ValueError, r"corrupt checkpoint truncated.npz: truncated or damaged \(File is not a zip file\)"),
    ("load_checkpoint: not a zip file", "dajax.load_checkpoint('text.npz', TuneCheckpoint)", ValueError, r"corrupt checkpoint text.npz: not an .npz file"),
    ("load_checkpoint: a sweep's as a tune's", "dajax.load_checkpoint('sweep.npz', TuneCheckpoint)", ValueError, r"corrupt checkpoint sweep.npz: holds a 'SweepCheckpoint', not a TuneCheckpoint"),
]
# fmt: on

# fmt: off
# Cases that other test files already run: in the table, not repeated here.
API_ELSEWHERE = [
    ("Arm.lengths shape (2,)", "Arm(**{**ARM, 'lengths': (1.0, 1.0)})", "test_validation.py::test_bad_arm"),
    ("Arm.masses < 0", "Arm(**{**ARM, 'masses': (2.0, -2.0, 1.0)})", "test_validation.py::test_bad_arm"),
    ("Arm.inertias 0", "Arm(**{**ARM, 'inertias': (0.2, 0.0, 0.1)})", "test_validation.py::test_bad_arm"),
    ("Arm.lengths NaN", "Arm(**{**ARM, 'lengths': (1.0, np.nan, 0.5)})", "test_validation.py::test_bad_arm"),
    ("Arm.masses inf", "Arm(**{**ARM, 'masses': (2.0, np.inf, 1.0)})", "test_validation.py::test_bad_arm"),
    ("Arm.lengths a string", "Arm(**{**ARM, 'lengths': 'abc'})", "test_validation.py::test_bad_arm"),
    ("Arm.base shape (3,)", "Arm(**{**ARM, 'base': (0.0, 0.0, 0.0)})", "test_validation.py::test_bad_base_payload_and_system"),
    ("Arm.base NaN", "Arm(**{**ARM, 'base': (np.nan, 0.0)})", "test_validation.py::test_bad_base_payload_and_system"),
    ("Payload.mass < 0", "Payload(length=0.1, mass=-1.0, inertia=0.01)", "test_validation.py::test_bad_base_payload_and_system"),
    ("DualArm.K_pp 0", "replace(SYSTEM, K_pp=(1000.0, 0.0, 100.0))", "test_validation.py::test_bad_base_payload_and_system"),
    ("DualArm.K_pp inf", "replace(SYSTEM, K_pp=(1000.0, np.inf, 100.0))", "test_validation.py::test_bad_base_payload_and_system"),
    ("DualArm.gravity < 0", "replace(SYSTEM, gravity=-9.81)", "test_validation.py::test_bad_base_payload_and_system"),
    ("DualArm.leader not an Arm", "replace(SYSTEM, leader='arm')", "test_validation.py::test_bad_base_payload_and_system"),
    ("Scenario.dt 0", "dajax.paper_scenario(dt=0.0)", "test_validation.py::test_bad_scenario"),
    ("Scenario.dt < 0", "dajax.paper_scenario(dt=-1e-3)", "test_validation.py::test_bad_scenario"),
    ("Scenario.horizon NaN", "dajax.paper_scenario(horizon=float('nan'))", "test_validation.py::test_bad_scenario"),
    ("horizon shorter than the motion", "dajax.paper_scenario(horizon=1.0)", "test_validation.py::test_bad_scenario"),
    ("Scenario.w0 NaN", "dajax.paper_scenario(w0=(1.0, np.nan, 0.0))", "test_validation.py::test_bad_scenario"),
    ("Scenario.x_end shape (2,)", "dajax.paper_scenario(x_end=(1.8, 0.0))", "test_validation.py::test_bad_scenario"),
    ("Scenario.motion_time < 0", "dajax.paper_scenario(motion_time=-2.0)", "test_validation.py::test_bad_scenario"),
    ("end out of reach", "rollout(SYSTEM, G, dajax.paper_scenario(x_end=(3.6, 0.0, 0.0)), FP)", "test_validation.py::test_unreachable_end_pose_raises_before_tracing"),
    ("start out of reach", "dajax.simulation.start_state.check_start(SYSTEM, dajax.paper_scenario(x_start=(-4.0, 0.0, 0.0)))", "test_validation.py::test_unreachable_start_raises"),
    ("Gains shape (2,)", "Gains(**{**ONES, 'K_pb': (1.0, 1.0)})", "test_validation.py::test_bad_gains"),
    ("Gains entry < 0", "Gains(**{**ONES, 'K_df': (1.0, -1.0, 1.0)})", "test_validation.py::test_bad_gains"),
    ("unknown damping case", "dajax.paper_gains('soft')", "test_validation.py::test_bad_gains"),
    ("from_dict missing keys", "Gains.from_dict({'K_pb': [1, 1, 1]})", "test_validation.py::test_bad_gains"),
    ("unknown scheme", "rollout(SYSTEM, G, SC, 'hybrid')", "test_validation.py::test_unknown_scheme_lists_the_valid_ones"),
    ("paper_system unknown scheme", "dajax.paper_system('hybrid')", "test_validation.py::test_unknown_scheme_lists_the_valid_ones"),
    ("rollout gains a dict", "rollout(SYSTEM, {'K_pb': 1}, SC, FP)", "test_validation.py::test_wrong_argument_types"),
    ("damping_grid empty range", "damping_grid([10.0], [1.0], [20.0], [])", "test_tuning.py::test_damping_grid_and_bad_batches"),
    ("damping_grid omega < 0", "damping_grid([10.0], [1.0], [-20.0], [1.0])", "test_tuning.py::test_damping_grid_and_bad_batches"),
    ("stack_gains of nothing", "stack_gains([])", "test_tuning.py::test_damping_grid_and_bad_batches"),
    ("sweep batch entry < 0", "sweep(SYSTEM, Gains.batch(np.array([[1.0, 1, 1], [1, -1, 1]]), *[np.ones((2, 3))] * 3), SC, FP)", "test_tuning.py::test_damping_grid_and_bad_batches"),
]
# fmt: on


def _tune_config(**changes):
    config = dict(
        command="tune",
        schemes=["force_position"],
        presets=["critical"],
        steps=2,
        optimizer="adam",
        grad_checkpoint=None,
        horizon=0.1,
        dt=0.001,
        float32=False,
    )
    return json.dumps({**config, **changes})


def _sweep_config(**changes):
    config = dict(
        command="sweep",
        scheme="force_position",
        omega=[20.0, 40.0],
        zeta=[1.0],
        horizon=0.1,
        dt=0.001,
        chunk_size=2,
        float32=False,
    )
    return json.dumps({**config, **changes})


# Files a case starts from, relative to its (temporary) working folder.
SETUPS = {
    "none": {},
    "cell.toml: a misspelt key": {"cell.toml": "# my cell\n[scenario]\nhorizn = 3.0\n"},
    "cell.toml: a misspelt table": {"cell.toml": "[scenaro]\nhorizon = 3.0\n"},
    "cell.toml: a key outside a table": {"cell.toml": "dt = 0.001\n"},
    "cell.toml: dt in metres": {"cell.toml": '[scenario]\n\ndt = "1 m"\n'},
    "cell.toml: a unit on a weight": {"cell.toml": '[cost]\ntracking = "2 N"\n'},
    "cell.toml: a negative mass": {"cell.toml": "[system.leader]\nmasses = [2.0, -1.0, 1.0]\n"},
    "cell.toml: K_pp of 2": {"cell.toml": "[system]\nK_pp = [1000.0, 1000.0]\n"},
    "cell.toml: zero torque limit": {"cell.toml": "[system]\ntau_max_a = 0\n"},
    "cell.toml: a string weight": {"cell.toml": '[cost]\nforce = "heavy"\n'},
    "cell.toml: steps 2.5": {"cell.toml": "[run]\nsteps = 2.5\n"},
    "cell.toml: an unknown scheme": {"cell.toml": '[run]\nschemes = ["hybrid"]\n'},
    "cell.toml: spread 1": {"cell.toml": "[robust]\nspread_K_pp = 1.0\n"},
    "cell.toml: not TOML": {"cell.toml": "[scenario\n"},
    "cell.toml: a short horizon": {"cell.toml": "[scenario]\nhorizon = 1.0\n"},
    "cell.toml: dt not dividing": {"cell.toml": "[scenario]\ndt = 0.007\n"},
    "cell.toml: two schemes": {
        "cell.toml": '[run]\nschemes = ["force_position", "position_position"]\n'
    },
    "cell.toml: zeta range upside down": {"cell.toml": "[sweep]\nzeta_min = 2.0\nzeta_max = 1.0\n"},
    "cell.toml: robust with lm": {
        "cell.toml": '[run]\noptimizer = "lm"\n[robust]\nplants = 4\nrisk = "cvar"\n'
    },
    "cell.toml: a horizon of 1e9 s": {"cell.toml": "[scenario]\nhorizon = 1e9\n"},
    "cell.toml: 1e8 plants": {"cell.toml": "[robust]\nplants = 100000000\n"},
    "cell.toml: a horizon of 1e400": {"cell.toml": "[scenario]\nhorizon = 1" + "0" * 400 + "\n"},
    "cell.toml: a seed of 2**63": {"cell.toml": "[run]\nseed = 9223372036854775808\n"},
    "cell.toml: quoted table and key": {"cell.toml": '# quoted\n["scenario"]\n"dt" = "1 m"\n'},
    "cell.toml: one unit for sigma_w": {"cell.toml": '[scenario]\nsigma_w = "0.1 N"\n'},
    "cell.toml: not text": {"cell.toml": b"\x80\x81"},
    "cell.toml: an array of tables": {"cell.toml": "[[run]]\nsteps = 2\n"},
    "cell.toml: an unreachable end": {"cell.toml": "[scenario]\nx_end = [3.6, 0.0, 0.0]\n"},
    "gains.json: no K_df": {
        "gains.json": '{"K_pb": [1, 1, 1], "K_db": [1, 1, 1], "K_pf": [1, 1, 1]}'
    },
    "gains.json: no scheme": {
        "gains.json": '{"K_pb": [1, 1, 1], "K_db": [1, 1, 1], "K_pf": [1, 1, 1], "K_df": [1, 1, 1]}'
    },
    "gains.json: a list": {"gains.json": "[1, 2]"},
    "gains.json: not text": {"gains.json": b"\x80\x81"},
    "gains.json: NaN": {
        "gains.json": '{"K_pb": [NaN, 1, 1], "K_db": [1, 1, 1], "K_pf": [1, 1, 1], "K_df": [1, 1, 1]}'
    },
    "gains.json: 2 entries": {
        "gains.json": '{"K_pb": [1, 1], "K_db": [1, 1, 1], "K_pf": [1, 1, 1], "K_df": [1, 1, 1]}'
    },
    "gains.json: a folder": {"gains.json/x": ""},
    "a file named out": {"out": ""},
    "a run in out": {"out/config.json": _tune_config()},
    "run: a file": {"run": ""},
    "run: a sweep": {"run/config.json": _sweep_config()},
    "run: steps 'abc'": {"run/config.json": _tune_config(steps="abc")},
    "run: scheme 'hybrid'": {"run/config.json": _tune_config(schemes=["hybrid"])},
    "run: horizon null": {"run/config.json": _tune_config(horizon=None)},
    "run: no optimizer": {"run/config.json": _tune_config(optimizer=None)},
    "run: float32": {"run/config.json": _tune_config(float32=True)},
    "run: truncated checkpoint": {
        "run/config.json": _tune_config(),
        "run/checkpoint_force_position-critical.npz": _FOREIGN_TUNE[:20],
    },
    "run: checkpoint of a dict": {
        "run/config.json": _tune_config(),
        "run/checkpoint_force_position-critical.npz": _npz({"step": 1}),
    },
    "run: checkpoint without its entries": {
        "run/config.json": _tune_config(),
        "run/checkpoint_force_position-critical.npz": _npz({"kind": "TuneCheckpoint"}),
    },
    "run: checkpoint without meta": {
        "run/config.json": _tune_config(),
        "run/checkpoint_force_position-critical.npz": _npz(None, step=np.array(1)),
    },
    "run: checkpoint of another problem": {
        "run/config.json": _tune_config(),
        "run/checkpoint_force_position-critical.npz": _FOREIGN_TUNE,
    },
    "run: truncated result": {
        "run/config.json": _tune_config(),
        "run/result_force_position-critical.json": '{"run": "force_posi',
    },
    "run: result without costs": {
        "run/config.json": _tune_config(),
        "run/result_force_position-critical.json": '{"run": "force_position-critical"}',
    },
    "sweep run: a tune": {"run/config.json": _tune_config()},
    "sweep run: no chunk_size": {
        "run/config.json": json.dumps(
            {k: v for k, v in json.loads(_sweep_config()).items() if k != "chunk_size"}
        )
    },
    "sweep run: omega []": {"run/config.json": _sweep_config(omega=[])},
    "sweep run: checkpoint of a tune": {
        "run/config.json": _sweep_config(),
        "run/checkpoint.npz": _FOREIGN_TUNE,
    },
    "sweep run: checkpoint of another sweep": {
        "run/config.json": _sweep_config(),
        "run/checkpoint.npz": _FOREIGN_SWEEP,
    },
}

# fmt: off
# (what, setup, argv, pattern of the one stderr line)
CLI = [
    ("simulate --horizon 0", "none", "simulate --horizon 0", r"dajax simulate: error: Scenario.horizon must be finite and > 0, got 0.0"),
    ("simulate --horizon nan", "none", "simulate --horizon nan", r"dajax simulate: error: Scenario.horizon must be finite and > 0, got nan"),
    ("simulate --dt above --horizon", "none", "simulate --dt 1 --horizon 0.5 --motion-time 0.5", r"dajax simulate: error: Scenario.horizon=0.5 is shorter than one step dt=1.0"),
    ("simulate --horizon below the move", "none", "simulate --horizon 1", r"dajax simulate: error: the horizon, --horizon 1 s, is shorter than the leader's move, --motion-time 2 s \(its default\); give a move of at most 1 s, or a longer horizon"),
    ("tune --motion-time above --horizon", "none", "tune --horizon 0.5 --motion-time 0.8", r"dajax tune: error: the horizon, --horizon 0.5 s, is shorter than the leader's move, --motion-time 0.8 s; give a move of at most 0.5 s, or a longer horizon"),
    ("sweep --motion-time 0", "none", "sweep --motion-time 0", r"dajax sweep: error: argument --motion-time: must be > 0, got 0"),
    ("simulate --horizon 1e9", "none", "simulate --horizon 1e9", r"dajax simulate: error: a rollout of Scenario.horizon=1e\+09 s at dt=0.001 s \(1e\+12 steps\) needs about 4.1e\+05 GiB for its trajectory"),
    ("simulate --dt not dividing the horizon", "none", "simulate --dt 5", r"dajax simulate: error: Scenario.horizon=3.0 s is not a whole number of steps dt=5.0 s \(0.6 steps\); a rollout would simulate 5 s. Use horizon=5, or another dt"),
    ("simulate --horizon not a number", "none", "simulate --horizon abc", r"dajax simulate: error: argument --horizon: invalid float value: 'abc'"),
    ("tune --horizon inf", "none", "tune --horizon inf", r"dajax tune: error: argument --horizon: must be finite, got inf"),
    ("sweep --dt not a number", "none", "sweep --dt abc", r"dajax sweep: error: argument --dt: must be a number > 0, got 'abc'"),
    ("tune --steps not an integer", "none", "tune --steps 2.5", r"dajax tune: error: argument --steps: must be an integer > 0, got '2.5'"),
    ("tune --grad-checkpoint 0", "none", "tune --grad-checkpoint 0", r"dajax tune: error: argument --grad-checkpoint: must be > 0, got 0"),
    ("tune --optimizer sgd", "none", "tune --optimizer sgd", r"dajax tune: error: argument --optimizer: invalid choice: 'sgd'"),
    ("an abbreviated option", "none", "tune --hor 0.1", r"dajax: error: unrecognized arguments: --hor 0.1"),
    ("sweep --zeta-max inf", "none", "sweep --zeta-max inf", r"dajax sweep: error: argument --zeta-max: must be finite, got inf"),
    ("sweep range upside down", "none", "sweep --omega-min 300 --omega-max 10", r"dajax sweep: error: --omega-min 300 is above --omega-max 10"),
    ("--gains: no such file", "none", "simulate --gains gains.json", r"dajax simulate: error: --gains gains.json: no such file"),
    ("--gains: a folder", "gains.json: a folder", "simulate --gains gains.json", r"dajax simulate: error: --gains gains.json: cannot read it \(Is a directory\)"),
    ("--gains: not text", "gains.json: not text", "simulate --gains gains.json", r"dajax simulate: error: --gains gains.json: not JSON \('utf-8' codec can't decode"),
    ("--gains: a JSON list", "gains.json: a list", "simulate --gains gains.json", r"dajax simulate: error: --gains gains.json: gains need exactly the keys \['K_db', 'K_df', 'K_pb', 'K_pf'\], got list"),
    ("--gains: a NaN entry", "gains.json: NaN", "simulate --gains gains.json", r"dajax simulate: error: --gains gains.json: Gains.K_pb must be finite, got array\(\[nan,  1.,  1.\]\)"),
    ("--gains: a short entry", "gains.json: 2 entries", "simulate --gains gains.json", r"dajax simulate: error: --gains gains.json: Gains.K_pb must have shape \(3,\), got shape \(2,\)"),
    ("--out: a file", "a file named out", "tune --out out", r"dajax tune: error: --out: out is a file, not a folder"),
    ("--out: holds a run", "a run in out", "tune --out out", r"dajax tune: error: --out: out already holds a run; resume it with --resume out or choose another folder"),
    ("simulate --out: holds a run", "a run in out", "simulate --out out", r"dajax simulate: error: --out: out already holds a run; choose another folder"),
    ("tune --resume: a file", "run: a file", "tune --resume run", r"dajax tune: error: --resume run: cannot read config.json \(\[Errno 20\] Not a directory: 'run/config.json'\)"),
    ("tune --resume: a sweep run", "run: a sweep", "tune --resume run", r"dajax tune: error: --resume run: not a tune run \(its config.json's command is 'sweep'\)"),
    ("tune --resume: steps 'abc'", "run: steps 'abc'", "tune --resume run", r"dajax tune: error: --resume run: config.json's steps must be an integer > 0, got 'abc'"),
    ("tune --resume: unknown scheme", "run: scheme 'hybrid'", "tune --resume run", r"dajax tune: error: --resume run: config.json's schemes must be a list of force_position, .*, got \['hybrid'\]"),
    ("tune --resume: horizon null", "run: horizon null", "tune --resume run", r"dajax tune: error: --resume run: config.json's horizon must be a number > 0, got None"),
    ("tune --resume: optimizer null", "run: no optimizer", "tune --resume run", r"dajax tune: error: --resume run: config.json's optimizer must be auto or lbfgs or adam or lm, got None"),
    ("tune --resume with a setting", "none", "tune --resume run --steps 5 --horizon 1", r"dajax tune: error: --resume run takes the run's settings from its config.json; drop --horizon --steps"),
    ("tune --resume: other precision", "run: float32", "tune --resume run", r"dajax tune: error: --resume run: the run was made in float32; resume it with: dajax --float32 tune --resume run"),
    ("tune --resume: truncated checkpoint", "run: truncated checkpoint", "tune --resume run --quiet", r"dajax tune: error: corrupt checkpoint run/checkpoint_force_position-critical.npz: .*; delete it to restart force_position-critical from its preset"),
    ("tune --resume: checkpoint of a dict", "run: checkpoint of a dict", "tune --resume run --quiet", r"dajax tune: error: corrupt checkpoint run/checkpoint_force_position-critical.npz: holds no checkpoint kind, not a TuneCheckpoint; delete it to restart"),
    ("tune --resume: checkpoint without its entries", "run: checkpoint without its entries", "tune --resume run --quiet", r"dajax tune: error: corrupt checkpoint run/checkpoint_force_position-critical.npz: missing entry 'history_order'; delete it to restart"),
    ("tune --resume: checkpoint without meta", "run: checkpoint without meta", "tune --resume run --quiet", r"dajax tune: error: corrupt checkpoint run/checkpoint_force_position-critical.npz: no readable __meta__.json .*; delete it to restart"),
    ("tune --resume: checkpoint of another problem", "run: checkpoint of another problem", "tune --resume run --quiet", r"dajax tune: error: run/checkpoint_force_position-critical.npz: resume: the checkpoint belongs to another problem: the objective's fingerprint differs \(for dajax.objective: the system, scenario, model, weights, cost, scheme or noise key\) or the optimiser does; delete it to restart force_position-critical from its preset"),
    ("tune --resume: truncated result", "run: truncated result", "tune --resume run --quiet", r"dajax tune: error: corrupt run/result_force_position-critical.json \(Unterminated string .*\); delete it to redo force_position-critical"),
    ("tune --resume: result without costs", "run: result without costs", "tune --resume run --quiet", r"dajax tune: error: corrupt run/result_force_position-critical.json \(not an object with run, initial_cost, final_cost, before, after\); delete it to redo"),
    ("animate: not a run folder", "none", "animate run", r"dajax animate: error: run: not a run folder \(no config.json\)"),
    ("animate: a file as the run", "run: a file", "animate run", r"dajax animate: error: run: not a run folder \(no config.json\)"),
    ("animate: a sweep run", "run: a sweep", "animate run", r"dajax animate: error: run: dajax animate takes a tune or a simulate run; this one's config.json's command is 'sweep'"),
    ("animate: a tune run without gains yet", "sweep run: a tune", "animate run", r"dajax animate: error: run: the run has written no gains_\*.json yet"),
    ("animate: a tune run of scheme 'hybrid'", "run: scheme 'hybrid'", "animate run", r"dajax animate: error: run: config.json's schemes must be a list of force_position, .*, got \['hybrid'\]"),
    ("animate a run with a setting", "none", "animate run --horizon 1 --scheme position_position", r"dajax animate: error: run: a run is animated with its own settings \(its config.json\); drop --horizon --scheme"),
    ("animate --fps 0", "none", "animate --fps 0", r"dajax animate: error: argument --fps: must be > 0, got 0"),
    ("animate --gains: no such file", "none", "animate --gains gains.json", r"dajax animate: error: --gains gains.json: no such file"),
    ("--config: no such file", "none", "tune --config cell.toml", r"dajax tune: error: cell file 'cell.toml': no such file"),
    ("--config: a misspelt key", "cell.toml: a misspelt key", "tune --config cell.toml", r"dajax tune: error: cell.toml line 3: unknown key scenario.horizn \(did you mean horizon\?\); \[scenario\] has dt, horizon, motion_time"),
    ("--config: a misspelt table", "cell.toml: a misspelt table", "simulate --config cell.toml", r"dajax simulate: error: cell.toml line 1: unknown table \[scenaro\] \(did you mean \[scenario\]\?\); the tables are \[system\], "),
    ("--config: a key outside a table", "cell.toml: a key outside a table", "tune --config cell.toml", r"dajax tune: error: cell.toml line 1: key dt outside a table; every key belongs in one \(dt is in \[scenario\]\)"),
    ("--config: dt in metres", "cell.toml: dt in metres", "tune --config cell.toml", r"dajax tune: error: cell.toml line 3: scenario.dt is in s; 'm' is not a unit of that kind \(units: s, ms\), got '1 m'"),
    ("--config: a unit on a weight", "cell.toml: a unit on a weight", "tune --config cell.toml", r"dajax tune: error: cell.toml line 2: cost.tracking is dimensionless: give a plain number, got '2 N'"),
    ("--config: a negative mass", "cell.toml: a negative mass", "sweep --config cell.toml", r"dajax sweep: error: cell.toml line 2: system.leader.masses\[1\] must be > 0 \[kg\], got -1.0"),
    ("--config: K_pp of 2 entries", "cell.toml: K_pp of 2", "tune --config cell.toml", r"dajax tune: error: cell.toml line 2: system.K_pp must be a list of 3 numbers \[N/m, N/m, N m/rad\], got \[1000.0, 1000.0\]"),
    ("--config: a zero torque limit", "cell.toml: zero torque limit", "tune --config cell.toml", r"dajax tune: error: cell.toml line 2: system.tau_max_a must be > 0 \(inf: no limit\) \[N m\], got 0"),
    ("--config: a word for a weight", "cell.toml: a string weight", "tune --config cell.toml", r"dajax tune: error: cell.toml line 2: cost.force is dimensionless: give a plain number, got 'heavy'"),
    ("--config: steps 2.5", "cell.toml: steps 2.5", "tune --config cell.toml", r"dajax tune: error: cell.toml line 2: run.steps must be an integer from 1 to 2147483647, got 2.5"),
    ("--config: an unknown scheme", "cell.toml: an unknown scheme", "tune --config cell.toml", r"dajax tune: error: cell.toml line 2: run.schemes must be a list of distinct names from force_position, "),
    ("--config: a spread of 1", "cell.toml: spread 1", "tune --config cell.toml", r"dajax tune: error: cell.toml line 2: robust.spread_K_pp must be in \[0, 1\), got 1.0"),
    ("--config: not TOML", "cell.toml: not TOML", "tune --config cell.toml", r"dajax tune: error: cell.toml: not valid TOML \(Expected '\]' at the end of a table declaration \(at line 1, column 10\)\)"),
    ("--config: a horizon below the move", "cell.toml: a short horizon", "tune --config cell.toml", r"dajax tune: error: the horizon, scenario.horizon = 1 s \(cell.toml line 2\), is shorter than the leader's move, --motion-time 2 s \(its default\); give a move of at most 1 s, or a longer horizon"),
    ("--config: a --horizon below the file's move", "cell.toml: a short horizon", "tune --config cell.toml --horizon 0.5", r"dajax tune: error: the horizon, --horizon 0.5 s, is shorter than the leader's move, --motion-time 2 s \(its default\)"),
    ("--config: dt not dividing the horizon", "cell.toml: dt not dividing", "simulate --config cell.toml", r"dajax simulate: error: --horizon.s default and cell.toml line 2: Scenario.horizon=3.0 s is not a whole number of steps dt=0.007 s \(428.571 steps\)"),
    ("certify: a gains file without its scheme, two schemes", "gains.json: no scheme", "certify gains.json", r"dajax certify: error: --schemes's default: run.schemes lists 2 schemes \(force_position, position_position\); dajax certify runs one: choose it with --schemes"),
    ("--config: two schemes for simulate", "cell.toml: two schemes", "simulate --config cell.toml", r"dajax simulate: error: cell.toml line 2: run.schemes lists 2 schemes \(force_position, position_position\); dajax simulate runs one: choose it with --scheme"),
    ("--config: zeta range upside down", "cell.toml: zeta range upside down", "sweep --config cell.toml", r"dajax sweep: error: sweep.zeta_min = 2 \(cell.toml line 2\) is above sweep.zeta_max = 1 \(cell.toml line 3\)"),
    ("--config: an unreachable end pose", "cell.toml: an unreachable end", "simulate --config cell.toml", r"dajax simulate: error: cell.toml line 2: the leader's end pose \(model\) \[3.533, 0.0, 0.0\] is out of reach \(\|cos q2\| = 3.59954 > 1\); object centre start \[1.346, 0.0, 0.0\], end \[3.6, 0.0, 0.0\]"),
    ("--config: robust CVaR tuning with lm", "cell.toml: robust with lm", "tune --config cell.toml", r"dajax tune: error: cell.toml line 2: optimizer lm needs a sum of squares, and the cvar risk over plants \(cell.toml line 5\) is not one; use risk = \"mean\", or the lbfgs or adam optimizer"),
    ("--config: an array of tables", "cell.toml: an array of tables", "tune --config cell.toml", r"dajax tune: error: cell.toml line 1: \[\[run\]\] is an array of tables; a cell file has one of each table: write \[run\]"),
    ("--config ''", "none", "simulate --config=", r"dajax simulate: error: cell file '.': a folder, not a file"),
    ("config --check: not text", "cell.toml: not text", "config --check cell.toml", r"dajax config: error: cell file 'cell.toml': cannot read it \('utf-8' codec can't decode"),
    ("--config: a horizon of 1e9 s", "cell.toml: a horizon of 1e9 s", "tune --config cell.toml", r"dajax tune: error: a rollout of Scenario.horizon=1e\+09 s at dt=0.001 s \(1e\+12 steps\) needs about 4.1e\+05 GiB for its trajectory"),
    ("sweep of a grid too big for memory", "none", "sweep --n-omega 100000 --n-zeta 100000", r"dajax sweep: error: a sweep of 1e\+10 gain sets \(--n-omega 100000 by --n-zeta 100000\) needs at least 969 GiB, more than this machine's .* GiB; use a coarser grid"),
    ("--config: 1e8 robust plants", "cell.toml: 1e8 plants", "tune --config cell.toml", r"dajax tune: error: robust tuning over 100000000 plants \(cell.toml line 2\) for 3000 steps needs at least 2.68e\+04 GiB, more than this machine's .* GiB; use fewer plants or a shorter horizon"),
    ("--config: an unreachable end, tune", "cell.toml: an unreachable end", "tune --config cell.toml --out run", r"dajax tune: error: cell.toml line 2: the leader's end pose \(model\) \[3.533, 0.0, 0.0\] is out of reach"),
    ("--config: a horizon of 1e400", "cell.toml: a horizon of 1e400", "config --check cell.toml", r"dajax config: error: cell.toml line 2: scenario.horizon is too large, got an integer of 401 digits"),
    ("--config: a seed of 2**63", "cell.toml: a seed of 2**63", "simulate --config cell.toml", r"dajax simulate: error: cell.toml line 2: run.seed must be an integer from 0 to 2147483647, got 9223372036854775808"),
    ("config --check: a zeta range upside down", "cell.toml: zeta range upside down", "config --check cell.toml", r"dajax config: error: sweep.zeta_min = 2 \(cell.toml line 2\) is above sweep.zeta_max = 1 \(cell.toml line 3\)"),
    ("config --check with --scheme", "cell.toml: a short horizon", "config --check cell.toml --scheme position_position", r"dajax config: error: --scheme goes with --paper; --check checks the file's own schemes"),
    ("--config: quoted table and key", "cell.toml: quoted table and key", "config --check cell.toml", r"dajax config: error: cell.toml line 3: scenario.dt is in s; 'm' is not a unit of that kind"),
    ("--config: one unit for mixed entries", "cell.toml: one unit for sigma_w", "config --check cell.toml", r"dajax config: error: cell.toml line 2: scenario.sigma_w has entries in N, N, N m: give a plain number for every joint, or a list of 3, got '0.1 N'"),
    ("--config with --resume", "none", "tune --resume run --config cell.toml", r"dajax tune: error: --resume run takes the run's settings from its config.json; drop --config"),
    ("config without --paper or --check", "none", "config", r"dajax config: error: one of the arguments --paper --check is required"),
    ("sweep --resume: no run", "none", "sweep --resume run", r"dajax sweep: error: --resume run: not a sweep run folder \(no config.json\)"),
    ("sweep --resume: a tune run", "sweep run: a tune", "sweep --resume run", r"dajax sweep: error: --resume run: not a sweep run \(its config.json's command is 'tune'\)"),
    ("sweep --resume: an old sweep", "sweep run: no chunk_size", "sweep --resume run", r"dajax sweep: error: --resume run: config.json has no 'chunk_size'"),
    ("sweep --resume: empty omega", "sweep run: omega []", "sweep --resume run", r"dajax sweep: error: --resume run: config.json's omega must be a non-empty list of numbers > 0, got \[\]"),
    ("sweep --resume: checkpoint of a tune", "sweep run: checkpoint of a tune", "sweep --resume run --quiet", r"dajax sweep: error: corrupt checkpoint run/checkpoint.npz: holds a 'TuneCheckpoint', not a SweepCheckpoint; delete it to restart the sweep"),
    ("sweep --resume: checkpoint of another sweep", "sweep run: checkpoint of another sweep", "sweep --resume run --quiet", r"dajax sweep: error: run/checkpoint.npz: resume: the checkpoint belongs to another sweep .*; delete it to restart the sweep"),
]
# fmt: on

# fmt: off
CLI_ELSEWHERE = [
    ("simulate --scheme hybrid", "none", "simulate --scheme hybrid", "test_cli.py::test_bad_arguments_exit_nonzero_without_traceback"),
    ("simulate --case soft", "none", "simulate --case soft", "test_cli.py::test_bad_arguments_exit_nonzero_without_traceback"),
    ("simulate --dt < 0", "none", "simulate --dt -1", "test_cli.py::test_bad_arguments_exit_nonzero_without_traceback"),
    ("sweep --n-omega 0", "none", "sweep --n-omega 0", "test_cli.py::test_bad_arguments_exit_nonzero_without_traceback"),
    ("sweep --omega-min < 0", "none", "sweep --omega-min -5", "test_cli.py::test_bad_arguments_exit_nonzero_without_traceback"),
    ("tune --steps < 0", "none", "tune --steps -3", "test_cli.py::test_bad_arguments_exit_nonzero_without_traceback"),
    ("tune --resume: no run", "none", "tune --resume run", "test_cli.py::test_resume_of_a_missing_or_corrupt_run_is_a_clear_error"),
    ("--gains: no K_df", "gains.json: no K_df", "simulate --gains gains.json", "test_cli.py::test_bad_gains_file_is_a_clear_error"),
]
# fmt: on


def _params(cases):
    return [pytest.param(*c[1:], id=c[0], marks=XFAIL if isinstance(c, gap) else ()) for c in cases]


def _api_error(expression):
    """What ``expression`` raises (None if nothing), evaluated in ``NS`` with a temporary
    working folder that holds ``FILES``."""
    here = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp:
        for name, content in FILES.items():
            (Path(tmp) / name).write_bytes(content)
        os.chdir(tmp)
        try:
            eval(expression, dict(NS))
        except Exception as err:  # the error is what is recorded
            return err
        finally:
            os.chdir(here)
    return None


@pytest.mark.parametrize("expression, kind, pattern", _params(API))
def test_api(expression, kind, pattern):
    err = _api_error(expression)
    assert err is not None, f"{expression} raised nothing"
    assert isinstance(err, kind), f"{type(err).__name__}: {err}"
    assert re.search(pattern, str(err)), str(err)


def _cli_error(folder, setup: str, argv: str) -> tuple[int, str]:
    """Run ``dajax argv`` (working folder ``folder``) after writing the setup's files there;
    returns (exit status, stderr)."""
    for name, content in SETUPS[setup].items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            status = main(argv.split())
        except SystemExit as stop:  # argparse
            status = stop.code
    return status, err.getvalue()


@pytest.mark.parametrize("setup, argv, pattern", _params(CLI))
def test_cli(setup, argv, pattern, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    status, err = _cli_error(tmp_path, setup, argv)
    assert status == 2, err
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert re.fullmatch(pattern + r".*\n", err), err


DOC = Path(__file__).parents[1] / "docs" / "bad_input.md"
BEGIN, END = "<!-- table: python tests/test_bad_input.py -->", "<!-- end of table -->"


def test_every_case_is_in_the_table():
    table = DOC.read_text().split(BEGIN)[1].split(END)[0]
    cases = [c[0] for c in API + API_ELSEWHERE + CLI + CLI_ELSEWHERE]
    assert len(set(cases)) == len(cases)
    missing = [what for what in cases if f"| {_cell(what)} |" not in table]
    assert not missing


def _cell(text) -> str:
    """``text`` as one table cell: on one line, pipes escaped, and no memory address (a
    function's repr has one, which would change the table at each run)."""
    text = re.sub(r" at 0x[0-9a-f]+>", ">", " ".join(str(text).split()))
    return text.replace("|", "\\|")


def _table() -> list[str]:
    """The rows of docs/bad_input.md's table, from running every case (those of other test
    files too)."""
    lines = ["| # | bad input | call | error | test |", "|---|---|---|---|---|"]

    def row(what, call, shown, test):
        lines.append(f"| {len(lines) - 1} | {_cell(what)} | {call} | {_cell(shown)} | {test} |")

    api = [(c, "test_bad_input.py::test_api") for c in API]
    api += [((what, expr), test) for what, expr, test in API_ELSEWHERE]
    for case, test in api:
        err = _api_error(case[1])
        shown = f"{type(err).__name__}: {err}" if err is not None else "(no error)"
        if isinstance(case, gap):
            shown += f" **gap: should match `{case[3]}`**"
        row(case[0], f"`{_cell(case[1])}`", shown, f"tests/{test}")
    cli = [(c, "test_bad_input.py::test_cli") for c in CLI]
    cli += [((what, setup, argv), test) for what, setup, argv, test in CLI_ELSEWHERE]
    here = os.getcwd()
    for (what, setup, argv, *_), test in cli:
        with tempfile.TemporaryDirectory() as tmp:
            os.chdir(tmp)
            try:
                status, err = _cli_error(Path(tmp), setup, argv)
            finally:
                os.chdir(here)
        call = f"`dajax {argv}`" + ("" if setup == "none" else f" ({_cell(setup)})")
        row(what, call, f"exit {status}: {err.strip()}", f"tests/{test}")
    return lines


if __name__ == "__main__":  # rewrite the table in docs/bad_input.md
    before, rest = DOC.read_text().split(BEGIN)
    after = rest.split(END)[1]
    DOC.write_text(before + BEGIN + "\n" + "\n".join(_table()) + "\n" + END + after)
