"""Two serial arms from a model file (MJCF or URDF), carrying one object: the paper's
reduced model for any geometry.

The leader (arm b) grasps the object rigidly: its mass, centre and inertia are added to the
body of the leader's tool, so the leader's dynamics absorb the object's. The follower (arm a)
touches the object through a compliant sensor between its tool frame and the object's
contact frame (fixed to the leader's tool body): the wrench is ``K * e``, ``K`` diagonal over
the task's axes and ``e`` the follower tool's offset from the contact frame, its orientation
part the rotation vector ``log(R_a R_c^T)``.

The task space is the plane ``(x, y, phi)`` when every joint axis of both arms is parallel
(then the arms move in planes normal to that axis), else SE(3), ``(x, y, z, rx, ry, rz)``,
both in the world frame.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..core._pytree import pytree_dataclass
from .body_tree import RigidBodyTree, combined_inertia, fold_welded, read_tree
from .rigid_body import (
    Kinematics,
    bias_forces,
    kinematics,
    mass_matrix,
    site_jacobian,
    site_pose,
)
from .rotations import log_map

#: The task spaces, by name: their number of axes.
TASKS = {"plane": 3, "se3": 6}
#: Joint axes count as parallel when their cross product is below this.
PARALLEL_TOLERANCE = 1e-9


@pytree_dataclass(static=("follower_dofs", "leader_dofs", "sites", "task", "source"))
class LoadedSystem:
    """Two arms of a model file, the leader's object merged into its tool's body.

    Attributes:
        tree: the model's rigid bodies, the object included.
        stiffness: the sensor's diagonal stiffness over the task's axes, shape (3,) in the
            plane (N/m, N/m, N m/rad) or (6,) in SE(3) (N/m x3, N m/rad x3).
        plane: the task frame, rows ``(e1, e2, n)``: the plane's two axes and its normal
            (the joints' common axis), shape (3, 3); the world's axes in SE(3).
        follower_dofs: the follower's degrees of freedom in the tree, tuple of ints.
        leader_dofs: the leader's, tuple of ints.
        sites: the tree's site indices of ``(follower tool, leader tool, contact)``.
        task: ``"plane"`` or ``"se3"``.
        source: the model file it was read from, for messages.
    """

    tree: RigidBodyTree
    stiffness: jax.Array
    plane: jax.Array
    follower_dofs: tuple
    leader_dofs: tuple
    sites: tuple
    task: str
    source: str

    @property
    def n_task(self) -> int:
        """The number of task axes: 3 in the plane, 6 in SE(3)."""
        return TASKS[self.task]


@pytree_dataclass
class RigidPayload:
    """The carried object, welded to the leader's tool.

    Attributes:
        mass: kg, > 0.
        com: its centre of mass in the leader's tool frame, shape (3,), m.
        inertia: its inertia tensor about its centre, in the tool frame, shape (3, 3),
            kg m^2, symmetric positive definite.
    """

    mass: jax.Array
    com: jax.Array
    inertia: jax.Array


def load_system(
    path,
    follower_tool: str,
    leader_tool: str,
    stiffness,
    *,
    contact: str | None = None,
    payload: RigidPayload | None = None,
    task: str | None = None,
) -> LoadedSystem:
    """Read two arms from a model file.

    Args:
        path: an MJCF (``.xml``) or URDF (``.urdf``) file; MuJoCo parses both.
        follower_tool: the follower's tool frame: a site's name, else a body's.
        leader_tool: the leader's tool frame (where it grasps the object): likewise.
        stiffness: the sensor's stiffness over the task's axes, shape (3,) or (6,), > 0.
        contact: the object's contact frame, a site or body fixed to the leader's tool
            (no joint between them); None: the leader's tool frame itself.
        payload: the object, merged into the leader tool's body; None when the model
            file has it already (welded there).
        task: ``"plane"`` or ``"se3"``; None: the plane where every joint axis is parallel.

    Returns:
        The ``LoadedSystem``.

    Raises:
        ValueError: naming the file and what is wrong: a missing or malformed file, a frame
            it does not have, a joint that is not a hinge, arms that share joints, an arm
            with fewer joints than the task has axes, a payload without mass, a stiffness
            of the wrong size or not positive.
    """
    source = str(path)
    model = _mujoco_model(source)
    try:
        tree = read_tree(model)
    except ValueError as err:
        raise ValueError(f"{source}: {err}") from None
    tree, follower = _frame(tree, model, follower_tool, source, "follower_tool")
    tree, leader = _frame(tree, model, leader_tool, source, "leader_tool")
    tree, touch = (
        (tree, leader) if contact is None else _frame(tree, model, contact, source, "contact")
    )
    tree = fold_welded(tree)  # (after the frames: a body named as a frame is a site of its own)
    follower_dofs, leader_dofs = _arm_joints(tree, follower, leader, touch, contact, source)
    if payload is not None:
        tree = _with_payload(tree, leader, payload, source)
    plane = _plane(model, follower_dofs + leader_dofs)
    if task is None:
        task = "se3" if plane is None else "plane"
    if task not in TASKS:
        raise ValueError(f"task must be one of {sorted(TASKS)}, got {task!r}")
    if task == "plane" and plane is None:
        raise ValueError(f"{source}: task 'plane' needs every joint axis parallel; they are not")
    n = TASKS[task]
    for name, dofs in (("follower", follower_dofs), ("leader", leader_dofs)):
        if len(dofs) < n:
            raise ValueError(
                f"{source}: the {name} has {len(dofs)} joints, fewer than the {n} axes of "
                f"the task ({task}): it cannot reach every pose"
            )
    K = np.asarray(stiffness, dtype=float)
    if K.shape != (n,) or not np.all(np.isfinite(K)) or not np.all(K > 0):
        raise ValueError(f"stiffness must be {n} finite values > 0 ({task}), got {stiffness!r}")
    return LoadedSystem(
        tree=tree,
        stiffness=K,
        plane=np.eye(3) if plane is None else plane,
        follower_dofs=follower_dofs,
        leader_dofs=leader_dofs,
        sites=(follower, leader, touch),
        task=task,
        source=source,
    )


def _arm_joints(tree: RigidBodyTree, follower: int, leader: int, touch: int, contact, source):
    """The follower's and the leader's joints (from their tools' sites), checked: the contact
    fixed to the leader's tool, no joint shared, and no joint of neither arm."""
    follower_dofs, leader_dofs = _dofs(tree, follower), _dofs(tree, leader)
    if _dofs(tree, touch) != leader_dofs:
        raise ValueError(f"{source}: contact {contact!r} is not fixed to the leader's tool")
    if set(follower_dofs) & set(leader_dofs):
        raise ValueError(f"{source}: the follower's and the leader's tools share joints")
    others = sorted(set(range(tree.nv)) - set(follower_dofs) - set(leader_dofs))
    if others:
        names = ", ".join(repr(tree.joint_names[d]) for d in others)
        raise ValueError(f"{source}: joints {names} move neither arm's tool; remove them")
    return follower_dofs, leader_dofs


def _mujoco_model(source: str):
    """The compiled MuJoCo model of a file, or a ValueError naming it."""
    try:
        import mujoco
    except ImportError as err:  # pragma: no cover (mujoco is installed with dajax[models])
        raise ValueError(f"{source}: reading a model file needs mujoco ({err})") from None
    if not Path(source).is_file():
        raise ValueError(f"{source}: no such model file")
    try:
        return mujoco.MjModel.from_xml_path(source)
    except ValueError as err:  # (MuJoCo's parser and compiler errors)
        said = " ".join(str(err).split())
        raise ValueError(f"{source}: not a model MuJoCo can read: {said}") from None


def _frame(tree: RigidBodyTree, model, name: str, source: str, key: str):
    """``(tree, site index)`` of a frame named as a site, else as a body (then added as a
    site at the body's origin)."""
    import mujoco

    if name in tree.site_names:
        site = tree.site_names.index(name)
    else:
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) - 1
        if body < 0:
            raise ValueError(
                f"{source}: {key} {name!r} is neither a site nor a body of the model "
                f"(its sites: {', '.join(tree.site_names) or 'none'})"
            )
        tree = dataclasses.replace(
            tree,
            site_body=(*tree.site_body, body),
            site_names=(*tree.site_names, name),
            site_pos=np.concatenate([np.asarray(tree.site_pos).reshape(-1, 3), np.zeros((1, 3))]),
            site_rot=np.concatenate([np.asarray(tree.site_rot).reshape(-1, 3, 3), np.eye(3)[None]]),
        )
        site = len(tree.site_names) - 1
    return tree, site


def _dofs(tree: RigidBodyTree, site: int) -> tuple[int, ...]:
    """The degrees of freedom between the world and a site's body, root first."""
    dofs, body = [], tree.site_body[site]
    while body >= 0:
        if tree.body_dof[body] >= 0:
            dofs.append(tree.body_dof[body])
        body = tree.parent[body]
    return tuple(reversed(dofs))


def _with_payload(tree: RigidBodyTree, site: int, payload: RigidPayload, source: str):
    """``tree`` with the payload's inertia added to the body of ``site`` (the leader's
    tool), the payload given in the site's frame."""
    m = float(np.asarray(payload.mass))
    if not np.isfinite(m) or m <= 0:
        raise ValueError(f"{source}: payload.mass must be > 0 kg, got {payload.mass!r}")
    body = tree.site_body[site]
    R_s, p_s = np.asarray(tree.site_rot[site]), np.asarray(tree.site_pos[site])
    c_p = p_s + R_s @ np.asarray(payload.com, dtype=float).reshape(3)
    I_p = R_s @ np.asarray(payload.inertia, dtype=float).reshape(3, 3) @ R_s.T
    mass, com, inertia = np.array(tree.mass), np.array(tree.com), np.array(tree.inertia)
    mass[body], com[body], inertia[body] = combined_inertia(
        mass[body], com[body], inertia[body], m, c_p, I_p
    )
    return dataclasses.replace(tree, mass=mass, com=com, inertia=inertia)


def _plane(model, dofs: tuple[int, ...]) -> np.ndarray | None:
    """The task frame ``(e1, e2, n)`` when every hinge axis of ``dofs`` is parallel to one
    ``n`` (at MuJoCo's reference pose; rotations about parallel axes keep them parallel),
    else None. ``e1`` is the world's x axis projected on the plane (else its y axis)."""
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    axes = np.array([data.xaxis[model.dof_jntid[d]] for d in dofs])
    n = axes[0] / np.linalg.norm(axes[0])
    if np.max(np.linalg.norm(np.cross(axes, n), axis=1)) > PARALLEL_TOLERANCE:
        return None
    if n[np.argmax(np.abs(n))] < 0:  # (n signed so that its largest component is > 0)
        n = -n
    for world in np.eye(3):
        e1 = world - (world @ n) * n
        if np.linalg.norm(e1) > 0.1:
            break
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(n, e1), n])


