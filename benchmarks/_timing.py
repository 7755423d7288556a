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
