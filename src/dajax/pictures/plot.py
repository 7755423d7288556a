"""Figures of rollouts, damping comparisons, gain sweeps and tuning runs (matplotlib).

Every function takes plain arrays or :class:`~dajax.Trajectory` objects (JAX or NumPy,
float32 or float64) and returns a :class:`matplotlib.figure.Figure`. Figures are built with
the object-oriented API only: no pyplot, no backend selection, nothing is shown. Use
:func:`save_figure` to write one to PNG. :func:`animate` and :func:`save_animation` (from
:mod:`dajax.pictures.animation`) make and write an animation of the arms (GIF or MP4).

matplotlib is imported when the first figure is made, so ``import dajax.pictures.plot`` is cheap.
"""

from __future__ import annotations

import io
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..core.storage import atomic_write_bytes
from .animation import ArmsAnimation, animate, save_animation

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from ..simulation.rollouts import Trajectory

__all__ = [
    "ArmsAnimation",
    "animate",
    "before_after_figure",
    "damping_comparison_figure",
    "pareto_figure",
    "save_animation",
    "save_figure",
    "sweep_heatmap",
    "trajectory_figure",
    "tuning_history_figure",
]

#: Resolution of :func:`save_figure` [dots per inch].
DPI = 120

_JOINT_COLOURS = ("C0", "C1", "C2")
_DIVERGED_COLOUR = "crimson"
#: Legend order for 3 solid then 3 dashed lines: one column per joint (legends fill by column).
_BY_JOINT = (0, 3, 1, 4, 2, 5)


# --------------------------------------------------------------------------- helpers


