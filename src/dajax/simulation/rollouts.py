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
  :func:`noise_draws`, drawn once per sample k and held until the next one (over the four
  RK4 stages of step k under continuous control, over the period under digital control).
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

from ..core._linalg import mv, solve3
from ..core._trig import sin, sincos
from ..core._validate import is_concrete
from ..model.controllers import (
    Measurement,
    check_law,
    follower_law,
    leader_command,
    leader_reference,
    leader_torque,
    measured_terms,
    takes_terms,
)
from ..model.dynamics import (
    StateTerms,
    contact_pose,
    contact_wrench,
    object_pose,
    state_terms,
)
from ..model.gains import Gains, check_gain_set
from ..model.kinematics import REACH_TOLERANCE, inverse_kinematics
from ..model.scenario import NOISE_FIELDS, Scenario
from ..model.system import DualArm

#: A follower start with |sin q_a2| below this is singular (its Jacobian has no inverse).
SINGULAR_SIN_Q2 = 1e-3


class Trajectory(NamedTuple):
    """A rollout, stacked over the ``N + 1`` samples ``t_k = k dt``.

    t (N+1,) [s]; q_a, qd_a, q_b, qd_b, q_ref (N+1, 3) [rad, rad/s]; wrench (N+1, 3)
    [N, N, N m] applied by the follower to the payload; tau_a, tau_b (N+1, 3) [N m]: the
    torques applied to the plant (after any saturation); tau_fb_a, tau_fb_b (N+1, 3) [N m]:
    the feedback part of the commanded torques (the gains' term, before saturation);
    x_obj, x_obj_ref (N+1, 3): payload-centre pose and its reference (px, py, phi).
    diverged: bool scalar; diverged_step: int scalar, the first rejected sample, or -1.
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


def _leader_end_pose(system: DualArm, x_obj: jax.Array) -> jax.Array:
    """The leader's end pose that puts the payload's centre at ``x_obj``."""
    phi = x_obj[2]
    sin_phi, cos_phi = sincos(phi)
    offset = 0.5 * system.payload.length * jnp.stack([cos_phi, sin_phi])
    return jnp.concatenate([x_obj[:2] - offset, x_obj[2:]])


def _follower_start_pose(system: DualArm, scenario: Scenario, q_b0: jax.Array) -> jax.Array:
    """Follower pose that preloads the contact with ``w0``: ``x_c(q_b0) + K_pp^-1 w0``."""
    return contact_pose(system, q_b0) + scenario.w0 / system.K_pp


class _Start(NamedTuple):
    """Initial state (12,), the reference's end joints (3,) each, the four IK problems'
    target poses (4, 3) and reach |cos q2| (4,), and whether the start is valid."""

    x0: jax.Array
    qr0: jax.Array
    qrf: jax.Array
    poses: jax.Array
    reach: jax.Array
    ok: jax.Array


_START_POSES = (
    "the leader's start pose (plant)",
    "the follower's start pose (plant)",
    "the leader's start pose (model)",
    "the leader's end pose (model)",
)


def _start(system: DualArm, model: DualArm, scenario: Scenario) -> _Start:
    """Traceable start: both arms at rest, the leader at the IK of ``x_start``, the
    follower preloading the contact with ``w0``; the reference from the model's IK."""
    leader, follower, ml = system.leader, system.follower, model.leader
    pose_b0 = _leader_end_pose(system, scenario.x_start)
    q_b0, r0 = inverse_kinematics(leader.lengths, leader.base, pose_b0)
    pose_a0 = _follower_start_pose(system, scenario, q_b0)
    q_a0, r1 = inverse_kinematics(follower.lengths, follower.base, pose_a0)
    pose_r0 = _leader_end_pose(model, scenario.x_start)
    qr0, r2 = inverse_kinematics(ml.lengths, ml.base, pose_r0)
    pose_rf = _leader_end_pose(model, scenario.x_end)
    qrf, r3 = inverse_kinematics(ml.lengths, ml.base, pose_rf)
    reach = jnp.stack([r0, r1, r2, r3])
    ok = jnp.all(reach <= 1.0 + REACH_TOLERANCE) & (jnp.abs(sin(q_a0[1])) >= SINGULAR_SIN_Q2)
    zero = jnp.zeros_like(q_a0)
    x0 = jnp.concatenate([q_a0, zero, q_b0, zero])
    return _Start(x0, qr0, qrf, jnp.stack([pose_b0, pose_a0, pose_r0, pose_rf]), reach, ok)


