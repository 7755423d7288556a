"""Objectives: functions of the gains that :func:`~dajax.tune` minimises and
:func:`~dajax.sweep` evaluates.

:func:`objective` builds the standard one, the cost of one rollout: the weighted
:func:`~dajax.cost` by default, or any ``cost(trajectory)`` of the user's. It is a pytree
(its arrays are leaves, the scheme and the cost function static), so a tuner compiled for
one objective is reused for another that differs only in values. The standard cost is
accumulated inside the rollout's scan (:class:`~dajax.RunningCost`): no trajectory is
stored; a custom ``cost(trajectory)`` gets the stacked trajectory.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core._pytree import partition, pytree_dataclass
from ..core._validate import check_type
from ..core.storage import fingerprint
from ..model.controllers import check_law
from ..model.gains import Gains
from ..model.scenario import Scenario
from ..model.system import DualArm
from ..simulation.reductions import _reduce
from ..simulation.rollouts import _rollout, check_grad_checkpoint, check_key, noise_key
from ..simulation.start_state import check_start
from .certificates import Certificate, certify
from .costs import (
    CostWeights,
    RunningCost,
    check_weights,
    cost_residuals,
    cost_terms,
    lost_fraction,
    weighted_sum,
)


class Evaluation(NamedTuple):
    """One gain set's result: ``cost`` (scalar), ``terms`` (dict of scalars: the cost's terms,
    or a custom cost's own, always with ``"divergence"``, the fraction of the horizon lost),
    ``diverged`` (bool) and ``diverged_step`` (int, -1 if not)."""

    cost: jax.Array
    terms: dict
    diverged: jax.Array
    diverged_step: jax.Array


def _custom_cost(cost: Callable, trajectory) -> tuple[jax.Array, dict]:
    """``cost(trajectory)`` as ``(value, terms)``: a scalar, or a ``(scalar, dict)`` pair."""
    out = cost(trajectory)
    value, terms = out if isinstance(out, tuple) else (out, {})
    if not isinstance(terms, dict):
        raise ValueError(
            f"a custom cost must return a scalar or (scalar, dict), got a {type(terms).__name__} "
            "as the second item"
        )
    value = jnp.asarray(value)
    if value.shape != ():
        raise ValueError(f"a custom cost must return a scalar, got shape {value.shape}")
    return value, {**terms, "divergence": terms.get("divergence", lost_fraction(trajectory))}


def _scheme_name(scheme) -> str:
    """A scheme's (or a custom cost's) name for a fingerprint, the same in every process:
    the name itself; a function's module and qualified name; a ``functools.partial``'s
    function, arguments and keywords; a dataclass instance's class and fields (its
    ``repr``); any other callable instance's class alone (its state is not named)."""
    if isinstance(scheme, str):
        return scheme
    if isinstance(scheme, functools.partial):
        return f"partial({_scheme_name(scheme.func)}, {scheme.args!r}, {scheme.keywords!r})"
    if hasattr(scheme, "__qualname__"):
        return f"{scheme.__module__}.{scheme.__qualname__}"
    kind = type(scheme)
    name = f"{kind.__module__}.{kind.__qualname__}"
    return f"{name}:{scheme!r}" if dataclasses.is_dataclass(scheme) else name


