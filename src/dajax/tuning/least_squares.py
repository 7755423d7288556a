"""Levenberg-Marquardt on a sum of squares: the step behind [`LevenbergMarquardt`][dajax.LevenbergMarquardt].

The cost is ``f(x) = sum(r(x)**2)``. A step needs the residuals' Jacobian ``J`` (m, n) at
``x``, by forward mode (one ``jax.jvp`` per parameter, vmapped), solves the damped
Gauss-Newton system ``(J^T J + lam D) dx = -J^T r`` with Marquardt's scaling
``D = diag(J^T J)`` and tries ``x + dx``. With a bound ``max_step`` on ``|dx|``, the damping
is raised until the step fits, rather than the step cut. A trial that lowers ``f`` is taken
and ``lam`` shrinks (Nielsen's rule, by the ratio of actual to predicted decrease); one that
does not grows ``lam`` and is solved again, up to ``MAX_TRIALS`` times, without a new
Jacobian.

Linearising at the trial. Given ``joint(x) -> (r, (value, extra))``, the residuals and the
cost from one pass (one rollout), a step's first trial is evaluated with its Jacobian: the
forward-mode pass computes the value on the way. When the trial is taken, as it nearly always
is, the next step starts from that linearisation and computes none of its own, so a step
costs one Jacobian pass rather than a Jacobian and a value. A step linearises its trial only
when the last step took its first trial (the first step of a run, or one after a rejection,
may be rejected again, and a wasted Jacobian costs several values), and not when the model
says the run is done (``model_rtol``, below: the run stops after this step). The points
visited are the same either way, to rounding: a linearised trial's value comes from the
caller's ``joint``, which may round differently from ``cost``.

Each step also reports what the Gauss-Newton model says is left to gain at ``x``: the
decrease ``|P r|**2`` of the undamped step, with ``P`` the projection onto the Jacobian's
columns. Near a minimum it is the cost still to gain to first order, so a caller may stop
once it is small next to the cost (``tune``'s ``model_rtol``).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

#: Damped solves tried per step before the step gives up (the point then stays put).
MAX_TRIALS = 10


class LMState(NamedTuple):
    """``damping`` lam and its ``growth`` factor nu (scalars), ``trials``: how many damped
    solves the last step tried (each one value of the cost, the first maybe with its
    Jacobian), ``model_decrease``: the cost
    that the Gauss-Newton model predicted could still be gained where the last step started
    (inf before the first step), and ``evaluations``: the values and Jacobians it computed
    (a Jacobian pass that gave the value too counted once).

    At the point the step reached: the cost's ``value`` and ``extra`` (the caller's pytree,
    e.g. the objective's aux), which the next step starts from instead of computing them
    again (``known``: false before the first step); and, when ``linear``, the Gauss-Newton
    model there, ``gram`` ``J^T J`` (n, n), ``gradient`` ``J^T r`` (n,) and its
    ``decrease`` (``model_decrease``), so that the next step needs no Jacobian (the
    value and extra then come from the same pass)."""

    damping: jax.Array
    growth: jax.Array
    trials: jax.Array
    model_decrease: jax.Array
    evaluations: jax.Array
    value: jax.Array
    extra: object
    known: jax.Array
    gram: jax.Array
    gradient: jax.Array
    decrease: jax.Array
    linear: jax.Array


def lm_init(dtype, n: int, extra=None, value_dtype=None) -> LMState:
    """The starting state for ``n`` parameters: lam = 1e-3, nu = 2; ``extra``: a pytree
    shaped as what ``cost`` returns beside its value (its values are not used), and
    ``value_dtype`` the value's (default ``dtype``)."""
    inf = jnp.asarray(jnp.inf, dtype)
    return LMState(
        jnp.asarray(1e-3, dtype),
        jnp.asarray(2.0, dtype),
        jnp.zeros((), jnp.int32),
        inf,
        jnp.zeros((), jnp.int32),
        jnp.asarray(jnp.inf, dtype if value_dtype is None else value_dtype),
        {} if extra is None else extra,
        jnp.asarray(False),
        jnp.zeros((n, n), dtype),
        jnp.zeros((n,), dtype),
        inf,
        jnp.asarray(False),
    )


def residuals_and_jacobian(residuals: Callable, x: jax.Array):
    """``r(x)`` (m,) and its Jacobian (m, n) by forward mode, one tangent per parameter."""
    basis = jnp.eye(x.shape[0], dtype=x.dtype)
    r, columns = jax.vmap(lambda t: jax.jvp(residuals, (x,), (t,)), out_axes=(None, 0))(basis)
    return r, columns.T


