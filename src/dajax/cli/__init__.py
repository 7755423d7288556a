"""The ``dajax`` command line.

A bad argument prints one line and exits with status 2 (an I/O error: status 1). SIGINT or
SIGTERM stops any command cleanly with status 130 or 143, within ``SIGNAL_GRACE`` s also
inside a long XLA computation (see ``_Watchdog``): every file is written atomically
and ``tune`` and ``sweep`` checkpoint after every step or chunk, so a stopped run keeps all
it finished, and ``--resume RUN`` continues it to the result an uninterrupted run gives.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import signal
import sys
import tempfile
import threading
from pathlib import Path

from ..app.cell import FIELDS as CELL_FIELDS
from ..app.cell import RUN_DEFAULTS
from ..core.xla_flags import ONE_FUNCTION_LOOPS, add_xla_flags
from ..model.gains import DAMPING_CASES
from ..model.system import SCHEMES
from ..pictures.animation import FPS
from ..tuning.certificates import EQUILIBRIUM_TOLERANCE
from ..tuning.pareto import DEFAULT_TRADES, TRADED_TERMS, trade_factors
from ..tuning.tuner import OPTIMIZERS

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(BaseException):
    """Raised by the SIGINT / SIGTERM handler. A BaseException (like KeyboardInterrupt), so
    that no ``except Exception`` on the way up swallows it."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


#: Seconds a signal waits for the main thread before the process stops without it.
SIGNAL_GRACE = 2.0


class _Watchdog:
    """Stops the process when SIGINT or SIGTERM finds the main thread inside a long native
    call that releases the GIL (XLA's and LAPACK's do): such a call runs no Python until it
    returns, so :func:`_on_signal` cannot run there; and where it runs inside a garbage
    collector's callback, its exception is dropped. The C-level handler writes the signal to
    a pipe (``signal.set_wakeup_fd``); if :func:`main` has not caught the handler's exception
    ``SIGNAL_GRACE`` s later, this thread deletes the temporary file of any write in progress,
    prints the command's one line and exits with 128 + the signal. Every file is written
    atomically, so none is left half-written, and a run folder keeps every finished step."""

    def __init__(self, message):
        self.handled = threading.Event()
        self._message = message
        self._read, self._write = os.pipe()
        os.set_blocking(self._write, False)
        self._previous = signal.set_wakeup_fd(self._write)
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()

    def _watch(self):
        while True:
            data = os.read(self._read, 1)
            if not data:  # closed: the command returned
                return
            if data[0] in SIGNALS:
                break
        if self.handled.wait(SIGNAL_GRACE):
            return
        from ..core.storage import remove_partial_files

        remove_partial_files()  # (os._exit unwinds nothing: an unfinished write's temp file)
        sys.stderr.write(self._message(data[0]) + "\n")
        sys.stderr.flush()
        os._exit(128 + data[0])

    def close(self):
        signal.set_wakeup_fd(self._previous)
        os.close(self._write)  # (the thread reads end-of-file and ends)
        self._thread.join(timeout=SIGNAL_GRACE + 1.0)
        os.close(self._read)


_watchdog: _Watchdog | None = None  # the dajax command's (console()), if running
_running = None  # the parsed arguments of the command that main() runs


def _on_signal(signum, frame):
    # (The watchdog stands down only once main() catches the exception: raised inside a
    # garbage-collector callback or a __del__, it is dropped, and the command would go on
    # to finish as if never stopped; the watchdog then ends it.)
    for sig in SIGNALS:  # one clean exit is enough: ignore repeats while it runs
        signal.signal(sig, signal.SIG_IGN)
    raise Interrupted(signum)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (no usage block)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _load_gains(path, scheme: str, force: bool = False, cell_fingerprint: str | None = None):
    """Gains from a JSON file written by ``dajax tune`` or ``simulate`` (``Gains.to_dict``
    layout, plus the record of :func:`dajax.core.storage.gains_record`), for ``scheme``: gains
    recorded for another scheme are refused unless ``force``; a file without the record (an
    older one) is used with a one-line notice on stderr, and so are gains recorded for
    another system or scenario than ``cell_fingerprint``'s (running them there is a fair
    question to ask, but the user should know)."""
    from ..model.gains import Gains

    data = _read_gains_file(path)
    try:  # (a bad file: its one error, and no notice)
        gains = Gains.from_dict(data)
    except ValueError as err:
        raise ValueError(f"--gains {path}: {err}") from None
    recorded = data.get("scheme")
    if recorded is None:
        print(
            f"dajax: note: {path} does not say which scheme its gains are for (an older file); "
            f"using them as {scheme} gains",
            file=sys.stderr,
        )
    elif recorded != scheme and not force:
        raise ValueError(
            f"--gains {path}: these gains are for {recorded}, and this run is {scheme} (the "
            f"follower's gains mean other things in other schemes); use --scheme {recorded}, "
            "or --force to run them anyway"
        )
    own = data.get("fingerprint")
    if recorded is not None and cell_fingerprint is not None and own != cell_fingerprint:
        print(
            f"dajax: note: {path} records gains for another system or scenario than "
            "this run's (its fingerprint differs); running them on this one",
            file=sys.stderr,
        )
    return gains


