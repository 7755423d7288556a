"""What the commands share: the problem of a new run (the cell file and the flags over it),
a resumed or new run folder, and the animation a run writes."""

from __future__ import annotations

import sys
from pathlib import Path

from ..app.cell import Cell, read_cell
from ..app.problem import Problem
from ..app.recorded import recorded_cell
from ..app.runs import resume_run, start_run
from ..model.gains import DAMPING_CASES
from ..pictures.animation import FPS, animate, save_animation
from ._timing import writing


def _cases(case: str) -> list[str]:
    return list(DAMPING_CASES) if case == "all" else [case]


#: The flags that set a cell file's keys: flag -> (key, its value from the parsed args).
CELL_FLAGS = {
    "--horizon": ("scenario.horizon", lambda a: a.horizon),
    "--dt": ("scenario.dt", lambda a: a.dt),
    "--motion-time": ("scenario.motion_time", lambda a: a.motion_time),
    "--scheme": ("run.schemes", lambda a: [a.scheme]),
    "--schemes": ("run.schemes", lambda a: list(a.schemes)),
    "--case": ("run.presets", lambda a: _cases(a.case)),
    "--preset": ("run.presets", lambda a: _cases(a.preset)),
    "--steps": ("run.steps", lambda a: a.steps),
    "--optimizer": ("run.optimizer", lambda a: a.optimizer),
    "--grad-checkpoint": ("run.grad_checkpoint", lambda a: a.grad_checkpoint or 0),
    **{
        f"--{name.replace('_', '-')}": (f"sweep.{name}", lambda a, n=name: getattr(a, n))
        for name in ("omega_min", "omega_max", "n_omega", "zeta_min", "zeta_max", "n_zeta")
    },
    "--chunk-size": ("sweep.chunk_size", lambda a: a.chunk_size),
}

#: The flags of a multi-process job (they say where a process runs, not what it computes).
JOB_FLAGS = ("--coordinator", "--num-processes", "--process-id", "--detect-job")


def problem_of(args) -> Problem:
    """The ``Problem`` of a new run: ``--config``'s cell file (if
    given), with each flag the command has overriding it where given, and filling in where
    the file is silent. The one place a command reads its cell file."""
    cell = read_cell(args.config) if getattr(args, "config", None) is not None else Cell({}, {})
    values, origins = {}, {}
    for flag, (name, value) in CELL_FLAGS.items():
        if not hasattr(args, flag[2:].replace("-", "_")):
            continue  # (not an option of this command)
        if flag in args.given or name not in cell.values:
            values[name] = value(args)
            origins[name] = flag if flag in args.given else f"{flag}'s default"
    return Problem(cell.with_values(values, origins))


def robust_note(problem: Problem, command: str) -> None:
    """Say that ``simulate`` and ``sweep`` run the cell itself, not its [robust] plants."""
    if problem.cell.robust:
        print(
            f"dajax {command}: note: the cell's [robust] table is for dajax tune; "
            f"this {command} runs the cell itself",
            file=sys.stderr,
        )


def resumed(args, command: str, spec: dict) -> tuple:
    """(folder, config, problem) of ``--resume RUN``, with every setting ``spec`` names
    checked (``dajax.app.runs.resume_run``); the problem is the one the run recorded.
    Options besides ``--resume``, ``--quiet``, ``--no-animation``,
    ``--no-compilation-cache`` and a ``--float32`` that matches the run are refused: the settings come from its config.json."""
    folder = Path(args.resume)
    extra = sorted(
        args.given
        - {"--resume", "--quiet", "--float32", "--no-compilation-cache", "--no-animation"}
        - set(JOB_FLAGS)
    )
    if extra:
        raise ValueError(
            f"--resume {folder} takes the run's settings from its config.json; "
            f"drop {' '.join(extra)}"
        )
    config = resume_run(folder, command, spec, args.float32)
    args.folder = folder
    return folder, config, Problem(recorded_cell(config, f"--resume {folder}"))


def started(args, command: str, problem: Problem, settings: dict) -> tuple:
    """(folder, config, problem) of a new run, its folder made and its config.json written
    (``dajax.app.runs.start_run``)."""
    folder, config = start_run(
        command,
        problem,
        settings,
        out=args.out,
        name=args.name,
        float32=args.float32,
        config_file=args.config,
    )
    args.folder = folder
    return folder, config, problem


@writing()
def write_animation(stem: Path, system, trajectories: dict, title: str, fps=FPS) -> list[Path]:
    """Write the animation of ``trajectories`` (label -> Trajectory, overlaid) to
    ``stem``.gif, and to ``stem``.mp4 when ffmpeg is installed; returns the paths."""
    from matplotlib.animation import writers  # (matplotlib: imported when first needed)

    anim = animate(
        system, list(trajectories.values()), labels=list(trajectories), fps=fps, title=title
    )
    suffixes = (".gif", ".mp4") if writers.is_available("ffmpeg") else (".gif",)
    return [save_animation(anim, stem.with_name(stem.name + s)) for s in suffixes]


def cases_title(scheme: str, cases) -> str:
    """The title of ``dajax simulate``'s animation of ``cases`` (names of gain sets)."""
    return f"{scheme}: {', '.join(cases)} gains"
