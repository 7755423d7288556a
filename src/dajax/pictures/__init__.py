"""Pictures of results (matplotlib): figures of rollouts, sweeps and tuning runs, the README's
figure set, and the animation of the arms.

Every figure function takes plain arrays or :class:`~dajax.Trajectory` objects (JAX or
NumPy, float32 or float64) and returns a :class:`matplotlib.figure.Figure`. Figures are built
with the object-oriented API only: no pyplot, no backend selection, nothing is shown. Use
:func:`save_figure` to write one to PNG, and :func:`animate` and :func:`save_animation` to
make and write an animation of the arms (GIF or MP4).

The modules, one concept each: :mod:`~dajax.pictures.trajectories` (rollouts),
:mod:`~dajax.pictures.sweep_maps` (maps over (omega, zeta) grids),
:mod:`~dajax.pictures.tuning_figures` (tuning histories, budgets and Pareto fronts),
:mod:`~dajax.pictures.saving` (PNG files), :mod:`~dajax.pictures.animation` and
:mod:`~dajax.pictures.figures` (the README's figure set, imported by name).

matplotlib is imported when the first figure is made, so ``import dajax.pictures`` is cheap.
"""

from .animation import ArmsAnimation, animate, save_animation
from .saving import DPI, save_figure
from .sweep_maps import certificate_map, sweep_heatmap
from .trajectories import before_after_figure, damping_comparison_figure, trajectory_figure
from .tuning_figures import budget_figure, pareto_figure, tuning_history_figure

__all__ = [
    "DPI",
    "ArmsAnimation",
    "animate",
    "before_after_figure",
    "budget_figure",
    "certificate_map",
    "damping_comparison_figure",
    "pareto_figure",
    "save_animation",
    "save_figure",
    "sweep_heatmap",
    "trajectory_figure",
    "tuning_history_figure",
]
