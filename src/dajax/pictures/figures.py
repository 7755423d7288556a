"""The figure set of the docs (``docs/figures``): the paper's Figs. 2-4 for both schemes, a paper-style
rollout, (omega, zeta) sweeps with the stability boundary, tuning before and after, and one
frame of the animation of the arms.

``dajax figures --out DIR`` calls ``make_figures``; the notebooks call the smaller
functions here, so the docs, the notebooks and the CLI draw the same data the same way.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..model.gains import DAMPING_CASES, LEADER_PRESET, Gains, implied_damping, paper_gains
from ..model.scenario import Scenario, paper_scenario
from ..model.system import paper_system
from ..simulation.rollouts import Trajectory, rollout
from ..tuning.objectives import objective
from ..tuning.optimizers import LBFGS
from ..tuning.sweeping import damping_grid, sweep
from ..tuning.tuner import tune

#: (omega_min, omega_max) [rad/s] and (zeta_min, zeta_max) of the follower sweeps, per scheme.
SWEEP_BOX = {
    "force_position": ((10.0, 300.0), (0.1, 3.0)),
    "force_position_decoupled": ((10.0, 300.0), (0.1, 3.0)),
    "position_position": ((3.0, 100.0), (0.1, 3.0)),
    "position_position_feedforward": ((3.0, 100.0), (0.1, 3.0)),
}


def damping_cases(scheme: str, scenario: Scenario | None = None) -> dict[str, Trajectory]:
    """Rollouts of the three damping presets of a scheme, on the paper's system.

    Args:
        scheme: a name of [`SCHEMES`][dajax.SCHEMES].
        scenario: the move and the simulation settings; default ``paper_scenario()``.

    Returns:
        A dict from each preset's name (overdamped, critical, underdamped) to its rollout.
    """
    scenario = paper_scenario() if scenario is None else scenario
    system = paper_system(scheme)
    return {
        case: rollout(system, paper_gains(case, scheme), scenario, scheme) for case in DAMPING_CASES
    }


class FollowerSweep(NamedTuple):
    """A sweep of the follower's (omega, zeta) at fixed leader gains (from ``follower_sweep``).

    Attributes:
        omega: the follower's natural frequencies, shape (n,) [rad/s].
        zeta: the follower's damping ratios, shape (m,) [-].
        cost: the cost of each cell, shape (n, m) [-].
        diverged: which cells diverged, shape (n, m) bool.
    """

    omega: np.ndarray
    zeta: np.ndarray
    cost: np.ndarray
    diverged: np.ndarray


def follower_sweep(
    scheme: str,
    n_omega: int = 24,
    n_zeta: int = 16,
    *,
    scenario: Scenario | None = None,
    leader=LEADER_PRESET,
    box=None,
    K_pp=None,
    progress: bool = False,
) -> FollowerSweep:
    """Sweep the follower's isotropic (omega, zeta) on a log grid, the leader's gains fixed.

    Args:
        scheme: a name of [`SCHEMES`][dajax.SCHEMES]; the plant is ``paper_system(scheme)``.
        n_omega: the number of natural frequencies.
        n_zeta: the number of damping ratios.
        scenario: the move and the simulation settings; default ``paper_scenario()``.
        leader: the leader's ``(omega [rad/s], zeta [-])``.
        box: ``((omega_min, omega_max), (zeta_min, zeta_max))`` [rad/s, -]; default
            ``SWEEP_BOX`` of the scheme.
        K_pp: None, or a contact stiffness, shape (3,) [N/m, N/m, N m/rad], that replaces the
            plant's (and scales the position schemes' gains).
        progress: whether to show a progress bar.

    Returns:
        The ``FollowerSweep``.
    """
    scenario = paper_scenario() if scenario is None else scenario
    (w_lo, w_hi), (z_lo, z_hi) = SWEEP_BOX[scheme] if box is None else box
    omega, zeta = np.geomspace(w_lo, w_hi, n_omega), np.geomspace(z_lo, z_hi, n_zeta)
    system = paper_system(scheme)
    if K_pp is not None:
        system = dataclasses.replace(system, K_pp=np.asarray(K_pp, float))
    gains, shape = damping_grid(
        [leader[0]], [leader[1]], omega, zeta, scheme=scheme, K_pp=system.K_pp
    )
    result = sweep(system, gains, scenario, scheme, progress=progress)
    return FollowerSweep(
        omega, zeta, result.cost.reshape(n_omega, n_zeta), result.diverged.reshape(n_omega, n_zeta)
    )


def tune_from_preset(
    scheme: str, case: str = "critical", steps: int = 20, *, scenario=None, progress=False
):
    """Tune a scheme's gains with L-BFGS from a preset, on the paper's system.

    Args:
        scheme: a name of [`SCHEMES`][dajax.SCHEMES].
        case: the preset to start from, one of [`DAMPING_CASES`][dajax.DAMPING_CASES].
        steps: the tuning steps.
        scenario: the move and the simulation settings; default ``paper_scenario()``.
        progress: whether to show a progress bar.

    Returns:
        ``(result, before, after)``: the [`TuneResult`][dajax.TuneResult], and the rollouts of the
        preset and of the tuned gains.
    """
    scenario = paper_scenario() if scenario is None else scenario
    system, start = paper_system(scheme), paper_gains(case, scheme)
    label = f"tune {scheme}" if progress else False
    problem = objective(system, scenario, scheme)
    result = tune(problem, start, LBFGS(), steps=steps, progress=label)
    before = rollout(system, start, scenario, scheme)
    after = rollout(system, result.gains, scenario, scheme)
    return result, before, after


def mean_follower_damping(gains: Gains, scheme: str) -> tuple[float, float]:
    """Where anisotropic gains sit on an isotropic (omega, zeta) sweep of the follower.

    Args:
        gains: one gain set.
        scheme: a name of [`SCHEMES`][dajax.SCHEMES].

    Returns:
        ``(omega, zeta)``: the geometric means over the axes of the follower's implied
        natural frequency [rad/s] and damping ratio [-].
    """
    d = implied_damping(gains, scheme)
    return tuple(float(np.exp(np.mean(np.log(d[k])))) for k in ("follower_omega", "follower_zeta"))


#: The time [s] of the animation frame the docs show: the preset's object is 20 mm off
#: its reference there, the tuned one's on it.
STILL_TIME = 0.3


def animation_still(scheme: str, before: Trajectory, after: Trajectory, t: float = STILL_TIME):
    """One frame of the animation of a preset's and tuned gains' rollouts, overlaid.

    Args:
        scheme: a name of [`SCHEMES`][dajax.SCHEMES]; the system is ``paper_system(scheme)``.
        before: the critical preset's rollout.
        after: the tuned gains' rollout, sampled at the same times.
        t: the frame's time [s].

    Returns:
        The Figure of ``animate``, drawn at ``t``.
    """
    from .animation import animate

    anim = animate(
        paper_system(scheme),
        [before, after],
        labels=["critical preset", "L-BFGS tuned"],
        title=f"{scheme}: the critical preset against L-BFGS tuned gains",
    )
    anim.draw(int(np.searchsorted(np.asarray(before.t), t)))
    return anim.figure


def pareto_of_preset(scheme: str, case: str = "critical", *, scenario=None, **options):
    """The Pareto front of a scheme from a preset, and its figure with the presets marked.

    Args:
        scheme: a name of [`SCHEMES`][dajax.SCHEMES]; the system is ``paper_system(scheme)``.
        case: the preset to start from, one of [`DAMPING_CASES`][dajax.DAMPING_CASES].
        scenario: the move and the simulation settings; default ``paper_scenario()``.
        **options: keyword arguments of [`pareto_front`][dajax.pareto_front].

    Returns:
        ``(front, figure)``: the [`ParetoFront`][dajax.ParetoFront] and its Figure.
    """
    from ..tuning.pareto import pareto_front, preset_scores
    from .tuning_figures import pareto_figure

    scenario = paper_scenario() if scenario is None else scenario
    system = paper_system(scheme)
    front = pareto_front(system, scenario, scheme, paper_gains(case, scheme), **options)
    presets = preset_scores(system, scenario, scheme)
    title = f"{scheme}: tracking, force and effort, re-tuned along the force weights' factor"
    return front, pareto_figure(front, presets, title=title)


def make_figures(out: str | Path, *, tune_steps: int = 20, progress: bool = False) -> list[Path]:
    """Write every figure of the docs into a folder (the force_position and position_position schemes).

    The files: damping_<scheme>.png, the three presets side by side (the paper's Figs. 2-4);
    trajectory_<scheme>.png, the critical preset, paper-style; tuned_<scheme>.png and
    history_<scheme>.png, L-BFGS from the critical preset; animation_frame.png, for
    force_position, that preset and the tuned gains overlaid in the frame of
    ``animate`` at ``STILL_TIME``; sweep_<scheme>.png, follower
    (omega, zeta) cost maps with the tuned gains' mean implied damping starred, and for
    force_position the decoupled variant's divergence region as the boundary line; and
    pareto_<scheme>.png, ``pareto_of_preset`` from the critical preset.

    Args:
        out: the folder to write into.
        tune_steps: the L-BFGS steps of the tuned figures.
        progress: whether to show progress bars.

    Returns:
        The paths written.
    """
    from .saving import save_figure
    from .sweep_maps import sweep_heatmap
    from .trajectories import before_after_figure, damping_comparison_figure, trajectory_figure
    from .tuning_figures import tuning_history_figure

    out = Path(out)
    written = []

    def save(fig, name):
        path = out / name
        save_figure(fig, path)
        written.append(path)

    decoupled = follower_sweep("force_position_decoupled", progress=progress)
    for scheme in ("force_position", "position_position"):
        cases = damping_cases(scheme)
        save(
            damping_comparison_figure(cases, title=f"{scheme}: damping presets"),
            f"damping_{scheme}.png",
        )
        save(
            trajectory_figure(cases["critical"], title=f"{scheme}, critical preset"),
            f"trajectory_{scheme}.png",
        )
        result, before, after = tune_from_preset(scheme, steps=tune_steps, progress=progress)
        save(
            before_after_figure(
                before, after, labels=("critical preset", "L-BFGS tuned"), title=scheme
            ),
            f"tuned_{scheme}.png",
        )
        save(
            tuning_history_figure(
                result.history, title=f"{scheme}: L-BFGS from the critical preset"
            ),
            f"history_{scheme}.png",
        )
        if scheme == "force_position":
            save(animation_still(scheme, before, after), "animation_frame.png")
        sw = follower_sweep(scheme, progress=progress)
        w, z = mean_follower_damping(result.gains, scheme)
        boundary = None
        title = f"{scheme}: follower sweep, leader omega = {LEADER_PRESET[0]:g} rad/s, zeta = {LEADER_PRESET[1]:g}"
        if scheme == "force_position":
            boundary = sw.diverged & ~decoupled.diverged
            title += "\n(line: where the decoupled variant is stable but this scheme diverges)"
        save(
            sweep_heatmap(
                sw.omega,
                sw.zeta,
                sw.cost,
                diverged=sw.diverged,
                boundary=boundary,
                marker=(w, z, "tuned follower (mean implied)"),
                title=title,
            ),  # fmt: skip
            f"sweep_{scheme}.png",
        )
        save(pareto_of_preset(scheme)[1], f"pareto_{scheme}.png")
    return written
