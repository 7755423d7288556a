"""The frozen-pose coupling analysis (dajax.model.stability) against rollouts, and implied_damping."""

import numpy as np
import pytest

import dajax
from dajax import damping_grid, sweep
from dajax.model.stability import force_coupling_eigenvalues, force_position_threshold


def _start_q_b(system):
    return dajax.initial_state(system, dajax.paper_scenario()).x[6:9]


def test_coupling_eigenvalues_are_real_positive_and_scale_with_stiffness():
    system = dajax.paper_system("force_position")
    q_b = _start_q_b(system)
    lam = force_coupling_eigenvalues(system, q_b)
    assert np.all(lam > 0)
    soft = dajax.DualArm(
        system.leader, system.follower, system.payload, system.K_pp / 10, system.gravity
    )
    np.testing.assert_allclose(force_coupling_eigenvalues(soft, q_b), lam / 10, rtol=1e-10)


@pytest.mark.slow
def test_threshold_separates_diverging_from_clean_rollouts():
    # Below the predicted omega_f the paper's scheme diverges within 3 s, for light and heavy
    # force damping alike; above it, it runs clean.
    system = dajax.paper_system("force_position")
    omega_c = force_position_threshold(system, _start_q_b(system))
    assert 30.0 < omega_c < 45.0
    scenario = dajax.paper_scenario()
    gains, _ = damping_grid(
        [10.0], [1.0], [0.85 * omega_c, 1.15 * omega_c], [0.3, 2.0], scheme="force_position"
    )
    result = sweep(system, gains, scenario, "force_position")
    np.testing.assert_array_equal(result.diverged, [True, True, False, False])


def test_implied_damping_inverts_from_damping():
    for scheme in ("force_position", "position_position"):
        gains = dajax.Gains.from_damping(
            ([5.0, 10.0, 20.0], [0.5, 1.0, 2.0]),
            ([30.0, 40.0, 60.0], [0.2, 0.7, 3.0]),
            scheme=scheme,
        )
        d = dajax.implied_damping(gains, scheme)
        np.testing.assert_allclose(d["leader_omega"], [5.0, 10.0, 20.0], rtol=1e-12)
        np.testing.assert_allclose(d["leader_zeta"], [0.5, 1.0, 2.0], rtol=1e-12)
        np.testing.assert_allclose(d["follower_omega"], [30.0, 40.0, 60.0], rtol=1e-12)
        np.testing.assert_allclose(d["follower_zeta"], [0.2, 0.7, 3.0], rtol=1e-12)
