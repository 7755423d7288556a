"""The keys of a cell file: for each ``table.key``, its units, its rule and its meaning, and
the defaults of the ``run``, ``sweep`` and ``robust`` tables (a data table)."""

from __future__ import annotations

from typing import Any, NamedTuple

from ..model.gains import DAMPING_CASES
from ..model.system import SCHEMES
from ..tuning.costs import TERMS
from ..tuning.optimizers import OPTIMIZERS
from ..tuning.robust import RISKS


class Field(NamedTuple):
    """One key of a cell file: ``units`` (one kind per element; a scalar has one), whether
    a scalar is repeated for each joint (``per_joint``), its ``rule`` (a
    ``dajax.app.values.RULES`` name, ``"int>=0"``, ``"int>0"``, or the tuple of valid
    strings), ``many`` (a list of those strings) and a ``comment`` for the template."""

    units: tuple[str, ...] | None
    rule: Any
    comment: str
    per_joint: bool = False
    many: bool = False


_POSE, _WRENCH = ("m", "m", "rad"), ("N", "N", "N m")


def _arm(which: str) -> dict[str, Field]:
    return {
        f"system.{which}.lengths": Field(("m",) * 3, "positive", "link lengths"),
        f"system.{which}.masses": Field(("kg",) * 3, "positive", "link masses"),
        f"system.{which}.inertias": Field(
            ("kg m^2",) * 3, "positive", "link inertias about their centres"
        ),
        f"system.{which}.base": Field(("m",) * 2, "finite", "joint 1 in the world frame (x, y)"),
    }


def _system_fields() -> dict[str, Field]:
    return {
        "system.gravity": Field(("m/s^2",), "nonnegative", "gravity along -y"),
        "system.K_pp": Field(
            ("N/m", "N/m", "N m/rad"),
            "positive",
            "contact stiffness",
        ),
        "system.tau_max_a": Field(
            ("N m",) * 3, "limit", "follower's torque limits", per_joint=True
        ),
        "system.tau_max_b": Field(("N m",) * 3, "limit", "leader's torque limits", per_joint=True),
        **_arm("leader"),
        **_arm("follower"),
        "system.payload.length": Field(("m",), "positive", "from the leader's end to the contact"),
        "system.payload.mass": Field(("kg",), "positive", "object's mass"),
        "system.payload.inertia": Field(("kg m^2",), "positive", "about its centre"),
    }


def _scenario_fields() -> dict[str, Field]:
    return {
        "scenario.dt": Field(("s",), "positive", "integration step"),
        "scenario.horizon": Field(("s",), "positive", "simulated time, whole steps"),
        "scenario.motion_time": Field(("s",), "positive", "leader's move, at most the horizon"),
        "scenario.x_start": Field(_POSE, "finite", "object centre's start pose (x, y, phi)"),
        "scenario.x_end": Field(_POSE, "finite", "object centre's end pose"),
        "scenario.w0": Field(_WRENCH, "finite", "contact wrench at the start (fx, fy, m)"),
        "scenario.w_d": Field(_WRENCH, "finite", "desired contact wrench"),
        "scenario.max_joint_speed": Field(("rad/s",), "positive", "faster is divergence"),
        "scenario.max_wrench": Field(("N",), "positive", "larger is divergence"),
        "scenario.sigma_q": Field(
            ("rad",) * 3, "nonnegative", "joint-angle noise (std)", per_joint=True
        ),
        "scenario.sigma_qd": Field(
            ("rad/s",) * 3, "nonnegative", "joint-rate noise (std)", per_joint=True
        ),
        "scenario.sigma_w": Field(_WRENCH, "nonnegative", "wrench noise (std)", per_joint=True),
        "scenario.sigma_w_rate": Field(
            ("N/s", "N/s", "N m/s"), "nonnegative", "wrench-rate noise (std)", per_joint=True
        ),
        "scenario.control_period_steps": Field(
            None, "int>=0", "0: continuous control; p: sampled every p steps, held"
        ),
    }


