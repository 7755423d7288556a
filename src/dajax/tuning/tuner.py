"""Gain tuning: minimise any objective of the gains with optax, on log-gains (so that gains stay
positive), one compiled step reused across calls."""

from __future__ import annotations

from collections.abc import Callable
from functools import cache, partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree

from ..core._progress import Progress
from ..core._pytree import bind_static, combine, partition
from ..core._validate import check_number
from ..core.jobs import replicated
from ..core.storage import StoredTree, fingerprint
from ..model.gains import Gains, check_gain_set
from .certificates import Certificate
from .costs import TERMS
from .least_squares import lm_init, lm_step

#: The optimisers :func:`tune` knows by name (any optax transformation works too): "auto"
#: (the default) picks "lm" or "lbfgs" for the problem (see :func:`tune`).
OPTIMIZERS = ("auto", "lbfgs", "adam", "lm")
#: History columns besides the objective's own terms: first "cost", last these two.
BOOKKEEPING = ("grad_norm", "evaluations")
_GAIN_NAMES = ("K_pb", "K_db", "K_pf", "K_df")


class TuneResult(NamedTuple):
    """Outcome of :func:`tune`.

    gains: the best gains found. history: per step, "cost", each term the objective returns
    in its aux dict (for :func:`~dajax.objective`, every cost term), "grad_norm" and
    "evaluations" (cumulative evaluations: value-and-grads, line searches included; for
    "lm" the cost's values and Jacobians, a Jacobian counted once, with the value its pass
    may give), as 1-D
    NumPy arrays; row 0 is the start. initial_cost, final_cost: floats (``inf`` if no finite
    cost was met). converged: whether the stopping test was met. message: what happened, in
    words. skipped: steps whose cost, gradient or new gains were not finite (the run stops at
    the first, which changes nothing and would repeat). start_diverged, diverged: whether
    ``init_gains`` and the returned gains diverge, when the objective reports a
    ``"divergence"`` term (the fraction of the horizon lost); None when it does not.
    optimizer: the optimiser that ran ("lbfgs", "adam", "lm"; "custom" for an optax
    transformation), which "auto" names. certificate: the stability
    :class:`~dajax.Certificate` of the returned gains, for an objective that has
    ``certify(gains)`` (:func:`~dajax.objective`'s and :func:`~dajax.robust_objective`'s);
    None for others, or with ``certify=False``. shortened: steps that ``require_stable``
    halved to keep the margin.
    """

    gains: Gains
    history: dict
    initial_cost: float
    final_cost: float
    converged: bool
    message: str
    skipped: int = 0
    start_diverged: bool | None = None
    diverged: bool | None = None
    optimizer: str = ""
    certificate: Certificate | None = None
    shortened: int = 0