def _read_gains_file(path):
    """The JSON of a ``--gains`` file; ``ValueError`` naming the file when it cannot be read."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ValueError(f"--gains {path}: no such file") from None
    except OSError as err:
        raise ValueError(f"--gains {path}: cannot read it ({err.strerror})") from None
    except ValueError as err:  # not JSON, or not text
        raise ValueError(f"--gains {path}: not JSON ({err})") from None
    return data


def _simulate(args) -> int:
    import jax

    from ..core.storage import fingerprint, gains_record, versions, write_json
    from ..model.gains import paper_gains
    from ..pictures import damping_comparison_figure, save_figure, trajectory_figure
    from ..simulation.integrator import divergence_verdict, pole_report
    from ..simulation.metrics import UNITS as METRIC_UNITS
    from ..simulation.metrics import trajectory_metrics
    from ..simulation.rollouts import rollout
    from ..tuning.costs import cost

    cell = _cell(args)
    _check_cell(cell, "simulate")  # (a bad cell fails here, before a folder)
    _robust_note(cell, "simulate")
    scheme = _one_scheme(cell, "simulate")
    scenario, system, weights = cell.scenario(), cell.system(scheme), cell.weights()
    key = jax.random.key(cell.get("run.seed"))
    if args.gains:
        own = fingerprint(system, scenario)
        cases = {"custom": _load_gains(args.gains, scheme, args.force, own)}
    else:
        cases = {c: paper_gains(c, scheme, system.K_pp) for c in cell.get("run.presets")}
    folder = _new_run_folder(args, "simulate")
    print(
        f"dajax simulate: scheme={scheme} case={', '.join(cases)} horizon={scenario.horizon} s "
        f"dt={scenario.dt} s" + (f" cell={args.config}" if args.config else "")
    )
    trajectories, metrics = {}, {}
    for case, gains in cases.items():
        tr = trajectories[case] = rollout(system, gains, scenario, scheme, key=key)
        m = metrics[case] = trajectory_metrics(tr, scenario.w_d)
        print(f"\n[{case}]")
        for name, value in m.items():
            shown = f"{value:.6g}" if isinstance(value, float) else str(value)
            print(f"  {name:<19} {shown} {METRIC_UNITS.get(name, '')}")
        if m["diverged"]:  # (whose failure: the gains' or the integrator's)
            report = pole_report(system, gains, scenario, scheme)
            m["divergence_cause"] = divergence_verdict(report, scenario.dt)
            print(f"  diverged because {m['divergence_cause']}")
        save_figure(
            trajectory_figure(tr, title=f"{scheme}, {case} gains"),
            folder / f"trajectory_{case}.png",
        )
        write_json(folder / f"gains_{case}.json", gains_record(gains, scheme, system, scenario))
    if len(trajectories) > 1:
        save_figure(
            damping_comparison_figure(trajectories, title=f"{scheme}: damping cases"),
            folder / "damping_comparison.png",
        )
    if not args.no_animation:
        _animation(folder / "animation", system, trajectories, _cases_title(scheme, cases))
    write_json(
        folder / "config.json",
        {
            "command": "simulate",
            "scheme": scheme,
            "float32": args.float32,
            "config_file": args.config,
            "cell": cell.values,
            "system": system,
            "scenario": scenario,
            "weights": weights,
            "versions": versions(),
        },
    )
    write_json(folder / "metrics.json", metrics)
    # (as tune's: one row per case, with the cost of the cell's weights)
    summary = [
        {"run": case, "cost": float(cost(tr, weights, scenario.w_d)), "metrics": metrics[case]}
        for case, tr in trajectories.items()
    ]
    write_json(folder / "summary.json", summary)
    print(f"\nrun folder: {folder}")
    return 0


def _config(args) -> int:
    from ..app.cell import paper_cell_toml, read_cell

    if args.paper:
        sys.stdout.write(paper_cell_toml(args.scheme))
        return 0
    if args.scheme is not None:
        raise ValueError("--scheme goes with --paper; --check checks the file's own schemes")
    cell = read_cell(args.check)
    # (what each command would refuse before its run folder, for every scheme it lists)
    for command in ("tune", "sweep"):
        _check_cell(cell, command, cell.get("run.schemes"))
    print(f"{args.check}: a valid cell file for tune, sweep and simulate; it sets (SI units):")
    for name, value in cell.values.items():
        print(f"  {name} = {value}   ({cell.where(name)})")
    return 0


def _figures(args) -> int:
    from ..pictures.figures import make_figures

    for path in make_figures(args.out, tune_steps=args.tune_steps, progress=not args.quiet):
        print(path)
    return 0


def _animation(stem: Path, system, trajectories: dict, title: str, fps=FPS) -> list[Path]:
    """Write the animation of ``trajectories`` (label -> Trajectory, overlaid) to
    ``stem``.gif, and to ``stem``.mp4 when ffmpeg is installed; returns the paths."""
    from matplotlib.animation import writers

    from ..pictures.animation import animate, save_animation

    anim = animate(
        system, list(trajectories.values()), labels=list(trajectories), fps=fps, title=title
    )
    suffixes = (".gif", ".mp4") if writers.is_available("ffmpeg") else (".gif",)
    return [save_animation(anim, stem.with_name(stem.name + s)) for s in suffixes]


def _cases_title(scheme: str, cases) -> str:
    """The title of ``dajax simulate``'s animation of ``cases`` (names of gain sets)."""
    return f"{scheme}: {', '.join(cases)} gains"


def _animate(args) -> int:
    import jax

    from ..model.gains import paper_gains
    from ..simulation.rollouts import rollout

    if args.run_folder:
        out, (cell, jobs) = Path(args.out or args.run_folder), _run_animations(args)
    else:
        cell = _cell(args)
        scenario = cell.scenario()
        cases = {f"{args.preset} preset": paper_gains(args.preset, args.scheme)}
        name = f"animation_{args.scheme}-{args.preset}"
        if args.gains:
            cases[Path(args.gains).name] = _load_gains(args.gains, args.scheme, args.force)
            name += f"-vs-{Path(args.gains).stem}"
        title = f"{args.scheme}: " + " vs ".join(cases)
        out, jobs = Path(args.out or "."), [(name, args.scheme, scenario, cases, title)]
    key = jax.random.key(cell.get("run.seed"))
    for name, scheme, scenario, cases, title in jobs:
        system = cell.system(scheme)
        trajectories = {
            label: rollout(system, g, scenario, scheme, key=key) for label, g in cases.items()
        }
        for path in _animation(out / name, system, trajectories, title, args.fps):
            print(path)
    return 0


def _run_animations(args) -> tuple:
    """The cell of the run folder ``args.run_folder`` and the (file stem, scheme, scenario,
    {label: gains}, title) of each animation that ``dajax tune`` or ``dajax simulate`` wrote
    into it, for its final gains."""
    from ..model.gains import paper_gains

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
    config = _read_json(path, "it is not a run folder dajax animate can read", ("command",))
    command = config["command"]
    if command == "tune":
        _check_config(str(folder), config, _TUNE_SPEC)
        cell = _recorded_cell(config, str(folder))
        scenario = cell.scenario()
        jobs = []
        for scheme in config["schemes"]:
            K_pp = cell.system(scheme).K_pp
            for case in config["presets"]:
                label = f"{scheme}-{case}"
                gains = folder / f"gains_{label}.json"
                if gains.exists():  # (an interrupted run has not finished every label)
                    cases = {
                        f"{case} preset": paper_gains(case, scheme, K_pp),
                        "tuned": _load_gains(gains, scheme),
                    }
                    jobs.append((f"animation_{label}", scheme, scenario, cases, label))
    elif command == "simulate":
        _check_config(str(folder), config, _SIMULATE_SPEC)
        scheme = config["scheme"]
        order = {case: i for i, case in enumerate(DAMPING_CASES)}
        files = sorted(
            folder.glob("gains_*.json"), key=lambda p: (order.get(p.stem[6:], 3), p.name)
        )
        cases = {p.stem[6:]: _load_gains(p, scheme) for p in files}
        cell = _recorded_cell(config, str(folder))
        jobs = [("animation", scheme, cell.scenario(), cases, _cases_title(scheme, cases))]
        jobs = jobs if cases else []
    else:
        raise ValueError(
            f"{folder}: dajax animate takes a tune or a simulate run; this one's config.json's "
            f"command is {command!r}"
        )
    if not jobs:
        raise ValueError(f"{folder}: the run has written no gains_*.json yet")
    return cell, jobs


