"""The compiled steps of [`tune`][dajax.tune], on log-gains (so that gains stay positive): an
optax step, a Levenberg-Marquardt step, and the objective's value; each guarded, so that a
non-finite cost, gradient or step leaves the point where it was."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import optax
from jax.flatten_util import ravel_pytree

from ..core._pytree import combine
from ..model.gains import Gains
from .least_squares import lm_step


def log_gains(gains: Gains) -> Gains:
    return jax.tree.map(jnp.log, gains)


def exp_gains(log_gains: Gains) -> Gains:
    return jax.tree.map(jnp.exp, log_gains)


def value_and_aux(objective, gains):
    """``(value, aux dict)`` of an objective returning a scalar or ``(scalar, aux)``; an aux
    that is not a dict of scalars is not recorded."""
    return scalar_aux(objective(gains))


def scalar_aux(out):
    """``(value, aux dict of its scalars)`` of a scalar or a ``(scalar, aux)`` pair."""
    value, aux = out if isinstance(out, tuple) else (out, {})
    if not isinstance(aux, dict):
        aux = {}
    return value, {k: v for k, v in aux.items() if jnp.shape(v) == ()}


def kept_if(ok, new, old):
    """``new`` where ``ok`` (a scalar bool), else ``old``, leaf by leaf: a guarded step."""
    return jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, old)


def all_finite(tree) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)]))


@partial(jax.jit, static_argnames=("static", "tx", "needs_value_fn"))
def optax_tune_step(params, opt_state, arrays, *, static, tx, needs_value_fn):
    """One guarded optimiser step on log-gains of the objective ``combine(arrays, static)``."""
    objective = combine(arrays, static)

    def f(p):
        return value_and_aux(objective, exp_gains(p))

    (value, aux), grad = jax.value_and_grad(f, has_aux=True)(params)
    finite = jnp.isfinite(value) & all_finite(grad)
    grad = jax.tree.map(lambda g: jnp.where(finite, g, 0.0), grad)
    extra = {}
    if needs_value_fn:
        extra = dict(value=value, grad=grad, value_fn=lambda p: f(p)[0])
    updates, new_state = tx.update(grad, opt_state, params, **extra)
    new_params = optax.apply_updates(params, updates)
    new_gains = exp_gains(new_params)
    positive = jnp.all(jnp.stack([jnp.all(g > 0) for g in jax.tree_util.tree_leaves(new_gains)]))
    ok = finite & all_finite(new_gains) & positive
    new_params, new_state = kept_if(ok, (new_params, new_state), (params, opt_state))
    return new_params, new_state, value, aux, optax.tree.norm(grad), ok


@partial(jax.jit, static_argnames=("static", "max_step"))
def lm_tune_step(params, state, arrays, model_rtol, last, *, static, max_step):
    """One guarded Levenberg-Marquardt step (see ``dajax.tuning.least_squares``) on log-gains of
    the objective ``combine(arrays, static)``, which has ``residuals(gains)``, and maybe
    ``residuals_and_value(gains)`` (both from one pass). ``last``: the run's last step, which
    does not linearise its trial."""
    objective = combine(arrays, static)
    x, unravel = ravel_pytree(params)

    def cost(y):
        return value_and_aux(objective, exp_gains(unravel(y)))

    def residuals(y):
        return objective.residuals(exp_gains(unravel(y)))

    joint = None
    if callable(getattr(objective, "residuals_and_value", None)):

        def joint(y):  # (its aux filtered as the objective's own)
            r, out = objective.residuals_and_value(exp_gains(unravel(y)))
            value, aux = scalar_aux(out)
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
    ok = jnp.isfinite(value) & jnp.isfinite(gnorm) & all_finite(exp_gains(new_params))
    spent = new_state.evaluations  # (what the step computed, kept or not)
    new_params, new_state = kept_if(ok, (new_params, new_state), (params, state))
    return new_params, new_state._replace(evaluations=spent), value, aux, gnorm, ok


@partial(jax.jit, static_argnames=("static",))
def tune_value(params, arrays, *, static):
    return value_and_aux(combine(arrays, static), exp_gains(params))
