"""float32: the package works with x64 off (JAX's default), checked in a fresh interpreter."""

import json
import os
import subprocess
import sys
import textwrap

import dajax

# float32 has eps = 6e-8. Over 3000 RK4 steps rounding accumulates (~eps * n_steps = 2e-4),
# and the stiff force loop (K_pp = 1000 N/m, omega_f = 50 rad/s) amplifies it by up to
# ~10 in the joint rates: a bound of 2e-3 relative to each field's size (floor 1).
FLOAT32_REL = 2e-3

SCRIPT = textwrap.dedent(
    """
    import json, numpy as np, jax, jax.numpy as jnp, dajax
    from dajax import reference
    assert not jax.config.jax_enable_x64
    out = {}
    for scheme in dajax.SCHEMES:
        system, scenario = dajax.paper_system(scheme), dajax.paper_scenario()
        gains = dajax.paper_gains("critical", scheme)
        tr = dajax.rollout(system, gains, scenario, scheme)
        ref = reference.rollout(system, gains, scenario, scheme)
        errs = {}
        for f in dajax.Trajectory._fields:
            a, b = np.asarray(getattr(tr, f), float), np.asarray(getattr(ref, f), float)
            errs[f] = float(np.max(np.abs(a - b))) / max(1.0, float(np.max(np.abs(b))))
        out[scheme] = {"dtype": str(tr.q_a.dtype), "errors": errs}
    slow = dajax.Gains.from_damping((10.0, 1.0), (20.0, 1.0))
    def loss(g):
        tr = dajax.rollout(dajax.paper_system(), g, dajax.paper_scenario(), "force_position")
        return jnp.mean(tr.wrench ** 2), tr.diverged
    (value, diverged), grad = jax.value_and_grad(loss, has_aux=True)(slow)
    finite = bool(np.isfinite(value)) and all(
        bool(np.all(np.isfinite(g))) for g in jax.tree_util.tree_leaves(grad))
    out["divergence"] = {"diverged": bool(diverged), "finite": finite}
    print(json.dumps(out))
    """
)


def test_float32_rollouts_match_reference_within_stated_bound():
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=900
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["divergence"] == {"diverged": True, "finite": True}
    for scheme in dajax.SCHEMES:
        assert out[scheme]["dtype"] == "float32"
        worst = max(out[scheme]["errors"].values())
        assert worst <= FLOAT32_REL, (scheme, out[scheme]["errors"])