def _jacobian_with_aux(joint: Callable, x: jax.Array):
    """``(r, J, aux)`` of ``joint(x) -> (r, aux)`` by forward mode: aux comes from the same
    pass and is not differentiated."""
    basis = jnp.eye(x.shape[0], dtype=x.dtype)

    def along(t):
        return jax.jvp(joint, (x,), (t,), has_aux=True)

    r, columns, aux = jax.vmap(along, out_axes=(None, 0, None))(basis)
    return r, columns.T, aux


def model_decrease(gram: jax.Array, gradient: jax.Array) -> jax.Array:
    """``|P r|**2`` from the Gauss-Newton model's ``gram`` ``J^T J`` (n, n) and ``gradient``
    ``J^T r`` (n,): how much the undamped Gauss-Newton step lowers the model ``|r + J dx|**2``
    (``P``: projection onto the columns of ``J``). It is ``g^T (J^T J)^+ g``, by an
    eigendecomposition of the gram scaled to a unit diagonal (the scaling that the damping
    uses), whose eigenvalues below ``10 n eps`` of the largest count as zero: a direction the
    residuals do not resolve gains nothing. (From the n x n model, not from ``J`` (m, n):
    a QR factorisation of the 54,000 x 12 Jacobian took about 7 ms, a fifth of a rollout.)"""
    d = jnp.sqrt(jnp.diag(gram))
    d = jnp.where(d > 0, d, 1.0)
    w, v = jnp.linalg.eigh(gram / d[:, None] / d[None, :])
    floor = 10 * gram.shape[0] * jnp.finfo(gram.dtype).eps * jnp.max(w)
    along = v.T @ (gradient / d)
    return jnp.sum(jnp.where(w > floor, along**2 / jnp.where(w > floor, w, 1.0), 0.0))


class _Model(NamedTuple):
    """The cost and its Gauss-Newton model at a point (see ``LMState``)."""

    value: jax.Array
    extra: object
    gram: jax.Array
    gradient: jax.Array
    decrease: jax.Array


def _damped_step(model: _Model, lam, max_step):
    """``(lam, dx, predicted decrease)``: the step for damping lam, or for the least larger
    damping (by doublings) whose step fits in ``max_step``: an LM step within the ball, not
    a truncated one."""
    A, g = model.gram, model.gradient
    d = jnp.diag(A)
    scaling = jnp.maximum(d, 1e-12 * jnp.max(d))  # (floored: a gain that does not matter)

    def damped(lam):
        return jnp.linalg.solve(A + lam * jnp.diag(scaling), -g)

    def too_long(lam_dx):
        return jnp.linalg.norm(lam_dx[1]) > max_step

    def double(lam_dx):
        return 2.0 * lam_dx[0], damped(2.0 * lam_dx[0])

    lam, dx = jax.lax.while_loop(too_long, double, (lam, damped(lam)))
    return lam, dx, -(2.0 * g @ dx + dx @ A @ dx)


def _evaluators(state: LMState, cost, residuals, joint) -> tuple[Callable, Callable]:
    """``(linearised, valued)``: a point's cost with its Gauss-Newton model (a Jacobian
    pass), and its cost alone, each as a ``_Model``."""

    def linearised(y) -> _Model:
        if joint is None:  # (only at x: the value from state when known)
            r, J = residuals_and_jacobian(residuals, y)
            value, extra = jax.lax.cond(
                state.known, lambda: (state.value, state.extra), lambda: cost(y)
            )  # fmt: skip
        else:
            r, J, (value, extra) = _jacobian_with_aux(joint, y)
        dtype = state.gram.dtype  # (the parameters', whatever the residuals' dtype)
        J, r = J.astype(dtype), r.astype(dtype)
        value = jnp.asarray(value, state.value.dtype)
        gram, gradient = J.T @ J, J.T @ r
        return _Model(value, extra, gram, gradient, model_decrease(gram, gradient))

    def valued(y) -> _Model:
        none = jnp.zeros_like(state.gram), jnp.zeros_like(state.gradient)  # (no model here)
        return _Model(*cost(y), *none, jnp.full_like(state.decrease, jnp.inf))

    return linearised, valued


def _where(c, a, b):
    return jax.tree.map(lambda u, v: jnp.where(c, u, v), a, b)


