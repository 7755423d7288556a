"""dajax's performance benchmark: one table, one JSON, everything measured in one run.

    pip install -e ".[test]"            # mujoco is a test/benchmark-only dependency
    python benchmarks/run.py            # about 8-10 min on a 2-core machine
    python benchmarks/run.py --quick    # small sizes, to check that it runs (about 2 min)

A full run rewrites the documentation's benchmarks page, docs/benchmarks.md (``--page``
moves it; a ``--quick`` run writes no page unless given ``--page``), and writes every number
as JSON (``--out``); ``--page-from JSON`` rewrites the page from such a file, measuring
nothing. The README quotes a few of the page's numbers.

Sections (float64 unless said otherwise; medians over repeats, after warm-up):

* rollout: per scheme, one jitted 3 s paper rollout (dt = 1 ms, RK4), its first-call
  compile time, ``value_and_grad`` of the default tuning cost and its compile time (the two
  timed in turn after their first calls; the ratio is the median of the per-round ratios);
* batched: closed-loop steps/s (batch x steps / wall time) through :func:`dajax.sweep` at
  batch 1, 64, 1024, 8192, in float64 and float32, over one XLA host device per core;
* reference: the NumPy oracle's steps/s and dajax's speed-up over it;
* mujoco: MuJoCo's mass matrix and bias forces against dajax's, then its open-loop rollout
  of the same two arms (same dt, RK4) with 1 and 2 threads (benchmarks/mujoco_bench.py);
* memory: peak RSS of ``value_and_grad`` over a 30 s horizon, with and without gradient
  checkpointing (each in a fresh subprocess);
* flops: FLOPs per step from XLA's cost analysis, the achieved GFLOP/s of the best batched
  run, and a float64 matmul on the same machine for scale.
"""

from __future__ import annotations

import os
import sys

from dajax.core.xla_flags import ONE_FUNCTION_LOOPS, add_xla_flags, host_devices  # noqa: E402

# Before JAX starts: one XLA host device per core, so that the sweep's sharding uses every
# core, and (unless --plain-loops) loops compiled into one function (dajax.core.xla_flags).
PLAIN_LOOPS = "--plain-loops" in sys.argv
add_xla_flags(host_devices(os.cpu_count() or 1), *([] if PLAIN_LOOPS else [ONE_FUNCTION_LOOPS]))

import argparse  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import dajax  # noqa: E402
from dajax.core.storage import versions, write_json  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
# the NumPy oracle lives with the tests, outside the installed package
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import compile as compile_bench  # noqa: E402
import mujoco_bench  # noqa: E402
import numpy_reference as reference  # noqa: E402
from _flops import compiled_flops, matmul_gflops  # noqa: E402
from _timing import first_call, interleaved_ratios, median_time  # noqa: E402

SCHEME_FOR_BATCH = "force_position"
ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "benchmarks.md"


def bench_rollouts(scenario, repeats: int) -> dict:
    """Per scheme: jitted rollout, its compile, value_and_grad of the cost and its compile."""
    out = {}
    for scheme in dajax.SCHEMES:
        system, gains = dajax.paper_system(scheme), dajax.paper_gains("critical", scheme)
        # rollout checks the start while tracing (compiled once): do it before timing, so
        # that a first call times the rollout's compile only.
        dajax.initial_state(system, scenario)
        # Fresh jits per scheme, so that the first call really compiles.
        forward = jax.jit(lambda g, s=system, sc=scheme: dajax.rollout(s, g, scenario, sc))
        vg = jax.jit(
            jax.value_and_grad(
                lambda g, s=system, sc=scheme: dajax.cost(dajax.rollout(s, g, scenario, sc))
            )
        )
        r = {"compile_forward_s": first_call(lambda: forward(gains))}
        r["compile_value_and_grad_s"] = first_call(lambda: vg(gains))
        # (timed in turn, so that the machine's drift reaches both alike)
        timed = interleaved_ratios(
            {"forward": lambda: forward(gains), "value_and_grad": lambda: vg(gains)},
            "forward",
            rounds=repeats,
        )
        r["forward_s"], r["value_and_grad_s"] = timed["forward"][0], timed["value_and_grad"][0]
        r["grad_to_forward"] = timed["value_and_grad"][1]
        out[scheme] = r
        print(
            f"  {scheme:<30} rollout {r['forward_s'] * 1e3:7.1f} ms (compile {r['compile_forward_s']:.1f} s)"
            f"  value_and_grad {r['value_and_grad_s'] * 1e3:7.1f} ms (compile "
            f"{r['compile_value_and_grad_s']:.1f} s)  ratio {r['grad_to_forward']:.2f}",
            flush=True,
        )
    return out


