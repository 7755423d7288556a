"""The dajax command line, end to end on short horizons, in-process (main(argv) with the
output captured); tests/test_interruption.py runs it in real subprocesses, for signals."""

import json

import numpy as np
import pytest

import dajax

# (run_cli, the fixture that runs the command line in-process, is in tests/conftest.py)


@pytest.mark.slow
def test_simulate_prints_metrics_and_writes_plots(tmp_path, run_cli):
    # (every preset, as `dajax simulate` runs them: one compiled rollout, three gain sets)
    proc = run_cli("simulate", "--horizon", "0.3", "--motion-time", "0.3", "--out", tmp_path)
    assert proc.returncode == 0, proc.stderr
    for case in ("overdamped", "critical", "underdamped"):
        assert f"[{case}]" in proc.stdout
        assert (tmp_path / f"trajectory_{case}.png").stat().st_size > 1000
    assert proc.stdout.count("tracking_rms") == 3
    assert (tmp_path / "animation.gif").read_bytes()[:6] == b"GIF89a"  # (tests/test_animate.py)
    assert json.loads((tmp_path / "metrics.json").read_text())["critical"]["diverged"] is False
    # summary.json, as every run folder has: the case's cost (default weights) and metrics.
    rows = json.loads((tmp_path / "summary.json").read_text())
    assert [r["run"] for r in rows] == ["overdamped", "critical", "underdamped"]
    row = rows[1]
    scenario = dajax.paper_scenario(horizon=0.3, motion_time=0.3)
    tr = dajax.rollout(
        dajax.paper_system(), dajax.paper_gains("critical"), scenario, "force_position"
    )
    assert row["run"] == "critical" and row["metrics"]["diverged"] is False
    assert row["cost"] == pytest.approx(float(dajax.cost(tr, w_d=scenario.w_d)), rel=1e-12)


