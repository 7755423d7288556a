"""Gradient tuning (L-BFGS and Adam) against CMA-ES and random search, at equal budgets.

    python tune/compare_tuners.py --out runs/compare

For force_position and position_position, from each of the paper's three presets. The budget
is counted in rollout-equivalents: a value-and-grad evaluation costs its measured time ratio
to a forward rollout (measured here, in this run). CMA-ES (the `cma` package) and random
search evaluate their candidates with dajax.sweep (one rollout each). The search box is the
isotropic (omega, zeta) box of tune/_setup.py, mapped to per-gain log bounds. Writes
compare.json and budget_<scheme>.png; reads runs/sweep-<scheme>/sweep.json if present.
"""

import argparse
import json
import time
from pathlib import Path

import _setup  # noqa: F401  (must come before JAX)
import cma
import jax
import numpy as np

import dajax
from dajax._progress import Progress
from dajax.plot import budget_figure, save_figure
from dajax.runs import versions, write_json

NAMES = ("K_pb", "K_db", "K_pf", "K_df")


def log_bounds(scheme):
    """Per-gain (low, high) of log-gains, shape (12,) each, from the (omega, zeta) box."""
    family = "force_position" if scheme.startswith("force") else "position_position"
    lows, highs = [], []
    K = np.ones(3) if family == "force_position" else np.asarray(dajax.paper_system(scheme).K_pp)
    for loop, scale in (("leader", np.ones(3)), (family, K)):
        (w0, w1), (z0, z1) = _setup.BOXES[loop]
        lows += [np.log(np.full(3, w0**2) / scale), np.log(np.full(3, 2 * z0 * w0) / scale)]
        highs += [np.log(np.full(3, w1**2) / scale), np.log(np.full(3, 2 * z1 * w1) / scale)]
    return np.concatenate(lows), np.concatenate(highs)


def to_gains(x):
    """(B, 12) log-gains -> batched Gains."""
    x = np.exp(np.atleast_2d(x))
    return dajax.Gains.batch(*(x[:, 3 * i : 3 * i + 3] for i in range(4)))


def from_gains(g):
    return np.log(np.concatenate([np.asarray(getattr(g, n)) for n in NAMES]))


def grad_to_forward_ratio(system, scenario, scheme):
    def loss(g):
        return dajax.cost(dajax.rollout(system, g, scenario, scheme), w_d=scenario.w_d)

    g = dajax.paper_gains("critical", scheme)
    fwd, vg = jax.jit(loss), jax.jit(jax.value_and_grad(loss))
    timings = []
    for fn in (fwd, vg):
        jax.block_until_ready(fn(g))
        ts = []
        for _ in range(5):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(g))
            ts.append(time.perf_counter() - t0)
        timings.append(float(np.median(ts)))
    return timings[1] / timings[0], timings