def bench_batched(batches, horizon: float, repeats: int) -> dict:
    """Closed-loop steps/s through ``sweep`` for each batch size, float64 and float32."""
    out = {}
    for label, x64 in (("float64", True), ("float32", False)):
        with jax.enable_x64(x64):
            system = dajax.paper_system(SCHEME_FOR_BATCH)
            scenario = dajax.paper_scenario(horizon=horizon, motion_time=min(2.0, horizon))
            for b in batches:
                # b gain sets spread over a range of leader stiffness, critical damping.
                gains, _ = dajax.damping_grid(np.linspace(20.0, 60.0, b), [1.0], [50.0], [1.0])
                t = median_time(
                    lambda: dajax.sweep(system, gains, scenario, SCHEME_FOR_BATCH).cost, repeats
                )
                rate = b * scenario.n_steps / t
                out[f"{label}/{b}"] = {
                    "batch": b,
                    "n_steps": scenario.n_steps,
                    "wall_s": t,
                    "steps_per_s": rate,
                }
                print(f"  {label} batch {b:>5}: {rate:10.4g} steps/s ({t:.2f} s)", flush=True)
    return out


def bench_reference(scenario, repeats: int) -> dict:
    system, gains = dajax.paper_system(), dajax.paper_gains("critical")
    t = median_time(lambda: reference.rollout(system, gains, scenario, "force_position"), repeats)
    return {"wall_s": t, "steps_per_s": scenario.n_steps / t}


_MEMORY_CHILD = """
import sys, time, jax
jax.config.update("jax_enable_x64", True)
import dajax
ck = None if sys.argv[1] == "none" else int(sys.argv[1])
system, gains = dajax.paper_system(), dajax.paper_gains("critical")
scenario = dajax.paper_scenario(horizon=float(sys.argv[2]))
vg = jax.jit(jax.value_and_grad(lambda g: dajax.cost(dajax.rollout(system, g, scenario, "force_position", grad_checkpoint=ck))))
def high_water_bytes():  # VmHWM: peak RSS of this process image (ru_maxrss would include the
    # parent's RSS at fork, which exec does not reset)
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
compiled = vg.lower(gains).compile()
rss_compiled = high_water_bytes()
t0 = time.perf_counter()
value, grad = jax.block_until_ready(compiled(gains))
wall = time.perf_counter() - t0
rss_peak = high_water_bytes()
print(rss_compiled, rss_peak, compiled.memory_analysis().temp_size_in_bytes, wall, float(value))
"""


def bench_memory(horizon: float, chunks) -> dict:
    """Peak RSS (VmHWM, Linux) of value_and_grad over ``horizon`` s, per ``grad_checkpoint``
    setting, each in a fresh process."""
    out = {}
    for ck in chunks:
        res = subprocess.run(
            [sys.executable, "-c", _MEMORY_CHILD, str(ck), str(horizon)],
            capture_output=True, text=True, check=True,
            # (one device; the loops as in this run)
            env={**os.environ, "XLA_FLAGS": "" if PLAIN_LOOPS else ONE_FUNCTION_LOOPS},
        )  # fmt: skip
        rss_c, rss_peak, temp, wall, value = (float(x) for x in res.stdout.split())
        key = f"grad_checkpoint={ck}"
        out[key] = {
            "peak_rss_MiB": rss_peak / 2**20,
            "rss_after_compile_MiB": rss_c / 2**20,
            "xla_temp_MiB": temp / 2**20,
            "wall_s": wall,
            "cost": value,
        }
        print(
            f"  {key:<22} peak RSS {rss_peak / 2**20:7.0f} MiB (after compile {rss_c / 2**20:.0f} MiB,"
            f" XLA temp {temp / 2**20:.1f} MiB), {wall:.2f} s, cost {value:.6g}",
            flush=True,
        )
    return out