@pytree_dataclass(static=("scheme", "grad_checkpoint", "cost", "residuals_fn"))
class Objective:
    """``objective(gains) -> (cost, terms)``: the cost of one rollout of ``scheme`` on
    ``system`` over ``scenario``, the controllers believing ``model``, with noise ``key``.
    Build it with :func:`objective`. ``evaluate(gains)`` returns the :class:`Evaluation`;
    ``residuals(gains)`` the vector whose sum of squares is the cost (for a least-squares
    tuner). ``fingerprint``: a hash of everything it depends on (for checkpoints)."""

    system: DualArm
    scenario: Scenario
    model: DualArm | None
    weights: CostWeights
    key: jax.Array | None
    scheme: object
    grad_checkpoint: int | None = None
    cost: Callable | None = None
    residuals_fn: Callable | None = None

    def evaluate(self, gains: Gains) -> Evaluation:
        problem = (self.system, gains, self.scenario, self.model, self.scheme)
        if self.cost is None:
            # (the terms as running sums in the scan: no trajectory is stored)
            running = RunningCost(self.weights, self.scenario.w_d, self.scenario.dt)
            arrays, static = partition(running)
            out = _reduce(*problem, self.grad_checkpoint, self.key, arrays, static=static)
            value = weighted_sum(out.value, self.weights)
            return Evaluation(value, out.value, out.diverged, out.diverged_step)
        tr = _rollout(*problem, self.grad_checkpoint, self.key)
        value, terms = _custom_cost(self.cost, tr)
        return Evaluation(value, terms, tr.diverged, tr.diverged_step)

    def __call__(self, gains: Gains):
        e = self.evaluate(gains)
        return e.cost, e.terms

    def certify(self, gains: Gains) -> Certificate:
        """The stability :class:`~dajax.Certificate` of ``gains`` on this problem's system,
        scenario and scheme, the controllers believing its model (:func:`~dajax.certify`)."""
        return certify(self.system, gains, self.scenario, self.scheme, model=self.model)

    @property
    def has_residuals(self) -> bool:
        """Whether :meth:`residuals` exists: the standard cost, or a custom one with its own."""
        return self.cost is None or self.residuals_fn is not None

    def residuals(self, gains: Gains) -> jax.Array:
        """The residuals (m,) of the cost at ``gains``: :func:`~dajax.cost_residuals` of the
        rollout, or the custom cost's ``residuals(trajectory)``."""
        return self.residuals_and_value(gains)[0]

    def residuals_and_value(self, gains: Gains):
        """``(residuals, (cost, terms))`` from one rollout: :meth:`residuals` and the
        objective's value, the cost from the stored trajectory (equal to ``self(gains)`` to
        rounding). What a least-squares tuner linearises in one forward-mode pass."""
        if self.cost is not None and self.residuals_fn is None:
            raise ValueError(
                "this objective's custom cost has no residuals: pass objective(..., "
                "residuals=f) with f(trajectory) -> vector whose sum of squares is the cost"
            )
        tr = _rollout(
            self.system, gains, self.scenario, self.model, self.scheme,
            self.grad_checkpoint, self.key,
        )  # fmt: skip
        if self.residuals_fn is None:
            w_d = self.scenario.w_d
            terms = cost_terms(tr, self.weights, w_d)
            value = weighted_sum(terms, self.weights)
            return cost_residuals(tr, self.weights, w_d), (value, terms)
        return jnp.ravel(self.residuals_fn(tr)), _custom_cost(self.cost, tr)

    @property
    def fingerprint(self) -> str:
        key = None if self.key is None else jax.random.key_data(self.key)
        cost = None if self.cost is None else _scheme_name(self.cost)
        return fingerprint(
            self.system, self.scenario, self.model, self.weights, key, _scheme_name(self.scheme),
            cost,
        )  # fmt: skip


def check_problem(system, scenario, scheme, model=None, weights=None, cost=None) -> CostWeights:
    """The checks every problem shares: the scheme, the types of ``system``, ``scenario``,
    ``model``, ``weights`` and ``cost``, the weights' values, and a reachable, non-singular
    start. Returns the weights (the default ones for None)."""
    check_law(scheme)
    if cost is not None and not callable(cost):
        raise ValueError(f"cost must be a callable cost(trajectory) or None, got {cost!r}")
    check_type("system", system, DualArm)
    check_type("scenario", scenario, Scenario)
    check_type("model", model, DualArm, optional=True)
    weights = check_weights(weights)
    check_start(system, scenario, model)
    return weights


def objective(
    system: DualArm,
    scenario: Scenario,
    scheme,
    *,
    weights: CostWeights | None = None,
    cost: Callable | None = None,
    residuals: Callable | None = None,
    model: DualArm | None = None,
    key: jax.Array | None = None,
    grad_checkpoint: int | None = None,
) -> Objective:
    """The standard objective: ``gains -> (cost, terms)`` of one rollout.

    ``scheme``: a name of :data:`~dajax.SCHEMES` or a follower law (see
    :data:`~dajax.FOLLOWER_LAWS`). ``weights``: the :class:`~dajax.CostWeights` of
    :func:`~dajax.cost` (default ones). ``cost``: instead, any differentiable
    ``cost(trajectory) -> scalar`` or ``-> (scalar, dict of scalars)``; a module-level
    function is best, since a tuner compiled for it is reused while it is the same object.
    ``residuals``: with a custom ``cost``, optionally ``residuals(trajectory) -> vector``
    whose sum of squares is that cost, for ``tune(..., optimizer="lm")`` (the standard cost
    has its own, :func:`~dajax.cost_residuals`). ``model``, ``key`` (measurement noise) and
    ``grad_checkpoint`` as in :func:`~dajax.rollout`. Bad arguments raise ``ValueError``.
    """
    if residuals is not None and (cost is None or not callable(residuals)):
        raise ValueError(
            "residuals= goes with a custom cost= and must be a callable residuals(trajectory), "
            f"got {residuals!r}" + (" without a cost" if cost is None else "")
        )
    weights = check_problem(system, scenario, scheme, model, weights, cost)
    key = noise_key(scenario, check_key(key))
    grad_checkpoint = check_grad_checkpoint(grad_checkpoint)
    return Objective(
        system, scenario, model, weights, key, scheme, grad_checkpoint, cost, residuals
    )  # fmt: skip
