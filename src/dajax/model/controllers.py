"""The leader's computed-torque controller and the follower's four control schemes.

Every function here is what the controller computes: it uses the ``model`` (a
:class:`~dajax.model.system.DualArm` the controller believes in), the measured joint states and,
in the force schemes, the sensor's wrench and wrench rate. Equations: model.md section 5.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core._linalg import mv, solve3
from .dynamics import StateTerms, state_terms
from .gains import Gains
from .system import DualArm


class Reference(NamedTuple):
    """Leader joint reference at one instant: angle, rate, acceleration, each (3,)."""

    q: jax.Array
    qd: jax.Array
    qdd: jax.Array


class Measurement(NamedTuple):
    """What the controllers read: joint states (3,) each, and the force sensor's
    wrench ``w`` and its rate ``w_rate`` (3,) each (used only by the force schemes); with
    measurement noise on, each reading includes its noise."""

    q_a: jax.Array
    qd_a: jax.Array
    q_b: jax.Array
    qd_b: jax.Array
    w: jax.Array
    w_rate: jax.Array


def leader_reference(q0: jax.Array, qf: jax.Array, motion_time, t) -> Reference:
    """Cubic joint-space move from ``q0`` to ``qf`` over ``motion_time`` [s], then a hold."""
    s = t / motion_time
    moving = s < 1.0
    s = jnp.where(moving, s, 1.0)
    dq = qf - q0
    return Reference(
        q=q0 + (3 * s**2 - 2 * s**3) * dq,
        qd=jnp.where(moving, (6 * s - 6 * s**2) / motion_time, 0.0) * dq,
        qdd=jnp.where(moving, (6 - 12 * s) / motion_time**2, 0.0) * dq,
    )


def leader_command(gains: Gains, ref: Reference, q_b, qd_b) -> jax.Array:
    """Commanded leader acceleration ``v = q''_r - K_db e' - K_pb e`` (eq. 10), (3,)."""
    return ref.qdd - gains.K_db * (qd_b - ref.qd) - gains.K_pb * (q_b - ref.q)


def leader_torque(terms: StateTerms, v: jax.Array, ref: Reference):
    """Computed torque ``tau_b = H*_hat v + b*_hat`` [N m], (3,), and its feedback part
    ``H*_hat (v - q''_r)``: what the PD adds to the reference's feedforward. ``terms``: the
    model's :class:`~dajax.model.dynamics.StateTerms` at the measurement."""
    return mv(terms.H_b, v) + terms.b_b, mv(terms.H_b, v - ref.qdd)


def measured_terms(model: DualArm, m: Measurement, terms: StateTerms | None = None) -> StateTerms:
    """The model's :class:`~dajax.model.dynamics.StateTerms` at the measured joint states: ``terms``
    when given (what the simulator already computed there), computed otherwise."""
    return state_terms(model, m.q_a, m.qd_a, m.q_b, m.qd_b) if terms is None else terms


def _contact_acceleration(terms: StateTerms, w, v):
    """Predicted contact acceleration ``x''_c*`` [m/s^2, rad/s^2] (3,) from the leader's
    predicted acceleration under wrench ``w``, plus the commanded ``v`` unless None."""
    a_b = solve3(terms.H_b, mv(terms.J_c.T, w)) + (0.0 if v is None else v)
    return mv(terms.J_c, a_b) + terms.Jd_c


def _force_torque(model, gains, w_d, v, m, terms, with_command: bool):
    """The force schemes' torque and feedback part; ``with_command`` adds the leader's
    commanded acceleration ``v`` to the predicted contact acceleration."""
    t = measured_terms(model, m, terms)
    xdd_c = _contact_acceleration(t, m.w, v if with_command else None)
    feedback = -(gains.K_df * m.w_rate + gains.K_pf * (m.w - w_d)) / model.K_pp
    tau = mv(t.H_a, solve3(t.J_a, xdd_c + feedback - t.Jd_a)) + t.b_a + mv(t.J_a.T, m.w)
    return tau, mv(t.H_a, solve3(t.J_a, feedback))


