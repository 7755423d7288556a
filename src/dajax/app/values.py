"""The values of a cell file's keys: each checked against its field's rule and converted to SI
units (a number, or a string ``"<number> <unit>"`` in a unit of the same kind)."""

from __future__ import annotations

import math
import re

from .fields import FIELDS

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
RULES = {
    "positive": (lambda v: math.isfinite(v) and v > 0, "> 0"),
    "nonnegative": (lambda v: math.isfinite(v) and v >= 0, ">= 0"),
    "finite": (math.isfinite, "finite"),
    "limit": (lambda v: v > 0, "> 0 (inf: no limit)"),  # (NaN fails)
    "fraction": (lambda v: 0 <= v < 1, "in [0, 1)"),
}


def check_value(name: str, value, where: str):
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
    test, said = RULES[rule]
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
