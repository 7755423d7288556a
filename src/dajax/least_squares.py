"""Levenberg-Marquardt on a sum of squares: the step behind ``tune(..., optimizer="lm")``.

The cost is ``f(x) = sum(r(x)**2)``. Each step takes the residuals' Jacobian ``J`` (m, n) by
forward mode (one ``jax.jvp`` per parameter, vmapped), solves the damped Gauss-Newton system
``(J^T J + lam D) dx = -J^T r`` with Marquardt's scaling ``D = diag(J^T J)`` and tries
``x + dx``. With a bound ``max_step`` on ``|dx|``, the damping is raised until the step fits,
rather than the step cut. A trial that lowers ``f`` is taken and ``lam`` shrinks (Nielsen's
rule, by the ratio of actual to predicted decrease); one that does not grows ``lam`` and is
solved again, up to ``MAX_TRIALS`` times, without a new Jacobian.

Each step also reports what the Gauss-Newton model says is left to gain at ``x``: the
decrease ``|P r|**2`` of the undamped step, with ``P`` the projection onto the Jacobian's
columns. Near a minimum it is the cost still to gain to first order, so a caller may stop
once it is small next to the cost (``tune``'s ``model_rtol``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

#: Damped solves tried per step before the step gives up (the point then stays put).
MAX_TRIALS = 10


class LMState(NamedTuple):
    """``damping`` lam and its ``growth`` factor nu (scalars), ``trials``: how many damped
    solves the last step tried (each one value of the cost), ``model_decrease``: the cost
    that the Gauss-Newton model predicted could still be gained where the last step started
    (inf before the first step), and the cost's ``value`` and ``extra`` (the caller's pytree,
    e.g. the objective's aux) at the point the step reached, which the next step starts from
    instead of computing them again (``known``: false before the first step)."""

    damping: jax.Array
    growth: jax.Array
    trials: jax.Array
    model_decrease: jax.Array
    value: jax.Array
    extra: object
    known: jax.Array


def lm_init(dtype, extra=None, value_dtype=None) -> LMState:
    """The starting state: lam = 1e-3, nu = 2; ``extra``: a pytree shaped as what ``cost``
    returns beside its value (its values are not used), and ``value_dtype`` the value's
    (default ``dtype``)."""
    return LMState(
        jnp.asarray(1e-3, dtype),
        jnp.asarray(2.0, dtype),
        jnp.zeros((), jnp.int32),
        jnp.asarray(jnp.inf, dtype),
        jnp.asarray(jnp.inf, dtype if value_dtype is None else value_dtype),
        {} if extra is None else extra,
        jnp.asarray(False),
    )


def residuals_and_jacobian(residuals: Callable, x: jax.Array):
    """``r(x)`` (m,) and its Jacobian (m, n) by forward mode, one tangent per parameter."""
    basis = jnp.eye(x.shape[0], dtype=x.dtype)
    r, columns = jax.vmap(lambda t: jax.jvp(residuals, (x,), (t,)), out_axes=(None, 0))(basis)
    return r, columns.T


def model_decrease(r: jax.Array, J: jax.Array) -> jax.Array:
    """``|P r|**2``: how much the undamped Gauss-Newton step lowers the model ``|r + J dx|**2``
    (``P``: projection onto the columns of ``J`` (m, n), by a QR factorisation, which needs no
    solve with the possibly ill-conditioned ``J^T J``)."""
    q, _ = jnp.linalg.qr(J)
    return jnp.sum((q.T @ r) ** 2)


def lm_step(x: jax.Array, state: LMState, cost: Callable, residuals: Callable, max_step: float):
    """One step from ``x`` (n,). ``cost(x)`` returns ``(value, extra)``, its value being
    ``sum(residuals(x)**2)`` (computed as the caller likes); it is called at ``x`` only when
    ``state`` does not already hold them (the first step). Steps fit in norm ``max_step`` (by
    more damping). Returns ``(x_new, state, grad_norm, value, extra)``: ``x_new = x`` when no
    trial lowered the cost; ``grad_norm`` is ``|2 J^T r|``, the cost's gradient norm, and
    ``value``, ``extra`` and ``state.model_decrease`` (:func:`model_decrease`) are at ``x``;
    ``state`` holds the value and extra at ``x_new``."""
    value, extra = jax.lax.cond(
        state.known, lambda: (state.value, state.extra), lambda: cost(x)
    )  # fmt: skip
    r, J = residuals_and_jacobian(residuals, x)
    g = J.T @ r
    A = J.T @ J
    d = jnp.diag(A)
    scaling = jnp.maximum(d, 1e-12 * jnp.max(d))  # (floored: a gain that does not matter)

    def damped(lam):
        return jnp.linalg.solve(A + lam * jnp.diag(scaling), -g)

    def solve(lam):
        """The step for damping lam, or for the least larger damping (by doublings) whose
        step fits in ``max_step``: an LM step within the ball, not a truncated one."""

        def too_long(lam_dx):
            return jnp.linalg.norm(lam_dx[1]) > max_step

        def double(lam_dx):
            return 2.0 * lam_dx[0], damped(2.0 * lam_dx[0])

        lam, dx = jax.lax.while_loop(too_long, double, (lam, damped(lam)))
        return lam, dx, -(2.0 * g @ dx + dx @ A @ dx)  # and its predicted decrease

    def trial(carry):
        lam, nu, n, _, reached = carry
        lam, dx, predicted = solve(lam)
        new_value, new_extra = cost(x + dx)
        better = jnp.isfinite(new_value) & (new_value < value)
        rho = (value - new_value) / predicted
        shrink = jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
        lam = jnp.where(better, lam * shrink, lam * nu)
        nu = jnp.where(better, 2.0, 2.0 * nu)
        candidate = (x + dx, new_value, new_extra)
        reached = jax.tree.map(lambda a, b: jnp.where(better, a, b), candidate, reached)
        return lam, nu, n + 1, better, reached

    def again(carry):
        return ~carry[3] & (carry[2] < MAX_TRIALS)

    start = (state.damping, state.growth, jnp.zeros((), jnp.int32), jnp.asarray(False))
    lam, nu, n, _, (x_new, value_new, extra_new) = jax.lax.while_loop(
        again, trial, (*start, (x, value, extra))
    )
    new_state = LMState(
        lam, nu, n, model_decrease(r, J), value_new, extra_new, jnp.asarray(True)
    )  # fmt: skip
    return x_new, new_state, jnp.linalg.norm(2.0 * g), value, extra