#: The flags that set a cell file's keys: flag -> (key, its value from the parsed args).
_CELL_FLAGS = {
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


def _cases(case: str) -> list[str]:
    return list(DAMPING_CASES) if case == "all" else [case]


def _cell(args):
    """The :class:`~dajax.app.cell.Cell` of a new run: ``--config``'s file (if given), with each
    flag the command has overriding it where given, and filling in where the file is silent."""
    from ..app.cell import Cell, read_cell

    cell = read_cell(args.config) if getattr(args, "config", None) is not None else Cell({}, {})
    values, origins = {}, {}
    for flag, (name, value) in _CELL_FLAGS.items():
        if not hasattr(args, flag[2:].replace("-", "_")):
            continue  # (not an option of this command)
        if flag in args.given or name not in cell.values:
            values[name] = value(args)
            origins[name] = flag if flag in args.given else f"{flag}'s default"
    return cell.with_values(values, origins)


def _check_cell(cell, command: str, schemes=None) -> None:
    """What a cell must pass for ``command`` ("simulate", "tune" or "sweep") before a run
    folder is made, beyond its keys' own checks: its objects build, and its start and end
    poses are in reach for each scheme it runs; for tune, robust LM needs the mean risk and
    the work must fit in memory; for sweep, the grid's ranges are the right way up and fit."""
    from ..simulation.rollouts import check_trajectory_memory
    from ..simulation.start_state import check_start

    if schemes is None:
        schemes = cell.get("run.schemes") if command == "tune" else [_one_scheme(cell, command)]
    scenario, _ = cell.scenario(), cell.weights()
    for scheme in schemes:
        try:
            check_start(cell.system(scheme), scenario)
        except ValueError as err:
            name = "scenario.x_end" if "end pose" in str(err) else "scenario.x_start"
            raise ValueError(
                f"{cell.where(name)}: {err}" if name in cell.values else str(err)
            ) from None
    if command in ("simulate", "tune"):  # (they keep trajectories)
        check_trajectory_memory(scenario)
    if command == "tune" and cell.robust:
        if cell.get("run.optimizer") == "lm" and cell.get("robust.risk") != "mean":
            raise ValueError(
                f"{cell.where('run.optimizer')}: optimizer lm needs a sum of squares, and the "
                f"{cell.get('robust.risk')} risk over plants ({cell.where('robust.risk')}) is "
                'not one; use risk = "mean", or the lbfgs or adam optimizer'
            )
        plants = cell.get("robust.plants")
        _check_fits(  # (reverse mode keeps each plant's 12 states at every step)
            plants * (scenario.n_steps + 1) * 12 * 8.0,
            f"robust tuning over {plants} plants ({cell.where('robust.plants')}) for "
            f"{scenario.n_steps} steps",
            "use fewer plants or a shorter horizon",
        )
    if command == "sweep":
        for name in ("omega", "zeta"):
            low, high = (cell.said(f"sweep.{name}_{end}") for end in ("min", "max"))
            if cell.get(f"sweep.{name}_min") > cell.get(f"sweep.{name}_max"):
                raise ValueError(f"{low} is above {high}")
        n_sets = cell.get("sweep.n_omega") * cell.get("sweep.n_zeta")
        _check_fits(  # (12 gains and the cost, 8 bytes each, per set)
            n_sets * 13 * 8.0,
            f"a sweep of {n_sets:.4g} gain sets ({cell.said('sweep.n_omega')} by "
            f"{cell.said('sweep.n_zeta')})",
            "use a coarser grid",
        )


def _check_fits(need: float, what: str, hint: str) -> None:
    """Refuse, before a run folder is made, work whose arrays alone (``need`` bytes, a lower
    bound) exceed this machine's memory."""
    from ..simulation.rollouts import _physical_memory

    memory = _physical_memory()
    if memory is not None and need > memory:
        raise ValueError(
            f"{what} needs at least {need / 2**30:.3g} GiB, more than this machine's "
            f"{memory / 2**30:.3g} GiB; {hint}"
        )


def _robust_note(cell, command: str) -> None:
    """Say that ``simulate`` and ``sweep`` run the cell itself, not its [robust] plants."""
    if cell.robust:
        print(
            f"dajax {command}: note: the cell's [robust] table is for dajax tune; "
            f"this {command} runs the cell itself",
            file=sys.stderr,
        )


def _one_scheme(cell, command: str, flag: str = "--scheme") -> str:
    """The one scheme ``simulate``, ``sweep`` or ``certify`` (of a gains file without one)
    runs: the cell's, if it names one; ``flag`` is the option that chooses it."""
    schemes = cell.get("run.schemes")
    if len(schemes) != 1:
        raise ValueError(
            f"{cell.where('run.schemes')}: run.schemes lists {len(schemes)} schemes "
            f"({', '.join(schemes)}); dajax {command} runs one: choose it with {flag}"
        )
    return schemes[0]


def _recorded_cell(config: dict, where: str):
    """The cell a run folder's ``config.json`` recorded; for a run written before cell files,
    the paper's cell with its recorded horizon, dt, move and run settings."""
    from ..app.cell import FIELDS, Cell, _checked

    recorded = config.get("cell")
    if recorded is None:
        if "horizon" not in config:  # (a simulate run: its scenario only)
            config = {**config["scenario"], **config}
        sc = _recorded_scenario(config)
        values = {
            "scenario.horizon": sc.horizon,
            "scenario.dt": sc.dt,
            "scenario.motion_time": float(sc.motion_time),
        }
        for key in ("schemes", "presets", "steps", "optimizer"):
            if key in config:
                values[f"run.{key}"] = config[key]
        if "scheme" in config:
            values["run.schemes"] = [config["scheme"]]
        values["run.grad_checkpoint"] = config.get("grad_checkpoint") or 0
        for key in ("chunk_size",):
            if key in config:
                values[f"sweep.{key}"] = config[key]
        return Cell(values, dict.fromkeys(values, where))
    if not isinstance(recorded, dict) or not set(recorded) <= set(FIELDS):
        unknown = sorted(set(recorded) - set(FIELDS)) if isinstance(recorded, dict) else recorded
        raise ValueError(f"{where}: config.json's cell has unknown keys {unknown!r}")
    origin = f"{where}: config.json's cell"
    return Cell(
        {k: _checked(k, v, origin) for k, v in recorded.items()}, dict.fromkeys(recorded, origin)
    )


#: The paper's move [s]: the default of ``--motion-time``.
PAPER_MOTION_TIME = 2.0


def _paper_scenario(horizon: float, dt: float, motion_time: float | None):
    """The paper's scenario; ``motion_time=None`` (a run folder written before
    ``--motion-time`` existed): the rule such runs used, the paper's move cut to the horizon."""
    from ..model.scenario import paper_scenario

    if motion_time is None:
        motion_time = min(PAPER_MOTION_TIME, horizon)
    return paper_scenario(horizon=horizon, dt=dt, motion_time=motion_time)


def _recorded_scenario(config: dict):
    """The scenario a run folder's ``config.json`` recorded (its ``scenario.motion_time``
    where present)."""
    scenario = config.get("scenario")
    recorded = scenario.get("motion_time") if isinstance(scenario, dict) else None
    if recorded is not None and not _positive_number(recorded):
        raise ValueError(
            f"config.json's scenario.motion_time must be a number > 0 (or absent, in a run "
            f"recorded before --motion-time), got {recorded!r}"
        )
    motion_time = None if recorded is None else float(recorded)
    return _paper_scenario(float(config["horizon"]), float(config["dt"]), motion_time)


def _new_run_folder(args, command: str) -> Path:
    """The folder of a new run: ``--out``, ``runs/<--name>`` or ``runs/<command>-<time>``.
    It must not hold a run already (that run would be overwritten)."""
    if args.out or args.name:
        folder = Path(args.out) if args.out else Path("runs") / args.name
    else:
        import time

        base = folder = Path("runs") / f"{command}-{time.strftime('%Y%m%d-%H%M%S')}"
        for i in range(2, 1000):  # two runs in the same second get their own folders
            if not folder.exists():
                break
            folder = base.with_name(f"{base.name}-{i}")
    flag = "--out" if args.out else "--name"
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{flag}: {folder} is a file, not a folder")
    if (folder / "config.json").exists():
        hint = f"resume it with --resume {folder} or " if command in ("tune", "sweep") else ""
        raise ValueError(f"{flag}: {folder} already holds a run; {hint}choose another folder")
    try:  # (before any computing: a run that cannot write its results fails now)
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as err:
        raise ValueError(f"{flag}: cannot write to {folder} ({err.strerror})") from None
    return folder


def _positive_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def _positive_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v > 0


def _one_of(valid):
    return lambda v: isinstance(v, str) and v in valid


def _list_of(test):
    return lambda v: isinstance(v, list) and len(v) > 0 and all(test(x) for x in v)


def _check_config(where: str, config: dict, spec: dict) -> None:
    """Raise ``ValueError`` (starting with ``where``) unless ``config`` has every setting
    ``spec`` names, each passing its test: ``spec[key] = (test, what it must be)``."""
    for key, (test, what) in spec.items():
        if key not in config and not test(None):  # a setting that may be null may be absent
            raise ValueError(f"{where}: config.json has no {key!r}")
        if not test(config.get(key)):
            raise ValueError(f"{where}: config.json's {key} must be {what}, got {config[key]!r}")


def _resumed_config(args, command: str, spec: dict) -> tuple[Path, dict]:
    """(folder, config) of ``--resume RUN``, with every setting ``spec`` names checked:
    ``spec[key] = (test, what it must be)``. Options besides ``--resume``, ``--quiet``,
    ``--no-animation`` and a ``--float32`` that matches the run are refused: the settings come
    from its config.json."""
    folder = Path(args.resume)
    extra = sorted(args.given - {"--resume", "--quiet", "--float32", "--no-animation", *_JOB_FLAGS})
    if extra:
        raise ValueError(
            f"--resume {folder} takes the run's settings from its config.json; "
            f"drop {' '.join(extra)}"
        )
    try:
        config = json.loads((folder / "config.json").read_text())
    except FileNotFoundError:
        raise ValueError(
            f"--resume {folder}: not a {command} run folder (no config.json)"
        ) from None
    except (OSError, ValueError) as err:
        raise ValueError(f"--resume {folder}: cannot read config.json ({err})") from None
    found = config.get("command") if isinstance(config, dict) else type(config).__name__
    if found != command:
        raise ValueError(
            f"--resume {folder}: not a {command} run (its config.json's command is {found!r})"
        )
    _check_config(f"--resume {folder}", config, spec)
    from ..core.storage import remove_stale_partial_files

    for stale in remove_stale_partial_files(folder):
        print(f"dajax: removed {stale}, a file a stopped run left half-written", file=sys.stderr)
    if config.get("float32", False) != args.float32:
        flag = "--float32 " if config.get("float32", False) else ""
        raise ValueError(
            f"--resume {folder}: the run was made in {'float32' if flag else 'float64'}; "
            f"resume it with: dajax {flag}{command} --resume {shlex.quote(str(folder))}"
        )
    args.folder = folder
    return folder, config


#: The flags of a multi-process job (they say where a process runs, not what it computes).
_JOB_FLAGS = ("--coordinator", "--num-processes", "--process-id", "--detect-job")

_RUN_SPEC = {
    "horizon": (_positive_number, "a number > 0"),
    "dt": (_positive_number, "a number > 0"),
}


#: What a tune run's config.json must hold, to be resumed or animated.
_TUNE_SPEC = {
    **_RUN_SPEC,
    "schemes": (_list_of(_one_of(SCHEMES)), f"a list of {', '.join(SCHEMES)}"),
    "presets": (_list_of(_one_of(DAMPING_CASES)), f"a list of {', '.join(DAMPING_CASES)}"),
    "steps": (_positive_int, "an integer > 0"),
    "optimizer": (_one_of(OPTIMIZERS), " or ".join(OPTIMIZERS)),
    "grad_checkpoint": (lambda v: v is None or _positive_int(v), "null or an integer > 0"),
    "require_stable": (
        lambda v: v is None or _is_margin(v),
        "null or a number in [0, 1)",
    ),
    "check_gradients": (lambda v: v is None or isinstance(v, bool), "null, true or false"),
}
#: What a simulate run's config.json must hold, to be animated.
_SIMULATE_SPEC = {
    "scheme": (_one_of(SCHEMES), f"one of {', '.join(SCHEMES)}"),
    "scenario": (
        lambda v: (
            isinstance(v, dict) and all(_positive_number(v.get(k)) for k in ("horizon", "dt"))
        ),
        "an object with a horizon and a dt > 0",
    ),
}


def _start_run(args, command: str, cell, settings: dict) -> tuple:
    """Make the run folder of a new ``command`` run and write its config.json: the command's
    own ``settings`` and what every run records (the cell, its scenario and weights, the
    float type, the cell file and the versions). Returns (folder, config, cell)."""
    from ..core.storage import versions, write_json

    folder = _new_run_folder(args, command)
    scenario = cell.scenario()
    config = {
        "command": command,
        **settings,
        "horizon": scenario.horizon,
        "dt": scenario.dt,
        "float32": args.float32,
        "config_file": args.config,
        "cell": cell.values,
        "scenario": scenario,
        "weights": cell.weights(),
        "versions": versions(),
    }
    write_json(folder / "config.json", config)
    args.folder = folder
    return folder, config, cell


def _tune_config(args) -> tuple:
    """(folder, config, cell) of a new run, or of the run named by ``--resume``."""

    if args.resume:
        folder, config = _resumed_config(args, "tune", _TUNE_SPEC)
        return folder, config, _recorded_cell(config, f"--resume {folder}")
    cell = _cell(args)
    _check_cell(cell, "tune")  # (a bad cell fails here, before a folder)
    _check_starts_keep(args.require_stable, cell, cell.scenario())  # (and so does this)
    schemes = cell.get("run.schemes")
    settings = {
        "schemes": schemes,
        "presets": cell.get("run.presets"),
        "steps": cell.get("run.steps"),
        "optimizer": cell.get("run.optimizer"),
        "grad_checkpoint": cell.get("run.grad_checkpoint") or None,
        "require_stable": args.require_stable,
        "check_gradients": args.check_gradients,
        "systems": {s: cell.system(s) for s in schemes},
        "robust": _robust_settings(cell) if cell.robust else None,
    }
    return _start_run(args, "tune", cell, settings)


def _robust_settings(cell) -> dict:
    """The robust-tuning settings of a cell (its ``[robust]`` table and defaults)."""
    return {
        "plants": cell.get("robust.plants"),
        "spread": cell.spread(),
        "risk": cell.get("robust.risk"),
        "alpha": cell.get("robust.alpha"),
        "seed": cell.get("run.seed"),
    }


#: What the table of ``dajax tune`` reads from each result_<label>.json.
RESULT_KEYS = ("run", "initial_cost", "final_cost", "before", "after")


def _read_json(path: Path, what: str, keys=()):
    """A JSON object a run wrote, with ``keys``; raises ``ValueError`` naming ``path`` if it
    is unreadable or lacks them (``what``: what to do about it)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"corrupt {path} ({err}); {what}") from None
    if not isinstance(data, dict) or not set(keys) <= set(data):
        raise ValueError(f"corrupt {path} (not an object with {', '.join(keys)}); {what}")
    return data


def _load_run_checkpoint(path: Path, kind, what: str):
    """The checkpoint at ``path`` if there is one, else None; a clear error if corrupt."""
    from ..core.storage import load_checkpoint

    if not path.exists():
        old = path.with_suffix(".pkl")
        if old.exists():  # written by dajax before 0.2: a format that can execute code
            print(
                f"dajax: {old} is an old-format checkpoint, which this version never loads "
                "(loading it could run code); starting that part afresh, the file is kept",
                file=sys.stderr,
            )
        return None
    try:
        return load_checkpoint(path, kind)
    except ValueError as err:
        raise ValueError(f"{err}; {what}") from None


def _tune(args) -> int:
    import jax

    from ..core.storage import gains_record, save_checkpoint, write_history_csv, write_json
    from ..model.gains import Gains, implied_damping, paper_gains
    from ..pictures import before_after_figure, save_figure, tuning_history_figure
    from ..simulation.metrics import trajectory_metrics
    from ..simulation.rollouts import rollout
    from ..tuning.costs import TERMS
    from ..tuning.gradient_quality import gradient_check
    from ..tuning.objectives import objective
    from ..tuning.robust import evaluate_on_plants, robust_objective, sample_systems
    from ..tuning.tuner import TuneCheckpoint, tune

    folder, config, cell = _tune_config(args)
    scenario, weights = cell.scenario(), cell.weights()
    key = jax.random.key(cell.get("run.seed"))
    grad_checkpoint = cell.get("run.grad_checkpoint") or None
    robust = _robust_settings(cell) if cell.robust else None
    rows = []
    for scheme in cell.get("run.schemes"):
        system = cell.system(scheme)
        if robust:  # (plants around the cell; the controllers believe the cell)
            n = robust["plants"]
            plants = sample_systems(system, jax.random.fold_in(key, 1), n, robust["spread"])
            on_plants = dict(model=system, weights=weights)
            on_plants["keys"] = jax.random.split(jax.random.fold_in(key, 2), n)
        for case in cell.get("run.presets"):
            label = f"{scheme}-{case}"
            done = folder / f"result_{label}.json"
            redo = f"delete it to redo {label}"
            if done.exists():  # finished before an interruption
                rows.append(_read_json(done, redo, RESULT_KEYS))
                continue
            checkpoint = folder / f"checkpoint_{label}.npz"
            restart = f"delete it to restart {label} from its preset"
            resume = _load_run_checkpoint(checkpoint, TuneCheckpoint, restart)
            start = paper_gains(case, scheme, system.K_pp)
            if robust:
                problem = robust_objective(
                    plants,
                    scenario,
                    scheme,
                    **on_plants,
                    risk=robust["risk"],
                    alpha=robust["alpha"],
                    grad_checkpoint=grad_checkpoint,
                )
            else:
                problem = objective(
                    system,
                    scenario,
                    scheme,
                    weights=weights,
                    key=key,
                    grad_checkpoint=grad_checkpoint,
                )
            result = _resuming(checkpoint, restart, tune)(
                problem,
                start,
                steps=int(cell.get("run.steps")),
                optimizer=cell.get("run.optimizer"),
                progress=False if args.quiet else f"tune {label}",
                resume=resume,
                on_step=lambda ck, path=checkpoint: save_checkpoint(path, ck),
                require_stable=config.get("require_stable"),
            )
            record = gains_record(result.gains, scheme, system, scenario)
            write_json(folder / f"gains_{label}.json", record)
            write_history_csv(folder / f"history_{label}.csv", result.history)
            tuned = Gains.from_dict(result.gains.to_dict())
            before = rollout(system, start, scenario, scheme, key=key)
            after = rollout(system, tuned, scenario, scheme, key=key)
            save_figure(
                before_after_figure(before, after, title=label),
                folder / f"before_after_{label}.png",
            )
            save_figure(
                tuning_history_figure(
                    {k: result.history[k] for k in ("cost", *TERMS)}, title=label
                ),
                folder / f"history_{label}.png",
            )
            if not args.no_animation:
                labels = (f"{case} preset", "tuned")
                _animation(
                    folder / f"animation_{label}", system, dict(zip(labels, (before, after))), label
                )
            row = {
                "run": label,
                "initial_cost": result.initial_cost,
                "final_cost": result.final_cost,
                "before": trajectory_metrics(before, scenario.w_d),
                "after": trajectory_metrics(after, scenario.w_d),
                "message": result.message,
                "certificate": _certificate_record(result.certificate),
            }
            if config.get("check_gradients"):
                row["gradient_check"] = {
                    where: _gradient_record(gradient_check(problem, g, warn=False))
                    for where, g in (("start", start), ("result", result.gains))
                }
            if robust:
                row["plants"] = {
                    name: evaluate_on_plants(plants, g, scenario, scheme, **on_plants)._asdict()
                    for name, g in (("before", start), ("after", tuned))
                }
            write_json(done, row)
            rows.append(row)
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
    write_json(folder / "summary.json", rows)
    certified = [r for r in rows if r.get("certificate")]
    if certified:
        print("\nstability certificates of the tuned gains (frozen poses along the move):")
        for r in certified:
            print(_certificate_line(r["run"], r["certificate"]))
    checked = [r for r in rows if r.get("gradient_check")]
    if checked:
        print("\ngradient checks (reverse, forward mode and central differences of the cost):")
        for r in checked:
            for where, check in r["gradient_check"].items():
                print(f"{r['run']} at the {where}: {_gradient_line(check)}")
    print("\ntuned gains per joint (1, 2, 3), and the omega [rad/s] and zeta they imply:")
    for r in rows:
        scheme = r["run"].rsplit("-", 1)[0]
        gains = _load_gains(folder / f"gains_{r['run']}.json", scheme)
        d = implied_damping(gains, scheme, cell.system(scheme).K_pp)
        print(f"{r['run']}")
        print("  " + "   ".join(f"{k} {_row3(v)}" for k, v in gains.to_dict().items()))
        for loop in ("leader", "follower"):
            omega, zeta = _row3(d[f"{loop}_omega"]), _row3(d[f"{loop}_zeta"])
            print(f"  {loop:<8} omega {omega}   zeta {zeta}")
    print(f"\nrun folder: {folder}")
    return 0


def _check_starts_keep(margin, cell, scenario) -> None:
    """Refuse ``--require-stable margin`` up front, before any tuning, naming each preset
    start of the run that does not have it on the cell's system."""
    from ..model.gains import paper_gains
    from ..tuning.certificates import certify

    if margin is None:
        return
    short = []
    for scheme in cell.get("run.schemes"):
        system = cell.system(scheme)
        for case in cell.get("run.presets"):
            c = certify(system, paper_gains(case, scheme, system.K_pp), scenario, scheme)
            if not c.keeps(margin):
                short.append(f"{scheme} {case} ({c.margin:+.3f})")
    if short:
        raise ValueError(
            f"--require-stable {margin:g}: these starts have less margin: {', '.join(short)}; "
            "choose the presets with --preset (dajax certify prints their margins), or ask for less"
        )


def _row3(values) -> str:
    return " ".join(f"{float(v):.4g}" for v in values)


def _resuming(checkpoint: Path, what: str, run):
    """``run`` (tune or sweep), with the error of a checkpoint that does not fit the problem
    (``resume: ...``) naming the checkpoint's file and ``what`` to do about it."""

    def call(*a, **kw):
        try:
            return run(*a, **kw)
        except ValueError as err:
            if not str(err).startswith("resume:"):
                raise
            raise ValueError(f"{checkpoint}: {err}; {what}") from None

    return call


def _job_run(args, start) -> tuple:
    """``start(args)`` -> (folder, config, cell) of a new or resumed run; in a multi-process
    job only process 0 calls it (it alone writes the folder) and says which folder, or the
    error that stopped it, which the others raise too; they then read the run's config.json,
    and every process checks that all read the same one."""
    from ..core.jobs import broadcast_text, in_job, is_lead

    if not in_job():
        return start(args)
    said = None
    if is_lead():
        try:
            folder, config, cell = start(args)
            said = json.dumps({"folder": str(folder)})
        except BaseException as err:  # (the others must hear of it, whatever it is)
            broadcast_text(json.dumps({"error": f"process 0: {err}"}))
            raise
    said = json.loads(broadcast_text(said))
    if "error" in said:
        raise ValueError(said["error"])
    folder = args.folder = Path(said["folder"])
    try:
        text = (folder / "config.json").read_text()
    except OSError as err:
        text = f"unreadable: {err}"
    _same_in_every_process(f"{folder / 'config.json'}", text)
    if is_lead():
        return folder, config, cell
    config = json.loads(text)
    return folder, config, _recorded_cell(config, str(folder))


def _same_in_every_process(what: str, text: str) -> None:
    """Raise ``ValueError`` in every process of a job unless all of them read the same
    ``text`` from ``what``; nothing outside a job."""
    from ..core.jobs import all_agree

    if not all_agree(text):
        raise ValueError(
            f"the processes of the job read different contents from {what}: the run folder "
            "must be on a filesystem that every process sees, and no other run may write it"
        )


def _sweep_config(args) -> tuple:
    """(folder, config, cell) of a new sweep, or of the one named by ``--resume``."""
    import numpy as np

    if args.resume:
        axis = (_list_of(_positive_number), "a non-empty list of numbers > 0")
        spec = {
            **_RUN_SPEC,
            "scheme": (_one_of(SCHEMES), f"one of {', '.join(SCHEMES)}"),
            "omega": axis,
            "zeta": axis,
            "chunk_size": (_positive_int, "an integer > 0"),
        }
        folder, config = _resumed_config(args, "sweep", spec)
        return folder, config, _recorded_cell(config, f"--resume {folder}")
    cell = _cell(args)
    _check_cell(cell, "sweep")  # (a bad cell fails here, before a folder)
    _robust_note(cell, "sweep")
    scheme = _one_scheme(cell, "sweep")
    grid = {
        name: np.geomspace(*(cell.get(f"sweep.{name}_{end}") for end in ("min", "max")), n)
        for name, n in (("omega", cell.get("sweep.n_omega")), ("zeta", cell.get("sweep.n_zeta")))
    }
    settings = {
        "scheme": scheme,
        **grid,
        "chunk_size": cell.get("sweep.chunk_size"),
        "system": cell.system(scheme),
    }
    return _start_run(args, "sweep", cell, settings)


def _sweep(args) -> int:
    import jax
    import numpy as np

    from ..core.jobs import is_lead
    from ..core.storage import save_checkpoint, write_json
    from ..model.gains import LEADER_PRESET
    from ..pictures import save_figure, sweep_heatmap
    from ..simulation.integrator import pole_report
    from ..tuning.sweeping import SweepCheckpoint, best_cell, damping_grid, sweep

    folder, config, cell = _job_run(args, _sweep_config)
    scheme = config["scheme"]
    scenario, system = cell.scenario(), cell.system(scheme)
    omega, zeta = (np.asarray(config[k], dtype=float) for k in ("omega", "zeta"))
    gains, _ = damping_grid(
        *([v] for v in LEADER_PRESET), omega, zeta, scheme=scheme, K_pp=system.K_pp
    )
    checkpoint = folder / "checkpoint.npz"
    restart = "delete it to restart the sweep"
    try:
        resume = _load_run_checkpoint(checkpoint, SweepCheckpoint, restart)
        seen = "none" if resume is None else f"{resume.done} {resume.problem}"
    except ValueError as err:  # (raised below, by every process alike)
        resume, seen = err, f"error: {err}"
    _same_in_every_process(str(checkpoint), seen)
    if isinstance(resume, ValueError):
        raise resume
    said = resume is None or not is_lead()  # (the resumed count: once the sweep took it)

    def on_chunk(ck):
        nonlocal said
        if not said:
            done, n = resume.done, gains.K_pb.shape[0]
            print(f"resumed: {done} of {n} gain sets were already done", file=sys.stderr)
            said = True
        if is_lead():
            save_checkpoint(checkpoint, ck)

    result = _resuming(checkpoint, restart, sweep)(
        system,
        gains,
        scenario,
        scheme,
        weights=cell.weights(),
        key=jax.random.key(cell.get("run.seed")),
        chunk_size=config["chunk_size"],
        progress=not args.quiet,
        resume=resume,
        on_chunk=on_chunk,
    )
    if not is_lead():  # (process 0 writes the results; this process computed its part)
        return 0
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
    print(f"run folder: {folder}")
    return 0


def _pareto_config(args) -> tuple:
    """(folder, config, cell) of a new front, or of the one named by ``--resume``."""

    if args.resume:
        spec = {
            **_RUN_SPEC,
            "scheme": (_one_of(SCHEMES), f"one of {', '.join(SCHEMES)}"),
            "preset": (_one_of(DAMPING_CASES), f"one of {', '.join(DAMPING_CASES)}"),
            "trades": (_list_of(_positive_number), "a non-empty list of numbers > 0"),
            "terms": (_list_of(_one_of(TRADED_TERMS)), f"a list of {', '.join(TRADED_TERMS)}"),
            "optimizer": (_one_of(OPTIMIZERS), " or ".join(OPTIMIZERS)),
            "steps": (_positive_int, "an integer > 0"),
        }
        folder, config = _resumed_config(args, "pareto", spec)
        return folder, config, _recorded_cell(config, f"--resume {folder}")
    cell = _cell(args)
    scheme = _one_scheme(cell, "pareto")
    _check_cell(cell, "simulate", [scheme])  # (a bad cell fails here, before a folder)
    _robust_note(cell, "pareto")
    presets = cell.get("run.presets")
    if len(presets) != 1:
        raise ValueError(
            f"{cell.where('run.presets')}: run.presets lists {len(presets)} presets; "
            "dajax pareto starts from one: choose it with --preset"
        )
    settings = {
        "scheme": scheme,
        "preset": presets[0],
        "trades": list(trade_factors(args.trades or DEFAULT_TRADES)),
        "terms": list(args.trade_terms),
        "optimizer": cell.get("run.optimizer"),
        "steps": cell.get("run.steps"),
        "system": cell.system(scheme),
    }
    return _start_run(args, "pareto", cell, settings)


def _pareto_rows(points) -> list[dict]:
    """The done points of a front as rows: trade, metrics in mm / N / N m, cost, gains."""
    rows = []
    for p in sorted(points, key=lambda p: p.trade):
        row = {
            "trade": p.trade,
            "tracking_rms_mm": 1e3 * p.tracking_rms,
            "force_rms_N": p.force_rms,
            "effort_rms_Nm": p.effort_rms,
            "cost": p.cost,
            "diverged": p.diverged,
            "evaluations": p.evaluations,
        }
        for name, values in p.gains.to_dict().items():
            row.update({f"{name}_{i + 1}": float(v) for i, v in enumerate(values)})
        rows.append(row)
    return rows


def _pareto(args) -> int:
    import jax

    from ..core.storage import write_json, write_rows_csv
    from ..model.gains import Gains, paper_gains
    from ..pictures import pareto_figure, save_figure
    from ..tuning.pareto import pareto_front, preset_scores

    folder, config, cell = _pareto_config(args)
    scheme = config["scheme"]
    scenario, system = cell.scenario(), cell.system(scheme)
    key = jax.random.key(cell.get("run.seed"))
    points_file = folder / "points.json"
    known = {}
    if points_file.exists():  # (a resumed run: the points it finished)
        redo = "delete it to re-tune every point"
        for entry in _read_json(points_file, redo, ("points",))["points"]:
            try:
                known[float(entry["trade"])] = Gains.from_dict(entry["gains"])
            except (KeyError, TypeError, ValueError) as err:
                raise ValueError(f"{points_file}: a bad point ({err}); {redo}") from None
    done = []

    def save(point):  # (after each point: an interrupted run keeps what it finished)
        done.append(point)
        rows = _pareto_rows(done)
        saved = [
            {"trade": p.trade, "gains": p.gains.to_dict(), "message": p.tune_message}
            for p in sorted(done, key=lambda p: p.trade)
        ]
        write_json(points_file, {"points": saved})
        write_rows_csv(folder / "pareto.csv", rows)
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
        paper_gains(config["preset"], scheme, system.K_pp),
        trades=config["trades"],
        terms=config["terms"],
        weights=cell.weights(),
        key=key,
        known=known,
        on_point=save,
        optimizer=config["optimizer"],
        steps=config["steps"],
    )
    presets = preset_scores(system, scenario, scheme, key=key)
    fig = pareto_figure(
        front,
        presets,
        title=f"{scheme}: tracking, force and effort ({' and '.join(config['terms'])} "
        "weights x trade)",
    )
    save_figure(fig, folder / "pareto.png")
    rows = _pareto_rows(front.points)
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
    print(f"run folder: {folder}")
    return 0