class TuneCheckpoint(NamedTuple):
    """Everything :func:`tune` needs to continue: steps done, log-gains, optimiser state,
    history (lists), the best log-gains and cost so far, the stopping counters, the
    fingerprint of the problem it belongs to (None: unchecked), and the steps halved to keep
    a stability margin. ``save_checkpoint`` and
    ``load_checkpoint`` (:mod:`dajax.core.storage`) write and read it as ``.npz`` + JSON; a loaded one
    holds its optimiser state as a :class:`~dajax.core.storage.StoredTree` until ``tune`` resumes."""

    step: int
    params: Gains
    opt_state: object
    history: dict
    best_params: Gains
    best_cost: float
    quiet: int
    skipped: int
    problem: str | None = None
    shortened: int = 0

    def to_arrays(self) -> tuple[dict, dict]:
        opt = self.opt_state
        opt = opt if isinstance(opt, StoredTree) else StoredTree.of(opt)
        arrays = {f"opt_state/{i}": leaf for i, leaf in enumerate(opt.leaves)}
        for which in ("params", "best_params"):
            for name in _GAIN_NAMES:
                arrays[f"{which}/{name}"] = np.asarray(getattr(getattr(self, which), name))
        meta = {
            "step": int(self.step),
            "history": {k: [float(v) for v in vs] for k, vs in self.history.items()},
            "history_order": list(self.history),
            "best_cost": float(self.best_cost),
            "quiet": int(self.quiet),
            "skipped": int(self.skipped),
            "problem": self.problem,
            "shortened": int(self.shortened),
            "opt_state_treedef": opt.treedef,
        }
        return arrays, meta

    @classmethod
    def from_arrays(cls, arrays: dict, meta: dict) -> TuneCheckpoint:
        def gains(which):
            shapes = [arrays[f"{which}/{n}"].shape for n in _GAIN_NAMES]
            if shapes != [(3,)] * 4:
                raise ValueError(f"{which} must be four (3,) arrays, got shapes {shapes}")
            # log-gains: any finite reals (a Gains built directly would require > 0)
            return jax.tree.unflatten(
                _gains_treedef(), [arrays[f"{which}/{n}"] for n in _GAIN_NAMES]
            )

        n_opt = sum(k.startswith("opt_state/") for k in arrays)
        history = {k: list(meta["history"][k]) for k in meta["history_order"]}
        lengths = {len(v) for v in history.values()}
        if len(lengths) > 1:
            raise ValueError(f"history columns differ in length: {sorted(lengths)}")
        return cls(
            step=_int(meta["step"], "step"),
            params=gains("params"),
            opt_state=StoredTree(
                str(meta["opt_state_treedef"]),
                tuple(arrays[f"opt_state/{i}"] for i in range(n_opt)),
            ),
            history=history,
            best_params=gains("best_params"),
            best_cost=float(meta["best_cost"]),
            quiet=_int(meta["quiet"], "quiet"),
            skipped=_int(meta["skipped"], "skipped"),
            problem=meta["problem"],
            shortened=_int(meta.get("shortened", 0), "shortened"),
        )


@cache
def _gains_treedef():
    # (on first use, not at import: a Gains holds JAX arrays, and making one starts JAX's
    # backend, which must wait for a multi-process job's jax.distributed.initialize)
    return jax.tree.structure(Gains(*(np.ones(3),) * 4))


def _int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    return value


def _log_gains(gains: Gains) -> Gains:
    return jax.tree.map(jnp.log, gains)


def _exp_gains(log_gains: Gains) -> Gains:
    return jax.tree.map(jnp.exp, log_gains)


@cache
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
    if name_or_tx == "lm":
        return None, False  # (not an optax transformation: see least_squares)
    raise AssertionError(name_or_tx)  # tune checked it


def _value_and_aux(objective, gains):
    """``(value, aux dict)`` of an objective returning a scalar or ``(scalar, aux)``; an aux
    that is not a dict of scalars is not recorded."""
    return _scalar_aux(objective(gains))


def _scalar_aux(out):
    """``(value, aux dict of its scalars)`` of a scalar or a ``(scalar, aux)`` pair."""
    value, aux = out if isinstance(out, tuple) else (out, {})
    if not isinstance(aux, dict):
        aux = {}
    return value, {k: v for k, v in aux.items() if jnp.shape(v) == ()}


def _kept_if(ok, new, old):
    """``new`` where ``ok`` (a scalar bool), else ``old``, leaf by leaf: a guarded step."""
    return jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, old)


def _all_finite(tree) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)]))


@partial(jax.jit, static_argnames=("static", "tx", "needs_value_fn"))
def _tune_step(params, opt_state, arrays, *, static, tx, needs_value_fn):
    """One guarded optimiser step on log-gains of the objective ``combine(arrays, static)``."""
    objective = combine(arrays, static)

    def f(p):
        return _value_and_aux(objective, _exp_gains(p))

    (value, aux), grad = jax.value_and_grad(f, has_aux=True)(params)
    finite = jnp.isfinite(value) & _all_finite(grad)
    grad = jax.tree.map(lambda g: jnp.where(finite, g, 0.0), grad)
    extra = {}
    if needs_value_fn:
        extra = dict(value=value, grad=grad, value_fn=lambda p: f(p)[0])
    updates, new_state = tx.update(grad, opt_state, params, **extra)
    new_params = optax.apply_updates(params, updates)
    new_gains = _exp_gains(new_params)
    positive = jnp.all(jnp.stack([jnp.all(g > 0) for g in jax.tree_util.tree_leaves(new_gains)]))
    ok = finite & _all_finite(new_gains) & positive
    new_params, new_state = _kept_if(ok, (new_params, new_state), (params, opt_state))
    return new_params, new_state, value, aux, optax.tree.norm(grad), ok


