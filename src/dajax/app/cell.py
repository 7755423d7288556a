"""A cell file: one robot cell, its task, its cost and its runs, described in TOML.

Every field is optional: a missing one keeps the paper's value (for ``system.K_pp``, the
stiff sensor in the force schemes and the soft material in the position schemes). A number
is in the unit :data:`FIELDS` gives it (the template of :func:`paper_cell_toml` says it on
each line); a string ``"<number> <unit>"`` in another unit of the same kind is converted
(``dt = "0.5 ms"``, ``x_end = ["1.8 m", "0 m", "5 deg"]``). Unknown tables and keys, a unit
of the wrong kind and a value out of its range are refused with ``ValueError`` naming the
key and its line. Reading a cell file executes nothing (``tomllib``).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import sys
from pathlib import Path
from typing import Any, NamedTuple

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover (Python 3.10)
    import tomli as tomllib

#: Units a number may be given in, per kind, with their factor to the first (SI) one.
UNITS = {
    "s": {"s": 1.0, "ms": 1e-3},
    "m": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
    "rad": {"rad": 1.0, "mrad": 1e-3, "deg": math.pi / 180},
    "kg": {"kg": 1.0, "g": 1e-3},
    "kg m^2": {"kg m^2": 1.0},
    "N": {"N": 1.0},
    "N m": {"N m": 1.0},
    "N/m": {"N/m": 1.0, "kN/m": 1e3},
    "N m/rad": {"N m/rad": 1.0},
    "m/s^2": {"m/s^2": 1.0},
    "rad/s": {"rad/s": 1.0, "deg/s": math.pi / 180},
    "N/s": {"N/s": 1.0},
    "N m/s": {"N m/s": 1.0},
    "1": {},  # dimensionless: plain numbers only
}

#: The largest integer a cell file's integer keys take (steps, counts, seeds, periods): one
#: that every JAX integer type, and a 32-bit PRNG seed, holds.
MAX_INT = 2**31 - 1

#: What a field must be: (test, how to say it).
_RULES = {
    "positive": (lambda v: math.isfinite(v) and v > 0, "> 0"),
    "nonnegative": (lambda v: math.isfinite(v) and v >= 0, ">= 0"),
    "finite": (math.isfinite, "finite"),
    "limit": (lambda v: v > 0, "> 0 (inf: no limit)"),  # (NaN fails)
    "fraction": (lambda v: 0 <= v < 1, "in [0, 1)"),
}


class Field(NamedTuple):
    """One key of a cell file: ``units`` (one kind per element; a scalar has one), whether
    a scalar is repeated for each joint (``per_joint``), its ``rule`` (a :data:`_RULES`
    name, ``"int>=0"``, ``"int>0"``, or the tuple of valid strings), ``many`` (a list of
    those strings) and a ``comment`` for the template."""

    units: tuple[str, ...] | None
    rule: Any
    comment: str
    per_joint: bool = False
    many: bool = False


def _arm(which: str) -> dict[str, Field]:
    return {
        f"system.{which}.lengths": Field(("m",) * 3, "positive", "link lengths"),
        f"system.{which}.masses": Field(("kg",) * 3, "positive", "link masses"),
        f"system.{which}.inertias": Field(
            ("kg m^2",) * 3, "positive", "link inertias about their centres"
        ),
        f"system.{which}.base": Field(("m",) * 2, "finite", "joint 1 in the world frame (x, y)"),
    }


def _fields() -> dict[str, Field]:
    from ..model.gains import DAMPING_CASES
    from ..model.system import SCHEMES
    from ..tuning.costs import TERMS
    from ..tuning.robust import RISKS
    from ..tuning.tuner import OPTIMIZERS

    pose, wrench = ("m", "m", "rad"), ("N", "N", "N m")
    fields = {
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
        "scenario.dt": Field(("s",), "positive", "integration step"),
        "scenario.horizon": Field(("s",), "positive", "simulated time, whole steps"),
        "scenario.motion_time": Field(("s",), "positive", "leader's move, at most the horizon"),
        "scenario.x_start": Field(pose, "finite", "object centre's start pose (x, y, phi)"),
        "scenario.x_end": Field(pose, "finite", "object centre's end pose"),
        "scenario.w0": Field(wrench, "finite", "contact wrench at the start (fx, fy, m)"),
        "scenario.w_d": Field(wrench, "finite", "desired contact wrench"),
        "scenario.max_joint_speed": Field(("rad/s",), "positive", "faster is divergence"),
        "scenario.max_wrench": Field(("N",), "positive", "larger is divergence"),
        "scenario.sigma_q": Field(
            ("rad",) * 3, "nonnegative", "joint-angle noise (std)", per_joint=True
        ),
        "scenario.sigma_qd": Field(
            ("rad/s",) * 3, "nonnegative", "joint-rate noise (std)", per_joint=True
        ),
        "scenario.sigma_w": Field(wrench, "nonnegative", "wrench noise (std)", per_joint=True),
        "scenario.sigma_w_rate": Field(
            ("N/s", "N/s", "N m/s"), "nonnegative", "wrench-rate noise (std)", per_joint=True
        ),
        "scenario.control_period_steps": Field(
            None, "int>=0", "0: continuous control; p: sampled every p steps, held"
        ),
    }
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
    fields.update(
        {
            "run.schemes": Field(None, tuple(SCHEMES), "control schemes", many=True),
            "run.presets": Field(
                None, tuple(DAMPING_CASES), "preset gains (tune: starts)", many=True
            ),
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
            "robust.spread_links": Field(
                ("1",), "fraction", "relative spread, link masses, inertias"
            ),
            "robust.spread_payload": Field(("1",), "fraction", "relative spread, payload"),
            "robust.spread_K_pp": Field(("1",), "fraction", "relative spread, stiffness"),
            "robust.risk": Field(None, tuple(RISKS), "risk measure over the plants"),
            "robust.alpha": Field(("1",), "fraction", "CVaR level"),
        }
    )
    return fields


FIELDS: dict[str, Field] = _fields()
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


@dataclasses.dataclass(frozen=True)
class Cell:
    """The settings of a cell file (and of the command line that overrides it).

    values: ``{"table.key": value}``, numbers in SI units (lists for vectors), JSON-able.
    origins: where each value came from (``"cell.toml line 12"``, ``"--dt"``), for errors.
    """

    values: dict
    origins: dict

    def where(self, name: str) -> str:
        """Where ``name``'s value came from (its line, or its flag)."""
        paper = name.startswith(("system.", "scenario.", "cost."))
        return self.origins.get(name, "the paper's value" if paper else "the default")

    def said(self, name: str, unit: str = "") -> str:
        """A setting as an error message names it: ``--flag value unit`` when the command line
        set it (``(its default)`` when a flag's default did), ``table.key = value unit (file
        line N)`` otherwise."""
        value, origin = self.get(name), self.where(name)
        shown = f"{value:g}" if isinstance(value, int | float) else str(value)
        shown += f" {unit}" if unit else ""
        if origin.startswith("--"):
            flag = origin.removesuffix("'s default")
            return f"{flag} {shown}" + (" (its default)" if flag != origin else "")
        return f"{name} = {shown} ({origin})"

    def get(self, name: str, default=None):
        """The value of ``name``; else ``default``, else :data:`RUN_DEFAULTS`'s."""
        if name in self.values:
            return self.values[name]
        return RUN_DEFAULTS.get(name) if default is None else default

    def with_values(self, values: dict, origins: dict) -> Cell:
        """A copy with ``values`` (``{"table.key": value}``, already in SI units and checked
        by their source: the command line's parser) replacing its own, each recorded as coming
        from ``origins[name]`` (a flag)."""
        return Cell({**self.values, **values}, {**self.origins, **origins})

    @property
    def robust(self) -> bool:
        """Whether the cell asks for robust tuning (it has a ``[robust]`` table)."""
        return any(name.startswith("robust.") for name in self.values)

    def system(self, scheme: str):
        """The :class:`~dajax.DualArm` of the cell for ``scheme`` (the paper's where not given)."""
        from ..model.system import Arm, DualArm, Payload, paper_system

        base = paper_system(scheme)
        parts = {}
        for part, cls in (("leader", Arm), ("follower", Arm), ("payload", Payload)):
            given = self._table(f"system.{part}")
            parts[part] = self._built(cls, given, f"system.{part}", getattr(base, part))
        parts.update(self._table("system"))
        return self._built(DualArm, parts, "system", base)

    def scenario(self):
        """The :class:`~dajax.Scenario` of the cell (the paper's where not given)."""
        from ..model.scenario import paper_scenario

        self.check_move()
        return self._built(paper_scenario, self._table("scenario"), "scenario", None)

    def check_move(self) -> None:
        """Refuse a horizon shorter than the leader's move, naming where both came from."""
        from ..model.scenario import Scenario

        horizon = float(self.get("scenario.horizon", Scenario.horizon))
        move = float(self.get("scenario.motion_time", Scenario.motion_time))
        if 0 < horizon < math.inf and move > horizon * (1 + 1e-6):  # (else Scenario's error)
            raise ValueError(
                f"the horizon, {self.said('scenario.horizon', 's')}, is shorter than the "
                f"leader's move, {self.said('scenario.motion_time', 's')}; give a move of at "
                f"most {horizon:g} s, or a longer horizon"
            )

    def weights(self):
        """The :class:`~dajax.CostWeights` of the cell (the defaults where not given)."""
        from ..tuning.costs import CostWeights

        return self._built(CostWeights, self._table("cost"), "cost", None)

    def spread(self) -> dict[str, float]:
        """The relative spreads of :func:`~dajax.sample_systems`, per group."""
        return {g: float(self.get(f"robust.spread_{g}")) for g in ("links", "payload", "K_pp")}

    def _table(self, table: str) -> dict:
        """The given keys directly in ``table`` (not in its sub-tables)."""
        out = {}
        for name, value in self.values.items():
            head, key = name.rsplit(".", 1)
            if head == table:
                out[key] = value
        return out

    def _built(self, make, given: dict, table: str, base):
        """``make(**given)`` (or ``dataclasses.replace(base, **given)``), with the error of a
        value the constructor refuses naming the key and its origin."""
        try:
            if base is not None:
                return dataclasses.replace(base, **given)
            return make(**given)
        except ValueError as err:
            # (the keys the message names: "Scenario.horizon=3.0 ... dt=0.007" names two)
            named = re.findall(r"\b(?:[A-Z][A-Za-z]*\.)?([a-z_][A-Za-z_]*)=", str(err))
            named += re.findall(r"\b[A-Z][A-Za-z]*\.(\w+)", str(err))
            keys = [f"{table}.{k}" for k in dict.fromkeys(named) if f"{table}.{k}" in FIELDS]
            keys = keys or [f"{table}.{k}" for k in given]
            origins = list(dict.fromkeys(self.where(k) for k in keys))
            if all(o.startswith("--") for o in origins):  # (flags only: they say it)
                raise
            where = " and ".join(origins)
            raise ValueError(f"{where}: {err}") from None


