"""``dajax config``: write the paper's cell file, or check one."""

from __future__ import annotations

import sys

from ..app.checks import check_problem
from ..app.problem import Problem
from ..app.template import paper_cell_toml
from ..model.system import SCHEMES
from ._options import add_command


def add_parser(subparsers) -> None:
    cfg_p = add_command(subparsers, "config", "write the paper's cell file, or check one")
    what = cfg_p.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--paper", action="store_true", help="print the paper's cell as a commented TOML file"
    )
    what.add_argument("--check", metavar="TOML", help="read a cell file and print what it sets")
    cfg_p.add_argument(
        "--scheme",
        choices=SCHEMES,
        help="write K_pp and run.schemes of this scheme (default: neither, so that each "
        "command uses the paper's for its schemes)",
    )
    cfg_p.set_defaults(run=run)


def run(args) -> int:
    if args.paper:
        sys.stdout.write(paper_cell_toml(args.scheme))
        return 0
    if args.scheme is not None:
        raise ValueError("--scheme goes with --paper; --check checks the file's own schemes")
    problem = Problem.from_file(args.check)
    # (what each command would refuse before its run folder, for every scheme it lists)
    for command in ("tune", "sweep"):
        check_problem(problem, command, problem.schemes)
    print(f"{args.check}: a valid cell file for tune, sweep and simulate; it sets (SI units):")
    cell = problem.cell
    for name, value in cell.values.items():
        print(f"  {name} = {value}   ({cell.where(name)})")
    return 0
