"""The task: move the object's centre from one pose to another, and the simulation settings."""

from __future__ import annotations

import math

import jax
import numpy as np

from ..core._pytree import pytree_dataclass, set_field
from ..core._validate import finite_array, is_concrete, positive_array
from .system import per_joint_array

#: The Scenario fields that hold measurement-noise standard deviations.
NOISE_FIELDS = ("sigma_q", "sigma_qd", "sigma_w", "sigma_w_rate")


#: How far ``horizon / dt`` may be from a whole number of steps (rounding) before a Scenario
#: is refused: a millionth of a step.
STEP_TOLERANCE = 1e-6


@pytree_dataclass(static=("dt", "horizon", "max_joint_speed", "max_wrench", "control_period_steps"))
class Scenario:
    """A point-to-point move of the object's centre, and the simulation settings.

    The paper's section 4. The measurement noise is zero-mean Gaussian; each ``sigma_*`` is
    a standard deviation, shape (3,) (a scalar is broadcast), default 0, and noise needs a
    key: ``rollout(..., key=...)``. Static fields set shapes or branches: a new value
    compiles anew.

    Attributes:
        dt: integration step, s, > 0 (static).
        horizon: simulated time, s, a whole number of steps (static).
        motion_time: duration of the leader's cubic joint-space reference, scalar, s, > 0,
            at most ``horizon``.
        x_start: the object centre's start pose (px, py, phi), shape (3,), (m, m, rad).
        x_end: the object centre's end pose, as ``x_start``.
        w0: the initial contact wrench set by the follower's start pose, shape (3,),
            (N, N, N m).
        w_d: the desired contact wrench, shape (3,), (N, N, N m); the paper's is zero.
        max_joint_speed: a joint speed past which a rollout is declared diverged, rad/s
            (static).
        max_wrench: a wrench component past which a rollout is declared diverged, N or N m
            (static).
        sigma_q: noise on each joint angle of both arms, shape (3,), rad, >= 0.
        sigma_qd: noise on each joint rate of both arms, shape (3,), rad/s, >= 0.
        sigma_w: noise on the force sensor's wrench, shape (3,), (N, N, N m), >= 0.
        sigma_w_rate: noise on the wrench rate, shape (3,), (N/s, N/s, N m/s), >= 0.
        control_period_steps: 0 evaluates the control continuously, inside the vector
            field; ``p > 0`` samples it every ``p`` steps and holds it (zero-order hold), the
            last period cut short by the horizon (static int).

    Raises:
        ValueError: for a field out of its range or of another shape or type, a horizon
            shorter than one step, not a whole number of steps (to ``STEP_TOLERANCE``
            of a step) or shorter than ``motion_time``.
    """

    dt: float = 1e-3
    horizon: float = 3.0
    motion_time: jax.Array = 2.0
    x_start: jax.Array = (1.346, 0.0, 0.0)
    x_end: jax.Array = (1.8, 0.0, 0.0)
    w0: jax.Array = (10.0, 10.0, 0.0)
    w_d: jax.Array = (0.0, 0.0, 0.0)
    max_joint_speed: float = 100.0
    max_wrench: float = 1e4
    sigma_q: jax.Array = 0.0
    sigma_qd: jax.Array = 0.0
    sigma_w: jax.Array = 0.0
    sigma_w_rate: jax.Array = 0.0
    control_period_steps: int = 0

    def __post_init__(self):
        for name in ("dt", "horizon", "max_joint_speed", "max_wrench"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise ValueError(f"Scenario.{name} must be a Python float, got {value!r}")
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"Scenario.{name} must be finite and > 0, got {value!r}")
            set_field(self, name, float(value))
        set_field(self, "motion_time", positive_array("Scenario.motion_time", self.motion_time, ()))
        for name in ("x_start", "x_end", "w0", "w_d"):
            set_field(self, name, finite_array(f"Scenario.{name}", getattr(self, name), (3,)))
        for name in NOISE_FIELDS:
            sigma = per_joint_array(f"Scenario.{name}", getattr(self, name))
            if is_concrete(sigma) and not np.all(np.asarray(sigma) >= 0):  # NaN fails too
                raise ValueError(
                    f"Scenario.{name} is a standard deviation and must be >= 0, "
                    f"got {np.asarray(sigma)!r}"
                )
            set_field(self, name, finite_array(f"Scenario.{name}", sigma, (3,)))
        p = self.control_period_steps
        if isinstance(p, bool) or not isinstance(p, int | np.integer) or p < 0:
            raise ValueError(
                f"Scenario.control_period_steps must be an int >= 0 (0: continuous control), "
                f"got {p!r}"
            )
        set_field(self, "control_period_steps", int(p))
        if not math.isfinite(self.horizon / self.dt):  # (a subnormal dt: n_steps would raise)
            raise ValueError(
                f"Scenario.dt={self.dt!r} s is too small: horizon / dt = "
                f"{self.horizon} / {self.dt!r} overflows to inf steps"
            )
        if self.n_steps < 1:
            raise ValueError(
                f"Scenario.horizon={self.horizon} is shorter than one step dt={self.dt}"
            )
        steps = self.horizon / self.dt
        if abs(steps - self.n_steps) > STEP_TOLERANCE:
            near = [n * self.dt for n in (math.floor(steps), math.ceil(steps)) if n >= 1]
            raise ValueError(
                f"Scenario.horizon={self.horizon} s is not a whole number of steps dt={self.dt} s "
                f"({steps:.6g} steps); a rollout would simulate {self.n_steps * self.dt:.6g} s. "
                f"Use horizon={' or '.join(f'{h:.6g}' for h in near)}, or another dt"
            )
        # (with a float32 margin: motion_time is an array, horizon a Python float)
        if is_concrete(self.motion_time) and float(self.motion_time) > self.horizon * (1 + 1e-6):
            raise ValueError(
                f"Scenario.horizon={self.horizon} s is shorter than the motion "
                f"(motion_time={float(self.motion_time)} s)"
            )

    @property
    def n_steps(self) -> int:
        """The number of integration steps; a trajectory has ``n_steps + 1`` samples."""
        return int(round(self.horizon / self.dt))

    def times(self) -> np.ndarray:
        """The sample times of a trajectory.

        Returns:
            ``k * dt`` for ``k = 0 .. n_steps``, shape (n_steps + 1,), s.
        """
        return np.arange(self.n_steps + 1) * self.dt


def paper_scenario(**overrides) -> Scenario:
    """The paper's scenario, with the assumed timing: a 2 s move, a 3 s horizon, dt = 1 ms.

    Args:
        **overrides: [`Scenario`][dajax.Scenario] fields to set instead of the defaults.

    Returns:
        The Scenario.

    Raises:
        ValueError: for an override out of its range (see [`Scenario`][dajax.Scenario]).
        TypeError: for a name that is not a field of [`Scenario`][dajax.Scenario].
    """
    return Scenario(**overrides)
