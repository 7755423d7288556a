"""Every tuner on eight problems, each counted in rollout-equivalents measured in the same run.

    pip install -e ".[dev]"            # cma and optuna
    python tune/compare_tuners.py --out runs/compare
    python tune/report.py              # the tables of docs/results.md

Problems: the six problems of docs/results.md (force_position and position_position from each of the
paper's presets, the 3 s case, default weights) and two more, from the critical preset:
force_position with a 1 s move (another move) and position_position with the force terms
weighted 10x and effort 0.1x (another weighting).

Methods:
- "lm", "lbfgs", "adam": the whole default ``dajax.tune`` call (its default steps, learning
  rate and stopping rule), timed after a warm-up call compiled it, divided by the time of
  one forward rollout of the same objective measured just before and just after it: what a
  user pays.
- "cma-es" (the ``cma`` package: sigma0 0.5 in log-gains from the preset, its default
  population, the search box as bounds), Optuna's default sampler (TPE, seeded; the preset
  enqueued as the first trial) and random search (uniform in the box): one rollout per
  evaluation, up to ``--black-box-budget`` evaluations (Optuna: ``--optuna-budget``).

The search box is the isotropic (omega, zeta) box of tune/_setup.py, as per-gain log bounds.
"Best known" is the lowest cost any method found. "To 1 %" is, for a black-box method, the
evaluations after which its best cost so far is within 1 % of the best known; for a gradient
tuner, the rollout-equivalents of its whole call if it ends within 1 %, and the hindsight
count at its first step within 1 % besides. Writes compare.json and budget_<problem>.png.
``--methods`` runs some methods only and ``--merge`` takes the others from an earlier
compare.json (the results page's table: the black-box methods, which are seeded and counted in
evaluations, in one run; the gradient tuners, which are timed, on a quiet machine after).
"""

import argparse
import json
import re
import time
from pathlib import Path

import _setup  # noqa: F401  (must come before JAX)
import cma
import jax
import numpy as np
import optuna

import dajax
from dajax.core._progress import Progress
from dajax.core.storage import versions, write_json
from dajax.pictures import budget_figure, save_figure
from dajax.tuning.optimizers import named_optimizer

NAMES = ("K_pb", "K_db", "K_pf", "K_df")
GRADIENT = ("lm", "lbfgs", "adam")
BLACK_BOX = ("cma-es", "optuna", "random")


def problems():
    """name -> (system, scenario, scheme, weights, start gains)."""
    out = {}
    for scheme in ("force_position", "position_position"):
        system, scenario = dajax.paper_system(scheme), dajax.paper_scenario()
        for case in dajax.DAMPING_CASES:
            start = dajax.paper_gains(case, scheme)
            out[f"{scheme} from {case}"] = (system, scenario, scheme, None, start)
    fp, pp = "force_position", "position_position"
    out["force_position, 1 s move, from critical"] = (
        dajax.paper_system(fp),
        dajax.paper_scenario(motion_time=1.0),
        fp,
        None,
        dajax.paper_gains("critical", fp),
    )
    out["position_position, force x10 effort x0.1, from critical"] = (
        dajax.paper_system(pp),
        dajax.paper_scenario(),
        pp,
        dajax.CostWeights(force=10.0, moment=10.0, effort=0.1),
        dajax.paper_gains("critical", pp),
    )
    return out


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


def median_time(fn, *args, repeats=5):
    jax.block_until_ready(fn(*args))  # (compiled here)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def gradient_run(objective, start, optimizer, forward):
    """The whole tune call with ``optimizer`` (a dajax optimiser, at its defaults unless the
    caller set options), timed after
    a warm-up that compiled it, in units of one forward rollout timed just before and just
    after it (the median of both: the machine's speed drifts). Returns (result,
    rollout-equivalents, curve, forward time [s])."""
    dajax.tune(objective, start, optimizer, steps=1)
    before = median_time(forward, start)
    t0 = time.perf_counter()
    result = dajax.tune(objective, start, optimizer)
    seconds = time.perf_counter() - t0
    t_forward = float(np.median([before, median_time(forward, start)]))
    ratio = seconds / result.history["evaluations"][-1]  # (seconds per evaluation)
    curve = (
        result.history["evaluations"] * ratio / t_forward,
        np.minimum.accumulate(result.history["cost"]),
    )
    return result, seconds / t_forward, curve, t_forward


