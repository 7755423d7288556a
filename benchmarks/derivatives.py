"""Derivatives and reductions against one rollout, measured in one run (issue 16's rows).

    python benchmarks/derivatives.py                 # about 2 min on 2 cores
    python benchmarks/derivatives.py --plain-loops   # without dajax.core.xla_flags.ONE_FUNCTION_LOOPS

The paper's 3 s case, ``force_position``, float64, critical preset. Ratios are to the jitted
forward objective (the running cost, no trajectory stored), timed interleaved after warm-up
(15 rounds, each calling every function once; the median of the per-round ratios, with
their quartiles, so that the machine's drift during the run does not bias them):
``value_and_grad``, ``jax.vmap`` of 12 forwards, ``jax.jacfwd`` over the 12
log-gains of the cost and of the residuals (what ``tune(objective, gains, dajax.LevenbergMarquardt())`` takes). Then
where their time goes (XLA's FLOPs per field evaluation and the FLOP rates the times imply,
against the rate each target needs, and a matmul's for scale). Then a
sweep of 1024 sets accumulating (default) against stacking (``cost=`` of the trajectory),
and the compiled programs' memory (XLA's analysis: temporaries plus output) against the
horizon, for the reduced and the stacked rollout.
"""

from __future__ import annotations

import os
import sys
import time
from functools import partial
from pathlib import Path

from dajax.core.xla_flags import ONE_FUNCTION_LOOPS, add_xla_flags, host_devices  # noqa: E402

# Before JAX starts: one XLA host device per core, so that the sweep's sharding uses every
# core, and (unless --plain-loops) loops compiled into one function (dajax.core.xla_flags).
PLAIN_LOOPS = "--plain-loops" in sys.argv
add_xla_flags(host_devices(os.cpu_count() or 1), *([] if PLAIN_LOOPS else [ONE_FUNCTION_LOOPS]))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.flatten_util import ravel_pytree  # noqa: E402

import dajax  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _flops import compiled_flops, matmul_gflops  # noqa: E402
from _timing import interleaved_ratios  # noqa: E402

SCHEME = "force_position"


def derivative_ratios(system, scenario, gains) -> tuple[dict, dict]:
    objective = dajax.objective(system, scenario, SCHEME)
    x, unravel = ravel_pytree(jax.tree.map(jnp.log, gains))

    def cost(y):
        return objective(jax.tree.map(jnp.exp, unravel(y)))[0]

    def residuals(y):
        return objective.residuals(jax.tree.map(jnp.exp, unravel(y)))

    batch = x[None] + 0.01 * jnp.arange(12.0)[:, None]
    timed = {
        "forward": (jax.jit(cost), x),
        "value_and_grad": (jax.jit(jax.value_and_grad(cost)), x),
        "vmap of 12 forwards": (jax.jit(jax.vmap(cost)), batch),
        "jacfwd of the cost (12)": (jax.jit(jax.jacfwd(cost)), x),
        "jacfwd of the residuals (12)": (jax.jit(jax.jacfwd(residuals)), x),
    }
    measured = interleaved_ratios(
        {name: partial(f, a) for name, (f, a) in timed.items()}, "forward"
    )
    rows = {"forward [ms]": 1e3 * measured["forward"][0]}
    for name, (_, ratio, low, high) in measured.items():
        if name != "forward":
            rows[f"{name} / forward"] = ratio
            rows[f"{name} / forward, quartiles"] = f"{low:.3g}-{high:.3g}"
    # each one's time as its ratio times the forward's, so that the profile's rates agree
    # with the ratios (the median of the per-round ratios, not the ratio of the medians)
    forward = measured["forward"][0]
    return rows, {name: forward * m[1] for name, m in measured.items()}


#: issue 16's targets for the ratios to one forward
TARGETS = {"value_and_grad": 2.5, "vmap of 12 forwards": 2, "jacfwd of the cost (12)": 3}