@pytest.mark.slow
def test_sweep_writes_a_run_folder(tmp_path, run_cli):
    out = tmp_path / "sweep"
    proc = run_cli(
        # (the settings of tests/test_interruption.py's sweep: its compiled chunk is reused)
        "sweep",
        "--horizon",
        "0.2",
        "--motion-time",
        "0.2",
        "--n-omega",
        "3",
        "--n-zeta",
        "2",
        "--chunk-size",
        "2",
        "--out",
        str(out),
        "--quiet",
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads((out / "sweep.json").read_text())
    assert len(data["cost"]) == 3 and len(data["cost"][0]) == 2
    # The best cell, and whether it lies on the grid's edge (with 2 zetas it always does).
    best = dajax.best_cell(
        np.array(data["cost"]), ("omega_f", "zeta_f"), np.array(data["diverged"])
    )
    i, j = best.index
    assert data["best"]["omega_f"] == data["omega"][i] and data["best"]["zeta_f"] == data["zeta"][j]
    assert data["best"]["on_edge"] == list(best.edges) and best.edges
    assert f"note: {best.note}" in proc.stdout
    # The (500 rad/s, zeta 10) corner diverges because RK4 at 1 ms cannot integrate its
    # ~1e4 1/s pole, not because the gains are unstable: said so, and recorded.
    limited = np.array(data["integrator_limited"])
    assert limited[2, 1] and limited.sum() == 1 and data["diverged"][2][1]
    assert not np.array(data["unstable_at_start"])[2, 1]
    assert "1 of the diverged gain sets have a mode RK4 cannot integrate" in proc.stdout
    config = json.loads((out / "config.json").read_text())
    assert {"dajax", "jax", "optax"} <= set(config["versions"])
    assert (out / "heatmap.png").stat().st_size > 1000


@pytest.mark.parametrize(
    "args, message",
    [
        (("simulate", "--scheme", "hybrid"), "invalid choice: 'hybrid'"),
        (("simulate", "--case", "soft"), "invalid choice: 'soft'"),
        (("simulate", "--dt", "-1"), "Scenario.dt must be finite and > 0"),
        (("sweep", "--n-omega", "0"), "must be > 0"),
        (("sweep", "--omega-min", "-5"), "must be > 0"),
        (("tune", "--steps", "-3"), "must be > 0"),
    ],
)
def test_bad_arguments_exit_nonzero_without_traceback(args, message, run_cli):
    proc = run_cli(*args)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_tune_writes_a_loadable_run_and_resume_finishes_it(tmp_path, run_cli):
    import dajax

    out = tmp_path / "tune"
    # The paper's cell with tests/test_interruption.py's settings (its compiled step is
    # reused), from a cell file written by `dajax config --paper`, in units of its own, and
    # a flag that overrides the file.
    template = run_cli("config", "--paper", "--scheme", "force_position")
    assert template.returncode == 0, template.stderr
    text = template.stdout.replace("horizon = 3.0 ", 'horizon = "100 ms"')
    text = text.replace("motion_time = 2.0 ", "motion_time = 0.1")
    text = text.replace('optimizer = "auto"', 'optimizer = "adam"')
    text = text.replace(
        'presets = ["overdamped", "critical", "underdamped"]', 'presets = ["critical"]'
    )
    cell = tmp_path / "cell.toml"
    cell.write_text(text.replace("steps = 30 ", "steps = 7"))
    args = ("tune", "--config", str(cell), "--steps", "2", "--out", str(out), "--quiet")
    proc = run_cli(*args)
    assert proc.returncode == 0, proc.stderr
    assert "force_position-critical" in proc.stdout and "tracking RMS" in proc.stdout
    gains = dajax.Gains.from_dict(
        json.loads((out / "gains_force_position-critical.json").read_text())
    )
    assert gains.K_pf.shape == (3,)
    # The tuned gains are printed, with the omega and zeta they imply.
    printed = proc.stdout.split("they imply:")[1].splitlines()
    d = dajax.implied_damping(gains, "force_position")
    for loop in ("leader", "follower"):
        (line,) = [x for x in printed if x.strip().startswith(loop)]
        omega = [float(v) for v in line.split("omega")[1].split("zeta")[0].split()]
        np.testing.assert_allclose(omega, d[f"{loop}_omega"], rtol=1e-3)
    history = (out / "history_force_position-critical.csv").read_text().splitlines()
    assert history[0].startswith("step,cost,") and len(history) == 3
    config = json.loads((out / "config.json").read_text())
    assert config["steps"] == 2 and "optax" in config["versions"]
    assert config["scenario"]["motion_time"] == 0.1  # (resume and animate read it back)
    # config.json records the merged cell: the file's values in SI units, and the flag's.
    merged = config["cell"]
    assert merged["scenario.horizon"] == 0.1 and merged["run.optimizer"] == "adam"
    assert merged["run.steps"] == 2 and config["config_file"] == str(cell)
    assert merged["system.K_pp"] == [1000.0, 1000.0, 100.0]
    assert (out / "before_after_force_position-critical.png").stat().st_size > 1000
    assert (out / "animation_force_position-critical.gif").read_bytes()[:6] == b"GIF89a"
    # A finished run resumes to the same table without tuning again.
    again = run_cli("tune", "--resume", str(out), "--quiet")
    assert again.returncode == 0, again.stderr
    assert again.stdout.split("run folder")[0] == proc.stdout.split("run folder")[0]


@pytest.mark.parametrize("content", [None, "{not json", '{"schemes": []}'])
def test_resume_of_a_missing_or_corrupt_run_is_a_clear_error(tmp_path, content, run_cli):
    if content is not None:
        (tmp_path / "config.json").write_text(content)
    proc = run_cli("tune", "--resume", str(tmp_path))
    assert proc.returncode == 2
    assert "--resume" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    "gains, message",
    [
        (
            {"K_pb": [100] * 3, "K_db": [20] * 3, "K_pf": [2500] * 3, "K_df": [-1, 1, 1]},
            "Gains.K_df must be > 0",
        ),
        ({"K_pb": [100] * 3, "K_db": [20] * 3, "K_pf": [2500] * 3}, "need exactly the keys"),
        (
            {"K_pb": [1] * 3, "K_db": [1] * 3, "K_pf": [1] * 3, "K_df": [1] * 3, "x": 1},
            "need exactly the keys",
        ),
        ("not json", "not JSON"),
    ],
)
def test_bad_gains_file_is_a_clear_error(tmp_path, gains, message, run_cli):
    path = tmp_path / "gains.json"
    path.write_text(gains if isinstance(gains, str) else json.dumps(gains))
    proc = run_cli("simulate", "--gains", str(path), "--horizon", "0.1", "--motion-time", "0.1")
    assert proc.returncode == 2
    assert message in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_gains_files_say_what_they_are_for_and_other_schemes_are_refused(tmp_path, run_cli):
    from dajax.core.storage import fingerprint, gains_record

    scenario = dajax.paper_scenario(horizon=0.1, motion_time=0.1)
    system, gains = dajax.paper_system(), dajax.paper_gains("critical")
    record = gains_record(gains, "force_position", system, scenario)
    assert record["scheme"] == "force_position"
    assert record["fingerprint"] == fingerprint(system, scenario)
    path = tmp_path / "gains.json"
    path.write_text(json.dumps(record))
    assert dajax.Gains.from_dict(record).to_dict() == gains.to_dict()
    # Another scheme's gains are refused, unless --force.
    other = (
        "simulate",
        "--scheme",
        "position_position",
        "--gains",
        path,
        "--horizon",
        0.1,
        "--motion-time",
        0.1,
    )
    proc = run_cli(*other, "--out", tmp_path / "refused")
    assert proc.returncode == 2 and "these gains are for force_position" in proc.stderr
    assert not (tmp_path / "refused").exists()  # (refused before anything was written)
    proc = run_cli(*other, "--force", "--out", tmp_path / "forced", "--no-animation")
    assert proc.returncode == 0, proc.stderr
    # (the soft cell of position_position is another system: a note says so)
    assert "records gains for another system or scenario" in proc.stderr
    # What simulate writes records its scheme too.
    written = json.loads((tmp_path / "forced" / "gains_custom.json").read_text())
    assert written["scheme"] == "position_position"
    # An older file, without the record, is used, with a one-line notice.
    old = tmp_path / "old.json"
    old.write_text(json.dumps(gains.to_dict()))
    args = ("simulate", "--gains", old, "--horizon", 0.1, "--motion-time", 0.1, "--no-animation")
    proc = run_cli(*args, "--out", tmp_path / "old")
    assert proc.returncode == 0, proc.stderr
    assert "does not say which scheme its gains are for" in proc.stderr
    # Gains recorded for this very system and scenario run without a note.
    proc = run_cli(*args[:2], path, *args[3:], "--out", tmp_path / "same")
    assert proc.returncode == 0 and proc.stderr.startswith("dajax simulate: "), proc.stderr
    assert len(proc.stderr.splitlines()) == 1  # (only the time line: no note)


