"""FLOP counts and a machine's float64 FLOP rate, shared by the benchmark scripts."""

import jax
import jax.numpy as jnp
from _timing import median_time


def compiled_flops(fn, *args) -> float:
    """XLA's FLOP count of ``jax.jit(fn)(*args)`` (its cost analysis of the optimised
    program; a loop's body is counted once, whatever its trip count)."""
    analysis = jax.jit(fn).lower(*args).compile().cost_analysis()
    analysis = analysis[0] if isinstance(analysis, list) else analysis
    return float(analysis.get("flops", 0.0))


def matmul_gflops(n: int, repeats: int) -> float:
    """Measured float64 GFLOP/s of an n x n matmul on the default device."""
    a = jax.random.normal(jax.random.key(0), (n, n), jnp.float64)
    mm = jax.jit(lambda a: a @ a)
    return 2 * n**3 / median_time(lambda: mm(a), repeats) / 1e9
