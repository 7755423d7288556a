"""dajax.pictures: every figure builds from real rollouts, is titled and labelled, and saves."""

import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure

import dajax
from dajax import pictures as plot

SCHEME = "force_position"


def _short_rollout(case: str):
    scenario = dajax.paper_scenario(horizon=0.5, motion_time=0.5)
    return dajax.rollout(
        dajax.paper_system(SCHEME), dajax.paper_gains(case, SCHEME), scenario, SCHEME
    )


@pytest.fixture(scope="module")
def rollouts():
    return {case: _short_rollout(case) for case in ("overdamped", "critical", "underdamped")}


@pytest.fixture(scope="module")
def diverged():
    gains = dajax.Gains.from_damping((10.0, 1.0), (20.0, 1.0), scheme="force_position")
    tr = dajax.rollout(dajax.paper_system(SCHEME), gains, dajax.paper_scenario(), SCHEME)
    assert bool(tr.diverged) and int(tr.diverged_step) > 0
    return tr


def _ylabels(fig):
    return [ax.get_ylabel() for ax in fig.axes if ax.get_ylabel()]


@pytest.mark.slow
def test_trajectory_figure(rollouts):
    fig = plot.trajectory_figure(rollouts["critical"], title="critical")
    assert len(fig.axes) == 6  # four panels, twin axes for y and for the moment
    assert fig.get_suptitle() == "critical"
    labels = " ".join(_ylabels(fig))
    for unit in ("[rad]", "[m]", "[N]", "[N m]"):
        assert unit in labels
    for ax in fig.axes[:4]:
        assert ax.get_title().strip() and ax.has_data()
    assert all("[s]" in ax.get_xlabel() for ax in fig.axes[2:4])
    assert sum(ax.get_legend() is not None for ax in fig.axes) == 4  # one per panel


@pytest.mark.slow
def test_trajectory_figure_marks_divergence(diverged):
    fig = plot.trajectory_figure(diverged)
    assert "DIVERGED" in fig.get_suptitle()
    t_div = float(np.asarray(diverged.t)[int(diverged.diverged_step)])
    assert f"{t_div:.3f}" in fig.get_suptitle()
    for ax in fig.axes[:4]:
        xs = [line.get_xdata() for line in ax.lines]
        assert any(len(x) == 2 and np.allclose(x, t_div) for x in xs)  # the vertical line


@pytest.mark.slow
def test_trajectory_figure_float32(rollouts):
    tr = rollouts["critical"]
    tr32 = tr._replace(
        **{
            f: np.asarray(getattr(tr, f), np.float32)
            for f in ("t", "q_b", "q_ref", "wrench", "tau_a", "tau_b", "x_obj", "x_obj_ref")
        }
    )
    assert isinstance(plot.trajectory_figure(tr32), Figure)


@pytest.mark.slow
def test_damping_comparison_figure(rollouts, diverged):
    cases = dict(rollouts, unstable=diverged)
    fig = plot.damping_comparison_figure(cases, title="damping")
    assert len(fig.axes) == 2 * len(cases)
    assert fig.get_suptitle() == "damping"
    grid = np.array(fig.axes).reshape(2, len(cases))
    assert [ax.get_title() for ax in grid[0]][:3] == list(rollouts)
    assert "diverged" in grid[0, -1].get_title()
    assert "[mm]" in grid[0, 0].get_ylabel() and "[N]" in grid[1, 0].get_ylabel()
    assert all("[s]" in ax.get_xlabel() for ax in grid[1])
    assert grid[0, 0].get_shared_y_axes().joined(grid[0, 0], grid[0, -1])
    assert grid[1, 0].get_shared_y_axes().joined(grid[1, 0], grid[1, -1])
    assert all(ax.has_data() for ax in fig.axes)
    assert grid[1, 0].get_legend() is not None


def _synthetic_sweep():
    omega = np.geomspace(2.0, 60.0, 8)
    zeta = np.linspace(0.3, 2.0, 6)
    O, Z = np.meshgrid(omega, zeta, indexing="ij")
    cost = 50 * np.log(O / 12) ** 2 + 30 * (Z - 0.9) ** 2 + 0.05
    diverged = O / np.sqrt(Z) > 35
    cost[diverged] = np.nan
    return omega, zeta, cost, diverged