def field_profile(system, scenario, gains, seconds: dict) -> dict:
    """Where the time of each derivative goes, per closed-loop field evaluation (4 per RK4
    step, 4 n_steps per rollout): XLA's FLOP count of what the program does per evaluation,
    as a multiple of the forward's; the FLOP rate [GFLOP/s] that its measured time
    (``seconds``, from :func:`derivative_ratios`) implies, all of it charged to the field;
    and the rate at which it would meet its target ratio. ``value_and_grad`` per evaluation
    is the stage run forward and, in the backward pass, its ``vjp`` under the per-stage
    checkpoint (the field recomputed, then transposed); ``jacfwd``'s is the field's ``jvp``
    along 12 state directions, which stand in for the 12 gains' tangents."""
    field = dajax.closed_loop_field(system, gains, scenario, SCHEME)
    x = dajax.initial_state(system, scenario).x

    def f(y):
        return field(0.5, y)

    def backward(y):
        return jax.vjp(jax.checkpoint(f), y)[1](jnp.ones_like(y))[0]

    forward = compiled_flops(f, x)
    counts = {
        "forward": forward,
        "value_and_grad": forward + compiled_flops(backward, x),
        "vmap of 12 forwards": compiled_flops(jax.vmap(f), x + 1e-3 * jnp.arange(12.0)[:, None]),
        "jacfwd of the cost (12)": compiled_flops(jax.jacfwd(f), x),
    }
    evaluations = 4 * scenario.n_steps
    rows = {"field evaluation, forward [FLOPs]": forward}
    for name, count in counts.items():
        rate = count * evaluations / seconds[name] / 1e9
        if name == "forward":
            rows["forward [GFLOP/s]"] = rate
            continue
        needed = count * evaluations / (TARGETS[name] * seconds["forward"]) / 1e9
        rows[f"{name}: FLOPs / forward's"] = count / forward
        rows[f"{name} [GFLOP/s]"] = rate
        rows[f"{name}: GFLOP/s for <= {TARGETS[name]:g}"] = needed
    return rows


def matmul_rate() -> dict:
    """A float64 512 x 512 matmul's GFLOP/s here (XLA's matrix library, free to use every
    core): what this CPU's vector units reach on dense arithmetic, for scale."""
    return {"float64 512x512 matmul [GFLOP/s]": matmul_gflops(512, 7)}


def sweep_rates(system, scenario, n: int = 1024) -> dict:
    rng = np.random.default_rng(0)
    batch = dajax.stack_gains(
        [
            dajax.Gains.from_damping(
                (rng.uniform(5, 30), 1.0), (rng.uniform(30, 80), 1.0), scheme=SCHEME
            )
            for _ in range(n)
        ]
    )

    def stacked(tr):
        return dajax.cost(tr, w_d=scenario.w_d)

    rates = {}
    for label, cost in (("accumulating", None), ("stacking", stacked)):
        warm = jax.tree.map(lambda a: a[:256], batch)
        dajax.sweep(system, warm, scenario, SCHEME, cost=cost)
        t0 = time.perf_counter()
        dajax.sweep(system, batch, scenario, SCHEME, cost=cost)
        rates[f"sweep {label} [steps/s]"] = n * scenario.n_steps / (time.perf_counter() - t0)
    return rates


def memory_against_horizon(system, gains) -> dict:
    running = dajax.RunningCost(dajax.CostWeights(), np.zeros(3), 1e-3)
    out = {}
    for horizon in (0.1, 1.0, 10.0):
        scenario = dajax.paper_scenario(horizon=horizon, motion_time=0.1)

        def reduced(g, scenario=scenario):
            return dajax.reduce_rollout(system, g, scenario, SCHEME, running).value

        def stacked(g, scenario=scenario):
            return dajax.rollout(system, g, scenario, SCHEME)

        for label, f in (("reduced", reduced), ("stacked", stacked)):
            m = jax.jit(f).lower(gains).compile().memory_analysis()
            out[f"{label} rollout, {horizon:g} s [KiB]"] = (
                m.temp_size_in_bytes + m.output_size_in_bytes
            ) / 1024
    return out


def main() -> None:
    system, scenario = dajax.paper_system(SCHEME), dajax.paper_scenario()
    gains = dajax.paper_gains("critical", SCHEME)
    rows, seconds = derivative_ratios(system, scenario, gains)
    rows |= field_profile(system, scenario, gains, seconds)
    rows |= matmul_rate()
    rows |= sweep_rates(system, scenario)
    rows |= memory_against_horizon(system, gains)
    loops = "XLA's default loops" if PLAIN_LOOPS else "ONE_FUNCTION_LOOPS"
    print(f"dajax {dajax.__version__}, jax {jax.__version__}, {time.strftime('%Y-%m-%d')}, {loops}")
    for name, value in rows.items():
        print(f"{name:<45} {value if isinstance(value, str) else format(value, '.3g')}")


if __name__ == "__main__":
    main()
