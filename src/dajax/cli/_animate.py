"""``dajax animate``: a GIF (and an MP4, with ffmpeg) of the arms, of presets or of a run."""

from __future__ import annotations

from pathlib import Path

from ..app.gains_files import load_gains
from ..app.problem import Problem
from ..app.recorded import recorded_cell
from ..app.runs import read_json
from ..app.specs import SIMULATE_SPEC, TUNE_SPEC, check_config
from ..model.gains import DAMPING_CASES, paper_gains
from ..model.system import SCHEMES
from ..pictures.animation import FPS
from ..simulation.rollouts import rollout
from ._common import cases_title, problem_of, write_animation
from ._options import add_command, add_scenario, positive


def add_parser(subparsers) -> None:
    anim_p = add_command(
        subparsers, "animate", "write a GIF (and an MP4, with ffmpeg) of the arms moving"
    )
    anim_p.add_argument(
        "run_folder", nargs="?", metavar="RUN", help="a tune or simulate run: its final gains"
    )
    anim_p.add_argument(
        "--scheme", choices=SCHEMES, default="force_position", help="control scheme"
    )
    anim_p.add_argument("--preset", choices=DAMPING_CASES, default="critical", help="preset gains")
    anim_p.add_argument("--gains", metavar="JSON", help="also these gains, overlaid")
    anim_p.add_argument(
        "--force", action="store_true", help="run --gains recorded for another scheme anyway"
    )
    add_scenario(anim_p)
    anim_p.add_argument("--fps", type=positive(float), default=FPS, help="frames per second")
    anim_p.add_argument("--out", help="folder for the files (default RUN, or the current folder)")
    anim_p.set_defaults(run=run)


def run(args) -> int:
    if args.run_folder:
        out, (problem, jobs) = Path(args.out or args.run_folder), _run_animations(args)
    else:
        problem = problem_of(args)
        scenario = problem.scenario
        cases = {f"{args.preset} preset": paper_gains(args.preset, args.scheme)}
        name = f"animation_{args.scheme}-{args.preset}"
        if args.gains:
            cases[Path(args.gains).name] = load_gains(args.gains, args.scheme, args.force)
            name += f"-vs-{Path(args.gains).stem}"
        title = f"{args.scheme}: " + " vs ".join(cases)
        out, jobs = Path(args.out or "."), [(name, args.scheme, scenario, cases, title)]
    for name, scheme, scenario, cases, title in jobs:
        system = problem.system(scheme)
        trajectories = {
            label: rollout(system, g, scenario, scheme, key=problem.key)
            for label, g in cases.items()
        }
        for path in write_animation(out / name, system, trajectories, title, args.fps):
            print(path)
    return 0


def _run_animations(args) -> tuple:
    """The problem of the run folder ``args.run_folder`` and the (file stem, scheme,
    scenario, {label: gains}, title) of each animation that ``dajax tune`` or ``dajax
    simulate`` wrote into it, for its final gains."""
    folder = Path(args.run_folder)
    extra = sorted(
        args.given & {"--scheme", "--preset", "--gains", "--horizon", "--dt", "--motion-time"}
    )
    if extra:
        raise ValueError(
            f"{folder}: a run is animated with its own settings (its config.json); "
            f"drop {' '.join(extra)}"
        )
    path = folder / "config.json"
    if not path.is_file():
        raise ValueError(f"{folder}: not a run folder (no config.json)")
    config = read_json(path, "it is not a run folder dajax animate can read", ("command",))
    command = config["command"]
    if command == "tune":
        check_config(str(folder), config, TUNE_SPEC)
        problem = Problem(recorded_cell(config, str(folder)))
        jobs = _tune_animations(folder, config, problem)
    elif command == "simulate":
        check_config(str(folder), config, SIMULATE_SPEC)
        scheme = config["scheme"]
        order = {case: i for i, case in enumerate(DAMPING_CASES)}
        files = sorted(
            folder.glob("gains_*.json"), key=lambda p: (order.get(p.stem[6:], 3), p.name)
        )
        cases = {p.stem[6:]: load_gains(p, scheme) for p in files}
        problem = Problem(recorded_cell(config, str(folder)))
        jobs = [("animation", scheme, problem.scenario, cases, cases_title(scheme, cases))]
        jobs = jobs if cases else []
    else:
        raise ValueError(
            f"{folder}: dajax animate takes a tune or a simulate run; this one's config.json's "
            f"command is {command!r}"
        )
    if not jobs:
        raise ValueError(f"{folder}: the run has written no gains_*.json yet")
    return problem, jobs


def _tune_animations(folder: Path, config: dict, problem: Problem) -> list:
    """The animations of a tune run: each finished label's preset and tuned gains."""
    scenario = problem.scenario
    jobs = []
    for scheme in config["schemes"]:
        for case in config["presets"]:
            label = f"{scheme}-{case}"
            gains = folder / f"gains_{label}.json"
            if gains.exists():  # (an interrupted run has not finished every label)
                cases = {
                    f"{case} preset": problem.preset(case, scheme),
                    "tuned": load_gains(gains, scheme),
                }
                jobs.append((f"animation_{label}", scheme, scenario, cases, label))
    return jobs
