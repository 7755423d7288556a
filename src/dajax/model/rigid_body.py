"""Rigid-body dynamics of a tree of hinge joints, read from a MuJoCo model.

A ``RigidBodyTree`` (``dajax.model.body_tree``, which reads one from MuJoCo) holds each
body's place in the tree, its offset from its parent, its hinge (if any) and its inertia.
The functions below are pure JAX and jittable,
and each of them reads the ``Kinematics`` that ``kinematics(tree, q)`` computes once:

* ``kinematics``: each body's world pose and hinge axis;
* ``site_pose`` and ``site_jacobian``: a site's world pose and its 6 x nv Jacobian, in
  the layout of MuJoCo's ``mj_jacSite`` (linear rows first, then angular);
* ``mass_matrix``: M(q) by the composite-rigid-body algorithm;
* ``inverse_dynamics`` and ``bias_forces``: by recursive Newton-Euler; the bias is MuJoCo's
  ``qfrc_bias`` (Coriolis, centrifugal and gravity terms).

The recursions over the tree are ``lax.scan`` loops over the bodies, not Python loops that
JAX would unroll: XLA compiles one body's work, whatever the number of bodies (the engine
benchmark, ``benchmarks/engines.py``, measured the unrolled form's gradient at 68 s to
compile for two 7-DOF arms).

All spatial quantities are taken in world coordinates about the world origin, so the
recursions only add: a hinge's motion axis is ``(a, r x a)`` for a unit axis ``a`` through
a point ``r``, and a body's spatial inertia about the origin is the sum of its parts'.
The dtype of every result follows ``q``'s: float32 and float64 both work, and nothing
here changes JAX's configuration.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .body_tree import RigidBodyTree
from .rotations import skew


class Kinematics(NamedTuple):
    """A tree's pose at joint angles ``q``, from which the dynamics below are computed.

    Attributes:
        q: the joint angles, shape (nv,), rad.
        xpos: each body's frame origin in the world, shape (nb, 3), m.
        xmat: each body's frame in the world, shape (nb, 3, 3).
        motion: each body's hinge as a spatial motion axis (angular; linear at the world
            origin), shape (nb, 6), zero for a welded body.
    """

    q: jax.Array
    xpos: jax.Array
    xmat: jax.Array
    motion: jax.Array


def _cast(tree: RigidBodyTree, q) -> RigidBodyTree:
    """``tree`` with every array in ``q``'s floating dtype."""
    dtype = jnp.result_type(q)
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), tree)


def _axis_rotation(axis, angle):
    """Rotation by ``angle`` about the unit ``axis`` (Rodrigues); the identity for a zero
    axis."""
    K = skew(axis)
    return jnp.eye(3, dtype=axis.dtype) + jnp.sin(angle) * K + (1 - jnp.cos(angle)) * (K @ K)


def _indices(values: tuple) -> tuple[jax.Array, jax.Array]:
    """``(clipped, valid)``: indices with -1 replaced by 0, and which were not -1."""
    v = np.asarray(values, dtype=int).reshape(-1)
    return jnp.asarray(np.maximum(v, 0)), jnp.asarray(v >= 0)


def kinematics(tree: RigidBodyTree, q: jax.Array) -> Kinematics:
    """Each body's world frame (MuJoCo's ``xpos``, ``xmat``) and hinge axis, by one
    ``lax.scan`` down the tree (parents come first).

    Args:
        tree: the tree.
        q: joint angles, shape (nv,), rad.

    Returns:
        The ``Kinematics``.
    """
    t = _cast(tree, q)
    parent, has_parent = _indices(t.parent)
    dof, has_dof = _indices(t.body_dof)
    angle = jnp.where(has_dof, q[dof] - t.qpos0[dof], 0.0) if tree.nv else jnp.zeros(len(parent))
    eye = jnp.eye(3, dtype=t.pos.dtype)

    def body(frames, i):
        xpos, xmat = frames
        R_p = jnp.where(has_parent[i], xmat[parent[i]], eye)
        p_p = jnp.where(has_parent[i], xpos[parent[i]], 0.0)
        R, x = R_p @ t.rot[i], p_p + R_p @ t.pos[i]
        R_j = R @ _axis_rotation(t.axis[i], angle[i])  # (about the hinge, through its anchor)
        x = x + (R - R_j) @ t.anchor[i]
        return (xpos.at[i].set(x), xmat.at[i].set(R_j)), None

    nb = len(tree.parent)
    start = (jnp.zeros((nb, 3), t.pos.dtype), jnp.zeros((nb, 3, 3), t.pos.dtype))
    (xpos, xmat), _ = jax.lax.scan(body, start, jnp.arange(nb))
    a = jnp.einsum("bij,bj->bi", xmat, t.axis)
    r = xpos + jnp.einsum("bij,bj->bi", xmat, t.anchor)
    return Kinematics(q, xpos, xmat, jnp.concatenate([a, jnp.cross(r, a)], axis=-1))


