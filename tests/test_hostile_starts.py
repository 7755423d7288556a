"""The tuner from hostile starts: diverging, huge, near-zero and overflowing gains, and an
optimiser that throws the gains out of range. It must return finite gains > 0 and say what
happened.

Same scenario and L-BFGS settings as tests/test_tuning.py, so that a worker running both
compiles the tuner's step once.
"""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import dajax
from dajax import tune

SHORT = dajax.paper_scenario(horizon=0.5, motion_time=0.5)
SCHEME = "force_position"
OBJECTIVE = dajax.objective(dajax.paper_system(), SHORT, SCHEME)
NAMES = ("K_pb", "K_db", "K_pf", "K_df")


def _uniform(value):
    return dajax.Gains(*(np.full(3, value),) * 4)


def _check_gains(gains):
    for name in NAMES:
        values = np.asarray(getattr(gains, name))
        assert values.shape == (3,), name
        assert np.all(np.isfinite(values)) and np.all(values > 0), (name, values)


@pytest.mark.slow
@pytest.mark.parametrize(
    "start, start_diverges",
    [
        # The coupled force loop at omega_f = 20 rad/s diverges at 0.35 s (test_tuning.py).
        (dajax.Gains.from_damping((10.0, 1.0), (20.0, 1.0), scheme="force_position"), True),
        (_uniform(1e8), True),  # K_df dt = 1e5: RK4 blows up in the first step
        (_uniform(1e-8), True),  # no feedback to speak of: the contact drifts off
    ],
    ids=["diverging", "huge", "near-zero"],
)
def test_hostile_start_gives_finite_gains_and_says_what_happened(start, start_diverges):
    system = dajax.paper_system()
    result = tune(OBJECTIVE, start, steps=3)
    _check_gains(result.gains)
    assert np.all(np.isfinite(result.history["cost"]))
    assert result.skipped == 0
    # The result is what it says: its cost is the cost of the gains it returns, and it is
    # the best of every cost met (no better gains were seen and dropped).
    tr = dajax.rollout(system, result.gains, SHORT, SCHEME)
    assert result.final_cost == pytest.approx(float(dajax.cost(tr, w_d=SHORT.w_d)), rel=1e-12)
    assert result.final_cost <= np.min(result.history["cost"])
    assert result.start_diverged is start_diverges
    diverged = bool(dajax.rollout(system, result.gains, SHORT, SCHEME).diverged)
    assert result.diverged is diverged
    assert f"cost {result.initial_cost:.4g} -> {result.final_cost:.4g}" in result.message
    if start_diverges:
        assert "the start gains diverge" in result.message
        said = "the returned ones do too" if diverged else "the returned ones do not"
        assert said in result.message
    else:
        assert "diverge" not in result.message


@pytest.mark.slow
def test_start_with_an_overflowing_cost_stops_and_returns_the_start():
    """Gains of 1e200: the effort term overflows to inf at the start, so there is no gradient
    to follow. The tuner stops at the first step instead of repeating it."""
    start = _uniform(1e200)
    result = tune(OBJECTIVE, start, steps=5)
    _check_gains(result.gains)
    for name in NAMES:
        np.testing.assert_allclose(getattr(result.gains, name), getattr(start, name), rtol=1e-12)
    assert result.skipped == 1 and len(result.history["cost"]) == 1
    assert not result.converged and result.final_cost == np.inf
    assert "stopped at step 1" in result.message
    assert "no gains met had a finite cost" in result.message


def _throw(updates, state, params):
    """Move every log-gain 800 away from 0: exp(log g + 800) = inf for g > 1, and
    exp(log g - 800) = 0 for g < 1, whatever the gradient."""
    return jax.tree.map(lambda p: jnp.where(p > 0, 800.0, -800.0), params), state


THROW = optax.GradientTransformation(lambda params: optax.EmptyState(), _throw)


@pytest.mark.parametrize("value", [2.0, 0.5], ids=["to-inf", "to-zero"])
def test_a_step_out_of_the_finite_gains_is_refused(value):
    """The step is refused, the run stops (the step would only repeat) and the start gains
    come back."""
    start = _uniform(value)
    result = tune(OBJECTIVE, start, steps=4, optimizer=THROW)
    _check_gains(result.gains)
    for name in NAMES:
        np.testing.assert_allclose(getattr(result.gains, name), getattr(start, name), rtol=1e-12)
    assert result.skipped == 1 and len(result.history["cost"]) == 1
    assert np.isfinite(result.final_cost) and result.final_cost == result.initial_cost
    assert "stopped at step 1" in result.message


@pytest.mark.slow
def test_from_a_diverging_start_the_tuner_escapes_the_divergence():
    """From the coupled force loop's unstable side (omega_f = 20 rad/s), three L-BFGS steps
    reach gains that run clean, at a small fraction of the start's cost."""
    start = dajax.Gains.from_damping(dajax.LEADER_PRESET, (20.0, 1.0), scheme="force_position")
    result = tune(OBJECTIVE, start, steps=3)
    assert result.start_diverged and not result.diverged
    assert result.final_cost < 0.05 * result.initial_cost