def force_position(model, gains, w_d, v, m, terms=None):
    """Force/position (eq. 18): the force PD on the sensor's wrench, the leader's motion
    predicted from the wrench alone (the paper's coupling)."""
    return _force_torque(model, gains, w_d, v, m, terms, with_command=False)


def force_position_decoupled(model, gains, w_d, v, m, terms=None):
    """Force/position with the leader's commanded acceleration ``v`` in the prediction, which
    removes the coupling."""
    return _force_torque(model, gains, w_d, v, m, terms, with_command=True)


def _position_command(model: DualArm, gains: Gains, w_d, m: Measurement, t: StateTerms):
    """The position schemes' task acceleration ``P*`` (3,) (eq. 20) from the contact offset."""
    dxd = mv(t.J_a, m.qd_a) - mv(t.J_c, m.qd_b)
    return -gains.K_pf * (model.K_pp * t.dx - w_d) - gains.K_df * model.K_pp * dxd


def position_position(model, gains, w_d, v, m, terms=None):
    """Position/position: ``tau_a = H_a J_a^-1 P* + b_a`` (the paper's eq. 21)."""
    t = measured_terms(model, m, terms)
    fb = mv(t.H_a, solve3(t.J_a, _position_command(model, gains, w_d, m, t)))
    return fb + t.b_a, fb


def position_position_feedforward(model, gains, w_d, v, m, terms=None):
    """Position/position with the force schemes' model feedforward, the wrench estimated as
    ``K_pp_hat dx``."""
    t = measured_terms(model, m, terms)
    P = _position_command(model, gains, w_d, m, t)
    w_hat = model.K_pp * t.dx
    xdd = _contact_acceleration(t, w_hat, v) + P
    tau = mv(t.H_a, solve3(t.J_a, xdd - t.Jd_a)) + t.b_a + mv(t.J_a.T, w_hat)
    return tau, mv(t.H_a, solve3(t.J_a, P))


#: Scheme name -> follower law. Every law has the signature
#: ``law(model, gains, w_d, v, m) -> (tau_a, tau_fb_a)``: the model the controller believes in
#: (a DualArm), the Gains, the desired wrench ``w_d`` (3,), the leader's commanded acceleration
#: ``v`` (3,) [rad/s^2], and the :class:`Measurement`; it returns the follower's torque and its
#: feedback part (what the gains add), (3,) each [N m]. These four also take ``terms=``, the
#: model's :class:`~dajax.model.dynamics.StateTerms` at the measurement, which the simulator passes
#: so that what the plant has computed is not computed again (:func:`takes_terms`).
FOLLOWER_LAWS = {
    "force_position": force_position,
    "force_position_decoupled": force_position_decoupled,
    "position_position": position_position,
    "position_position_feedforward": position_position_feedforward,
}


def follower_law(scheme):
    """The law of ``scheme``: a name of :data:`FOLLOWER_LAWS` or a callable with their
    signature (returned as it is). Raises ``ValueError`` for anything else."""
    if callable(scheme):
        return scheme
    if isinstance(scheme, str) and scheme in FOLLOWER_LAWS:
        return FOLLOWER_LAWS[scheme]
    raise ValueError(
        f"unknown scheme {scheme!r}; valid schemes are {', '.join(FOLLOWER_LAWS)}, "
        "or a follower law: a callable law(model, gains, w_d, v, measurement) -> "
        "(tau_a, tau_fb_a)"
    )


def check_law(scheme):
    """:func:`follower_law`, for a law that a compiled rollout is keyed on: a callable law
    must also be hashable (``ValueError`` naming its class otherwise)."""
    law = follower_law(scheme)
    try:
        hash(scheme)
    except TypeError:
        raise ValueError(
            f"a follower law must be hashable (jit keys the compiled rollout on it): got an "
            f"instance of {type(scheme).__name__}, which is not; pass a function, or make its "
            "class a frozen dataclass"
        ) from None
    return law


def takes_terms(law) -> bool:
    """Whether ``law`` is one of :data:`FOLLOWER_LAWS`, which accept ``terms=``; a user's law
    keeps the five-argument signature and is called with it."""
    return any(law is builtin for builtin in FOLLOWER_LAWS.values())
