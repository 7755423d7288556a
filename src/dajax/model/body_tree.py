"""A tree of rigid bodies joined by hinges, read from a MuJoCo model (MJCF or URDF).

``read_tree`` reads MuJoCo's bodies as they are; ``tree_from_mujoco`` also folds every body
without a joint into the body it is welded to, which leaves the dynamics as they were with
fewer bodies for the recursions of ``dajax.model.rigid_body`` to visit.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from ..core._pytree import pytree_dataclass


@pytree_dataclass(static=("parent", "body_dof", "site_body", "site_names", "joint_names"))
class RigidBodyTree:
    """A tree of rigid bodies, each welded to its parent or hinged to it by one joint.

    Bodies are numbered in MuJoCo's order without the world body (MuJoCo's body ``i + 1``
    is body ``i`` here), so that a parent always comes before its children. SI units.

    Attributes:
        parent: each body's parent body, -1 for the world, tuple of nb ints.
        body_dof: each body's degree of freedom, -1 for a welded body, tuple of nb ints.
        site_body: each site's body, tuple of ns ints.
        site_names: the sites' names, tuple of ns str.
        joint_names: the joints' names in dof order, tuple of nv str.
        pos: each body's frame origin in its parent's frame, shape (nb, 3), m.
        rot: each body's frame in its parent's frame, shape (nb, 3, 3).
        axis: each hinge's unit axis in its body's frame, shape (nb, 3), zero when welded.
        anchor: a point of each hinge's axis in its body's frame, shape (nb, 3), m.
        qpos0: the joint angle of each dof at which its body has the offset ``rot``,
            shape (nv,), rad (MuJoCo's ``qpos0``, the joint's ``ref``).
        armature: added to each diagonal entry of M, shape (nv,), kg m^2.
        mass: shape (nb,), kg.
        com: each body's centre of mass in its frame, shape (nb, 3), m.
        inertia: each body's inertia tensor about its centre of mass in its frame, shape
            (nb, 3, 3), kg m^2.
        site_pos: each site's position in its body's frame, shape (ns, 3), m.
        site_rot: each site's frame in its body's frame, shape (ns, 3, 3).
        gravity: the gravitational acceleration in the world frame, shape (3,), m/s^2.
    """

    parent: tuple
    body_dof: tuple
    site_body: tuple
    site_names: tuple
    joint_names: tuple
    pos: jax.Array
    rot: jax.Array
    axis: jax.Array
    anchor: jax.Array
    qpos0: jax.Array
    armature: jax.Array
    mass: jax.Array
    com: jax.Array
    inertia: jax.Array
    site_pos: jax.Array
    site_rot: jax.Array
    gravity: jax.Array

    @property
    def nv(self) -> int:
        """The number of degrees of freedom."""
        return len(self.joint_names)


def read_tree(model) -> RigidBodyTree:
    """Read the kinematic tree and the inertia of a compiled MuJoCo model, body for body.

    MuJoCo parses both MJCF and URDF, so either gives a ``model``. Geoms, actuators,
    passive forces (damping, springs) and contacts are ignored; armature is kept.

    Args:
        model: a ``mujoco.MjModel`` whose joints are all hinges, at most one per body.

    Returns:
        The ``RigidBodyTree``, one body per MuJoCo body but the world (MuJoCo's body
        ``i + 1`` is body ``i``), its arrays float64 NumPy arrays.

    Raises:
        ValueError: naming the joint, for a joint that is not a hinge or a second joint
            on a body; for a body with gravity compensation.
    """
    import mujoco

    def name(kind, i):
        return mujoco.mj_id2name(model, kind, i) or f"#{i}"

    def rotation(quat):
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, np.asarray(quat, dtype=float))
        return R.reshape(3, 3)

    hinge = mujoco.mjtJoint.mjJNT_HINGE
    nb = model.nbody - 1
    body_dof, axis, anchor = [-1] * nb, np.zeros((nb, 3)), np.zeros((nb, 3))
    for j in range(model.njnt):
        joint = name(mujoco.mjtObj.mjOBJ_JOINT, j)
        b = int(model.jnt_bodyid[j])
        if model.jnt_type[j] != hinge:
            kind = mujoco.mjtJoint(model.jnt_type[j]).name
            raise ValueError(f"joint {joint!r} is of type {kind}; only hinge joints are supported")
        if model.body_jntnum[b] > 1:
            body = name(mujoco.mjtObj.mjOBJ_BODY, b)
            raise ValueError(f"joint {joint!r}: body {body!r} has more than one joint")
        if model.body_gravcomp[b] != 0:
            body = name(mujoco.mjtObj.mjOBJ_BODY, b)
            raise ValueError(f"joint {joint!r}: body {body!r} has gravity compensation")
        body_dof[b - 1] = int(model.jnt_dofadr[j])
        axis[b - 1], anchor[b - 1] = model.jnt_axis[j], model.jnt_pos[j]

    gravity = np.array(model.opt.gravity, dtype=float)
    if model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_GRAVITY:
        gravity[:] = 0.0
    iframe = [rotation(model.body_iquat[b]) for b in range(1, model.nbody)]
    dof_joint = [int(model.dof_jntid[d]) for d in range(model.nv)]
    return RigidBodyTree(
        parent=tuple(int(p) - 1 for p in model.body_parentid[1:]),
        body_dof=tuple(body_dof),
        site_body=tuple(int(b) - 1 for b in model.site_bodyid),
        site_names=tuple(name(mujoco.mjtObj.mjOBJ_SITE, s) for s in range(model.nsite)),
        joint_names=tuple(name(mujoco.mjtObj.mjOBJ_JOINT, j) for j in dof_joint),
        pos=np.array(model.body_pos[1:], dtype=float),
        rot=np.stack([rotation(model.body_quat[b]) for b in range(1, model.nbody)]),
        axis=axis,
        anchor=anchor,
        qpos0=np.array([model.qpos0[model.jnt_qposadr[j]] for j in dof_joint], dtype=float),
        armature=np.array(model.dof_armature, dtype=float),
        mass=np.array(model.body_mass[1:], dtype=float),
        com=np.array(model.body_ipos[1:], dtype=float),
        inertia=np.stack(
            [R * d @ R.T for R, d in zip(iframe, np.asarray(model.body_inertia[1:], dtype=float))]
        ),
        site_pos=np.array(model.site_pos, dtype=float).reshape(-1, 3),
        site_rot=np.stack([rotation(q) for q in model.site_quat]).reshape(-1, 3, 3),
        gravity=gravity,
    )


def tree_from_mujoco(model) -> RigidBodyTree:
    """Read a compiled MuJoCo model into the tree the dynamics run on: ``read_tree``'s,
    with every welded body folded into the body it is welded to (``fold_welded``).

    Args:
        model: a ``mujoco.MjModel`` whose joints are all hinges, at most one per body.

    Returns:
        The ``RigidBodyTree``; its sites keep MuJoCo's order.

    Raises:
        ValueError: as ``read_tree``.
    """
    return fold_welded(read_tree(model))


def fold_welded(tree: RigidBodyTree) -> RigidBodyTree:
    """The same mechanism with fewer bodies: a body without a joint whose parent is a body
    becomes part of it (its mass, centre and inertia added, its sites and children moved
    onto it). Bodies welded to the world stay, as the roots of their subtrees.

    Args:
        tree: a tree.

    Returns:
        The folded tree: every body but the roots has a joint.
    """
    nb = len(tree.parent)
    host, offset = [0] * nb, [None] * nb  # (the body each folds into, and its frame there)
    mass, com, inertia = np.array(tree.mass), np.array(tree.com), np.array(tree.inertia)
    pos, rot = np.array(tree.pos), np.array(tree.rot)
    for i, p in enumerate(tree.parent):
        if p >= 0 and tree.body_dof[i] < 0:  # (folded into its parent's host)
            p_h, R_h = offset[p]
            host[i], offset[i] = host[p], (p_h + R_h @ pos[i], R_h @ rot[i])
            h = host[i]
            c_i = offset[i][0] + offset[i][1] @ com[i]
            I_i = offset[i][1] @ inertia[i] @ offset[i][1].T
            mass[h], com[h], inertia[h] = combined_inertia(
                mass[h], com[h], inertia[h], mass[i], c_i, I_i
            )
        else:
            host[i], offset[i] = i, (np.zeros(3), np.eye(3))
            if p >= 0:  # (placed on its parent's host)
                p_h, R_h = offset[p]
                pos[i], rot[i] = p_h + R_h @ pos[i], R_h @ rot[i]
    kept = [i for i in range(nb) if host[i] == i]
    new = {old: k for k, old in enumerate(kept)}
    site_pos, site_rot = np.array(tree.site_pos), np.array(tree.site_rot)
    for s, b in enumerate(tree.site_body):
        if b >= 0:
            p_h, R_h = offset[b]
            site_pos[s], site_rot[s] = p_h + R_h @ site_pos[s], R_h @ site_rot[s]
    pick = np.array(kept, dtype=int)
    return dataclasses.replace(
        tree,
        parent=tuple(-1 if tree.parent[i] < 0 else new[host[tree.parent[i]]] for i in kept),
        body_dof=tuple(tree.body_dof[i] for i in kept),
        site_body=tuple(-1 if b < 0 else new[host[b]] for b in tree.site_body),
        pos=pos[pick],
        rot=rot[pick],
        axis=np.asarray(tree.axis)[pick],
        anchor=np.asarray(tree.anchor)[pick],
        mass=mass[pick],
        com=com[pick],
        inertia=inertia[pick],
        site_pos=site_pos,
        site_rot=site_rot,
    )


def combined_inertia(m1, c1, I1, m2, c2, I2):
    """The mass, centre and inertia of two rigid parts as one body.

    Args:
        m1: the first part's mass, kg.
        c1: its centre, in a common frame, shape (3,), m.
        I1: its inertia about its centre, in that frame, shape (3, 3), kg m^2.
        m2: the second part's mass, kg.
        c2: its centre, shape (3,), m.
        I2: its inertia about its centre, shape (3, 3), kg m^2.

    Returns:
        ``(m, c, I)``: the total mass, the common centre, and the inertia about it (the
        parallel-axis theorem); the first part's own when the total mass is zero.
    """
    m = m1 + m2
    if m <= 0:
        return m, c1, I1
    c = (m1 * c1 + m2 * c2) / m

    def shifted(mass, inertia, centre):  # (the parallel-axis theorem)
        d = centre - c
        return inertia + mass * (d @ d * np.eye(3) - np.outer(d, d))

    return m, c, shifted(m1, I1, c1) + shifted(m2, I2, c2)
