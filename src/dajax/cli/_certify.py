"""``dajax certify``: the stability certificate of gains: the presets, a tune run's tuned
gains, or a gains file."""

from __future__ import annotations

from pathlib import Path

from ..app.fields import RUN_DEFAULTS
from ..app.gains_files import load_gains, read_gains_file
from ..app.problem import Problem
from ..app.recorded import recorded_cell
from ..app.records import certificate_line, certificate_record
from ..app.runs import read_json
from ..model.gains import DAMPING_CASES
from ..model.system import SCHEMES
from ..tuning.certificates import certify
from ._common import problem_of
from ._options import CONFIG, add_command, add_scenario, positive


def add_parser(subparsers) -> None:
    cert_p = add_command(
        subparsers, "certify", "the stability certificate of gains: presets, a tune run or a file"
    )
    cert_p.add_argument(
        "path",
        nargs="?",
        metavar="RUN_OR_GAINS",
        help="a tune run folder (its tuned gains) or a gains JSON file (default: the presets)",
    )
    cert_p.add_argument(
        "--schemes", nargs="+", choices=SCHEMES, default=RUN_DEFAULTS["run.schemes"],
        help="schemes of the presets",
    )  # fmt: skip
    cert_p.add_argument("--poses", type=positive(int), default=5, help="frozen poses on the move")
    add_scenario(cert_p)
    cert_p.add_argument("--config", **CONFIG)
    cert_p.set_defaults(run=run)


def run(args) -> int:
    problem, targets = _targets(args)
    scenario = problem.scenario
    mode = (
        f"digital control, {scenario.control_period_steps} steps of {scenario.dt:g} s"
        if scenario.control_period_steps
        else "continuous control"
    )
    print(f"frozen poses along the {float(scenario.motion_time):g} s move, {mode}:")
    unstable = 0
    for label, scheme, gains in targets:
        c = certify(problem.system(scheme), gains, scenario, scheme, poses=args.poses)
        unstable += not c.stable
        print(certificate_line(label, certificate_record(c)))
    return 0 if unstable == 0 else 3


def _targets(args) -> tuple:
    """The problem and the (label, scheme, gains) to certify: the presets, a tune run's
    tuned gains (on its recorded cell) or a gains file (on the flags' cell, or --config's)."""
    if args.path is None:  # the presets
        problem = problem_of(args)
        targets = [
            (f"{scheme} {case} preset", scheme, problem.preset(case, scheme))
            for scheme in problem.schemes
            for case in DAMPING_CASES
        ]
    elif Path(args.path).is_dir():  # a tune run: its tuned gains, on its recorded cell
        folder = Path(args.path)
        config = read_json(folder / "config.json", "not a tune run folder", ("command",))
        if config["command"] != "tune":
            raise ValueError(f"{folder}: not a tune run (its command is {config['command']!r})")
        problem = Problem(recorded_cell(config, str(folder)))
        files = sorted(folder.glob("gains_*.json"))
        if not files:
            raise ValueError(f"{folder}: no gains_*.json (the run has not finished a tuning)")
        targets = []
        for f in files:
            label = f.stem.removeprefix("gains_")  # (<scheme>-<preset>)
            scheme = label.rsplit("-", 1)[0]
            targets.append((f"{label} tuned", scheme, load_gains(f, scheme)))
    else:  # a gains file, on the flags' cell (or --config's)
        problem = problem_of(args)
        data = read_gains_file(args.path)
        scheme = data.get("scheme") or problem.one_scheme("certify", "--schemes")
        targets = [(Path(args.path).name, scheme, load_gains(args.path, scheme))]
    return problem, targets
