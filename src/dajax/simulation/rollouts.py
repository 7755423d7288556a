"""Closed-loop simulation: RK4 inside one ``jax.lax.scan``, with divergence detection.

Divergence. After each step the new state is rejected when any entry is non-finite, when a
joint speed exceeds ``scenario.max_joint_speed`` or when a wrench component exceeds
``scenario.max_wrench``. From the first rejected step on, the state and the outputs that
depend on it (``wrench``, the torques, ``x_obj``) stay frozen at the last accepted
row; ``t``, ``q_ref`` and ``x_obj_ref`` go on. The trajectory says so in ``diverged`` and
``diverged_step``, and gradients through a diverged rollout stay finite.

Actuation and sensing, each off by default (and then the rollout is exactly the plain one):

- Torque limits. Each arm's motors deliver ``saturate(tau, tau_max)`` of the commanded
  torque, with the plant's ``DualArm.tau_max_a`` and ``tau_max_b``. The trajectory's
  ``tau_a``, ``tau_b`` are these applied torques; ``tau_fb_a``, ``tau_fb_b`` stay the
  controllers' commanded feedback parts, before saturation.
- Measurement noise. Given ``rollout(..., key=key)``, the controllers read the joint angles
  and rates of both arms and, in the force schemes, the force sensor's wrench and rate, each
  plus ``sigma * z``: ``sigma`` from the Scenario's ``sigma_*`` fields, ``z`` row k of
  [`noise_draws`][dajax.noise_draws], drawn once per sample k and held until the next one (over the
  four RK4 stages of step k under continuous control, over the period under digital control).
  The position schemes' wrench estimate is computed from the noisy joint readings.
- Digital control. With ``Scenario.control_period_steps = p > 0`` the controllers run only at
  ``t_k``, ``k = 0, p, 2p, ...`` (on the state ``x_k``), and their torques are held (zero-order
  hold) while RK4 integrates the plant at ``dt``. Row k of the trajectory holds the torques
  in effect from ``t_k`` on (at a sample, the new ones). When ``p`` does not divide the
  number of steps, the last period is cut short by the horizon.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core._validate import is_concrete
from ..model.controllers import check_law, follower_law, leader_reference
from ..model.dynamics import contact_wrench, object_pose
from ..model.gains import Gains, check_gain_set
from ..model.scenario import NOISE_FIELDS, Scenario
from ..model.system import DualArm
from .plant import _controller, _draw, _noise_scale
from .start_state import _start, check_start
from .stepping import Stepper, _scan_steps, continuous_stepper, sampled_stepper


class Trajectory(NamedTuple):
    """A rollout, stacked over the ``N + 1`` samples ``t_k = k dt`` (``N = scenario.n_steps``).

    Attributes:
        t: sample times, shape (N+1,), s.
        q_a: the follower's joint angles, shape (N+1, 3), rad.
        qd_a: the follower's joint rates, shape (N+1, 3), rad/s.
        q_b: the leader's joint angles, shape (N+1, 3), rad.
        qd_b: the leader's joint rates, shape (N+1, 3), rad/s.
        q_ref: the leader's joint reference, shape (N+1, 3), rad.
        wrench: the wrench the follower applies to the payload, shape (N+1, 3),
            (N, N, N m).
        tau_a: the follower's torques applied to the plant (after any saturation), shape
            (N+1, 3), N m.
        tau_b: the leader's applied torques, shape (N+1, 3), N m.
        tau_fb_a: the feedback part of the follower's commanded torques (the gains' term,
            before saturation), shape (N+1, 3), N m.
        tau_fb_b: the feedback part of the leader's commanded torques, shape (N+1, 3), N m.
        x_obj: the payload centre's pose (px, py, phi), shape (N+1, 3), (m, m, rad).
        x_obj_ref: its reference, shape (N+1, 3), (m, m, rad).
        diverged: whether the rollout diverged, bool scalar.
        diverged_step: the first rejected sample, or -1, int scalar.
    """

    t: jax.Array
    q_a: jax.Array
    qd_a: jax.Array
    q_b: jax.Array
    qd_b: jax.Array
    q_ref: jax.Array
    wrench: jax.Array
    tau_a: jax.Array
    tau_b: jax.Array
    tau_fb_a: jax.Array
    tau_fb_b: jax.Array
    x_obj: jax.Array
    x_obj_ref: jax.Array
    diverged: jax.Array
    diverged_step: jax.Array


def _accepted(system: DualArm, scenario: Scenario, x: jax.Array) -> jax.Array:
    """True when the state ``x`` is finite and within the scenario's sane bounds."""
    speeds = jnp.concatenate([x[3:6], x[9:12]])
    w = contact_wrench(system, x[0:3], x[6:9])
    return (
        jnp.all(jnp.isfinite(x))
        & (jnp.max(jnp.abs(speeds)) <= scenario.max_joint_speed)
        & (jnp.max(jnp.abs(w)) <= scenario.max_wrench)
    )


