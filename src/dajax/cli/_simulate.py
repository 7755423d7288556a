"""``dajax simulate``: the presets (or ``--gains``) on the cell, their metrics and figures."""

from __future__ import annotations

from ..app.checks import check_problem
from ..app.gains_files import load_gains
from ..app.runs import new_run_folder
from ..core.storage import fingerprint, gains_record, versions, write_json
from ..model.gains import DAMPING_CASES
from ..model.system import SCHEMES
from ..pictures.saving import save_figure
from ..pictures.trajectories import damping_comparison_figure, trajectory_figure
from ..simulation.integrator import divergence_verdict, pole_report
from ..simulation.metrics import UNITS as METRIC_UNITS
from ..simulation.metrics import trajectory_metrics
from ..simulation.rollouts import rollout
from ..tuning.costs import cost
from ._common import cases_title, problem_of, robust_note, write_animation
from ._options import CONFIG, MOTION_TIME, NO_ANIMATION, add_command
from ._timing import writing


def add_parser(subparsers) -> None:
    sim = add_command(
        subparsers,
        "simulate",
        "simulate the presets (the paper's cell, or --config's) and print their metrics",
    )
    sim.add_argument("--scheme", choices=SCHEMES, default="force_position", help="control scheme")
    sim.add_argument(
        "--case", choices=[*DAMPING_CASES, "all"], default="all", help="preset gains to simulate"
    )
    sim.add_argument("--horizon", type=float, default=3.0, help="simulated time [s]")
    sim.add_argument("--dt", type=float, default=1e-3, help="integration step [s]")
    sim.add_argument("--motion-time", **MOTION_TIME)
    sim.add_argument("--gains", metavar="JSON", help="simulate these gains instead of the presets")
    sim.add_argument(
        "--force", action="store_true", help="run --gains recorded for another scheme anyway"
    )
    sim.add_argument("--config", **CONFIG)
    sim.add_argument("--out", help="run folder for the plots (default runs/<name>)")
    sim.add_argument("--name", help="run name under runs/")
    sim.set_defaults(run=run)
    sim.add_argument("--no-animation", **NO_ANIMATION)


def run(args) -> int:
    problem = problem_of(args)
    check_problem(problem, "simulate")  # (a bad cell fails here, before a folder)
    robust_note(problem, "simulate")
    scheme = problem.one_scheme("simulate")
    scenario, system = problem.scenario, problem.system(scheme)
    if args.gains:
        own = fingerprint(system, scenario)
        cases = {"custom": load_gains(args.gains, scheme, args.force, own)}
    else:
        cases = {c: problem.preset(c, scheme) for c in problem.presets}
    folder = new_run_folder("simulate", args.out, args.name)
    print(
        f"dajax simulate: scheme={scheme} case={', '.join(cases)} horizon={scenario.horizon} s "
        f"dt={scenario.dt} s" + (f" cell={args.config}" if args.config else "")
    )
    trajectories, metrics = {}, {}
    for case, gains in cases.items():
        trajectories[case], metrics[case] = _simulated(problem, scheme, case, gains, folder)
    if len(trajectories) > 1:
        with writing():
            save_figure(
                damping_comparison_figure(trajectories, title=f"{scheme}: damping cases"),
                folder / "damping_comparison.png",
            )
    if not args.no_animation:
        write_animation(folder / "animation", system, trajectories, cases_title(scheme, cases))
    write_json(
        folder / "config.json",
        {
            "command": "simulate",
            "scheme": scheme,
            "float32": args.float32,
            "config_file": args.config,
            "cell": problem.cell.values,
            "system": system,
            "scenario": scenario,
            "weights": problem.weights,
            "versions": versions(),
        },
    )
    write_json(folder / "metrics.json", metrics)
    # (as tune's: one row per case, with the cost of the cell's weights)
    summary = [
        {
            "run": case,
            "cost": float(cost(tr, problem.weights, scenario.w_d)),
            "metrics": metrics[case],
        }
        for case, tr in trajectories.items()
    ]
    write_json(folder / "summary.json", summary)
    print(f"\nrun folder: {folder}")
    return 0


def _simulated(problem, scheme: str, case: str, gains, folder) -> tuple:
    """(trajectory, metrics) of one gain set, printed, with its figure and gains file."""
    scenario, system = problem.scenario, problem.system(scheme)
    tr = rollout(system, gains, scenario, scheme, key=problem.key)
    m = trajectory_metrics(tr, scenario.w_d)
    print(f"\n[{case}]")
    for name, value in m.items():
        shown = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"  {name:<19} {shown} {METRIC_UNITS.get(name, '')}")
    if m["diverged"]:  # (whose failure: the gains' or the integrator's)
        report = pole_report(system, gains, scenario, scheme)
        m["divergence_cause"] = divergence_verdict(report, scenario.dt)
        print(f"  diverged because {m['divergence_cause']}")
    with writing():
        save_figure(
            trajectory_figure(tr, title=f"{scheme}, {case} gains"),
            folder / f"trajectory_{case}.png",
        )
    write_json(folder / f"gains_{case}.json", gains_record(gains, scheme, system, scenario))
    return tr, m
