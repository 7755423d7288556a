"""What Levenberg-Marquardt's stopping rule costs and gives: the whole ``dajax.tune`` call
with ``dajax.LevenbergMarquardt(model_rtol=...)`` at 0 (the flat-cost rule alone: relative change
below 1e-5 for 3 steps), 1e-4, 1e-3 and 3e-3 (the default), on ``tune/compare_tuners.py``'s eight
problems, each timed as ``compare_tuners.gradient_run`` times a tuner (after a 1-step warm-up
call compiled it, divided by the problem's forward objective timed just before and just
after it: rollout-equivalents).

    python benchmarks/lm_stopping.py [--out runs/lm_stopping.json] [--model-rtol 1e-3 ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tune"))
import compare_tuners  # noqa: E402  (its problems and timing, and tune/_setup's flags before JAX)
import jax  # noqa: E402

import dajax  # noqa: E402
from dajax.core.storage import versions, write_json  # noqa: E402

TOLERANCES = (0.0, 1e-4, 1e-3, 3e-3)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/lm_stopping.json")
    parser.add_argument(
        "--model-rtol", type=float, nargs="+", default=TOLERANCES, help="the settings to run"
    )
    args = parser.parse_args(argv)
    report = {"versions": versions(), "problems": {}}
    for name, (system, scenario, scheme, weights, start) in compare_tuners.problems().items():
        objective = dajax.objective(system, scenario, scheme, weights=weights)
        forward = jax.jit(lambda g, o=objective: o(g)[0])
        rows = {}
        for tol in args.model_rtol:
            result, paid, _, _ = compare_tuners.gradient_run(
                objective, start, dajax.LevenbergMarquardt(model_rtol=tol), forward
            )
            rows[f"{tol:g}"] = {
                "final_cost": result.final_cost,
                "steps": len(result.history["cost"]),
                "rollout_equivalents": paid,
                "message": result.message,
            }
            print(
                f"{name}: model_rtol={tol:g}: cost {result.final_cost:.5g}, "
                f"{len(result.history['cost'])} steps, {paid:.0f} rollout-eq.",
                flush=True,
            )
        report["problems"][name] = rows
    write_json(Path(args.out), report)


if __name__ == "__main__":
    main()