def flops_per_step() -> float:
    """XLA's FLOP count of one RK4 step = 4 closed-loop vector-field evaluations + the update
    (cost analysis counts a loop body once, so the field is analysed on its own)."""
    system, scenario = dajax.paper_system(), dajax.paper_scenario()
    gains = dajax.paper_gains("critical")
    start = dajax.initial_state(system, scenario)
    field = dajax.closed_loop_field(system, gains, scenario, SCHEME_FOR_BATCH)
    return 4 * compiled_flops(lambda x: field(0.5, x), start.x) + 4 * 2 * 12


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="runs/bench/bench.json", help="JSON file to write")
    p.add_argument("--quick", action="store_true", help="small sizes, only to check that it runs")
    p.add_argument(
        "--page", type=Path, default=None,
        help=f"the Markdown page to write (default {PAGE.relative_to(ROOT)}; none with --quick)",
    )  # fmt: skip
    p.add_argument(
        "--plain-loops", action="store_true",
        help="without dajax.core.xla_flags.ONE_FUNCTION_LOOPS (XLA's default: a task per kernel)",
    )  # fmt: skip
    p.add_argument(
        "--page-from", type=Path, default=None, metavar="JSON",
        help="only rewrite the page from an earlier run's JSON, measuring nothing",
    )  # fmt: skip
    args = p.parse_args(argv)
    if args.page_from is not None:
        page = args.page if args.page is not None else PAGE
        page.write_text(_keeping_compile_section(page, json.loads(args.page_from.read_text())))
        print(f"wrote {page} from {args.page_from}")
        return 0
    quick = args.quick
    started = time.perf_counter()
    repeats = 3 if quick else 5
    scenario = dajax.paper_scenario()
    batches = (1, 64) if quick else (1, 64, 1024, 8192)
    batch_horizon = 0.2 if quick else 1.0
    result = {
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(),
            "jax_devices": [str(d) for d in jax.devices()],
            "XLA_FLAGS": os.environ.get("XLA_FLAGS", ""),
        },
        "versions": versions(),
        "quick": quick,
    }
    print(
        f"dajax benchmark, {result['date']}, {os.cpu_count()} CPUs, {jax.device_count()} JAX devices"
    )

    print("one 3 s rollout per scheme (float64):", flush=True)
    result["rollout"] = bench_rollouts(scenario, repeats)

    print(f"batched throughput through sweep ({batch_horizon} s horizon):", flush=True)
    result["batched"] = bench_batched(batches, batch_horizon, 3 if not quick else 2)

    ref = bench_reference(scenario, 1 if quick else 3)
    result["reference"] = ref
    print(
        f"NumPy reference: {ref['steps_per_s']:.4g} steps/s ({ref['wall_s']:.2f} s per 3 s rollout)"
    )

    system = dajax.paper_system(SCHEME_FOR_BATCH)
    check = mujoco_bench.same_system_check(system)
    print(
        f"MuJoCo {mujoco_bench.mujoco.__version__}: same system, max |dajax - MuJoCo| mass matrix "
        f"{check['mass_matrix']:.1e}, bias {check['bias']:.1e} ({check['n_states']} states)"
    )
    mj = {"check": check}
    big = 64 if quick else 1024
    n_big = int(round(batch_horizon / scenario.dt))
    for key, batch, n_steps, nthread in (
        ("single_1thread", 1, scenario.n_steps, 1),
        (f"batch{big}_1thread", big, n_big, 1),
        (f"batch{big}_2threads", big, n_big, 2),
    ):
        r = mujoco_bench.mujoco_open_loop(
            system, dt=scenario.dt, n_steps=n_steps, batch=batch, nthread=nthread, repeats=repeats
        )
        mj[key] = r
        print(
            f"  MuJoCo open loop {key}: {r['steps_per_s']:.4g} steps/s ({r['median_s'] * 1e3:.1f} ms)",
            flush=True,
        )
    result["mujoco"] = mj

    print(
        "30 s horizon value_and_grad, peak RSS:" if not quick else "2 s horizon value_and_grad:",
        flush=True,
    )
    result["memory_horizon_s"] = 2.0 if quick else 30.0
    result["memory"] = bench_memory(result["memory_horizon_s"], ("none", 1, 200))

    fps = flops_per_step()
    best = max(result["batched"].values(), key=lambda r: r["steps_per_s"])
    best64 = max(
        (v for k, v in result["batched"].items() if k.startswith("float64")),
        key=lambda r: r["steps_per_s"],
    )
    peak = matmul_gflops(512 if quick else 2048, repeats)
    result["flops"] = {
        "per_step": fps,
        "best_float64_batched_gflops": fps * best64["steps_per_s"] / 1e9,
        "best_batched_gflops": fps * best["steps_per_s"] / 1e9,
        "matmul_float64_gflops": peak,
    }

    # The targets of the performance issue, as ratios measured in this run.
    fp = result["rollout"][SCHEME_FOR_BATCH]
    two = mj[f"batch{big}_2threads"]["steps_per_s"]
    targets = {
        "batched_float64_over_mujoco_2threads": best64["steps_per_s"] / two,
        "single_rollout_mujoco_over_dajax": mj["single_1thread"]["median_s"] / fp["forward_s"],
        "grad_to_forward_worst": max(r["grad_to_forward"] for r in result["rollout"].values()),
        "compile_forward_worst_s": max(r["compile_forward_s"] for r in result["rollout"].values()),
        "compile_value_and_grad_worst_s": max(
            r["compile_value_and_grad_s"] for r in result["rollout"].values()
        ),
        "peak_rss_checkpointed_MiB": min(
            v["peak_rss_MiB"] for k, v in result["memory"].items() if k != "grad_checkpoint=none"
        ),
        "speedup_over_reference_single": result["reference"]["wall_s"] / fp["forward_s"],
        "speedup_over_reference_batched": best64["steps_per_s"]
        / result["reference"]["steps_per_s"],
    }
    result["targets"] = targets
    result["load_average"] = os.getloadavg()
    result["wall_s"] = time.perf_counter() - started
    print_table(result)
    write_json(Path(args.out), result)
    print(f"wrote {args.out}")
    page = args.page if args.page is not None else (None if quick else PAGE)
    if page is not None:
        page.write_text(_keeping_compile_section(page, result))
        print(f"wrote {page}")
    print(
        f"peak RSS of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB"
    )
    return 0


