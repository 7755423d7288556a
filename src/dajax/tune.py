"""Gradient-based gain tuning: optax on log-gains (so gains stay positive), compiled once."""

from __future__ import annotations

import functools
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ._progress import Progress
from .cost import TERMS, CostWeights, cost_terms
from .gains import Gains
from .scenario import Scenario
from .simulation import _rollout, check_grad_checkpoint, check_start
from .system import DualArm, check_scheme

OPTIMIZERS = ("lbfgs", "adam")


class TuneResult(NamedTuple):
    """Outcome of :func:`tune`.

    gains: the best gains found. history: per step, "cost", every term of
    :data:`~dajax.cost.TERMS`, "grad_norm" and "evaluations" (cumulative value-and-grad
    evaluations, line searches included), as 1-D NumPy arrays; row 0 is the start.
    initial_cost, final_cost: floats. converged: whether the stopping test was met.
    message: what happened, in words.
    """

    gains: Gains
    history: dict
    initial_cost: float
    final_cost: float
    converged: bool
    message: str


class TuneCheckpoint(NamedTuple):
    """Everything :func:`tune` needs to continue: steps done, log-gains, optimiser state,
    history (lists), the best log-gains and cost so far, and the stopping counters."""

    step: int
    params: Gains
    opt_state: object
    history: dict
    best_params: Gains
    best_cost: float
    quiet: int
    skipped: int


def _log_gains(gains: Gains) -> Gains:
    return jax.tree.map(jnp.log, gains)


def _exp_gains(log_gains: Gains) -> Gains:
    return jax.tree.map(jnp.exp, log_gains)


def make_objective(system, scenario, scheme, *, weights=None, model=None, grad_checkpoint=None):
    """``f(log_gains) -> (cost, terms)``: the cost of one rollout as a function of log-gains.
    ``grad_checkpoint`` as in :func:`~dajax.rollout`."""
    weights = CostWeights() if weights is None else weights

    def objective(log_gains):
        tr = _rollout(system, _exp_gains(log_gains), scenario, model, scheme, grad_checkpoint)
        terms = cost_terms(tr, weights, scenario.w_d)
        return sum(getattr(weights, n) * terms[n] for n in TERMS), terms

    return objective


@functools.cache
def _optimizer(name_or_tx, learning_rate: float, max_step: float):
    """``(transformation, needs_value_fn)``; cached, so that equal settings give the very same
    (hashable) transformation and the jitted step is reused across :func:`tune` calls."""
    if isinstance(name_or_tx, optax.GradientTransformation):
        return name_or_tx, False
    if name_or_tx == "adam":
        return optax.chain(optax.clip_by_global_norm(max_step), optax.adam(learning_rate)), False
    if name_or_tx == "lbfgs":
        # The line search needs the objective; the step in log-gains is then clipped.
        return optax.chain(optax.lbfgs(), optax.clip_by_global_norm(max_step)), True
    raise ValueError(
        f"unknown optimizer {name_or_tx!r}; valid: {', '.join(OPTIMIZERS)} "
        "or an optax.GradientTransformation"
    )


def _all_finite(tree) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)]))


@partial(jax.jit, static_argnames=("scheme", "tx", "needs_value_fn", "grad_checkpoint"))
def _tune_step(params, opt_state, problem, *, scheme, tx, needs_value_fn, grad_checkpoint):
    """One guarded optimiser step on log-gains; ``problem = (system, scenario, model, weights)``."""
    system, scenario, model, weights = problem
    objective = make_objective(
        system, scenario, scheme, weights=weights, model=model, grad_checkpoint=grad_checkpoint
    )
    (value, terms), grad = jax.value_and_grad(objective, has_aux=True)(params)
    finite = jnp.isfinite(value) & _all_finite(grad)
    grad = jax.tree.map(lambda g: jnp.where(finite, g, 0.0), grad)
    extra = {}
    if needs_value_fn:
        extra = dict(value=value, grad=grad, value_fn=lambda p: objective(p)[0])
    updates, new_state = tx.update(grad, opt_state, params, **extra)
    new_params = optax.apply_updates(params, updates)
    ok = finite & _all_finite(new_params)
    new_params = jax.tree.map(lambda a, b: jnp.where(ok, a, b), new_params, params)
    new_state = jax.tree.map(lambda a, b: jnp.where(ok, a, b), new_state, opt_state)
    return new_params, new_state, value, terms, optax.tree.norm(grad), ok


@partial(jax.jit, static_argnames=("scheme",))
def _tune_cost(params, problem, *, scheme):
    system, scenario, model, weights = problem
    return make_objective(system, scenario, scheme, weights=weights, model=model)(params)