def _task_rows(system: LoadedSystem, linear, angular):
    """A world-frame linear and angular 3-vector (or 3 x k block) in the task's axes."""
    P = jnp.asarray(system.plane, linear.dtype)
    if system.task == "plane":
        return jnp.concatenate([(P[:2] @ linear), (P[2:] @ angular)])
    return jnp.concatenate([P @ linear, P @ angular])


def contact_offset(system: LoadedSystem, kin: Kinematics) -> jax.Array:
    """The follower tool's offset from the object's contact frame, in the task's axes.

    Args:
        system: the system.
        kin: the tree's kinematics at every joint angle of the model
            (``kinematics(system.tree, q)``).

    Returns:
        ``e``, shape (n_task,): the position difference (m) and the rotation vector
        ``log(R_a R_c^T)`` (rad), in the task frame.
    """
    follower, _, touch = system.sites
    p_a, R_a = site_pose(system.tree, kin, follower)
    p_c, R_c = site_pose(system.tree, kin, touch)
    return _task_rows(system, p_a - p_c, log_map(R_a @ R_c.T))


def contact_wrench(system: LoadedSystem, kin: Kinematics) -> jax.Array:
    """The wrench the follower applies to the object, ``w = K * e``.

    Args:
        system: the system.
        kin: the tree's kinematics.

    Returns:
        ``w``, shape (n_task,): forces (N) and moments (N m) in the task's axes.
    """
    return jnp.asarray(system.stiffness, kin.q.dtype) * contact_offset(system, kin)


