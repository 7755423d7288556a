"""``dajax tune``: tune the gains from the paper's presets, for each scheme and preset of
the cell, into a run folder that a stopped run resumes from."""

from __future__ import annotations

from ..app.checks import check_problem, check_starts_keep
from ..app.fields import RUN_DEFAULTS
from ..app.gains_files import load_gains
from ..app.records import (
    RESULT_KEYS,
    certificate_line,
    certificate_record,
    gradient_line,
    gradient_record,
)
from ..app.runs import load_run_checkpoint, read_json, resuming
from ..app.specs import TUNE_SPEC
from ..core.storage import gains_record, save_checkpoint, write_history_csv, write_json
from ..model.gains import DAMPING_CASES, Gains, implied_damping
from ..model.system import SCHEMES
from ..pictures.saving import save_figure
from ..pictures.trajectories import before_after_figure
from ..pictures.tuning_figures import tuning_history_figure
from ..simulation.metrics import trajectory_metrics
from ..simulation.rollouts import rollout
from ..tuning.checkpoints import TuneCheckpoint
from ..tuning.costs import TERMS
from ..tuning.gradient_quality import gradient_check
from ..tuning.optimizers import named_optimizer
from ..tuning.tuner import tune
from ._common import problem_of, resumed, started, write_animation
from ._options import (
    NO_ANIMATION,
    add_command,
    add_run_options,
    add_tuner_options,
    margin,
    positive,
)
from ._timing import writing


def add_parser(subparsers) -> None:
    tune_p = add_command(subparsers, "tune", "tune the gains from the paper's presets")
    add_run_options(tune_p)
    tune_p.add_argument(
        "--schemes",
        nargs="+",
        choices=SCHEMES,
        default=RUN_DEFAULTS["run.schemes"],
        help="control schemes to tune",
    )
    tune_p.add_argument(
        "--preset", choices=[*DAMPING_CASES, "all"], default="all", help="preset to start from"
    )
    tune_p.add_argument(
        "--grad-checkpoint",
        type=positive(int),
        metavar="STEPS",
        help="rematerialise the gradient in chunks of STEPS steps (long horizons; same result)",
    )
    tune_p.add_argument(
        "--require-stable",
        type=margin,
        metavar="MARGIN",
        help="refuse steps whose gains' stability certificate has a margin (least damping "
        "ratio) below MARGIN, in [0, 1): halve them, else stop",
    )
    tune_p.add_argument(
        "--check-gradients",
        action="store_true",
        help="compare reverse mode, forward mode and central differences of the cost at the "
        "start and at the result",
    )
    tune_p.add_argument("--no-animation", **NO_ANIMATION)
    tune_p.set_defaults(run=run)
    add_tuner_options(tune_p, "run")


def run(args) -> int:
    folder, config, problem = _run_folder(args)
    rows = []
    for scheme in problem.schemes:
        for case in problem.presets:
            rows.append(_tuned_row(args, problem, folder, config, scheme, case))
    _print_table(rows)
    write_json(folder / "summary.json", rows)
    _print_checks(rows)
    _print_gains(rows, folder, problem)
    print(f"\nrun folder: {folder}")
    return 0


def _run_folder(args) -> tuple:
    """(folder, config, problem) of a new run, or of the run named by ``--resume``."""
    if args.resume:
        return resumed(args, "tune", TUNE_SPEC)
    problem = problem_of(args)
    check_problem(problem, "tune")  # (a bad cell fails here, before a folder)
    check_starts_keep(args.require_stable, problem)  # (and so does this)
    schemes = problem.schemes
    settings = {
        "schemes": schemes,
        "presets": problem.presets,
        "steps": problem.get("run.steps"),
        "optimizer": problem.get("run.optimizer"),
        "grad_checkpoint": problem.grad_checkpoint,
        "require_stable": args.require_stable,
        "check_gradients": args.check_gradients,
        "systems": {s: problem.system(s) for s in schemes},
        "robust": problem.robust,
    }
    return started(args, "tune", problem, settings)


def _run_tuner(problem, objective, start, *, checkpoint, restart, resume, config, progress):
    """The one call of [`tune`][dajax.tune] of ``dajax tune``: ``objective`` from ``start``,
    with the cell's steps and optimizer, checkpointing after every step."""
    return resuming(checkpoint, restart, tune)(
        objective,
        start,
        steps=int(problem.get("run.steps")),
        optimizer=named_optimizer(problem.get("run.optimizer")),
        progress=progress,
        resume=resume,
        on_step=lambda ck: save_checkpoint(checkpoint, ck),
        require_stable=config.get("require_stable"),
    )