_start_jit = jax.jit(_start)


def check_start(system: DualArm, scenario: Scenario, model: DualArm | None = None) -> None:
    """Raise ``ValueError`` if a start or end pose is out of reach, or the follower starts
    at a singular configuration. Does nothing for traced inputs."""
    model = system if model is None else model
    if not all(is_concrete(x) for x in jax.tree_util.tree_leaves((system, model, scenario))):
        return
    with jax.ensure_compile_time_eval():  # concrete values stay concrete inside a jit trace
        start = jax.device_get(_start_jit(system, model, scenario))
    for what, pose, reach in zip(_START_POSES, start.poses, start.reach):
        if reach > 1.0 + REACH_TOLERANCE:
            raise ValueError(
                f"{what} {np.round(pose, 6).tolist()} is out of reach (|cos q2| = {reach:.6g} > 1); "
                f"object centre start {np.asarray(scenario.x_start).tolist()}, "
                f"end {np.asarray(scenario.x_end).tolist()}"
            )
    q_a0 = start.x0[:3]
    if abs(np.sin(q_a0[1])) < SINGULAR_SIN_Q2:
        raise ValueError(
            f"the follower starts at a singular configuration q_a = {np.round(q_a0, 6).tolist()} "
            f"(|sin q_a2| < {SINGULAR_SIN_Q2}), where its Jacobian cannot be inverted"
        )


class InitialState(NamedTuple):
    """Where a rollout starts. ``x`` (12,): the state ``(q_a, qd_a, q_b, qd_b)`` [rad, rad/s],
    both arms at rest, the leader at the inverse kinematics of ``scenario.x_start`` and the
    follower preloading the contact with ``scenario.w0``; ``q_ref_start``, ``q_ref_end`` (3,)
    [rad]: the leader's joint reference at the start and at the end of the move (the model's
    inverse kinematics)."""

    x: jax.Array
    q_ref_start: jax.Array
    q_ref_end: jax.Array


def initial_state(
    system: DualArm, scenario: Scenario, model: DualArm | None = None
) -> InitialState:
    """The start of :func:`rollout` for this plant, scenario and ``model`` (default: the
    plant), without simulating. Raises ``ValueError`` for an unreachable or singular start."""
    for name, value, cls in (("system", system, DualArm), ("scenario", scenario, Scenario)):
        if not isinstance(value, cls):
            raise ValueError(f"{name} must be a {cls.__name__}, got {type(value).__name__}")
    if model is not None and not isinstance(model, DualArm):
        raise ValueError(f"model must be a DualArm or None, got {type(model).__name__}")
    check_start(system, scenario, model)
    start = _start_jit(system, system if model is None else model, scenario)
    return InitialState(start.x0, start.qr0, start.qrf)


def _plant_terms(system: DualArm, x: jax.Array) -> StateTerms:
    """The plant's :class:`~dajax.model.dynamics.StateTerms` at the state ``x`` (12,)."""
    return state_terms(system, *_split(x))


def _wrench(system: DualArm, terms: StateTerms) -> jax.Array:
    """The contact wrench ``K_pp dx`` [N, N, N m] (3,) at the plant's ``terms``
    (:func:`~dajax.model.dynamics.contact_wrench`)."""
    return system.K_pp * terms.dx


def _plant_rates(system: DualArm, x: jax.Array, tau_a, tau_b, terms: StateTerms) -> jax.Array:
    """Time derivative (12,) of the plant state ``x`` under torques ``tau_a``, ``tau_b``;
    ``terms = _plant_terms(system, x)``."""
    w = _wrench(system, terms)
    qdd_a = solve3(terms.H_a, tau_a - mv(terms.J_a.T, w) - terms.b_a)
    qdd_b = solve3(terms.H_b, tau_b + mv(terms.J_c.T, w) - terms.b_b)
    return jnp.concatenate([x[3:6], qdd_a, x[9:12], qdd_b])


