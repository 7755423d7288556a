"""Batched evaluation of many gain sets: ``vmap`` over the batch, chunks to bound memory,
and the batch split over every device when there are several: this process's, or every
process's in a multi-process job (``dajax.core.jobs.spread``)."""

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

#: The default chunk: gain sets per device in one compiled call (benchmarks/jobs.py measures
#: the throughput of other chunk sizes).
CHUNK_PER_DEVICE = 64


class SweepResult(NamedTuple):
    """The result of each gain set of a sweep (from [`sweep`][dajax.sweep]), as NumPy arrays.

    Attributes:
        cost: the objective's value of each gain set, shape (B,) [-].
        terms: a dict of arrays of shape (B,): the cost's terms, or a custom cost's, always
            with ``"divergence"``, the fraction of the horizon lost to divergence [-].
        diverged: whether each gain set's rollout diverged, shape (B,) bool.
        diverged_step: the first rejected step of each, shape (B,) int, -1 if none.
    """

    cost: np.ndarray
    terms: dict
    diverged: np.ndarray
    diverged_step: np.ndarray


_RESULT_ARRAYS = ("cost", "diverged", "diverged_step")


class SweepCheckpoint(NamedTuple):
    """A sweep's first results, to resume it from: pass it to [`sweep`][dajax.sweep] as ``resume``.

    [`save_checkpoint`][dajax.save_checkpoint] and [`load_checkpoint`][dajax.load_checkpoint] write
    and read it as ``.npz`` + JSON.

    Attributes:
        done: the number of gain sets evaluated.
        result: their [`SweepResult`][dajax.SweepResult], of length ``done``.
        problem: the fingerprint of the sweep they belong to.
    """

    done: int
    result: SweepResult
    problem: str

    def to_arrays(self) -> tuple[dict, dict]:
        """The checkpoint as arrays and metadata, for [`save_checkpoint`][dajax.save_checkpoint].

        Returns:
            ``(arrays, meta)``: a dict of NumPy arrays and a dict that JSON can hold.
        """
        r = self.result
        arrays = {name: getattr(r, name) for name in _RESULT_ARRAYS}
        arrays.update({f"terms/{k}": v for k, v in r.terms.items()})
        return arrays, {"done": int(self.done), "terms": list(r.terms), "problem": self.problem}

    @classmethod
    def from_arrays(cls, arrays: dict, meta: dict) -> SweepCheckpoint:
        """The checkpoint that ``to_arrays`` gave ``(arrays, meta)`` for.

        Args:
            arrays: the arrays, by name.
            meta: the metadata.

        Returns:
            The [`SweepCheckpoint`][dajax.SweepCheckpoint].

        Raises:
            ValueError: if ``meta["done"]`` does not match the stored arrays' lengths.
        """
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
    """The lowest-cost cell of a grid of costs (from [`best_cell`][dajax.best_cell]).

    A best cell on an edge says that the optimum may lie beyond the grid.

    Attributes:
        index: the cell's index, one int per axis.
        edges: the grid edges it lies on, e.g. ``("highest omega_f",)`` (an axis of one value
            has none).
    """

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
    """The lowest finite cost of a grid among the cells that did not diverge.

    If every cell diverged, the lowest finite cost of all.

    Args:
        cost: the grid of costs, of any shape.
        names: one name per axis of ``cost``, for ``BestCell.edges``.
        diverged: None, or whether each cell diverged, of ``cost``'s shape (bool).

    Returns:
        The [`BestCell`][dajax.BestCell].

    Raises:
        ValueError: if ``names`` does not name every axis, or no cell has a finite cost.
    """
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
    """Stack gain sets into one batch.

    Args:
        gain_sets: a non-empty sequence of B [`Gains`][dajax.Gains], each one gain set.

    Returns:
        The batched [`Gains`][dajax.Gains], with leaves of shape (B, 3).

    Raises:
        ValueError: if ``gain_sets`` is empty or an item is not one gain set.
    """
    gain_sets = list(gain_sets)
    if not gain_sets:
        raise ValueError("stack_gains needs at least one Gains, got an empty sequence")
    for i, g in enumerate(gain_sets):
        check_gain_set(g, f"stack_gains: item {i}")
    return jax.tree.map(lambda *xs: jnp.stack(xs), *gain_sets)


