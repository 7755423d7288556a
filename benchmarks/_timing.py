"""Wall-clock timing shared by the benchmark scripts."""

import time

import jax
import numpy as np


def median_time(fn, repeats: int = 7) -> float:
    """Median wall time [s] of ``fn()`` over ``repeats`` calls, after one warm-up call."""
    jax.block_until_ready(fn())
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def first_call(fn) -> float:
    """Wall time [s] of one call of ``fn()``, compilation included when it is the first."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    return time.perf_counter() - t0


def interleaved_ratios(fns: dict, baseline: str, rounds: int = 15) -> dict:
    """Each ``fns[name]()`` against ``fns[baseline]()``, timed in turn: after one warm-up call
    of each, ``rounds`` rounds that call every function once, so that a change in the
    machine's speed during the run reaches every function of a round alike. Returns, per
    name, ``(median wall time [s], median over rounds of its time / the baseline's time in
    that round, the 25th and 75th percentiles of that ratio)``."""
    for fn in fns.values():
        jax.block_until_ready(fn())
    times = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            times[name].append(time.perf_counter() - t0)
    base = np.asarray(times[baseline])
    out = {}
    for name, ts in times.items():
        ratio = np.asarray(ts) / base
        out[name] = (float(np.median(ts)), *map(float, np.percentile(ratio, [50, 25, 75])))
    return out
