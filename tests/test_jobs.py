"""Multi-process jobs on one machine: 2 and 3 local CPU processes, one device each, joined by
``jax.distributed`` over 127.0.0.1, compute what one process computes; a job that loses a
process stops, and its sweep resumes without recomputing a finished chunk.

Every process is started in a session of its own and killed (with its group) when the test
ends, whatever happened; each wait is bounded. The coordinator binds 127.0.0.1
(``JAX_COORDINATOR_BIND_ADDRESS``); Gloo's connections use the host name's address, which
must be a loopback one here (else these tests are skipped, saying so)."""

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import job_problem
import numpy as np
import pytest

from dajax import in_job, is_lead, start_job
from dajax.core.jobs import JOB_ENVIRONMENT, job_settings, local_job_environment
from dajax.core.storage import read_arrays

#: How long a job may take before the test kills it [s]: a bound that catches a hang, not a
#: timing. The 2-process job with tuning took about 40 s cold on 2026-12-17; on 2026-12-20 it
#: took 86 s alone on a slower machine, and beside the rest of the suite it ran past 150 s.
JOB_TIMEOUT = 420


def _host_is_loopback() -> bool:
    try:
        return socket.gethostbyname(socket.gethostname()).startswith("127.")
    except OSError:
        return False


pytestmark = pytest.mark.skipif(
    not _host_is_loopback(),
    reason="this host's name does not resolve to a loopback address, which Gloo would use",
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(n: int, argv: list[str], **popen) -> list[subprocess.Popen]:
    """``argv`` as the n processes of a job on 127.0.0.1 (settings in the environment)."""
    port = _free_port()
    procs = []
    for i in range(n):
        env = {**os.environ, **local_job_environment(n, i, port)}
        procs.append(
            subprocess.Popen(
                [sys.executable, *argv],
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                start_new_session=True,
                **popen,
            )
        )
    return procs


def _stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=30)


def _finish(procs, timeout: float = JOB_TIMEOUT) -> list[str]:
    """The outputs of a job's processes, once each has exited 0 within ``timeout``."""
    deadline = time.monotonic() + timeout
    try:
        outputs = [p.communicate(timeout=max(deadline - time.monotonic(), 1))[0] for p in procs]
    except subprocess.TimeoutExpired:
        _stop(procs)
        said = "\n".join(f"process {i}:\n{p.stdout.read()[-2000:]}" for i, p in enumerate(procs))
        pytest.fail(f"the job did not end within {timeout} s\n{said}")
    finally:
        _stop(procs)
    for i, (p, out) in enumerate(zip(procs, outputs)):
        assert p.returncode == 0, f"process {i} exited {p.returncode}:\n{out[-3000:]}"
    return outputs


@pytest.fixture(scope="module")
def one_process():
    """The job's problem computed here, by one process."""
    return job_problem.compute()


@pytest.mark.slow
@pytest.mark.parametrize("n", [2, 3])
def test_a_job_computes_what_one_process_computes(n, one_process, tmp_path):
    """A sweep of 9 gain sets in chunks of 4 (6 with 3 processes; every chunk split over the processes), the
    costs of 5 plants (split unevenly), and with 2 processes also the CVaR over them and its
    gradient and 2 steps of robust tuning (Levenberg-Marquardt, whose residuals are split
    too; left out with 3 to keep the suite short): each process gets the same bits as every
    other, and the single process's numbers to 1e-12 relative. With 2 processes, how XLA
    ran it: no collective inside a loop of the CVaR's gradient (its per-plant gains' cotangent
    summed once, after the backward scan), and the LM step compiled to one program."""
    script = str(Path(job_problem.__file__))
    outputs = _finish(
        _start(n, [script, str(tmp_path), *(["--sweep-and-plants"] if n == 3 else [])])
    )
    if n == 2:
        for out in outputs:
            said = json.loads([line for line in out.splitlines() if line.startswith("{")][-1])
            # (the job did split the plants, and the time loops are there)
            assert said["collectives"] > 0 and said["loops"] > 0, said
            assert said["collectives_in_loops"] == 0 and said["lm_step_programs"] == 1, said
    outs = [dict(np.load(tmp_path / f"process_{i}.npz")) for i in range(n)]
    names = set(one_process) if n == 2 else {"sweep_cost", "sweep_diverged", "plant_cost"}
    assert set(outs[0]) == names
    for name in outs[0]:
        expected = one_process[name]
        for i, out in enumerate(outs):
            np.testing.assert_array_equal(out[name], outs[0][name], err_msg=f"{name}, {i}")
        got, expected = np.asarray(outs[0][name], float), np.asarray(expected, float)
        scale = np.max(np.abs(expected))
        assert np.max(np.abs(got - expected)) <= 1e-12 * scale, name


