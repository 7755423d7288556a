"""``dajax pareto``: the trade between tracking, force and effort, traced by re-tuning with
the traded weights scaled; resumable point by point."""

from __future__ import annotations

import sys

from ..app.checks import check_problem
from ..app.records import pareto_rows
from ..app.runs import read_json
from ..app.specs import PARETO_SPEC
from ..core.storage import write_json, write_rows_csv
from ..model.gains import DAMPING_CASES, Gains
from ..model.system import SCHEMES
from ..pictures.saving import save_figure
from ..pictures.tuning_figures import pareto_figure
from ..tuning.optimizers import named_optimizer
from ..tuning.pareto import DEFAULT_TRADES, TRADED_TERMS, pareto_front, preset_scores, trade_factors
from ._common import problem_of, resumed, robust_note, started
from ._options import add_command, add_run_options, add_tuner_options, positive
from ._timing import writing


def add_parser(subparsers) -> None:
    par_p = add_command(
        subparsers, "pareto", "trace the trade between tracking, force and effort by re-tuning"
    )
    add_run_options(par_p)
    par_p.add_argument("--scheme", choices=SCHEMES, default="force_position", help="control scheme")
    par_p.add_argument(
        "--preset",
        choices=DAMPING_CASES,
        default="critical",
        help="preset the first tuning starts from",
    )
    par_p.add_argument(
        "--trades",
        nargs="+",
        type=positive(float),
        metavar="T",
        help="factors on the traded weights; 1, the default weighting, is always added "
        f"(default: {len(DEFAULT_TRADES)} from {min(DEFAULT_TRADES):g} to "
        f"{max(DEFAULT_TRADES):g}, evenly spaced in log)",
    )
    par_p.add_argument(
        "--trade-terms",
        nargs="+",
        choices=TRADED_TERMS,
        default=["force", "moment"],
        help="cost terms whose weights the factors multiply",
    )
    add_tuner_options(par_p, "point")
    par_p.set_defaults(run=run)


def _run_folder(args) -> tuple:
    """(folder, config, problem) of a new front, or of the one named by ``--resume``."""
    if args.resume:
        return resumed(args, "pareto", PARETO_SPEC)
    problem = problem_of(args)
    scheme = problem.one_scheme("pareto")
    check_problem(problem, "simulate", [scheme])  # (a bad cell fails here, before a folder)
    robust_note(problem, "pareto")
    presets = problem.presets
    if len(presets) != 1:
        raise ValueError(
            f"{problem.cell.where('run.presets')}: run.presets lists {len(presets)} presets; "
            "dajax pareto starts from one: choose it with --preset"
        )
    settings = {
        "scheme": scheme,
        "preset": presets[0],
        "trades": list(trade_factors(args.trades or DEFAULT_TRADES)),
        "terms": list(args.trade_terms),
        "optimizer": problem.get("run.optimizer"),
        "steps": problem.get("run.steps"),
        "system": problem.system(scheme),
    }
    return started(args, "pareto", problem, settings)


def run(args) -> int:
    folder, config, problem = _run_folder(args)
    scheme = config["scheme"]
    scenario, system = problem.scenario, problem.system(scheme)
    points_file = folder / "points.json"
    known, done = _known_points(points_file), []

    def save(point):  # (after each point: an interrupted run keeps what it finished)
        done.append(point)
        saved = [
            {"trade": p.trade, "gains": p.gains.to_dict(), "message": p.tune_message}
            for p in sorted(done, key=lambda p: p.trade)
        ]
        write_json(points_file, {"points": saved})
        write_rows_csv(folder / "pareto.csv", pareto_rows(done))
        if not args.quiet:
            print(
                f"trade {point.trade:<8.4g} tracking RMS {1e3 * point.tracking_rms:.4g} mm, "
                f"force RMS {point.force_rms:.4g} N, effort RMS {point.effort_rms:.4g} N m "
                f"({point.tune_message})",
                file=sys.stderr,
            )

    front = pareto_front(
        system,
        scenario,
        scheme,
        problem.preset(config["preset"], scheme),
        trades=config["trades"],
        terms=config["terms"],
        weights=problem.weights,
        key=problem.key,
        known=known,
        on_point=save,
        optimizer=named_optimizer(config["optimizer"]),
        steps=config["steps"],
    )
    presets = preset_scores(system, scenario, scheme, key=problem.key)
    with writing():
        fig = pareto_figure(
            front,
            presets,
            title=f"{scheme}: tracking, force and effort ({' and '.join(config['terms'])} "
            "weights x trade)",
        )
        save_figure(fig, folder / "pareto.png")
    _write_and_print(folder, front, presets)
    print(f"run folder: {folder}")
    return 0


def _known_points(points_file) -> dict:
    """trade -> gains of the points a resumed run finished (none for a new run)."""
    known = {}
    if points_file.exists():  # (a resumed run: the points it finished)
        redo = "delete it to re-tune every point"
        for entry in read_json(points_file, redo, ("points",))["points"]:
            try:
                known[float(entry["trade"])] = Gains.from_dict(entry["gains"])
            except (KeyError, TypeError, ValueError) as err:
                raise ValueError(f"{points_file}: a bad point ({err}); {redo}") from None
    return known


def _write_and_print(folder, front, presets: dict) -> None:
    """pareto.json of a finished front, and its table with the presets'."""
    rows = pareto_rows(front.points)
    for row, on in zip(rows, front.on_front):
        row["on_front"] = bool(on)
    write_json(
        folder / "pareto.json",
        {
            "points": rows,
            "default": front.default,
            "presets": {
                case: {
                    "tracking_rms_mm": 1e3 * v["tracking_rms"],
                    "force_rms_N": v["force_rms"],
                    "effort_rms_Nm": v["effort_rms"],
                }
                for case, v in presets.items()
            },
        },
    )
    print(
        f"{'trade':>8} {'tracking RMS [mm]':>18} {'force RMS [N]':>14} {'effort RMS [N m]':>17}  front"
    )
    for i, row in enumerate(rows):
        mark = "yes" if row["on_front"] else ("diverged" if row["diverged"] else "no")
        mark += "  (default weights)" if i == front.default else ""
        print(
            f"{row['trade']:>8.4g} {row['tracking_rms_mm']:>18.4g} {row['force_rms_N']:>14.4g} "
            f"{row['effort_rms_Nm']:>17.4g}  {mark}"
        )
    for case, v in presets.items():
        print(
            f"{case + ' preset':>18} {1e3 * v['tracking_rms']:>8.4g} {v['force_rms']:>14.4g} "
            f"{v['effort_rms']:>17.4g}"
        )