def black_box(method, problem, bounds, budget, seed):
    """(evaluations, best cost so far) after each batch, up to ``budget`` evaluations."""
    system, scenario, scheme, weights, start = problem
    rng = np.random.default_rng(seed)
    spent, best, curve = 0, np.inf, ([], [])

    def evaluate(xs):
        return dajax.sweep(
            system, to_gains(xs), scenario, scheme, weights=weights, chunk_size=64
        ).cost

    if method == "optuna":
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=seed))
        names = [f"x{i}" for i in range(12)]
        study.enqueue_trial(dict(zip(names, from_gains(start))))
        lows, highs = bounds
        one = jax.jit(lambda g: dajax.objective(system, scenario, scheme, weights=weights)(g)[0])
        with Progress(budget, f"optuna {scheme}") as bar:
            for _ in range(budget):
                trial = study.ask()
                x = np.array(
                    [trial.suggest_float(n, lo, hi) for n, lo, hi in zip(names, lows, highs)]
                )
                value = float(one(dajax.Gains(*(np.exp(x[3 * i : 3 * i + 3]) for i in range(4)))))
                study.tell(trial, value)
                spent, best = spent + 1, min(best, value)
                curve[0].append(spent)
                curve[1].append(best)
                bar.update(1, f"best {best:.4g}")
        return curve
    if method == "cma-es":
        es = cma.CMAEvolutionStrategy(
            from_gains(start),
            0.5,
            {"bounds": [list(bounds[0]), list(bounds[1])], "seed": seed, "verbose": -9},
        )
    with Progress(budget, f"{method} {scheme}") as bar:
        while spent < budget:
            if method == "cma-es":
                xs = np.array(es.ask())
            else:
                xs = rng.uniform(bounds[0], bounds[1], size=(64, 12))
            xs = xs[: max(1, budget - spent)]
            values = np.asarray(evaluate(xs))
            if method == "cma-es" and len(xs) == es.popsize:
                es.tell(list(xs), list(values))
            spent += len(xs)
            best = min(best, float(values.min()))
            curve[0].append(spent)
            curve[1].append(best)
            bar.update(len(xs), f"best {best:.4g}")
    return curve


def first_within(curve, target):
    return next((float(s) for s, b in zip(*curve) if b <= target), None)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--black-box-budget", type=int, default=3000, help="CMA-ES, random")
    parser.add_argument("--optuna-budget", type=int, default=1000, help="TPE trials")
    parser.add_argument("--only", nargs="+", help="run only these problems (their names)")
    parser.add_argument(
        "--methods", nargs="+", default=[*GRADIENT, *BLACK_BOX], choices=[*GRADIENT, *BLACK_BOX]
    )
    parser.add_argument(
        "--merge",
        metavar="JSON",
        help="take the methods not run here from an earlier compare.json (e.g. the black-box "
        "runs, which are seeded and counted in evaluations, so that the gradient tuners alone "
        "can be timed again on a quiet machine)",
    )
    parser.add_argument("--out", default="runs/compare")
    args = parser.parse_args(argv)
    out = Path(args.out)
    previous = json.loads(Path(args.merge).read_text())["problems"] if args.merge else {}
    report = {"versions": versions(), "devices": len(jax.local_devices()), "problems": {}}
    for name, problem in problems().items():
        if args.only and name not in args.only:
            continue
        system, scenario, scheme, weights, start = problem
        objective = dajax.objective(system, scenario, scheme, weights=weights)
        forward = jax.jit(lambda g, o=objective: o(g)[0])
        entry, curves = {}, {}

        def metrics(gains, problem=problem):
            tr = dajax.rollout(problem[0], gains, problem[1], problem[2])
            return dajax.trajectory_metrics(tr, problem[1].w_d)

        entry["preset_metrics"] = metrics(start)
        for method in [m for m in (*GRADIENT, *BLACK_BOX) if m not in args.methods and previous]:
            entry[method] = previous[name][method]
            curves[method] = tuple(previous[name]["curves"][method])
        for optimizer in [m for m in GRADIENT if m in args.methods]:
            result, paid, curve, t_forward = gradient_run(
                objective, start, named_optimizer(optimizer), forward
            )
            curves[optimizer] = curve
            entry[optimizer] = {
                "t_forward_s": t_forward,
                "initial_cost": result.initial_cost,
                "final_cost": result.final_cost,
                "steps": len(result.history["cost"]),
                "rollout_equivalents": paid,
                "message": result.message,
                "gains": result.gains.to_dict(),
                "tuned_metrics": metrics(result.gains),
            }
            print(f"{name}: {optimizer} {result.final_cost:.5g} in {paid:.0f} rollout-eq.")
        bounds = log_bounds(scheme)
        for method, seed, budget in (
            ("cma-es", 1, args.black_box_budget),
            ("optuna", 2, args.optuna_budget),
            ("random", 3, args.black_box_budget),
        ):
            if method not in args.methods:
                continue
            t0 = time.perf_counter()
            curves[method] = black_box(method, problem, bounds, budget, seed)
            entry[method] = {
                "final_cost": curves[method][1][-1],
                "evaluations": curves[method][0][-1],
                "seconds": time.perf_counter() - t0,
            }
            print(f"{name}: {method} {entry[method]['final_cost']:.5g} in {budget} evaluations")
        best_known = min(min(c[1]) for c in curves.values())
        target = 1.01 * best_known
        entry["best_known"] = best_known
        entry["to_within_1pct"] = {m: first_within(c, target) for m, c in curves.items()}
        entry["curves"] = {
            m: [list(map(float, c[0])), list(map(float, c[1]))] for m, c in curves.items()
        }
        for m in [m for m in GRADIENT if m in entry]:  # (what a user pays: the whole call)
            whole = entry[m]["rollout_equivalents"]
            entry[m]["whole_call_within_1pct"] = whole if entry[m]["final_cost"] <= target else None
        report["problems"][name] = entry
        write_json(out / "compare.json", report)
        save_figure(
            budget_figure({name: curves}, title="best cost against rollout-equivalents"),
            out / f"budget_{re.sub(r'[^a-z0-9]+', '_', name.lower()).strip('_')}.png",
        )


if __name__ == "__main__":
    main()
