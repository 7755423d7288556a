"""Run folders: a new one for each run, its ``config.json``, and what a resumed run reads
back (its settings, its checkpoints, the results it finished), also in a multi-process job.

A run folder holds ``config.json`` (the command, its settings, the cell and what it built),
then the files the command writes, each atomically (``dajax.core.storage``), and the
checkpoints a stopped run continues from. ``dajax tune``, ``sweep``, ``pareto`` and
``simulate`` use these functions; so can a script or a notebook."""

from __future__ import annotations

import json
import shlex
import sys
import tempfile
import time
from pathlib import Path

from ..core.jobs import all_agree, broadcast_text, in_job, is_lead
from ..core.storage import load_checkpoint, remove_stale_partial_files, versions, write_json
from .problem import Problem
from .recorded import recorded_cell
from .specs import check_config


def new_run_folder(command: str, out=None, name=None) -> Path:
    """The folder of a new run, made and tried for writing before any computing.

    Args:
        command: the command (``"tune"``, ``"sweep"``, ...), which names a default folder.
        out: the folder (``--out``), or None.
        name: the run's name under ``runs/`` (``--name``), or None; with neither,
            ``runs/<command>-<time>``.

    Returns:
        The folder, which exists and holds no run.

    Raises:
        ValueError: it is a file, already holds a run (that run would be overwritten), or
            cannot be written.
    """
    if out or name:
        folder = Path(out) if out else Path("runs") / name
    else:
        base = folder = Path("runs") / f"{command}-{time.strftime('%Y%m%d-%H%M%S')}"
        for i in range(2, 1000):  # two runs in the same second get their own folders
            if not folder.exists():
                break
            folder = base.with_name(f"{base.name}-{i}")
    flag = "--out" if out else "--name"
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


def start_run(
    command: str,
    problem: Problem,
    settings: dict,
    *,
    out=None,
    name=None,
    float32: bool = False,
    config_file=None,
) -> tuple[Path, dict]:
    """Make the run folder of a new run and write its config.json.

    Args:
        command: the command that makes the run.
        problem: what it runs; its cell, scenario and weights are recorded.
        settings: the command's own settings (JSON-able), recorded first.
        out, name: where the folder is (``new_run_folder``).
        float32: whether the run computes in float32.
        config_file: the cell file it was read from, or None.

    Returns:
        (folder, config): the folder, and the config.json written into it.

    Raises:
        ValueError: the folder cannot be used (``new_run_folder``).
    """
    folder = new_run_folder(command, out, name)
    scenario = problem.scenario
    config = {
        "command": command,
        **settings,
        "horizon": scenario.horizon,
        "dt": scenario.dt,
        "float32": float32,
        "config_file": config_file,
        "cell": problem.cell.values,
        "scenario": scenario,
        "weights": problem.weights,
        "versions": versions(),
    }
    write_json(folder / "config.json", config)
    return folder, config


def resume_run(folder, command: str, spec: dict, float32: bool = False) -> dict:
    """The config.json of a run folder, to resume the run.

    The half-written files a stopped run left are removed, each named on stderr.

    Args:
        folder: the run folder.
        command: the command the run must be of.
        spec: the settings it must hold, ``spec[key] = (test, what it must be)``
            (``dajax.app.specs``).
        float32: whether this process computes in float32, as the run must have.

    Returns:
        The run's config.json.

    Raises:
        ValueError: there is no readable config.json, it is another command's, a setting
            fails ``spec``, or the run was made in the other float type.
    """
    folder = Path(folder)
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
    check_config(f"--resume {folder}", config, spec)
    for stale in remove_stale_partial_files(folder):
        print(f"dajax: removed {stale}, a file a stopped run left half-written", file=sys.stderr)
    if config.get("float32", False) != float32:
        flag = "--float32 " if config.get("float32", False) else ""
        raise ValueError(
            f"--resume {folder}: the run was made in {'float32' if flag else 'float64'}; "
            f"resume it with: dajax {flag}{command} --resume {shlex.quote(str(folder))}"
        )
    return config


def read_json(path: Path, what: str, keys=()):
    """A JSON object a run wrote, with ``keys``; raises ``ValueError`` naming ``path`` if it
    is unreadable or lacks them (``what``: what to do about it)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"corrupt {path} ({err}); {what}") from None
    if not isinstance(data, dict) or not set(keys) <= set(data):
        raise ValueError(f"corrupt {path} (not an object with {', '.join(keys)}); {what}")
    return data


def load_run_checkpoint(path: Path, kind, what: str):
    """The checkpoint a stopped run left.

    Args:
        path: its ``.npz`` file (an old ``.pkl`` beside it is never loaded, only named).
        kind: its type ([`TuneCheckpoint`][dajax.TuneCheckpoint], [`SweepCheckpoint`][dajax.SweepCheckpoint]).
        what: what to do about a corrupt one, for the error.

    Returns:
        The checkpoint, or None where there is none.

    Raises:
        ValueError: the file is corrupt, or not a ``kind``.
    """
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


def resuming(checkpoint: Path, what: str, run):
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


def job_run(start, on_folder=None) -> tuple:
    """``start()`` -> (folder, config, problem) of a new or resumed run; in a multi-process
    job only process 0 calls it (it alone writes the folder) and says which folder, or the
    error that stopped it, which the others raise too; they then read the run's config.json
    (``on_folder(folder)`` once they know it), and every process checks that all read the
    same one."""
    if not in_job():
        return start()
    said = None
    if is_lead():
        try:
            folder, config, problem = start()
            said = json.dumps({"folder": str(folder)})
        except BaseException as err:  # (the others must hear of it, whatever it is)
            broadcast_text(json.dumps({"error": f"process 0: {err}"}))
            raise
    said = json.loads(broadcast_text(said))
    if "error" in said:
        raise ValueError(said["error"])
    folder = Path(said["folder"])
    if on_folder is not None:
        on_folder(folder)
    try:
        text = (folder / "config.json").read_text()
    except OSError as err:
        text = f"unreadable: {err}"
    same_in_every_process(f"{folder / 'config.json'}", text)
    if is_lead():
        return folder, config, problem
    config = json.loads(text)
    return folder, config, Problem(recorded_cell(config, str(folder)))


def same_in_every_process(what: str, text: str) -> None:
    """Raise ``ValueError`` in every process of a job unless all of them read the same
    ``text`` from ``what``; nothing outside a job."""
    if not all_agree(text):
        raise ValueError(
            f"the processes of the job read different contents from {what}: the run folder "
            "must be on a filesystem that every process sees, and no other run may write it"
        )
