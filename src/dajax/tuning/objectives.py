"""Objectives: functions of the gains that [`tune`][dajax.tune] minimises and
[`sweep`][dajax.sweep] evaluates.

[`objective`][dajax.objective] builds the standard one, the cost of one rollout: the weighted
[`cost`][dajax.cost] by default, or any ``cost(trajectory)`` of the user's. It is a pytree
(its arrays are leaves, the scheme and the cost function static), so a tuner compiled for
one objective is reused for another that differs only in values. The standard cost is
accumulated inside the rollout's scan ([`RunningCost`][dajax.RunningCost]): no trajectory is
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
    """One gain set's result (from ``Objective.evaluate``).

    Attributes:
        cost: the objective's value, a scalar [-].
        terms: a dict of scalars: the cost's terms, or a custom cost's own, always with
            ``"divergence"``, the fraction of the horizon lost to divergence [-].
        diverged: whether the rollout diverged (a bool scalar).
        diverged_step: the first rejected step (an int scalar), -1 if none.
    """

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
    """The cost of one rollout as a function of the gains: ``objective(gains) -> (cost, terms)``.

    Build it with [`objective`][dajax.objective]. It is a pytree: its arrays are leaves, and
    ``scheme``, ``grad_checkpoint``, ``cost`` and ``residuals_fn`` are static.

    Attributes:
        system: the plant (a [`DualArm`][dajax.DualArm]).
        scenario: the move and the simulation settings (a [`Scenario`][dajax.Scenario]).
        model: the system the controllers believe in, or None for the plant.
        weights: the [`CostWeights`][dajax.CostWeights] of the standard cost.
        key: the JAX PRNG key of the measurement noise, or None for none.
        scheme: a name of [`SCHEMES`][dajax.SCHEMES], or a follower law.
        grad_checkpoint: None, or the steps per chunk that reverse mode recomputes (as in
            [`rollout`][dajax.rollout]).
        cost: a custom ``cost(trajectory)``, or None for the standard [`cost`][dajax.cost].
        residuals_fn: a custom cost's ``residuals(trajectory)``, or None.
    """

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
        """The objective's value at ``gains``, with its terms and the divergence.

        Args:
            gains: one gain set.

        Returns:
            The [`Evaluation`][dajax.Evaluation].
        """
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
        """The objective's value and terms at ``gains``.

        Args:
            gains: one gain set.

        Returns:
            ``(cost, terms)``: a scalar [-] and a dict of scalars.
        """
        e = self.evaluate(gains)
        return e.cost, e.terms

    def certify(self, gains: Gains) -> Certificate:
        """The stability certificate of ``gains`` on this problem ([`certify`][dajax.certify]).

        Args:
            gains: one gain set.

        Returns:
            The [`Certificate`][dajax.Certificate] on this problem's system, scenario and scheme,
            the controllers believing its model.
        """
        return certify(self.system, gains, self.scenario, self.scheme, model=self.model)

    @property
    def has_residuals(self) -> bool:
        """Whether ``residuals`` exists: the standard cost, or a custom one with its own."""
        return self.cost is None or self.residuals_fn is not None

    def residuals(self, gains: Gains) -> jax.Array:
        """The residuals of the cost at ``gains``, whose sum of squares is the cost.

        Args:
            gains: one gain set.

        Returns:
            The residuals, shape (m,): [`cost_residuals`][dajax.cost_residuals] of the rollout, or
            the custom cost's ``residuals(trajectory)``, flattened.

        Raises:
            ValueError: if a custom cost has no residuals (see ``has_residuals``).
        """
        return self.residuals_and_value(gains)[0]

    def residuals_and_value(self, gains: Gains):
        """The residuals and the objective's value, from one rollout.

        What a least-squares tuner linearises in one forward-mode pass. The cost is computed
        from the stored trajectory, and equals ``self(gains)`` to rounding.

        Args:
            gains: one gain set.

        Returns:
            ``(residuals, (cost, terms))``: as ``residuals`` and ``__call__`` give.

        Raises:
            ValueError: if a custom cost has no residuals (see ``has_residuals``).
        """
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
        """A hash of everything the objective depends on (for checkpoints), a hex string."""
        key = None if self.key is None else jax.random.key_data(self.key)
        cost = None if self.cost is None else _scheme_name(self.cost)
        return fingerprint(
            self.system, self.scenario, self.model, self.weights, key, _scheme_name(self.scheme),
            cost,
        )  # fmt: skip


def check_problem(system, scenario, scheme, model=None, weights=None, cost=None) -> CostWeights:
    """The checks every problem shares.

    They are the scheme, the types of ``system``, ``scenario``, ``model``, ``weights`` and
    ``cost``, the weights' values, and a reachable, non-singular start.

    Args:
        system: the plant.
        scenario: the move and the simulation settings.
        scheme: a name of [`SCHEMES`][dajax.SCHEMES], or a follower law.
        model: the controllers' model, or None.
        weights: a [`CostWeights`][dajax.CostWeights], or None.
        cost: a custom ``cost(trajectory)``, or None.

    Returns:
        The weights (the default ones for None).

    Raises:
        ValueError: if any of them fails its check.
    """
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

    The standard cost is accumulated inside the rollout's scan (no trajectory is stored); a
    custom cost gets the stacked trajectory.

    Args:
        system: the plant (a [`DualArm`][dajax.DualArm]).
        scenario: the move and the simulation settings (a [`Scenario`][dajax.Scenario]).
        scheme: a name of [`SCHEMES`][dajax.SCHEMES], or a follower law (see
            [`FOLLOWER_LAWS`][dajax.FOLLOWER_LAWS]).
        weights: the [`CostWeights`][dajax.CostWeights] of [`cost`][dajax.cost]; default
            ``CostWeights()``.
        cost: instead of the standard cost, any differentiable ``cost(trajectory) -> scalar``
            or ``-> (scalar, dict of scalars)``; best a module-level function, since a tuner
            compiled for it is reused while it is the same object.
        residuals: with a custom ``cost``, optionally ``residuals(trajectory) -> vector``
            whose sum of squares is that cost, for a least-squares tuner (the standard cost
            has its own, [`cost_residuals`][dajax.cost_residuals]).
        model: the system the controllers believe in; default the plant.
        key: a JAX PRNG key for the measurement noise, as in [`rollout`][dajax.rollout].
        grad_checkpoint: None, or the steps per chunk that reverse mode recomputes, as in
            [`rollout`][dajax.rollout].

    Returns:
        The [`Objective`][dajax.Objective].

    Raises:
        ValueError: for an unknown scheme, an argument of the wrong type, bad weights, a
            ``residuals`` without a custom ``cost`` or not callable, a bad ``key`` or
            ``grad_checkpoint``, noise without a key, or an unreachable or singular start.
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
