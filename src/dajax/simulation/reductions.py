"""What a rollout keeps: a reduction folded over its rows inside the scan, instead of the
stacked trajectory (compare diffrax's ``SaveAt``).

A *reduction* is any object (best a pytree: its arrays are then traced, not baked in) with

- ``init(template, n_rows) -> acc``: the empty accumulator; ``template`` is a
  [`Sample`][dajax.Sample] of zeros with a row's shapes and dtypes, ``n_rows = N + 1`` the
  number of rows;
- ``update(acc, row) -> acc``: fold in one [`Sample`][dajax.Sample], called for rows
  k = 0 .. N in order;
- ``finish(acc, n_rows) -> result``: what [`reduce_rollout`][dajax.reduce_rollout] returns as
  ``value``.

Only the accumulator lives in the scan's carry, so forward memory does not grow with the
horizon. Built in: [`RunningCost`][dajax.RunningCost] (the cost's terms as running sums, what
[`objective`][dajax.objective] and [`sweep`][dajax.sweep] use by default) and [`Every`][dajax.Every]
(every k-th row).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core._pytree import bind_static, combine, partition, pytree_dataclass
from ..model.dynamics import object_pose
from ..model.gains import Gains
from ..model.scenario import Scenario
from ..model.system import DualArm
from .rollouts import Trajectory, _loop, check_rollout_inputs
from .stepping import _scan_steps

#: A Sample's fields: a Trajectory's per-row ones between the row index and the lost flag.
_SAMPLE_FIELDS = (
    "k",
    *(f for f in Trajectory._fields if f not in ("diverged", "diverged_step")),
    "lost",
)


class Sample(NamedTuple("_Sample", [(name, jax.Array) for name in _SAMPLE_FIELDS])):
    """Row ``k`` of a rollout, without a batch axis: the fields of a ``Trajectory`` row.

    Attributes:
        k: the row index, int scalar.
        t: the sample time ``k dt``, scalar, s.
        q_a: the follower's joint angles, shape (3,), rad.
        qd_a: the follower's joint rates, shape (3,), rad/s.
        q_b: the leader's joint angles, shape (3,), rad.
        qd_b: the leader's joint rates, shape (3,), rad/s.
        q_ref: the leader's joint reference, shape (3,), rad.
        wrench: the wrench the follower applies to the payload, shape (3,), (N, N, N m).
        tau_a: the follower's applied torques, shape (3,), N m.
        tau_b: the leader's applied torques, shape (3,), N m.
        tau_fb_a: the feedback part of the follower's commanded torques, shape (3,), N m.
        tau_fb_b: the feedback part of the leader's commanded torques, shape (3,), N m.
        x_obj: the payload centre's pose (px, py, phi), shape (3,), (m, m, rad).
        x_obj_ref: its reference, shape (3,), (m, m, rad).
        lost: True from the first rejected sample on, when the state and its outputs are
            frozen at the last accepted row, bool scalar.
    """

    __slots__ = ()


class Reduced(NamedTuple):
    """The result of [`reduce_rollout`][dajax.reduce_rollout].

    Attributes:
        value: what the reduction's ``finish`` returned.
        x_final: the final state ``(q_a, qd_a, q_b, qd_b)``, shape (12,), (rad, rad/s).
        diverged: whether the rollout diverged, bool scalar.
        diverged_step: the first rejected sample, or -1, int scalar.
    """

    value: object
    x_final: jax.Array
    diverged: jax.Array
    diverged_step: jax.Array


@pytree_dataclass(static=("stride",))
class Every:
    """A reduction that keeps every ``stride``-th row of a rollout: rows 0, k, 2k, ...

    Its result is a [`Sample`][dajax.Sample] of stacked rows, equal to ``trajectory[::k]`` field by
    field.

    Attributes:
        stride: the ``k`` (static int >= 1).

    Raises:
        ValueError: if ``stride`` is not a positive int.
    """

    stride: int

    def __post_init__(self):
        if isinstance(self.stride, bool) or not isinstance(self.stride, int) or self.stride < 1:
            raise ValueError(f"Every.stride must be a positive int, got {self.stride!r}")

    def _kept(self, n_rows: int) -> int:
        return (n_rows - 1) // self.stride + 1

    def init(self, template: Sample, n_rows: int) -> Sample:
        """The empty accumulator.

        Args:
            template: a row of zeros, with a row's shapes and dtypes.
            n_rows: the rollout's number of rows.

        Returns:
            The rows kept so far (zeros), and one spare row.
        """
        # (one spare row at the end takes the writes of the rows not kept)
        return jax.tree.map(
            lambda a: jnp.zeros((self._kept(n_rows) + 1, *a.shape), a.dtype), template
        )

    def update(self, acc: Sample, row: Sample) -> Sample:
        """Fold in one row: kept when its ``k`` is a multiple of ``stride``.

        Args:
            acc: the accumulator.
            row: the row.

        Returns:
            The accumulator.
        """
        spare = acc.k.shape[0] - 1
        slot = jnp.where(row.k % self.stride == 0, row.k // self.stride, spare)
        return jax.tree.map(
            lambda b, a: jax.lax.dynamic_update_index_in_dim(b, a, slot, 0), acc, row
        )

    def finish(self, acc: Sample, n_rows: int) -> Sample:
        """The rows kept.

        Args:
            acc: the accumulator.
            n_rows: the rollout's number of rows.

        Returns:
            A [`Sample`][dajax.Sample] of stacked rows, ``n_rows // stride`` or one more.
        """
        return jax.tree.map(lambda b: b[:-1], acc)


def _sample(system, scenario, k, x, outputs, lost) -> Sample:
    w, tau_a, tau_b, fb_a, fb_b, q_ref = outputs
    t = k.astype(x.dtype) * scenario.dt
    return Sample(
        k, t, x[0:3], x[3:6], x[6:9], x[9:12], q_ref, w, tau_a, tau_b, fb_a, fb_b,
        object_pose(system, x[6:9]), object_pose(system, q_ref), lost,
    )  # fmt: skip


@partial(jax.jit, static_argnames=("scheme", "grad_checkpoint", "static"))
def _reduce(system, gains, scenario, model, scheme, grad_checkpoint, key, arrays, *, static):
    reduction = combine(arrays, static)
    loop = _loop(system, gains, scenario, model, scheme, key)
    n_rows = loop.n + 1
    x0 = loop.init[0]
    zeros = jnp.zeros_like(x0[:3])
    template = _sample(system, scenario, jnp.asarray(0), x0, (zeros,) * 6, jnp.asarray(False))
    template = jax.tree.map(jnp.zeros_like, template)

    def step(carry, k):
        state, acc = carry
        state, (x, outputs, lost) = loop.step(state, k)
        return (state, reduction.update(acc, _sample(system, scenario, k, x, outputs, lost))), None

    init = (loop.init, reduction.init(template, n_rows))
    (state, acc), _ = _scan_steps(step, init, loop.n, grad_checkpoint)
    x, diverged, diverged_step, *_ = state
    last = _sample(system, scenario, jnp.asarray(loop.n), x, loop.last(state), diverged)
    value = reduction.finish(reduction.update(acc, last), n_rows)
    return Reduced(value, x, diverged, diverged_step)


def reduce_rollout(
    system: DualArm,
    gains: Gains,
    scenario: Scenario,
    scheme,
    reduction,
    *,
    model: DualArm | None = None,
    grad_checkpoint: int | None = None,
    key: jax.Array | None = None,
) -> Reduced:
    """A rollout that keeps only what ``reduction`` folds from its rows, and the final state.

    The same simulation as ``dajax.rollout``, row for row: every [`Sample`][dajax.Sample] equals the
    trajectory's row (to rounding in ``x_obj``, ``x_obj_ref``). Pure, jitted and
    differentiable. ``reduce_rollout(..., dajax.RunningCost(weights, scenario.w_d,
    scenario.dt))`` gives the cost's terms without storing the trajectory.

    Args:
        system: the plant.
        gains: one gain set.
        scenario: the move and the simulation settings.
        scheme: a name of ``dajax.SCHEMES`` or a follower law, as for ``dajax.rollout``.
        reduction: an object with ``init``, ``update`` and ``finish`` (see the module
            docstring), best a pytree, e.g. [`Every`][dajax.Every] or ``dajax.RunningCost``.
        model: the system the controllers believe in (default: the plant).
        grad_checkpoint: as for ``dajax.rollout``.
        key: as for ``dajax.rollout``.

    Returns:
        The [`Reduced`][dajax.Reduced].

    Raises:
        ValueError: if ``reduction`` lacks ``init``, ``update`` or ``finish``, and as
            ``dajax.rollout`` for the other arguments.
    """
    for name in ("init", "update", "finish"):
        if not callable(getattr(reduction, name, None)):
            raise ValueError(
                f"reduction must have init, update and finish methods, got {type(reduction).__name__} "
                f"without a callable {name}"
            )
    grad_checkpoint, key = check_rollout_inputs(
        system, gains, scenario, scheme, model, grad_checkpoint, key
    )
    arrays, static = partition(reduction)
    fold = bind_static(_reduce, static, scheme=scheme, grad_checkpoint=grad_checkpoint)
    return fold(system, gains, scenario, model, key=key, arrays=arrays)