def target_rows(r: dict) -> list[tuple[str, str, str]]:
    """``(what, measured, target)`` for the performance issue's targets, as in this run."""
    t, f = r["targets"], r["flops"]
    rows = [
        (
            "batched float64 throughput / MuJoCo 2-thread open loop",
            f"{t['batched_float64_over_mujoco_2threads']:.2f}x",
            ">= 5x",
        ),
        (
            "MuJoCo 1-thread 3 s rollout time / dajax 3 s rollout time",
            f"{t['single_rollout_mujoco_over_dajax']:.2f}",
            ">= 1",
        ),
        (
            "value_and_grad / forward (worst scheme)",
            f"{t['grad_to_forward_worst']:.2f}x",
            "<= 2.5x",
        ),
        (
            "first-call compile, rollout (worst scheme)",
            f"{t['compile_forward_worst_s']:.1f} s",
            "<= 5 s",
        ),
        (
            "first-call compile, value_and_grad (worst scheme)",
            f"{t['compile_value_and_grad_worst_s']:.1f} s",
            "<= 10 s",
        ),
        (
            f"{r.get('memory_horizon_s', 30.0):g} s value_and_grad peak RSS, checkpointed",
            f"{t['peak_rss_checkpointed_MiB']:.0f} MiB",
            "< 1024 MiB",
        ),
        (
            "speed-up over the NumPy reference, one rollout",
            f"{t['speedup_over_reference_single']:.0f}x",
            "",
        ),
        (
            "speed-up over the NumPy reference, batched float64",
            f"{t['speedup_over_reference_batched']:.0f}x",
            "",
        ),
        ("FLOPs per closed-loop step (XLA cost analysis)", f"{f['per_step']:.0f}", ""),
        (
            "best batched float64 GFLOP/s / float64 matmul GFLOP/s",
            f"{f['best_float64_batched_gflops']:.2f} / {f['matmul_float64_gflops']:.1f}",
            "",
        ),
    ]
    return rows


def print_table(r: dict) -> None:
    print()
    print("| what | measured | target |\n|---|---|---|")
    for what, value, target in target_rows(r):
        print(f"| {what} | {value} | {target} |")


def _table(header: tuple[str, ...], rows) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]


def _mujoco_case(key: str) -> str:
    """``"batch1024_2threads"`` -> ``"1024 rollouts, 2 threads"``."""
    case, threads = key.split("_")
    n = threads.removesuffix("threads").removesuffix("thread")
    size = "one 3 s rollout" if case == "single" else f"{case.removeprefix('batch')} rollouts"
    return f"{size}, {n} thread{'s' if n != '1' else ''}"


def _keeping_compile_section(page: Path, r: dict) -> str:
    """The page of ``r``, with benchmarks/compile.py's section of the old page kept."""
    old = page.read_text() if page.exists() else ""
    section = compile_bench.section_of(old)
    new = benchmarks_page(r)
    return compile_bench.with_section(new, section) if section else new


