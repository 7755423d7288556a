"""dajax.tuning.robust: sampled plants, risk measures, evaluation on plants and robust tuning."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dajax
from dajax import cost, evaluate_on_plants, risk_measure, robust_tune, sample_systems

SPREAD = {"links": 0.1, "payload": 0.5, "K_pp": 0.3}


def test_sample_systems_perturbs_only_masses_inertias_and_stiffness():
    nominal = dajax.paper_system()
    plants = sample_systems(nominal, jax.random.key(0), 64, SPREAD)
    again = sample_systems(nominal, jax.random.key(0), 64, SPREAD)
    for a, b in zip(jax.tree.leaves(plants), jax.tree.leaves(again)):
        np.testing.assert_array_equal(a, b)  # reproducible for a key
    for arm in ("leader", "follower"):
        for field in ("masses", "inertias"):
            ratio = np.asarray(getattr(getattr(plants, arm), field)) / np.asarray(
                getattr(getattr(nominal, arm), field)
            )
            assert ratio.shape == (64, 3)
            assert np.all(np.abs(ratio - 1) <= 0.1 + 1e-12) and np.ptp(ratio) > 0.1  # spread used
        for field in ("lengths", "base"):  # geometry is never perturbed
            sampled = np.asarray(getattr(getattr(plants, arm), field))
            nominal_value = np.asarray(getattr(getattr(nominal, arm), field))
            np.testing.assert_array_equal(sampled, np.broadcast_to(nominal_value, sampled.shape))
    mass = np.asarray(plants.payload.mass) / float(nominal.payload.mass)
    assert mass.min() < 0.7 and mass.max() > 1.3 and np.all(np.abs(mass - 1) <= 0.5)
    np.testing.assert_array_equal(np.asarray(plants.gravity), float(nominal.gravity))


@pytest.mark.parametrize(
    "n, spread, match",
    [
        (0, 0.1, "n must be"),
        (2.5, 0.1, "n must be"),
        (4, 1.0, r"\[0, 1\)"),
        (4, {"mass": 0.1}, "unknown"),
    ],
)
def test_sample_systems_bad_arguments(n, spread, match):
    with pytest.raises(ValueError, match=match):
        sample_systems(dajax.paper_system(), jax.random.key(0), n, spread)


def test_risk_measures():
    costs = jnp.array([4.0, 1.0, 3.0, 10.0, 2.0])
    assert float(risk_measure(costs)) == 4.0
    assert float(risk_measure(costs, "worst")) == 10.0
    assert float(risk_measure(costs, "cvar", 0.6)) == 7.0  # the mean of the worst 2 of 5
    with pytest.raises(ValueError, match="unknown risk"):
        risk_measure(costs, "median")
    with pytest.raises(ValueError, match="alpha"):
        risk_measure(costs, "cvar", 1.0)


@pytest.mark.slow
def test_robust_tuning_lowers_the_mean_cost_over_the_plants_it_evaluates_consistently():
    # (notebook 04's quick problem, a 0.5 s move on 2 plants: its compiled step is reused)
    nominal = dajax.paper_system()
    scenario = dajax.paper_scenario(horizon=0.5, motion_time=0.5)
    plants = sample_systems(nominal, jax.random.key(3), 2, SPREAD)
    start = dajax.paper_gains("critical")
    before = evaluate_on_plants(plants, start, scenario, "force_position", model=nominal)
    # Each plant's cost equals a plain rollout of that plant with the nominal model.
    for i in range(2):
        plant = jax.tree.map(lambda x, i=i: x[i], plants)
        tr = dajax.rollout(plant, start, scenario, "force_position", model=nominal)
        np.testing.assert_allclose(before.cost[i], float(cost(tr, w_d=scenario.w_d)), rtol=1e-10)
    result = robust_tune(plants, start, scenario, "force_position", model=nominal, steps=6)
    np.testing.assert_allclose(result.initial_cost, before.mean, rtol=1e-10)
    after = evaluate_on_plants(plants, result.gains, scenario, "force_position", model=nominal)
    assert after.mean < 0.2 * before.mean  # 6 LM steps (auto) on a 0.5 s move: measured 0.134
    np.testing.assert_allclose(result.final_cost, after.mean, rtol=1e-10)
    # Its certificate is that of the plant where the gains are least stable.
    margins = [
        dajax.certify(
            jax.tree.map(lambda x, i=i: x[i], plants), result.gains, scenario, "force_position",
            model=nominal,
        ).margin
        for i in range(2)
    ]  # fmt: skip
    assert result.certificate.margin == min(margins) and margins[0] != margins[1]


@pytest.mark.slow
def test_robust_objective_gradient_is_that_of_the_risk_over_per_plant_objectives():
    """The batched objective is exactly the risk measure of the single-plant objectives, in
    value and gradient, for the mean and the worst case: what the tuner follows is the robust
    problem's own gradient."""
    nominal = dajax.paper_system()
    scenario = dajax.paper_scenario(horizon=0.05, motion_time=0.05)
    plants = sample_systems(nominal, jax.random.key(5), 3, SPREAD)
    gains = dajax.paper_gains("underdamped")
    risks = ("mean", "worst")
    robust = {
        risk: dajax.robust_objective(plants, scenario, "force_position", model=nominal, risk=risk)
        for risk in risks
    }

    @jax.jit  # (one program serves every plant: the plant is an argument)
    def single(g, plant):
        return jax.value_and_grad(
            lambda g: dajax.objective(plant, scenario, "force_position", model=nominal)(g)[0]
        )(g)

    singles = [single(gains, jax.tree.map(lambda x, i=i: x[i], plants)) for i in range(3)]
    values = jnp.stack([v for v, _ in singles])
    # (one program for both risk measures)
    both = jax.jit(
        lambda g: {risk: jax.value_and_grad(lambda g: robust[risk](g)[0])(g) for risk in risks}
    )(gains)
    for risk in risks:
        # The risk's value, and its gradient by the chain rule: the mean's is the mean of the
        # plants' gradients, the worst's that of the worst plant.
        value_ref = risk_measure(values, risk)
        weights = np.full(3, 1 / 3) if risk == "mean" else np.eye(3)[int(jnp.argmax(values))]
        grad_ref = jax.tree.map(
            lambda *gs, w=weights: sum(wi * g for wi, g in zip(w, gs)), *[g for _, g in singles]
        )
        value, grad = both[risk]
        np.testing.assert_allclose(value, value_ref, rtol=1e-12, err_msg=risk)
        for a, b in zip(jax.tree.leaves(grad), jax.tree.leaves(grad_ref)):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=0, err_msg=risk)
    # For the mean, the residuals are a sum of squares equal to the risk (for LM); the
    # other risk measures are not sums of squares and say so.
    residuals = jax.jit(robust["mean"].residuals)(gains)
    assert residuals.shape[0] % 3 == 0
    np.testing.assert_allclose(jnp.sum(residuals**2), both["mean"][0], rtol=1e-12)
    # ... and with the value and the mean terms from the same rollouts.
    r, (value, terms) = jax.jit(robust["mean"].residuals_and_value)(gains)
    np.testing.assert_array_equal(r, residuals)
    expected, expected_terms = robust["mean"](gains)
    np.testing.assert_allclose(value, expected, rtol=1e-12)
    assert terms.keys() == expected_terms.keys()
    for name in terms:
        np.testing.assert_allclose(terms[name], expected_terms[name], rtol=1e-12, err_msg=name)
    for method in ("residuals", "residuals_and_value"):
        with pytest.raises(ValueError, match="'worst' risk measure is not one"):
            getattr(robust["worst"], method)(gains)
    with pytest.raises(ValueError, match="one key per plant"):
        dajax.robust_objective(
            plants, scenario, "force_position", keys=jax.random.split(jax.random.key(0), 2)
        )
