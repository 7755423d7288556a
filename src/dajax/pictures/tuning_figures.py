"""Figures of searches over gains: a tuning run's history, the best cost against the budget
spent, and a Pareto front of tracking, force and effort."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ._axes import _arr, _figure, _plain_log_ticks

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure


def _positive_scale(ax, values: list[np.ndarray]) -> None:
    """Log y on ``ax`` when all finite ``values`` are > 0, else symmetric log."""
    finite = np.concatenate([v[np.isfinite(v)] for v in values]) if values else np.array([])
    if finite.size and np.all(finite > 0):
        ax.set_yscale("log")
    else:
        ax.set_yscale("symlog", linthresh=1e-3)


def tuning_history_figure(history: dict[str, np.ndarray], title: str | None = None) -> Figure:
    """The progress of a gain-tuning run: the cost, and the cost terms relative to their start.

    The cost is drawn on a log y axis with its lowest value marked. Every cost term present
    (of [`TERMS`][dajax.TERMS]; other bookkeeping such as "grad_norm" or "evaluations" is left
    out) is divided by its first finite non-zero value and drawn, log y, in a second panel,
    so that all terms start at 1. Values that are not all positive get a symmetric-log axis
    instead.

    Args:
        history: a dict from names to 1-D arrays over the tuning steps; ``"cost"`` is
            required.
        title: the figure's title; default "Gain tuning history".

    Returns:
        The Figure: one panel, or two when a cost term is present.

    Raises:
        ValueError: if ``history`` has no ``"cost"``.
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


def budget_figure(
    panels: dict[str, dict[str, tuple]],
    title: str | None = None,
    reference: dict[str, float] | None = None,
) -> Figure:
    """The best cost so far against the rollouts spent, one panel per problem.

    Args:
        panels: ``panels[problem][method] = (rollouts, best_cost)``, two 1-D arrays of one
            length: rollout-equivalents spent, and the best cost [-] after them.
        title: the figure's title; default "best cost against budget".
        reference: None, or ``reference[problem]``: a horizontal line at that cost (e.g. a
            dense sweep's best) [-].

    Returns:
        The Figure: one axes per problem.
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


def _pareto_handles(markers: dict[str, str]) -> list:
    """The legend of ``pareto_figure``: the tuned points, on and off the front, the
    default weighting's optimum, and each preset by its marker in ``markers``."""
    from matplotlib.lines import Line2D

    dot = dict(ls="none", markersize=7)
    return [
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


def pareto_figure(
    front, presets: dict[str, dict] | None = None, title: str | None = None
) -> Figure:
    """The trade between tracking, force regulation and effort along a Pareto front.

    Each tuned point's tracking RMS [mm] is drawn against its force RMS [N] (left) and its
    effort RMS [N m] (right), coloured by its trade factor (log scale) and joined in the
    order of the factors. Points on the front are edged in black, the others faded; the
    default weighting's optimum is ringed by a star. Tracking is on a log axis.

    Args:
        front: a [`ParetoFront`][dajax.ParetoFront].
        presets: None, or a dict from a label to a dict with ``tracking_rms`` [m],
            ``force_rms`` [N] and ``effort_rms`` [N m] (as
            ``dajax.tuning.pareto.scores`` gives), marked in black; at most 4.
        title: the figure's title; default "tracking, force and effort of the tuned gains".

    Returns:
        The Figure: 2 axes, and a colour bar when the trade factors differ.
    """
    from matplotlib.colors import LogNorm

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
    axes[0].legend(handles=_pareto_handles(markers), fontsize="small", loc="center right")
    if norm is not None and coloured is not None:
        bar = fig.colorbar(coloured, ax=axes, shrink=0.9)
        bar.set_label("trade factor on the traded weights")
    fig.suptitle(title or "tracking, force and effort of the tuned gains")
    return fig
