"""``dajax sweep``: the cost over a grid of the follower's (omega, zeta), as a heatmap; in
one process or in a multi-process job, resumable chunk by chunk."""

from __future__ import annotations

import sys

import jax
import numpy as np

from ..app.checks import check_problem
from ..app.fields import FIELDS, RUN_DEFAULTS
from ..app.runs import job_run, load_run_checkpoint, resuming, same_in_every_process
from ..app.specs import SWEEP_SPEC
from ..core.jobs import is_lead
from ..core.storage import save_checkpoint, write_json
from ..model.gains import LEADER_PRESET
from ..model.system import SCHEMES
from ..pictures.saving import save_figure
from ..pictures.sweep_maps import sweep_heatmap
from ..simulation.integrator import pole_report
from ..tuning.sweeping import SweepCheckpoint, best_cell, damping_grid, sweep
from ._common import problem_of, resumed, robust_note, started
from ._options import add_command, add_run_options, positive
from ._timing import writing


def add_parser(subparsers) -> None:
    sweep_p = add_command(
        subparsers, "sweep", "sweep the follower's (omega, zeta) and draw a heatmap"
    )
    add_run_options(sweep_p)
    sweep_p.add_argument(
        "--scheme", choices=SCHEMES, default="force_position", help="control scheme"
    )
    for name in ("omega_min", "omega_max", "zeta_min", "zeta_max", "n_omega", "n_zeta"):
        field = FIELDS[f"sweep.{name}"]  # (its type, default and meaning: the cell's)
        unit = f" [{field.units[0]}]" if field.units not in (None, ("1",)) else ""
        sweep_p.add_argument(
            f"--{name.replace('_', '-')}",
            type=positive(int if field.units is None else float),
            default=RUN_DEFAULTS[f"sweep.{name}"],
            help=field.comment + unit,
        )
    sweep_p.add_argument(
        "--chunk-size",
        type=positive(int),
        default=RUN_DEFAULTS["sweep.chunk_size"],
        help="gain sets per compiled call",
    )
    _add_job_options(sweep_p)
    sweep_p.set_defaults(run=run)


def _add_job_options(sweep_p) -> None:
    job = sweep_p.add_argument_group(
        "multi-process job (one dajax sweep per process, the same command in each; process 0 "
        "writes the run folder, which every process must see)"
    )
    for flag, variable, kind, meaning in (
        ("--coordinator", "DAJAX_COORDINATOR", str, "process 0's HOST:PORT"),
        ("--num-processes", "DAJAX_NUM_PROCESSES", int, "the job's number of processes"),
        ("--process-id", "DAJAX_PROCESS_ID", int, "this process's number, 0 to N - 1"),
    ):
        job.add_argument(
            flag,
            type=kind,
            metavar=flag[2:].split("-")[-1].upper(),
            help=f"{meaning} (default: ${variable}, else JAX's detection with --detect-job)",
        )
    job.add_argument(
        "--detect-job",
        action="store_true",
        help="join the job JAX detects from its cluster's environment (Slurm, Open MPI, ...)",
    )


def _run_folder(args) -> tuple:
    """(folder, config, problem) of a new sweep, or of the one named by ``--resume``."""
    if args.resume:
        return resumed(args, "sweep", SWEEP_SPEC)
    problem = problem_of(args)
    check_problem(problem, "sweep")  # (a bad cell fails here, before a folder)
    robust_note(problem, "sweep")
    scheme = problem.one_scheme("sweep")
    grid = {
        name: np.geomspace(*(problem.get(f"sweep.{name}_{end}") for end in ("min", "max")), n)
        for name, n in (
            ("omega", problem.get("sweep.n_omega")),
            ("zeta", problem.get("sweep.n_zeta")),
        )
    }
    settings = {
        "scheme": scheme,
        **grid,
        "chunk_size": problem.get("sweep.chunk_size"),
        "system": problem.system(scheme),
    }
    return started(args, "sweep", problem, settings)