def test_a_run_that_cannot_write_its_folder_fails_before_computing(tmp_path, run_cli):
    (tmp_path / "a-file").write_text("")
    for command in ("simulate", "tune", "sweep"):
        proc = run_cli(
            command, "--horizon", 0.1, "--motion-time", 0.1, "--out", tmp_path / "a-file" / "run"
        )
        assert proc.returncode == 2, (command, proc.stderr)
        assert "cannot write to" in proc.stderr and proc.stdout.count("\n") <= 1, proc.stdout


@pytest.mark.slow
def test_an_old_format_checkpoint_is_never_loaded_and_is_kept(tmp_path, run_cli):
    """A run folder from an older dajax holds checkpoint_<label>.pkl: resuming says it will not
    read it (such files can run code when loaded), starts that part afresh and keeps the file."""
    out = tmp_path / "tune"
    args = ("tune", "--horizon", "0.1", "--motion-time", "0.1", "--optimizer", "adam", "--steps", "1", "--preset",
            "critical", "--schemes", "force_position", "--out", out, "--quiet")  # fmt: skip
    first = run_cli(*args)
    assert first.returncode == 0, first.stderr
    (out / "result_force_position-critical.json").unlink()  # as if interrupted
    (out / "checkpoint_force_position-critical.npz").unlink()
    old = out / "checkpoint_force_position-critical.pkl"
    old.write_bytes(b"cos\nsystem\n(S'echo this must never run'\ntR.")
    again = run_cli("tune", "--resume", out, "--quiet")
    assert again.returncode == 0, again.stderr
    assert "old-format checkpoint, which this version never loads" in again.stderr
    assert old.read_bytes().startswith(b"cos\nsystem")
    assert (out / "result_force_position-critical.json").exists()


def test_float32_goes_before_or_after_the_command():
    from dajax.cli import build_parser

    parser = build_parser()
    for command in ("simulate", "tune", "sweep", "animate", "figures"):
        assert parser.parse_args([command]).float32 is False
        assert parser.parse_args(["--float32", command]).float32 is True
        assert parser.parse_args([command, "--float32"]).float32 is True


