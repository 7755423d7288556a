"""The loop behind [`tune`][dajax.tune]: a run's set-up (``Run``), its state between
steps (``Loop``), the stability margin a run may keep (``MarginGuard``), and
``iterate``, which steps until the optimiser's stop rule or the step budget ends it."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree

from ..core._pytree import bind_static, partition
from ..core._validate import check_number
from ..core.jobs import replicated
from ..core.storage import fingerprint
from .checkpoints import TuneCheckpoint, checked_resume
from .costs import TERMS
from .least_squares import lm_init
from .optimizers import LevenbergMarquardt, Optimizer, choose
from .tune_steps import exp_gains, lm_tune_step, log_gains, optax_tune_step, tune_value

#: History columns besides the objective's own terms: first "cost", last these two.
BOOKKEEPING = ("grad_norm", "evaluations")
#: How many times a step that loses ``require_stable``'s margin is halved.
HALVINGS = 10


class MarginGuard(NamedTuple):
    """A stability margin every step keeps: the objective's ``certify`` and the margin."""

    certifier: Callable
    margin: float

    @classmethod
    def of(cls, objective, init_gains, require_stable) -> MarginGuard | None:
        """The guard of ``require_stable`` (None for None), checked against the start."""
        if require_stable is None:
            return None
        # (a float whatever its type: the run's fingerprint spells it)
        margin = float(check_number("require_stable", require_stable, low=0, strict=False))
        if margin >= 1:
            raise ValueError(f"require_stable is a damping ratio below 1, got {margin}")
        certifier = getattr(objective, "certify", None)
        if not callable(certifier):
            raise ValueError(
                "require_stable needs an objective with certify(gains) (dajax.objective's and "
                f"dajax.robust_objective's have one); got {type(objective).__name__}"
            )
        first = certifier(init_gains)
        if not first.keeps(margin):
            raise ValueError(
                f"require_stable={margin:g}, but init_gains' margin is "
                f"{first.margin:+.3f}: start from gains certified with at least that margin "
                "(dajax.certify), or ask for less"
            )
        return cls(certifier, margin)

    def keeping(self, params, new_params):
        """``(log-gains, halvings)``: the step from ``params`` to ``new_params``, halved until
        its gains keep the margin; ``(None, HALVINGS)`` if none does."""
        for halvings in range(HALVINGS + 1):
            step = 0.5**halvings
            trial = (
                new_params
                if halvings == 0
                else jax.tree.map(lambda a, b: a + step * (b - a), params, new_params)
            )
            if self.certifier(exp_gains(trial)).keeps(self.margin):
                return trial, halvings
        return None, HALVINGS


class Run(NamedTuple):
    """What a run of [`tune`][dajax.tune] holds fixed: the objective split into arrays and
    statics, the start (log-gains), the history's columns, the problem's fingerprint, the
    optimiser (and for an optax one its transformation), and its bound step."""

    objective: Callable
    arrays: object
    value_at: Callable
    start: object
    names: tuple
    problem: str | None
    solver: Optimizer
    tx: optax.GradientTransformation | None
    needs_value_fn: bool
    step_fn: Callable
    fresh_state: object
    chosen: str | None
    at_start: tuple | None

    def scored(self, value, aux) -> tuple[float, float | None]:
        """(value, fraction of the horizon lost, or None if the objective reports none)."""
        return float(value), (float(aux["divergence"]) if "divergence" in aux else None)

    def evaluate(self, params) -> tuple[float, float | None]:
        """``scored`` of the objective at ``params`` (log-gains)."""
        return self.scored(*self.value_at(params, self.arrays))


def _aux_names(aux: dict) -> tuple[str, ...]:
    """The names of the aux terms ``aux``, in [`TERMS`][dajax.TERMS] order, then sorted."""
    known = [k for k in TERMS if k in aux]
    return (*known, *sorted(k for k in aux if k not in TERMS))


def _bound_step(solver, static, arrays) -> tuple[Callable, object, bool]:
    """``(step_fn(params, state, last), tx, needs_value_fn)`` for the optimiser."""
    if isinstance(solver, LevenbergMarquardt):
        lm = bind_static(lm_tune_step, static, max_step=solver.step_bound)

        def step_fn(params, opt_state, last):
            return lm(params, opt_state, arrays, solver.model_rtol, last)

        return step_fn, None, False
    tx, needs_value_fn = solver._optax()
    step = bind_static(optax_tune_step, static, tx=tx, needs_value_fn=needs_value_fn)

    def step_fn(params, opt_state, last):
        return step(params, opt_state, arrays)

    return step_fn, tx, needs_value_fn


