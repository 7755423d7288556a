"""dajax (JAX) against numpy_reference (NumPy, written independently) over full rollouts."""

import numpy as np
import numpy_reference as reference
import pytest

import dajax

PARITY_ATOL = 1e-8  # float64, every field, whole 3 s horizon


def max_field_errors(tr, ref):
    return {
        name: float(np.max(np.abs(np.asarray(getattr(tr, name), float) - getattr(ref, name))))
        for name in dajax.Trajectory._fields
    }


def assert_scaled_parity(tr, ref):
    """|JAX - NumPy| <= PARITY_ATOL * max(1, max |field|), field by field: for runs whose
    fields reach thousands (torques near a singularity, states near the divergence bounds),
    where float64 rounding alone is of order 1e-16 times the field's size."""
    for name, err in max_field_errors(tr, ref).items():
        scale = max(1.0, float(np.max(np.abs(getattr(ref, name)))))
        assert err <= PARITY_ATOL * scale, (name, err, scale)


@pytest.mark.slow
@pytest.mark.parametrize("scheme", dajax.SCHEMES)
def test_parity_with_reference_over_full_horizon(scheme):
    system, scenario = dajax.paper_system(scheme), dajax.paper_scenario()
    gains = dajax.paper_gains("critical", scheme)
    tr = dajax.rollout(system, gains, scenario, scheme)
    ref = reference.rollout(system, gains, scenario, scheme)
    errors = max_field_errors(tr, ref)
    assert max(errors.values()) <= PARITY_ATOL, errors


@pytest.mark.slow
def test_parity_with_model_mismatch_and_other_parameters(random_system):
    """A non-Table-1 plant that differs from the controllers' model (Table 1)."""
    # A shorter move than the paper's keeps this extra check quick; the full 3 s parity is above.
    scenario = dajax.paper_scenario(
        horizon=1.5, motion_time=1.0, w0=(5.0, -8.0, 0.3), w_d=(2.0, 1.0, 0.0)
    )
    for scheme in dajax.SCHEMES:
        gains, model = dajax.paper_gains("underdamped", scheme), dajax.paper_system(scheme)
        tr = dajax.rollout(random_system, gains, scenario, scheme, model=model)
        ref = reference.rollout(random_system, gains, scenario, scheme, model=model)
        assert bool(tr.diverged) == bool(ref.diverged)
        assert_scaled_parity(tr, ref)


@pytest.mark.slow
def test_parity_through_divergence():
    system, scenario = dajax.paper_system(), dajax.paper_scenario()
    gains = dajax.Gains.from_damping((10.0, 1.0), (20.0, 1.0), scheme="force_position")
    tr = dajax.rollout(system, gains, scenario, "force_position")
    ref = reference.rollout(system, gains, scenario, "force_position")
    assert bool(tr.diverged) and bool(ref.diverged)
    assert int(tr.diverged_step) == int(ref.diverged_step)
    assert_scaled_parity(tr, ref)


def test_parity_with_reference_over_a_short_move():
    """The fast tier's parity check (``pytest -m "not slow"``): the paper's move made in
    0.1 s (100 steps), force_position, field by field within PARITY_ATOL."""
    system, scenario = dajax.paper_system(), dajax.paper_scenario(horizon=0.1, motion_time=0.1)
    gains = dajax.paper_gains("critical")
    tr = dajax.rollout(system, gains, scenario, "force_position")
    ref = reference.rollout(system, gains, scenario, "force_position")
    assert not bool(tr.diverged) and not bool(ref.diverged)
    errors = max_field_errors(tr, ref)
    assert max(errors.values()) <= PARITY_ATOL, errors