def tune(
    system: DualArm,
    scenario: Scenario,
    init_gains: Gains,
    scheme: str,
    *,
    weights: CostWeights | None = None,
    steps: int = 50,
    optimizer="lbfgs",
    model: DualArm | None = None,
    learning_rate: float = 0.05,
    max_step: float = 1.0,
    rtol: float = 1e-5,
    patience: int = 3,
    progress: bool = False,
    on_step=None,
    resume: TuneCheckpoint | None = None,
    grad_checkpoint: int | None = None,
) -> TuneResult:
    """Minimise :func:`~dajax.cost.cost` over the 12 gains from ``init_gains``.

    optimizer: "lbfgs" (default; optax.lbfgs with its zoom line search), "adam", or any
    optax transformation. The step in log-gains is clipped to ``max_step`` (global norm).
    A non-finite cost or gradient never reaches the optimiser: that step is skipped and
    reported. Stops after ``steps`` steps or once the cost improved by less than ``rtol``
    (relative) for ``patience`` steps in a row. ``on_step(checkpoint)`` receives a
    :class:`TuneCheckpoint` after every step; passing one back as ``resume`` continues the run
    exactly where it stopped (same result as an uninterrupted run). ``grad_checkpoint``: steps
    per rematerialised chunk of the rollout's gradient (see :func:`~dajax.rollout`), for long
    horizons; the result is the same.
    """
    check_scheme(scheme)
    if not isinstance(init_gains, Gains):
        raise ValueError(f"init_gains must be a Gains, got {type(init_gains).__name__}")
    if int(steps) < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    grad_checkpoint = check_grad_checkpoint(grad_checkpoint)
    check_start(system, scenario, model)
    weights = CostWeights() if weights is None else weights
    tx, needs_value_fn = _optimizer(optimizer, learning_rate, max_step)
    problem = (system, scenario, model, weights)

    def step_fn(params, opt_state):
        return _tune_step(
            params,
            opt_state,
            problem,
            scheme=scheme,
            tx=tx,
            needs_value_fn=needs_value_fn,
            grad_checkpoint=grad_checkpoint,
        )

    def evaluate(params):
        return _tune_cost(params, problem, scheme=scheme)

    if resume is None:
        params = _log_gains(init_gains)
        resume = TuneCheckpoint(
            step=0,
            params=params,
            opt_state=tx.init(params),
            history={k: [] for k in ("cost", *TERMS, "grad_norm", "evaluations")},
            best_params=params,
            best_cost=np.inf,
            quiet=0,
            skipped=0,
        )
    ck = resume
    params, opt_state, history = (
        ck.params,
        ck.opt_state,
        {k: list(v) for k, v in ck.history.items()},
    )
    best_params, best_cost, quiet, skipped = ck.best_params, ck.best_cost, ck.quiet, ck.skipped
    evaluations = history["evaluations"][-1] if history["evaluations"] else 0
    converged = quiet >= patience
    with Progress(steps - ck.step, f"tune {scheme}", enabled=progress) as bar:
        for k in range(ck.step, steps):
            if converged:
                break
            new_params, new_state, value, terms, gnorm, ok = step_fn(params, opt_state)
            value = float(value)
            evaluations += 1 + (_linesearch_steps(new_state) if needs_value_fn else 0)
            _record(history, value, terms, float(gnorm), evaluations)
            if value < best_cost:
                best_cost, best_params = value, params
            skipped += not bool(ok)
            prev = history["cost"][-2] if len(history["cost"]) > 1 else np.inf
            quiet = quiet + 1 if abs(prev - value) <= rtol * abs(value) else 0
            converged = quiet >= patience
            params, opt_state = new_params, new_state
            bar.update(1, f"cost {value:.4g}")
            if on_step is not None:
                on_step(
                    TuneCheckpoint(
                        k + 1, params, opt_state, history, best_params, best_cost, quiet, skipped
                    )
                )
    # Score the last parameters too (the loop scores each step's parameters before the update).
    final_value, _ = evaluate(params)
    if float(final_value) < best_cost:
        best_cost, best_params = float(final_value), params
    initial = history["cost"][0] if history["cost"] else float(final_value)
    msg = "converged" if converged else f"stopped after {steps} steps"
    if skipped:
        msg += f"; {skipped} step(s) had a non-finite cost or gradient and were skipped"
    return TuneResult(
        gains=_exp_gains(best_params),
        history={k: np.asarray(v) for k, v in history.items()},
        initial_cost=float(initial),
        final_cost=float(best_cost),
        converged=converged,
        message=msg,
    )


def _linesearch_steps(opt_state) -> int:
    found = optax.tree_utils.tree_get(opt_state, "num_linesearch_steps", default=0)
    return int(found)


def _record(history, value, terms, gnorm, evaluations):
    history["cost"].append(value)
    for name in TERMS:
        history[name].append(float(terms[name]))
    history["grad_norm"].append(gnorm)
    history["evaluations"].append(evaluations)
