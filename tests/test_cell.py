"""Cell files (dajax.app.cell): the paper's template reads back to the paper's objects, units
convert, and every key of a file reaches the object it describes. (Their errors, with the key
and its line, are rows of tests/test_bad_input.py.)"""

from __future__ import annotations

import math
import re
from pathlib import Path

import jax
import numpy as np
import pytest

import dajax
from dajax.app.cell import FIELDS, RUN_DEFAULTS, TABLES, paper_cell_toml, read_cell

EXAMPLE = Path(__file__).parents[1] / "docs" / "cells" / "heavy_payload.toml"


def _same(a, b) -> bool:
    leaves_a, leaves_b = jax.tree.leaves(a), jax.tree.leaves(b)
    same_values = all(np.array_equal(x, y) for x, y in zip(leaves_a, leaves_b))
    return jax.tree.structure(a) == jax.tree.structure(b) and same_values


@pytest.mark.parametrize("scheme", [None, "force_position", "position_position"])
def test_the_paper_template_reads_back_as_the_paper(tmp_path, scheme):
    path = tmp_path / "cell.toml"
    path.write_text(paper_cell_toml(scheme))
    cell = read_cell(path)
    # Without a scheme, K_pp and the schemes are left to each scheme, as without a file.
    for each in [scheme] if scheme else ["force_position", "position_position"]:
        assert _same(cell.system(each), dajax.paper_system(each))
    assert _same(cell.scenario(), dajax.paper_scenario())
    assert cell.weights() == dajax.CostWeights()
    assert cell.get("run.schemes") == ([scheme] if scheme else RUN_DEFAULTS["run.schemes"])
    assert not cell.robust
    # Every key is on its own line, with a comment; [robust]'s are commented out, and so,
    # without a scheme, are K_pp and run.schemes.
    off = {n for n in FIELDS if n.startswith("robust.")}
    off |= set() if scheme else {"system.K_pp", "run.schemes"}
    assert set(cell.values) == set(FIELDS) - off
    named = _keyed_lines(path.read_text())
    assert sorted(named) == sorted(FIELDS)  # (each key once)
    for line in named.values():
        assert " # " in line.split(" = ", 1)[1], line


def _keyed_lines(text: str) -> dict[str, str]:
    """Each key line of a template (commented out or not) by its full name."""
    named, table = {}, None
    for line in text.splitlines():
        line = line.removeprefix("# ")
        if re.fullmatch(r"\[[\w.]+\]", line):
            table = line.strip("[]")
        elif re.match(r"\w+ = ", line):
            name = f"{table}.{line.split(' = ')[0]}"
            assert name not in named, name
            named[name] = line
    return named


def test_units_convert_and_every_table_reaches_its_object(tmp_path):
    path = tmp_path / "cell.toml"
    path.write_text(
        "[system]\n"
        'K_pp = ["2 kN/m", "1500 N/m", 150.0]\n'
        "tau_max_a = 80\n"
        "gravity = 0.0\n"
        "[system.leader]\n"
        'lengths = ["90 cm", 1.0, "450 mm"]\n'
        "[system.follower]\n"
        "base = [2.5, 0.1]\n"
        "[system.payload]\n"
        'mass = "750 g"\n'
        "[scenario]\n"
        'dt = "0.5 ms"\n'
        "horizon = 1.5\n"
        'motion_time = "1200 ms"\n'
        'x_end = ["1.7 m", "0 m", "5 deg"]\n'
        'sigma_qd = "2 deg/s"\n'
        "control_period_steps = 4\n"
        "[cost]\n"
        "effort = 0.25\n"
        'position_scale = "2 mm"\n'
        "[run]\n"
        'presets = ["critical"]\n'
        "[robust]\n"
        'risk = "cvar"\n'
    )
    cell = read_cell(path)
    system, scenario, weights = cell.system("force_position"), cell.scenario(), cell.weights()
    np.testing.assert_allclose(system.K_pp, [2000.0, 1500.0, 150.0])
    np.testing.assert_allclose(system.tau_max_a, [80.0] * 3)
    assert np.all(np.isinf(system.tau_max_b)) and float(system.gravity) == 0.0
    np.testing.assert_allclose(system.leader.lengths, [0.9, 1.0, 0.45])
    np.testing.assert_allclose(system.follower.lengths, [1.0, 1.0, 0.5])  # (the paper's)
    np.testing.assert_allclose(system.follower.base, [2.5, 0.1])
    assert float(system.payload.mass) == 0.75 and float(system.payload.length) == 0.134
    assert scenario.dt == 5e-4 and scenario.horizon == 1.5 and scenario.n_steps == 3000
    np.testing.assert_allclose(float(scenario.motion_time), 1.2)
    np.testing.assert_allclose(scenario.x_end, [1.7, 0.0, math.radians(5)])
    np.testing.assert_allclose(scenario.sigma_qd, [math.radians(2)] * 3)
    assert scenario.control_period_steps == 4
    assert weights.effort == 0.25 and weights.position_scale == pytest.approx(2e-3)
    assert weights.tracking == 1.0
    assert cell.robust and cell.get("robust.risk") == "cvar" and cell.get("robust.plants") == 16
    assert cell.spread() == {"links": 0.2, "payload": 0.2, "K_pp": 0.2}
    # Missing stiffness keeps the paper's of each scheme (stiff sensor, soft material).
    soft = read_cell(_write(tmp_path, "[system.payload]\nmass = 1.0\n"))
    np.testing.assert_allclose(soft.system("position_position").K_pp, [100.0, 100.0, 10.0])
    np.testing.assert_allclose(soft.system("force_position").K_pp, [1000.0, 1000.0, 100.0])
    # An empty [robust] table asks for robust tuning with the defaults.
    assert read_cell(_write(tmp_path, "[robust]\n")).robust
    # A byte-order mark (some editors write one) is not part of the TOML.
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf[scenario]\nhorizon = 0.1\n")
    assert read_cell(bom).values == {"scenario.horizon": 0.1}


def _write(folder: Path, text: str) -> Path:
    path = folder / "other.toml"
    path.write_text(text)
    return path


def test_the_readme_example_cell_is_valid_and_not_the_paper():
    cell = read_cell(EXAMPLE)
    assert set(n.rsplit(".", 1)[0] for n in cell.values) <= set(TABLES)
    system = cell.system("force_position")
    assert not _same(system, dajax.paper_system("force_position"))
    assert not _same(cell.scenario(), dajax.paper_scenario())
