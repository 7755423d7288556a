"""What a problem must pass for a command before its run folder is made: objects that build,
poses in reach, settings that go together, and work that fits in memory."""

from __future__ import annotations

from ..simulation.rollouts import _physical_memory, check_trajectory_memory
from ..simulation.start_state import check_start
from ..tuning.certificates import certify
from .problem import Problem


def check_problem(problem: Problem, command: str, schemes=None) -> None:
    """What a problem must pass for ``command`` ("simulate", "tune" or "sweep") before a run
    folder is made, beyond its keys' own checks: its objects build, and its start and end
    poses are in reach for each scheme it runs; for tune, robust LM needs the mean risk and
    the work must fit in memory; for sweep, the grid's ranges are the right way up and fit."""
    cell = problem.cell
    if schemes is None:
        schemes = problem.schemes if command == "tune" else [problem.one_scheme(command)]
    scenario, _ = problem.scenario, problem.weights
    for scheme in schemes:
        try:
            check_start(problem.system(scheme), scenario)
        except ValueError as err:
            name = "scenario.x_end" if "end pose" in str(err) else "scenario.x_start"
            raise ValueError(
                f"{cell.where(name)}: {err}" if name in cell.values else str(err)
            ) from None
    if command in ("simulate", "tune"):  # (they keep trajectories)
        check_trajectory_memory(scenario)
    if command == "tune" and cell.robust:
        _check_robust_tuning(problem)
    if command == "sweep":
        _check_sweep(problem)


def _check_robust_tuning(problem: Problem) -> None:
    cell, scenario = problem.cell, problem.scenario
    if cell.get("run.optimizer") == "lm" and cell.get("robust.risk") != "mean":
        raise ValueError(
            f"{cell.where('run.optimizer')}: optimizer lm needs a sum of squares, and the "
            f"{cell.get('robust.risk')} risk over plants ({cell.where('robust.risk')}) is "
            'not one; use risk = "mean", or the lbfgs or adam optimizer'
        )
    plants = cell.get("robust.plants")
    check_fits(  # (reverse mode keeps each plant's 12 states at every step)
        plants * (scenario.n_steps + 1) * 12 * 8.0,
        f"robust tuning over {plants} plants ({cell.where('robust.plants')}) for "
        f"{scenario.n_steps} steps",
        "use fewer plants or a shorter horizon",
    )


def _check_sweep(problem: Problem) -> None:
    cell = problem.cell
    for name in ("omega", "zeta"):
        low, high = (cell.said(f"sweep.{name}_{end}") for end in ("min", "max"))
        if cell.get(f"sweep.{name}_min") > cell.get(f"sweep.{name}_max"):
            raise ValueError(f"{low} is above {high}")
    n_sets = cell.get("sweep.n_omega") * cell.get("sweep.n_zeta")
    check_fits(  # (12 gains and the cost, 8 bytes each, per set)
        n_sets * 13 * 8.0,
        f"a sweep of {n_sets:.4g} gain sets ({cell.said('sweep.n_omega')} by "
        f"{cell.said('sweep.n_zeta')})",
        "use a coarser grid",
    )


def check_fits(need: float, what: str, hint: str) -> None:
    """Refuse, before a run folder is made, work whose arrays alone (``need`` bytes, a lower
    bound) exceed this machine's memory."""
    memory = _physical_memory()
    if memory is not None and need > memory:
        raise ValueError(
            f"{what} needs at least {need / 2**30:.3g} GiB, more than this machine's "
            f"{memory / 2**30:.3g} GiB; {hint}"
        )


def check_starts_keep(margin, problem: Problem) -> None:
    """Refuse ``--require-stable margin`` up front, before any tuning, naming each preset
    start of the run that does not have it on the cell's system."""
    if margin is None:
        return
    short = []
    for scheme in problem.schemes:
        system = problem.system(scheme)
        for case in problem.presets:
            c = certify(system, problem.preset(case, scheme), problem.scenario, scheme)
            if not c.keeps(margin):
                short.append(f"{scheme} {case} ({c.margin:+.3f})")
    if short:
        raise ValueError(
            f"--require-stable {margin:g}: these starts have less margin: {', '.join(short)}; "
            "choose the presets with --preset (dajax certify prints their margins), or ask for less"
        )