def _figure(figsize) -> Figure:
    """A new Figure with constrained layout, detached from pyplot."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def _arr(x) -> np.ndarray:
    """``x`` as a float64 NumPy array (accepts JAX arrays of any float dtype)."""
    return np.asarray(x, dtype=np.float64)


def _divergence(tr) -> float | None:
    """Divergence time [s] of ``tr``, or None when the rollout ran clean."""
    if not bool(np.asarray(tr.diverged)):
        return None
    t = _arr(tr.t)
    k = int(np.asarray(tr.diverged_step))
    return float(t[min(max(k, 0), len(t) - 1)])


def _mark_divergence(
    ax, t_div: float | None, t_end: float, colour: str = _DIVERGED_COLOUR, text: str = "diverged"
) -> None:
    """Dotted vertical line at the divergence time ``t_div`` [s], a rotated note beside it,
    and the frozen rest of the run (up to ``t_end``) shaded; nothing if ``t_div`` is None."""
    if t_div is None:
        return
    ax.axvspan(t_div, max(t_end, t_div), color="0.9", zorder=0, lw=0)
    ax.axvline(t_div, color=colour, lw=1.5, ls=":")
    ax.text(
        t_div,
        0.03,
        f"{text} ",
        transform=ax.get_xaxis_transform(),
        rotation=90,
        ha="right",
        va="bottom",
        color=colour,
        fontsize="small",
        bbox=dict(fc="white", ec="none", alpha=0.7, pad=1.0),
    )


def _legend_on_top(ax, handles, ncol: int, scaled=None):
    """Legend of ``handles`` across the top of ``ax``, with the y limits of ``ax`` and of
    the twin axes in ``scaled`` raised so that no data lies under it."""
    rows = -(-len(handles) // ncol)
    frac = 0.05 + 0.075 * rows  # share of the axes height the legend takes
    for a in scaled if scaled is not None else (ax,):
        lo, hi = a.get_ylim()
        a.set_ylim(lo, lo + (hi - lo) / (1.0 - frac))
    return ax.legend(
        handles=handles,
        ncol=ncol,
        loc="upper center",
        fontsize="small",
        framealpha=0.9,
        borderaxespad=0.3,
    )


def _align_zeros(ax1, ax2) -> None:
    """Put y = 0 at the same height on the twin axes ``ax1`` and ``ax2``."""
    lims = []
    for a in (ax1, ax2):
        lo, hi = a.get_ylim()
        lo, hi = min(lo, 0.0), max(hi, 0.0)
        if hi - lo <= 0:
            lo, hi = -1.0, 1.0
        lims.append((lo, hi))
    f = max(-lo / (hi - lo) for lo, hi in lims)  # zero's height, as a share of the axis
    for a, (lo, hi) in zip((ax1, ax2), lims):
        if f <= 0:
            a.set_ylim(0.0, hi)
        elif f >= 1:
            a.set_ylim(lo, 0.0)
        else:  # keep both ends in view: widen whichever side is short
            span = max(-lo / f, hi / (1.0 - f))
            a.set_ylim(-f * span, (1.0 - f) * span)


def _tracking_error_mm(tr) -> np.ndarray:
    """|x_obj[:, :2] - x_obj_ref[:, :2]| of ``tr`` [mm]."""
    return 1e3 * np.linalg.norm(_arr(tr.x_obj)[:, :2] - _arr(tr.x_obj_ref)[:, :2], axis=1)


def _with_divergence(title: str, t_div: float | None) -> str:
    return title if t_div is None else f"{title} (DIVERGED at t = {t_div:.3f} s)"


# --------------------------------------------------------------------------- one rollout


def trajectory_figure(tr: Trajectory, title: str | None = None) -> Figure:
    """Paper-style 2x2 figure of one rollout ``tr`` (a :class:`~dajax.Trajectory`).

    (a) leader joint angles q_b (solid) against the reference q_ref (dashed) [rad];
    (b) object-centre x (left axis) and y (right axis) against their references [m];
    (c) contact wrench fx, fy [N] (left axis) and moment m [N m] (right axis, dashed);
    (d) joint torques of the follower tau_a (solid) and the leader tau_b (dashed) [N m].
    Time t [s] on every x axis. A diverged rollout gets a dotted vertical line at
    t[diverged_step] in every panel, its frozen remainder shaded, and says so in the title. Returns the Figure
    (4 panels plus 2 twin axes).
    """
    t = _arr(tr.t)
    q_b, q_ref = _arr(tr.q_b), _arr(tr.q_ref)
    x_obj, x_ref = _arr(tr.x_obj), _arr(tr.x_obj_ref)
    w, tau_a, tau_b = _arr(tr.wrench), _arr(tr.tau_a), _arr(tr.tau_b)
    t_div = _divergence(tr)

    fig = _figure((12.0, 8.5))
    (ax_q, ax_x), (ax_w, ax_tau) = fig.subplots(2, 2, sharex=True)
    t_end = float(t[-1])

    # (a) leader joints
    for j, c in enumerate(_JOINT_COLOURS):
        ax_q.plot(t, q_b[:, j], color=c, lw=1.6, label=f"$q_{{b{j + 1}}}$")
    for j, c in enumerate(_JOINT_COLOURS):
        ax_q.plot(t, q_ref[:, j], color=c, lw=1.2, ls="--", label=f"$q_{{r{j + 1}}}$ (ref.)")
    _mark_divergence(ax_q, t_div, t_end)
    ax_q.set_ylabel("leader joint angle [rad]")
    ax_q.set_title("(a) leader joints $q_b$ (solid) vs reference $q_r$ (dashed)")
    _legend_on_top(ax_q, [ax_q.lines[i] for i in _BY_JOINT], ncol=3)

    # (b) object centre, y on its own scale (it moves millimetres while x moves decimetres)
    ax_y = ax_x.twinx()
    lines = ax_x.plot(t, x_obj[:, 0], color="C0", lw=1.6, label="x")
    lines += ax_x.plot(t, x_ref[:, 0], color="C0", lw=1.2, ls="--", label="x ref.")
    lines += ax_y.plot(t, x_obj[:, 1], color="C3", lw=1.6, label="y (right axis)")
    lines += ax_y.plot(t, x_ref[:, 1], color="C3", lw=1.2, ls="--", label="y ref. (right axis)")
    ax_x.set_ylabel("object centre x [m]", color="C0")
    ax_y.set_ylabel("object centre y [m]", color="C3")
    ax_x.tick_params(axis="y", colors="C0")
    ax_y.tick_params(axis="y", colors="C3")
    _mark_divergence(ax_x, t_div, t_end)
    _legend_on_top(ax_y, lines, ncol=2, scaled=(ax_x, ax_y))
    ax_x.set_title("(b) object centre vs reference")

    # (c) wrench, moment on a twin axis whose zero is level with the forces' zero
    ax_m = ax_w.twinx()
    lines = ax_w.plot(t, w[:, 0], color="C0", lw=1.6, label="$f_x$")
    lines += ax_w.plot(t, w[:, 1], color="C1", lw=1.6, label="$f_y$")
    lines += ax_m.plot(t, w[:, 2], color="C2", lw=1.3, ls="--", label="$m$ (right axis)")
    ax_w.axhline(0.0, color="0.6", lw=0.8)
    ax_w.set_ylabel("contact force $f_x$, $f_y$ [N]")
    ax_m.set_ylabel("contact moment $m$ [N m]", color="C2")
    ax_m.tick_params(axis="y", colors="C2")
    _mark_divergence(ax_w, t_div, t_end)
    _align_zeros(ax_w, ax_m)
    _legend_on_top(ax_m, lines, ncol=3, scaled=(ax_w, ax_m))
    ax_w.set_title("(c) contact wrench, follower on object")
    ax_w.set_xlabel("time t [s]")

    # (d) torques
    for j, c in enumerate(_JOINT_COLOURS):
        ax_tau.plot(t, tau_a[:, j], color=c, lw=1.5, label=rf"$\tau_{{a{j + 1}}}$")
    for j, c in enumerate(_JOINT_COLOURS):
        ax_tau.plot(t, tau_b[:, j], color=c, lw=1.2, ls="--", label=rf"$\tau_{{b{j + 1}}}$")
    _mark_divergence(ax_tau, t_div, t_end)
    ax_tau.set_ylabel("joint torque [N m]")
    ax_tau.set_xlabel("time t [s]")
    ax_tau.set_title("(d) torques: follower $a$ (solid), leader $b$ (dashed)")
    _legend_on_top(ax_tau, [ax_tau.lines[i] for i in _BY_JOINT], ncol=3)

    for ax in (ax_q, ax_x, ax_w, ax_tau):
        ax.grid(True, alpha=0.3)
        ax.set_xlim(t[0], t_end)
    fig.suptitle(_with_divergence(title or "Cooperating arms: one rollout", t_div))
    return fig


# --------------------------------------------------------------------------- several cases


def damping_comparison_figure(
    trajectories: dict[str, Trajectory], title: str | None = None
) -> Figure:
    """Side-by-side rollouts, one column per entry of ``trajectories`` (label -> Trajectory).

    Top row: object-centre tracking error |x_obj[:, :2] - x_obj_ref[:, :2]| [mm]; bottom
    row: contact forces fx and fy [N]; time t [s] across. The y axes are shared along each
    row, so the columns compare directly. Diverged cases get a dotted vertical line, their
    frozen remainder shaded and "diverged" in their column title. Returns the Figure (2 x len(trajectories) axes).
    """
    if not trajectories:
        raise ValueError("damping_comparison_figure needs at least one trajectory")
    n = len(trajectories)
    fig = _figure((4.2 * n + 1.0, 6.5))
    axes = np.asarray(fig.subplots(2, n, sharex=True, sharey="row", squeeze=False))
    for col, (label, tr) in enumerate(trajectories.items()):
        t = _arr(tr.t)
        w = _arr(tr.wrench)
        t_div = _divergence(tr)
        ax_e, ax_f = axes[0, col], axes[1, col]
        ax_e.plot(t, _tracking_error_mm(tr), color="C0", lw=1.6)
        ax_f.plot(t, w[:, 0], color="C0", lw=1.6, label="$f_x$")
        ax_f.plot(t, w[:, 1], color="C1", lw=1.6, label="$f_y$")
        ax_f.axhline(0.0, color="0.6", lw=0.8)
        for ax in (ax_e, ax_f):
            _mark_divergence(ax, t_div, float(t[-1]))
            ax.grid(True, alpha=0.3)
        ax_e.set_title(label if t_div is None else f"{label}\n(diverged at t = {t_div:.3f} s)")
        ax_f.set_xlabel("time t [s]")
    axes[0, 0].set_ylabel("object tracking error [mm]")
    axes[1, 0].set_ylabel("contact force [N]")
    # One legend for the force row; the shared y limits make room for it in every column.
    _legend_on_top(axes[1, 0], axes[1, 0].lines[:2], ncol=2)
    fig.suptitle(title or "Damping cases compared")
    return fig


# --------------------------------------------------------------------------- gain sweep


def _spans(values: np.ndarray, ratio: float) -> bool:
    """True when the positive finite ``values`` span more than ``ratio`` times."""
    v = values[np.isfinite(values)]
    return v.size > 0 and bool(np.all(v > 0)) and v.max() > ratio * v.min()


def _edges(centres: np.ndarray, log: bool) -> np.ndarray:
    """Cell edges around sorted cell ``centres`` (geometric midpoints on a log axis)."""
    c = np.log(centres) if log else centres
    if c.size == 1:
        half = 0.1 if log else max(0.1 * abs(c[0]), 0.5)
        e = np.array([c[0] - half, c[0] + half])
    else:
        mid = 0.5 * (c[1:] + c[:-1])
        e = np.concatenate([[2 * c[0] - mid[0]], mid, [2 * c[-1] - mid[-1]]])
    return np.exp(e) if log else e


def _plain_log_ticks(axis) -> None:
    """Label a log ``axis`` at 1, 2, 5 x 10^k with plain numbers (no crowded 3x10^0)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def sweep_heatmap(
    omega,
    zeta,
    cost,
    *,
    diverged=None,
    marker=None,
    boundary=None,
    integrator=None,
    title: str | None = None,
    cost_label: str = "cost",
) -> Figure:
    """Heatmap of a gain sweep: ``cost[i, j]`` at natural frequency ``omega[i]`` [rad/s]
    (x axis) and damping ratio ``zeta[j]`` [-] (y axis); ``cost`` has shape
    (len(omega), len(zeta)).

    An axis is logarithmic when its values span more than 10x, the colour scale when the
    finite cost spans more than 100x. ``diverged`` (bool, same shape as ``cost``) cells, and
    cells whose cost is not finite, are drawn flat grey. ``boundary`` (bool, same shape) has
    its 0.5 contour drawn as the "stability boundary" line. ``integrator`` (bool, same shape)
    cells are crossed: gains that RK4 cannot integrate at the sweep's step
    (:func:`dajax.pole_report`). ``marker = (omega, zeta, label)`` adds a labelled star (e.g.
    the tuned gains). The grid's lowest finite, non-diverged cost is marked "sweep best" (and
    said to be on the grid's edge when it is). ``cost_label`` names the colour bar.
    Returns the Figure (the heatmap axes plus its colour bar).
    """
    from matplotlib.colors import ListedColormap, LogNorm, Normalize
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    omega, zeta, cost = _arr(omega).ravel(), _arr(zeta).ravel(), _arr(cost)
    shape = (omega.size, zeta.size)
    if cost.shape != shape:
        raise ValueError(
            f"cost must have shape (len(omega), len(zeta)) = {shape}, got {cost.shape}"
        )
    bad = ~np.isfinite(cost)
    if diverged is not None:
        diverged = np.asarray(diverged, dtype=bool)
        if diverged.shape != shape:
            raise ValueError(f"diverged must have shape {shape}, got {diverged.shape}")
        bad |= diverged
    # Sort both axes so the cell edges are monotonic.
    io, iz = np.argsort(omega), np.argsort(zeta)
    omega, zeta = omega[io], zeta[iz]
    cost, bad = cost[np.ix_(io, iz)], bad[np.ix_(io, iz)]
    masks = {}
    for name, mask in (("boundary", boundary), ("integrator", integrator)):
        if mask is not None:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {mask.shape}")
            masks[name] = mask[np.ix_(io, iz)]
    boundary, integrator = masks.get("boundary"), masks.get("integrator")

    log_x, log_y = _spans(omega, 10.0), _spans(zeta, 10.0)
    good = cost[~bad]
    log_c = _spans(good, 100.0)
    if good.size:
        norm = LogNorm(good.min(), good.max()) if log_c else Normalize(good.min(), good.max())
    else:
        norm = Normalize(0.0, 1.0)

    fig = _figure((8.0, 6.0))
    ax = fig.subplots()
    x_e, y_e = _edges(omega, log_x), _edges(zeta, log_y)
    # pcolormesh takes C[row = y, col = x]: transpose cost[i_omega, j_zeta].
    mesh = ax.pcolormesh(
        x_e, y_e, np.ma.masked_array(cost, bad).T, norm=norm, cmap="viridis", shading="flat"
    )
    cbar = fig.colorbar(mesh, ax=ax)
    cbar.set_label(cost_label + (" (log scale)" if log_c else ""))
    handles = []
    if bad.any():
        ax.pcolormesh(
            x_e,
            y_e,
            np.ma.masked_array(np.zeros(shape), ~bad).T,
            cmap=ListedColormap(["0.55"]),
            shading="flat",
        )
        handles.append(
            Patch(
                facecolor="0.55",
                edgecolor="none",
                label="diverged" if diverged is not None else "no finite cost",
            )
        )
    if boundary is not None and boundary.any() and not boundary.all():
        ax.contour(
            omega,
            zeta,
            boundary.astype(float).T,
            levels=[0.5],
            colors="white",
            linewidths=2.0,
            linestyles="--",
        )
        handles.append(Line2D([], [], color="white", lw=2.0, ls="--", label="stability boundary"))
    if integrator is not None and integrator.any():
        i, j = np.nonzero(integrator)
        ax.plot(omega[i], zeta[j], "x", ms=9, mew=2.0, color="black", ls="none")
        handles.append(
            Line2D(
                [],
                [],
                marker="x",
                ms=9,
                mew=2.0,
                color="black",
                ls="none",
                label="RK4 unstable at this dt (the step's limit, not the gains')",
            )  # fmt: skip
        )
    if good.size:
        from ..tuning.sweeping import best_cell

        best = best_cell(np.where(bad, np.inf, cost), ("ω", "ζ"))
        (i, j), edge = best.index, " (on the grid's edge)" if best.edges else ""
        ax.plot(omega[i], zeta[j], "o", ms=11, mfc="none", mec="red", mew=2.2, ls="none")
        handles.append(
            Line2D(
                [],
                [],
                marker="o",
                ms=11,
                mfc="none",
                mec="red",
                mew=2.2,
                ls="none",
                label=f"sweep best: ω = {omega[i]:.3g}, ζ = {zeta[j]:.3g}{edge}",
            )
        )
    if marker is not None:
        m_omega, m_zeta, m_label = marker
        m_omega, m_zeta = float(np.asarray(m_omega)), float(np.asarray(m_zeta))
        ax.plot(m_omega, m_zeta, "*", ms=18, mfc="gold", mec="black", mew=1.0, ls="none")
        ax.annotate(
            str(m_label),
            (m_omega, m_zeta),
            xytext=(10, 8),
            textcoords="offset points",
            fontsize="small",
            bbox=dict(boxstyle="round,pad=0.2", fc="white", alpha=0.8),
        )
        handles.append(
            Line2D(
                [], [], marker="*", ms=14, mfc="gold", mec="black", ls="none", label=str(m_label)
            )
        )
    if log_x:
        ax.set_xscale("log")
        _plain_log_ticks(ax.xaxis)
    if log_y:
        ax.set_yscale("log")
        _plain_log_ticks(ax.yaxis)
    ax.set_xlim(x_e[0], x_e[-1])
    ax.set_ylim(y_e[0], y_e[-1])
    ax.set_xlabel("natural frequency ω [rad/s]")
    ax.set_ylabel("damping ratio ζ [-]")
    ax.set_title(title or f"Gain sweep: {cost_label}")
    # The legend sits under the axes, so it never hides a cell.
    if handles:
        fig.legend(
            handles=handles,
            loc="outside lower center",
            ncol=min(len(handles), 2),
            fontsize="small",
            facecolor="0.9",
        )
    return fig


