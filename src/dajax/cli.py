"""The ``dajax`` command line. Errors in the arguments print one line and exit with status 2."""

from __future__ import annotations

import argparse
import sys

from .gains import DAMPING_CASES
from .system import SCHEMES


def _simulate(args) -> int:
    from .gains import paper_gains
    from .metrics import trajectory_metrics
    from .scenario import paper_scenario
    from .simulation import rollout
    from .system import paper_system

    scenario = paper_scenario(horizon=args.horizon, dt=args.dt, motion_time=min(2.0, args.horizon))
    print(
        f"dajax simulate: scheme={args.scheme} case={args.case} horizon={scenario.horizon} s "
        f"dt={scenario.dt} s"
    )
    for case in DAMPING_CASES if args.case == "all" else [args.case]:
        tr = rollout(
            paper_system(args.scheme), paper_gains(case, args.scheme), scenario, args.scheme
        )
        m = trajectory_metrics(tr, scenario.w_d)
        print(f"\n[{case}]")
        for key, value in m.items():
            unit = {
                "tracking_rms": "m",
                "tracking_peak": "m",
                "orientation_peak": "rad",
                "force_rms": "N",
                "force_peak": "N",
                "moment_rms": "N m",
                "force_settling": "s",
                "torque_peak_a": "N m",
                "torque_peak_b": "N m",
            }.get(key, "")
            shown = f"{value:.6g}" if isinstance(value, float) else str(value)
            print(f"  {key:<17} {shown} {unit}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dajax", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="simulate the paper's presets and print their metrics")
    sim.add_argument("--scheme", choices=SCHEMES, default="force_position")
    sim.add_argument("--case", choices=[*DAMPING_CASES, "all"], default="all")
    sim.add_argument("--horizon", type=float, default=3.0, help="simulated time [s]")
    sim.add_argument("--dt", type=float, default=1e-3, help="integration step [s]")
    sim.set_defaults(run=_simulate)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except ValueError as err:
        print(f"dajax {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
