"""Physical parameters of the dual-arm system (SI units throughout)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ..core._pytree import pytree_dataclass, set_field
from ..core._validate import as_float_array, finite_array, is_concrete, positive_array

SCHEMES = (
    "force_position",
    "force_position_decoupled",
    "position_position",
    "position_position_feedforward",
)
FORCE_SCHEMES = SCHEMES[:2]


def check_scheme(scheme) -> str:
    """Return ``scheme`` if it is one of :data:`SCHEMES`, else raise ``ValueError``."""
    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}; valid schemes are {', '.join(SCHEMES)}")
    return scheme


@pytree_dataclass
class Arm:
    """A planar 3-link arm with a point mass and a rotational inertia at each link's middle.

    lengths [m], masses [kg], inertias [kg m^2] about each link's centre: shape (3,).
    base [m]: position of joint 1 in the world frame, shape (2,).
    """

    lengths: jax.Array
    masses: jax.Array
    inertias: jax.Array
    base: jax.Array

    def __post_init__(self):
        for name in ("lengths", "masses", "inertias"):
            set_field(self, name, positive_array(f"Arm.{name}", getattr(self, name), (3,)))
        set_field(self, "base", finite_array("Arm.base", self.base, (2,)))


@pytree_dataclass
class Payload:
    """The carried object, welded to the leader's last link along its axis.

    length [m] (from the leader's end point to the contact point), mass [kg],
    inertia [kg m^2] about its centre: scalars.
    """

    length: jax.Array
    mass: jax.Array
    inertia: jax.Array

    def __post_init__(self):
        for name in ("length", "mass", "inertia"):
            set_field(self, name, positive_array(f"Payload.{name}", getattr(self, name), ()))


def per_joint_array(name: str, value) -> jax.Array:
    """``value`` as a float array of shape (3,), a scalar repeated for each joint; raises
    ``ValueError`` naming ``name`` for anything else."""
    if isinstance(value, jax.Array):
        value = jnp.broadcast_to(value, (3,)) if value.ndim == 0 else value
    elif np.ndim(value) == 0:
        value = [value] * 3
    return as_float_array(name, value, (3,))


def torque_limit_array(name: str, value) -> jax.Array:
    """Per-joint torque limits [N m], shape (3,): each > 0, inf meaning unlimited."""
    arr = per_joint_array(name, value)
    if is_concrete(arr) and not np.all(np.asarray(arr) > 0):  # NaN fails too
        raise ValueError(f"{name} must be > 0 (inf for no limit), got {np.asarray(arr)!r}")
    return arr


@pytree_dataclass
class DualArm:
    """Leader (arm b, grasps the payload) and follower (arm a, touches it through a spring).

    K_pp: diagonal contact stiffness (N/m, N/m, N m/rad), shape (3,).
    gravity: magnitude [m/s^2] along -y, scalar (0 is allowed).
    tau_max_a, tau_max_b: the follower's and the leader's per-joint torque limits [N m],
    shape (3,) (a scalar is broadcast), each > 0; inf (the default) is unlimited. The motors
    deliver a commanded ``tau`` exactly up to 0.9 ``tau_max`` in magnitude and saturate
    smoothly (C², below ``tau_max``) beyond (``dajax.saturate``). Only the plant's limits
    act; a controller model's are ignored (the controllers do not know them).
    """

    leader: Arm
    follower: Arm
    payload: Payload
    K_pp: jax.Array
    gravity: jax.Array = 9.81
    tau_max_a: jax.Array = math.inf
    tau_max_b: jax.Array = math.inf

    def __post_init__(self):
        for name, cls in (("leader", Arm), ("follower", Arm), ("payload", Payload)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(
                    f"DualArm.{name} must be a {cls.__name__}, got {getattr(self, name)!r}"
                )
        set_field(self, "K_pp", positive_array("DualArm.K_pp", self.K_pp, (3,)))
        g = finite_array("DualArm.gravity", self.gravity, ())
        if not isinstance(g, jax.core.Tracer) and float(g) < 0:
            raise ValueError(
                f"DualArm.gravity is a magnitude along -y and must be >= 0, got {float(g)}"
            )
        set_field(self, "gravity", g)
        for name in ("tau_max_a", "tau_max_b"):
            set_field(self, name, torque_limit_array(f"DualArm.{name}", getattr(self, name)))


#: Table 1 of the paper: one link set for both arms, and the object.
PAPER_LINKS = dict(lengths=(1.0, 1.0, 0.5), masses=(2.0, 2.0, 1.0), inertias=(0.2, 0.2, 0.1))
PAPER_PAYLOAD = dict(length=0.134, mass=0.5, inertia=0.04)
#: Assumed: the follower's base makes the layout a mirror image about the object's start centre.
PAPER_BASE_DISTANCE = 2 * 1.346
#: Assumed contact stiffness: stiff sensor for force control, soft material for position control.
STIFF_K_PP = (1000.0, 1000.0, 100.0)
SOFT_K_PP = (100.0, 100.0, 10.0)


def paper_system(scheme: str = "force_position") -> DualArm:
    """Table 1 with the assumed layout and the contact stiffness suited to ``scheme``."""
    check_scheme(scheme)
    return DualArm(
        leader=Arm(**PAPER_LINKS, base=(0.0, 0.0)),
        follower=Arm(**PAPER_LINKS, base=(PAPER_BASE_DISTANCE, 0.0)),
        payload=Payload(**PAPER_PAYLOAD),
        K_pp=STIFF_K_PP if scheme in FORCE_SCHEMES else SOFT_K_PP,
        gravity=9.81,
    )
