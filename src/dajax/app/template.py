"""The paper's cell as a commented TOML template (``dajax config --paper``)."""

from __future__ import annotations

import numpy as np

from ..model.scenario import paper_scenario
from ..model.system import check_scheme, paper_system
from ..tuning.costs import CostWeights
from .fields import FIELDS, RUN_DEFAULTS

#: The keys whose paper value depends on the scheme: a template for no one scheme leaves
#: them out (commented), so that each command uses them as without a file.
_PER_SCHEME = ("system.K_pp", "run.schemes")


def paper_cell_toml(scheme: str | None = None) -> str:
    """The paper's cell as a commented TOML template: every field, one line each, with its
    unit and meaning; the ``[robust]`` table commented out. With ``scheme=None``, ``K_pp``
    and ``run.schemes`` are commented out too (absent, each command does as without a file:
    the stiff sensor in the force schemes, the soft material in the position ones); with a
    scheme, they are that scheme's."""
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
