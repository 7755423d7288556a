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
    """A point-to-point move of the object's centre (paper section 4).

    dt [s], horizon [s]: integration step and simulated time (static: they set shapes); the
    horizon must be a whole number of steps (to :data:`STEP_TOLERANCE` of a step), else
    ``ValueError``.
    motion_time [s]: duration of the leader's cubic joint-space reference.
    x_start, x_end: object-centre poses (px [m], py [m], phi [rad]), shape (3,).
    w0: initial contact wrench (fx [N], fy [N], m [N m]) set by the follower's start pose.
    w_d: desired contact wrench, shape (3,); the paper regulates to zero.
    max_joint_speed [rad/s], max_wrench [N or N m]: bounds past which a rollout is
    declared diverged (see :mod:`dajax.simulation.rollouts`).

    Measurement noise (zero-mean Gaussian standard deviations, shape (3,), a scalar is
    broadcast; default 0): sigma_q [rad] and sigma_qd [rad/s] on each joint angle and rate of
    both arms, sigma_w (N, N, N m) and sigma_w_rate (N/s, N/s, N m/s) on the force sensor's
    wrench and rate. Noise needs a key: ``rollout(..., key=...)``.
    control_period_steps (static int >= 0): 0 evaluates the control continuously, inside the
    vector field; p > 0 samples it every p steps (period p dt) and holds it (zero-order hold).
    A horizon that is not a whole number of periods ends with a shorter last period.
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
        """Number of integration steps; a trajectory has ``n_steps + 1`` samples."""
        return int(round(self.horizon / self.dt))

    def times(self) -> np.ndarray:
        """Sample times ``k * dt`` for ``k = 0 .. n_steps``, shape (n_steps + 1,)."""
        return np.arange(self.n_steps + 1) * self.dt


def paper_scenario(**overrides) -> Scenario:
    """The paper's case with the assumed timing: a 2 s move, 3 s horizon, dt = 1 ms."""
    return Scenario(**overrides)