def read_cell(path) -> Cell:
    """The :class:`Cell` of the TOML file at ``path``; ``ValueError`` naming the file, the
    key and its line for anything it cannot use."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # (a byte-order mark, as some editors write)
    except FileNotFoundError:
        raise ValueError(f"cell file {str(path)!r}: no such file") from None
    except IsADirectoryError:
        raise ValueError(f"cell file {str(path)!r}: a folder, not a file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"cell file {str(path)!r}: cannot read it ({err})") from None
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: not valid TOML ({err})") from None
    lines = _key_lines(text)
    values, origins = {}, {}
    for name, value in _leaves(document, path, lines):
        origins[name] = f"{path} line {_line(lines, name)}"
        values[name] = _checked(name, value, origins[name])
    if "robust" in document and not any(n.startswith("robust.") for n in values):
        # (an empty [robust] table: robust tuning with the defaults, recorded as given)
        values["robust.plants"] = RUN_DEFAULTS["robust.plants"]
        origins["robust.plants"] = f"{path} line {_line(lines, 'robust')}"
    return Cell(values, origins)


def _key_lines(text: str) -> dict[str, int]:
    """The line (1-based) of each ``table.key`` and ``[table]`` header of a TOML text
    written one key per line (as the template is)."""
    lines, table = {}, ""
    for number, line in enumerate(text.splitlines(), 1):
        header = re.match(r"\s*\[\[?\s*([A-Za-z0-9_.\-\"' ]+?)\s*\]", line)
        if header:
            table = re.sub(r"[\s\"']+", "", header.group(1))  # (quoted parts too)
            lines.setdefault(table, number)
            continue
        key = re.match(r"\s*([A-Za-z0-9_.\-\"' ]+?)\s*=", line)
        if key:
            bare = re.sub(r"[\s\"']+", "", key.group(1))
            name = f"{table}.{bare}" if table else bare
            lines.setdefault(name, number)
    return lines


def _line(lines: dict, name: str):
    """The line of ``name``, else of the nearest table above it (an inline table)."""
    while name not in lines and "." in name:
        name = name.rsplit(".", 1)[0]
    return lines.get(name, "?")


def _leaves(document: dict, path: Path, lines: dict, prefix: str = ""):
    """``(name, value)`` of each field in a parsed document; unknown names refused."""
    for key, value in document.items():
        name = f"{prefix}{key}"
        if name in FIELDS:
            yield name, value
        elif isinstance(value, dict) and name in TABLES:
            yield from _leaves(value, path, lines, f"{name}.")
        else:
            where = f"{path} line {_line(lines, name)}"
            if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
                raise ValueError(
                    f"{where}: [[{name}]] is an array of tables; a cell file has one of each "
                    f"table: write [{name}]"
                )
            if isinstance(value, dict):
                close = difflib.get_close_matches(name, TABLES, n=1)
                hint = f" (did you mean [{close[0]}]?)" if close else ""
                raise ValueError(
                    f"{where}: unknown table [{name}]{hint}; the tables are "
                    + ", ".join(f"[{t}]" for t in TABLES)
                )
            table = prefix.rstrip(".")
            if not table:
                homes = [f"[{n.rsplit('.', 1)[0]}]" for n in FIELDS if n.endswith(f".{key}")]
                raise ValueError(
                    f"{where}: key {key} outside a table; every key belongs in one"
                    + (f" ({key} is in {', '.join(homes)})" if homes else "")
                )
            known = [n.rsplit(".", 1)[1] for n in FIELDS if n.rsplit(".", 1)[0] == table]
            close = difflib.get_close_matches(key, known, n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise ValueError(f"{where}: unknown key {name}{hint}; [{table}] has {', '.join(known)}")


def _checked(name: str, value, where: str):
    """``value`` of field ``name`` checked and in SI units (a float, a list of floats, an
    int, a string or a list of strings); ``ValueError`` starting with ``where``."""
    field = FIELDS[name]
    rule = field.rule
    if isinstance(rule, tuple):  # one string of a set, or a list of them
        valid = ", ".join(rule)
        if field.many:
            ok = isinstance(value, list) and value and all(v in rule for v in value)
            if not ok or len(set(value)) != len(value):
                raise ValueError(
                    f"{where}: {name} must be a list of distinct names from {valid}, got {value!r}"
                )
            return list(value)
        if value not in rule:
            raise ValueError(f"{where}: {name} must be one of {valid}, got {value!r}")
        return value
    if rule in ("int>=0", "int>0"):
        low = 0 if rule == "int>=0" else 1
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= MAX_INT:
            raise ValueError(
                f"{where}: {name} must be an integer from {low} to {MAX_INT}, got {value!r}"
            )
        return value
    units = field.units
    if len(units) == 1:
        return _number(name, value, units[0], rule, where)
    if field.per_joint and not isinstance(value, list):
        if isinstance(value, str) and len(set(units)) > 1:  # (one unit cannot fit them all)
            raise ValueError(
                f"{where}: {name} has entries in {', '.join(units)}: give a plain number for "
                f"every joint, or a list of 3, got {value!r}"
            )
        return [_number(name, value, u, rule, where) for u in units]
    if not isinstance(value, list) or len(value) != len(units):
        shown = ", ".join(units)
        raise ValueError(
            f"{where}: {name} must be a list of {len(units)} numbers [{shown}]"
            + (" or one number for every joint" if field.per_joint else "")
            + f", got {value!r}"
        )
    return [
        _number(f"{name}[{i}]", v, u, rule, where) for i, (v, u) in enumerate(zip(value, units))
    ]


def _number(name: str, value, unit: str, rule: str, where: str) -> float:
    """One number in ``unit`` (a plain number, or a ``"<number> <unit>"`` string in a unit of
    the same kind), checked against ``rule``."""
    test, said = _RULES[rule]
    shown_unit = "" if unit == "1" else f" [{unit}]"
    if isinstance(value, str) and unit == "1":
        raise ValueError(f"{where}: {name} is dimensionless: give a plain number, got {value!r}")
    if isinstance(value, str):
        match = re.fullmatch(r"\s*([-+]?(?:[0-9.]+(?:[eE][-+]?[0-9]+)?|inf))\s*(.*?)\s*", value)
        units = UNITS[unit]
        if not match or not match.group(2):
            raise ValueError(
                f"{where}: {name} must be a number{shown_unit} or a string '<number> <unit>', "
                f"got {value!r}"
            )
        given = re.sub(r"\s+", " ", match.group(2))
        if given not in units:
            raise ValueError(
                f"{where}: {name} is in {unit}; {given!r} is not a unit of that kind "
                f"(units: {', '.join(units)}), got {value!r}"
            )
        try:
            number = float(match.group(1)) * units[given]
        except ValueError:
            raise ValueError(f"{where}: {name}: {value!r} is not a number") from None
    elif isinstance(value, int | float) and not isinstance(value, bool):
        try:
            number = float(value)
        except OverflowError:  # (TOML integers have no bound in tomllib)
            raise ValueError(
                f"{where}: {name} is too large, got an integer of {len(str(value))} digits"
            ) from None
    else:
        raise ValueError(f"{where}: {name} must be a number{shown_unit}, got {value!r}")
    if not test(number):
        raise ValueError(f"{where}: {name} must be {said}{shown_unit}, got {value!r}")
    return number


#: The keys whose paper value depends on the scheme: a template for no one scheme leaves
#: them out (commented), so that each command uses them as without a file.
_PER_SCHEME = ("system.K_pp", "run.schemes")


def paper_cell_toml(scheme: str | None = None) -> str:
    """The paper's cell as a commented TOML template: every field, one line each, with its
    unit and meaning; the ``[robust]`` table commented out. With ``scheme=None``, ``K_pp``
    and ``run.schemes`` are commented out too (absent, each command does as without a file:
    the stiff sensor in the force schemes, the soft material in the position ones); with a
    scheme, they are that scheme's."""
    from ..model.scenario import paper_scenario
    from ..model.system import check_scheme, paper_system
    from ..tuning.costs import CostWeights

    shown = "force_position" if scheme is None else check_scheme(scheme)
    objects = {"system": paper_system(shown), "scenario": paper_scenario(), "cost": CostWeights()}
    defaults = {**RUN_DEFAULTS, "run.schemes": [shown]}
    what = "every scheme" if scheme is None else f"the {scheme} scheme"
    out = [
        "# A dajax cell file: the paper's cell (Table 1, with the assumptions of docs/model.md)",
        f"# for {what}. Every key is optional: a missing one keeps the paper's value (the",
        "# default, for [run] and [sweep]). Numbers are in the unit the comment gives; a string",
        '# in another unit of the same kind is converted (dt = "0.5 ms", x_end = ["1.8 m",',
        '# "0 m", "5 deg"]). Use: dajax tune --config cell.toml (a flag given on the command line',
        "# overrides the file).",
    ]
    table = None
    for name, field in FIELDS.items():
        head, key = name.rsplit(".", 1)
        robust = head == "robust"
        if head != table:
            table = head
            out.append("")
            if robust:
                out.append("# Robust tuning (dajax tune): uncomment the table to tune over sampled")
                out.append("# plants around this cell, the controllers believing the cell itself.")
            out.append(f"{'# ' if robust else ''}[{head}]")
        if name in defaults:
            value = defaults[name]
        else:
            obj = objects[head.split(".")[0]]
            for part in name.split(".")[1:]:
                obj = getattr(obj, part)
            value = obj
        unit = "" if field.units is None or field.units == ("1",) else _unit_text(field.units)
        comment = field.comment
        off = robust or (scheme is None and name in _PER_SCHEME)
        if scheme is None and name in _PER_SCHEME:
            comment = {
                "system.K_pp": "contact stiffness; absent: the paper's, this in the force "
                "schemes, 100, 100, 10 in the position schemes",
                "run.schemes": "absent: tune both, simulate and sweep force_position",
            }[name]
        line = f"{key} = {_toml_value(value)}"
        out.append(f"{'# ' if off else ''}{line:<44} # {unit}{comment}")
    return "\n".join(out) + "\n"


def _unit_text(units: tuple[str, ...]) -> str:
    return f"[{units[0] if len(set(units)) == 1 else ', '.join(units)}] "


def _toml_value(value) -> str:
    import numpy as np

    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list) and value and isinstance(value[0], str):
        return "[" + ", ".join(f'"{v}"' for v in value) + "]"
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    arr = np.asarray(value, dtype=float)
    text = [("inf" if np.isinf(v) else f"{v:.6g}") for v in arr.ravel()]
    text = [t if ("." in t or "e" in t or t == "inf") else f"{t}.0" for t in text]
    return text[0] if arr.ndim == 0 else "[" + ", ".join(text) + "]"