def run(args) -> int:
    folder, config, problem = job_run(
        lambda: _run_folder(args), on_folder=lambda f: setattr(args, "folder", f)
    )
    scheme = config["scheme"]
    scenario, system = problem.scenario, problem.system(scheme)
    omega, zeta = (np.asarray(config[k], dtype=float) for k in ("omega", "zeta"))
    gains, _ = damping_grid(
        *([v] for v in LEADER_PRESET), omega, zeta, scheme=scheme, K_pp=system.K_pp
    )
    checkpoint = folder / "checkpoint.npz"
    restart = "delete it to restart the sweep"
    resume = _resume(checkpoint, restart)
    said = resume is None or not is_lead()  # (the resumed count: once the sweep took it)

    def on_chunk(ck):
        nonlocal said
        if not said:
            done, n = resume.done, gains.K_pb.shape[0]
            print(f"resumed: {done} of {n} gain sets were already done", file=sys.stderr)
            said = True
        if is_lead():
            save_checkpoint(checkpoint, ck)

    result = resuming(checkpoint, restart, sweep)(
        system,
        gains,
        scenario,
        scheme,
        weights=problem.weights,
        key=problem.key,
        chunk_size=config["chunk_size"],
        progress=not args.quiet,
        resume=resume,
        on_chunk=on_chunk,
    )
    if not is_lead():  # (process 0 writes the results; this process computed its part)
        return 0
    _write_results(folder, scheme, problem, gains, omega, zeta, result)
    print(f"run folder: {folder}")
    return 0


def _resume(checkpoint, restart: str):
    """The sweep's checkpoint, or None; every process of a job checks that all read the
    same one, and raises the same error if it is corrupt."""
    try:
        resume = load_run_checkpoint(checkpoint, SweepCheckpoint, restart)
        seen = "none" if resume is None else f"{resume.done} {resume.problem}"
    except ValueError as err:  # (raised below, by every process alike)
        resume, seen = err, f"error: {err}"
    same_in_every_process(str(checkpoint), seen)
    if isinstance(resume, ValueError):
        raise resume
    return resume


def _write_results(folder, scheme, problem, gains, omega, zeta, result) -> None:
    """sweep.json and heatmap.png of a finished sweep, and the lines on its best cell."""
    scenario, system = problem.scenario, problem.system(scheme)
    shape = (omega.size, zeta.size)
    cost = result.cost.reshape(shape)
    diverged = result.diverged.reshape(shape)
    # Which divergences are the integrator's (RK4 at dt), not the gains'.
    reports = jax.vmap(lambda g: pole_report(system, g, scenario, scheme))(gains)
    integrator = np.asarray(reports.integrator_limited).reshape(shape)
    unstable = np.asarray(reports.unstable).reshape(shape)
    best = best_cell(cost, ("omega_f", "zeta_f"), diverged)
    i, j = best.index
    write_json(
        folder / "sweep.json",
        {
            "omega": omega,
            "zeta": zeta,
            "cost": cost,
            "diverged": diverged,
            "integrator_limited": integrator,
            "unstable_at_start": unstable,
            "terms": {k: v.reshape(shape) for k, v in result.terms.items()},
            "best": {
                "omega_f": omega[i],
                "zeta_f": zeta[j],
                "cost": cost[i, j],
                "on_edge": list(best.edges),
            },
        },
    )
    control = diverged & ~integrator  # (the stability boundary is the gains')
    title = f"{scheme}: cost over the follower's (omega, zeta)"
    if best.edges:
        title += f"\nbest cell on the grid's edge ({', '.join(best.edges)})"
    with writing():
        fig = sweep_heatmap(
            omega,
            zeta,
            cost,
            diverged=diverged,
            boundary=control if control.any() and not control.all() else None,
            integrator=integrator & diverged,
            title=title,
        )
        save_figure(fig, folder / "heatmap.png")
    print(
        f"best: omega_f = {omega[i]:.4g} rad/s, zeta_f = {zeta[j]:.4g}, cost = {cost[i, j]:.4g}; "
        f"{int(diverged.sum())} of {diverged.size} diverged"
    )
    if (integrator & diverged).any():
        print(
            f"note: {int((integrator & diverged).sum())} of the diverged gain sets have a "
            f"mode RK4 cannot integrate at dt = {scenario.dt:g} s (crossed on the heatmap): "
            "the integrator's limit, not the gains'; by the poles at the start, a shorter --dt would not diverge there"
        )
    if best.note:
        print(f"note: {best.note} (--omega-min/--omega-max, --zeta-min/--zeta-max)")