#: Knee of the actuator saturation, as a fraction of the limit: torques up to
#: ``SATURATION_KNEE * tau_max`` in magnitude pass unchanged.
SATURATION_KNEE = 0.9


def saturate(tau: jax.Array, tau_max: jax.Array) -> jax.Array:
    """Actuator saturation [N m], elementwise (3,). With the knee ``k = 0.9 tau_max``
    (:data:`SATURATION_KNEE`): the identity for ``|tau| <= k``; beyond it
    ``sign(tau) (k + w u / sqrt(1 + u^2))`` with ``w = tau_max - k`` and ``u = (|tau| - k) / w``,
    which meets the identity at the knee in value, slope (1) and curvature (0), so the law is
    twice continuously differentiable, and stays below ``tau_max``, approaching it as
    ``tau_max - w / (2 u^2)``. The identity where ``tau_max`` is inf; inf then never enters
    the arithmetic, so values and gradients stay finite."""
    unlimited = jnp.isinf(tau_max)
    safe = jnp.where(unlimited, 1.0, tau_max)
    knee = SATURATION_KNEE * safe
    width = safe - knee
    u = (jnp.abs(tau) - knee) / width
    beyond = jnp.sign(tau) * (knee + width * u / jnp.sqrt(1.0 + u * u))
    return jnp.where(unlimited | (u <= 0), tau, beyond)


#: Width of one noise draw: the blocks (q_a, qd_a, q_b, qd_b, w, w_rate) of a Measurement.
NOISE_SIZE = 18


def _draw(key: jax.Array, k, dtype) -> jax.Array:
    """The standard-normal draw (18,) of sample ``k``."""
    return jax.random.normal(jax.random.fold_in(key, k), (NOISE_SIZE,), dtype)


def noise_draws(key: jax.Array, n_steps: int, dtype=None) -> jax.Array:
    """The standard-normal draws (n_steps + 1, 18) that a rollout given ``key`` reads.

    Row k is ``normal(fold_in(key, k))``, so it depends on ``(key, k)`` alone; columns are the
    blocks (q_a, qd_a, q_b, qd_b, w, w_rate), each (3,). Pass the result to
    ``dajax.reference.rollout(..., noise=...)`` for the same noisy run. ``dtype``: the
    rollout's float type (default: JAX's default float)."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    return jax.vmap(lambda k: _draw(key, k, dtype))(jnp.arange(n_steps + 1))


def _noise_scale(scenario: Scenario) -> jax.Array:
    """Standard deviations (18,) of the blocks of a noise draw."""
    s = scenario
    return jnp.concatenate(
        [s.sigma_q, s.sigma_qd, s.sigma_q, s.sigma_qd, s.sigma_w, s.sigma_w_rate]
    )


def _split(x: jax.Array) -> tuple[jax.Array, ...]:
    """``(q_a, qd_a, q_b, qd_b)``, (3,) each, of a state (12,)."""
    return x[0:3], x[3:6], x[6:9], x[9:12]


def _sense(system: DualArm, state, terms: StateTerms, noise) -> Measurement:
    """What the controllers read at the plant state ``_split(x)``, where the plant's terms
    are ``terms``: the joint states and the force sensor's wrench and rate, each plus its
    block of ``noise`` (18,) unless None."""
    q_a, qd_a, q_b, qd_b = state
    rate = mv(terms.J_a, qd_a) - mv(terms.J_c, qd_b)
    m = Measurement(q_a, qd_a, q_b, qd_b, _wrench(system, terms), system.K_pp * rate)
    if noise is None:
        return m
    return Measurement(*(a + n for a, n in zip(m, jnp.split(noise, 6))))


def _controller(system, model, gains, scenario, law, qr0, qrf):
    """``control(t, state, terms, noise) -> (tau_a, tau_b, tau_fb_a, tau_fb_b, q_ref)``: both
    controllers (the follower's ``law``) on the measurement at ``(t, state = _split(x))``,
    where the plant's terms are ``terms``, with the applied (saturated) torques. When the
    controllers read the plant's own state with their model the plant (no noise, ``model is
    system``), they reuse the plant's terms instead of computing them again."""

    def control(t, state, terms, noise=None):
        ref = leader_reference(qr0, qrf, scenario.motion_time, t)
        m = _sense(system, state, terms, noise)
        if noise is not None or model is not system:
            terms = measured_terms(model, m)
        v = leader_command(gains, ref, m.q_b, m.qd_b)
        tau_b, fb_b = leader_torque(terms, v, ref)
        if takes_terms(law):
            tau_a, fb_a = law(model, gains, scenario.w_d, v, m, terms=terms)
        else:
            tau_a, fb_a = law(model, gains, scenario.w_d, v, m)
        tau_a, tau_b = saturate(tau_a, system.tau_max_a), saturate(tau_b, system.tau_max_b)
        return tau_a, tau_b, fb_a, fb_b, ref.q

    return control