def _cost_fields() -> dict[str, Field]:
    fields = {}
    for term in TERMS:
        fields[f"cost.{term}"] = Field(("1",), "nonnegative", f"weight of the {term} term")
    scales = {
        "position_scale": ("m", "position error worth one unit"),
        "orientation_scale": ("rad", "orientation error worth one unit"),
        "force_scale": ("N", "force error worth one unit"),
        "moment_scale": ("N m", "moment error worth one unit"),
        "torque_scale": ("N m", "feedback torque worth one unit"),
        "torque_rate_scale": ("N m/s", "torque rate worth one unit"),
    }
    for name, (unit, comment) in scales.items():
        fields[f"cost.{name}"] = Field((unit,), "positive", comment)
    return fields


def _run_fields() -> dict[str, Field]:
    """The ``run``, ``sweep`` and ``robust`` tables: how the commands run the cell."""
    return {
        "run.schemes": Field(None, tuple(SCHEMES), "control schemes", many=True),
        "run.presets": Field(None, tuple(DAMPING_CASES), "preset gains (tune: starts)", many=True),
        "run.optimizer": Field(None, tuple(OPTIMIZERS), "tuner"),
        "run.steps": Field(None, "int>0", "tuner steps per run"),
        "run.grad_checkpoint": Field(None, "int>=0", "0: off; n: remat every n steps"),
        "run.seed": Field(None, "int>=0", "seed of the noise and of the sampled plants"),
        "sweep.omega_min": Field(("rad/s",), "positive", "lowest follower omega"),
        "sweep.omega_max": Field(("rad/s",), "positive", "highest follower omega"),
        "sweep.n_omega": Field(None, "int>0", "grid points in omega"),
        "sweep.zeta_min": Field(("1",), "positive", "lowest follower zeta"),
        "sweep.zeta_max": Field(("1",), "positive", "highest follower zeta"),
        "sweep.n_zeta": Field(None, "int>0", "grid points in zeta"),
        "sweep.chunk_size": Field(None, "int>0", "gain sets per compiled call"),
        "robust.plants": Field(None, "int>0", "sampled plants"),
        "robust.spread_links": Field(("1",), "fraction", "relative spread, link masses, inertias"),
        "robust.spread_payload": Field(("1",), "fraction", "relative spread, payload"),
        "robust.spread_K_pp": Field(("1",), "fraction", "relative spread, stiffness"),
        "robust.risk": Field(None, tuple(RISKS), "risk measure over the plants"),
        "robust.alpha": Field(("1",), "fraction", "CVaR level"),
    }


#: Every key of a cell file, in the template's order.
FIELDS: dict[str, Field] = {
    **_system_fields(),
    **_scenario_fields(),
    **_cost_fields(),
    **_run_fields(),
}
#: The tables of a cell file, in the template's order.
TABLES = tuple(dict.fromkeys(name.rsplit(".", 1)[0] for name in FIELDS))

#: Values of the ``run``, ``sweep`` and ``robust`` tables where a file and the command line
#: give none (the command line's defaults).
RUN_DEFAULTS = {
    "run.schemes": ["force_position", "position_position"],
    "run.presets": ["overdamped", "critical", "underdamped"],
    "run.optimizer": "auto",
    "run.steps": 30,
    "run.grad_checkpoint": 0,
    "run.seed": 0,
    "sweep.omega_min": 10.0,
    "sweep.omega_max": 300.0,
    "sweep.n_omega": 24,
    "sweep.zeta_min": 0.1,
    "sweep.zeta_max": 5.0,
    "sweep.n_zeta": 16,
    "sweep.chunk_size": 64,
    "robust.plants": 16,
    "robust.spread_links": 0.2,
    "robust.spread_payload": 0.2,
    "robust.spread_K_pp": 0.2,
    "robust.risk": "mean",
    "robust.alpha": 0.9,
}