def check_key(key) -> jax.Array | None:
    """Check that ``key`` is None or a JAX PRNG key.

    Args:
        key: a typed key (``jax.random.key``), a raw uint32 one of shape (2,)
            (``jax.random.PRNGKey``), or None.

    Returns:
        ``key`` itself.

    Raises:
        ValueError: for anything else.
    """
    if key is None:
        return None
    if isinstance(key, jax.Array) and (
        (jnp.issubdtype(key.dtype, jax.dtypes.prng_key) and key.shape == ())
        or (key.dtype == jnp.uint32 and key.shape == (2,))
    ):
        return key
    raise ValueError(
        "key must be None or a JAX PRNG key (jax.random.key(seed) or "
        f"jax.random.PRNGKey(seed)), got {key!r}"
    )


def noise_key(scenario: Scenario, key) -> jax.Array | None:
    """The key a rollout draws its noise with.

    Args:
        scenario: the scenario, whose ``sigma_*`` fields are the noise standard deviations.
        key: a checked PRNG key, or None.

    Returns:
        None when every standard deviation is concretely zero (so that such a run is exactly
        the noise-free one), else ``key``.

    Raises:
        ValueError: when ``key`` is None but a concrete standard deviation is not zero.
    """
    sigmas = {name: getattr(scenario, name) for name in NOISE_FIELDS}
    if key is None:
        for name, sigma in sigmas.items():
            if is_concrete(sigma) and np.any(np.asarray(sigma) != 0):
                raise ValueError(
                    f"Scenario.{name}={np.asarray(sigma).tolist()} asks for measurement noise, "
                    "which needs a PRNG key: key=jax.random.key(seed) (rollout, objective, "
                    "sweep), or keys= with one key per plant (robust_objective, "
                    "evaluate_on_plants, robust_tune)"
                )
        return None
    if all(is_concrete(s) and not np.any(np.asarray(s) != 0) for s in sigmas.values()):
        return None
    return key


def check_grad_checkpoint(grad_checkpoint) -> int | None:
    """Check a rollout's ``grad_checkpoint``.

    Args:
        grad_checkpoint: steps per rematerialised chunk, a positive int, or None.

    Returns:
        It as an ``int``, or None.

    Raises:
        ValueError: for anything but a positive int or None.
    """
    if grad_checkpoint is None:
        return None
    if isinstance(grad_checkpoint, bool) or not isinstance(grad_checkpoint, (int, np.integer)):
        raise ValueError(f"grad_checkpoint must be a positive int or None, got {grad_checkpoint!r}")
    if grad_checkpoint < 1:
        raise ValueError(f"grad_checkpoint must be a positive int or None, got {grad_checkpoint}")
    return int(grad_checkpoint)


def _frozen(lost, outputs, last):
    """The outputs of a row: the stepper's, or, once the rollout is ``lost`` (diverged), the
    state-dependent ones (all but the reference) of the last accepted row, ``last``."""
    return (*(jnp.where(lost, b, a) for a, b in zip(outputs[:5], last[:5])), outputs[5])


def _guarded(stepper: Stepper, accepted, x0: jax.Array, dt: float):
    """The scan body ``step(carry, k) -> (carry, (x_k, outputs_k, lost_k))`` around a stepper,
    with the divergence freeze: a step whose new state is not ``accepted`` is rejected, and
    from then on the state stays at the last accepted one and the state-dependent outputs at
    those of the last accepted row. Carry: ``(x, diverged, diverged_step, held, outputs)``."""

    def step(carry, k):
        x, diverged, diverged_step, held, last = carry
        t = k.astype(x.dtype) * dt
        # Once diverged, evaluate the field at the (sane) start instead and discard the
        # result, so that no non-finite value enters the backward pass; the discarded
        # step's stages all stay at x0, and a digital controller resamples there.
        x_new, out, held = stepper.advance(t, k, jnp.where(diverged, x0, x), held, diverged)
        # (row 0 keeps its own outputs, also when the start itself is invalid)
        out = _frozen(diverged & (k > 0), out, last)
        ok = accepted(x_new) & ~diverged
        diverged_step = jnp.where(diverged | ok, diverged_step, k + 1)
        return (jnp.where(ok, x_new, x), ~ok, diverged_step, held, out), (x, out, diverged)

    return step