def _certificate_record(c) -> dict | None:
    """A :class:`~dajax.Certificate` as the JSON a run records (None: no certificate)."""
    if c is None:
        return None
    return {
        "stable": c.stable,
        "margin": c.margin,
        "zeta": c.zeta,
        "omega": c.omega,
        "worst_pose": c.worst + 1,
        "times": c.times,
        "growth": c.growth,
        "digital": c.digital,
        "coupling_margin": c.coupling_margin,
        "abscissa": c.abscissa,
        "residual": float(c.residual.max()),
    }


def _certificate_line(label: str, c: dict) -> str:
    """One line of a certificate's record (:func:`_certificate_record`)."""
    verdict = "stable" if c["stable"] else "NOT stable"
    growth = (
        f"spectral radius {max(c['growth']):.4f} per period"
        if c["digital"]
        else f"spectral abscissa {max(c['growth']):.4g} 1/s"
    )
    line = (
        f"{label:<36} {verdict:<10} margin {c['margin']:+.3f} (least damped mode: zeta "
        f"{c['zeta']:.3f} at {c['omega']:.3g} rad/s, pose {c['worst_pose']} of "
        f"{len(c['times'])}); {growth}"
    )
    if c["coupling_margin"] is not None:
        line += f"; coupling margin {c['coupling_margin']:+.3f}"
    if c["residual"] > EQUILIBRIUM_TOLERANCE:
        line += f"; no equilibrium found at some pose (residual {c['residual']:.2g})"
    return line