def test_every_help_shows_every_default():
    import argparse

    from dajax.cli import build_parser

    (commands,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    for name, parser in commands.choices.items():
        text = " ".join(parser.format_help().split())
        for action in parser._actions:
            if action.option_strings and action.default not in (None, False, argparse.SUPPRESS):
                shown = action.default
                shown = " ".join(shown) if isinstance(shown, list) else shown
                assert f"(default: {shown})" in text, (name, action.option_strings)


def test_a_run_recorded_before_motion_time_keeps_the_rule_it_ran_under():
    """Run folders written before ``--motion-time`` existed recorded no motion time; they ran
    the paper's 2 s move cut to the horizon, and are resumed and animated so."""
    from dajax.app.recorded import recorded_scenario as _recorded_scenario

    old = {"horizon": 0.5, "dt": 1e-3, "scenario": {"horizon": 0.5, "dt": 1e-3}}
    assert float(_recorded_scenario(old).motion_time) == 0.5
    assert float(_recorded_scenario({**old, "horizon": 3.0}).motion_time) == 2.0
    new = {**old, "scenario": {"horizon": 0.5, "dt": 1e-3, "motion_time": 0.25}}
    assert float(_recorded_scenario(new).motion_time) == 0.25
    for bad in ("abc", [0.25], -1.0):
        broken = {**old, "scenario": {"horizon": 0.5, "dt": 1e-3, "motion_time": bad}}
        with pytest.raises(ValueError, match=r"config.json's scenario.motion_time must be"):
            _recorded_scenario(broken)


@pytest.mark.slow
def test_simulate_says_whose_failure_a_divergence_is(tmp_path, run_cli):
    fast = dajax.Gains.from_damping(dajax.LEADER_PRESET, (500.0, 10.0), scheme="force_position")
    path = tmp_path / "fast.json"
    path.write_text(json.dumps(fast.to_dict()))
    args = ("simulate", "--gains", path, "--horizon", 0.1, "--motion-time", 0.1)
    proc = run_cli(*args, "--no-animation", "--out", tmp_path / "run")
    assert proc.returncode == 0, proc.stderr
    assert "diverged because the linearised closed loop is stable, but RK4 at dt = 0.001 s" in (
        proc.stdout
    )
    cause = json.loads((tmp_path / "run" / "metrics.json").read_text())["custom"]
    assert "the integrator's failure, not the gains'" in cause["divergence_cause"]


@pytest.mark.slow
def test_tune_of_a_robust_cell_of_ones_own(tmp_path, run_cli):
    """A cell that is not the paper's, with a [robust] table: the plants are sampled around
    the cell's own system, the report is on them, and a resume rebuilds the run from its
    config.json, not from the file (which has changed since)."""
    cell = tmp_path / "cell.toml"
    cell.write_text(
        "[system]\nK_pp = [800.0, 800.0, 80.0]\n[system.payload]\nmass = 1.0\n"
        # (notebook 04's and tests/test_robust.py's quick problem, a 0.5 s move on 2 plants
        # with the mean and the default optimizer (auto: LM): its compiled step is reused)
        '[scenario]\nhorizon = "500 ms"\nmotion_time = 0.5\n'
        '[run]\nschemes = ["force_position"]\npresets = ["critical"]\n'
        'steps = 1\n[robust]\nplants = 2\nrisk = "mean"\n'
    )
    out = tmp_path / "run"
    proc = run_cli("tune", "--config", cell, "--out", out, "--quiet", "--no-animation")
    assert proc.returncode == 0, proc.stderr
    assert "force_position-critical on 2 plants: mean cost" in proc.stdout
    config = json.loads((out / "config.json").read_text())
    assert config["robust"]["plants"] == 2 and config["robust"]["risk"] == "mean"
    assert config["systems"]["force_position"]["K_pp"] == [800.0, 800.0, 80.0]
    assert config["systems"]["force_position"]["payload"]["mass"] == 1.0
    row = json.loads((out / "result_force_position-critical.json").read_text())
    before, after = row["plants"]["before"], row["plants"]["after"]
    assert len(before["cost"]) == len(after["cost"]) == 2
    # The tuner's initial cost is the plants' mean cost of the preset (same plants, model).
    assert row["initial_cost"] == pytest.approx(np.mean(before["cost"]), rel=1e-9)
    assert row["final_cost"] == pytest.approx(np.mean(after["cost"]), rel=1e-9)
    assert row["final_cost"] < row["initial_cost"]
    # The preset is the paper's (omega, zeta) for this cell's K_pp.
    gains = dajax.paper_gains("critical", "force_position", K_pp=[800.0, 800.0, 80.0])
    d = dajax.implied_damping(gains, "force_position")
    np.testing.assert_allclose(d["follower_omega"], 50.0)
    cell.write_text("[system.payload]\nmass = 5.0\n")  # (the resume must not read it)
    (out / "result_force_position-critical.json").unlink()  # (re-tune from the checkpoint)
    again = run_cli("tune", "--resume", out, "--quiet", "--no-animation")
    assert again.returncode == 0, again.stderr
    assert again.stdout.split("run folder")[0] == proc.stdout.split("run folder")[0]


@pytest.mark.parametrize(
    "error",
    [
        MemoryError("Unable to allocate 74.5 GiB for an array"),
        RuntimeError("RESOURCE_EXHAUSTED: Out of memory allocating 2400000000 bytes."),
    ],
)
def test_running_out_of_memory_is_one_line(monkeypatch, run_cli, error):
    """An allocation that fails inside a command (NumPy's or XLA's) ends it with status 1 and
    one line that says so and what to ask for instead, not a traceback; other errors of the
    same types still raise."""
    import dajax.cli

    parser = dajax.cli.build_parser
    monkeypatch.setattr(dajax.cli, "build_parser", lambda: _with_run(parser(), _raise(error)))
    proc = run_cli("simulate")
    assert proc.returncode == 1
    assert proc.stderr == (
        f"dajax simulate: error: out of memory ({error}); ask for less at once: a smaller "
        "sweep grid or --chunk-size, fewer robust plants, or a shorter horizon\n"
    )
    monkeypatch.setattr(
        dajax.cli, "build_parser", lambda: _with_run(parser(), _raise(RuntimeError("other")))
    )
    with pytest.raises(RuntimeError, match="other"):
        run_cli("simulate")


def _with_run(parser, run):
    parser._subparsers._group_actions[0].choices["simulate"].set_defaults(run=run)
    return parser


def _raise(error):
    def run(args):
        raise error

    return run


@pytest.mark.slow
def test_tune_reports_certificates_keeps_a_margin_and_checks_gradients(tmp_path, run_cli):
    """--require-stable and --check-gradients on the 0.5 s move (the problem of
    tests/test_certify.py and tests/test_gradient_check.py, whose programs are reused)."""
    out = tmp_path / "run"
    args = ["tune", "--horizon", "0.5", "--motion-time", "0.5", "--schemes", "force_position"]
    args += ["--preset", "critical", "--steps", "10", "--require-stable", "0.6"]
    proc = run_cli(*args, "--check-gradients", "--no-animation", "--quiet", "--out", out)
    assert proc.returncode == 0, proc.stderr
    row = json.loads((out / "result_force_position-critical.json").read_text())
    certificate = row["certificate"]
    assert certificate["stable"] and certificate["margin"] >= 0.6
    assert "to keep the stability margin 0.6" in row["message"]
    assert f"stable     margin {certificate['margin']:+.3f}" in proc.stdout
    for where in ("start", "result"):
        check = row["gradient_check"][where]
        assert check["ok"] and check["warning"] is None and max(check["mismatch"]) < 1e-4
        assert f"force_position-critical at the {where}: trusted (mismatch" in proc.stdout
    assert "reverse/central cosine 1.000000000" in proc.stdout
    config = json.loads((out / "config.json").read_text())
    assert config["require_stable"] == 0.6 and config["check_gradients"] is True
    bad = run_cli("tune", "--require-stable", "1.5")
    assert bad.returncode == 2 and "must be a damping ratio in [0, 1), got '1.5'" in bad.stderr
    # Every preset start is checked before anything is tuned or written (underdamped: 0.204).
    short = run_cli(*args[:7], "--require-stable", "0.3", "--out", tmp_path / "short")
    assert short.returncode == 2 and not (tmp_path / "short").exists()
    assert "these starts have less margin: force_position underdamped (+0.204)" in short.stderr