class _Loop(NamedTuple):
    """A closed loop ready to scan: the body ``step``, its ``init`` carry, ``last(carry)``:
    the final row's outputs (frozen if diverged), and the number of steps ``n``."""

    step: Callable
    init: tuple
    last: Callable
    n: int


def _loop(system, gains, scenario, model, scheme, key) -> _Loop:
    """The scan of a rollout, shared by ``rollout`` and ``reduce_rollout``."""
    # ``model=None`` is part of the cache key; the plant then doubles as the model (the same
    # object here, inside the trace), and without noise the controllers reuse the plant's
    # terms at each stage (``_controller``). So is ``key=None``: no noise is drawn at all.
    model = system if model is None else model
    start = _start(system, model, scenario)
    dt, n, p = scenario.dt, scenario.n_steps, scenario.control_period_steps
    dtype = start.x0.dtype
    scale = _noise_scale(scenario)

    def noise(k):
        """The measurement noise (18,) of sample ``k``, or None without a key."""
        return None if key is None else scale * _draw(key, k, dtype)

    law = follower_law(scheme)
    control = _controller(system, model, gains, scenario, law, start.qr0, start.qrf)
    if p == 0:
        stepper = continuous_stepper(system, control, noise, dt, n)
    else:
        reference = lambda t: leader_reference(start.qr0, start.qrf, scenario.motion_time, t).q  # noqa: E731
        stepper = sampled_stepper(system, control, noise, reference, dt, n, p)
    step = _guarded(stepper, lambda x: _accepted(system, scenario, x), start.x0, dt)
    zero = jnp.zeros_like(start.x0[:3])
    held0 = stepper.held0(start.x0)
    init = (start.x0, ~start.ok, jnp.where(start.ok, -1, 0), held0, (zero,) * 6)

    def last(carry):
        x, diverged, _, held, outputs = carry
        out = stepper.last(jnp.asarray(n * dt, dtype), x, held)
        return _frozen(diverged & (n > 0), out, outputs)

    return _Loop(step, init, last, n)


def _trajectory(system, scenario, carry, xs, outs, out_last) -> Trajectory:
    """Stack the scan's rows (already frozen past divergence) and the final one."""
    x_last, diverged, diverged_step, _, _ = carry
    dtype = x_last.dtype
    xs = jnp.concatenate([xs, x_last[None]])
    w, tau_a, tau_b, fb_a, fb_b, q_ref = (
        jnp.concatenate([o, ol[None]]) for o, ol in zip(outs, out_last)
    )
    q_b = xs[:, 6:9]
    return Trajectory(
        t=jnp.arange(scenario.n_steps + 1).astype(dtype) * scenario.dt,
        q_a=xs[:, 0:3],
        qd_a=xs[:, 3:6],
        q_b=q_b,
        qd_b=xs[:, 9:12],
        q_ref=q_ref,
        wrench=w,
        tau_a=tau_a,
        tau_b=tau_b,
        tau_fb_a=fb_a,
        tau_fb_b=fb_b,
        x_obj=jax.vmap(object_pose, (None, 0))(system, q_b),
        x_obj_ref=jax.vmap(object_pose, (None, 0))(system, q_ref),
        diverged=diverged,
        diverged_step=diverged_step,
    )


@partial(jax.jit, static_argnames=("scheme", "grad_checkpoint"))
def _rollout(
    system: DualArm,
    gains: Gains,
    scenario: Scenario,
    model: DualArm | None,
    scheme,
    grad_checkpoint: int | None = None,
    key: jax.Array | None = None,
):
    loop = _loop(system, gains, scenario, model, scheme, key)
    carry, (xs, outs, _) = _scan_steps(loop.step, loop.init, loop.n, grad_checkpoint)
    return _trajectory(system, scenario, carry, xs, outs, loop.last(carry))