def certificate_map(
    omega, zeta, margin, *, diverged=None, horizon: float | None = None, title: str | None = None
) -> Figure:
    """The certificate's margin over a follower (omega, zeta) slice against simulation:
    ``margin[i, j]`` (the least damping ratio, :func:`dajax.certify`) at ``omega[i]`` [rad/s]
    and ``zeta[j]`` [-], coloured red (unstable) to blue (stable) about 0, with its zero
    contour (the certified boundary); ``diverged`` (bool, same shape) cells, which diverged
    in a rollout of ``horizon`` [s], are crossed. Axes are logarithmic when their values
    span more than 10x. Returns the Figure."""
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.lines import Line2D

    omega, zeta, margin = _arr(omega).ravel(), _arr(zeta).ravel(), _arr(margin)
    shape = (omega.size, zeta.size)
    for name, grid in (("margin", margin), ("diverged", diverged)):
        if grid is not None and np.shape(grid) != shape:
            raise ValueError(f"{name} must have shape {shape}, got {np.shape(grid)}")
    io, iz = np.argsort(omega), np.argsort(zeta)
    omega, zeta, margin = omega[io], zeta[iz], margin[np.ix_(io, iz)]
    log_x, log_y = _spans(omega, 10.0), _spans(zeta, 10.0)
    fig = _figure((7.5, 5.5))
    ax = fig.subplots()
    x_e, y_e = _edges(omega, log_x), _edges(zeta, log_y)
    norm = TwoSlopeNorm(0.0, vmin=-1.0, vmax=1.0)
    mesh = ax.pcolormesh(x_e, y_e, margin.T, norm=norm, cmap="RdBu", shading="flat")
    fig.colorbar(mesh, ax=ax).set_label("certificate margin (least damping ratio)")
    handles = []
    if np.nanmin(margin) < 0 < np.nanmax(margin):
        ax.contour(omega, zeta, margin.T, levels=[0.0], colors="black", linewidths=2.0)
        handles.append(Line2D([], [], color="black", lw=2.0, label="certified boundary (margin 0)"))
    if diverged is not None and np.any(diverged):
        i, j = np.nonzero(np.asarray(diverged, bool)[np.ix_(io, iz)])
        ax.plot(omega[i], zeta[j], "x", ms=8, mew=1.8, color="black", ls="none")
        run = f" over {horizon:g} s" if horizon is not None else ""
        handles.append(
            Line2D([], [], marker="x", ms=8, mew=1.8, color="black", ls="none",
                   label=f"diverged in simulation{run}")
        )  # fmt: skip
    for log, axis, set_scale in (
        (log_x, ax.xaxis, ax.set_xscale),
        (log_y, ax.yaxis, ax.set_yscale),
    ):
        if log:
            set_scale("log")
            _plain_log_ticks(axis)
    ax.set_xlim(x_e[0], x_e[-1])
    ax.set_ylim(y_e[0], y_e[-1])
    ax.set(xlabel="follower natural frequency ω_f [rad/s]", ylabel="follower damping ratio ζ_f [-]")
    ax.set_title(title or "Stability certificate against simulation")
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=2, fontsize="small")
    return fig


