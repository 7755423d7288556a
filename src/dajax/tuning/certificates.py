"""Stability certificates: the closed loop linearised about its equilibria along the move.

A rollout that did not diverge is evidence, not proof. [`certify`][dajax.certify] freezes the
leader's reference at poses along the move (the start, points between, and the end, where the
hold is), finds the closed loop's equilibrium at each (Newton's method on the vector field: the
leader at rest where its controller holds it, the follower where the contact wrench is the
one its law regulates to), and linearises there, both arms, the contact and both controllers
as they are, with the model the controllers believe in:

- continuous control: the eigenvalues ``lambda`` of the Jacobian of the closed-loop vector
  field (``jax.jacfwd``);
- digital control (``control_period_steps = p``): the eigenvalues ``z`` of the Jacobian of
  the sampled-data map over one period, the torques held while RK4 integrates the plant for
  ``p`` steps of ``dt``: the zero-order hold exactly, as the rollout integrates it.

The margin is the smallest damping ratio of any mode at any pose, ``zeta = -Re s / |s|``
with ``s = lambda`` (continuous) or ``s = log(z) / (p dt)`` (digital): dimensionless, in
[-1, 1], > 0 exactly when every mode decays. A frozen pose is a heuristic for the moving
system: the move's velocities and accelerations are not in the linearisation, so a
certificate speaks for the hold and for slow moves; a fast move can still diverge where the
frozen poses do not (the limitations in the docs' certificate page).
"""

from __future__ import annotations

import copy
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core._pytree import set_field
from ..core._validate import check_number
from ..model.controllers import follower_law, leader_reference
from ..model.dynamics import contact_pose
from ..model.gains import Gains
from ..model.kinematics import inverse_kinematics
from ..model.scenario import Scenario
from ..model.stability import force_coupling_matrix
from ..model.system import DualArm
from ..simulation.plant import _controller, _plant_terms, _split
from ..simulation.rollouts import check_rollout_inputs
from ..simulation.start_state import _start
from ..simulation.stepping import _closed_loop, _rk4_step, held_torque_field

#: Newton iterations for each pose's equilibrium (quadratic convergence: 8 reach rounding
#: from the preload's start; the residual is reported).
NEWTON_ITERATIONS = 12
#: An eigenvalue smaller than this fraction of the largest counts as zero (damping ratio 0).
NEUTRAL = 1e-9
#: The largest ``|x'|`` left at a pose for its equilibrium to count as found; beyond it the
#: pose's verdict is void and the certificate is not ``stable``.
EQUILIBRIUM_TOLERANCE = 1e-6


class Certificate(NamedTuple):
    """The linearised closed loop at each frozen pose, and the verdict (from ``certify``).

    P is the number of poses. A mode's ``s`` is its eigenvalue ``lambda`` (continuous control)
    or ``log(z) / (p dt)`` (digital control, period ``p dt``), and its damping ratio is
    ``-Re s / |s|``.

    Attributes:
        times: where along the move each pose's reference is frozen, shape (P,) [s]; the last
            is the end, where the reference holds.
        eigenvalues: the closed loop's eigenvalues at each pose, shape (P, 12), complex:
            ``lambda`` [1/s] (continuous) or ``z`` [-] (digital, per period).
        growth: each pose's spectral abscissa ``max Re lambda`` [1/s] (continuous) or
            spectral radius ``max |z|`` [-] (digital), shape (P,).
        damping: each pose's smallest damping ratio, shape (P,) [-].
        worst: the index of the pose with the smallest damping ratio.
        zeta: the damping ratio of the least damped mode, at pose ``worst`` [-].
        omega: the natural frequency ``|s|`` of that mode [rad/s].
        margin: ``zeta``, in [-1, 1], [-]; > 0 when every mode decays.
        stable: whether ``margin > 0`` with an equilibrium found at every pose.
        residual: the largest ``|x'|`` left at each pose's equilibrium, shape (P,); above
            ``EQUILIBRIUM_TOLERANCE`` none was found, and the verdict at that pose is void.
        coupling_margin: for the force_position scheme, ``1 - lambda_max(K_pf^-1 G)`` at the
            last pose (the hold) [-]: > 0 when the force loop's stiffness exceeds the leader's
            coupling ``G`` along every direction (``dajax.model.stability``); None for the
            other schemes.
        digital: whether the sampled-data map was linearised (digital control).
        abscissa: the largest growth rate ``Re s`` of any mode at any pose [1/s]; when > 0,
            ``1 / abscissa`` is the e-folding time of the fastest growing mode (the margin of a
            real unstable pole is -1 however slowly it grows).
    """

    times: np.ndarray
    eigenvalues: np.ndarray
    growth: np.ndarray
    damping: np.ndarray
    worst: int
    zeta: float
    omega: float
    margin: float
    stable: bool
    residual: np.ndarray
    coupling_margin: float | None
    digital: bool
    abscissa: float = float("nan")

    def keeps(self, margin: float) -> bool:
        """Whether the margin is at least ``margin``, with an equilibrium found at every pose.

        Args:
            margin: the least damping ratio asked for [-].

        Returns:
            True when it is kept; a NaN margin, or a pose without an equilibrium, keeps none.
        """
        found = bool(np.all(self.residual <= EQUILIBRIUM_TOLERANCE))
        return found and bool(self.margin >= margin)


def _damping(s: jax.Array) -> jax.Array:
    """The damping ratios ``-Re s / |s|`` (..., n) of the poles ``s``; 0 for a pole that is
    zero to ``NEUTRAL`` of the largest."""
    size = jnp.abs(s)
    zero = size <= NEUTRAL * jnp.max(size, axis=-1, keepdims=True)
    return jnp.where(zero, 0.0, -s.real / jnp.where(zero, 1.0, size))


