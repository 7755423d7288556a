"""The closed loop of a loaded system (two arms from a model file): RK4 in one ``lax.scan``.

The plant is ``M q'' + bias = tau + tau_contact`` over every joint of the model
(``dajax.model.loaded_system.joint_forces``, one block per arm); the follower runs a scheme of
``dajax.model.task_control`` on the exact state (no noise, continuous control, no torque
limits); the leader is the paper's computed torque in joint space, on a cubic move between
two joint vectors, which needs as many leader joints as task axes. This is the path that
shows the paper's cell to be one case of the general model: from the same start it gives
``dajax.rollout``'s trajectories (tests/test_loaded_rollouts.py). Divergence detection, the
leader's pose law, noise, digital control and limits come with the general rollout.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..model.controllers import leader_command, leader_reference
from ..model.loaded_system import LoadedSystem
from ..model.task_control import Posture, force_position, position_position, task_terms
from .stepping import _rk4_step, _scan_steps

#: The follower schemes a loaded system runs: name -> (law, its variant flag).
LOADED_SCHEMES = {
    "force_position": (force_position, {"decoupled": False}),
    "force_position_decoupled": (force_position, {"decoupled": True}),
    "position_position": (position_position, {"feedforward": False}),
    "position_position_feedforward": (position_position, {"feedforward": True}),
}


class LoadedTrajectory(NamedTuple):
    """A rollout of a loaded system, over the samples ``t_k = k dt``.

    Attributes:
        t: shape (N+1,), s.
        q: every joint angle, shape (N+1, nv), rad.
        qd: every joint rate, shape (N+1, nv), rad/s.
        wrench: the sensor's wrench, shape (N+1, n_task) (N, N m).
        tau: the applied torques of every joint, shape (N+1, nv), N m.
    """

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    wrench: jax.Array
    tau: jax.Array


def _field(system: LoadedSystem, gains, scheme: str, q_start, q_end, motion_time, w_d, posture):
    """``field(t, x) -> (x', (wrench, tau))`` of the closed loop, ``x = (q, q')``."""
    law, variant = LOADED_SCHEMES[scheme]
    F, L = np.asarray(system.follower_dofs), np.asarray(system.leader_dofs)
    nv = system.tree.nv
    K = jnp.asarray(system.stiffness)

    def field(t, x):
        q, qd = x[:nv], x[nv:]
        terms = task_terms(system, q, qd)
        w = K.astype(x.dtype) * terms.e
        ref = leader_reference(q_start, q_end, motion_time, t)
        v = leader_command(gains, ref, q[L], qd[L])
        tau_b = terms.M_b @ v + terms.b_b
        if law is force_position:
            w_rate = K.astype(x.dtype) * (terms.J_a @ qd[F] - terms.J_c @ qd[L])
            args = (w, w_rate, q[F], qd[F])
        else:
            args = (q[F], qd[F], qd[L])
        tau_a, _ = law(system, terms, gains, w_d, v, *args, posture=posture, **variant)
        # (the arms are separate subtrees: M is block diagonal, one block per arm)
        qdd_a = jnp.linalg.solve(terms.M_a, tau_a - terms.J_a.T @ w - terms.b_a)
        qdd_b = jnp.linalg.solve(terms.M_b, tau_b + terms.J_c.T @ w - terms.b_b)
        qdd = jnp.zeros(nv, x.dtype).at[F].set(qdd_a).at[L].set(qdd_b)
        tau = jnp.zeros(nv, x.dtype).at[F].set(tau_a).at[L].set(tau_b)
        return jnp.concatenate([qd, qdd]), (w, tau)

    return field


@partial(jax.jit, static_argnames=("scheme", "n_steps"))
def loaded_rollout(
    system: LoadedSystem,
    gains,
    scheme: str,
    x0: jax.Array,
    q_start: jax.Array,
    q_end: jax.Array,
    *,
    motion_time,
    dt,
    n_steps: int,
    w_d,
    posture: Posture | None = None,
) -> LoadedTrajectory:
    """Simulate a loaded system's closed loop by RK4.

    Args:
        system: the loaded system; its leader has as many joints as the task has axes.
        gains: with ``K_pb``, ``K_db`` (the leader's, per joint) and ``K_pf``, ``K_df``
            (the follower's, per task axis), a [`Gains`][dajax.Gains] in the plane.
        scheme: a name of ``LOADED_SCHEMES`` (static).
        x0: the start state ``(q, q')`` of every joint, shape (2 nv,), (rad, rad/s).
        q_start: the leader's reference at the start, shape (nl,), rad.
        q_end: at the end of its move, shape (nl,), rad.
        motion_time: the move's duration, s.
        dt: the step, s.
        n_steps: the number of steps (static).
        w_d: the desired wrench, shape (n_task,) (N, N m).
        posture: the null-space posture PD of a redundant follower, or None.

    Returns:
        The ``LoadedTrajectory``, ``n_steps + 1`` rows.
    """
    field = _field(system, gains, scheme, q_start, q_end, motion_time, jnp.asarray(w_d), posture)
    nv = system.tree.nv

    def step(x, k):
        x_new, out = _rk4_step(field, k * dt, x, dt)
        return x_new, (x, *out)

    x_end, (xs, w, tau) = _scan_steps(step, x0, n_steps, None)
    w_end, tau_end = field(n_steps * dt, x_end)[1]
    xs = jnp.concatenate([xs, x_end[None]])
    return LoadedTrajectory(
        t=jnp.arange(n_steps + 1) * dt,
        q=xs[:, :nv],
        qd=xs[:, nv:],
        wrench=jnp.concatenate([w, w_end[None]]),
        tau=jnp.concatenate([tau, tau_end[None]]),
    )