def _site_index(tree: RigidBodyTree, site) -> int:
    if isinstance(site, str):
        if site not in tree.site_names:
            raise ValueError(f"no site named {site!r}; the sites are {tree.site_names}")
        return tree.site_names.index(site)
    return int(site)


def site_pose(tree: RigidBodyTree, kin: Kinematics, site) -> tuple[jax.Array, jax.Array]:
    """A site's frame in the world (MuJoCo's ``site_xpos`` and ``site_xmat``).

    Args:
        tree: the tree.
        kin: its ``kinematics`` at the joint angles.
        site: the site's name or index (static).

    Returns:
        ``(xpos, xmat)``: its origin, shape (3,), m, and rotation, shape (3, 3).
    """
    s = _site_index(tree, site)
    t = _cast(tree, kin.q)
    b = t.site_body[s]
    if b < 0:  # (a site of the world)
        return t.site_pos[s], t.site_rot[s]
    return kin.xpos[b] + kin.xmat[b] @ t.site_pos[s], kin.xmat[b] @ t.site_rot[s]


def _ancestors(tree: RigidBodyTree, body: int) -> list[int]:
    """``body`` and the bodies above it."""
    chain = []
    while body >= 0:
        chain.append(body)
        body = tree.parent[body]
    return chain


def site_jacobian(tree: RigidBodyTree, kin: Kinematics, site) -> jax.Array:
    """The Jacobian of a site's velocity, in the world frame.

    Args:
        tree: the tree.
        kin: its ``kinematics`` at the joint angles.
        site: the site's name or index (static).

    Returns:
        Shape (6, nv): rows 0-2 map q' to the site's linear velocity (m/s per rad/s),
        rows 3-5 to its angular velocity, as MuJoCo's ``mj_jacSite`` (jacp over jacr).
    """
    s = _site_index(tree, site)
    p, _ = site_pose(tree, kin, s)
    chain = [i for i in _ancestors(tree, tree.site_body[s]) if tree.body_dof[i] >= 0]
    columns = jnp.zeros((tree.nv, 6), dtype=kin.motion.dtype)
    if chain:
        angular = kin.motion[jnp.array(chain), :3]
        linear = kin.motion[jnp.array(chain), 3:] + jnp.cross(angular, p)  # v_p = v_O + w x p
        dofs = jnp.array([tree.body_dof[i] for i in chain])
        columns = columns.at[dofs].set(jnp.concatenate([linear, angular], axis=-1))
    return columns.T


def _spatial_inertias(t: RigidBodyTree, kin: Kinematics):
    """Each body's spatial inertia about the world origin, shape (nb, 6, 6)."""
    c = kin.xpos + jnp.einsum("bij,bj->bi", kin.xmat, t.com)
    I_c = kin.xmat @ t.inertia @ jnp.swapaxes(kin.xmat, -1, -2)
    C = skew(c.T).transpose(2, 0, 1)  # (skew of each row of c)
    m = t.mass[:, None, None]
    top = jnp.concatenate([I_c - m * (C @ C), m * C], axis=-1)
    bottom = jnp.concatenate([-m * C, m * jnp.eye(3, dtype=c.dtype)], axis=-1)
    return jnp.concatenate([top, bottom], axis=-2)


def _up_the_tree(tree: RigidBodyTree, values: jax.Array) -> jax.Array:
    """Each body's value plus those of every body below it (children before parents), by
    one reverse ``lax.scan``: composite inertias, and the forces the joints carry."""
    parent, has_parent = _indices(tree.parent)

    def body(acc, i):
        return acc.at[parent[i]].add(jnp.where(has_parent[i], acc[i], 0.0)), None

    out, _ = jax.lax.scan(body, values, jnp.arange(len(tree.parent)), reverse=True)
    return out


def _dof_bodies(tree: RigidBodyTree) -> np.ndarray:
    """The body of each degree of freedom, shape (nv,)."""
    return np.array([tree.body_dof.index(d) for d in range(tree.nv)], dtype=int)


