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
from .runs import fingerprint
from .scenario import Scenario
from .simulation import _rollout, check_grad_checkpoint, check_key, check_start, noise_key
from .system import DualArm, check_scheme

OPTIMIZERS = ("lbfgs", "adam")
#: The columns of :attr:`TuneResult.history`, in order.
HISTORY = ("cost", *TERMS, "grad_norm", "evaluations")


class TuneResult(NamedTuple):
    """Outcome of :func:`tune`.

    gains: the best gains found. history: per step, "cost", every term of
    :data:`~dajax.cost.TERMS`, "grad_norm" and "evaluations" (cumulative value-and-grad
    evaluations, line searches included), as 1-D NumPy arrays; row 0 is the start.
    initial_cost, final_cost: floats (``inf`` if no finite cost was met).
    converged: whether the stopping test was met. message: what happened, in words.
    skipped: steps whose cost, gradient or new gains were not finite (the run stops at the
    first, which changes nothing and would repeat). start_diverged, diverged: whether
    ``init_gains`` and the returned gains diverge over the scenario.
    """

    gains: Gains
    history: dict
    initial_cost: float
    final_cost: float
    converged: bool
    message: str
    skipped: int = 0
    start_diverged: bool = False
    diverged: bool = False


class TuneCheckpoint(NamedTuple):
    """Everything :func:`tune` needs to continue: steps done, log-gains, optimiser state,
    history (lists), the best log-gains and cost so far, the stopping counters, and the
    :func:`~dajax.runs.fingerprint` of the problem it belongs to (None: unchecked)."""

    step: int
    params: Gains
    opt_state: object
    history: dict
    best_params: Gains
    best_cost: float
    quiet: int
    skipped: int
    problem: str | None = None


def _log_gains(gains: Gains) -> Gains:
    return jax.tree.map(jnp.log, gains)


def _exp_gains(log_gains: Gains) -> Gains:
    return jax.tree.map(jnp.exp, log_gains)


def make_objective(
    system,
    scenario,
    scheme,
    *,
    weights=None,
    model=None,
    grad_checkpoint=None,
    key=None,
    risk=None,
):
    """``f(log_gains) -> (cost, terms)``: the cost of one rollout as a function of log-gains.
    ``grad_checkpoint`` and ``key`` (measurement noise) as in :func:`~dajax.rollout`.

    With ``risk = (measure, alpha)`` (see :func:`dajax.robust.risk_measure`), ``system`` is a
    batch of n plants and ``key`` None or n keys: the cost is that risk measure of the n
    costs (one vmapped rollout), and the terms are their means over the batch."""
    weights = CostWeights() if weights is None else weights

    def objective(log_gains):
        gains = _exp_gains(log_gains)
        if risk is not None:
            from .robust import risk_measure, sample_costs

            costs, terms, _ = sample_costs(
                system, model, gains, scenario, weights, scheme, key, grad_checkpoint
            )
            return risk_measure(costs, *risk), {k: jnp.mean(v) for k, v in terms.items()}
        tr = _rollout(system, gains, scenario, model, scheme, grad_checkpoint, key)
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
    raise AssertionError(name_or_tx)  # tune checked it


def check_number(name: str, value, *, low: float, strict: bool, integer: bool = False):
    """``value`` as a Python int or float if it is a finite real scalar above ``low`` (``>``
    when ``strict``, else ``>=``); otherwise raise ``ValueError`` naming it."""
    arr = None if isinstance(value, bool) else np.asarray(value)
    ok = arr is not None and arr.shape == () and arr.dtype.kind in ("iu" if integer else "iuf")
    ok = ok and bool(np.isfinite(arr)) and bool(arr > low if strict else arr >= low)
    if not ok:
        kind = "an integer" if integer else "a finite number"
        raise ValueError(f"{name} must be {kind} {'>' if strict else '>='} {low}, got {value!r}")
    return arr.item()


