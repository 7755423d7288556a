"""How long the animation a command writes takes: ``animate`` and ``save_animation`` of the
paper's 3 s case, its three presets overlaid (what ``dajax simulate`` writes), as
``dajax.cli._common.write_animation`` makes it, each run in a fresh process.

    python benchmarks/animation.py [--runs 3] [--baseline REF] [--compilation-cache]

The rollouts are made once (float64, as the command line runs) and handed to each child,
which times: importing matplotlib (as ``write_animation`` does; a command that drew its
figures first has paid it already), ``animate`` (``dajax.pictures.animation._points`` compiles
there, unless ``--compilation-cache`` warms the persistent cache first, as a second run of a
command finds it) and ``save_animation`` to a GIF. ``--baseline REF`` times the
``src/dajax/pictures/animation.py`` of git revision REF too, in turn with this one (run by
run, so that a change in the machine's load reaches both alike).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCHEME = "force_position"


def _rollouts(path: Path) -> None:
    """Roll out the paper's case for the three presets; pickle (system, {case: Trajectory})."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import dajax
    from dajax.model.gains import DAMPING_CASES

    system, scenario = dajax.paper_system(SCHEME), dajax.paper_scenario()
    trajectories = {
        case: jax.tree.map(
            np.asarray, dajax.rollout(system, dajax.paper_gains(case, SCHEME), scenario, SCHEME)
        )
        for case in DAMPING_CASES
    }
    path.write_bytes(pickle.dumps((system, trajectories)))


def _module(source: Path | None):
    """dajax.pictures.animation, or the one in file ``source`` (another revision's)."""
    if source is None:
        from dajax.pictures import animation

        return animation
    spec = importlib.util.spec_from_file_location("dajax.pictures._baseline_animation", source)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _child(args) -> None:
    """Time one animation in this fresh process; print its numbers as JSON."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import dajax

    if args.cache:
        dajax.use_compilation_cache(args.cache)
    system, trajectories = pickle.loads(Path(args.rollouts).read_bytes())
    animation = _module(Path(args.source) if args.source else None)
    title = f"{SCHEME}: {', '.join(trajectories)} gains"  # (dajax.cli._common.cases_title)
    t0 = time.perf_counter()
    from matplotlib.animation import writers  # (as write_animation: imported when needed)

    writers.is_available("ffmpeg")
    t1 = time.perf_counter()
    anim = animation.animate(
        system, list(trajectories.values()), labels=list(trajectories), title=title
    )
    t2 = time.perf_counter()
    path = animation.save_animation(anim, Path(args.out))
    t3 = time.perf_counter()
    times = {"import": t1 - t0, "animate": t2 - t1, "save": t3 - t2}
    print(json.dumps({**times, "frames": len(anim.samples), "bytes": path.stat().st_size}))


def _run(rollouts: Path, out: Path, source: Path | None, cache: Path | None) -> dict:
    command = [sys.executable, __file__, "--child", "--rollouts", str(rollouts), "--out", str(out)]
    command += ["--source", str(source)] * (source is not None)
    command += ["--cache", str(cache)] * (cache is not None)
    done = subprocess.run(command, capture_output=True, text=True, check=True, cwd=ROOT)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3, help="fresh processes per version")
    parser.add_argument("--baseline", help="a git revision whose animation.py to time too")
    parser.add_argument("--compilation-cache", action="store_true", help="a warm JAX cache")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    for name in ("--rollouts", "--out", "--source", "--cache"):
        parser.add_argument(name, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        return _child(args)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        _rollouts(tmp / "rollouts.pkl")
        versions = {"this": None}
        if args.baseline:
            shown = subprocess.run(
                ["git", "show", f"{args.baseline}:src/dajax/pictures/animation.py"],
                capture_output=True, text=True, check=True, cwd=ROOT,
            )  # fmt: skip
            (tmp / "baseline.py").write_text(shown.stdout)
            versions = {args.baseline: tmp / "baseline.py", **versions}
        cache = tmp / "cache" if args.compilation_cache else None
        if cache is not None:  # (one untimed run fills it)
            _run(tmp / "rollouts.pkl", tmp / "warm.gif", None, cache)
        print(f"{os.cpu_count()} cores; seconds per fresh process")
        print("| version | run | import | animate | save | animate + save | frames | GIF |")
        print("|---|---|---|---|---|---|---|---|")
        totals: dict = {name: [] for name in versions}
        for run in range(args.runs):
            for name, source in versions.items():
                r = _run(tmp / "rollouts.pkl", tmp / f"{run}.gif", source, cache)
                totals[name].append(r["animate"] + r["save"])
                print(
                    f"| {name} | {run + 1} | {r['import']:.2f} | {r['animate']:.2f} | "
                    f"{r['save']:.2f} | {r['animate'] + r['save']:.2f} | {r['frames']} | "
                    f"{r['bytes'] / 1e3:.0f} kB |",
                    flush=True,
                )
        for name, values in totals.items():
            print(
                f"{name}: animate + save, median of {len(values)}: {sorted(values)[len(values) // 2]:.2f} s"
            )


if __name__ == "__main__":
    main()
