"""Batched evaluation of many gain sets: ``vmap`` over the batch, chunks to bound memory,
and the batch split over every device when there are several: this process's, or every
process's in a multi-process job (:func:`dajax.core.jobs.spread`)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core._progress import Progress
from ..core._validate import check_number
from ..core.jobs import everywhere, is_lead, spread
from ..core.storage import fingerprint
from ..model.gains import Gains, check_gain_set, damping_fields
from ..model.scenario import Scenario
from ..model.system import DualArm, check_scheme
from .costs import CostWeights
from .objectives import Objective, objective

#: The default chunk: gain sets per device in one compiled call. 64 ran fastest on the 2-core
#: machine (benchmarks/jobs.py: 202 sets/s at 64 sets a device, 96-120 at 128 and more; the
#: 10^4-set sweep of tune/sweep_gains.py, 2 devices: 51-58 s in chunks of 64 or 128, 66 s in
#: chunks of 256).
CHUNK_PER_DEVICE = 64


class SweepResult(NamedTuple):
    """Per gain set: total ``cost`` (B,), ``terms`` (dict of (B,) arrays: the cost terms, or a
    custom cost's, with ``"divergence"``), ``diverged`` (B,) and ``diverged_step`` (B,).
    NumPy arrays."""

    cost: np.ndarray
    terms: dict
    diverged: np.ndarray
    diverged_step: np.ndarray


_RESULT_ARRAYS = ("cost", "diverged", "diverged_step")


class SweepCheckpoint(NamedTuple):
    """A sweep's first ``done`` results (a :class:`SweepResult` of that length) and the
    fingerprint of the sweep they belong to; pass it back to :func:`sweep` as ``resume`` to
    evaluate only the rest. ``save_checkpoint`` / ``load_checkpoint`` (:mod:`dajax.core.storage`)
    write and read it as ``.npz`` + JSON."""

    done: int
    result: SweepResult
    problem: str

    def to_arrays(self) -> tuple[dict, dict]:
        r = self.result
        arrays = {name: getattr(r, name) for name in _RESULT_ARRAYS}
        arrays.update({f"terms/{k}": v for k, v in r.terms.items()})
        return arrays, {"done": int(self.done), "terms": list(r.terms), "problem": self.problem}

    @classmethod
    def from_arrays(cls, arrays: dict, meta: dict) -> SweepCheckpoint:
        done = meta["done"]
        result = SweepResult(
            arrays["cost"],
            {k: arrays[f"terms/{k}"] for k in meta["terms"]},
            arrays["diverged"],
            arrays["diverged_step"],
        )
        lengths = {len(a) for a in (result.cost, result.diverged, result.diverged_step)}
        lengths |= {len(a) for a in result.terms.values()}
        if isinstance(done, bool) or not isinstance(done, int) or lengths != {done}:
            raise ValueError(f"done={done!r} does not match the stored lengths {sorted(lengths)}")
        return cls(done, result, str(meta["problem"]))


class BestCell(NamedTuple):
    """The lowest-cost cell of a grid of costs: ``index``, one int per axis, and ``edges``,
    the grid edges it lies on, e.g. ``("highest omega_f",)`` (an axis of one value has none).
    A best cell on an edge says that the optimum may lie beyond the grid."""

    index: tuple[int, ...]
    edges: tuple[str, ...]

    @property
    def note(self) -> str:
        """``""``, or a sentence saying which edges the best cell lies on."""
        if not self.edges:
            return ""
        return (
            f"the best cell lies on the grid's edge ({', '.join(self.edges)}): "
            "the optimum may lie beyond it; widen the grid there"
        )


def best_cell(cost, names, diverged=None) -> BestCell:
    """The :class:`BestCell` of ``cost`` (any shape, one name per axis in ``names``): the
    lowest finite cost among the cells that did not diverge (``diverged``, same shape), or
    among all finite ones if every cell diverged."""
    cost = np.asarray(cost, float)
    if len(names) != cost.ndim:
        raise ValueError(f"best_cell: {len(names)} axis names for a cost of shape {cost.shape}")
    finite = np.isfinite(cost)
    kept = finite if diverged is None else finite & ~np.asarray(diverged, bool)
    kept = kept if kept.any() else finite
    if not kept.any():
        raise ValueError("best_cell: no cell has a finite cost")
    index = tuple(
        int(i) for i in np.unravel_index(np.argmin(np.where(kept, cost, np.inf)), cost.shape)
    )
    edges = tuple(
        f"{'lowest' if i == 0 else 'highest'} {name}"
        for i, n, name in zip(index, cost.shape, names)
        if n > 1 and i in (0, n - 1)
    )
    return BestCell(index, edges)


def stack_gains(gain_sets) -> Gains:
    """Stack a sequence of :class:`Gains` into one batched Gains with leaves of shape (B, 3)."""
    gain_sets = list(gain_sets)
    if not gain_sets:
        raise ValueError("stack_gains needs at least one Gains, got an empty sequence")
    for i, g in enumerate(gain_sets):
        check_gain_set(g, f"stack_gains: item {i}")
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
    names = ("leader_omega", "leader_zeta", "follower_omega", "follower_zeta")
    axes = []
    for name, a in zip(names, (leader_omega, leader_zeta, follower_omega, follower_zeta)):
        if isinstance(a, bool) or np.asarray(a).dtype.kind not in "iuf":
            raise ValueError(f"{name} must be real numbers, got {a!r}")
        axes.append(np.atleast_1d(np.asarray(a, dtype=float)))
    for name, a in zip(names, axes):
        if a.ndim != 1 or a.size == 0:
            raise ValueError(f"{name} must be a non-empty 1-D range, got {a!r}")
        if not np.all(np.isfinite(a)) or not np.all(a > 0):
            raise ValueError(f"{name} must be finite and > 0, got {a!r}")
    grids = (g.ravel()[:, None] for g in np.meshgrid(*axes, indexing="ij"))
    fields = damping_fields(*grids, scheme=scheme, K_pp=K_pp)
    return Gains.batch(**fields), tuple(a.size for a in axes)


@jax.jit
def _evaluate_batch(objective: Objective, gains: Gains):
    return everywhere(jax.vmap(objective.evaluate)(spread(gains)))


def _check_batch(gains_batch: Gains) -> int:
    if not isinstance(gains_batch, Gains):
        raise ValueError(
            f"gains_batch must be a batched Gains (from damping_grid, stack_gains or "
            f"Gains.batch), got {type(gains_batch).__name__}"
        )
    # (Gains.batch first: its errors name the field that is wrong)
    Gains.batch(*(getattr(gains_batch, k) for k in ("K_pb", "K_db", "K_pf", "K_df")))
    return batch_size(gains_batch)


def sweep(
    system: DualArm,
    gains_batch: Gains,
    scenario: Scenario,
    scheme,
    *,
    weights: CostWeights | None = None,
    cost=None,
    model: DualArm | None = None,
    key: jax.Array | None = None,
    chunk_size: int | None = None,
    progress: bool = False,
    on_chunk=None,
    resume: SweepCheckpoint | None = None,
) -> SweepResult:
    """Evaluate every gain set of ``gains_batch`` (leaves (B, 3)) and return its costs.

    The cost of a set is that of :func:`~dajax.objective` with the same ``weights``, ``cost``
    (any ``cost(trajectory)``), ``model`` and noise ``key`` (one key: every set sees the same
    noise). The batch runs in chunks of ``chunk_size`` gain sets (default
    :data:`CHUNK_PER_DEVICE` per device; rounded up to a multiple of the device count), each
    one compiled call of a vmapped rollout; the last
    chunk is padded so that nothing recompiles. With several devices each chunk is
    split over all of them along the batch axis (:func:`~dajax.core.jobs.spread`). In a multi-process job
    (:func:`~dajax.start_job`) every process calls ``sweep`` with the same arguments; each
    chunk is then split over every device of the job, and every process gets the whole
    result (and the same checkpoints: let one process write them, e.g. where
    :func:`~dajax.is_lead`). The progress bar is process 0's. ``on_chunk(checkpoint)`` receives a
    :class:`SweepCheckpoint` after every chunk; passing one back as ``resume`` (with the same
    arguments) evaluates only the gain sets after it, and the result equals an uninterrupted
    sweep's. Bad arguments raise ``ValueError``.
    """
    n = _check_batch(gains_batch)
    chunk_size = CHUNK_PER_DEVICE * jax.device_count() if chunk_size is None else chunk_size
    chunk = min(check_number("chunk_size", chunk_size, low=1, strict=False, integer=True), n)
    problem = objective(system, scenario, scheme, weights=weights, cost=cost, model=model, key=key)
    chunk = -(-chunk // jax.device_count()) * jax.device_count()
    host = jax.tree.map(np.asarray, gains_batch)
    key = fingerprint(problem.fingerprint, host)
    results = []  # SweepResults, in order
    if resume is not None:
        if not isinstance(resume, SweepCheckpoint):
            raise ValueError(
                f"resume must be a SweepCheckpoint or None, got {type(resume).__name__}"
            )
        if resume.problem != key:
            raise ValueError(
                "resume: the checkpoint belongs to another sweep (system, scenario, model, "
                "weights, cost, gains or scheme differ)"
            )
        results.append(resume.result)
    done = 0 if resume is None else resume.done
    label = scheme if isinstance(scheme, str) else "custom law"
    with Progress(n, f"sweep {label}", enabled=progress and is_lead()) as bar:
        bar.update(done)
        for start in range(done, n, chunk):
            idx = np.minimum(np.arange(start, start + chunk), n - 1)  # pad with the last row
            part = jax.tree.map(lambda x: x[idx], host)
            out = jax.device_get(_evaluate_batch(problem, part))
            k = min(chunk, n - start)
            terms = {name: value[:k] for name, value in out.terms.items()}
            results.append(
                SweepResult(out.cost[:k], terms, out.diverged[:k], out.diverged_step[:k])
            )
            bar.update(k)
            if on_chunk is not None:
                on_chunk(SweepCheckpoint(start + k, _concatenate(results), key))
    return _concatenate(results)


def _concatenate(results) -> SweepResult:
    def cat(get):
        return np.concatenate([get(r) for r in results])

    return SweepResult(
        cost=cat(lambda r: r.cost),
        terms={name: cat(lambda r, name=name: r.terms[name]) for name in results[0].terms},
        diverged=cat(lambda r: r.diverged),
        diverged_step=cat(lambda r: r.diverged_step),
    )