def _trial(carry, *, x, state, max_step, model_rtol, speculative, linearised, valued):
    """One pass of a step's loop: without a model yet, linearise ``x``; else solve the
    damped system for the current damping and try the point, adapting the damping."""
    lam, nu, trials, _, ready, base, reached = carry
    lam_fit, dx, predicted = jax.lax.cond(
        ready,
        lambda: _damped_step(base, lam, max_step),
        lambda: (lam, jnp.zeros_like(x), jnp.ones_like(lam)),
    )
    done = base.decrease <= model_rtol * jnp.abs(base.value)
    # (whether this trial is linearised too: see the module's text)
    first = ready & (trials == 0) & (state.trials == 1)
    speculate = first & ~done & speculative
    y = jnp.where(ready, x + dx, x)
    out = jax.lax.cond(~ready | speculate, linearised, valued, y)
    # The first pass without a model: it is x's (keeping a value known already).
    at_x = out._replace(
        value=jnp.where(state.known, state.value, out.value),
        extra=_where(state.known, state.extra, out.extra),
    )
    new_base = _where(ready, base, at_x)
    # A trial: taken if it lowers the cost.
    better = ready & jnp.isfinite(out.value) & (out.value < base.value)
    rho = (base.value - out.value) / predicted
    shrink = jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
    new_lam = jnp.where(ready, jnp.where(better, lam_fit * shrink, lam_fit * nu), lam)
    new_nu = jnp.where(ready, jnp.where(better, 2.0, 2.0 * nu), nu)
    # (if no trial is taken, x's model is not kept: ``linear`` also says that the value
    # came from the model's pass, and at_x's may not have)
    reached = _where(ready, reached, (x, at_x, False))
    reached = _where(better, (x + dx, out, speculate), reached)
    return new_lam, new_nu, trials + ready, better, jnp.asarray(True), new_base, reached


def lm_step(
    x: jax.Array,
    state: LMState,
    cost: Callable,
    residuals: Callable,
    max_step: float,
    joint: Callable | None = None,
    model_rtol=0.0,
    may_linearise=True,
):
    """One step from ``x`` (n,). ``cost(x)`` returns ``(value, extra)``, its value being
    ``sum(residuals(x)**2)`` (computed as the caller likes); it is called at ``x`` only when
    ``state`` does not already hold them (the first step). ``joint(x)``, if given, returns
    ``(residuals(x), cost(x))`` from one pass, and lets a step linearise its first trial
    (see the module's text); ``model_rtol``: the caller's stopping rule, so that the step
    that ends the run does not, and ``may_linearise`` false (a bool) for a step known to be
    the last. Steps fit in norm ``max_step`` (by more damping). Returns
    ``(x_new, state, grad_norm, value, extra)``: ``x_new = x`` when no trial lowered the
    cost; ``grad_norm`` is ``|2 J^T r|``, the cost's gradient norm, and ``value``, ``extra``
    and ``state.model_decrease`` (``model_decrease``) are at ``x``; ``state`` holds the
    value and extra at ``x_new``, and its model there when the step's taken trial was
    linearised. (Under ``jax.vmap`` the loop's ``cond`` becomes a select, and every trial
    would compute a Jacobian: vmap the whole tuner's objective instead, not this step.)

    The Jacobian has one call site in the compiled program: a loop whose first pass, when
    ``state`` holds no model, linearises ``x``, and whose later passes are the trials."""

    linearised, valued = _evaluators(state, cost, residuals, joint)
    held = _Model(state.value, state.extra, state.gram, state.gradient, state.decrease)
    body = partial(
        _trial, x=x, state=state, max_step=max_step, model_rtol=model_rtol,
        speculative=may_linearise & (joint is not None), linearised=linearised, valued=valued,
    )  # fmt: skip

    def again(carry):
        return ~carry[3] & (carry[2] < MAX_TRIALS)

    start = (x, held, state.linear)
    carry = (state.damping, state.growth, jnp.zeros((), jnp.int32), jnp.asarray(False),
             state.linear, held, start)  # fmt: skip
    lam, nu, trials, _, _, base, (x_new, model, linear) = jax.lax.while_loop(again, body, carry)
    at_x = 1 + (joint is None) * (~state.known).astype(jnp.int32)  # (Jacobian, and value?)
    spent = jnp.where(state.linear, 0, at_x) + trials
    new_state = LMState(
        lam, nu, trials, base.decrease, spent, model.value, model.extra, jnp.asarray(True),
        model.gram, model.gradient, model.decrease, linear,
    )  # fmt: skip
    return x_new, new_state, jnp.linalg.norm(2.0 * base.gradient), base.value, base.extra