# --------------------------------------------------------------------------- tuning run


def _positive_scale(ax, values: list[np.ndarray]) -> None:
    """Log y on ``ax`` when all finite ``values`` are > 0, else symmetric log."""
    finite = np.concatenate([v[np.isfinite(v)] for v in values]) if values else np.array([])
    if finite.size and np.all(finite > 0):
        ax.set_yscale("log")
    else:
        ax.set_yscale("symlog", linthresh=1e-3)


def tuning_history_figure(history: dict[str, np.ndarray], title: str | None = None) -> Figure:
    """Progress of a gain-tuning run; ``history`` maps names to 1-D arrays over steps.

    ``history["cost"]`` (required) is drawn on a log y axis with its lowest value marked;
    every cost term present (:data:`~dajax.cost.TERMS`; other bookkeeping such as
    "grad_norm" or "evaluations" is left out) is divided by its first finite non-zero
    value and drawn, log y, in a second panel, so all terms start at 1. x = tuning step.
    Without other entries the figure has one panel. Values that are not all positive use a
    symmetric-log axis instead. Returns the Figure.
    """
    if "cost" not in history:
        raise ValueError(f"history must contain 'cost'; got keys {sorted(history)}")
    cost = _arr(history["cost"]).ravel()
    from ..tuning.costs import TERMS

    terms = {k: _arr(history[k]).ravel() for k in TERMS if k in history}

    fig = _figure((11.0 if terms else 7.0, 4.5))
    axes = fig.subplots(1, 2 if terms else 1, squeeze=False)[0]
    ax_c = axes[0]
    steps = np.arange(cost.size)
    ax_c.plot(
        steps, cost, color="C0", lw=1.6, marker="." if cost.size <= 60 else None, label="cost"
    )
    if np.isfinite(cost).any():
        k = int(np.nanargmin(np.where(np.isfinite(cost), cost, np.nan)))
        ax_c.plot(
            k,
            cost[k],
            "o",
            ms=9,
            mfc="none",
            mec="red",
            mew=2.0,
            ls="none",
            label=f"lowest: {cost[k]:.4g} at step {k}",
        )
    _positive_scale(ax_c, [cost])
    ax_c.set_xlabel("tuning step")
    ax_c.set_ylabel("cost (objective value)")
    ax_c.set_title("cost")
    ax_c.grid(True, which="both", alpha=0.3)
    ax_c.legend(fontsize="small", loc="best")

    if terms:
        ax_t = axes[1]
        scaled = []
        for i, (name, v) in enumerate(terms.items()):
            ref = v[np.isfinite(v) & (v != 0)]
            r = v / ref[0] if ref.size else v
            scaled.append(r)
            ax_t.plot(
                np.arange(v.size),
                r,
                lw=1.5,
                color=f"C{i % 10}",
                label=name if ref.size else f"{name} (all zero)",
            )
        _positive_scale(ax_t, scaled)
        ax_t.axhline(1.0, color="0.5", lw=0.8, ls=":")
        ax_t.set_xlabel("tuning step")
        ax_t.set_ylabel("term / its first value [-]")
        ax_t.set_title("terms, normalised to their first value")
        ax_t.grid(True, which="both", alpha=0.3)
        ax_t.legend(fontsize="small", loc="best", ncol=1 if len(terms) <= 6 else 2)
    fig.suptitle(title or "Gain tuning history")
    return fig