def mass_matrix(tree: RigidBodyTree, kin: Kinematics) -> jax.Array:
    """The joint-space mass matrix, by the composite-rigid-body algorithm.

    Args:
        tree: the tree.
        kin: its ``kinematics`` at the joint angles.

    Returns:
        M(q), shape (nv, nv), kg m^2, armature included (MuJoCo's ``qM``, dense).
    """
    t = _cast(tree, kin.q)
    composite = _up_the_tree(tree, _spatial_inertias(t, kin))
    bodies = _dof_bodies(tree)
    S = kin.motion[bodies]  # (nv, 6)
    G = S @ jnp.einsum("kij,kj->ki", composite[bodies], S).T  # G[j, k] = S_j . I_C(k) S_k
    above = np.zeros((tree.nv, tree.nv), dtype=bool)  # above[j, k]: j's body is above k's
    for k, b in enumerate(bodies):
        for i in _ancestors(tree, b):
            if tree.body_dof[i] >= 0:
                above[tree.body_dof[i], k] = True
    M = jnp.where(above, G, 0) + jnp.where(above.T & ~np.eye(tree.nv, dtype=bool), G.T, 0)
    return M + jnp.diag(t.armature)


def _cross_motion(v, u):
    """The spatial cross product ``v x u`` of motion vectors (angular first), batched."""
    w, l = v[..., :3], v[..., 3:]
    return jnp.concatenate(
        [jnp.cross(w, u[..., :3]), jnp.cross(w, u[..., 3:]) + jnp.cross(l, u[..., :3])], axis=-1
    )


def _cross_force(v, f):
    """The spatial cross product ``v x* f`` of a motion and a force (moment first), batched."""
    w, l = v[..., :3], v[..., 3:]
    return jnp.concatenate(
        [jnp.cross(w, f[..., :3]) + jnp.cross(l, f[..., 3:]), jnp.cross(w, f[..., 3:])], axis=-1
    )


def inverse_dynamics(
    tree: RigidBodyTree, kin: Kinematics, qd: jax.Array, qdd: jax.Array
) -> jax.Array:
    """The joint torques that give ``qdd``, by recursive Newton-Euler.

    Args:
        tree: the tree.
        kin: its ``kinematics`` at the joint angles.
        qd: joint velocities, shape (nv,), rad/s.
        qdd: joint accelerations, shape (nv,), rad/s^2.

    Returns:
        tau = M(q) qdd + bias(q, qd), shape (nv,), N m.
    """
    t = _cast(tree, kin.q)
    parent, has_parent = _indices(t.parent)
    dof, has_dof = _indices(t.body_dof)
    rate = jnp.where(has_dof, qd[dof], 0.0)
    accel = jnp.where(has_dof, qdd[dof], 0.0)
    # The world accelerates upwards at -gravity: the bodies then feel their weight.
    a_world = jnp.concatenate([jnp.zeros(3, dtype=kin.motion.dtype), -t.gravity])

    def body(va, i):
        v, a = va
        v_p = jnp.where(has_parent[i], v[parent[i]], 0.0)
        a_p = jnp.where(has_parent[i], a[parent[i]], a_world)
        S = kin.motion[i]
        v_i = v_p + S * rate[i]
        a_i = a_p + _cross_motion(v_i, S) * rate[i] + S * accel[i]
        return (v.at[i].set(v_i), a.at[i].set(a_i)), None

    nb = len(tree.parent)
    zeros = jnp.zeros((nb, 6), kin.motion.dtype)
    (v, a), _ = jax.lax.scan(body, (zeros, zeros), jnp.arange(nb))
    inertia = _spatial_inertias(t, kin)
    f = jnp.einsum("bij,bj->bi", inertia, a) + _cross_force(v, jnp.einsum("bij,bj->bi", inertia, v))
    f = _up_the_tree(tree, f)
    bodies = _dof_bodies(tree)
    return jnp.einsum("ki,ki->k", kin.motion[bodies], f[bodies]) + t.armature * qdd


def bias_forces(tree: RigidBodyTree, kin: Kinematics, qd: jax.Array) -> jax.Array:
    """Coriolis, centrifugal and gravity torques (MuJoCo's ``qfrc_bias``).

    Args:
        tree: the tree.
        kin: its ``kinematics`` at the joint angles.
        qd: joint velocities, shape (nv,), rad/s.

    Returns:
        bias(q, qd), shape (nv,), N m: the torques that hold the joints at zero
        acceleration.
    """
    return inverse_dynamics(tree, kin, qd, jnp.zeros_like(qd))
