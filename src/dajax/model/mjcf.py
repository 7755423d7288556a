"""MJCF (MuJoCo XML) text of the dual-arm system, built from a [`DualArm`][dajax.DualArm].

The string is meant for cross-checking dajax's dynamics against MuJoCo and for viewing the arms.
This module only writes text: it never imports mujoco, so dajax itself does not depend on it.
"""

from __future__ import annotations

import numpy as np

#: Slices of ``qpos``, ``qvel`` and every nv-sized vector of the model from ``dual_arm_mjcf``.
FOLLOWER_QPOS = slice(0, 3)
LEADER_QPOS = slice(3, 6)
#: Joint names in ``qpos`` order: the follower (arm a) first, then the leader (arm b).
JOINT_NAMES = ("a1", "a2", "a3", "b1", "b2", "b3")

_CAPSULE_RADIUS = 0.02  # [m], visual only: geoms carry no mass and take part in no contact
_COLOURS = {"a": (0.2, 0.4, 0.8, 1.0), "b": (0.8, 0.3, 0.2, 1.0)}  # follower blue, leader red


def _num(x) -> str:
    """Format a scalar so that MuJoCo parses back exactly the same double."""
    return repr(float(np.asarray(x, dtype=float)))


def _vec(*xs) -> str:
    return " ".join(_num(x) for x in xs)


def _link(prefix: str, i: int, length: float, mass: float, inertia: float, pos: str) -> str:
    """Open link ``i``'s body: its hinge, its inertial and a visual capsule (body left open)."""
    # Every joint is a hinge about z, so each body's angular velocity is always along z and only the
    # zz entry of its inertia tensor enters the kinetic energy (w^T I w = I_zz w_z^2); the x and y
    # entries only matter for rotations the joints do not allow. They are set equal to I_zz,
    # a valid MuJoCo inertia (positive, satisfies the triangle inequality) for any I_zz > 0.
    return (
        f'<body name="{prefix}{i}" pos="{pos}">'
        f'<joint name="{prefix}{i}" type="hinge" axis="0 0 1" limited="false"'
        f' damping="0" armature="0" frictionloss="0" stiffness="0"/>'
        f'<inertial pos="{_vec(length / 2, 0, 0)}" mass="{_num(mass)}"'
        f' diaginertia="{_vec(inertia, inertia, inertia)}"/>'
        f'<geom type="capsule" fromto="{_vec(0, 0, 0, length, 0, 0)}"'
        f' size="{_num(_CAPSULE_RADIUS)}"'
        f' contype="0" conaffinity="0" mass="0" rgba="{_vec(*_COLOURS[prefix])}"/>'
    )


def _arm(prefix: str, arm, payload=None) -> str:
    lengths = np.asarray(arm.lengths, dtype=float).reshape(3)
    masses = np.asarray(arm.masses, dtype=float).reshape(3)
    inertias = np.asarray(arm.inertias, dtype=float).reshape(3)
    base = np.asarray(arm.base, dtype=float).reshape(2)
    parts = []
    for i in range(3):
        pos = _vec(base[0], base[1], 0) if i == 0 else _vec(lengths[i - 1], 0, 0)
        parts.append(_link(prefix, i + 1, lengths[i], masses[i], inertias[i], pos))
    l3 = lengths[2]
    parts.append(f'<site name="{prefix}_tip" pos="{_vec(l3, 0, 0)}"/>')
    if payload is not None:
        L_o = float(np.asarray(payload.length, dtype=float))
        m_o = float(np.asarray(payload.mass, dtype=float))
        I_o = float(np.asarray(payload.inertia, dtype=float))
        # No <joint>: the payload is welded to link 3, along its axis, past the leader's end point.
        parts.append(
            f'<body name="payload" pos="{_vec(l3 + L_o / 2, 0, 0)}">'
            f'<inertial pos="0 0 0" mass="{_num(m_o)}" diaginertia="{_vec(I_o, I_o, I_o)}"/>'
            f'<geom type="box" size="{_vec(L_o / 2, 0.03, 0.03)}" contype="0" conaffinity="0"'
            f' mass="0" rgba="0.3 0.7 0.3 1"/>'
            # (the contact frame x_c: at the far end, turned by pi to face the follower)
            f'<site name="contact_point" pos="{_vec(L_o / 2, 0, 0)}" quat="0 0 0 1"/>'
            f"</body>"
        )
    parts.append("</body>" * 3)
    return "\n".join(parts)


def dual_arm_mjcf(system, dt: float = 1e-3) -> str:
    """MJCF string of ``system``'s two arms in the vertical x-y plane (y up, gravity along -y).

    SI units: lengths m, masses kg, inertias kg m^2 about each link's centre, ``dt`` s.
    Hinges about z, relative angles, CCW positive, joint 1 measured from +x.
    Joint order in ``qpos``/``qvel``: follower (arm a) ``a1, a2, a3`` then leader (arm b)
    ``b1, b2, b3``, i.e. ``FOLLOWER_QPOS`` = ``0:3`` and ``LEADER_QPOS`` = ``3:6``.
    The payload is a jointless body welded to the leader's link 3. RK4, no contacts, no
    joint damping, armature, friction or limits; geoms are visual and massless.

    Args:
        system: the ``DualArm``.
        dt: the timestep MuJoCo integrates with, s.

    Returns:
        The MJCF XML text.
    """
    g = float(np.asarray(system.gravity, dtype=float))
    return f"""<mujoco model="dajax_dual_arm">
<compiler angle="radian" inertiafromgeom="false" autolimits="true" boundmass="0" boundinertia="0"/>
<option timestep="{_num(dt)}" integrator="RK4" gravity="{_vec(0, -g, 0)}">
<flag contact="disable"/>
</option>
<worldbody>
{_arm("a", system.follower)}
{_arm("b", system.leader, system.payload)}
</worldbody>
</mujoco>
"""
