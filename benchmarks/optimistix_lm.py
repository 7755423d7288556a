"""dajax's Levenberg-Marquardt (``tune(..., dajax.LevenbergMarquardt())``) against optimistix's, on the
six problems of docs/results.md (two schemes, three presets, the paper's 3 s move, float64).

Both minimise the same residuals (``objective.residuals``) in the 12 log-gains from the same
start. dajax's is the whole ``tune`` call with the flat-cost stopping rule alone (relative
improvement below 1e-5 for 3 steps, ``model_rtol=0``: the tolerance closest to optimistix's
below; at most 100 steps), timed after a 1-step warm-up call; optimistix's is
``optimistix.least_squares`` with ``LevenbergMarquardt(rtol=1e-5, atol=1e-5)`` and at most 100
steps, jitted, timed at its second call. Times are divided by one jitted forward objective
timed in the same process ("rollout-equivalents").

    python benchmarks/optimistix_lm.py
"""

from __future__ import annotations

import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import optimistix as optx  # noqa: E402
from _timing import median_time  # noqa: E402
from jax.flatten_util import ravel_pytree  # noqa: E402

import dajax  # noqa: E402

SCHEMES = ("force_position", "position_position")


def _seconds(call) -> tuple[float, object]:
    """Wall time [s] of ``call()`` and its result (a tune result is on the host already)."""
    start = time.perf_counter()
    out = call()
    if isinstance(out, tuple):  # (optimistix's solution: arrays on the device)
        jax.block_until_ready(out)
    return time.perf_counter() - start, out


def main() -> None:
    scenario = dajax.paper_scenario()
    print(
        "| problem | dajax LM: cost, steps, rollout-eq. | optimistix LM: cost, steps, rollout-eq. |"
    )
    print("|---|---|---|")
    for scheme in SCHEMES:
        problem = dajax.objective(dajax.paper_system(scheme), scenario, scheme)
        forward = jax.jit(lambda g, p=problem: p(g)[0])
        for case in dajax.DAMPING_CASES:
            preset = dajax.paper_gains(case, scheme)
            t_forward = median_time(lambda g=preset: forward(g))
            dajax.tune(problem, preset, dajax.LevenbergMarquardt(), steps=1)  # (compiles)
            t_ours, ours = _seconds(
                lambda g=preset: dajax.tune(
                    problem, g, dajax.LevenbergMarquardt(model_rtol=0.0), steps=100
                )
            )
            y0, unravel = ravel_pytree(jax.tree.map(jnp.log, preset))

            def residuals(y, _, unravel=unravel, p=problem):
                return p.residuals(jax.tree.map(jnp.exp, unravel(y)))

            @jax.jit
            def solve(y):
                solver = optx.LevenbergMarquardt(rtol=1e-5, atol=1e-5)
                sol = optx.least_squares(residuals, solver, y, max_steps=100, throw=False)
                return sol.value, sol.stats["num_steps"]

            solve(y0)  # (compiles)
            t_theirs, (y, steps) = _seconds(lambda y=y0: solve(y))
            theirs, steps = float(forward(jax.tree.map(jnp.exp, unravel(y)))), int(steps)
            print(
                f"| {scheme} from {case} | {ours.final_cost:.4f}, {len(ours.history['cost']) - 1}, "
                f"{t_ours / t_forward:.0f} | {theirs:.4f}, {steps}, {t_theirs / t_forward:.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