def _gradient_record(check) -> dict:
    """A :class:`~dajax.GradientCheck` as the JSON a run records."""
    return {
        "ok": check.ok,
        "warning": check.warning,
        "step": check.step,
        "tolerance": check.tolerance,
        **{k: getattr(check, k) for k in ("reverse", "forward", "richardson", "mismatch")},
        "cosine": check.cosine,
        "relative_error": check.relative_error,
    }


def _gradient_line(check: dict) -> str:
    """One line of a gradient check's record (:func:`_gradient_record`)."""
    agree = ", ".join(
        f"{pair} cosine {c:.9f} error {check['relative_error'][pair]:.2g}"
        for pair, c in check["cosine"].items()
    )
    verdict = (
        f"trusted (mismatch {max(check['mismatch']):.2g} <= {check['tolerance']:g})"
        if check["ok"]
        else f"WARNING: {check['warning']}"
    )
    return f"{verdict}; {agree}"


def _certify(args) -> int:
    from ..model.gains import paper_gains
    from ..tuning.certificates import certify

    if args.path is None:  # the presets
        cell = _cell(args)
        targets = [
            (f"{scheme} {case} preset", scheme, paper_gains(case, scheme, cell.system(scheme).K_pp))
            for scheme in cell.get("run.schemes")
            for case in DAMPING_CASES
        ]
    elif Path(args.path).is_dir():  # a tune run: its tuned gains, on its recorded cell
        folder = Path(args.path)
        config = _read_json(folder / "config.json", "not a tune run folder", ("command",))
        if config["command"] != "tune":
            raise ValueError(f"{folder}: not a tune run (its command is {config['command']!r})")
        cell = _recorded_cell(config, str(folder))
        files = sorted(folder.glob("gains_*.json"))
        if not files:
            raise ValueError(f"{folder}: no gains_*.json (the run has not finished a tuning)")
        targets = []
        for f in files:
            label = f.stem.removeprefix("gains_")  # (<scheme>-<preset>)
            scheme = label.rsplit("-", 1)[0]
            targets.append((f"{label} tuned", scheme, _load_gains(f, scheme)))
    else:  # a gains file, on the flags' cell (or --config's)
        cell = _cell(args)
        data = _read_gains_file(args.path)
        scheme = data.get("scheme") or _one_scheme(cell, "certify", "--schemes")
        targets = [(Path(args.path).name, scheme, _load_gains(args.path, scheme))]
    scenario = cell.scenario()
    mode = (
        f"digital control, {scenario.control_period_steps} steps of {scenario.dt:g} s"
        if scenario.control_period_steps
        else "continuous control"
    )
    print(f"frozen poses along the {float(scenario.motion_time):g} s move, {mode}:")
    unstable = 0
    for label, scheme, gains in targets:
        c = certify(cell.system(scheme), gains, scenario, scheme, poses=args.poses)
        unstable += not c.stable
        print(_certificate_line(label, _certificate_record(c)))
    return 0 if unstable == 0 else 3