def _tuned_row(args, problem, folder, config: dict, scheme: str, case: str) -> dict:
    """The result row of one label (scheme and preset): read back if a stopped run finished
    it, else tuned (from its checkpoint, if any) and its files written."""
    label = f"{scheme}-{case}"
    done = folder / f"result_{label}.json"
    if done.exists():  # finished before an interruption
        return read_json(done, f"delete it to redo {label}", RESULT_KEYS)
    checkpoint = folder / f"checkpoint_{label}.npz"
    restart = f"delete it to restart {label} from its preset"
    resume = load_run_checkpoint(checkpoint, TuneCheckpoint, restart)
    start = problem.preset(case, scheme)
    objective = problem.objective(scheme)
    result = _run_tuner(
        problem,
        objective,
        start,
        checkpoint=checkpoint,
        restart=restart,
        resume=resume,
        config=config,
        progress=False if args.quiet else f"tune {label}",
    )
    system, scenario = problem.system(scheme), problem.scenario
    write_json(folder / f"gains_{label}.json", gains_record(result.gains, scheme, system, scenario))
    write_history_csv(folder / f"history_{label}.csv", result.history)
    tuned = Gains.from_dict(result.gains.to_dict())
    before = rollout(system, start, scenario, scheme, key=problem.key)
    after = rollout(system, tuned, scenario, scheme, key=problem.key)
    _write_pictures(args, folder, label, case, system, result, before, after)
    row = {
        "run": label,
        "initial_cost": result.initial_cost,
        "final_cost": result.final_cost,
        "before": trajectory_metrics(before, scenario.w_d),
        "after": trajectory_metrics(after, scenario.w_d),
        "message": result.message,
        "certificate": certificate_record(result.certificate),
    }
    if config.get("check_gradients"):
        row["gradient_check"] = {
            where: gradient_record(gradient_check(objective, g, warn=False))
            for where, g in (("start", start), ("result", result.gains))
        }
    if problem.robust:
        row["plants"] = {
            name: problem.on_plants(scheme, g) for name, g in (("before", start), ("after", tuned))
        }
    write_json(done, row)
    return row


@writing()
def _write_pictures(args, folder, label, case, system, result, before, after) -> None:
    """The before/after and history figures of a label, and its animation."""
    save_figure(
        before_after_figure(before, after, title=label),
        folder / f"before_after_{label}.png",
    )
    save_figure(
        tuning_history_figure({k: result.history[k] for k in ("cost", *TERMS)}, title=label),
        folder / f"history_{label}.png",
    )
    if not args.no_animation:
        labels = (f"{case} preset", "tuned")
        write_animation(
            folder / f"animation_{label}", system, dict(zip(labels, (before, after))), label
        )


def _print_table(rows: list) -> None:
    """The before -> after table of every label, and of the plants of a robust run."""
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
    for r in rows:
        if "plants" in r:
            pb, pa = r["plants"]["before"], r["plants"]["after"]
            print(
                f"{r['run']} on {len(pa['cost'])} plants: mean cost {pb['mean']:.4g} -> "
                f"{pa['mean']:.4g}, p90 {pb['p90']:.4g} -> {pa['p90']:.4g}, diverged "
                f"{pb['diverged_fraction']:.0%} -> {pa['diverged_fraction']:.0%}"
            )


def _print_checks(rows: list) -> None:
    """The stability certificates and gradient checks the rows recorded."""
    certified = [r for r in rows if r.get("certificate")]
    if certified:
        print("\nstability certificates of the tuned gains (frozen poses along the move):")
        for r in certified:
            print(certificate_line(r["run"], r["certificate"]))
    checked = [r for r in rows if r.get("gradient_check")]
    if checked:
        print("\ngradient checks (reverse, forward mode and central differences of the cost):")
        for r in checked:
            for where, check in r["gradient_check"].items():
                print(f"{r['run']} at the {where}: {gradient_line(check)}")


def _print_gains(rows: list, folder, problem) -> None:
    """The tuned gains of each label, and the (omega, zeta) they imply."""
    print("\ntuned gains per joint (1, 2, 3), and the omega [rad/s] and zeta they imply:")
    for r in rows:
        scheme = r["run"].rsplit("-", 1)[0]
        gains = load_gains(folder / f"gains_{r['run']}.json", scheme)
        d = implied_damping(gains, scheme, problem.system(scheme).K_pp)
        print(f"{r['run']}")
        print("  " + "   ".join(f"{k} {_row3(v)}" for k, v in gains.to_dict().items()))
        for loop in ("leader", "follower"):
            omega, zeta = _row3(d[f"{loop}_omega"]), _row3(d[f"{loop}_zeta"])
            print(f"  {loop:<8} omega {omega}   zeta {zeta}")


def _row3(values) -> str:
    return " ".join(f"{float(v):.4g}" for v in values)