@partial(jax.jit, static_argnames=("static", "max_step"))
def _lm_tune_step(params, state, arrays, model_rtol, last, *, static, max_step):
    """One guarded Levenberg-Marquardt step (see :mod:`dajax.tuning.least_squares`) on log-gains of
    the objective ``combine(arrays, static)``, which has ``residuals(gains)``, and maybe
    ``residuals_and_value(gains)`` (both from one pass). ``last``: the run's last step, which
    does not linearise its trial."""
    objective = combine(arrays, static)
    x, unravel = ravel_pytree(params)

    def cost(y):
        return _value_and_aux(objective, _exp_gains(unravel(y)))

    def residuals(y):
        return objective.residuals(_exp_gains(unravel(y)))

    joint = None
    if callable(getattr(objective, "residuals_and_value", None)):

        def joint(y):  # (its aux filtered as the objective's own)
            r, out = objective.residuals_and_value(_exp_gains(unravel(y)))
            value, aux = _scalar_aux(out)
            if jax.tree.structure(aux) != jax.tree.structure(state.extra):
                raise ValueError(
                    "the objective's residuals_and_value must return the aux terms that calling "
                    f"it does: it gave {sorted(aux)}, the objective {sorted(state.extra)}"
                )
            return r, (value, aux)

    x_new, new_state, gnorm, value, aux = lm_step(
        x, state, cost, residuals, max_step, joint, model_rtol, ~last
    )
    new_params = unravel(x_new)
    ok = jnp.isfinite(value) & jnp.isfinite(gnorm) & _all_finite(_exp_gains(new_params))
    spent = new_state.evaluations  # (what the step computed, kept or not)
    new_params, new_state = _kept_if(ok, (new_params, new_state), (params, state))
    return new_params, new_state._replace(evaluations=spent), value, aux, gnorm, ok


@partial(jax.jit, static_argnames=("static",))
def _tune_value(params, arrays, *, static):
    return _value_and_aux(combine(arrays, static), _exp_gains(params))


def _auto(objective, start, arrays, value_at) -> tuple[str, str, tuple | None]:
    """The optimiser "auto" picks, and why: "lm" for an objective with residuals whose start
    has a finite cost and does not diverge (Levenberg-Marquardt reached every problem of the
    README's comparison with the least work), else "lbfgs" (which escapes a diverging start,
    and needs only a gradient). Third: the start's ``(value, aux)`` if it was computed."""
    if not getattr(objective, "has_residuals", callable(getattr(objective, "residuals", None))):
        return "lbfgs", "the objective has no residuals", None
    value, aux = value_at(start, arrays)
    if not np.isfinite(float(value)):
        return "lbfgs", "the start's cost is not finite", (value, aux)
    if float(aux.get("divergence", 0.0)) > 0:
        return "lbfgs", "the start diverges", (value, aux)
    return "lm", "the objective has residuals and the start does not diverge", (value, aux)


def _aux_names(aux: dict) -> tuple[str, ...]:
    """The names of the aux terms ``aux``, in :data:`~dajax.TERMS` order, then sorted."""
    known = [k for k in TERMS if k in aux]
    return (*known, *sorted(k for k in aux if k not in TERMS))


