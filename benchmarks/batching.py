"""Where a batched rollout's time goes: why a vmap of 12 costs about 8 forwards (issue 16).

Measures, in one run, float64, on the paper's force_position field:

* the cost of one elementwise XLA operation per element at batch sizes 1, 12, 96 and 1024
  (XLA's cosine, dajax's ``sincos`` polynomial, multiply-add, divide), each in a loop of its
  own;
* what one evaluation of the closed-loop vector field is made of, from its compiled program:
  FLOPs (XLA's cost analysis), elements of XLA's own sine and cosine (scalar library calls;
  none since dajax.core._trig), kernels (fusions and other top-level instructions of the loop
  body);
* the tuner's objective (a 1 s move) unbatched and ``jax.vmap``-ed over 12, 64 and 256 gain
  sets: time per gain set and field evaluation (four per RK4 step);
* the same objective at the small batches a tuner uses, 1 to 12 (a forward-mode Jacobian over
  the 12 log-gains is one such batch), with the size of the batched state: the cost per set
  jumps where the state passes 512 bytes (XLA's CPU runtime runs a loop body's kernels one
  after another only while every buffer they touch is at most that size, its
  ``execute_sequential_buffer_threshold``; past it, on a thread pool);
* an estimate of the batched cost from its arithmetic alone: the field's trigonometric
  elements and FLOPs priced at the per-element rates of the first part at the batch's size
  (an estimate, not a bound: fused operations can run faster than one op alone), and the
  vmap-12 / single ratio it implies.

Usage: ``python benchmarks/batching.py [--json FILE]``. Medians of 5 after warm-up.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

jax.config.update("jax_enable_x64", True)

import dajax  # noqa: E402
from dajax.core._trig import sincos  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _flops import compiled_flops  # noqa: E402
from _timing import median_time  # noqa: E402

LOOP = 20_000  # iterations of the elementwise loops
#: Batches around the 512-byte state of 5.3 gain sets (float64)
SMALL_BATCHES = (1, 2, 4, 5, 6, 8, 12)


def elementwise_rates(sizes=(1, 12, 96, 1024)) -> dict:
    """ns per element of one op inside a loop, by op and size."""
    ops = {
        "cos": lambda y: jnp.cos(y) * 0.5 + 0.5,
        "sincos": lambda y: sincos(y)[1] * 0.5 + 0.5,
        "mul_add": lambda y: y * 0.999999 + 1e-9,
        "divide": lambda y: 1.0 / (y + 1.0) + 0.5,
    }
    rates = {}
    for name, op in ops.items():
        rates[name] = {}
        for n in sizes:
            x = jnp.linspace(0.1, 1.0, n)
            loop = jax.jit(lambda x, op=op: jax.lax.fori_loop(0, LOOP, lambda i, y: op(y), x))
            rates[name][n] = median_time(lambda: loop(x), repeats=5) / LOOP / n * 1e9
    return rates


def _problem():
    scheme = "force_position"
    system, scenario = dajax.paper_system(scheme), dajax.paper_scenario()
    gains = dajax.paper_gains("critical", scheme)
    x0 = dajax.initial_state(system, scenario).x
    return system, scenario, gains, scheme, x0


def field_anatomy() -> dict:
    """FLOPs, elements of XLA's sine and cosine, and kernels of one field evaluation."""
    system, scenario, gains, scheme, x0 = _problem()
    field = dajax.closed_loop_field(system, gains, scenario, scheme)
    text = jax.jit(field).lower(0.1, x0).compile().as_text()
    trig = 0
    for m in re.finditer(r"= f64\[([\d,]*)\][^ ]* (?:sine|cosine)\(", text):
        size = 1
        for d in filter(None, m.group(1).split(",")):
            size *= int(d)
        trig += size
    entry = text[text.index("ENTRY") :]
    kernels = sum(
        1
        for line in entry.splitlines()[1:]
        if "=" in line and not re.search(r" (parameter|constant|tuple|get-tuple-element)\(", line)
    )
    return {"flops": compiled_flops(field, 0.1, x0), "trig_elements": trig, "kernels": kernels}


def rollout_times(batches=(1, 12, 64, 256), horizon: float = 1.0) -> dict:
    """ns per gain set per field evaluation (four per RK4 step) of the tuner's objective on a
    ``horizon`` s move: one set unbatched (key 1), and ``jax.vmap`` over ``batch`` sets."""
    system, _, gains, scheme, _ = _problem()
    scenario = dajax.paper_scenario(horizon=horizon, motion_time=horizon)
    objective = dajax.objective(system, scenario, scheme)
    evaluations = 4 * scenario.n_steps
    single = jax.jit(lambda g: objective(g)[0])
    out = {1: median_time(lambda: single(gains), repeats=5) / evaluations * 1e9}
    for batch in batches[1:]:
        scale = 1.0 + 0.01 * jnp.arange(batch, dtype=float)
        batch_gains = jax.tree.map(lambda a: scale.reshape(-1, *[1] * jnp.ndim(a)) * a, gains)
        batched = jax.jit(jax.vmap(lambda g: objective(g)[0]))
        out[batch] = (
            median_time(lambda: batched(batch_gains), repeats=5) / evaluations / batch * 1e9
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="also write the numbers to this file")
    args = parser.parse_args()
    rates = elementwise_rates()
    anatomy = field_anatomy()
    loops = rollout_times()
    small = rollout_times(batches=SMALL_BATCHES)
    print("elementwise op inside a loop, ns per element (float64):")
    for name, by_size in rates.items():
        print(f"  {name:<8}" + "".join(f"  n={n}: {v:6.2f}" for n, v in by_size.items()))
    print(
        f"one field evaluation: {anatomy['flops']:.0f} FLOPs (XLA), "
        f"{anatomy['trig_elements']} elements of XLA's sine/cosine, {anatomy['kernels']} kernels"
    )
    print("objective rollouts (1 s move), ns per gain set per field evaluation:")
    print("  " + "  ".join(f"batch {b}: {v:7.0f}" for b, v in loops.items()))
    print(
        "small batches (1 s move): batch, state bytes (batch x 12 float64), ms per call, / one set"
    )
    for batch, ns in small.items():
        ms = ns * batch * 4 * 1000 * 1e-6  # (ns per set and evaluation, 4000 evaluations)
        print(f"  {batch:>3} {batch * 12 * 8:>6} B {ms:8.1f} ms {batch * ns / small[1]:6.2f}")
    estimates = {}
    for batch, size in ((12, 12), (256, 1024)):
        estimates[batch] = (
            anatomy["trig_elements"] * rates["cos"][size]
            + anatomy["flops"] * rates["mul_add"][size]
        )
    ratio = 12 * loops[12] / loops[1]
    arithmetic_ratio = 12 * estimates[12] / loops[1]
    print(
        f"arithmetic estimate per set and evaluation (trig at the cos rate, FLOPs at the "
        f"multiply-add rate): batch 12 {estimates[12]:.0f} ns, large batches {estimates[256]:.0f} ns"
    )
    print(
        f"vmap of 12 / one rollout: {ratio:.1f} measured; {arithmetic_ratio:.1f} from the arithmetic "
        f"estimate alone"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {
                    "elementwise_ns": rates,
                    "field": anatomy,
                    "rollout_ns_per_evaluation": loops,
                    "small_batch_ns_per_evaluation": small,
                    "arithmetic_estimate_ns": estimates,
                    "vmap12_ratio": ratio,
                    "vmap12_arithmetic_ratio": arithmetic_ratio,
                },
                f,
                indent=1,
            )


if __name__ == "__main__":
    main()