# --------------------------------------------------------------------------- before / after


def before_after_figure(
    before: Trajectory,
    after: Trajectory,
    labels: tuple[str, str] = ("preset", "tuned"),
    title: str | None = None,
) -> Figure:
    """Two rollouts overlaid (``before`` solid, ``after`` dashed), in three stacked panels
    sharing time t [s]: object-centre tracking error norm [mm], contact force norm
    |(fx, fy)| [N] (the paper regulates it to zero) and follower torque norm |tau_a| [N m].
    ``labels`` name the two. A diverged rollout gets a dotted vertical line in its colour
    and its frozen remainder shaded. Returns the Figure (3 axes).
    """
    fig = _figure((9.0, 8.5))
    axes = fig.subplots(3, 1, sharex=True)
    t_end = 0.0
    for tr, label, colour, ls in ((before, labels[0], "C0", "-"), (after, labels[1], "C3", "--")):
        t = _arr(tr.t)
        t_end = max(t_end, float(t[-1]))
        t_div = _divergence(tr)
        series = (
            _tracking_error_mm(tr),
            np.linalg.norm(_arr(tr.wrench)[:, :2], axis=1),
            np.linalg.norm(_arr(tr.tau_a), axis=1),
        )
        for ax, y in zip(axes, series):
            ax.plot(
                t,
                y,
                color=colour,
                ls=ls,
                lw=1.6,
                label=label if t_div is None else f"{label} (diverged at t = {t_div:.3f} s)",
            )
            _mark_divergence(ax, t_div, float(t[-1]), colour=colour, text=f"{label} diverged")
    for ax, ylabel, sub in zip(
        axes,
        ("tracking error [mm]", r"force $|(f_x, f_y)|$ [N]", r"torque $|\tau_a|$ [N m]"),
        ("object-centre tracking error", "contact force norm", "follower torque norm"),
    ):
        ax.set_ylabel(ylabel)
        ax.set_title(sub, fontsize="medium")
        ax.grid(True, alpha=0.3)
    _legend_on_top(axes[0], axes[0].lines[:2], ncol=2)
    axes[-1].set_xlabel("time t [s]")
    axes[-1].set_xlim(0.0, t_end)
    fig.suptitle(title or f"{labels[0]} vs {labels[1]}")
    return fig