def rollout(
    system: DualArm,
    gains: Gains,
    scenario: Scenario,
    scheme,
    *,
    model: DualArm | None = None,
    grad_checkpoint: int | None = None,
    key: jax.Array | None = None,
) -> Trajectory:
    """Simulate the closed loop of ``scheme`` over the scenario, by RK4 in one ``lax.scan``.

    Pure, jitted and differentiable in ``system``, ``gains``, the ``scenario``'s array
    leaves and ``model``. The inputs are checked first. A state that is non-finite or past
    the scenario's bounds marks the rollout diverged, and from then on the state and the
    outputs that depend on it stay frozen (module ``dajax.simulation.rollouts``).

    Args:
        system: the plant.
        gains: one gain set (for a batch, ``jax.vmap`` over ``rollout`` or ``dajax.sweep``).
        scenario: the move and the simulation settings.
        scheme: a name of ``dajax.SCHEMES``, or a follower law with the signature of
            ``dajax.FOLLOWER_LAWS``, ``law(model, gains, w_d, v, measurement) -> (tau_a,
            tau_fb_a)``; a hashable one, best a module-level function (it is part of the
            compilation cache key).
        model: the system the controllers believe in (default: the plant).
        grad_checkpoint: None, or a number of steps ``c``: reverse mode then recomputes each
            chunk of ``c`` steps instead of storing it (``jax.checkpoint``), for about one
            more forward pass and memory of ``~ n_steps / c + c`` steps
            (``c ~ sqrt(n_steps)`` is least). Values are identical either way.
        key: a JAX PRNG key for the measurement noise (the scenario's ``sigma_*``),
            required when one of them is not zero; a key reproduces the rollout exactly, and
            ``dajax.noise_draws`` returns what it draws. None: no noise. With every
            ``sigma_*`` concretely zero the key is unused.

    Returns:
        The [`Trajectory`][dajax.Trajectory], with ``scenario.n_steps + 1`` rows.

    Raises:
        ValueError: for an unknown scheme or an unhashable law, an argument of the wrong
            type, a batch of gains, a bad ``grad_checkpoint`` or ``key``, noise without a
            key, an unreachable or singular start, or a trajectory too large for this
            machine's memory.
    """
    grad_checkpoint, key = check_rollout_inputs(
        system, gains, scenario, scheme, model, grad_checkpoint, key
    )
    check_trajectory_memory(scenario)
    return _rollout(system, gains, scenario, model, scheme, grad_checkpoint, key)


#: Floats a rollout holds per step: its compiled program's temporaries and output grow by 55
#: per step (XLA's memory analysis, 0.1 s against 1 s horizons).
FLOATS_PER_STEP = 55


def _physical_memory() -> int | None:
    """This machine's memory [bytes], or None where the OS does not say."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, OSError, ValueError):
        return None


def check_trajectory_memory(scenario: Scenario) -> None:
    """Check that the trajectory of a rollout of ``scenario`` fits in this machine's memory.

    The estimate is ``FLOATS_PER_STEP`` floats of JAX's float type per step.

    Args:
        scenario: the scenario.

    Raises:
        ValueError: with the estimate, when it would not fit.
    """
    memory = _physical_memory()
    need = (scenario.n_steps + 1) * FLOATS_PER_STEP * jnp.dtype(jnp.result_type(float)).itemsize
    if memory is not None and need > memory:
        raise ValueError(
            f"a rollout of Scenario.horizon={scenario.horizon:g} s at dt={scenario.dt:g} s "
            f"({scenario.n_steps:.4g} steps) needs about {need / 2**30:.3g} GiB for its "
            f"trajectory, more than this machine's {memory / 2**30:.3g} GiB; use a shorter "
            "horizon, or dajax.reduce_rollout, which keeps no trajectory"
        )


def check_rollout_inputs(system, gains, scenario, scheme, model, grad_checkpoint, key):
    """The input checks of [`rollout`][dajax.rollout].

    Args:
        system: the plant.
        gains: one gain set.
        scenario: the scenario.
        scheme: a name of ``dajax.SCHEMES`` or a follower law.
        model: the controllers' model, or None.
        grad_checkpoint: as for [`rollout`][dajax.rollout].
        key: as for [`rollout`][dajax.rollout].

    Returns:
        The checked ``(grad_checkpoint, key)``, the key None when no noise is drawn.

    Raises:
        ValueError: as [`rollout`][dajax.rollout] (but for memory).
    """
    check_law(scheme)
    for name, value, cls in (
        ("system", system, DualArm),
        ("gains", gains, Gains),
        ("scenario", scenario, Scenario),
        ("model", model, DualArm),
    ):
        if not isinstance(value, cls) and not (name == "model" and value is None):
            raise ValueError(f"{name} must be a {cls.__name__}, got {type(value).__name__}")
    # (Under jax.vmap the leaves seen here are tracers of shape (3,): batching that way works.)
    check_gain_set(gains, hint="for a batch use jax.vmap over rollout, or dajax.sweep")
    grad_checkpoint = check_grad_checkpoint(grad_checkpoint)
    key = noise_key(scenario, check_key(key))
    check_start(system, scenario, model)
    return grad_checkpoint, key