def black_box(method, system, scenario, scheme, x0, bounds, budget, seed):
    """Best cost so far after each batch, for CMA-ES or random search, up to ``budget``."""
    rng = np.random.default_rng(seed)
    spent, best, curve = 0, np.inf, ([], [])
    if method == "cma-es":
        es = cma.CMAEvolutionStrategy(
            x0, 0.5, {"bounds": [list(bounds[0]), list(bounds[1])], "seed": seed, "verbose": -9}
        )
    with Progress(budget, f"{method} {scheme}") as bar:
        while spent < budget:
            if method == "cma-es":
                xs = np.array(es.ask())
            else:
                xs = rng.uniform(bounds[0], bounds[1], size=(64, 12))
            xs = xs[: max(1, budget - spent)]
            values = dajax.sweep(system, to_gains(xs), scenario, scheme, chunk_size=64).cost
            if method == "cma-es" and len(xs) == es.popsize:
                es.tell(list(xs), list(values))
            spent += len(xs)
            best = min(best, float(values.min()))
            curve[0].append(spent)
            curve[1].append(best)
            bar.update(len(xs), f"best {best:.4g}")
    return curve


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--schemes", nargs="+", default=["force_position", "position_position"])
    parser.add_argument("--steps", type=int, default=40, help="gradient steps at most")
    parser.add_argument(
        "--black-box-factor",
        type=float,
        default=10.0,
        help="black-box budget as a multiple of the gradient tuner's",
    )
    parser.add_argument("--horizon", type=float, default=3.0, help="simulated time [s]")
    parser.add_argument(
        "--motion-time", type=float, default=2.0, help="the leader's move [s], at most --horizon"
    )
    parser.add_argument("--out", default="runs/compare")
    args = parser.parse_args(argv)
    out = Path(args.out)
    scenario = dajax.paper_scenario(horizon=args.horizon, motion_time=args.motion_time)
    report = {"versions": versions(), "devices": len(jax.local_devices()), "problems": {}}
    for scheme in args.schemes:
        system = dajax.paper_system(scheme)
        ratio, (t_fwd, t_vg) = grad_to_forward_ratio(system, scenario, scheme)
        bounds = log_bounds(scheme)
        sweep_file = Path(f"runs/sweep-{scheme}/sweep.json")
        sweep_best = (
            json.loads(sweep_file.read_text())["best_cost"] if sweep_file.exists() else None
        )
        panels, reference = {}, {}
        for case in ("overdamped", "critical", "underdamped"):
            start = dajax.paper_gains(case, scheme)
            problem = f"{scheme} from {case}"
            curves, entry = (
                {},
                {
                    "grad_to_forward_ratio": ratio,
                    "t_forward_s": t_fwd,
                    "t_value_and_grad_s": t_vg,
                    "sweep_best": sweep_best,
                },
            )
            for opt in dajax.OPTIMIZERS:
                t0 = time.perf_counter()
                r = dajax.tune(
                    dajax.objective(system, scenario, scheme),
                    start,
                    steps=args.steps,
                    optimizer=opt,
                    learning_rate=0.1,
                    progress=f"tune {scheme}",
                )
                rollouts = r.history["evaluations"] * ratio
                best = np.minimum.accumulate(r.history["cost"])
                curves[opt] = (rollouts, best)
                tuned = dajax.rollout(system, r.gains, scenario, scheme)
                preset = dajax.rollout(system, start, scenario, scheme)
                m1 = dajax.trajectory_metrics(tuned, scenario.w_d)
                m0 = dajax.trajectory_metrics(preset, scenario.w_d)
                entry[opt] = {
                    "initial_cost": r.initial_cost,
                    "final_cost": r.final_cost,
                    "rollout_equivalents": float(rollouts[-1] + 1),
                    "seconds": time.perf_counter() - t0,
                    "message": r.message,
                    "gains": r.gains.to_dict(),
                    "preset_metrics": m0,
                    "tuned_metrics": m1,
                }
            budget = int(np.ceil(entry["lbfgs"]["rollout_equivalents"]))
            for method, seed in (("cma-es", 1), ("random", 2)):
                long_budget = int(args.black_box_factor * budget)
                curve = black_box(
                    method, system, scenario, scheme, from_gains(start), bounds, long_budget, seed
                )
                curves[method] = curve
                at_budget = [b for s, b in zip(*curve) if s <= budget]
                entry[method] = {
                    "best_at_gradient_budget": at_budget[-1] if at_budget else None,
                    "best_at_long_budget": curve[1][-1],
                    "long_budget": long_budget,
                }
            best_known = min(min(c[1]) for c in curves.values())
            if sweep_best is not None:
                best_known = min(best_known, sweep_best)
            entry["best_known"] = best_known
            entry["budget_to_within_1pct"] = {
                m: next((float(s) for s, b in zip(*c) if b <= 1.01 * best_known), None)
                for m, c in curves.items()
            }
            report["problems"][problem] = entry
            panels[problem] = curves
            if sweep_best is not None:
                reference[problem] = sweep_best
            write_json(out / "compare.json", report)
            print(
                problem,
                json.dumps(
                    {k: v for k, v in entry.items() if k in ("best_known", "budget_to_within_1pct")}
                ),
            )
        save_figure(
            budget_figure(panels, title=f"{scheme}: best cost against budget", reference=reference),
            out / f"budget_{scheme}.png",
        )


if __name__ == "__main__":
    main()
