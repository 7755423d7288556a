"""Private helpers shared by the figure modules: a detached Figure, arrays as float64, the
divergence markers, legends that keep clear of the data, twin axes with level zeros, and the
cell edges and log ticks of the (omega, zeta) maps."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

_JOINT_COLOURS = ("C0", "C1", "C2")
_DIVERGED_COLOUR = "crimson"
#: Legend order for 3 solid then 3 dashed lines: one column per joint (legends fill by column).
_BY_JOINT = (0, 3, 1, 4, 2, 5)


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