def set_up(objective, init_gains, solver: Optimizer | None, guard: MarginGuard | None) -> Run:
    """The run's fixed parts: the optimiser (chosen if None) and its step, the history's
    columns, the fingerprint and the fresh optimiser state."""
    arrays, static = partition(objective)
    start = log_gains(init_gains)
    value_at = bind_static(tune_value, static)
    chosen = at_start = None  # (why the optimiser was chosen; the start's value, aux)
    if solver is None:
        solver, chosen, at_start = choose(objective, lambda: value_at(start, arrays))
    if isinstance(solver, LevenbergMarquardt) and not callable(
        getattr(objective, "residuals", None)
    ):
        raise ValueError(
            "LevenbergMarquardt needs an objective with residuals(gains) -> vector whose sum "
            "of squares is its value (dajax.objective has them; a custom cost= needs residuals=)"
        )
    step_fn, tx, needs_value_fn = _bound_step(solver, static, arrays)
    # (one trace of the objective, which value_at's jit keeps: the names, LM's state and the
    # values below all read it, so the objective is traced once, not once for each)
    shapes = jax.eval_shape(value_at, start, arrays)
    names = ("cost", *_aux_names(shapes[1]), *BOOKKEEPING)
    own = getattr(objective, "fingerprint", None)
    problem = None
    if own is not None:
        # (a margin to keep changes the run's path: a checkpoint without one is another's)
        kept = () if guard is None else (f"require_stable={guard.margin!r}",)
        problem = fingerprint(str(own), solver.name, *kept)
    # (with strong types: the step returns strongly typed scalars, and a weakly typed fresh
    # state would compile the step a second time at step 2)
    dtype = jax.tree.leaves(start)[0].dtype
    if tx is None:
        # (the value and aux that each step hands to the next, shaped as the objective's)
        zeros = jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), shapes[1])
        initial_state = lm_init(dtype, ravel_pytree(start)[0].shape[0], zeros, shapes[0].dtype)
    else:
        initial_state = tx.init(start)
    fresh_state = jax.tree.map(lambda x: jnp.asarray(x, dtype=x.dtype), initial_state)
    return Run(
        objective, arrays, value_at, start, names, problem, solver, tx, needs_value_fn,
        step_fn, fresh_state, chosen, at_start,
    )  # fmt: skip


@dataclasses.dataclass
class Loop:
    """A run's state between steps (what a [`TuneCheckpoint`][dajax.TuneCheckpoint] records), with the
    evaluations counted, whether it converged, and why it stopped early (None if not)."""

    step: int
    params: object
    opt_state: object
    history: dict
    best_params: object
    best_cost: float
    quiet: int
    skipped: int
    shortened: int
    evaluations: int
    steps: int = 0
    converged: bool = False
    stop: str | None = None

    def checkpoint(self, problem: str | None) -> TuneCheckpoint:
        """The checkpoint of this state, with a copy of the history."""
        return TuneCheckpoint(
            self.step, self.params, self.opt_state, {k: list(v) for k, v in self.history.items()},
            self.best_params, self.best_cost, self.quiet, self.skipped, problem, self.shortened,
        )  # fmt: skip


def resumed(run: Run, resume: TuneCheckpoint | None) -> Loop:
    """The loop's state at its start: fresh, or ``resume``'s after checking it."""
    if resume is None:
        resume = TuneCheckpoint(
            0, run.start, run.fresh_state, {k: [] for k in run.names}, run.start, np.inf, 0, 0,
            run.problem,
        )  # fmt: skip
    ck = checked_resume(resume, run.problem, run.fresh_state, run.names)
    history = {k: list(ck.history[k]) for k in run.names}
    loop = Loop(
        ck.step, ck.params, ck.opt_state, history, ck.best_params, ck.best_cost, ck.quiet,
        ck.skipped, ck.shortened, history["evaluations"][-1] if history["evaluations"] else 0,
    )  # fmt: skip
    if run.tx is None and ck.step == 0:
        # (LM's first step starts from the objective's own value at the start, the one the
        # choice of optimiser computed if it ran, counted here)
        value, aux = run.at_start or run.value_at(run.start, run.arrays)
        loop.opt_state = loop.opt_state._replace(value=value, extra=aux, known=jnp.asarray(True))
        loop.evaluations += 1
    if getattr(run.objective, "splits_over_devices", False):
        # (its step returns them on every device: placed so from the start, it compiles once)
        loop.params, loop.opt_state = replicated((loop.params, loop.opt_state), beside=run.arrays)
    return loop