def _rk4_step(field, t, x, dt, discard=None):
    """One classic RK4 step of ``field(t, x) -> (x', outputs)``; returns the new state and
    the outputs of the first stage (those at ``(t, x)``).

    The four stages run as a ``lax.scan`` over the Butcher tableau rather than unrolled:
    XLA then compiles one vector field instead of four, which halves compile time and, on
    a CPU, also runs faster (see benchmarks/run.py). ``discard`` (bool scalar), when true:
    the caller throws the step away, so every stage is evaluated at ``x`` itself (the
    stages of a diverging closed loop reach huge angles, whose sines and cosines cost
    about 5x the usual)."""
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
    """States (n_steps + 1, 12) of the plant with both torques zero, by the same RK4.

    ``x0 = (q_a, qd_a, q_b, qd_b)``. For energy checks; no divergence handling.
    """
    zero = jnp.zeros(3, x0.dtype)

    def field(t, x):
        return _plant_rates(system, x, zero, zero, _plant_terms(system, x)), None

    def step(x, _):
        x_new, _ = _rk4_step(field, 0.0, x, dt)
        return x_new, x_new

    _, xs = jax.lax.scan(step, x0, None, length=n_steps)
    return jnp.concatenate([x0[None], xs])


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
    """Return ``key`` if it is None or a JAX PRNG key: a typed key (``jax.random.key``) or a
    raw uint32 (2,) one (``jax.random.PRNGKey``); else raise ``ValueError``."""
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
    """The key a rollout draws its noise with: None when every noise standard deviation is
    concretely zero (so that such a run is exactly the noise-free one), else ``key``. Raises
    ``ValueError`` when ``key`` is None but a concrete standard deviation is not zero."""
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
    """Validate ``grad_checkpoint`` (steps per rematerialised chunk, or None); return it as int."""
    if grad_checkpoint is None:
        return None
    if isinstance(grad_checkpoint, bool) or not isinstance(grad_checkpoint, (int, np.integer)):
        raise ValueError(f"grad_checkpoint must be a positive int or None, got {grad_checkpoint!r}")
    if grad_checkpoint < 1:
        raise ValueError(f"grad_checkpoint must be a positive int or None, got {grad_checkpoint}")
    return int(grad_checkpoint)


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
    """How the controllers drive the plant over one step ``k`` (the rows of a trajectory).

    ``advance(t, k, x, held, discard) -> (x_new, outputs, held)``: one RK4 step from the
    state ``x`` (12,) at ``t = k dt``; ``outputs = (wrench, tau_a, tau_b, tau_fb_a, tau_fb_b,
    q_ref)`` of row k; ``held`` is what the stepper carries between steps (the held torques
    of digital control); ``discard`` (bool scalar) says the caller throws the step away: its
    stages stay at ``x``, and digital control samples anew. ``last(t, x, held)``:
    the outputs of the final row. ``held0(x0)``: the initial ``held``."""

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
    """``f(t, x) -> x'``: the closed loop's vector field under continuous control, without
    noise, as a rollout's RK4 stages evaluate it. ``t`` [s], ``x`` (12,) = ``(q_a, qd_a, q_b,
    qd_b)``; the reference is the scenario's move. Pure and traceable (for linearisation,
    ``jax.jacfwd(f, argnums=1)``, or cost analysis)."""
    model = system if model is None else model
    start = _start(system, model, scenario)
    control = _controller(
        system, model, gains, scenario, follower_law(scheme), start.qr0, start.qrf
    )
    field = _closed_loop(system, control)
    return lambda t, x: field(t, x)[0]