def benchmarks_page(r: dict) -> str:
    """The documentation's benchmarks page: this run's numbers, and where they came from."""
    m, v = r["machine"], r["versions"]
    load = r["load_average"]
    cpus = m["cpu_count"] or 1
    mj = r["mujoco"]
    lines = [
        "# Benchmarks",
        "",
        "<!-- Generated by benchmarks/run.py: edit that script, not this page. -->",
        "",
        "This page is written by `python benchmarks/run.py` (about 8-10 minutes on 2 cores),",
        "which measures everything on it in one run, float64 unless a row says otherwise,",
        "medians over repeats after warm-up. Run it again to measure your machine. How the",
        "numbers got here is in the [performance log](performance.md), and",
        "`python benchmarks/derivatives.py` profiles where each derivative's time goes. The",
        "README quotes a few numbers of this page.",
        "",
        f"**Machine**: {m['platform']}, {m['processor']}, {cpus} CPUs, "
        f"{len(m['jax_devices'])} XLA host devices, `XLA_FLAGS={m['XLA_FLAGS']}`. "
        f"**Versions**: "
        + ", ".join(f"{k} {val}" for k, val in v.items())
        + f", MuJoCo {mujoco_bench.mujoco.__version__}. "
        f"**Run**: {r['date'][:10]}{', quick sizes' if r['quick'] else ''}"
        + (f", {r['wall_s'] / 60:.0f} min" if "wall_s" in r else "")
        + "; load average "
        f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1 / 5 / 15 min) at the end.",
        "",
    ]
    if max(load) > 1.2 * cpus:
        lines += [
            '!!! note "A shared machine"',
            f"    The load average passed the {cpus} CPUs during this run: other work shared",
            "    the machine, so these numbers are likely slower than the machine's own. Ratios",
            "    measured within one run (the two sides timed in turn) suffer least.",
            "",
        ]
    lines += ["## Targets", ""]
    lines += _table(("what", "measured", "target"), target_rows(r))
    lines += ["", "## One 3 s rollout per scheme", ""]
    lines += _table(
        (
            "scheme",
            "rollout [ms]",
            "value_and_grad [ms]",
            "ratio",
            "first call: rollout / value_and_grad [s]",
        ),
        (
            (
                f"`{scheme}`",
                f"{x['forward_s'] * 1e3:.1f}",
                f"{x['value_and_grad_s'] * 1e3:.1f}",
                f"{x['grad_to_forward']:.2f}",
                f"{x['compile_forward_s']:.1f} / {x['compile_value_and_grad_s']:.1f}",
            )
            for scheme, x in r["rollout"].items()
        ),
    )
    lines += ["", "## Batched closed-loop throughput, through `dajax.sweep`", ""]
    lines += _table(
        ("dtype", "gain sets", "steps per set", "wall [s]", "steps/s"),
        (
            (
                k.split("/")[0],
                x["batch"],
                x["n_steps"],
                f"{x['wall_s']:.2f}",
                f"{x['steps_per_s']:.3g}",
            )
            for k, x in r["batched"].items()
        ),
    )
    ref = r["reference"]
    lines += ["", "## Against MuJoCo and the NumPy reference", ""]
    rows = [
        (
            "max abs. difference from MuJoCo: mass matrix / bias",
            f"{mj['check']['mass_matrix']:.1e} / {mj['check']['bias']:.1e} ({mj['check']['n_states']} states)",
        ),
        *(
            (
                f"MuJoCo open loop, {_mujoco_case(k)} [steps/s]",
                f"{x['steps_per_s']:.3g} ({x['median_s'] * 1e3:.1f} ms)",
            )
            for k, x in mj.items()
            if k != "check"
        ),
        (
            "NumPy reference, one 3 s rollout [s]",
            f"{ref['wall_s']:.2f} ({ref['steps_per_s']:.3g} steps/s)",
        ),
    ]
    lines += _table(("what", "measured"), rows)
    horizon = r.get("memory_horizon_s", 30.0)
    lines += ["", f"## Memory: `value_and_grad` over {horizon:g} s, each in a fresh process", ""]
    lines += _table(
        ("setting", "peak RSS [MiB]", "after compile [MiB]", "XLA temp [MiB]", "wall [s]"),
        (
            (
                f"`{k}`",
                f"{x['peak_rss_MiB']:.0f}",
                f"{x['rss_after_compile_MiB']:.0f}",
                f"{x['xla_temp_MiB']:.1f}",
                f"{x['wall_s']:.2f}",
            )
            for k, x in r["memory"].items()
        ),
    )
    f = r["flops"]
    lines += [
        "",
        f"XLA counts {f['per_step']:.0f} FLOPs per closed-loop RK4 step; the best batched "
        f"float64 run reached {f['best_float64_batched_gflops']:.2f} GFLOP/s, against "
        f"{f['matmul_float64_gflops']:.1f} GFLOP/s for a float64 matrix product on the same "
        "machine.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