def pareto_figure(
    front, presets: dict[str, dict] | None = None, title: str | None = None
) -> Figure:
    """The trade between tracking, force regulation and effort of a
    :class:`~dajax.ParetoFront`: each tuned point's tracking RMS [mm] against its force RMS
    [N] (left) and its effort RMS [N m] (right), coloured by its trade factor (log scale)
    and joined in the order of the factors. Points on the front are edged in black, the
    others faded; the default weighting's optimum is ringed by a star. ``presets[label]``:
    a dict with ``tracking_rms`` [m], ``force_rms`` [N] and ``effort_rms`` [N m] (as
    :func:`dajax.tuning.pareto.scores` gives), marked in black. Tracking is on a log axis. Returns
    the Figure (2 axes)."""
    from matplotlib.colors import LogNorm
    from matplotlib.lines import Line2D

    trade, on_front, default = front.column("trade"), np.asarray(front.on_front), front.default
    tracking = 1e3 * front.column("tracking_rms")
    norm = LogNorm(trade.min(), trade.max()) if trade.max() > trade.min() else None
    fig = _figure((11.0, 4.6))
    axes = fig.subplots(1, 2, sharey=True)
    markers = dict(zip((presets or {}), "sD^v"))
    coloured = None  # (a scatter of the points, for the colour bar)
    for ax, column, xlabel in (
        (axes[0], "force_rms", "force RMS $|(f_x, f_y) - f_d|$ [N]"),
        (axes[1], "effort_rms", "effort RMS $|\\tau_{fb}|$ [N m]"),
    ):
        x = front.column(column)
        ax.plot(x, tracking, color="0.6", lw=1.0, zorder=1)
        for on, style in ((True, dict(edgecolors="k", alpha=1.0)), (False, dict(alpha=0.45))):
            pick = on_front == on
            points = ax.scatter(
                x[pick], tracking[pick], c=trade[pick], cmap="viridis", norm=norm, s=46,
                linewidths=1.0, zorder=3, **style,
            )  # fmt: skip
            coloured = points if pick.any() else coloured
        ax.scatter(
            x[default], tracking[default], marker="*", s=300, facecolors="none",
            edgecolors="crimson", linewidths=1.5, zorder=4,
        )  # fmt: skip
        for label, values in (presets or {}).items():
            ax.scatter(
                values[column], 1e3 * values["tracking_rms"], marker=markers[label],
                color="k", s=36, zorder=4,
            )  # fmt: skip
        ax.set(yscale="log", xlabel=xlabel)
        ax.grid(True, which="both", alpha=0.3)
    _plain_log_ticks(axes[0].yaxis)
    axes[0].set_ylabel("tracking RMS [mm]")
    dot = dict(ls="none", markersize=7)
    handles = [
        Line2D(
            [], [], marker="o", color="C2", markeredgecolor="k", label="tuned, on the front", **dot
        ),
        Line2D([], [], marker="o", color="C2", alpha=0.45, label="tuned, dominated", **dot),
        Line2D(
            [],
            [],
            marker="*",
            color="crimson",
            markerfacecolor="none",
            markersize=14,
            ls="none",
            label="default weights' optimum",
        ),  # fmt: skip
        *(
            Line2D([], [], marker=m, color="k", label=f"{label} preset", **dot)
            for label, m in markers.items()
        ),
    ]
    axes[0].legend(handles=handles, fontsize="small", loc="center right")
    if norm is not None and coloured is not None:
        bar = fig.colorbar(coloured, ax=axes, shrink=0.9)
        bar.set_label("trade factor on the traded weights")
    fig.suptitle(title or "tracking, force and effort of the tuned gains")
    return fig