def _flat(solver, prev, value) -> bool:
    """The flat-cost rule's test of one step: the cost changed by at most rtol."""
    return abs(prev - value) <= solver.rtol * abs(value)


def _model_says_done(run: Run, state, value) -> bool:
    """LM's Gauss-Newton model predicts less than model_rtol of the cost left to gain."""
    left = float(state.model_decrease) if run.tx is None else np.inf
    return bool(np.isfinite(left) and left <= run.solver.model_rtol * abs(value))


def _known_last(run: Run, loop: Loop, k: int, steps: int) -> bool:
    """Whether step ``k`` is the run's last, if that can be told before it: the steps run
    out, or LM's value at these gains, which it holds, would make the flat rule stop here."""
    last = k == steps - 1
    state = loop.opt_state
    if run.tx is None and bool(state.known) and loop.history["cost"]:
        if loop.quiet + 1 >= run.solver.patience:
            last = last or _flat(run.solver, loop.history["cost"][-1], float(state.value))
    return last


def _count(run: Run, loop: Loop, new_state) -> None:
    """Add the evaluations a step computed to the loop's count."""
    if run.tx is None:
        loop.evaluations += int(new_state.evaluations)
    else:
        searched = optax.tree_utils.tree_get(new_state, "num_linesearch_steps", default=0)
        loop.evaluations += 1 + (int(searched) if run.needs_value_fn else 0)


def _record(loop: Loop, value, aux, gnorm) -> None:
    history = loop.history
    history["cost"].append(value)
    for name in history:
        if name not in ("cost", *BOOKKEEPING):
            history[name].append(float(aux[name]))
    history["grad_norm"].append(gnorm)
    history["evaluations"].append(loop.evaluations)


def _one_step(run: Run, loop: Loop, k: int, guard: MarginGuard | None) -> float:
    """Step ``k``: take it, record it, and update the loop (its ``stop`` set if it ends the
    run early). Returns the cost at the step's start."""
    last = _known_last(run, loop, k, loop.steps)
    new_params, new_state, value, aux, gnorm, ok = run.step_fn(
        loop.params, loop.opt_state, jnp.asarray(last)
    )
    value = float(value)
    _count(run, loop, new_state)
    _record(loop, value, aux, float(gnorm))
    if value < loop.best_cost:
        loop.best_cost, loop.best_params = value, loop.params
    if not bool(ok):
        # Nothing changed, so the next step would be this one again: stop here.
        loop.skipped += 1
        loop.stop = (
            f"stopped at step {k + 1}: the cost ({value:.4g}), its gradient or the "
            "optimiser's step is not finite at the current gains"
        )
        return value
    if guard is not None:
        new_params, halvings = guard.keeping(loop.params, new_params)
        if new_params is None:
            loop.stop = (
                f"stopped at step {k + 1}: the optimiser's step, halved {HALVINGS} "
                f"times, still loses the stability margin {guard.margin:g}"
            )
            return value
        loop.shortened += halvings > 0
        if halvings and run.tx is None:  # (LM's trial value and model are not this point's)
            new_state = new_state._replace(known=jnp.asarray(False), linear=jnp.asarray(False))
    history = loop.history["cost"]
    prev = history[-2] if len(history) > 1 else np.inf
    loop.quiet = loop.quiet + 1 if _flat(run.solver, prev, value) else 0
    loop.converged = loop.quiet >= run.solver.patience or _model_says_done(run, new_state, value)
    loop.params, loop.opt_state, loop.step = new_params, new_state, k + 1
    return value


def iterate(run: Run, loop: Loop, steps: int, guard, on_step, bar) -> None:
    """Step ``loop`` until the stop rule, an early stop or ``steps`` ends it, calling
    ``on_step(checkpoint)`` after each step and advancing the progress ``bar``."""
    loop.steps = steps
    last = loop.history["cost"][-1] if loop.history["cost"] else np.inf
    loop.converged = loop.quiet >= run.solver.patience or _model_says_done(
        run, loop.opt_state, last
    )
    for k in range(loop.step, steps):
        if loop.converged:
            break
        value = _one_step(run, loop, k, guard)
        bar.update(1, f"cost {value:.4g}")
        if loop.stop is not None:
            break
        if on_step is not None:
            on_step(loop.checkpoint(run.problem))
