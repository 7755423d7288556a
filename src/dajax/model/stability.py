"""The coupling that makes the paper's ``force_position`` scheme unstable at low force gain.

With the leader's acceleration left out of the follower's prediction, the force loop sees the
leader's PD as positive feedback through ``G = K_pp J_c H_b*^-1 J_c^T`` (docs/model.md §6).
Frozen at one pose, an isotropic force loop ``k_pf = omega_f^2`` is unstable whenever
``k_pf < lambda_max(G)``, for any leader gains and any force damping.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .dynamics import contact_jacobian, leader_dynamics
from .system import DualArm


@jax.jit  # (op by op, a first call compiled about 85 small programs)
def force_coupling_matrix(system: DualArm, q_b: jax.Array) -> jax.Array:
    """The force loop's coupling matrix ``G = K_pp J_c H_b*^-1 J_c^T`` at a leader pose.

    Args:
        system: the system.
        q_b: the leader's joint angles, shape (3,), rad.

    Returns:
        ``G``, shape (3, 3), 1/s^2.
    """
    J_c = contact_jacobian(system, q_b)
    H_b, _ = leader_dynamics(system, q_b, jnp.zeros_like(q_b))
    return system.K_pp[:, None] * (J_c @ jnp.linalg.solve(H_b, J_c.T))


def force_coupling_eigenvalues(system: DualArm, q_b) -> np.ndarray:
    """The eigenvalues of ``force_coupling_matrix``, ascending.

    ``G`` is similar to a symmetric positive-definite matrix, so they are real and positive.

    Args:
        system: the system.
        q_b: the leader's joint angles, shape (3,), rad.

    Returns:
        The eigenvalues, shape (3,), 1/s^2 (a NumPy array).
    """
    G = np.asarray(force_coupling_matrix(system, jnp.asarray(q_b)), float)
    return np.sort(np.linalg.eigvals(G).real)


def force_position_threshold(system: DualArm, q_b) -> float:
    """The lowest force-loop natural frequency at which ``force_position`` can be stable.

    For an isotropic force loop, frozen at the leader pose ``q_b``:
    ``omega_f = sqrt(lambda_max(G))`` with ``G`` the ``force_coupling_matrix``.

    Args:
        system: the system.
        q_b: the leader's joint angles, shape (3,), rad.

    Returns:
        ``omega_f``, rad/s (a Python float).
    """
    return float(np.sqrt(force_coupling_eigenvalues(system, q_b)[-1]))
