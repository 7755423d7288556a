"""The ``dajax`` command line. Errors in the arguments print one line and exit with status 2."""

from __future__ import annotations

import argparse
import sys

from .gains import DAMPING_CASES
from .system import SCHEMES

_UNITS = {
    "tracking_rms": "m",
    "tracking_peak": "m",
    "orientation_peak": "rad",
    "force_rms": "N",
    "force_peak": "N",
    "moment_rms": "N m",
    "force_settling": "s",
    "torque_peak_a": "N m",
    "torque_peak_b": "N m",
}


def _load_gains(path):
    """Gains from a JSON file written by ``dajax tune`` (``Gains.to_dict`` layout)."""
    import json
    from pathlib import Path

    from .gains import Gains

    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ValueError(f"--gains {path}: no such file") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"--gains {path}: not JSON ({err})") from None
    return Gains.from_dict(data)


def _simulate(args) -> int:
    from .gains import paper_gains
    from .metrics import trajectory_metrics
    from .plot import damping_comparison_figure, save_figure, trajectory_figure
    from .runs import versions, write_json
    from .simulation import rollout
    from .system import paper_system

    scenario, system = _scenario(args), paper_system(args.scheme)
    folder = _run_folder(args, "simulate")
    print(
        f"dajax simulate: scheme={args.scheme} case={args.case} horizon={scenario.horizon} s "
        f"dt={scenario.dt} s"
    )
    trajectories, metrics = {}, {}
    if args.gains:
        cases = {"custom": _load_gains(args.gains)}
    else:
        cases = {
            c: paper_gains(c, args.scheme)
            for c in (DAMPING_CASES if args.case == "all" else [args.case])
        }
    for case, gains in cases.items():
        tr = trajectories[case] = rollout(system, gains, scenario, args.scheme)
        m = metrics[case] = trajectory_metrics(tr, scenario.w_d)
        print(f"\n[{case}]")
        for key, value in m.items():
            shown = f"{value:.6g}" if isinstance(value, float) else str(value)
            print(f"  {key:<17} {shown} {_UNITS.get(key, '')}")
        save_figure(
            trajectory_figure(tr, title=f"{args.scheme}, {case} gains"),
            folder / f"trajectory_{case}.png",
        )
        write_json(folder / f"gains_{case}.json", gains.to_dict())
    if len(trajectories) > 1:
        save_figure(
            damping_comparison_figure(trajectories, title=f"{args.scheme}: damping cases"),
            folder / "damping_comparison.png",
        )
    write_json(
        folder / "config.json",
        {
            "command": "simulate",
            "scheme": args.scheme,
            "system": system,
            "scenario": scenario,
            "versions": versions(),
        },
    )
    write_json(folder / "metrics.json", metrics)
    print(f"\nrun folder: {folder}")
    return 0


def _figures(args) -> int:
    from .figures import make_figures

    for path in make_figures(args.out, tune_steps=args.tune_steps, progress=not args.quiet):
        print(path)
    return 0


def _scenario(args):
    from .scenario import paper_scenario

    return paper_scenario(horizon=args.horizon, dt=args.dt, motion_time=min(2.0, args.horizon))


def _run_folder(args, command: str):
    from pathlib import Path

    if args.out:
        return Path(args.out)
    import time

    return Path("runs") / (args.name or f"{command}-{time.strftime('%Y%m%d-%H%M%S')}")


def _tune_config(args) -> tuple:
    """(folder, config) of a new run, or of the run named by ``--resume``."""
    import json
    from pathlib import Path

    from .runs import versions, write_json

    if args.resume:
        folder = Path(args.resume)
        try:
            config = json.loads((folder / "config.json").read_text())
            keys = {"schemes", "presets", "steps", "optimizer", "horizon", "dt"}
            if not isinstance(config, dict) or not keys <= set(config):
                raise ValueError(f"missing {sorted(keys - set(config))}")
        except FileNotFoundError:
            raise ValueError(f"--resume {folder}: not a tune run folder (no config.json)") from None
        except (ValueError, TypeError) as err:
            raise ValueError(f"--resume {folder}: corrupt config.json ({err})") from None
        return folder, config
    from .cost import CostWeights
    from .system import paper_system

    folder = _run_folder(args, "tune")
    config = {
        "command": "tune",
        "schemes": args.schemes,
        "presets": list(DAMPING_CASES) if args.preset == "all" else [args.preset],
        "steps": args.steps,
        "optimizer": args.optimizer,
        "grad_checkpoint": args.grad_checkpoint,
        "horizon": args.horizon,
        "dt": args.dt,
        "scenario": _scenario(args),
        "weights": CostWeights(),
        "systems": {s: paper_system(s) for s in args.schemes},
        "versions": versions(),
    }
    write_json(folder / "config.json", config)
    return folder, config


