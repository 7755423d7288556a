"""Where a first run's time goes: per program, JAX's tracing, its lowering to StableHLO and
XLA's compiling, in seconds, with the program's HLO size (instructions before XLA's passes).

    python benchmarks/compile.py [--workloads library simulate tune] [--min-seconds 0.1]
                                 [--warm] [--page]

Each workload runs in a fresh process with the persistent compilation cache off and XLA
dumping its modules into a temporary folder; the durations are JAX's own monitoring events
(``/jax/core/compile/...``), summed per program name (an inner program's tracing is also
inside its outer program's). With ``--warm``, a first fresh process fills a temporary cache
and a second one, measured, loads from it: what is left is JAX's tracing and lowering (which
the cache cannot skip: its key is the lowered program) and the cache's loading, in the
"compile" column. ``--page`` writes the tables into their section of docs/benchmarks.md.
Workloads:

- ``library``: the first ``dajax.tune(dajax.objective(...), preset)`` call of a process, the
  paper's 3 s case (the default optimiser and the certificate);
- ``simulate``: ``dajax simulate --no-animation`` (the paper's three presets);
- ``tune``: ``dajax tune --config docs/cells/heavy_payload.toml --no-animation``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STAGES = {
    "/jax/core/compile/jaxpr_trace_duration": "trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
    "/jax/core/compile/backend_compile_duration": "compile",
}
WORKLOADS = ("library", "simulate", "tune")


def _workload(name: str, out: Path, cache: str | None) -> None:
    """Run one workload in this process (the child), with the cache folder ``cache`` (None:
    off)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import dajax
    from dajax.cli import main

    flags = ["--no-compilation-cache"] if cache is None else []
    if name == "library":
        if cache is not None:
            dajax.use_compilation_cache(cache)
        system, scenario = dajax.paper_system(), dajax.paper_scenario()
        objective = dajax.objective(system, scenario, "force_position")
        dajax.tune(objective, dajax.paper_gains("critical"))
    elif name == "simulate":
        assert main([*flags, "simulate", "--no-animation", "--out", str(out)]) == 0
    else:
        cell = ROOT / "docs" / "cells" / "heavy_payload.toml"
        argv = [*flags, "tune", "--config", str(cell), "--no-animation"]
        assert main([*argv, "--out", str(out), "--quiet"]) == 0


def _child(name: str, out: Path, cache: str | None) -> None:
    import jax

    events = []

    def listen(event, seconds, **kwargs):
        if event in STAGES:
            events.append((STAGES[event], kwargs.get("fun_name", "?"), seconds))

    jax.monitoring.register_event_duration_secs_listener(listen)
    if cache is None:
        jax.config.update("jax_enable_compilation_cache", False)
    t0 = time.perf_counter()
    _workload(name, out, cache)
    print(json.dumps({"wall": time.perf_counter() - t0, "events": events}))


def _program(fun_name: str) -> str:
    """``jit(lm_tune_step)`` -> ``lm_tune_step``: one name per program across the stages."""
    return re.sub(r"^jit\((.*)\)$", r"\1", fun_name)


def _hlo_sizes(dump: Path) -> dict[str, int]:
    """Program -> instructions of its largest dumped module, before XLA's passes."""
    sizes: dict[str, int] = {}
    for path in dump.glob("module_*.before_optimizations.txt"):
        match = re.match(r"module_\d+\.jit_(.+)\.before_optimizations\.txt", path.name)
        if match:
            count = sum(" = " in line for line in path.read_text().splitlines())
            sizes[match.group(1)] = max(count, sizes.get(match.group(1), 0))
    return sizes


def measure(name: str, warm: bool = False) -> tuple[float, dict, dict]:
    """``(wall, {program: {stage: seconds}}, {program: HLO size})`` of one workload, with
    the cache off, or (``warm``) loading from a cache a first process filled."""
    with tempfile.TemporaryDirectory() as tmp:
        dump = Path(tmp) / "hlo"
        env = {**os.environ, "MPLBACKEND": "Agg", "DAJAX_COMPILATION_CACHE": "off"}
        env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} --xla_dump_to={dump}".strip()
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        argv = [sys.executable, __file__, "--child", name]
        if warm:
            env["DAJAX_COMPILATION_CACHE"] = str(Path(tmp) / "cache")
            argv += ["--cache", env["DAJAX_COMPILATION_CACHE"]]
        for run in ("first", "measured") if warm else ("measured",):
            command = [*argv, "--out", str(Path(tmp) / run)]
            proc = subprocess.run(command, capture_output=True, text=True, env=env, cwd=tmp)
            if proc.returncode != 0:
                raise RuntimeError(f"workload {name} failed:\n{proc.stderr[-3000:]}")
        report = json.loads(proc.stdout.strip().splitlines()[-1])
        programs: dict = defaultdict(lambda: dict.fromkeys(STAGES.values(), 0.0))
        for stage, fun_name, seconds in report["events"]:
            programs[_program(fun_name)][stage] += seconds
        return report["wall"], dict(programs), _hlo_sizes(dump)


