"""A sweep's throughput in multi-process jobs of 1, 2 and 4 local CPU processes (issue 14).

Each job runs this script in every process (``--worker``), joined by ``dajax.start_job`` over
127.0.0.1, one CPU device per process (and, with ``--devices 2``, two each). Every process
measures, float64, the paper's force_position case on a 1 s move:

* startup: from the process's start to the job joined (Python, JAX and dajax imported);
* first call: the first sweep of one chunk (tracing, compiling, and one chunk's rollouts);
* the sweeps of B gain sets (one chunk: B = 16 ... 1024 in chunks of at most 256), timed after
  the compile, with every process holding every result at the end (the gather included);
* the gather alone: five arrays of a chunk's length split over the job's devices and gathered
  onto every process (one jitted ``everywhere(spread(...))``), without the rollouts;
* a robust gradient: ``value_and_grad`` of the CVaR over 8 sampled plants (split over the
  job's devices), timed after its compile, best of 3 calls.

Process 0 prints one row per job and batch; the machine's core count is the ceiling of any
speed-up. Usage: ``python benchmarks/jobs.py [--processes 1 2 4] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time

T0 = time.perf_counter()
BATCHES = (16, 64, 256, 1024)


def worker(batches, out: str) -> None:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    import dajax
    from dajax.core.jobs import everywhere, spread

    dajax.start_job()
    joined = time.perf_counter() - T0
    system, scheme = dajax.paper_system(), "force_position"
    scenario = dajax.paper_scenario(horizon=1.0, motion_time=1.0)

    def grid(n):
        omega = np.geomspace(20.0, 200.0, n)
        gains, _ = dajax.damping_grid([10.0], [1.0], omega, [0.8], scheme=scheme)
        return gains

    def timed(fn):
        t = time.perf_counter()
        fn()
        return time.perf_counter() - t

    chunk = min(256, max(batches))
    compile_s = timed(lambda: dajax.sweep(system, grid(chunk), scenario, scheme, chunk_size=chunk))
    rows = []
    for b in batches:
        g = grid(b)
        size = min(chunk, b)
        s = min(
            timed(lambda: dajax.sweep(system, g, scenario, scheme, chunk_size=size))
            for _ in range(2)
        )
        rows.append({"sets": b, "seconds": s, "sets_per_s": b / s})
    results = {k: jnp.zeros((chunk,)) for k in ("cost", "tracking", "force", "effort", "rate")}
    # (split as the sweep's results are, then gathered onto every process)
    gather = jax.jit(lambda r: everywhere(spread(r)))
    jax.block_until_ready(gather(results))
    gather_s = min(timed(lambda: jax.block_until_ready(gather(results))) for _ in range(5))
    plants = dajax.sample_systems(system, jax.random.key(0), 8, 0.2)
    cvar = dajax.robust_objective(plants, scenario, scheme, model=system, risk="cvar")
    grad = jax.jit(jax.value_and_grad(lambda g: cvar(g)[0]))
    start = dajax.paper_gains("critical", scheme)
    jax.block_until_ready(grad(start))
    grad_s = min(timed(lambda: jax.block_until_ready(grad(start))) for _ in range(3))
    record = {
        "process": jax.process_index(),
        "processes": jax.process_count(),
        "devices": jax.device_count(),
        "startup_s": joined,
        "compile_s": compile_s,
        "gather_s": gather_s,
        "robust_grad_s": grad_s,
        "rows": rows,
    }
    if dajax.is_lead():
        with open(out, "w") as f:
            json.dump(record, f)


def job(n: int, devices: int, batches, out: str) -> dict:
    from dajax.core.jobs import local_job_environment

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    flags = os.environ.get("XLA_FLAGS", "")
    procs = []
    for i in range(n):
        env = {
            **os.environ,
            # (one process joins no job: the sweep as a user runs it today)
            **(local_job_environment(n, i, port) if n > 1 else {"JAX_PLATFORMS": "cpu"}),
            "XLA_FLAGS": f"{flags} --xla_force_host_platform_device_count={devices}".strip(),
        }
        argv = [sys.executable, __file__, "--worker", out, "--batches", *map(str, batches)]
        procs.append(subprocess.Popen(argv, env=env, start_new_session=True))
    try:
        for p in procs:
            if p.wait(timeout=900) != 0:
                raise RuntimeError(f"a process of the {n}-process job exited {p.returncode}")
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    with open(out) as f:
        return json.load(f)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--processes", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--devices", type=int, default=1, help="CPU devices per process")
    parser.add_argument("--batches", type=int, nargs="+", default=list(BATCHES))
    parser.add_argument("--json", help="write the records here")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        return worker(args.batches, args.worker)
    fd, out = tempfile.mkstemp(suffix=".json")  # (where process 0 of each job writes)
    os.close(fd)
    records = [job(n, args.devices, args.batches, out) for n in args.processes]
    os.remove(out)
    base = {r["sets"]: r["sets_per_s"] for r in records[0]["rows"]}
    print(
        f"{os.cpu_count()} cores; float64, force_position, 1 s move; sets/s (speed-up over 1 process)"
    )
    print(
        "| processes x devices | startup s | first call s | gather ms | robust grad ms | "
        + " | ".join(f"{b} sets" for b in args.batches)
        + " |"
    )
    print("|---|---|---|---|---|" + "---|" * len(args.batches))
    for r in records:
        cells = [
            f"{row['sets_per_s']:.0f} ({row['sets_per_s'] / base[row['sets']]:.2f}x)"
            for row in r["rows"]
        ]
        print(
            f"| {r['processes']} x {r['devices'] // r['processes']} | {r['startup_s']:.1f} | "
            f"{r['compile_s']:.1f} | {1e3 * r['gather_s']:.2f} | {1e3 * r['robust_grad_s']:.0f} | "
            + " | ".join(cells)
            + " |"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(records, f, indent=2)


if __name__ == "__main__":
    main()
