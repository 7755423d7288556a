"""Maps over a grid of (omega, zeta) gains: a sweep's cost and the certificate's margin."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ._axes import _arr, _edges, _figure, _plain_log_ticks, _spans

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure


def _checked_mask(name: str, mask, shape: tuple[int, int]) -> np.ndarray:
    """``mask`` as a bool array, or a ValueError when it is not of ``shape``."""
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {mask.shape}")
    return mask


def _sorted_sweep(omega, zeta, cost, diverged, boundary, integrator):
    """The sweep's arrays, checked and sorted along both axes (so that the cell edges are
    monotonic): ``omega``, ``zeta``, ``cost``, ``bad`` (diverged or not finite),
    ``boundary`` and ``integrator`` (None where not given)."""
    omega, zeta, cost = _arr(omega).ravel(), _arr(zeta).ravel(), _arr(cost)
    shape = (omega.size, zeta.size)
    if cost.shape != shape:
        raise ValueError(
            f"cost must have shape (len(omega), len(zeta)) = {shape}, got {cost.shape}"
        )
    bad = ~np.isfinite(cost)
    if diverged is not None:
        bad |= _checked_mask("diverged", diverged, shape)
    io, iz = np.argsort(omega), np.argsort(zeta)
    omega, zeta = omega[io], zeta[iz]
    cost, bad = cost[np.ix_(io, iz)], bad[np.ix_(io, iz)]
    masks = {}
    for name, mask in (("boundary", boundary), ("integrator", integrator)):
        if mask is not None:
            masks[name] = _checked_mask(name, mask, shape)[np.ix_(io, iz)]
    return omega, zeta, cost, bad, masks.get("boundary"), masks.get("integrator")


def _cost_norm(good: np.ndarray) -> tuple[Normalize, bool]:
    """The colour scale of the finite costs ``good``, and whether it is logarithmic (when
    they span more than 100x)."""
    from matplotlib.colors import LogNorm, Normalize

    log_c = _spans(good, 100.0)
    if good.size:
        norm = LogNorm(good.min(), good.max()) if log_c else Normalize(good.min(), good.max())
    else:
        norm = Normalize(0.0, 1.0)
    return norm, log_c


def _cost_mesh(fig: Figure, ax: Axes, x_e, y_e, cost, bad, cost_label: str) -> np.ndarray:
    """Draw the cells outside ``bad`` coloured by ``cost``, with the colour bar; returns their
    costs (the finite, non-diverged ones)."""
    good = cost[~bad]
    norm, log_c = _cost_norm(good)
    # pcolormesh takes C[row = y, col = x]: transpose cost[i_omega, j_zeta].
    mesh = ax.pcolormesh(
        x_e, y_e, np.ma.masked_array(cost, bad).T, norm=norm, cmap="viridis", shading="flat"
    )
    cbar = fig.colorbar(mesh, ax=ax)
    cbar.set_label(cost_label + (" (log scale)" if log_c else ""))
    return good


def _grey_cells(ax: Axes, x_e, y_e, bad: np.ndarray, diverged_given: bool):
    """Draw the ``bad`` cells flat grey; returns their legend handle."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    ax.pcolormesh(
        x_e,
        y_e,
        np.ma.masked_array(np.zeros(bad.shape), ~bad).T,
        cmap=ListedColormap(["0.55"]),
        shading="flat",
    )
    return Patch(
        facecolor="0.55",
        edgecolor="none",
        label="diverged" if diverged_given else "no finite cost",
    )


def _boundary_line(ax: Axes, omega, zeta, boundary: np.ndarray):
    """Draw the 0.5 contour of ``boundary``; returns its legend handle."""
    from matplotlib.lines import Line2D

    ax.contour(
        omega,
        zeta,
        boundary.astype(float).T,
        levels=[0.5],
        colors="white",
        linewidths=2.0,
        linestyles="--",
    )
    return Line2D([], [], color="white", lw=2.0, ls="--", label="stability boundary")


def _integrator_crosses(ax: Axes, omega, zeta, integrator: np.ndarray):
    """Cross the ``integrator`` cells (RK4 unstable at the step); returns the legend handle."""
    from matplotlib.lines import Line2D

    i, j = np.nonzero(integrator)
    ax.plot(omega[i], zeta[j], "x", ms=9, mew=2.0, color="black", ls="none")
    return Line2D(
        [],
        [],
        marker="x",
        ms=9,
        mew=2.0,
        color="black",
        ls="none",
        label="RK4 unstable at this dt (the step's limit, not the gains')",
    )  # fmt: skip


