"""Pictures of results (matplotlib): figures of rollouts, sweeps and tuning runs, the docs'
figure set, and the animation of the arms.

Every figure function takes plain arrays or [`Trajectory`][dajax.Trajectory] objects (JAX or
NumPy, float32 or float64) and returns a ``matplotlib.figure.Figure``. Figures are built
with the object-oriented API only: no pyplot, no backend selection, nothing is shown. Use
``save_figure`` to write one to PNG, and ``animate`` and ``save_animation`` to make and write
an animation of the arms (GIF or MP4).

The modules, one concept each: ``trajectories`` (rollouts), ``sweep_maps`` (maps over
(omega, zeta) grids), ``tuning_figures`` (tuning histories, budgets and Pareto fronts),
``saving`` (PNG files), ``animation``, and ``figures`` (the docs' figure set, imported by
name).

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