def tune(
    objective: Callable,
    init_gains: Gains,
    *,
    optimizer="auto",
    steps: int = 50,
    learning_rate: float = 0.05,
    max_step: float | None = None,
    rtol: float = 1e-5,
    patience: int = 3,
    model_rtol: float = 3e-3,
    progress: bool | str = False,
    on_step: Callable | None = None,
    resume: TuneCheckpoint | None = None,
    certify: bool = True,
    require_stable: float | None = None,
) -> TuneResult:
    """Minimise ``objective(gains)`` over the 12 gains from ``init_gains``.

    ``objective``: any differentiable JAX function of a :class:`~dajax.Gains`, returning a
    scalar or ``(scalar, aux)``; an aux dict's scalar entries are recorded in the history, and
    a ``"divergence"`` entry (fraction of the horizon lost) is reported in the result. Build the
    standard one with :func:`~dajax.objective`, the robust one with
    :func:`~dajax.robust_objective`. A pytree objective (those two) is traced by its arrays,
    so the compiled step is reused for equal structure; any other callable is compiled per
    object, and one with a part that cannot be hashed per call. An ``objective.fingerprint``
    string, if present, is stored in the checkpoints, and
    ``resume`` refuses a checkpoint of another problem. An objective whose
    ``splits_over_devices`` is true (the robust one, with several devices) starts from gains
    placed on every device (:func:`~dajax.core.jobs.replicated`), so its step compiles once.

    optimizer: "auto" (default: "lm" when the objective has ``residuals`` and the start does
    not diverge, else "lbfgs"; ``TuneResult.optimizer`` and the message say which), "lbfgs"
    (optax.lbfgs with its zoom line search), "adam", "lm" (Levenberg-Marquardt on the
    objective's ``residuals(gains)``, with a forward-mode Jacobian in the 12 log-gains:
    :mod:`dajax.tuning.least_squares`; an objective that also has ``residuals_and_value(gains) ->
    (residuals, (value, aux))`` from one pass, as :func:`~dajax.objective`'s, lets a step
    value its trial in its Jacobian's pass), or any optax transformation. The step
    in log-gains is clipped to ``max_step`` (global norm; default None: 1.0, and for "lm"
    no bound, since its damping already sizes its steps and a Gauss-Newton step bounded to 1
    measured 2-5x slower; given, an "lm" step is the damped one that fits in the ball). A
    non-finite cost or gradient, or a step to non-finite gains, never reaches the optimiser:
    the run stops there (the step is deterministic, so it would only repeat) and returns the
    best gains met, which are always finite and > 0. Stops after ``steps`` steps or once the
    cost improved by less than ``rtol`` (relative) for ``patience`` steps in a row; "lm" also
    stops once its Gauss-Newton model predicts that less than ``model_rtol`` of the cost
    (relative) is left to gain (:func:`~dajax.tuning.least_squares.model_decrease`; default 0.3 %:
    on the README's eight problems it ended within 0.17 % of the flat rule's cost; 0 turns
    it off).
    ``on_step(checkpoint)`` receives a :class:`TuneCheckpoint` after every step; passing one
    back as ``resume`` continues the run exactly where it stopped. ``progress``: a bar on
    stderr (True, or its label).

    certify: give the returned gains' stability certificate (``TuneResult.certificate``) when
    the objective has ``certify(gains)``. require_stable: a margin (the certificate's least
    damping ratio, in [0, 1)) that every step must keep: a step to gains certified below it
    is halved, up to :data:`HALVINGS` times, and if none keeps the margin the run stops
    there; the start must have it. Needs an objective with ``certify``. Bad arguments raise
    ``ValueError``.
    """
    if not callable(objective):
        raise ValueError(f"objective must be a callable objective(gains), got {objective!r}")
    check_gain_set(init_gains, "init_gains", "tune the sets of a batch one at a time")
    # (>= 1, as the command line's --steps: to score gains without tuning, call the objective)
    steps = check_number("steps", steps, low=1, strict=False, integer=True)
    if not callable(learning_rate):  # (an optax schedule is fine too)
        learning_rate = check_number("learning_rate", learning_rate, low=0, strict=True)
    if max_step is not None:
        max_step = check_number("max_step", max_step, low=0, strict=True)
    rtol = check_number("rtol", rtol, low=0, strict=False)
    patience = check_number("patience", patience, low=1, strict=False, integer=True)
    model_rtol = check_number("model_rtol", model_rtol, low=0, strict=False)
    if not (isinstance(optimizer, optax.GradientTransformation) or optimizer in OPTIMIZERS):
        raise ValueError(
            f"unknown optimizer {optimizer!r}; valid: {', '.join(OPTIMIZERS)} "
            "or an optax.GradientTransformation"
        )
    certifier = getattr(objective, "certify", None)
    if require_stable is not None:
        # (a float whatever its type: the run's fingerprint spells it)
        require_stable = float(check_number("require_stable", require_stable, low=0, strict=False))
        if require_stable >= 1:
            raise ValueError(f"require_stable is a damping ratio below 1, got {require_stable}")
        if not callable(certifier):
            raise ValueError(
                "require_stable needs an objective with certify(gains) (dajax.objective's and "
                f"dajax.robust_objective's have one); got {type(objective).__name__}"
            )
        first = certifier(init_gains)
        if not first.keeps(require_stable):
            raise ValueError(
                f"require_stable={require_stable:g}, but init_gains' margin is "
                f"{first.margin:+.3f}: start from gains certified with at least that margin "
                "(dajax.certify), or ask for less"
            )
    arrays, static = partition(objective)
    start = _log_gains(init_gains)
    chosen = at_start = None  # (why "auto" chose, for the message; the start's value, aux)
    value_at = bind_static(_tune_value, static)
    if optimizer == "auto":
        optimizer, chosen, at_start = _auto(objective, start, arrays, value_at)
    if max_step is None:
        max_step = np.inf if optimizer == "lm" else 1.0
    tx, needs_value_fn = _optimizer(optimizer, learning_rate, max_step)
    if optimizer == "lm" and not callable(getattr(objective, "residuals", None)):
        raise ValueError(
            'optimizer="lm" needs an objective with residuals(gains) -> vector whose sum of '
            "squares is its value (dajax.objective has them; a custom cost= needs residuals=)"
        )
    # (one trace of the objective, which value_at's jit keeps: the names, LM's state and the
    # values computed below all read it, so the objective is traced once, not once for each)
    shapes = jax.eval_shape(value_at, start, arrays)
    names = ("cost", *_aux_names(shapes[1]), *BOOKKEEPING)
    own = getattr(objective, "fingerprint", None)
    problem = None
    if own is not None:
        # (a margin to keep changes the run's path: a checkpoint without one is another's)
        kept = () if require_stable is None else (f"require_stable={require_stable!r}",)
        problem = fingerprint(
            str(own), optimizer if isinstance(optimizer, str) else "custom", *kept
        )

    if tx is None:
        lm_step = bind_static(_lm_tune_step, static, max_step=max_step)

        def step_fn(params, opt_state, last):
            return lm_step(params, opt_state, arrays, model_rtol, last)
    else:
        optax_step = bind_static(_tune_step, static, tx=tx, needs_value_fn=needs_value_fn)

        def step_fn(params, opt_state, last):
            return optax_step(params, opt_state, arrays)

    def scored(value, aux):
        """(value, fraction of the horizon lost, or None if the objective reports none)."""
        return float(value), (float(aux["divergence"]) if "divergence" in aux else None)

    def evaluate(params):
        return scored(*value_at(params, arrays))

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
    if resume is None:
        resume = TuneCheckpoint(
            0, start, fresh_state, {k: [] for k in names}, start, np.inf, 0, 0, problem
        )
    ck = _checked_resume(resume, problem, fresh_state, names)
    params, opt_state, history = ck.params, ck.opt_state, {k: list(ck.history[k]) for k in names}
    best_params, best_cost, quiet, skipped = ck.best_params, ck.best_cost, ck.quiet, ck.skipped
    evaluations = history["evaluations"][-1] if history["evaluations"] else 0
    if tx is None and ck.step == 0:
        # (LM's first step starts from the objective's own value at the start, the one "auto"
        # computed if it ran, counted here)
        value, aux = at_start or value_at(start, arrays)
        opt_state = opt_state._replace(value=value, extra=aux, known=jnp.asarray(True))
        evaluations += 1
    if getattr(objective, "splits_over_devices", False):
        # (its step returns them on every device: placed so from the start, it compiles once)
        params, opt_state = replicated((params, opt_state), beside=arrays)

    def flat(prev, value) -> bool:
        """The flat-cost rule's test of one step: the cost changed by at most rtol."""
        return abs(prev - value) <= rtol * abs(value)

    def model_says_done(state, value) -> bool:
        """LM's Gauss-Newton model predicts less than model_rtol of the cost left to gain."""
        left = float(state.model_decrease) if tx is None else np.inf
        return bool(np.isfinite(left) and left <= model_rtol * abs(value))

    last = history["cost"][-1] if history["cost"] else np.inf
    converged = quiet >= patience or model_says_done(opt_state, last)
    stop = None  # why the run stopped early, if it did
    shortened = ck.shortened  # steps halved to keep require_stable's margin
    label = progress if isinstance(progress, str) else "tune"
    with Progress(steps - ck.step, label, enabled=bool(progress)) as bar:
        for k in range(ck.step, steps):
            if converged:
                break
            # (the run's last step, if it can be told before it: the steps run out, or LM's
            # value at these gains, which it holds, would make the flat rule stop here)
            last = k == steps - 1
            if tx is None and bool(opt_state.known) and history["cost"] and quiet + 1 >= patience:
                last = last or flat(history["cost"][-1], float(opt_state.value))
            new_params, new_state, value, aux, gnorm, ok = step_fn(
                params, opt_state, jnp.asarray(last)
            )
            value = float(value)
            if tx is None:
                evaluations += int(new_state.evaluations)
            else:
                evaluations += 1 + (_linesearch_steps(new_state) if needs_value_fn else 0)
            _record(history, value, aux, float(gnorm), evaluations)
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
            if require_stable is not None:
                new_params, halvings = _keeping_margin(
                    certifier, params, new_params, require_stable
                )
                if new_params is None:
                    stop = (
                        f"stopped at step {k + 1}: the optimiser's step, halved {HALVINGS} "
                        f"times, still loses the stability margin {require_stable:g}"
                    )
                    bar.update(1, f"cost {value:.4g}")
                    break
                shortened += halvings > 0
                if halvings and tx is None:  # (LM's trial value and model are not this point's)
                    new_state = new_state._replace(
                        known=jnp.asarray(False), linear=jnp.asarray(False)
                    )
            prev = history["cost"][-2] if len(history["cost"]) > 1 else np.inf
            quiet = quiet + 1 if flat(prev, value) else 0
            converged = quiet >= patience or model_says_done(new_state, value)
            params, opt_state = new_params, new_state
            bar.update(1, f"cost {value:.4g}")
            if on_step is not None:
                snapshot = {k: list(v) for k, v in history.items()}
                on_step(
                    TuneCheckpoint(
                        k + 1,
                        params,
                        opt_state,
                        snapshot,
                        best_params,
                        best_cost,
                        quiet,
                        skipped,
                        problem,
                        shortened,
                    )  # fmt: skip
                )
    # Score the last parameters too (the loop scores each step's parameters before the
    # update); LM's state holds their value and aux already, unless no step was taken or the
    # last linearised its trial (whose value then comes from the Jacobian's pass: the
    # objective's own, to rounding, is reported).
    if tx is None and bool(opt_state.known) and not bool(opt_state.linear):
        final_value, final_lost = scored(opt_state.value, opt_state.extra)
    else:
        final_value, final_lost = evaluate(params)
    if final_value <= best_cost:  # (on a tie too: best_params is then params, scored already)
        best_cost, best_params = final_value, params
    best_lost = final_lost if best_params is params else evaluate(best_params)[1]
    if "divergence" not in history:  # (the objective reports none: nothing to evaluate)
        start_lost = None
    elif history["divergence"]:
        start_lost = history["divergence"][0]
    else:
        start_lost = evaluate(start)[1]
    initial = history["cost"][0] if history["cost"] else final_value
    if stop is None and converged and quiet < patience:
        stop = (
            f"converged (the Gauss-Newton model predicts less than model_rtol={model_rtol:g} "
            "of the cost left to gain)"
        )
    if stop is None:
        stop = (
            f"converged (cost flat within rtol={rtol:g} for {patience} steps)"
            if converged
            else f"stopped after {steps} steps"
        )
    name = optimizer if isinstance(optimizer, str) else "custom"
    msg = f"{stop}; cost {initial:.4g} -> {best_cost:.4g}"
    if chosen is not None:
        msg = f"{name} (auto: {chosen}); {msg}"
    if not np.isfinite(best_cost):
        msg += "; no gains met had a finite cost, so these are the start gains"
    if shortened and require_stable is not None:
        msg += f"; {shortened} steps halved to keep the stability margin {require_stable:g}"
    if start_lost is not None and (start_lost > 0 or best_lost > 0):
        msg += "; the start gains diverge" if start_lost > 0 else "; the start gains do not diverge"
        msg += (
            f", the returned ones do too (they lose {best_lost:.0%} of the horizon)"
            if best_lost > 0
            else ", the returned ones do not"
        )
    gains = Gains(**vars(_exp_gains(best_params)))  # validated: finite and > 0
    return TuneResult(
        gains=gains,
        history={k: np.asarray(v) for k, v in history.items()},
        initial_cost=float(initial),
        final_cost=float(best_cost),
        converged=converged,
        message=msg,
        skipped=skipped,
        start_diverged=None if start_lost is None else start_lost > 0,
        diverged=None if best_lost is None else best_lost > 0,
        optimizer=name,
        certificate=certifier(gains) if certify and callable(certifier) else None,
        shortened=shortened,
    )