def task_jacobian(system: LoadedSystem, kin: Kinematics, which: int) -> jax.Array:
    """The Jacobian of a frame's velocity in the task's axes over all joints.

    Args:
        system: the system.
        kin: the tree's kinematics.
        which: 0 the follower's tool, 1 the leader's tool, 2 the contact frame (static).

    Returns:
        Shape (n_task, nv).
    """
    J = site_jacobian(system.tree, kin, system.sites[which])
    return _task_rows(system, J[:3], J[3:])


def joint_forces(system: LoadedSystem, q: jax.Array, qd: jax.Array):
    """The model's mass matrix, bias and the contact's joint forces at one state.

    Args:
        system: the system.
        q: every joint angle, shape (nv,), rad.
        qd: every joint velocity, shape (nv,), rad/s.

    Returns:
        ``(M, bias, tau_contact)``: shape (nv, nv) kg m^2, (nv,) N m, and (nv,) N m, the
        sensor's generalised force: ``-J_a^T w`` on the follower's joints and ``J_c^T w``
        on the leader's, for ``M q'' + bias = tau + tau_contact``.
    """
    kin = kinematics(system.tree, q)
    w = contact_wrench(system, kin)
    tau_contact = (task_jacobian(system, kin, 2) - task_jacobian(system, kin, 0)).T @ w
    return mass_matrix(system.tree, kin), bias_forces(system.tree, kin, qd), tau_contact


