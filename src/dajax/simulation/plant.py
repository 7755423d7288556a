"""The plant in the loop: its state's rates under the applied torques, the actuators'
saturation, the sensors and their noise, and the controllers wired to them."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core._linalg import mv, solve3
from ..model.controllers import (
    Measurement,
    leader_command,
    leader_reference,
    leader_torque,
    measured_terms,
    takes_terms,
)
from ..model.dynamics import StateTerms, state_terms
from ..model.scenario import Scenario
from ..model.system import DualArm


def _plant_terms(system: DualArm, x: jax.Array) -> StateTerms:
    """The plant's ``StateTerms`` at the state ``x`` (12,)."""
    return state_terms(system, *_split(x))


def _wrench(system: DualArm, terms: StateTerms) -> jax.Array:
    """The contact wrench ``K_pp dx`` [N, N, N m] (3,) at the plant's ``terms``
    ([`contact_wrench`][dajax.contact_wrench])."""
    return system.K_pp * terms.dx


def _plant_rates(system: DualArm, x: jax.Array, tau_a, tau_b, terms: StateTerms) -> jax.Array:
    """Time derivative (12,) of the plant state ``x`` under torques ``tau_a``, ``tau_b``;
    ``terms = _plant_terms(system, x)``."""
    w = _wrench(system, terms)
    qdd_a = solve3(terms.H_a, tau_a - mv(terms.J_a.T, w) - terms.b_a)
    qdd_b = solve3(terms.H_b, tau_b + mv(terms.J_c.T, w) - terms.b_b)
    return jnp.concatenate([x[3:6], qdd_a, x[9:12], qdd_b])


#: Knee of the actuator saturation, as a fraction of the limit: torques up to
#: ``SATURATION_KNEE * tau_max`` in magnitude pass unchanged.
SATURATION_KNEE = 0.9


def saturate(tau: jax.Array, tau_max: jax.Array) -> jax.Array:
    """The torque an actuator delivers for a commanded ``tau``, elementwise: a smooth saturation.

    With the knee ``k = SATURATION_KNEE * tau_max``: the identity for ``|tau| <= k``; beyond
    it ``sign(tau) (k + w u / sqrt(1 + u^2))`` with ``w = tau_max - k`` and
    ``u = (|tau| - k) / w``. That meets the identity at the knee in value, slope and
    curvature (twice continuously differentiable) and stays below ``tau_max``. Where
    ``tau_max`` is inf it is the identity, and values and gradients stay finite.

    Args:
        tau: commanded torques, shape (3,), N m.
        tau_max: the limits, shape (3,), N m, each > 0 or inf.

    Returns:
        The delivered torques, shape (3,), N m.
    """
    unlimited = jnp.isinf(tau_max)
    safe = jnp.where(unlimited, 1.0, tau_max)
    knee = SATURATION_KNEE * safe
    width = safe - knee
    u = (jnp.abs(tau) - knee) / width
    beyond = jnp.sign(tau) * (knee + width * u / jnp.sqrt(1.0 + u * u))
    return jnp.where(unlimited | (u <= 0), tau, beyond)


#: Width of one noise draw: the blocks (q_a, qd_a, q_b, qd_b, w, w_rate) of a Measurement.
NOISE_SIZE = 18


def _draw(key: jax.Array, k, dtype) -> jax.Array:
    """The standard-normal draw (18,) of sample ``k``."""
    return jax.random.normal(jax.random.fold_in(key, k), (NOISE_SIZE,), dtype)


def noise_draws(key: jax.Array, n_steps: int, dtype=None) -> jax.Array:
    """The standard-normal draws that a rollout given ``key`` reads for its measurement noise.

    Row k is ``normal(fold_in(key, k))``, so it depends on ``(key, k)`` alone. The rollout
    scales each block by its ``Scenario.sigma_*``.

    Args:
        key: a JAX PRNG key.
        n_steps: the rollout's number of steps.
        dtype: the rollout's float type (default: JAX's default float).

    Returns:
        The draws, shape (n_steps + 1, 18), dimensionless: columns are the blocks
        (q_a, qd_a, q_b, qd_b, w, w_rate) of a ``Measurement``, 3 each.
    """
    dtype = jnp.result_type(float) if dtype is None else dtype
    return jax.vmap(lambda k: _draw(key, k, dtype))(jnp.arange(n_steps + 1))


def _noise_scale(scenario: Scenario) -> jax.Array:
    """Standard deviations (18,) of the blocks of a noise draw."""
    s = scenario
    return jnp.concatenate(
        [s.sigma_q, s.sigma_qd, s.sigma_q, s.sigma_qd, s.sigma_w, s.sigma_w_rate]
    )


def _split(x: jax.Array) -> tuple[jax.Array, ...]:
    """``(q_a, qd_a, q_b, qd_b)``, (3,) each, of a state (12,)."""
    return x[0:3], x[3:6], x[6:9], x[9:12]


def _sense(system: DualArm, state, terms: StateTerms, noise) -> Measurement:
    """What the controllers read at the plant state ``_split(x)``, where the plant's terms
    are ``terms``: the joint states and the force sensor's wrench and rate, each plus its
    block of ``noise`` (18,) unless None."""
    q_a, qd_a, q_b, qd_b = state
    rate = mv(terms.J_a, qd_a) - mv(terms.J_c, qd_b)
    m = Measurement(q_a, qd_a, q_b, qd_b, _wrench(system, terms), system.K_pp * rate)
    if noise is None:
        return m
    return Measurement(*(a + n for a, n in zip(m, jnp.split(noise, 6))))


def _controller(system, model, gains, scenario, law, qr0, qrf):
    """``control(t, state, terms, noise) -> (tau_a, tau_b, tau_fb_a, tau_fb_b, q_ref)``: both
    controllers (the follower's ``law``) on the measurement at ``(t, state = _split(x))``,
    where the plant's terms are ``terms``, with the applied (saturated) torques. When the
    controllers read the plant's own state with their model the plant (no noise, ``model is
    system``), they reuse the plant's terms instead of computing them again."""

    def control(t, state, terms, noise=None):
        ref = leader_reference(qr0, qrf, scenario.motion_time, t)
        m = _sense(system, state, terms, noise)
        if noise is not None or model is not system:
            terms = measured_terms(model, m)
        v = leader_command(gains, ref, m.q_b, m.qd_b)
        tau_b, fb_b = leader_torque(terms, v, ref)
        if takes_terms(law):
            tau_a, fb_a = law(model, gains, scenario.w_d, v, m, terms=terms)
        else:
            tau_a, fb_a = law(model, gains, scenario.w_d, v, m)
        tau_a, tau_b = saturate(tau_a, system.tau_max_a), saturate(tau_b, system.tau_max_b)
        return tau_a, tau_b, fb_a, fb_b, ref.q

    return control
