"""Batched evaluation of many gain sets: ``vmap`` over the batch, chunks to bound memory,
and the batch sharded over all local devices when there are several."""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._progress import Progress
from .cost import TERMS, CostWeights, cost_terms
from .gains import Gains, damping_fields
from .scenario import Scenario
from .simulation import _rollout, check_start
from .system import DualArm, check_scheme


class SweepResult(NamedTuple):
    """Per gain set: total ``cost`` (B,), ``terms`` (dict of (B,) arrays), ``diverged`` (B,)
    and ``diverged_step`` (B,). NumPy arrays."""

    cost: np.ndarray
    terms: dict
    diverged: np.ndarray
    diverged_step: np.ndarray


def stack_gains(gain_sets) -> Gains:
    """Stack a sequence of :class:`Gains` into one batched Gains with leaves of shape (B, 3)."""
    gain_sets = list(gain_sets)
    if not gain_sets:
        raise ValueError("stack_gains needs at least one Gains, got an empty sequence")
    return jax.tree.map(lambda *xs: jnp.stack(xs), *gain_sets)


def batch_size(gains_batch: Gains) -> int:
    """B for batched gains (leaves (B, 3)); raises ``ValueError`` if the leaves disagree."""
    shapes = {tuple(np.shape(x)) for x in jax.tree_util.tree_leaves(gains_batch)}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2 or next(iter(shapes))[1] != 3:
        raise ValueError(
            f"batched gains need leaves of one shape (B, 3), got shapes {sorted(shapes)}"
        )
    return next(iter(shapes))[0]


def damping_grid(
    leader_omega,
    leader_zeta,
    follower_omega,
    follower_zeta,
    *,
    scheme: str = "force_position",
    K_pp=None,
) -> tuple[Gains, tuple[int, ...]]:
    """Isotropic gains on the product grid of 1-D ranges of (omega [rad/s], zeta) for each loop.

    Returns the batched Gains (B = product of the lengths, C order over
    ``(leader_omega, leader_zeta, follower_omega, follower_zeta)``) and the grid's shape.
    A follower gain in a position scheme is divided by ``K_pp`` as in :meth:`Gains.from_damping`.
    """
    check_scheme(scheme)
    axes = [
        np.atleast_1d(np.asarray(a, dtype=float))
        for a in (leader_omega, leader_zeta, follower_omega, follower_zeta)
    ]
    for name, a in zip(("leader_omega", "leader_zeta", "follower_omega", "follower_zeta"), axes):
        if a.ndim != 1 or a.size == 0:
            raise ValueError(f"{name} must be a non-empty 1-D range, got {a!r}")
        if not np.all(np.isfinite(a)) or not np.all(a > 0):
            raise ValueError(f"{name} must be finite and > 0, got {a!r}")
    grids = (g.ravel()[:, None] for g in np.meshgrid(*axes, indexing="ij"))
    fields = damping_fields(*grids, scheme=scheme, K_pp=K_pp)
    return Gains.batch(**fields), tuple(a.size for a in axes)


def _evaluate(system, gains, scenario, model, weights, scheme):
    tr = _rollout(system, gains, scenario, model, scheme)
    terms = cost_terms(tr, weights, scenario.w_d)
    total = sum(getattr(weights, name) * terms[name] for name in TERMS)
    return total, terms, tr.diverged, tr.diverged_step


@partial(jax.jit, static_argnames=("scheme",))
def _evaluate_batch(system, gains, scenario, model, weights, scheme):
    return jax.vmap(_evaluate, in_axes=(None, 0, None, None, None, None))(
        system, gains, scenario, model, weights, scheme
    )


def _check_batch(gains_batch: Gains) -> int:
    n = batch_size(gains_batch)
    Gains.batch(*(getattr(gains_batch, k) for k in ("K_pb", "K_db", "K_pf", "K_df")))
    return n


def sweep(
    system: DualArm,
    scenario: Scenario,
    gains_batch: Gains,
    scheme: str,
    *,
    weights: CostWeights | None = None,
    chunk_size: int | None = None,
    model: DualArm | None = None,
    progress: bool = False,
) -> SweepResult:
    """Evaluate every gain set of ``gains_batch`` (leaves (B, 3)) and return its cost terms.

    The batch runs in chunks of ``chunk_size`` gain sets (default 256, rounded up to a
    multiple of the device count), each one compiled call of a vmapped rollout; the last
    chunk is padded so that nothing recompiles. With several local devices each chunk is
    sharded over all of them along the batch axis.
    """
    check_scheme(scheme)
    n = _check_batch(gains_batch)
    weights = CostWeights() if weights is None else weights
    check_start(system, scenario, model)
    devices = jax.local_devices()
    chunk = min(int(chunk_size or 256), n)
    if chunk < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    chunk = -(-chunk // len(devices)) * len(devices)
    sharding = None
    if len(devices) > 1:
        mesh = jax.sharding.Mesh(np.array(devices), ("batch",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
    host = jax.tree.map(np.asarray, gains_batch)
    results = []
    with Progress(n, f"sweep {scheme}", enabled=progress) as bar:
        for start in range(0, n, chunk):
            idx = np.minimum(np.arange(start, start + chunk), n - 1)  # pad with the last row
            part = jax.tree.map(lambda x: x[idx], host)
            if sharding is not None:
                part = jax.device_put(part, sharding)
            out = jax.device_get(_evaluate_batch(system, part, scenario, model, weights, scheme))
            results.append((out, min(chunk, n - start)))
            bar.update(min(chunk, n - start))
    take = lambda get: np.concatenate([get(o)[:k] for o, k in results])  # noqa: E731
    return SweepResult(
        cost=take(lambda o: o[0]),
        terms={name: take(lambda o, name=name: o[1][name]) for name in TERMS},
        diverged=take(lambda o: o[2]),
        diverged_step=take(lambda o: o[3]),
    )