#: How many times :func:`tune` halves a step that loses ``require_stable``'s margin.
HALVINGS = 10


def _keeping_margin(certifier, params, new_params, margin: float):
    """``(log-gains, halvings)``: the step from ``params`` to ``new_params`` (log-gains),
    halved until its gains' certificate keeps ``margin``; ``(None, HALVINGS)`` if none
    does."""
    for halvings in range(HALVINGS + 1):
        step = 0.5**halvings
        trial = (
            new_params
            if halvings == 0
            else jax.tree.map(lambda a, b: a + step * (b - a), params, new_params)
        )
        if certifier(_exp_gains(trial)).keeps(margin):
            return trial, halvings
    return None, HALVINGS


def _checked_resume(resume, problem: str | None, fresh_state, names) -> TuneCheckpoint:
    """``resume`` with its optimiser state restored; ``ValueError`` unless it is a checkpoint
    of this problem, optimiser and history."""
    if not isinstance(resume, TuneCheckpoint):
        raise ValueError(f"resume must be a TuneCheckpoint or None, got {type(resume).__name__}")
    if resume.problem is not None and resume.problem != problem:
        raise ValueError(
            "resume: the checkpoint belongs to another problem: the objective's fingerprint "
            "differs (for dajax.objective: the system, scenario, model, weights, cost, scheme "
            "or noise key) or the optimiser does"
        )
    state = resume.opt_state
    # (LM's state grew twice on 2026-12-20, the second time with its Gauss-Newton model: its
    # checkpoints from before are refused here, and kept)
    other = (
        "resume: the checkpoint was written by another optimiser, or by an older dajax whose "
        "optimiser state had another layout"
    )
    if isinstance(state, StoredTree):
        state = state.restore(fresh_state, other)
    elif jax.tree.structure(state) != jax.tree.structure(fresh_state):
        raise ValueError(other)
    if not isinstance(resume.history, dict) or set(resume.history) != set(names):
        raise ValueError(
            f"resume: the checkpoint's history has columns {sorted(resume.history)}, this "
            f"objective's are {sorted(names)}"
        )
    # (as device arrays, like a live run's, so that the compiled step is reused as it is)
    return resume._replace(
        params=jax.tree.map(jnp.asarray, resume.params),
        opt_state=jax.tree.map(jnp.asarray, state),
        best_params=jax.tree.map(jnp.asarray, resume.best_params),
    )


def _linesearch_steps(opt_state) -> int:
    found = optax.tree_utils.tree_get(opt_state, "num_linesearch_steps", default=0)
    return int(found)


def _record(history, value, aux, gnorm, evaluations):
    history["cost"].append(value)
    for name in history:
        if name not in ("cost", *BOOKKEEPING):
            history[name].append(float(aux[name]))
    history["grad_norm"].append(gnorm)
    history["evaluations"].append(evaluations)