@pytest.mark.slow
def test_sweep_heatmap():
    omega, zeta, cost, diverged = _synthetic_sweep()
    fig = plot.sweep_heatmap(
        omega,
        zeta,
        cost.astype(np.float32),
        diverged=diverged,
        boundary=~diverged,
        marker=(14.0, 0.85, "tuned"),
        title="sweep",
        cost_label="tracking RMS [mm]",
    )
    assert len(fig.axes) == 2  # heatmap and colour bar
    ax, cbar = fig.axes
    assert ax.get_title() == "sweep"
    assert "[rad/s]" in ax.get_xlabel() and ax.get_ylabel()
    assert ax.get_xscale() == "log"  # omega spans 30x
    assert "tracking RMS [mm]" in cbar.get_ylabel()
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "diverged" in labels and "stability boundary" in labels and "tuned" in labels
    assert any(label.startswith("sweep best") for label in labels)
    # The best cell is the lowest finite, non-diverged one.
    i, j = np.unravel_index(np.nanargmin(cost), cost.shape)
    best = [line for line in ax.lines if line.get_marker() == "o"][0]
    assert np.allclose([best.get_xdata()[0], best.get_ydata()[0]], [omega[i], zeta[j]])


def test_sweep_heatmap_plain_and_bad_shape():
    rng = np.random.default_rng(0)
    omega, zeta = np.linspace(5, 9, 8), np.linspace(0.5, 1.0, 6)
    fig = plot.sweep_heatmap(omega, zeta, rng.uniform(1, 3, (8, 6)))
    ax = fig.axes[0]
    assert ax.get_xscale() == "linear" and ax.get_title()
    with pytest.raises(ValueError, match="shape"):
        plot.sweep_heatmap(omega, zeta, np.ones((6, 8)))


def test_tuning_history_figure():
    k = np.arange(30)
    history = {
        "cost": 10 * np.exp(-k / 8) + 0.3,
        "tracking": np.float32(0.02) * np.exp(-k / 5),
        "effort": 100.0 + k,
        "grad_norm": np.exp(-k / 3),  # bookkeeping, not a cost term: not drawn
    }
    fig = plot.tuning_history_figure(history, title="tuning")
    assert len(fig.axes) == 2
    assert fig.get_suptitle() == "tuning"
    cost_ax, terms_ax = fig.axes
    assert cost_ax.get_yscale() == "log" and terms_ax.get_yscale() == "log"
    assert all(ax.get_xlabel() and ax.get_ylabel() and ax.get_title() for ax in fig.axes)
    names = [t.get_text() for t in terms_ax.get_legend().get_texts()]
    assert names == ["tracking", "effort"]
    assert np.allclose(terms_ax.lines[0].get_ydata()[0], 1.0)
    assert len(plot.tuning_history_figure({"cost": history["cost"]}).axes) == 1
    with pytest.raises(ValueError, match="cost"):
        plot.tuning_history_figure({"tracking": history["tracking"]})


@pytest.mark.slow
def test_before_after_figure(rollouts, diverged):
    fig = plot.before_after_figure(rollouts["overdamped"], rollouts["underdamped"])
    assert len(fig.axes) == 3 and fig.get_suptitle()
    units = [ax.get_ylabel() for ax in fig.axes]
    assert "[mm]" in units[0] and "[N]" in units[1] and "[N m]" in units[2]
    assert "[s]" in fig.axes[-1].get_xlabel()
    assert fig.axes[0].get_shared_x_axes().joined(fig.axes[0], fig.axes[2])
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["preset", "tuned"]
    fig = plot.before_after_figure(rollouts["critical"], diverged, labels=("a", "b"), title="x")
    assert fig.get_suptitle() == "x"
    assert any("diverged" in t.get_text() for t in fig.axes[0].get_legend().get_texts())


@pytest.mark.slow
def test_save_figure(tmp_path, rollouts, diverged):
    figures = {
        "trajectory": plot.trajectory_figure(rollouts["critical"]),
        "diverged": plot.trajectory_figure(diverged),
        "damping": plot.damping_comparison_figure(rollouts),
        "sweep": plot.sweep_heatmap(*_synthetic_sweep()[:3], diverged=_synthetic_sweep()[3]),
        "history": plot.tuning_history_figure({"cost": np.geomspace(1, 0.1, 5)}),
        "before_after": plot.before_after_figure(rollouts["overdamped"], rollouts["underdamped"]),
    }
    for name, fig in figures.items():
        path = tmp_path / "nested" / "dir" / f"{name}.png"
        out = plot.save_figure(fig, path)
        assert out == path and path.stat().st_size > 1000
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Only the PNGs are left: the temporary files were moved into place.
    assert sorted(p.name for p in (tmp_path / "nested" / "dir").iterdir()) == sorted(
        f"{name}.png" for name in figures
    )


@pytest.mark.slow
def test_import_is_cheap():
    code = "import sys, dajax.pictures; print(any(m.startswith('matplotlib') for m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
