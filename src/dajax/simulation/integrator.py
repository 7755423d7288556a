"""An integrator's failure or the controller's? Classic RK4's stability at the linearised
closed loop's poles.

A rollout integrates the closed loop with RK4 at ``scenario.dt``. A mode ``e^{lambda t}``
then grows per step by ``R(lambda dt)``, ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24``: a mode
that decays in continuous time (``Re lambda < 0``) but has ``|R(lambda dt)| > 1`` blows up
in the simulation only. Such gains are not unstable; the step is too long for them.

[`pole_report`][dajax.pole_report] linearises the closed loop (``jax.jacfwd`` of its vector field)
at the start state, the reference held at its start, with the controllers' ``model``, and returns
its poles with both verdicts. The poles of a frozen pose are a heuristic for the moving
system: they explain a divergence at the start, or one whose fastest modes do not change
much along the move (the force loop's do not: its poles are set by the gains).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..model.controllers import follower_law
from ..model.gains import Gains
from ..model.scenario import Scenario
from ..model.system import DualArm
from .plant import _controller, _plant_terms, _split
from .rollouts import check_rollout_inputs
from .start_state import _start
from .stepping import closed_loop_field, held_torque_field


def rk4_growth(z: jax.Array) -> jax.Array:
    """How much classic RK4 multiplies a mode ``e^{lambda t}`` per step: ``|R(lambda dt)|``.

    Args:
        z: ``lambda dt``, complex, any shape, dimensionless.

    Returns:
        ``|1 + z + z^2/2 + z^3/6 + z^4/24|``, shaped as ``z``.
    """
    return jnp.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)


class PoleReport(NamedTuple):
    """The linearised closed loop at the start, and the two verdicts on a divergence.

    What RK4 integrates is the closed loop, or under digital control the plant with the
    torques held.

    Attributes:
        poles: the eigenvalues of the closed loop's Jacobian, shape (12,), complex, 1/s.
        fastest: the largest pole modulus of what RK4 integrates, scalar, 1/s.
        growth: the largest ``|R(lambda dt)|`` over the decaying poles of what RK4
            integrates, scalar, dimensionless.
        unstable: a pole has ``Re lambda > 0``, bool scalar: the gains fail, whatever the
            step (under digital control, the continuous loop's verdict, which sampling can
            only make worse).
        integrator_limited: not ``unstable``, yet ``growth > 1 + GROWTH_TOLERANCE``, bool
            scalar: the step fails, and a shorter ``dt`` would not diverge here.
    """

    poles: jax.Array
    fastest: jax.Array
    growth: jax.Array
    unstable: jax.Array
    integrator_limited: jax.Array


#: ``Re lambda`` above this fraction of ``|lambda|`` counts as unstable, and an RK4 growth
#: above ``1 + GROWTH_TOLERANCE`` as amplifying (rounding of the eigenvalue solver, not a
#: growing mode, below them: an undamped plant's poles give a growth of 1 +- 1e-16).
UNSTABLE_TOLERANCE = 1e-9
GROWTH_TOLERANCE = 1e-9


def pole_report(
    system: DualArm,
    gains: Gains,
    scenario: Scenario,
    scheme,
    *,
    model: DualArm | None = None,
) -> PoleReport:
    """The poles of the closed loop linearised at the start of ``scenario``, and their verdicts.

    Without measurement noise, the reference held at its start. One gain set; ``jax.vmap``
    it for a batch.

    Args:
        system: the plant.
        gains: one gain set.
        scenario: the scenario; its ``dt`` and ``control_period_steps`` set what RK4
            integrates.
        scheme: a name of ``dajax.SCHEMES`` or a follower law.
        model: the system the controllers believe in (default: the plant).

    Returns:
        The [`PoleReport`][dajax.PoleReport].

    Raises:
        ValueError: for the inputs ``dajax.rollout`` refuses.
    """
    # (a key, so that a noisy scenario passes: the linearised loop is the noise-free one)
    check_rollout_inputs(system, gains, scenario, scheme, model, None, jax.random.key(0))
    return _pole_report(system, gains, scenario, system if model is None else model, scheme)


@partial(jax.jit, static_argnames=("scheme",))
def _pole_report(system, gains, scenario, model, scheme) -> PoleReport:
    start = _start(system, model, scenario)
    x0, t0 = start.x0, jnp.zeros((), start.x0.dtype)
    closed = closed_loop_field(system, gains, scenario, scheme, model=model)
    poles = jnp.linalg.eigvals(jax.jacfwd(lambda x: closed(t0, x))(x0))
    integrated = poles
    if scenario.control_period_steps > 0:
        control = _controller(
            system, model, gains, scenario, follower_law(scheme), start.qr0, start.qrf
        )
        tau_a, tau_b = control(t0, _split(x0), _plant_terms(system, x0))[:2]

        plant = held_torque_field(system, tau_a, tau_b)
        integrated = jnp.linalg.eigvals(jax.jacfwd(lambda x: plant(t0, x)[0])(x0))
    unstable = jnp.any(poles.real > UNSTABLE_TOLERANCE * jnp.max(jnp.abs(poles)))
    fastest = jnp.max(jnp.abs(integrated))
    decaying = integrated.real <= UNSTABLE_TOLERANCE * fastest
    growth = jnp.max(jnp.where(decaying, rk4_growth(integrated * scenario.dt), 0.0))
    limited = ~unstable & (growth > 1.0 + GROWTH_TOLERANCE)
    return PoleReport(poles, fastest, growth, unstable, limited)


def divergence_verdict(report: PoleReport, dt: float) -> str:
    """One sentence on a diverged rollout's cause, from the PoleReport of its gains.

    Args:
        report: the PoleReport.
        dt: the rollout's step, s.

    Returns:
        The sentence.
    """
    if bool(report.unstable):
        worst = float(jnp.max(report.poles.real))
        return (
            f"the linearised closed loop at the start is unstable (a pole at Re = {worst:.3g} "
            "1/s): the gains' failure, whatever the step"
        )
    if bool(report.integrator_limited):
        return (
            f"the linearised closed loop is stable, but RK4 at dt = {dt:g} s amplifies a "
            f"decaying mode by {float(report.growth):.3g} per step (its fastest pole: "
            f"{float(report.fastest):.3g} 1/s): the integrator's failure, not the gains'; "
            "by the poles at the start, a shorter dt would not diverge"
        )
    return (
        "the linearised closed loop at the start is stable and RK4 integrates it: the "
        "divergence comes from the move (a pose or coupling the start does not have) or "
        "from digital control's sampling"
    )