SWEEP = (
    "-m dajax.cli sweep --horizon 0.2 --motion-time 0.2 --n-omega 30 --n-zeta 10 "
    "--chunk-size 2 --quiet"
)


@pytest.mark.slow
def test_a_sweep_job_that_loses_a_process_stops_and_resumes_without_redoing_a_chunk(
    tmp_path, run_cli
):
    """``dajax sweep`` in a job of 2 (150 chunks of one gain set per process): when the
    first checkpoint appears, process 0 (the writer, and the job's coordinator) is frozen,
    the checkpoint read and the process killed; the other stops by itself. The job started
    again with --resume begins after the checkpoint's gain sets, and ends with the
    uninterrupted single-process sweep's result. Process 0 alone wrote the folder: its four
    files, nothing half-written, config.json written once."""
    folder = tmp_path / "job"
    procs = _start(2, [*SWEEP.split(), "--out", str(folder)])
    try:
        checkpoint = folder / "checkpoint.npz"
        deadline = time.monotonic() + JOB_TIMEOUT
        while not checkpoint.exists():
            assert time.monotonic() < deadline and procs[0].poll() is None, "no checkpoint"
            time.sleep(0.005)
        os.kill(procs[0].pid, signal.SIGSTOP)
        done = read_arrays(checkpoint)[1]["done"]
        config = (folder / "config.json").read_bytes()
        os.killpg(procs[0].pid, signal.SIGKILL)
        procs[1].wait(timeout=60)  # (it stops by itself: its peer is gone)
        assert procs[1].returncode != 0
    finally:
        _stop(procs)
    assert 0 < done < 300

    outputs = _finish(_start(2, [*SWEEP.split()[:3], "--resume", str(folder), "--quiet"]))
    assert f"resumed: {done} of 300 gain sets were already done" in outputs[0]
    assert "resumed" not in outputs[1] and "best:" not in outputs[1]
    assert sorted(p.name for p in folder.iterdir()) == [
        "checkpoint.npz",
        "config.json",
        "heatmap.png",
        "sweep.json",
    ]
    assert (folder / "config.json").read_bytes() == config

    alone = tmp_path / "alone"
    assert run_cli(*SWEEP.split()[2:], "--out", alone).returncode == 0
    got, expected = (
        np.asarray(json.loads((f / "sweep.json").read_text())["cost"]) for f in (folder, alone)
    )
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=0)


@pytest.mark.slow
def test_importing_dajax_starts_no_backend_so_a_job_can_be_joined_after_it():
    """jax.distributed.initialize must come before JAX's backend starts; importing dajax
    (its command line included) must not start it."""
    code = (
        "import jax._src.xla_bridge as xb, dajax, dajax.cli; "
        "assert not xb._backends, sorted(xb._backends)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize(
    "settings, variable, said",
    [
        (dict(num_processes="two"), None, "num_processes must be an integer, got 'two'"),
        (dict(num_processes=0), None, "num_processes must be at least 1, got 0"),
        (dict(process_id=-1), None, "process_id must be >= 0, got -1"),
        (dict(num_processes=2, process_id=2), None, "process_id 2 is not below num_processes 2"),
        (dict(num_processes=2), ("DAJAX_PROCESS_ID", "5"), "DAJAX_PROCESS_ID 5 is not below"),
        (dict(coordinator_address="localhost"), None, "must be HOST:PORT, got 'localhost'"),
        ({}, ("DAJAX_PROCESS_ID", "x"), "DAJAX_PROCESS_ID must be an integer, got 'x'"),
    ],
)
def test_bad_job_settings_are_named(settings, variable, said, monkeypatch):
    for name in JOB_ENVIRONMENT.values():
        monkeypatch.delenv(name, raising=False)
    if variable is not None:
        monkeypatch.setenv(*variable)
    with pytest.raises(ValueError, match=re.escape(said)):
        job_settings(**settings)


def test_no_job_settings_join_no_job(monkeypatch):
    for name in JOB_ENVIRONMENT.values():
        monkeypatch.delenv(name, raising=False)
    assert job_settings() == dict.fromkeys(JOB_ENVIRONMENT)
    assert start_job() is False and not in_job() and is_lead()
