"""dajax.core.xla_flags: what an application adds to XLA_FLAGS, and that ONE_FUNCTION_LOOPS
compiles a rollout's loops into one function, with the same results to rounding."""

import subprocess
import sys

import jax
import numpy as np
import pytest

import dajax
from dajax.core.xla_flags import ONE_FUNCTION_LOOPS, add_xla_flags, host_devices

# (in a fresh process, before JAX starts: XLA reads XLA_FLAGS once)
_CHILD = """
import os, sys
import numpy as np
from dajax.core.xla_flags import ONE_FUNCTION_LOOPS, add_xla_flags
os.environ.pop("XLA_FLAGS", None)
if sys.argv[1] == "one":
    assert add_xla_flags(ONE_FUNCTION_LOOPS) == [ONE_FUNCTION_LOOPS]
import jax
jax.config.update("jax_enable_x64", True)
import dajax
scheme = "force_position"
system, scenario = dajax.paper_system(scheme), dajax.paper_scenario(horizon=0.2, motion_time=0.2)
gains = dajax.paper_gains("underdamped", scheme)
compiled = jax.jit(lambda g: dajax.rollout(system, g, scenario, scheme)).lower(gains).compile()
tr, text = compiled(gains), compiled.as_text()  # (one program, compiled once)
assert add_xla_flags(ONE_FUNCTION_LOOPS) == []  # (too late now: the backend has started)
np.savez(sys.argv[2], one_function_loops=text.count('xla_cpu_small_call="true"'),
         **{f: np.asarray(getattr(tr, f)) for f in ("q_a", "q_b", "wrench", "tau_a", "tau_b")})
"""


def test_flags_are_added_once_and_a_users_own_setting_wins():
    env = {}
    jax.devices()  # (this process's backend has started: nothing may be added any more)
    assert add_xla_flags(host_devices(2), ONE_FUNCTION_LOOPS, environ=env) == []
    assert env == {}
    code = (
        "from dajax.core.xla_flags import add_xla_flags, host_devices, ONE_FUNCTION_LOOPS as L\n"
        "env = {'XLA_FLAGS': '--xla_force_host_platform_device_count=4'}\n"
        "assert add_xla_flags(host_devices(2), L, environ=env) == [L], env\n"
        "assert env['XLA_FLAGS'] == '--xla_force_host_platform_device_count=4 ' + L, env\n"
        "assert add_xla_flags(L, environ=env) == [], env\n"
        "mine = {'XLA_FLAGS': '--xla_backend_extra_options=a=1'}\n"
        "assert add_xla_flags(L, environ=mine) == [] and mine['XLA_FLAGS'].endswith('a=1')\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


@pytest.mark.slow
def test_one_function_loops_compile_a_rollout_into_one_function_with_the_same_results(tmp_path):
    runs = {}
    for mode in ("plain", "one"):
        out = tmp_path / f"{mode}.npz"
        subprocess.run([sys.executable, "-c", _CHILD, mode, str(out)], check=True, timeout=300)
        runs[mode] = dict(np.load(out))
    assert runs["plain"].pop("one_function_loops") == 0
    assert runs["one"].pop("one_function_loops") >= 1  # (the step loop, as one function)
    for name, plain in runs["plain"].items():
        scale = np.max(np.abs(plain))
        assert np.max(np.abs(runs["one"][name] - plain)) <= 1e-12 * scale, name
    assert dajax.ONE_FUNCTION_LOOPS == ONE_FUNCTION_LOOPS
