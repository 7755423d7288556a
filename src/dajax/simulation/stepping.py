"""Time stepping: the RK4 step, the scan over the steps (with optional gradient
checkpointing), and the steppers of continuous and digital control."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..model.controllers import follower_law
from ..model.dynamics import contact_wrench
from ..model.gains import Gains
from ..model.scenario import Scenario
from ..model.system import DualArm
from .plant import _controller, _plant_rates, _plant_terms, _split, _wrench
from .start_state import _start


def _rk4_step(field, t, x, dt, discard=None):
    """One classic RK4 step of ``field(t, x) -> (x', outputs)``; returns the new state and
    the outputs of the first stage (those at ``(t, x)``).

    The four stages run as a ``lax.scan`` over the Butcher tableau rather than unrolled, so
    that XLA compiles one vector field instead of four (docs/performance.md). ``discard``
    (bool scalar), when true: the caller throws the step away, so every stage is evaluated
    at ``x`` itself (the stages of a diverging closed loop reach huge angles, whose sines
    and cosines are slow)."""
    c = jnp.array([0.0, 0.5, 0.5, 1.0], x.dtype)
    b = jnp.array([1.0, 2.0, 2.0, 1.0], x.dtype) / 6

    def stage(carry, cb):
        k_prev, acc = carry
        c_i, b_i = cb
        y = x + c_i * dt * k_prev
        if discard is not None:
            y = jnp.where(discard, x, y)
        k, out = jax.checkpoint(field)(t + c_i * dt, y)
        return (k, acc + b_i * k), out

    zero = jnp.zeros_like(x)
    (_, acc), outs = jax.lax.scan(stage, (zero, zero), (c, b))
    return x + dt * acc, jax.tree.map(lambda o: o[0], outs)


@partial(jax.jit, static_argnames=("dt", "n_steps"))
def passive_rollout(system: DualArm, x0: jax.Array, dt: float, n_steps: int) -> jax.Array:
    """The plant's states with both torques zero, by a rollout's RK4.

    For energy checks; no divergence handling.

    Args:
        system: the plant.
        x0: the start state ``(q_a, qd_a, q_b, qd_b)``, shape (12,), (rad, rad/s).
        dt: the step, s (static).
        n_steps: the number of steps (static).

    Returns:
        The states at ``k dt`` for ``k = 0 .. n_steps``, shape (n_steps + 1, 12).
    """
    zero = jnp.zeros(3, x0.dtype)

    def field(t, x):
        return _plant_rates(system, x, zero, zero, _plant_terms(system, x)), None

    def step(x, _):
        x_new, _ = _rk4_step(field, 0.0, x, dt)
        return x_new, x_new

    _, xs = jax.lax.scan(step, x0, None, length=n_steps)
    return jnp.concatenate([x0[None], xs])


def _counted(step):
    """``step(carry, k)`` as a scan body over ``(carry, k)`` that counts ``k`` itself."""

    def body(carry_k, _):
        carry, k = carry_k
        carry, y = step(carry, k)
        return (carry, k + 1), y

    return body


def _scan_steps(step, init, n_steps: int, grad_checkpoint: int | None):
    """``lax.scan`` of ``step(carry, k)`` over ``k = 0 .. n_steps - 1`` (``k`` counted in the
    carry, so that nothing of size ``n_steps`` is scanned over), or, with ``grad_checkpoint
    = c``, a scan over chunks of ``c`` steps, each under ``jax.checkpoint``: reverse mode then
    stores one carry per chunk and recomputes a chunk's residuals when it needs them, instead
    of storing every step's. A last partial chunk is padded with steps that leave the carry
    unchanged and whose outputs are dropped, so that only one chunk is compiled."""
    k0 = jnp.zeros((), jax.dtypes.canonicalize_dtype(jnp.int64))
    if grad_checkpoint is None:
        (carry, _), ys = jax.lax.scan(_counted(step), (init, k0), None, length=n_steps)
        return carry, ys
    c = min(grad_checkpoint, n_steps)
    n_chunks = -(-n_steps // c)

    def masked_step(carry, k):
        new_carry, y = step(carry, k)
        keep = k < n_steps
        return jax.tree.map(lambda a, b: jnp.where(keep, a, b), new_carry, carry), y

    inner = _counted(masked_step if n_chunks * c > n_steps else step)

    @partial(jax.checkpoint, prevent_cse=False)
    def chunk(carry_k, _):
        return jax.lax.scan(inner, carry_k, None, length=c)

    (carry, _), ys = jax.lax.scan(chunk, (init, k0), None, length=n_chunks)
    return carry, jax.tree.map(lambda y: y.reshape(n_chunks * c, *y.shape[2:])[:n_steps], ys)


class Stepper(NamedTuple):
    """How the controllers drive the plant over one step ``k`` (a row of a trajectory).

    ``held`` is what the stepper carries between steps (the held torques of digital
    control); ``outputs = (wrench, tau_a, tau_b, tau_fb_a, tau_fb_b, q_ref)`` of a row.

    Attributes:
        advance: ``advance(t, k, x, held, discard) -> (x_new, outputs, held)``: one RK4
            step from the state ``x`` (12,) at ``t = k dt`` [s], with the outputs of row k;
            ``discard`` (bool scalar) says the caller throws the step away: its stages stay
            at ``x``, and digital control samples anew.
        last: ``last(t, x, held) -> outputs``: the outputs of the final row.
        held0: ``held0(x0) -> held``: the initial ``held``.
    """

    advance: Callable
    last: Callable
    held0: Callable


def _closed_loop(system: DualArm, control):
    """``field(t, x, noise) -> (x', outputs)``: the plant with ``control`` inside."""

    def field(t, x, z=None):
        terms = _plant_terms(system, x)
        tau_a, tau_b, fb_a, fb_b, q_ref = control(t, _split(x), terms, z)
        xdot = _plant_rates(system, x, tau_a, tau_b, terms)
        return xdot, (_wrench(system, terms), tau_a, tau_b, fb_a, fb_b, q_ref)

    return field


def closed_loop_field(
    system: DualArm, gains: Gains, scenario: Scenario, scheme, *, model: DualArm | None = None
):
    """The closed loop's vector field under continuous control, without noise.

    As a rollout's RK4 stages evaluate it, the reference being the scenario's move. Pure and
    traceable: for linearisation (``jax.jacfwd(f, argnums=1)``) or cost analysis.

    Args:
        system: the plant.
        gains: one gain set.
        scenario: the scenario.
        scheme: a name of ``dajax.SCHEMES`` or a follower law (as for ``rollout``).
        model: the system the controllers believe in (default: the plant).

    Returns:
        ``f(t, x) -> x'``: ``t`` scalar, s; ``x`` the state ``(q_a, qd_a, q_b, qd_b)``,
        shape (12,), (rad, rad/s); ``x'`` its time derivative, shape (12,).
    """
    model = system if model is None else model
    start = _start(system, model, scenario)
    control = _controller(
        system, model, gains, scenario, follower_law(scheme), start.qr0, start.qrf
    )
    field = _closed_loop(system, control)
    return lambda t, x: field(t, x)[0]


def continuous_stepper(system: DualArm, control, noise, dt: float, n_steps: int) -> Stepper:
    """The stepper of continuous control: the controllers run inside the vector field.

    ``control`` is evaluated at every RK4 stage, on the noise draw of the step.

    Args:
        system: the plant.
        control: ``control(t, state, terms, noise) -> (tau_a, tau_b, tau_fb_a, tau_fb_b,
            q_ref)``, both controllers with the applied torques.
        noise: ``noise(k)``: the scaled noise draw of step ``k``, shape (18,), or None.
        dt: the step, s.
        n_steps: the number of steps.

    Returns:
        The ``Stepper``.
    """
    field = _closed_loop(system, control)

    def advance(t, k, x, held, discard):
        z = noise(k)
        x_new, out = _rk4_step(lambda s, y: field(s, y, z), t, x, dt, discard)
        return x_new, out, held

    def last(t, x, held):
        return field(t, x, noise(n_steps))[1]

    return Stepper(advance, last, lambda x0: ())


def held_torque_field(system: DualArm, tau_a: jax.Array, tau_b: jax.Array):
    """The plant's vector field under held torques (digital control between its samples).

    Args:
        system: the plant.
        tau_a: the follower's applied torques, shape (3,), N m.
        tau_b: the leader's applied torques, shape (3,), N m.

    Returns:
        ``field(t, x) -> (x', wrench)``: ``x`` the state, shape (12,); ``x'`` its time
        derivative, shape (12,); the contact wrench, shape (3,), (N, N, N m).
    """

    def field(t, x):
        terms = _plant_terms(system, x)
        return _plant_rates(system, x, tau_a, tau_b, terms), _wrench(system, terms)

    return field


def sampled_stepper(
    system: DualArm, control, noise, reference, dt: float, n_steps: int, period: int
) -> Stepper:
    """The stepper of digital control: the controllers sample, and their torques are held.

    ``control`` runs on the state at every ``period``-th sample (and on a discarded step),
    and its torques are held (zero-order hold) while RK4 integrates the plant at ``dt``.

    Args:
        system: the plant.
        control: both controllers, as for ``continuous_stepper``.
        noise: ``noise(k)``: the scaled noise draw of sample ``k``, shape (18,), or None.
        reference: ``reference(t)``: the leader's joint reference, shape (3,), rad, for
            the outputs.
        dt: the step, s.
        n_steps: the number of steps.
        period: the number of steps between samples, >= 1.

    Returns:
        The ``Stepper``.
    """

    def sample(t, k, x):
        """The held outputs (tau_a, tau_b, tau_fb_a, tau_fb_b) of a sample at ``(t, x)``."""
        return control(t, _split(x), _plant_terms(system, x), noise(k))[:4]

    def advance(t, k, x, held, discard):
        held = jax.lax.cond((k % period == 0) | discard, lambda: sample(t, k, x), lambda: held)
        x_new, w = _rk4_step(held_torque_field(system, held[0], held[1]), t, x, dt, discard)
        return x_new, (w, *held, reference(t)), held

    def last(t, x, held):
        held = sample(t, n_steps, x) if n_steps % period == 0 else held
        return (contact_wrench(system, x[0:3], x[6:9]), *held, reference(t))

    return Stepper(advance, last, lambda x0: (jnp.zeros_like(x0[:3]),) * 4)