def _tune(args) -> int:
    import json

    from .cost import TERMS, CostWeights
    from .gains import Gains, paper_gains
    from .metrics import trajectory_metrics
    from .plot import before_after_figure, save_figure, tuning_history_figure
    from .runs import load_checkpoint, save_checkpoint, write_history_csv, write_json
    from .scenario import paper_scenario
    from .simulation import rollout
    from .system import paper_system
    from .tune import tune

    folder, config = _tune_config(args)
    horizon = float(config["horizon"])
    scenario = paper_scenario(
        horizon=horizon, dt=float(config["dt"]), motion_time=min(2.0, horizon)
    )
    weights = CostWeights()
    rows = []
    for scheme in config["schemes"]:
        system = paper_system(scheme)
        for case in config["presets"]:
            label = f"{scheme}-{case}"
            done = folder / f"result_{label}.json"
            if done.exists():  # finished before an interruption
                rows.append(json.loads(done.read_text()))
                continue
            checkpoint = folder / f"checkpoint_{label}.pkl"
            resume = load_checkpoint(checkpoint) if checkpoint.exists() else None
            start = paper_gains(case, scheme)
            result = tune(
                system,
                scenario,
                start,
                scheme,
                weights=weights,
                steps=int(config["steps"]),
                optimizer=config["optimizer"],
                progress=not args.quiet,
                resume=resume,
                grad_checkpoint=config.get("grad_checkpoint"),
                on_step=lambda ck, path=checkpoint: save_checkpoint(path, ck),
            )
            write_json(folder / f"gains_{label}.json", result.gains.to_dict())
            write_history_csv(folder / f"history_{label}.csv", result.history)
            before = rollout(system, start, scenario, scheme)
            after = rollout(system, Gains.from_dict(result.gains.to_dict()), scenario, scheme)
            save_figure(
                before_after_figure(before, after, title=label),
                folder / f"before_after_{label}.png",
            )
            save_figure(
                tuning_history_figure(
                    {k: result.history[k] for k in ("cost", *TERMS)}, title=label
                ),
                folder / f"history_{label}.png",
            )
            row = {
                "run": label,
                "initial_cost": result.initial_cost,
                "final_cost": result.final_cost,
                "before": trajectory_metrics(before, scenario.w_d),
                "after": trajectory_metrics(after, scenario.w_d),
                "message": result.message,
            }
            write_json(done, row)
            rows.append(row)
    print(
        f"\n{'run':<32} {'cost':>21} {'tracking RMS [mm]':>21} {'force RMS [N]':>19} "
        f"{'settling [s]':>17}"
    )
    for r in rows:
        mb, ma = r["before"], r["after"]
        print(
            f"{r['run']:<32} {r['initial_cost']:>9.4g} -> {r['final_cost']:<9.4g} "
            f"{1e3 * mb['tracking_rms']:>9.3g} -> {1e3 * ma['tracking_rms']:<9.3g} "
            f"{mb['force_rms']:>8.3g} -> {ma['force_rms']:<8.3g} "
            f"{mb['force_settling']:>6.3g} -> {ma['force_settling']:<6.3g}"
        )
    write_json(folder / "summary.json", rows)
    print(f"\nrun folder: {folder}")
    return 0


def _sweep(args) -> int:
    import numpy as np

    from .cost import CostWeights
    from .plot import save_figure, sweep_heatmap
    from .runs import versions, write_json
    from .sweep import damping_grid, sweep
    from .system import paper_system

    scenario = _scenario(args)
    omega = np.geomspace(args.omega_min, args.omega_max, args.n_omega)
    zeta = np.geomspace(args.zeta_min, args.zeta_max, args.n_zeta)
    gains, _ = damping_grid([10.0], [1.0], omega, zeta, scheme=args.scheme)
    folder = _run_folder(args, "sweep")
    write_json(
        folder / "config.json",
        {
            "command": "sweep",
            "scheme": args.scheme,
            "system": paper_system(args.scheme),
            "weights": CostWeights(),
            "omega": omega,
            "zeta": zeta,
            "scenario": scenario,
            "versions": versions(),
        },
    )
    result = sweep(
        paper_system(args.scheme),
        scenario,
        gains,
        args.scheme,
        chunk_size=args.chunk_size,
        progress=not args.quiet,
    )
    shape = (omega.size, zeta.size)
    cost = result.cost.reshape(shape)
    diverged = result.diverged.reshape(shape)
    write_json(
        folder / "sweep.json",
        {
            "omega": omega,
            "zeta": zeta,
            "cost": cost,
            "diverged": diverged,
            "terms": {k: v.reshape(shape) for k, v in result.terms.items()},
        },
    )
    fig = sweep_heatmap(
        omega,
        zeta,
        cost,
        diverged=diverged,
        boundary=diverged if diverged.any() and not diverged.all() else None,
        title=f"{args.scheme}: cost over the follower's (omega, zeta)",
    )
    save_figure(fig, folder / "heatmap.png")
    i, j = np.unravel_index(np.argmin(cost), shape)
    print(
        f"best: omega_f = {omega[i]:.4g} rad/s, zeta_f = {zeta[j]:.4g}, cost = {cost[i, j]:.4g}; "
        f"{int(diverged.sum())} of {diverged.size} diverged"
    )
    print(f"run folder: {folder}")
    return 0


