"""The tracking-force trade-off: dajax.pareto_front and dajax pareto."""

import csv
import json

import jax
import numpy as np
import pytest

import dajax
from dajax.tuning.pareto import non_dominated

# (the move and problem of tests/test_least_squares.py, whose compiled LM step is reused)
SHORT = dajax.paper_scenario(horizon=0.5, motion_time=0.5)
SYSTEM, SCHEME = dajax.paper_system(), "force_position"
TRADES = (0.1, 10.0)
STEPS = 6


@pytest.fixture(scope="module")
def front():
    seen = []
    result = dajax.pareto_front(
        SYSTEM,
        SHORT,
        SCHEME,
        dajax.paper_gains("critical"),
        trades=TRADES,
        steps=STEPS,
        on_point=seen.append,
    )
    return result, seen


def _terms(point):
    tr = dajax.rollout(SYSTEM, point.gains, SHORT, SCHEME)
    return dajax.cost_terms(tr, w_d=SHORT.w_d)


@pytest.mark.slow
def test_the_front_is_tuned_from_the_default_weighting_outwards(front):
    result, seen = front
    assert [p.trade for p in result.points] == [0.1, 1.0, 10.0]
    assert result.default == 1
    # The walk: t = 1 first (from the preset), then up, then down, each from its neighbour.
    assert [p.trade for p in seen] == [1.0, 10.0, 0.1]
    base = dajax.CostWeights()
    for p in result.points:
        assert p.weights.force == pytest.approx(p.trade * base.force)
        assert p.weights.moment == pytest.approx(p.trade * base.moment)
        assert p.weights.tracking == base.tracking and p.weights.effort == base.effort
        assert p.evaluations > 0 and not p.diverged
        # Each point's cost is its own weighting's cost of its gains.
        tr = dajax.rollout(SYSTEM, p.gains, SHORT, SCHEME)
        assert p.cost == pytest.approx(float(dajax.cost(tr, p.weights, SHORT.w_d)), rel=1e-12)
        m = dajax.trajectory_metrics(tr, SHORT.w_d)
        assert (p.tracking_rms, p.force_rms) == (m["tracking_rms"], m["force_rms"])
    # The default point is what tuning at the default weights from the preset gives.
    alone = dajax.tune(
        dajax.objective(SYSTEM, SHORT, SCHEME), dajax.paper_gains("critical"),
        dajax.LevenbergMarquardt(), steps=STEPS,
    )  # fmt: skip
    np.testing.assert_array_equal(alone.gains.K_pf, result.points[1].gains.K_pf)


@pytest.mark.slow
def test_weighting_force_more_buys_force_with_tracking(front):
    """A higher weight on the force terms gives a lower force term and a higher rest
    (measured, 6 LM steps per point, trades 0.1, 1, 10: force and moment terms 22.2 -> 14.2
    -> 9.1, the rest 7.7 -> 15.9 -> 29.6)."""
    result, _ = front
    terms = [_terms(p) for p in result.points]
    force = [float(t["force"] + t["moment"]) for t in terms]
    rest = [float(t["tracking"] + t["effort"] + t["torque_rate"]) for t in terms]
    assert force[0] > force[1] > force[2], force
    assert rest[0] < rest[1] < rest[2], rest
    # (the front is in tracking, force and effort RMS; the weighted sum also holds the torque
    # rate and orientation, so a point may be dominated)
    scores = np.stack([result.column(k) for k in ("tracking_rms", "force_rms", "effort_rms")], 1)
    expected = non_dominated(scores, ~result.column("diverged"))
    np.testing.assert_array_equal(result.on_front, expected)
    np.testing.assert_array_equal(result.column("trade"), [0.1, 1.0, 10.0])
    assert result.gains.K_pf.shape == (3, 3)


@pytest.mark.slow
def test_known_points_are_scored_not_retuned(front):
    result, _ = front
    known = {p.trade: p.gains for p in result.points[1:]}
    again = dajax.pareto_front(
        SYSTEM, SHORT, SCHEME, dajax.paper_gains("critical"), trades=TRADES, steps=STEPS,
        known=known,
    )  # fmt: skip
    assert [p.evaluations for p in again.points][1:] == [0, 0]
    # The one unknown point starts from its known neighbour (t = 1), as before: same gains.
    for a, b in zip(result.points, again.points):
        for x, y in zip(jax.tree.leaves(a.gains), jax.tree.leaves(b.gains)):
            np.testing.assert_array_equal(x, y)
        assert a.cost == b.cost


