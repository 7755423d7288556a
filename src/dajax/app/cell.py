"""A cell file: one robot cell, its task, its cost and its runs, described in TOML.

Every field is optional: a missing one keeps the paper's value (for ``system.K_pp``, the
stiff sensor in the force schemes and the soft material in the position schemes). A number
is in the unit ``FIELDS`` gives it (the template of ``paper_cell_toml`` says it on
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

from ..model.scenario import Scenario, paper_scenario
from ..model.system import Arm, DualArm, Payload, paper_system
from ..tuning.costs import CostWeights
from .fields import FIELDS, RUN_DEFAULTS, TABLES
from .template import paper_cell_toml
from .values import UNITS, check_value

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover (Python 3.10)
    import tomli as tomllib

__all__ = [
    "FIELDS",
    "RUN_DEFAULTS",
    "TABLES",
    "UNITS",
    "Cell",
    "paper_cell_toml",
    "read_cell",
]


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
        """The value of ``name``; else ``default``, else ``RUN_DEFAULTS``'s."""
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
        """The [`DualArm`][dajax.DualArm] of the cell for ``scheme`` (the paper's where not given)."""
        base = paper_system(scheme)
        parts = {}
        for part, cls in (("leader", Arm), ("follower", Arm), ("payload", Payload)):
            given = self._table(f"system.{part}")
            parts[part] = self._built(cls, given, f"system.{part}", getattr(base, part))
        parts.update(self._table("system"))
        return self._built(DualArm, parts, "system", base)

    def scenario(self):
        """The [`Scenario`][dajax.Scenario] of the cell (the paper's where not given)."""
        self.check_move()
        return self._built(paper_scenario, self._table("scenario"), "scenario", None)

    def check_move(self) -> None:
        """Refuse a horizon shorter than the leader's move, naming where both came from."""
        horizon = float(self.get("scenario.horizon", Scenario.horizon))
        move = float(self.get("scenario.motion_time", Scenario.motion_time))
        if 0 < horizon < math.inf and move > horizon * (1 + 1e-6):  # (else Scenario's error)
            raise ValueError(
                f"the horizon, {self.said('scenario.horizon', 's')}, is shorter than the "
                f"leader's move, {self.said('scenario.motion_time', 's')}; give a move of at "
                f"most {horizon:g} s, or a longer horizon"
            )

    def weights(self):
        """The [`CostWeights`][dajax.CostWeights] of the cell (the defaults where not given)."""
        return self._built(CostWeights, self._table("cost"), "cost", None)

    def spread(self) -> dict[str, float]:
        """The relative spreads of [`sample_systems`][dajax.sample_systems], per group."""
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
    """The ``Cell`` of the TOML file at ``path``; ``ValueError`` naming the file, the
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
        values[name] = check_value(name, value, origins[name])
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