def _is_margin(v) -> bool:
    """Whether ``v`` is a stability margin ``--require-stable`` takes: a number in [0, 1)."""
    return isinstance(v, int | float) and not isinstance(v, bool) and 0 <= v < 1


def _margin(text: str) -> float:
    """A stability margin from the command line (:func:`_is_margin`)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not _is_margin(value):
        raise argparse.ArgumentTypeError(f"must be a damping ratio in [0, 1), got {text!r}")
    return value


def _positive(kind):
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            what = "an integer" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"must be {what} > 0, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be finite, got {text}")
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return value

    return parse


class _HelpWithDefaults(argparse.HelpFormatter):
    """Help that shows each option's default, where it has one worth showing."""

    def _get_help_string(self, action):
        text = action.help or ""
        shown = action.default not in (None, False, argparse.SUPPRESS)
        if shown and action.option_strings and "%(default)" not in text:
            listed = isinstance(action.default, list)
            text += (
                f" (default: {' '.join(action.default)})" if listed else " (default: %(default)s)"
            )
        return text


def build_parser() -> argparse.ArgumentParser:
    # No abbreviated options: ``--resume`` checks which options were given by their names.
    parser = _Parser(
        prog="dajax",
        description=__doc__,
        allow_abbrev=False,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    float32 = dict(action="store_true", help="run in float32 (default float64)")
    parser.add_argument("--float32", **float32)
    sub = parser.add_subparsers(dest="command", required=True)

    def add(name, help_):
        command = sub.add_parser(
            name,
            help=help_,
            allow_abbrev=False,
            formatter_class=_HelpWithDefaults,
        )
        # (also after the command; SUPPRESS keeps a --float32 given before it)
        command.add_argument("--float32", **float32, default=argparse.SUPPRESS)
        return command

    motion_time = dict(
        type=_positive(float),
        default=PAPER_MOTION_TIME,
        help="duration of the leader's move [s], at most --horizon",
    )

    def add_scenario(command):
        """The scenario's flags: --horizon, --dt and --motion-time, each > 0."""
        command.add_argument(
            "--horizon", type=_positive(float), default=3.0, help="simulated time [s]"
        )
        command.add_argument(
            "--dt", type=_positive(float), default=1e-3, help="integration step [s]"
        )
        command.add_argument("--motion-time", **motion_time)

    sim = add(
        "simulate", "simulate the presets (the paper's cell, or --config's) and print their metrics"
    )
    sim.add_argument("--scheme", choices=SCHEMES, default="force_position", help="control scheme")
    sim.add_argument(
        "--case", choices=[*DAMPING_CASES, "all"], default="all", help="preset gains to simulate"
    )
    sim.add_argument("--horizon", type=float, default=3.0, help="simulated time [s]")
    sim.add_argument("--dt", type=float, default=1e-3, help="integration step [s]")
    sim.add_argument("--motion-time", **motion_time)
    sim.add_argument("--gains", metavar="JSON", help="simulate these gains instead of the presets")
    sim.add_argument(
        "--force", action="store_true", help="run --gains recorded for another scheme anyway"
    )
    config = dict(
        metavar="TOML",
        help="cell file: system, scenario, cost, run settings (dajax config --paper writes "
        "the paper's); a flag given on the command line overrides it",
    )
    sim.add_argument("--config", **config)
    sim.add_argument("--out", help="run folder for the plots (default runs/<name>)")
    sim.add_argument("--name", help="run name under runs/")
    sim.set_defaults(run=_simulate)
    no_animation = dict(action="store_true", help="write no animation (GIF) of the arms")
    sim.add_argument("--no-animation", **no_animation)

    for name, help_ in (
        ("tune", "tune the gains from the paper's presets"),
        ("sweep", "sweep the follower's (omega, zeta) and draw a heatmap"),
        ("pareto", "trace the trade between tracking, force and effort by re-tuning"),
    ):
        p = add(name, help_)
        add_scenario(p)
        p.add_argument("--config", **config)
        p.add_argument("--out", help="run folder (default runs/<name>)")
        p.add_argument("--name", help="run name under runs/")
        p.add_argument("--quiet", action="store_true", help="no progress bars")
        p.add_argument(
            "--resume",
            metavar="RUN",
            help="continue an interrupted run folder, with its own settings",
        )
    tune_p, sweep_p = sub.choices["tune"], sub.choices["sweep"]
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
        type=_positive(int),
        metavar="STEPS",
        help="rematerialise the gradient in chunks of STEPS steps (long horizons; same result)",
    )
    tune_p.add_argument(
        "--require-stable",
        type=_margin,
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
    tune_p.add_argument("--no-animation", **no_animation)
    tune_p.set_defaults(run=_tune)
    sweep_p.add_argument(
        "--scheme", choices=SCHEMES, default="force_position", help="control scheme"
    )
    for name in ("omega_min", "omega_max", "zeta_min", "zeta_max", "n_omega", "n_zeta"):
        field = CELL_FIELDS[f"sweep.{name}"]  # (its type, default and meaning: the cell's)
        unit = f" [{field.units[0]}]" if field.units not in (None, ("1",)) else ""
        sweep_p.add_argument(
            f"--{name.replace('_', '-')}",
            type=_positive(int if field.units is None else float),
            default=RUN_DEFAULTS[f"sweep.{name}"],
            help=field.comment + unit,
        )
    sweep_p.add_argument(
        "--chunk-size",
        type=_positive(int),
        default=RUN_DEFAULTS["sweep.chunk_size"],
        help="gain sets per compiled call",
    )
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
    sweep_p.set_defaults(run=_sweep)
    par_p = sub.choices["pareto"]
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
        type=_positive(float),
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
    for command, per in ((tune_p, "run"), (par_p, "point")):
        command.add_argument(
            "--steps", type=_positive(int), default=RUN_DEFAULTS["run.steps"],
            help=f"tuner steps per {per}",
        )  # fmt: skip
        command.add_argument(
            "--optimizer",
            choices=OPTIMIZERS,
            default=RUN_DEFAULTS["run.optimizer"],
            help="auto (lm where the cost is a sum of squares and the start does not diverge, "
            "else lbfgs), L-BFGS, Adam or Levenberg-Marquardt (lm)",
        )
    par_p.set_defaults(run=_pareto)
    anim_p = add("animate", "write a GIF (and an MP4, with ffmpeg) of the arms moving")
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
    anim_p.add_argument("--fps", type=_positive(float), default=FPS, help="frames per second")
    anim_p.add_argument("--out", help="folder for the files (default RUN, or the current folder)")
    anim_p.set_defaults(run=_animate)
    cert_p = add("certify", "the stability certificate of gains: presets, a tune run or a file")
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
    cert_p.add_argument("--poses", type=_positive(int), default=5, help="frozen poses on the move")
    add_scenario(cert_p)
    cert_p.add_argument("--config", **config)
    cert_p.set_defaults(run=_certify)
    cfg_p = add("config", "write the paper's cell file, or check one")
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
    cfg_p.set_defaults(run=_config)
    fig_p = add("figures", "regenerate every figure the README shows")
    fig_p.add_argument("--out", default="docs/figures", help="folder for the PNGs")
    fig_p.add_argument("--tune-steps", type=_positive(int), default=20, help="L-BFGS steps")
    fig_p.add_argument("--quiet", action="store_true", help="no progress bars")
    fig_p.set_defaults(run=_figures)
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    args.given = {a.split("=", 1)[0] for a in argv if a.startswith("--")}
    args.folder = None  # the run folder, once it holds a config.json
    global _running
    _running = args
    handlers = {}  # the previous ones, restored on the way out
    try:
        if threading.current_thread() is threading.main_thread():
            for sig in SIGNALS:
                handlers[sig] = signal.signal(sig, _on_signal)
        # (an application: XLA's flags are its to set, before JAX starts; dajax.core.xla_flags)
        add_xla_flags(ONE_FUNCTION_LOOPS)
        if not args.float32:
            import jax

            # The command line is an application: it picks float64 unless told otherwise.
            # (Importing the dajax package never changes JAX's configuration.)
            jax.config.update("jax_enable_x64", True)
        if args.command == "sweep":
            from ..core.jobs import start_job

            start_job(args.coordinator, args.num_processes, args.process_id, detect=args.detect_job)
        return args.run(args)
    except ValueError as err:
        if _out_of_memory(err):
            print(_memory_line(args, err), file=sys.stderr)
            return 1
        print(f"dajax {args.command}: error: {err}", file=sys.stderr)
        return 2
    except (MemoryError, RuntimeError) as err:  # (NumPy's and XLA's allocation failures)
        if not _out_of_memory(err):
            raise
        print(_memory_line(args, err), file=sys.stderr)
        return 1
    except BrokenPipeError:  # (stdout closed early, as by `| head`: nothing left to say)
        sys.stdout = open(os.devnull, "w")  # (so that the interpreter's flush at exit is quiet)
        return 0
    except OSError as err:
        print(f"dajax {args.command}: error: {err}", file=sys.stderr)
        return 1
    except Interrupted as stop:
        if _watchdog is not None:
            _watchdog.handled.set()
        print(_interrupted(args, stop.signum), file=sys.stderr)
        return 128 + stop.signum
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)


