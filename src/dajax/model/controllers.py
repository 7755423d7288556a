"""The leader's computed-torque controller and the follower's four control schemes.

Every function here is what the controller computes: it uses the ``model`` (a
[`DualArm`][dajax.DualArm] the controller believes in), the measured joint states and,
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
    """The leader's joint reference at one instant.

    Attributes:
        q: joint angles, shape (3,), rad.
        qd: joint rates, shape (3,), rad/s.
        qdd: joint accelerations, shape (3,), rad/s^2.
    """

    q: jax.Array
    qd: jax.Array
    qdd: jax.Array


class Measurement(NamedTuple):
    """What the controllers read; with measurement noise on, each reading includes its noise.

    Attributes:
        q_a: the follower's joint angles, shape (3,), rad.
        qd_a: the follower's joint rates, shape (3,), rad/s.
        q_b: the leader's joint angles, shape (3,), rad.
        qd_b: the leader's joint rates, shape (3,), rad/s.
        w: the force sensor's wrench on the payload, shape (3,), (N, N, N m); read only by
            the force schemes.
        w_rate: its rate, shape (3,), (N/s, N/s, N m/s); read only by the force schemes.
    """

    q_a: jax.Array
    qd_a: jax.Array
    q_b: jax.Array
    qd_b: jax.Array
    w: jax.Array
    w_rate: jax.Array


def leader_reference(q0: jax.Array, qf: jax.Array, motion_time, t) -> Reference:
    """The leader's reference: a cubic joint-space move from ``q0`` to ``qf``, then a hold.

    Args:
        q0: start joint angles, shape (3,), rad.
        qf: end joint angles, shape (3,), rad.
        motion_time: duration of the move, scalar, s.
        t: time, scalar, s.

    Returns:
        The ``Reference`` at ``t``.
    """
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
    """The leader's commanded acceleration ``v = q''_r - K_db e' - K_pb e`` (eq. 10).

    Args:
        gains: the gains (``K_pb``, ``K_db`` are used).
        ref: the leader's reference at this instant.
        q_b: the leader's measured joint angles, shape (3,), rad.
        qd_b: the leader's measured joint rates, shape (3,), rad/s.

    Returns:
        ``v``, shape (3,), rad/s^2.
    """
    return ref.qdd - gains.K_db * (qd_b - ref.qd) - gains.K_pb * (q_b - ref.q)


def leader_torque(terms: StateTerms, v: jax.Array, ref: Reference):
    """The leader's computed torque ``tau_b = H*_hat v + b*_hat``, and its feedback part.

    Args:
        terms: the model's ``StateTerms`` at the measurement.
        v: the commanded acceleration, shape (3,), rad/s^2.
        ref: the leader's reference at this instant.

    Returns:
        ``(tau_b, tau_fb_b)``, shape (3,) each, N m: the torque and ``H*_hat (v - q''_r)``,
        what the PD adds to the reference's feedforward.
    """
    return mv(terms.H_b, v) + terms.b_b, mv(terms.H_b, v - ref.qdd)


def measured_terms(model: DualArm, m: Measurement, terms: StateTerms | None = None) -> StateTerms:
    """The model's ``StateTerms`` at the measured joint states.

    Args:
        model: the system the controller believes in.
        m: the measurement.
        terms: what the simulator already computed there, returned as it is; None
            computes them.

    Returns:
        The ``StateTerms``.
    """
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
    """The force/position law (eq. 18): a force PD on the sensor's wrench.

    The leader's motion is predicted from the wrench alone (the paper's coupling).

    Args:
        model: the system the controller believes in.
        gains: the gains (``K_pf``, ``K_df`` are used).
        w_d: the desired contact wrench, shape (3,), (N, N, N m).
        v: the leader's commanded acceleration, shape (3,), rad/s^2.
        m: the measurement.
        terms: the model's ``StateTerms`` at the measurement, when already computed.

    Returns:
        ``(tau_a, tau_fb_a)``, shape (3,) each, N m: the follower's torque and its feedback
        part (what the gains add).
    """
    return _force_torque(model, gains, w_d, v, m, terms, with_command=False)


def force_position_decoupled(model, gains, w_d, v, m, terms=None):
    """The force/position law with the leader's command in the prediction, which decouples it.

    The predicted contact acceleration includes the leader's commanded acceleration ``v``.

    Args:
        model: the system the controller believes in.
        gains: the gains (``K_pf``, ``K_df`` are used).
        w_d: the desired contact wrench, shape (3,), (N, N, N m).
        v: the leader's commanded acceleration, shape (3,), rad/s^2.
        m: the measurement.
        terms: the model's ``StateTerms`` at the measurement, when already computed.

    Returns:
        ``(tau_a, tau_fb_a)``, shape (3,) each, N m: the follower's torque and its feedback
        part (what the gains add).
    """
    return _force_torque(model, gains, w_d, v, m, terms, with_command=True)


def _position_command(model: DualArm, gains: Gains, w_d, m: Measurement, t: StateTerms):
    """The position schemes' task acceleration ``P*`` (3,) (eq. 20) from the contact offset."""
    dxd = mv(t.J_a, m.qd_a) - mv(t.J_c, m.qd_b)
    return -gains.K_pf * (model.K_pp * t.dx - w_d) - gains.K_df * model.K_pp * dxd


