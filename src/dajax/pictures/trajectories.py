"""Figures of rollouts: one rollout paper-style, damping cases side by side, and two rollouts
overlaid (before and after tuning)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ._axes import (
    _BY_JOINT,
    _JOINT_COLOURS,
    _align_zeros,
    _arr,
    _divergence,
    _figure,
    _legend_on_top,
    _mark_divergence,
    _tracking_error_mm,
    _with_divergence,
)

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from ..simulation.rollouts import Trajectory


def _joint_panel(ax, t, solid, dashed, t_div) -> None:
    """One panel of per-joint curves: ``solid`` and ``dashed`` each ``(values (N+1, 3),
    line width, label pattern with {} for the joint number)``, one colour per joint, the
    divergence marked, and a legend of one entry per joint and style on top."""
    for (values, width, label), style in ((solid, "-"), (dashed, "--")):
        for j, c in enumerate(_JOINT_COLOURS):
            ax.plot(t, values[:, j], color=c, lw=width, ls=style, label=label.format(j + 1))
    _mark_divergence(ax, t_div, float(t[-1]))
    _legend_on_top(ax, [ax.lines[i] for i in _BY_JOINT], ncol=3)


def _object_panel(ax_x, t, x_obj, x_ref, t_div, t_end: float) -> None:
    """Panel (b) of ``trajectory_figure``: the object centre's x against its reference on
    ``ax_x``, and y on a twin axis of its own scale (it moves millimetres while x moves
    decimetres)."""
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


def _wrench_panel(ax_w, t, w, t_div, t_end: float) -> None:
    """Panel (c) of ``trajectory_figure``: the contact forces on ``ax_w``, and the moment
    on a twin axis whose zero is level with the forces' zero."""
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


def trajectory_figure(tr: Trajectory, title: str | None = None) -> Figure:
    """A paper-style 2x2 figure of one rollout.

    The panels, against time t [s]: (a) the leader's joint angles q_b (solid) against the
    reference q_ref (dashed) [rad]; (b) the object centre's x (left axis) and y (right axis)
    against their references [m]; (c) the contact wrench fx, fy [N] (left axis) and moment m
    [N m] (right axis, dashed); (d) the joint torques of the follower tau_a (solid) and the
    leader tau_b (dashed) [N m]. A diverged rollout gets a dotted vertical line at
    t[diverged_step] in every panel, its frozen remainder shaded, and says so in the title.

    Args:
        tr: one rollout (a [`Trajectory`][dajax.Trajectory]).
        title: the figure's title; default "Cooperating arms: one rollout".

    Returns:
        The Figure: 4 panels plus 2 twin axes.
    """
    t = _arr(tr.t)
    q_b, q_ref = _arr(tr.q_b), _arr(tr.q_ref)
    x_obj, x_ref = _arr(tr.x_obj), _arr(tr.x_obj_ref)
    w, tau_a, tau_b = _arr(tr.wrench), _arr(tr.tau_a), _arr(tr.tau_b)
    t_div = _divergence(tr)

    fig = _figure((12.0, 8.5))
    (ax_q, ax_x), (ax_w, ax_tau) = fig.subplots(2, 2, sharex=True)
    t_end = float(t[-1])

    _joint_panel(ax_q, t, (q_b, 1.6, "$q_{{b{}}}$"), (q_ref, 1.2, "$q_{{r{}}}$ (ref.)"), t_div)
    ax_q.set_ylabel("leader joint angle [rad]")
    ax_q.set_title("(a) leader joints $q_b$ (solid) vs reference $q_r$ (dashed)")

    _object_panel(ax_x, t, x_obj, x_ref, t_div, t_end)
    _wrench_panel(ax_w, t, w, t_div, t_end)

    _joint_panel(ax_tau, t, (tau_a, 1.5, r"$\tau_{{a{}}}$"), (tau_b, 1.2, r"$\tau_{{b{}}}$"), t_div)
    ax_tau.set_ylabel("joint torque [N m]")
    ax_tau.set_xlabel("time t [s]")
    ax_tau.set_title("(d) torques: follower $a$ (solid), leader $b$ (dashed)")

    for ax in (ax_q, ax_x, ax_w, ax_tau):
        ax.grid(True, alpha=0.3)
        ax.set_xlim(t[0], t_end)
    fig.suptitle(_with_divergence(title or "Cooperating arms: one rollout", t_div))
    return fig


def damping_comparison_figure(
    trajectories: dict[str, Trajectory], title: str | None = None
) -> Figure:
    """Rollouts side by side, one column each: tracking error above, contact forces below.

    The top row is the object centre's tracking error |x_obj[:, :2] - x_obj_ref[:, :2]| [mm],
    the bottom row the contact forces fx and fy [N], against time t [s]. The y axes are
    shared along each row, so the columns compare directly. Diverged cases get a dotted
    vertical line, their frozen remainder shaded and "diverged" in their column title.

    Args:
        trajectories: a dict from each column's label to its rollout (a
            [`Trajectory`][dajax.Trajectory]).
        title: the figure's title; default "Damping cases compared".

    Returns:
        The Figure: 2 x len(trajectories) axes.

    Raises:
        ValueError: if ``trajectories`` is empty.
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


def before_after_figure(
    before: Trajectory,
    after: Trajectory,
    labels: tuple[str, str] = ("preset", "tuned"),
    title: str | None = None,
) -> Figure:
    """Two rollouts overlaid, in three stacked panels: tracking error, force and torque.

    The panels, against time t [s]: the object centre's tracking error norm [mm], the contact
    force norm |(fx, fy)| [N] (the paper regulates it to zero) and the follower's torque norm
    |tau_a| [N m]. A diverged rollout gets a dotted vertical line in its colour and its
    frozen remainder shaded.

    Args:
        before: the first rollout (a [`Trajectory`][dajax.Trajectory]), drawn solid.
        after: the second rollout, drawn dashed.
        labels: the names of the two.
        title: the figure's title; default "<labels[0]> vs <labels[1]>".

    Returns:
        The Figure: 3 axes.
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