def _out_of_memory(err: BaseException) -> bool:
    """Whether ``err`` is an allocation failure (NumPy's MemoryError, XLA's
    RESOURCE_EXHAUSTED)."""
    return isinstance(err, MemoryError) or str(err).startswith("RESOURCE_EXHAUSTED")


def _memory_line(args, err: BaseException) -> str:
    """The one line of a command that ran out of memory."""
    said = str(err).splitlines()[0] if str(err) else type(err).__name__
    return (
        f"dajax {args.command}: error: out of memory ({said}); ask for less at once: a "
        "smaller sweep grid or --chunk-size, fewer robust plants, or a shorter horizon"
    )


def _interrupted(args, signum: int) -> str:
    """The one line printed when a signal stops a command."""
    said = f"dajax {args.command}: stopped by {signal.Signals(signum).name}"
    if args.command not in ("tune", "sweep"):
        return said
    if args.folder is None:
        return f"{said} before it wrote a run folder; nothing to resume"
    flag = "--float32 " if args.float32 else ""
    return (
        f"{said}; {args.folder} keeps every finished step; continue with: "
        f"dajax {flag}{args.command} --resume {shlex.quote(str(args.folder))}"
    )


def console() -> None:
    """The ``dajax`` command: :func:`main`, and after SIGINT or SIGTERM an exit that skips
    the interpreter's teardown, which can crash (SIGSEGV) when the signal stopped the command
    while XLA's threads were compiling. Everything was written and flushed by then."""
    global _watchdog

    def line(signum: int) -> str:
        if _running is None:
            return f"dajax: stopped by {signal.Signals(signum).name}"
        return _interrupted(_running, signum)

    # (only here, in the command's own process: main() also runs inside other programs,
    # a test or a notebook, which a watchdog must never exit)
    _watchdog = _Watchdog(line)
    unraisable = sys.unraisablehook

    def dropped(info):  # (the handler's exception, dropped in a GC callback: no traceback)
        if not isinstance(info.exc_value, Interrupted):
            unraisable(info)

    sys.unraisablehook = dropped
    try:
        code = main()
    finally:
        sys.unraisablehook = unraisable
        _watchdog.close()
        _watchdog = None
    if code in (128 + signal.SIGINT, 128 + signal.SIGTERM):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    console()