# --------------------------------------------------------------------------- saving


def budget_figure(
    panels: dict[str, dict[str, tuple]],
    title: str | None = None,
    reference: dict[str, float] | None = None,
) -> Figure:
    """Best cost so far against the rollouts spent, one panel per problem.

    ``panels[problem][method] = (rollouts, best_cost)`` (1-D arrays); ``reference[problem]``
    is an optional horizontal line (e.g. a dense sweep's best cost).
    """
    fig = _figure((4.2 * len(panels), 3.8))
    axes = np.atleast_1d(fig.subplots(1, len(panels), squeeze=False)[0])
    for ax, (problem, curves) in zip(axes, panels.items()):
        for method, (rollouts, best) in curves.items():
            ax.step(_arr(rollouts), _arr(best), where="post", lw=1.6, label=method)
        if reference and problem in reference:
            ax.axhline(reference[problem], color="0.3", ls=":", lw=1.2, label="dense sweep best")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("rollout-equivalents spent")
        ax.set_ylabel("best cost so far")
        ax.set_title(problem)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title or "best cost against budget")
    return fig


def save_figure(fig: Figure, path) -> Path:
    """Write ``fig`` to ``path`` as a PNG at 120 dpi and close it; returns ``path`` as a Path.

    The parent folder is created if needed. The image goes to a temporary file in the same
    folder first and is moved into place with ``os.replace``, so ``path`` never holds a
    partial image.
    """
    from matplotlib.backend_bases import FigureCanvasBase
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if type(fig.canvas) is FigureCanvasBase:  # a bare Figure(): give it an Agg canvas
        FigureCanvasAgg(fig)  # attaches itself as fig.canvas; needs no pyplot or backend
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI)
    atomic_write_bytes(path, buffer.getvalue())
    pyplot = sys.modules.get("matplotlib.pyplot")
    if pyplot is not None:  # a figure made through pyplot is released from its registry
        pyplot.close(fig)
    return Path(path)