def check_weights(weights) -> CostWeights:
    """Default :class:`CostWeights` for None; else check that it is one (a CostWeights checks
    its values when built)."""
    if weights is None:
        return CostWeights()
    if not isinstance(weights, CostWeights):
        raise ValueError(f"weights must be a CostWeights, got {type(weights).__name__}")
    return weights


def check_problem(system, scenario, scheme, model=None, weights=None, key=None) -> CostWeights:
    """The checks :func:`tune` and :func:`~dajax.sweep.sweep` share: the scheme, the types of
    ``system``, ``scenario``, ``model`` and ``weights``, the weights' values, a scenario
    without measurement noise unless a noise ``key`` is given, and a reachable, non-singular
    start. Returns the weights (the default for None)."""
    check_scheme(scheme)
    for name, value, cls in (("system", system, DualArm), ("scenario", scenario, Scenario)):
        if not isinstance(value, cls):
            raise ValueError(f"{name} must be a {cls.__name__}, got {type(value).__name__}")
    if model is not None and not isinstance(model, DualArm):
        raise ValueError(f"model must be a DualArm or None, got {type(model).__name__}")
    weights = check_weights(weights)
    if key is None:
        try:
            noise_key(scenario, None)
        except ValueError as err:  # the rollouts here would draw no noise: say so, not drop it
            raise ValueError(
                f"{err}; tune takes key=, sweep draws no noise (robust.evaluate_on_plants "
                "takes keys)"
            ) from None
    check_start(system, scenario, model)
    return weights


def _all_finite(tree) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)]))


@partial(jax.jit, static_argnames=("scheme", "tx", "needs_value_fn", "grad_checkpoint", "risk"))
def _tune_step(params, opt_state, problem, *, scheme, tx, needs_value_fn, grad_checkpoint, risk):
    """One guarded optimiser step on log-gains; ``problem = (system, scenario, model, weights,
    key)``."""
    system, scenario, model, weights, key = problem
    objective = make_objective(
        system,
        scenario,
        scheme,
        weights=weights,
        model=model,
        grad_checkpoint=grad_checkpoint,
        key=key,
        risk=risk,
    )
    (value, terms), grad = jax.value_and_grad(objective, has_aux=True)(params)
    finite = jnp.isfinite(value) & _all_finite(grad)
    grad = jax.tree.map(lambda g: jnp.where(finite, g, 0.0), grad)
    extra = {}
    if needs_value_fn:
        extra = dict(value=value, grad=grad, value_fn=lambda p: objective(p)[0])
    updates, new_state = tx.update(grad, opt_state, params, **extra)
    new_params = optax.apply_updates(params, updates)
    new_gains = _exp_gains(new_params)
    positive = jnp.all(jnp.stack([jnp.all(g > 0) for g in jax.tree_util.tree_leaves(new_gains)]))
    ok = finite & _all_finite(new_gains) & positive
    new_params = jax.tree.map(lambda a, b: jnp.where(ok, a, b), new_params, params)
    new_state = jax.tree.map(lambda a, b: jnp.where(ok, a, b), new_state, opt_state)
    return new_params, new_state, value, terms, optax.tree.norm(grad), ok