def position_position(model, gains, w_d, v, m, terms=None):
    """The position/position law: ``tau_a = H_a J_a^-1 P* + b_a`` (the paper's eq. 21).

    Args:
        model: the system the controller believes in.
        gains: the gains (``K_pf``, ``K_df`` are used).
        w_d: the desired contact wrench, shape (3,), (N, N, N m).
        v: the leader's commanded acceleration, shape (3,), rad/s^2.
        m: the measurement.
        terms: the model's ``StateTerms`` at the measurement, when already computed.

    Returns:
        ``(tau_a, tau_fb_a)``, shape (3,) each, N m: the follower's torque and its feedback
        part (what the gains add).
    """
    t = measured_terms(model, m, terms)
    fb = mv(t.H_a, solve3(t.J_a, _position_command(model, gains, w_d, m, t)))
    return fb + t.b_a, fb


def position_position_feedforward(model, gains, w_d, v, m, terms=None):
    """The position/position law with the force schemes' model feedforward.

    The wrench is estimated as ``K_pp_hat dx`` from the measured joint angles.

    Args:
        model: the system the controller believes in.
        gains: the gains (``K_pf``, ``K_df`` are used).
        w_d: the desired contact wrench, shape (3,), (N, N, N m).
        v: the leader's commanded acceleration, shape (3,), rad/s^2.
        m: the measurement.
        terms: the model's ``StateTerms`` at the measurement, when already computed.

    Returns:
        ``(tau_a, tau_fb_a)``, shape (3,) each, N m: the follower's torque and its feedback
        part (what the gains add).
    """
    t = measured_terms(model, m, terms)
    P = _position_command(model, gains, w_d, m, t)
    w_hat = model.K_pp * t.dx
    xdd = _contact_acceleration(t, w_hat, v) + P
    tau = mv(t.H_a, solve3(t.J_a, xdd - t.Jd_a)) + t.b_a + mv(t.J_a.T, w_hat)
    return tau, mv(t.H_a, solve3(t.J_a, P))


#: Scheme name -> follower law. Every law has the signature
#: ``law(model, gains, w_d, v, m) -> (tau_a, tau_fb_a)``: the model the controller believes in
#: (a DualArm), the Gains, the desired wrench ``w_d`` (3,), the leader's commanded acceleration
#: ``v`` (3,) [rad/s^2], and the [`Measurement`][dajax.Measurement]; it returns the follower's
#: torque and its feedback part (what the gains add), (3,) each [N m]. These four also take
#: ``terms=``, the model's ``StateTerms`` at the measurement, which the simulator passes
#: so that what the plant has computed is not computed again (``takes_terms``).
FOLLOWER_LAWS = {
    "force_position": force_position,
    "force_position_decoupled": force_position_decoupled,
    "position_position": position_position,
    "position_position_feedforward": position_position_feedforward,
}


def follower_law(scheme):
    """The follower law of a scheme.

    Args:
        scheme: a name of [`FOLLOWER_LAWS`][dajax.FOLLOWER_LAWS], or a callable with their signature
            ``law(model, gains, w_d, v, measurement) -> (tau_a, tau_fb_a)``.

    Returns:
        The law: the table's entry, or ``scheme`` itself when it is callable.

    Raises:
        ValueError: if ``scheme`` is neither a known name nor callable.
    """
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
    """The follower law of a scheme that a compiled rollout is keyed on, so hashable.

    Args:
        scheme: as for [`follower_law`][dajax.follower_law].

    Returns:
        The law.

    Raises:
        ValueError: as [`follower_law`][dajax.follower_law], and naming the class of a law that is
            not hashable.
    """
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
    """Whether ``law`` is one of [`FOLLOWER_LAWS`][dajax.FOLLOWER_LAWS], which accept ``terms=``.

    A user's law keeps the five-argument signature and is called with it.

    Args:
        law: a follower law.

    Returns:
        True for a built-in law.
    """
    return any(law is builtin for builtin in FOLLOWER_LAWS.values())