def tool_pose_ik(system: LoadedSystem, q: jax.Array, which: int, target, iterations: int = 30):
    """The joint angles that put a tool frame at a target pose, by damped Gauss-Newton from
    ``q`` on that arm's joints (the other arm's stay), in the task's axes.

    Args:
        system: the system.
        q: every joint angle to start from, shape (nv,), rad.
        which: 0 the follower's tool, 1 the leader's (static).
        target: ``(p, R)``: the position, shape (3,), m, and the rotation, shape (3, 3).
        iterations: Gauss-Newton steps (static).

    Returns:
        ``(q, residual)``: the joint angles, shape (nv,), and the largest entry of the
        remaining pose error in the task's axes (m, rad).
    """
    dofs = np.asarray(system.follower_dofs if which == 0 else system.leader_dofs)
    p_t, R_t = (jnp.asarray(x, q.dtype) for x in target)

    def error(q):
        kin = kinematics(system.tree, q)
        p, R = site_pose(system.tree, kin, system.sites[which])
        return _task_rows(system, p_t - p, log_map(R_t @ R.T)), kin

    def step(q, _):
        e, kin = error(q)
        J = task_jacobian(system, kin, which)[:, dofs]
        damping = 1e-6 * jnp.eye(J.shape[0], dtype=q.dtype)
        dq = J.T @ jnp.linalg.solve(J @ J.T + damping, e)
        return q.at[dofs].add(dq), None

    q, _ = jax.lax.scan(step, jnp.asarray(q), None, length=iterations)
    return q, jnp.max(jnp.abs(error(q)[0]))