def test_non_dominated_on_hand_made_points():
    tracking = np.array([1.0, 2.0, 3.0, 2.5, 1.0, 0.5, 2.5])
    force = np.array([3.0, 2.0, 1.0, 2.5, 3.0, 9.0, 2.5])
    effort = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5])
    valid = np.array([True, True, True, True, True, False, True])
    # 3 is beaten by 1 (and by 6); 0 and 4 tie (neither beats the other); 5 is not valid;
    # 6 is beaten by 1 in tracking and force, but not in effort.
    scores = np.stack([tracking, force, effort], axis=1)
    np.testing.assert_array_equal(
        non_dominated(scores, valid), [True, True, True, False, True, False, True]
    )
    np.testing.assert_array_equal(
        non_dominated(scores[:, :2], valid), [True, True, True, False, True, False, False]
    )


@pytest.mark.parametrize(
    "options, match",
    [
        (dict(trades=(0.1, -1.0)), "a trade factor must be a finite number > 0"),
        (dict(trades=()), "trades must be a non-empty sequence"),
        (dict(terms=("force", "divergence")), "terms must be a list of cost terms"),
        (dict(terms="force"), "terms must be a list of cost terms"),
    ],
)
def test_bad_arguments_are_refused(options, match):
    with pytest.raises(ValueError, match=match):
        dajax.pareto_front(SYSTEM, SHORT, SCHEME, dajax.paper_gains("critical"), **options)


@pytest.mark.slow
def test_dajax_pareto_writes_the_front_and_resumes_without_retuning(run_cli, tmp_path):
    out = tmp_path / "front"
    flags = ["--horizon", "0.5", "--motion-time", "0.5", "--trades", "0.1", "10", "--quiet"]
    done = run_cli("pareto", *flags, "--steps", 2, "--out", out)
    assert done.returncode == 0, done.stderr
    assert (out / "pareto.png").stat().st_size > 0
    rows = list(csv.DictReader((out / "pareto.csv").open()))
    assert [float(r["trade"]) for r in rows] == [0.1, 1.0, 10.0]
    summary = json.loads((out / "pareto.json").read_text())
    assert summary["default"] == 1 and set(summary["presets"]) == set(dajax.DAMPING_CASES)
    assert "(default weights)" in done.stdout and "critical preset" in done.stdout
    # An interrupted run: its last point is lost; the resume tunes only that one again.
    points = json.loads((out / "points.json").read_text())["points"]
    kept = {"points": [p for p in points if p["trade"] != 0.1]}
    (out / "points.json").write_text(json.dumps(kept))
    again = run_cli("pareto", "--resume", out, "--quiet")
    assert again.returncode == 0, again.stderr
    resumed = list(csv.DictReader((out / "pareto.csv").open()))
    assert [r["evaluations"] for r in resumed][1:] == ["0", "0"]
    assert int(resumed[0]["evaluations"]) > 0
    for a, b in zip(rows, resumed):
        assert {k: v for k, v in a.items() if k != "evaluations"} == {
            k: v for k, v in b.items() if k != "evaluations"
        }
    refused = run_cli("pareto", "--resume", out, "--steps", 3)
    assert refused.returncode == 2 and "drop --steps" in refused.stderr


@pytest.mark.slow
def test_the_figure_marks_the_front_the_default_and_the_presets(front, tmp_path):
    from dajax.pictures import pareto_figure, save_figure
    from dajax.tuning.pareto import scores

    result, _ = front
    presets = {
        case: scores(SYSTEM, dajax.paper_gains(case), SHORT, SCHEME) for case in ("critical",)
    }
    fig = pareto_figure(result, presets, title="t")
    left, right, bar = fig.axes
    assert bar.get_ylabel() == "trade factor on the traded weights"
    # points (on and off the front), the default's star, the preset: four scatters a panel
    # (an empty one for the side with no points)
    assert len(left.collections) == len(right.collections) == 4
    labels = [t.get_text() for t in left.get_legend().get_texts()]
    assert labels == [
        "tuned, on the front", "tuned, dominated", "default weights' optimum", "critical preset",
    ]  # fmt: skip
    assert save_figure(fig, tmp_path / "p.png").stat().st_size > 0