def _without_horizon(scenario: Scenario) -> Scenario:
    """``scenario`` with the static fields a certificate never reads (the horizon and the
    divergence bounds, which only a rollout uses) set to one value, so that one compiled
    certificate serves every horizon."""
    canonical = copy.copy(scenario)
    for name in ("horizon", "max_joint_speed", "max_wrench"):
        set_field(canonical, name, 1.0)
    return canonical


@partial(jax.jit, static_argnames=("scheme", "n_poses"))
def _certify(system, gains, scenario, model, scheme, n_poses: int):
    start = _start(system, model, scenario)
    law = follower_law(scheme)
    times = jnp.linspace(0.0, scenario.motion_time, n_poses).astype(start.x0.dtype)
    period = scenario.control_period_steps

    def at(t):
        hold = leader_reference(start.qr0, start.qrf, scenario.motion_time, t).q
        control = _controller(system, model, gains, scenario, law, hold, hold)
        field = _closed_loop(system, control)

        @jax.jit  # (so that each call below reuses one trace of the field)
        def linearised(x):
            """The closed loop's rates at x, (12,), and their Jacobian (12, 12)."""

            def rates(y):
                value = field(0.0, y)[0]
                return value, value

            jacobian, value = jax.jacfwd(rates, has_aux=True)(x)
            return value, jacobian

        # Newton from the leader at the held joints and the follower preloading with w_d.
        follower = system.follower
        pose_a = contact_pose(system, hold) + scenario.w_d / system.K_pp
        q_a, _ = inverse_kinematics(follower.lengths, follower.base, pose_a)
        zero = jnp.zeros_like(hold)
        x = jnp.concatenate([q_a, zero, hold, zero])

        def newton(_, x):
            value, jacobian = linearised(x)
            return x - jnp.linalg.solve(jacobian, value)

        x = jax.lax.fori_loop(0, NEWTON_ITERATIONS, newton, x)
        value, jacobian = linearised(x)
        residual = jnp.max(jnp.abs(value))
        if period == 0:
            poles = jnp.linalg.eigvals(jacobian)
            return poles, jnp.max(poles.real), poles, x, residual

        def sampled(x):
            tau_a, tau_b = control(0.0, _split(x), _plant_terms(system, x))[:2]
            plant = held_torque_field(system, tau_a, tau_b)

            def step(y, k):
                return _rk4_step(plant, k * scenario.dt, y, scenario.dt)[0], None

            return jax.lax.scan(step, x, jnp.arange(period))[0]

        z = jnp.linalg.eigvals(jax.jacfwd(sampled)(x))
        return z, jnp.max(jnp.abs(z)), jnp.log(z) / (period * scenario.dt), x, residual

    eigenvalues, growth, poles, states, residual = jax.vmap(at)(times)
    return times, eigenvalues, growth, _damping(poles), poles, states, residual


def certify(
    system: DualArm,
    gains: Gains,
    scenario: Scenario,
    scheme,
    *,
    model: DualArm | None = None,
    poses: int = 5,
) -> Certificate:
    """Certify one gain set: linearise the closed loop about its equilibria along the move.

    The poses are evenly spaced in time along the move, the first at the start and the last
    at the end, where the reference holds; the control is the scenario's (continuous, or
    digital with its period). Measurement noise is left out; the torque limits' smooth
    saturation is linearised as it is (inside the knee, the identity).

    Args:
        system: the plant (a [`DualArm`][dajax.DualArm]).
        gains: one gain set (a [`Gains`][dajax.Gains], unbatched).
        scenario: the move and the control (a [`Scenario`][dajax.Scenario]); its horizon is not
            used.
        scheme: a name of [`SCHEMES`][dajax.SCHEMES], or a follower law.
        model: what the controllers believe (a [`DualArm`][dajax.DualArm]); default the plant.
        poses: the number of frozen poses, >= 2.

    Returns:
        The [`Certificate`][dajax.Certificate].

    Raises:
        ValueError: for the inputs [`rollout`][dajax.rollout] refuses, and for ``poses`` < 2 or
            not an integer.
    """
    check_rollout_inputs(system, gains, scenario, scheme, model, None, jax.random.key(0))
    poses = check_number("poses", poses, low=2, strict=False, integer=True)
    model = system if model is None else model
    times, eigenvalues, growth, damping, poles, states, residual = _certify(
        system, gains, _without_horizon(scenario), model, scheme, poses
    )
    damping, poles = np.asarray(damping), np.asarray(poles)
    worst = int(np.argmin(damping.min(axis=1)))
    mode = int(np.argmin(damping[worst]))
    zeta = float(damping[worst, mode])
    coupling = None
    if scheme == "force_position":
        q_b = np.asarray(states)[-1, 6:9]
        G = np.asarray(force_coupling_matrix(system, q_b))
        ratio = np.linalg.eigvals(G / np.asarray(gains.K_pf)[:, None]).real
        coupling = float(1.0 - ratio.max())
    return Certificate(
        times=np.asarray(times),
        eigenvalues=np.asarray(eigenvalues),
        growth=np.asarray(growth),
        damping=damping.min(axis=1),
        worst=worst,
        zeta=zeta,
        omega=float(np.abs(poles[worst, mode])),
        margin=zeta,
        stable=bool(zeta > 0 and np.all(np.asarray(residual) <= EQUILIBRIUM_TOLERANCE)),
        residual=np.asarray(residual),
        coupling_margin=coupling,
        digital=scenario.control_period_steps > 0,
        abscissa=float(np.max(poles.real)),
    )
