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
    solves the last step tried (each one value of the cost), and ``model_decrease``: the cost
    that the Gauss-Newton model predicted could still be gained where the last step started
    (inf before the first step)."""

    damping: jax.Array
    growth: jax.Array
    trials: jax.Array
    model_decrease: jax.Array


def lm_init(dtype) -> LMState:
    """The starting state: lam = 1e-3, nu = 2."""
    return LMState(
        jnp.asarray(1e-3, dtype),
        jnp.asarray(2.0, dtype),
        jnp.zeros((), jnp.int32),
        jnp.asarray(jnp.inf, dtype),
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


def lm_step(
    x: jax.Array, state: LMState, value, cost: Callable, residuals: Callable, max_step: float
):
    """One step from ``x`` (n,), whose cost is ``value``; ``cost(x)`` is ``sum(residuals(x)**2)``
    (computed as the caller likes). Steps fit in norm ``max_step`` (by more damping). Returns ``(x_new,
    state, grad_norm)``: ``x_new = x`` when no trial lowered the cost; ``grad_norm`` is
    ``|2 J^T r|``, the cost's gradient norm; ``state.model_decrease`` is
    :func:`model_decrease` at ``x``."""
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
        lam, nu, n, _, _ = carry
        lam, dx, predicted = solve(lam)
        new_value = cost(x + dx)
        better = jnp.isfinite(new_value) & (new_value < value)
        rho = (value - new_value) / predicted
        shrink = jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
        lam = jnp.where(better, lam * shrink, lam * nu)
        nu = jnp.where(better, 2.0, 2.0 * nu)
        return lam, nu, n + 1, better, jnp.where(better, x + dx, x)

    def again(carry):
        return ~carry[3] & (carry[2] < MAX_TRIALS)

    init = (state.damping, state.growth, jnp.zeros((), jnp.int32), jnp.asarray(False), x)
    lam, nu, n, _, x_new = jax.lax.while_loop(again, trial, init)
    return x_new, LMState(lam, nu, n, model_decrease(r, J)), jnp.linalg.norm(2.0 * g)
