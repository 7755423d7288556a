"""``dajax figures``: regenerate every figure the docs show."""

from __future__ import annotations

from ..pictures.figures import make_figures
from ._options import add_command, positive


def add_parser(subparsers) -> None:
    fig_p = add_command(subparsers, "figures", "regenerate every figure the docs show")
    fig_p.add_argument("--out", default="docs/figures", help="folder for the PNGs")
    fig_p.add_argument("--tune-steps", type=positive(int), default=20, help="L-BFGS steps")
    fig_p.add_argument("--quiet", action="store_true", help="no progress bars")
    fig_p.set_defaults(run=run)


def run(args) -> int:
    for path in make_figures(args.out, tune_steps=args.tune_steps, progress=not args.quiet):
        print(path)
    return 0
