"""SIGINT / SIGTERM during ``dajax tune`` and ``dajax sweep``, in real subprocesses.

Each test signals a run once it has written its first checkpoint, checks that it exits
cleanly (status, one line saying how to resume, nothing half-written), then resumes it while
an uninterrupted twin runs alongside, and compares every result file with the twin's, byte
for byte. The twin needs no signal, so it runs in this process (``main(argv)``, as
tests/test_cli.py runs the command), one interpreter start and one JAX import fewer. The
processes share a persistent compilation cache (the suite's, else one in the test's
temporary folder), so the later ones compile less; it changes no result.
"""

import json
import os
import shlex
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from dajax import SweepCheckpoint, TuneCheckpoint, load_checkpoint

# Enough steps (chunks) after the first checkpoint that the signal lands well before the end.
TUNE = "tune --horizon 0.1 --motion-time 0.1 --steps 300 --preset critical --schemes force_position --optimizer adam"
SWEEP = "sweep --horizon 0.2 --motion-time 0.2 --n-omega 20 --n-zeta 20 --chunk-size 2"


def _start(args: str, *extra, cache):
    # (the suite's cache when conftest set one: test_cli.py compiles this tune problem too)
    env = dict(
        os.environ,
        JAX_COMPILATION_CACHE_DIR=os.environ.get("JAX_COMPILATION_CACHE_DIR", str(cache)),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0",
    )
    return subprocess.Popen(
        [sys.executable, "-m", "dajax.cli", *args.split(), *map(str, extra)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _finish(proc, timeout=600):
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err
    return out


def _stop_after_first_checkpoint(proc, checkpoint, signum, timeout=300):
    deadline = time.monotonic() + timeout
    while not checkpoint.exists():
        if proc.poll() is not None:
            pytest.fail(f"exited before its first checkpoint: {proc.communicate()}")
        assert time.monotonic() < deadline, "no checkpoint"
        time.sleep(0.005)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=timeout)
    return proc.returncode, err


def _assert_nothing_half_written(folder):
    names = sorted(p.name for p in folder.iterdir())
    assert not [n for n in names if n.endswith(".tmp")], names
    for path in folder.glob("*.json"):
        json.loads(path.read_text())
    for path in folder.glob("checkpoint*.npz"):
        load_checkpoint(path, SweepCheckpoint if path.name == "checkpoint.npz" else TuneCheckpoint)


def _assert_same_files(a, b, pattern):
    names = sorted(p.name for p in a.glob(pattern))
    assert names == sorted(p.name for p in b.glob(pattern)) and names
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def _resume_hint(command, folder, signame):
    return (
        f"dajax {command}: stopped by {signame}; {folder} keeps every finished step; "
        f"continue with: dajax {command} --resume {shlex.quote(str(folder))}\n"
    )


def _twin(run_cli, args: str, *extra) -> str:
    """The stdout of ``dajax args extra`` run uninterrupted, in this process."""
    done = run_cli(*args.split(), *extra)
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.mark.slow
def test_tune_stopped_by_sigint_resumes_to_the_uninterrupted_result(tmp_path, run_cli):
    stopped, whole, cache = tmp_path / "stopped", tmp_path / "whole", tmp_path / "cache"
    proc = _start(TUNE, "--quiet", "--out", stopped, cache=cache)
    checkpoint = stopped / "checkpoint_force_position-critical.npz"
    status, err = _stop_after_first_checkpoint(proc, checkpoint, signal.SIGINT)
    assert status == 130 and err == _resume_hint("tune", stopped, "SIGINT")
    _assert_nothing_half_written(stopped)
    assert not list(stopped.glob("result_*.json")) and not list(stopped.glob("gains_*.json"))
    assert 1 <= load_checkpoint(checkpoint, TuneCheckpoint).step < 300

    resumed = _start("tune --quiet --resume", stopped, cache=cache)
    twin = _twin(run_cli, TUNE, "--quiet", "--out", whole)
    assert _finish(resumed) == twin.replace(str(whole), str(stopped))
    for pattern in ("gains_*.json", "history_*.csv", "result_*.json", "summary.json"):
        _assert_same_files(stopped, whole, pattern)


@pytest.mark.slow
def test_sweep_stopped_by_sigterm_resumes_to_the_uninterrupted_result(tmp_path, run_cli):
    stopped, whole, cache = tmp_path / "stopped", tmp_path / "whole", tmp_path / "cache"
    proc = _start(SWEEP, "--quiet", "--out", stopped, cache=cache)
    checkpoint = stopped / "checkpoint.npz"
    status, err = _stop_after_first_checkpoint(proc, checkpoint, signal.SIGTERM)
    assert status == 143 and err == _resume_hint("sweep", stopped, "SIGTERM")
    _assert_nothing_half_written(stopped)
    assert not (stopped / "sweep.json").exists()
    done = load_checkpoint(checkpoint, SweepCheckpoint).done
    assert 2 <= done < 400 and done % 2 == 0

    resumed = _start("sweep --quiet --resume", stopped, cache=cache)
    twin = _twin(run_cli, SWEEP, "--quiet", "--out", whole)
    assert _finish(resumed) == twin.replace(str(whole), str(stopped))
    _assert_same_files(stopped, whole, "sweep.json")
    assert load_checkpoint(checkpoint, SweepCheckpoint).done == 400


@pytest.mark.slow
def test_a_command_stopped_while_it_compiles_exits_cleanly(tmp_path):
    """SIGINT early in a 600 s simulate (tracing or XLA's first compile, with a cold cache):
    status 130 and the one line, never the SIGSEGV (139) that the interpreter's teardown gave
    in 3 of 6 such runs before the command exited without it; no half-written file."""
    out = tmp_path / "run"
    args = f"simulate --case critical --horizon 600 --motion-time 2 --no-animation --out {out}"
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(tmp_path / "cold"))
    proc = subprocess.Popen(
        [sys.executable, "-m", "dajax.cli", *args.split()],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        deadline = time.monotonic() + 120
        while not out.exists():  # (made before any computing)
            assert proc.poll() is None, "exited before its run folder"
            assert time.monotonic() < deadline, "no run folder"
            time.sleep(0.01)
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130 and err == "dajax simulate: stopped by SIGINT\n", err
    assert not list(out.glob("*.tmp")) and not (out / "metrics.json").exists()


WATCHED = textwrap.dedent(
    """
    import signal
    import numpy as np
    from dajax.cli import _signals
    signal.signal(signal.SIGTERM, _signals.on_signal)
    watchdog = _signals.Watchdog(lambda s: f"stopped by {signal.Signals(s).name}")
    a = np.random.default_rng(0).normal(size=(3000, 3000))
    print("ready", flush=True)
    np.linalg.eigvals(a)  # (about 10 s of LAPACK, which runs no Python signal handler)
    print("finished", flush=True)
    """
)


def test_the_watchdog_stops_a_process_stuck_in_one_native_call(tmp_path):
    from dajax.cli import SIGNAL_GRACE

    proc = subprocess.Popen(
        [sys.executable, "-c", WATCHED], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline() == "ready\n"
        time.sleep(0.2)  # (inside the long call)
        sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    waited = time.monotonic() - sent
    assert proc.returncode == 143 and err == "stopped by SIGTERM\n" and out == "", (out, err)
    assert SIGNAL_GRACE - 0.1 <= waited < SIGNAL_GRACE + 1.5, waited