def _positive(kind):
    def parse(text):
        value = kind(text)
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return value

    return parse


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dajax", description=__doc__)
    parser.add_argument("--float32", action="store_true", help="run in float32 (default float64)")
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="simulate the paper's presets and print their metrics")
    sim.add_argument("--scheme", choices=SCHEMES, default="force_position")
    sim.add_argument("--case", choices=[*DAMPING_CASES, "all"], default="all")
    sim.add_argument("--horizon", type=float, default=3.0, help="simulated time [s]")
    sim.add_argument("--dt", type=float, default=1e-3, help="integration step [s]")
    sim.add_argument("--gains", metavar="JSON", help="simulate these gains instead of the presets")
    sim.add_argument("--out", help="run folder for the plots (default runs/<name>)")
    sim.add_argument("--name", help="run name under runs/")
    sim.set_defaults(run=_simulate)

    for name, help_ in (
        ("tune", "tune the gains from the paper's presets"),
        ("sweep", "sweep the follower's (omega, zeta) and draw a heatmap"),
    ):
        p = sub.add_parser(name, help=help_)
        p.add_argument("--horizon", type=_positive(float), default=3.0, help="simulated time [s]")
        p.add_argument("--dt", type=_positive(float), default=1e-3, help="integration step [s]")
        p.add_argument("--out", help="run folder (default runs/<name>)")
        p.add_argument("--name", help="run name under runs/")
        p.add_argument("--quiet", action="store_true", help="no progress bars")
    tune_p, sweep_p = sub.choices["tune"], sub.choices["sweep"]
    tune_p.add_argument(
        "--schemes", nargs="+", choices=SCHEMES, default=["force_position", "position_position"]
    )
    tune_p.add_argument("--preset", choices=[*DAMPING_CASES, "all"], default="all")
    tune_p.add_argument("--steps", type=_positive(int), default=30)
    tune_p.add_argument("--optimizer", choices=["lbfgs", "adam"], default="lbfgs")
    tune_p.add_argument("--resume", metavar="RUN", help="continue an interrupted run folder")
    tune_p.add_argument(
        "--grad-checkpoint",
        type=_positive(int),
        metavar="STEPS",
        help="rematerialise the gradient in chunks of STEPS steps (long horizons; same result)",
    )
    tune_p.set_defaults(run=_tune)
    sweep_p.add_argument("--scheme", choices=SCHEMES, default="force_position")
    sweep_p.add_argument("--omega-min", type=_positive(float), default=10.0)
    sweep_p.add_argument("--omega-max", type=_positive(float), default=300.0)
    sweep_p.add_argument("--zeta-min", type=_positive(float), default=0.1)
    sweep_p.add_argument("--zeta-max", type=_positive(float), default=5.0)
    sweep_p.add_argument("--n-omega", type=_positive(int), default=24)
    sweep_p.add_argument("--n-zeta", type=_positive(int), default=16)
    sweep_p.add_argument("--chunk-size", type=_positive(int), default=256)
    sweep_p.set_defaults(run=_sweep)
    fig_p = sub.add_parser("figures", help="regenerate every figure the README shows")
    fig_p.add_argument("--out", default="docs/figures", help="folder for the PNGs")
    fig_p.add_argument("--tune-steps", type=_positive(int), default=20, help="L-BFGS steps")
    fig_p.add_argument("--quiet", action="store_true", help="no progress bars")
    fig_p.set_defaults(run=_figures)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if not args.float32:
        import jax

        # The command line is an application: it picks float64 unless told otherwise.
        # (Importing the dajax package never changes JAX's configuration.)
        jax.config.update("jax_enable_x64", True)
    try:
        return args.run(args)
    except ValueError as err:
        print(f"dajax {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