def continuous_stepper(system: DualArm, control, noise, dt: float, n_steps: int) -> Stepper:
    """Continuous control: ``control`` is evaluated inside the vector field, at every RK4
    stage, on the noise draw of the step (``noise(k)``, (18,) or None)."""
    field = _closed_loop(system, control)

    def advance(t, k, x, held, discard):
        z = noise(k)
        x_new, out = _rk4_step(lambda s, y: field(s, y, z), t, x, dt, discard)
        return x_new, out, held

    def last(t, x, held):
        return field(t, x, noise(n_steps))[1]

    return Stepper(advance, last, lambda x0: ())


def held_torque_field(system: DualArm, tau_a: jax.Array, tau_b: jax.Array):
    """``field(t, x) -> (x', wrench)``: the plant alone under the torques ``tau_a``, ``tau_b``
    (3,) each, held (zero-order hold between digital control's samples); ``x`` (12,)."""

    def field(t, x):
        terms = _plant_terms(system, x)
        return _plant_rates(system, x, tau_a, tau_b, terms), _wrench(system, terms)

    return field


def sampled_stepper(
    system: DualArm, control, noise, reference, dt: float, n_steps: int, period: int
) -> Stepper:
    """Digital control: ``control`` runs on the state at every ``period``-th sample (or when
    a discarded step), and its torques are held (zero-order hold) while RK4 integrates the plant
    at ``dt``. ``reference(t)``: the leader's joint reference (3,), for the outputs."""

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
    """The scan of a rollout, shared by :func:`rollout` and :func:`reduce_rollout`."""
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
    """Simulate the closed loop of ``scheme`` over the scenario: a name of
    :data:`~dajax.SCHEMES`, or a follower law with the signature of
    :data:`~dajax.FOLLOWER_LAWS` (``law(model, gains, w_d, v, measurement) -> (tau_a,
    tau_fb_a)``; a module-level function is best: it is part of the compilation cache key).

    ``model`` is the system the controllers believe in (default: the plant). Pure, jitted
    and differentiable in ``system``, ``gains``, ``scenario`` leaves and ``model``. Inputs
    are checked first (unknown scheme, wrong types, a batch of gains, unreachable or
    singular start): those raise ``ValueError``. See the module docstring for how
    divergence is reported.

    ``grad_checkpoint``: None (default) or a number of steps ``c``; then reverse-mode
    gradients recompute each chunk of ``c`` steps instead of storing it (``jax.checkpoint``),
    trading about one extra forward pass for memory ``~ n_steps / c + c`` steps. Values
    are identical either way. ``c ~ sqrt(n_steps)`` minimises memory.

    ``key``: a JAX PRNG key that drives the measurement noise (the Scenario's ``sigma_*``),
    required when any of them is non-zero; a given key reproduces the rollout exactly, and
    :func:`noise_draws` returns what it draws. ``None`` (default): no noise. With all
    ``sigma_*`` concretely zero the key is unused and the run is exactly the noise-free one;
    with traced zero ``sigma_*`` (under a transform) it agrees to rounding only.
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
    """Raise ``ValueError`` when the trajectory of ``scenario`` would not fit in this machine's
    memory, with the estimate (:data:`FLOATS_PER_STEP` floats of JAX's float type per step)."""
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
    """The checks of :func:`rollout` (``ValueError`` for bad input); returns the checked
    ``(grad_checkpoint, key)``, the key None when no noise is drawn."""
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
