"""The cell and scenario a run folder's ``config.json`` recorded, rebuilt to resume, animate
or certify the run (also for runs written before cell files, or before ``--motion-time``)."""

from __future__ import annotations

from ..model.scenario import paper_scenario
from .cell import FIELDS, Cell
from .specs import positive_number
from .values import check_value

#: The paper's move [s]: the default of ``--motion-time``.
PAPER_MOTION_TIME = 2.0


def recorded_cell(config: dict, where: str) -> Cell:
    """The cell a run folder's ``config.json`` recorded.

    Args:
        config: the run's config.json.
        where: the run, as errors name it.

    Returns:
        The recorded cell; for a run written before cell files, the paper's cell with its
        recorded horizon, dt, move and run settings.

    Raises:
        ValueError: the recorded cell has unknown keys or bad values.
    """
    recorded = config.get("cell")
    if recorded is None:
        return _cell_before_cell_files(config, where)
    if not isinstance(recorded, dict) or not set(recorded) <= set(FIELDS):
        unknown = sorted(set(recorded) - set(FIELDS)) if isinstance(recorded, dict) else recorded
        raise ValueError(f"{where}: config.json's cell has unknown keys {unknown!r}")
    origin = f"{where}: config.json's cell"
    return Cell(
        {k: check_value(k, v, origin) for k, v in recorded.items()},
        dict.fromkeys(recorded, origin),
    )


def _cell_before_cell_files(config: dict, where: str) -> Cell:
    """The paper's cell with the horizon, dt, move and run settings of a run recorded before
    cell files existed."""
    if "horizon" not in config:  # (a simulate run: its scenario only)
        config = {**config["scenario"], **config}
    sc = recorded_scenario(config)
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


def paper_run_scenario(horizon: float, dt: float, motion_time: float | None):
    """The paper's scenario; ``motion_time=None`` (a run folder written before
    ``--motion-time`` existed): the rule such runs used, the paper's move cut to the horizon."""
    if motion_time is None:
        motion_time = min(PAPER_MOTION_TIME, horizon)
    return paper_scenario(horizon=horizon, dt=dt, motion_time=motion_time)


def recorded_scenario(config: dict):
    """The scenario a run folder's ``config.json`` recorded (its ``scenario.motion_time``
    where present)."""
    scenario = config.get("scenario")
    recorded = scenario.get("motion_time") if isinstance(scenario, dict) else None
    if recorded is not None and not positive_number(recorded):
        raise ValueError(
            f"config.json's scenario.motion_time must be a number > 0 (or absent, in a run "
            f"recorded before --motion-time), got {recorded!r}"
        )
    motion_time = None if recorded is None else float(recorded)
    return paper_run_scenario(float(config["horizon"]), float(config["dt"]), motion_time)