def _best_ring(ax: Axes, omega, zeta, cost: np.ndarray, bad: np.ndarray):
    """Ring the lowest cost outside ``bad`` ("sweep best"); returns its legend handle."""
    from matplotlib.lines import Line2D

    from ..tuning.sweeping import best_cell

    best = best_cell(np.where(bad, np.inf, cost), ("ω", "ζ"))
    (i, j), edge = best.index, " (on the grid's edge)" if best.edges else ""
    ax.plot(omega[i], zeta[j], "o", ms=11, mfc="none", mec="red", mew=2.2, ls="none")
    return Line2D(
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


def _star(ax: Axes, marker):
    """Star the point ``marker = (omega, zeta, label)`` with its label; returns its handle."""
    from matplotlib.lines import Line2D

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
    return Line2D([], [], marker="*", ms=14, mfc="gold", mec="black", ls="none", label=str(m_label))


def _grid_axes(ax: Axes, x_e, y_e, log_x: bool, log_y: bool) -> None:
    """Log scales with plain ticks where asked, and limits at the outer cell edges."""
    if log_x:
        ax.set_xscale("log")
        _plain_log_ticks(ax.xaxis)
    if log_y:
        ax.set_yscale("log")
        _plain_log_ticks(ax.yaxis)
    ax.set_xlim(x_e[0], x_e[-1])
    ax.set_ylim(y_e[0], y_e[-1])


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
    """A heatmap of a gain sweep's cost over natural frequency (x) and damping ratio (y).

    An axis is logarithmic when its values span more than 10x, the colour scale when the
    finite cost spans more than 100x. Diverged cells, and cells whose cost is not finite,
    are drawn flat grey. The grid's lowest finite, non-diverged cost is marked "sweep best"
    (and said to be on the grid's edge when it is).

    Args:
        omega: the natural frequencies, shape (n,) [rad/s].
        zeta: the damping ratios, shape (m,) [-].
        cost: the cost of each cell, shape (n, m): ``cost[i, j]`` at ``(omega[i], zeta[j])``.
        diverged: None, or which cells diverged, shape (n, m) bool.
        marker: None, or ``(omega, zeta, label)``: a labelled star (e.g. the tuned gains).
        boundary: None, or a shape (n, m) bool whose 0.5 contour is drawn as the "stability
            boundary" line.
        integrator: None, or which cells to cross, shape (n, m) bool: gains that RK4 cannot
            integrate at the sweep's step ([`pole_report`][dajax.pole_report]).
        title: the axes' title; default "Gain sweep: <cost_label>".
        cost_label: the colour bar's label.

    Returns:
        The Figure: the heatmap axes and its colour bar.

    Raises:
        ValueError: if ``cost``, ``diverged``, ``boundary`` or ``integrator`` is not of shape
            (len(omega), len(zeta)).
    """
    omega, zeta, cost, bad, boundary, integrator = _sorted_sweep(
        omega, zeta, cost, diverged, boundary, integrator
    )
    log_x, log_y = _spans(omega, 10.0), _spans(zeta, 10.0)
    fig = _figure((8.0, 6.0))
    ax = fig.subplots()
    x_e, y_e = _edges(omega, log_x), _edges(zeta, log_y)
    good = _cost_mesh(fig, ax, x_e, y_e, cost, bad, cost_label)
    handles = []
    if bad.any():
        handles.append(_grey_cells(ax, x_e, y_e, bad, diverged is not None))
    if boundary is not None and boundary.any() and not boundary.all():
        handles.append(_boundary_line(ax, omega, zeta, boundary))
    if integrator is not None and integrator.any():
        handles.append(_integrator_crosses(ax, omega, zeta, integrator))
    if good.size:
        handles.append(_best_ring(ax, omega, zeta, cost, bad))
    if marker is not None:
        handles.append(_star(ax, marker))
    _grid_axes(ax, x_e, y_e, log_x, log_y)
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
    """A map of the certificate's margin over the follower's gains, against simulation.

    The margin is coloured red (unstable) to blue (stable) about 0, with its zero contour
    (the certified boundary). An axis is logarithmic when its values span more than 10x.

    Args:
        omega: the follower's natural frequencies, shape (n,) [rad/s].
        zeta: the follower's damping ratios, shape (m,) [-].
        margin: the certificate's margin (``margin``, the least
            damping ratio) of each cell, shape (n, m) [-].
        diverged: None, or which cells diverged in a rollout, shape (n, m) bool: crossed.
        horizon: the rollouts' horizon, for the legend [s].
        title: the axes' title; default "Stability certificate against simulation".

    Returns:
        The Figure: the map's axes and its colour bar.

    Raises:
        ValueError: if ``margin`` or ``diverged`` is not of shape (len(omega), len(zeta)).
    """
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
    _grid_axes(ax, x_e, y_e, log_x, log_y)
    ax.set(xlabel="follower natural frequency ω_f [rad/s]", ylabel="follower damping ratio ζ_f [-]")
    ax.set_title(title or "Stability certificate against simulation")
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=2, fontsize="small")
    return fig
