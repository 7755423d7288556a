"""The tests run in float64: JAX x64 is enabled before any test module builds arrays.

The workers share a persistent compilation cache, in the user's cache folder
(``$XDG_CACHE_HOME/dajax/jax-tests``, by default ``~/.cache/dajax/jax-tests``; past 2 GiB a
session drops the least recently used entries first; ``DAJAX_TEST_JAX_CACHE`` moves it,
``none`` turns it off). So a rollout one worker compiled is loaded by the other and by the subprocesses
tests start, and a later run of the suite, in this checkout or a fresh clone, compiles
little. It changes no result: JAX keys an entry by the program (without its source
locations), the JAX and XLA versions, the XLA flags and the devices, and a cached executable
is the one XLA would compile.

The suite compiles with XLA's CPU fusion emitters off (``--xla_cpu_use_fusion_emitters=false``
added to ``XLA_FLAGS``, here and so in every subprocess and notebook kernel a test starts):
with an empty cache about 60 % of the suite's time is XLA compiling, and this codegen
compiles a tuner's gradient program in about 35 % less time (with a warm cache XLA compiles
next to nothing; JAX's tracing, which is not cached, is most of the time). It computes the same programs; results differ from the
default codegen's by rounding only (measured: 6e-13 relative on a gradient of the 3 s cost),
far inside every tolerance here. A test marked ``default_codegen`` (one whose claim is
bit-for-bit equality of two different programs, which depends on how XLA fuses them) runs
in a subprocess under XLA's default codegen. ``DAJAX_TEST_DEFAULT_CODEGEN=1`` runs the whole
suite under the default codegen. It also states XLA's default loop threshold in
``XLA_FLAGS``, so that the dajax command in a test's subprocess leaves
``dajax.ONE_FUNCTION_LOOPS`` off (see ``DEFAULT_LOOPS``).
"""

import os
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import jax
import pytest

from dajax.core.compile_cache import prune

jax.config.update("jax_enable_x64", True)
FAST_COMPILE = "--xla_cpu_use_fusion_emitters=false"
DEFAULT_CODEGEN = os.environ.get("DAJAX_TEST_DEFAULT_CODEGEN") == "1"
if not DEFAULT_CODEGEN and "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
    # (read when JAX first starts its CPU backend, after this module is imported)
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {FAST_COMPILE}".strip()
#: XLA's default loop threshold, stated, so that the dajax command in the subprocesses that
#: tests start does not add dajax.ONE_FUNCTION_LOOPS (a user's --xla_backend_extra_options
#: wins): its loops compile more slowly, and the suite is mostly compiling (a fresh clone took
#: 515.2 s with it). tests/test_xla_flags.py checks that flag in processes of its own.
DEFAULT_LOOPS = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1024"
if "xla_backend_extra_options" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {DEFAULT_LOOPS}".strip()
_USER_CACHE = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
_CACHE = os.environ.get("DAJAX_TEST_JAX_CACHE", str(_USER_CACHE / "dajax" / "jax-tests"))
CACHE_LIMIT = 2 * 2**30  #: bytes; beyond, a session drops the least recently used half


if _CACHE != "none":
    if "PYTEST_XDIST_WORKER" not in os.environ and Path(_CACHE).is_dir():
        prune(_CACHE, CACHE_LIMIT)  # (once per session, before the workers start)
    jax.config.update("jax_compilation_cache_dir", _CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    # (and the subprocesses some tests start, which read these at import)
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", _CACHE)
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
# The dajax commands that tests run use the suite's cache, or none when it is off.
os.environ.setdefault("DAJAX_COMPILATION_CACHE", "off" if _CACHE == "none" else _CACHE)


@pytest.fixture(scope="session")
def random_system():
    """A non-Table-1 dual arm with random positive parameters (fixed seed)."""
    import numpy as np

    import dajax

    rng = np.random.default_rng(7)

    def arm(base):
        return dajax.Arm(
            lengths=rng.uniform([0.9, 0.8, 0.3], [1.3, 1.2, 0.6]),
            masses=rng.uniform(0.5, 3.0, 3),
            inertias=rng.uniform(0.02, 0.4, 3),
            base=base,
        )

    return dajax.DualArm(
        leader=arm((0.1, -0.05)),
        follower=arm((2.9, 0.08)),
        payload=dajax.Payload(length=0.2, mass=0.8, inertia=0.05),
        K_pp=(800.0, 1200.0, 80.0),
        gravity=9.0,
    )


class Completed(NamedTuple):
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def run_cli(capsys):
    """``run_cli(*args)``: ``dajax args`` run in-process (``main(argv)``), its exit status and
    its captured stdout and stderr."""
    from dajax.cli import main

    def run(*args):
        try:
            code = main([str(a) for a in args])
        except SystemExit as stop:  # argparse's own errors
            code = stop.code
        out = capsys.readouterr()
        return Completed(code, out.out, out.err)

    return run


#: Tests that run longest (the notebooks): started first. (Starting tests/test_jobs.py's
#: jobs first too made a fresh clone's suite slower, 495.9 s against 441.1 s: its fixture
#: then ran on both workers at once, beside the notebooks.)
FIRST = ("test_notebook_runs",)


def pytest_collection_modifyitems(items):
    """Start the slowest tests (:data:`FIRST`: up to two minutes each) first, so
    that with pytest-xdist they do not leave one worker busy at the end while the others idle.
    (They also compile first, and the tests that share their problems load those from the
    compilation cache.)"""
    items.sort(key=lambda item: not any(slow in item.nodeid for slow in FIRST))


#: The tests that ``-m`` or ``-k`` deselected this session (tests/test_api.py checks that
#: every module keeps a test out of the ``slow`` marker, deselected or not).
DESELECTED = pytest.StashKey[list]()


def pytest_deselected(items):
    for item in items:
        item.session.stash.setdefault(DESELECTED, []).append(item)


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "default_codegen: run in a subprocess under XLA's default CPU codegen (a claim of "
        "bit-for-bit equality between two programs)",
    )


def pytest_pyfunc_call(pyfuncitem):
    """A ``default_codegen`` test, in a fast-compile process, runs in a subprocess of its own
    under XLA's default codegen; it passes when that run passes."""
    if DEFAULT_CODEGEN or pyfuncitem.get_closest_marker("default_codegen") is None:
        return None
    flags = os.environ.get("XLA_FLAGS", "").replace(FAST_COMPILE, "").strip()
    env = {**os.environ, "XLA_FLAGS": flags, "DAJAX_TEST_DEFAULT_CODEGEN": "1"}
    root = Path(__file__).resolve().parents[1]
    command = [sys.executable, "-m", "pytest", "-q", "-n", "0", "-p", "no:cacheprovider"]
    proc = subprocess.run(
        [*command, pyfuncitem.nodeid], cwd=root, env=env, capture_output=True, text=True,
        timeout=600,
    )  # fmt: skip
    if proc.returncode != 0:
        pytest.fail(f"under XLA's default codegen:\n{proc.stdout[-4000:]}{proc.stderr[-2000:]}")
    return True


def pytest_unconfigure(config):
    """At the session's end pytest runs five full garbage collections, to report unraisable
    exceptions that came late. Over a worker's heap of traced programs they took over 9 s,
    past the 5 s that execnet gives a worker to stop (it then sends the worker SIGINT, which
    pytest reported as a KeyboardInterrupt in JAX's garbage-collector callback). One
    collection runs here, while pytest's hook still catches what it raises; the objects left
    are then frozen out of the next ones (``gc.freeze``), which still collect anything newer."""
    import gc

    gc.collect()
    gc.freeze()