@partial(jax.jit, static_argnames=("scheme", "risk"))
def _tune_cost(params, problem, *, scheme, risk):
    system, scenario, model, weights, key = problem
    return make_objective(
        system, scenario, scheme, weights=weights, model=model, key=key, risk=risk
    )(params)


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
    key: jax.Array | None = None,
    risk: tuple[str, float] | None = None,
) -> TuneResult:
    """Minimise :func:`~dajax.cost.cost` over the 12 gains from ``init_gains``.

    optimizer: "lbfgs" (default; optax.lbfgs with its zoom line search), "adam", or any
    optax transformation. The step in log-gains is clipped to ``max_step`` (global norm).
    A non-finite cost or gradient, or a step to non-finite gains, never reaches the
    optimiser: the run stops there (the step is deterministic, so it would only repeat) and
    returns the best gains met, which are always finite and > 0. Stops after ``steps`` steps
    or once the cost improved by less than ``rtol`` (relative) for ``patience`` steps in a
    row. ``on_step(checkpoint)`` receives a :class:`TuneCheckpoint` after every step; passing
    one back as ``resume`` continues the run exactly where it stopped (same result as an
    uninterrupted run). ``grad_checkpoint``: steps per rematerialised chunk of the rollout's
    gradient (see :func:`~dajax.rollout`), for long horizons; the result is the same.
    ``key``: the noise key of a scenario with measurement noise (one fixed realisation).
    ``risk = (measure, alpha)``: ``system`` is then a batch of plants (and ``key`` None or
    one key per plant) and the objective is that risk measure of their costs; this is what
    :func:`dajax.robust.robust_tune` calls. Bad arguments raise ``ValueError``.
    """
    if risk is not None:
        from .robust import batch_count, check_risk

        risk = check_risk(*risk)
        if model is None:
            raise ValueError("tuning over a batch of plants needs the controllers' model=")
        weights = check_problem(model, scenario, scheme, None, weights, key)
        batch_count(system, key)
    else:
        weights = check_problem(system, scenario, scheme, model, weights, check_key(key))
    key = noise_key(scenario, key)  # None when the scenario has no noise: exactly noise-free
    if not isinstance(init_gains, Gains):
        raise ValueError(f"init_gains must be a Gains, got {type(init_gains).__name__}")
    shapes = sorted({np.shape(g) for g in jax.tree_util.tree_leaves(init_gains)})
    if shapes != [(3,)]:
        raise ValueError(
            f"init_gains must be one gain set (leaves of shape (3,)), got shapes {shapes}; "
            "tune the sets of a batch one at a time"
        )
    steps = check_number("steps", steps, low=0, strict=False, integer=True)
    if not callable(learning_rate):  # (an optax schedule is fine too)
        learning_rate = check_number("learning_rate", learning_rate, low=0, strict=True)
    max_step = check_number("max_step", max_step, low=0, strict=True)
    rtol = check_number("rtol", rtol, low=0, strict=False)
    patience = check_number("patience", patience, low=1, strict=False, integer=True)
    if not (isinstance(optimizer, optax.GradientTransformation) or optimizer in OPTIMIZERS):
        raise ValueError(
            f"unknown optimizer {optimizer!r}; valid: {', '.join(OPTIMIZERS)} "
            "or an optax.GradientTransformation"
        )
    grad_checkpoint = check_grad_checkpoint(grad_checkpoint)
    tx, needs_value_fn = _optimizer(optimizer, learning_rate, max_step)
    problem = (system, scenario, model, weights, key)
    key_data = None if key is None else jax.random.key_data(key)
    key = fingerprint(
        problem[:4], key_data, risk, scheme, optimizer if isinstance(optimizer, str) else "custom"
    )

    def step_fn(params, opt_state):
        return _tune_step(
            params,
            opt_state,
            problem,
            scheme=scheme,
            tx=tx,
            needs_value_fn=needs_value_fn,
            grad_checkpoint=grad_checkpoint,
            risk=risk,
        )

    def evaluate(params):
        value, terms = _tune_cost(params, problem, scheme=scheme, risk=risk)
        return float(value), float(terms["divergence"])

    start = _log_gains(init_gains)
    if resume is None:
        resume = TuneCheckpoint(
            step=0,
            params=start,
            opt_state=tx.init(start),
            history={k: [] for k in HISTORY},
            best_params=start,
            best_cost=np.inf,
            quiet=0,
            skipped=0,
            problem=key,
        )
    _check_resume(resume, key, tx.init(start))
    ck = resume
    # (in HISTORY's order: a checkpoint that went through jax.device_get has its keys sorted)
    params, opt_state, history = ck.params, ck.opt_state, {k: list(ck.history[k]) for k in HISTORY}
    best_params, best_cost, quiet, skipped = ck.best_params, ck.best_cost, ck.quiet, ck.skipped
    evaluations = history["evaluations"][-1] if history["evaluations"] else 0
    converged = quiet >= patience
    stop = None  # why the run stopped early, if it did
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
            if not bool(ok):
                # Nothing changed, so the next step would be this one again: stop here.
                skipped += 1
                stop = (
                    f"stopped at step {k + 1}: the cost ({value:.4g}), its gradient or the "
                    "optimiser's step is not finite at the current gains"
                )
                bar.update(1, f"cost {value:.4g}")
                break
            prev = history["cost"][-2] if len(history["cost"]) > 1 else np.inf
            quiet = quiet + 1 if abs(prev - value) <= rtol * abs(value) else 0
            converged = quiet >= patience
            params, opt_state = new_params, new_state
            bar.update(1, f"cost {value:.4g}")
            if on_step is not None:
                on_step(
                    TuneCheckpoint(
                        step=k + 1,
                        params=params,
                        opt_state=opt_state,
                        history={k: list(v) for k, v in history.items()},  # a snapshot
                        best_params=best_params,
                        best_cost=best_cost,
                        quiet=quiet,
                        skipped=skipped,
                        problem=key,
                    )
                )
    # Score the last parameters too (the loop scores each step's parameters before the update).
    final_value, final_lost = evaluate(params)
    if final_value < best_cost:
        best_cost, best_params = final_value, params
    best_lost = final_lost if best_params is params else evaluate(best_params)[1]
    start_lost = history["divergence"][0] if history["divergence"] else evaluate(start)[1]
    initial = history["cost"][0] if history["cost"] else final_value
    if stop is None:
        stop = (
            f"converged (cost flat within rtol={rtol:g} for {patience} steps)"
            if converged
            else f"stopped after {steps} steps"
        )
    msg = f"{stop}; cost {initial:.4g} -> {best_cost:.4g}"
    if not np.isfinite(best_cost):
        msg += "; no gains met had a finite cost, so these are the start gains"
    if start_lost > 0 or best_lost > 0:
        msg += "; the start gains diverge" if start_lost > 0 else "; the start gains do not diverge"
        msg += (
            f", the returned ones do too (they lose {best_lost:.0%} of the horizon)"
            if best_lost > 0
            else ", the returned ones do not"
        )
    return TuneResult(
        gains=Gains(**vars(_exp_gains(best_params))),  # validated: finite and > 0
        history={k: np.asarray(v) for k, v in history.items()},
        initial_cost=float(initial),
        final_cost=float(best_cost),
        converged=converged,
        message=msg,
        skipped=skipped,
        start_diverged=start_lost > 0,
        diverged=best_lost > 0,
    )


def _check_resume(resume, key: str, fresh_state) -> None:
    """Raise ``ValueError`` unless ``resume`` is a checkpoint of this problem and optimiser."""
    if not isinstance(resume, TuneCheckpoint):
        raise ValueError(f"resume must be a TuneCheckpoint or None, got {type(resume).__name__}")
    if resume.problem is not None and resume.problem != key:
        raise ValueError(
            "resume: the checkpoint belongs to another problem (system, scenario, model, "
            "weights, scheme or optimiser differ)"
        )
    if jax.tree.structure(resume.opt_state) != jax.tree.structure(fresh_state):
        raise ValueError("resume: the checkpoint was written by another optimiser")
    if not isinstance(resume.history, dict) or not set(HISTORY) <= set(resume.history):
        raise ValueError(f"resume: the checkpoint's history lacks some of {', '.join(HISTORY)}")


def _linesearch_steps(opt_state) -> int:
    found = optax.tree_utils.tree_get(opt_state, "num_linesearch_steps", default=0)
    return int(found)


def _record(history, value, terms, gnorm, evaluations):
    history["cost"].append(value)
    for name in TERMS:
        history[name].append(float(terms[name]))
    history["grad_norm"].append(gnorm)
    history["evaluations"].append(evaluations)
