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
    """Check that ``scheme`` names one of the built-in schemes.

    Args:
        scheme: a name of [`SCHEMES`][dajax.SCHEMES].

    Returns:
        ``scheme`` itself.

    Raises:
        ValueError: if ``scheme`` is not in [`SCHEMES`][dajax.SCHEMES].
    """
    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}; valid schemes are {', '.join(SCHEMES)}")
    return scheme


@pytree_dataclass
class Arm:
    """A planar 3-link arm with a point mass and a rotational inertia at each link's middle.

    Attributes:
        lengths: link lengths, shape (3,), m, each > 0.
        masses: link masses, shape (3,), kg, each > 0.
        inertias: link inertias about each link's centre, shape (3,), kg m^2, each > 0.
        base: position of joint 1 in the world frame, shape (2,), m.

    Raises:
        ValueError: if a field has another shape, is not finite, or (but ``base``) is not > 0.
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

    Attributes:
        length: from the leader's end point to the contact point, scalar, m, > 0.
        mass: scalar, kg, > 0.
        inertia: about the object's centre, scalar, kg m^2, > 0.

    Raises:
        ValueError: if a field is not a finite scalar > 0.
    """

    length: jax.Array
    mass: jax.Array
    inertia: jax.Array

    def __post_init__(self):
        for name in ("length", "mass", "inertia"):
            set_field(self, name, positive_array(f"Payload.{name}", getattr(self, name), ()))


def per_joint_array(name: str, value) -> jax.Array:
    """A per-joint value as a float array of shape (3,), a scalar repeated for each joint.

    Args:
        name: what the value is called in the error message.
        value: a scalar or an array of shape (3,).

    Returns:
        The value as a float array, shape (3,).

    Raises:
        ValueError: naming ``name``, for a value of another shape or not a number.
    """
    if isinstance(value, jax.Array):
        value = jnp.broadcast_to(value, (3,)) if value.ndim == 0 else value
    elif np.ndim(value) == 0:
        value = [value] * 3
    return as_float_array(name, value, (3,))


def torque_limit_array(name: str, value) -> jax.Array:
    """Per-joint torque limits, each > 0, inf meaning unlimited.

    Args:
        name: what the value is called in the error message.
        value: a scalar or an array of shape (3,), N m.

    Returns:
        The limits as a float array, shape (3,), N m.

    Raises:
        ValueError: naming ``name``, for a limit that is not > 0 (NaN included) or of
            another shape.
    """
    arr = per_joint_array(name, value)
    if is_concrete(arr) and not np.all(np.asarray(arr) > 0):  # NaN fails too
        raise ValueError(f"{name} must be > 0 (inf for no limit), got {np.asarray(arr)!r}")
    return arr


@pytree_dataclass
class DualArm:
    """Leader (arm b, grasps the payload) and follower (arm a, touches it through a spring).

    The motors deliver a commanded torque exactly up to 0.9 ``tau_max`` in magnitude and
    saturate smoothly below ``tau_max`` beyond (``dajax.saturate``). Only the plant's
    limits act; those of a controller's model are ignored.

    Attributes:
        leader: arm b, which holds the payload.
        follower: arm a, which touches the payload through the contact spring.
        payload: the carried object.
        K_pp: diagonal contact stiffness, shape (3,), (N/m, N/m, N m/rad), each > 0.
        gravity: magnitude along -y, scalar, m/s^2, >= 0.
        tau_max_a: the follower's per-joint torque limits, shape (3,) (a scalar is
            broadcast), N m, each > 0; inf (the default) is unlimited.
        tau_max_b: the leader's per-joint torque limits, as ``tau_max_a``.

    Raises:
        ValueError: if ``leader`` or ``follower`` is not an ``Arm``, ``payload`` not a
            ``Payload``, or a number is out of its range or of another shape.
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
    """The paper's system: Table 1, the assumed layout, and the stiffness suited to ``scheme``.

    Both arms have the same links; the follower's base mirrors the leader's about the
    object's start centre. The force schemes get a stiff sensor, the position schemes a soft
    contact.

    Args:
        scheme: a name of ``dajax.SCHEMES``.

    Returns:
        The [`DualArm`][dajax.DualArm], without torque limits.

    Raises:
        ValueError: if ``scheme`` is not in ``dajax.SCHEMES``.
    """
    check_scheme(scheme)
    return DualArm(
        leader=Arm(**PAPER_LINKS, base=(0.0, 0.0)),
        follower=Arm(**PAPER_LINKS, base=(PAPER_BASE_DISTANCE, 0.0)),
        payload=Payload(**PAPER_PAYLOAD),
        K_pp=STIFF_K_PP if scheme in FORCE_SCHEMES else SOFT_K_PP,
        gravity=9.81,
    )
