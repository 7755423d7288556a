"""float32: the package works with x64 off (JAX's default), checked in a fresh interpreter.

The float32 rollouts are compared with float64 ones of this (x64) process, which
tests/test_parity.py holds to the NumPy reference within 1e-8 (relative to each field's size),
far inside the float32 bound."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import dajax

# float32 has eps = 6e-8. Over 3000 RK4 steps rounding accumulates (~eps * n_steps = 2e-4),
# and the stiff force loop (K_pp = 1000 N/m, omega_f = 50 rad/s) amplifies it by up to
# ~10 in the joint rates: a bound of 2e-3 relative to each field's size (floor 1).
FLOAT32_REL = 2e-3

SCRIPT = textwrap.dedent(
    """
    import json, sys, numpy as np, jax, jax.numpy as jnp, dajax
    assert not jax.config.jax_enable_x64
    out, arrays = {}, {}
    for scheme in dajax.SCHEMES:
        system, scenario = dajax.paper_system(scheme), dajax.paper_scenario()
        tr = dajax.rollout(system, dajax.paper_gains("critical", scheme), scenario, scheme)
        out[scheme] = {"dtype": str(tr.q_a.dtype)}
        if scheme == "force_position":  # the objective's running cost against the stacked one
            running = dajax.objective(system, scenario, scheme)(dajax.paper_gains("critical"))[0]
            stacked = dajax.cost(tr, w_d=scenario.w_d)
            out["running_cost"] = [str(running.dtype), float(running), float(stacked)]
        arrays.update({f"{scheme}/{f}": np.asarray(v) for f, v in zip(tr._fields, tr)})
    np.savez(sys.argv[1], **arrays)
    slow = dajax.Gains.from_damping((10.0, 1.0), (20.0, 1.0), scheme="force_position")
    def loss(g):
        tr = dajax.rollout(dajax.paper_system(), g, dajax.paper_scenario(), "force_position")
        return jnp.mean(tr.wrench ** 2), tr.diverged
    (value, diverged), grad = jax.jit(jax.value_and_grad(loss, has_aux=True))(slow)
    finite = bool(np.isfinite(value)) and all(
        bool(np.all(np.isfinite(g))) for g in jax.tree_util.tree_leaves(grad))
    out["divergence"] = {"diverged": bool(diverged), "finite": finite}
    print(json.dumps(out))
    """
)


@pytest.mark.slow
def test_float32_rollouts_match_float64_within_stated_bound(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    saved = tmp_path / "float32.npz"
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(saved)],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["divergence"] == {"diverged": True, "finite": True}
    dtype, running, stacked = out["running_cost"]
    assert dtype == "float32" and abs(running - stacked) <= 1e-5 * abs(stacked)
    float32 = np.load(saved)
    for scheme in dajax.SCHEMES:
        assert out[scheme]["dtype"] == "float32"
        system, scenario = dajax.paper_system(scheme), dajax.paper_scenario()
        tr = dajax.rollout(system, dajax.paper_gains("critical", scheme), scenario, scheme)
        assert tr.q_a.dtype == np.float64
        errors = {}
        for f, b in zip(tr._fields, tr):
            a, b = float32[f"{scheme}/{f}"].astype(float), np.asarray(b, float)
            errors[f] = float(np.max(np.abs(a - b))) / max(1.0, float(np.max(np.abs(b))))
        assert max(errors.values()) <= FLOAT32_REL, (scheme, errors)


SHORT_SCRIPT = textwrap.dedent(
    """
    import json, numpy as np, jax, dajax
    assert not jax.config.jax_enable_x64
    scenario = dajax.paper_scenario(horizon=0.05, motion_time=0.05)
    tr = dajax.rollout(dajax.paper_system(), dajax.paper_gains("critical"), scenario, "force_position")
    print(json.dumps({f: np.asarray(v).tolist() for f, v in zip(tr._fields, tr)} | {"dtype": str(tr.q_a.dtype)}))
    """
)


def test_a_short_float32_rollout_matches_float64_within_stated_bound():
    """The fast tier's float32 check (``pytest -m "not slow"``): a 50-step rollout in a fresh
    interpreter with x64 off is float32, and every field is within FLOAT32_REL of this
    process's float64 one."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    proc = subprocess.run(
        [sys.executable, "-c", SHORT_SCRIPT], capture_output=True, text=True, env=env, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out.pop("dtype") == "float32"
    scenario = dajax.paper_scenario(horizon=0.05, motion_time=0.05)
    tr = dajax.rollout(
        dajax.paper_system(), dajax.paper_gains("critical"), scenario, "force_position"
    )
    assert tr.q_a.dtype == np.float64 and not out["diverged"]
    for f, b in zip(tr._fields, tr):
        a, b = np.asarray(out[f], float), np.asarray(b, float)
        assert float(np.max(np.abs(a - b))) <= FLOAT32_REL * max(1.0, float(np.max(np.abs(b)))), f