def table(name: str, wall: float, programs: dict, sizes: dict, min_seconds: float) -> str:
    """The workload's Markdown table, programs by total time, small ones summed in one row."""

    def total(p):
        return sum(programs[p].values())

    shown = sorted((p for p in programs if total(p) >= min_seconds), key=total, reverse=True)
    rest = [p for p in programs if p not in shown]
    lines = [
        f"`{name}`: {wall:.1f} s in all",
        "",
        "| program | trace [s] | lower [s] | compile [s] | HLO instructions |",
        "|---|---|---|---|---|",
    ]
    for p in shown:
        s = programs[p]
        size = sizes.get(p, "")
        lines.append(
            f"| `{p}` | {s['trace']:.2f} | {s['lower']:.2f} | {s['compile']:.2f} | {size} |"
        )
    if rest:
        summed = {k: sum(programs[p][k] for p in rest) for k in ("trace", "lower", "compile")}
        lines.append(
            f"| {len(rest)} others | {summed['trace']:.2f} | {summed['lower']:.2f} | "
            f"{summed['compile']:.2f} | |"
        )
    all_stages = {k: sum(s[k] for s in programs.values()) for k in ("trace", "lower", "compile")}
    lines.append(
        f"| **all** | {all_stages['trace']:.2f} | {all_stages['lower']:.2f} | "
        f"{all_stages['compile']:.2f} | |"
    )
    return "\n".join(lines)


#: The markers of this script's section of the benchmarks page (benchmarks/run.py keeps it).
BEGIN = "<!-- Written by benchmarks/compile.py --page: edit that script, not this section. -->"
END = "<!-- End of benchmarks/compile.py's section. -->"
PAGE = ROOT / "docs" / "benchmarks.md"


def section_of(text: str) -> str:
    """This script's section of a page's text, markers included ("" if it has none)."""
    if BEGIN not in text or END not in text:
        return ""
    return text[text.index(BEGIN) : text.index(END) + len(END)]


def with_section(text: str, section: str) -> str:
    """``text`` with its section of this script replaced by ``section`` (or appended)."""
    old = section_of(text)
    return text.replace(old, section) if old else f"{text.rstrip()}\n\n{section}\n"


def _section(tables: list[str], warm: bool) -> str:
    import datetime
    import platform

    import jax

    cache = "loading from a cache that a first process filled" if warm else "cache off"
    return "\n".join(
        [
            BEGIN,
            "",
            "## Where a first run's time goes",
            "",
            f"Per program, JAX's tracing, its lowering and XLA's compile in a fresh process "
            f"({cache}), from `python benchmarks/compile.py --page{' --warm' if warm else ''}`"
            f"; {platform.machine()}, {os.cpu_count()} CPUs, jax {jax.__version__}, "
            f"{datetime.date.today().isoformat()}. An inner program's tracing also counts "
            "in its outer program's.",
            "",
            *[t + "\n" for t in tables],
            END,
        ]
    )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workloads", nargs="+", choices=WORKLOADS, default=list(WORKLOADS))
    parser.add_argument("--min-seconds", type=float, default=0.1, help="smaller ones: one row")
    parser.add_argument("--warm", action="store_true", help="measure a run whose cache is warm")
    parser.add_argument("--page", action="store_true", help="write the tables into the docs")
    parser.add_argument("--child", choices=WORKLOADS, help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    parser.add_argument("--cache", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        _child(args.child, Path(args.out), args.cache)
        return
    tables = []
    for name in args.workloads:
        tables.append(table(name, *measure(name, args.warm), args.min_seconds))
        print(tables[-1], end="\n\n", flush=True)
    if args.page:
        PAGE.write_text(with_section(PAGE.read_text(), _section(tables, args.warm)))
        print(f"wrote its section of {PAGE.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
