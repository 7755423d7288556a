"""The tests run in float64: JAX x64 is enabled before any test module builds arrays.

The workers share a persistent compilation cache (``.jax_cache/`` at the top of the checkout,
ignored by git; ``DAJAX_TEST_JAX_CACHE`` moves it, ``none`` turns it off), so a rollout one
worker compiled is loaded by the other and by the subprocesses tests start, and a second run
of the suite compiles little. It changes no result: a cached executable is the one XLA would
compile.
"""

import os
from pathlib import Path
from typing import NamedTuple

import jax
import pytest

jax.config.update("jax_enable_x64", True)
_CACHE = os.environ.get(
    "DAJAX_TEST_JAX_CACHE", str(Path(__file__).resolve().parents[1] / ".jax_cache")
)
if _CACHE != "none":
    jax.config.update("jax_compilation_cache_dir", _CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    # (and the subprocesses some tests start, which read these at import)
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", _CACHE)
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")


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


def pytest_collection_modifyitems(items):
    """Start the slowest tests (the notebooks, up to two minutes each in quick mode) first, so
    that with pytest-xdist they do not leave one worker busy at the end while the others idle.
    (They also compile first, and the tests that share their problems load those from the
    compilation cache.)"""
    items.sort(key=lambda item: "test_notebook_runs" not in item.nodeid)