def batch_size(gains_batch: Gains) -> int:
    """The number of gain sets in a batch.

    Args:
        gains_batch: batched [`Gains`][dajax.Gains], with leaves of shape (B, 3).

    Returns:
        B.

    Raises:
        ValueError: if the leaves are not all of one shape (B, 3).
    """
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
    """Isotropic gains on the product grid of natural frequencies and damping ratios.

    A follower gain in a position scheme is divided by ``K_pp`` as in
    ``Gains.from_damping``.

    Args:
        leader_omega: the leader's natural frequencies, a 1-D range (or a number) [rad/s].
        leader_zeta: the leader's damping ratios, a 1-D range (or a number) [-].
        follower_omega: the follower's natural frequencies, a 1-D range (or a number) [rad/s].
        follower_zeta: the follower's damping ratios, a 1-D range (or a number) [-].
        scheme: a name of [`SCHEMES`][dajax.SCHEMES].
        K_pp: the contact stiffness of the position schemes, shape (3,) [N/m, N/m, N m/rad];
            default that of ``paper_system(scheme)``.

    Returns:
        ``(gains, shape)``: the batched [`Gains`][dajax.Gains], with leaves of shape (B, 3), B
        the product of the lengths, in C order over ``(leader_omega, leader_zeta,
        follower_omega, follower_zeta)``; and the grid's shape, one length per range.

    Raises:
        ValueError: for an unknown scheme, or a range that is empty, not 1-D, not real, not
            finite or not > 0.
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


def _checked_resume(resume, key: str) -> SweepCheckpoint:
    """``resume``, checked to be a ``SweepCheckpoint`` of the sweep whose fingerprint is
    ``key``; else a ValueError."""
    if not isinstance(resume, SweepCheckpoint):
        raise ValueError(f"resume must be a SweepCheckpoint or None, got {type(resume).__name__}")
    if resume.problem != key:
        raise ValueError(
            "resume: the checkpoint belongs to another sweep (system, scenario, model, "
            "weights, cost, gains or scheme differ)"
        )
    return resume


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
    """Evaluate every gain set of a batch, in chunks of one compiled, vmapped rollout each.

    The cost of a set is that of [`objective`][dajax.objective] with the same arguments. The last
    chunk is padded so that nothing recompiles. With several devices each chunk is split over
    all of them along the batch axis. In a multi-process job ([`start_job`][dajax.start_job]) every
    process calls ``sweep`` with the same arguments; each chunk is then split over every
    device of the job, and every process gets the whole result and the same checkpoints (let
    one process write them, e.g. where [`is_lead`][dajax.is_lead]).

    Args:
        system: the plant (a [`DualArm`][dajax.DualArm]).
        gains_batch: batched [`Gains`][dajax.Gains], with leaves of shape (B, 3) (e.g. from
            [`damping_grid`][dajax.damping_grid] or [`stack_gains`][dajax.stack_gains]).
        scenario: the move and the simulation settings (a [`Scenario`][dajax.Scenario]).
        scheme: a name of [`SCHEMES`][dajax.SCHEMES], or a follower law.
        weights: as in [`objective`][dajax.objective].
        cost: as in [`objective`][dajax.objective].
        model: the system the controllers believe in; default the plant.
        key: a JAX PRNG key for the measurement noise: every gain set sees the same noise.
        chunk_size: the gain sets in one compiled call, >= 1, rounded up to a multiple of the
            device count; default ``CHUNK_PER_DEVICE`` per device.
        progress: whether to show a progress bar (process 0's, in a job).
        on_chunk: a function that receives a [`SweepCheckpoint`][dajax.SweepCheckpoint] after every
            chunk.
        resume: a [`SweepCheckpoint`][dajax.SweepCheckpoint] of this sweep (same arguments): only
            the gain sets after it are evaluated, and the result equals an uninterrupted sweep's.

    Returns:
        The [`SweepResult`][dajax.SweepResult], in the batch's order.

    Raises:
        ValueError: for a ``gains_batch`` that is not a batch, a bad ``chunk_size``, a
            ``resume`` that is not a checkpoint of this sweep, and the arguments
            [`objective`][dajax.objective] refuses.
    """
    n = _check_batch(gains_batch)
    chunk_size = CHUNK_PER_DEVICE * jax.device_count() if chunk_size is None else chunk_size
    chunk = min(check_number("chunk_size", chunk_size, low=1, strict=False, integer=True), n)
    problem = objective(system, scenario, scheme, weights=weights, cost=cost, model=model, key=key)
    chunk = -(-chunk // jax.device_count()) * jax.device_count()
    host = jax.tree.map(np.asarray, gains_batch)
    key = fingerprint(problem.fingerprint, host)
    results = [] if resume is None else [_checked_resume(resume, key).result]  # in order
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
