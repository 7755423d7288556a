"""The cost as a sum of squares, and the Levenberg-Marquardt tuner that uses it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dajax
from dajax.tuning import tune_steps
from dajax.tuning.least_squares import model_decrease

# (the move of tests/test_tuning.py, whose rollouts are reused)
SHORT = dajax.paper_scenario(horizon=0.5, motion_time=0.5)
SLOW_FORCE_LOOP = dajax.Gains.from_damping(
    (10.0, 1.0), (20.0, 1.0), scheme="force_position"
)  # diverges at 0.35 s


LM = dajax.LevenbergMarquardt
LM_FLAT_OFF = LM(rtol=0.0)  # (the flat-cost rule off: the model rule or the steps stop it)


def _objective(**options):
    return dajax.objective(dajax.paper_system(), SHORT, "force_position", **options)


@pytest.mark.slow
def test_the_residuals_sum_of_squares_is_the_cost_for_any_weights():
    system = dajax.paper_system()
    rng = np.random.default_rng(2)
    for gains in (dajax.paper_gains("critical"), SLOW_FORCE_LOOP):
        tr = dajax.rollout(system, gains, SHORT, "force_position")
        for _ in range(4):
            weights = dajax.CostWeights(
                **{name: float(rng.uniform(0.1, 3.0)) for name in dajax.TERMS},
                position_scale=float(rng.uniform(1e-4, 1e-2)),
                torque_rate_scale=float(rng.uniform(10.0, 500.0)),
            )
            r = dajax.cost_residuals(tr, weights, SHORT.w_d)
            assert r.shape == (18 * SHORT.n_steps + 13,)
            total = float(np.sum(np.asarray(r) ** 2))
            assert total == pytest.approx(float(dajax.cost(tr, weights, SHORT.w_d)), rel=1e-12)
        assert bool(tr.diverged) == (gains is SLOW_FORCE_LOOP)


@pytest.mark.slow
def test_an_objective_gives_its_residuals_and_a_custom_cost_its_own():
    gains = dajax.paper_gains("critical")
    standard = _objective()
    value, _ = standard(gains)
    r = standard.residuals(gains)
    assert float(np.sum(np.asarray(r) ** 2)) == pytest.approx(float(value), rel=1e-12)

    def force_only(tr):
        return dajax.cost_terms(tr, w_d=SHORT.w_d)["force"]

    def force_residuals(tr):
        n = tr.t.shape[0]
        return (tr.wrench[:, :2] - SHORT.w_d[:2]).ravel() / np.sqrt(n)

    custom = _objective(cost=force_only, residuals=force_residuals)
    value = float(custom(gains)[0])
    assert float(np.sum(np.asarray(custom.residuals(gains)) ** 2)) == pytest.approx(
        value, rel=1e-12
    )
    # Both from one rollout, as the tuner linearises them: the same residuals, and the value
    # and terms of the objective (the standard cost's from the stored trajectory).
    for objective in (standard, custom):
        r, (value, terms) = objective.residuals_and_value(gains)
        np.testing.assert_array_equal(r, objective.residuals(gains))
        expected, expected_terms = objective(gains)
        assert float(value) == pytest.approx(float(expected), rel=1e-12)
        assert terms.keys() == expected_terms.keys()
        for name in terms:
            assert float(terms[name]) == pytest.approx(float(expected_terms[name]), rel=1e-12)
    with pytest.raises(ValueError, match="has no residuals"):
        _objective(cost=force_only).residuals(gains)
    with pytest.raises(ValueError, match="residuals= goes with a custom cost"):
        _objective(residuals=force_residuals)


@pytest.mark.slow
def test_levenberg_marquardt_lowers_the_cost_at_every_step_and_resumes_exactly(tmp_path):
    objective, start = _objective(), dajax.paper_gains("overdamped")
    full = dajax.tune(objective, start, LM_FLAT_OFF, steps=6)
    costs = full.history["cost"]
    assert len(costs) == 6 and np.all(np.diff(costs) < 0), costs
    assert full.final_cost < 0.1 * full.initial_cost  # measured: 0.029
    tr = dajax.rollout(dajax.paper_system(), full.gains, SHORT, "force_position")
    assert full.final_cost == pytest.approx(float(dajax.cost(tr, w_d=SHORT.w_d)), rel=1e-12)
    # The first step: the Jacobian (its pass gives the value) and at least one trial; a step
    # after one that took its first trial starts from that trial's linearisation.
    steps = np.diff(np.concatenate([[0], full.history["evaluations"]]))
    assert steps[0] >= 2 and np.all(steps[1:] >= 1) and np.any(steps[1:] == 1), steps
    # Interrupted after 3 steps and resumed: the same run, and no new compile.
    path = tmp_path / "checkpoint.npz"
    dajax.tune(
        objective, start, LM_FLAT_OFF, steps=3,
        on_step=lambda ck: dajax.save_checkpoint(path, ck),
    )  # fmt: skip
    compiled = tune_steps.lm_tune_step._cache_size()
    loaded = dajax.load_checkpoint(path, dajax.TuneCheckpoint)
    resumed = dajax.tune(objective, start, LM_FLAT_OFF, steps=6, resume=loaded)
    assert tune_steps.lm_tune_step._cache_size() == compiled
    for a, b in zip(jax.tree.leaves(full.gains), jax.tree.leaves(resumed.gains)):
        np.testing.assert_array_equal(a, b)
    for key, values in full.history.items():
        np.testing.assert_array_equal(values, resumed.history[key], err_msg=key)
    with pytest.raises(ValueError, match="another problem"):
        dajax.tune(objective, start, dajax.LBFGS(), steps=6, resume=loaded)


@pytest.mark.slow
def test_levenberg_marquardt_from_a_diverging_start_stays_finite_and_never_raises_the_cost():
    """(It does not escape divergence as L-BFGS does: see docs/concepts/tuner.md.)"""
    result = dajax.tune(_objective(), SLOW_FORCE_LOOP, LM_FLAT_OFF, steps=4)
    costs = result.history["cost"]
    assert np.all(np.isfinite(costs)) and np.all(np.diff(costs) <= 0), costs
    assert all(np.all(np.isfinite(g)) and np.all(g > 0) for g in jax.tree.leaves(result.gains))
    assert result.start_diverged is True


def test_levenberg_marquardt_needs_residuals():
    with pytest.raises(ValueError, match="LevenbergMarquardt needs an objective with residuals"):
        dajax.tune(lambda g: jnp.sum(g.K_pb), dajax.paper_gains("critical"), LM())


@pytest.mark.slow
def test_auto_picks_levenberg_marquardt_where_it_can_and_lbfgs_elsewhere():
    """The default optimizer: LM for an objective with residuals from a start that does not
    diverge; L-BFGS from a diverging start (which LM does not escape) and for an objective
    without residuals."""
    preset = dajax.tune(_objective(), dajax.paper_gains("overdamped"), steps=2)
    assert preset.optimizer == "lm"
    assert preset.message.startswith(
        "lm (auto: the objective has residuals and the start does not diverge); "
    )
    explicit = dajax.tune(_objective(), dajax.paper_gains("overdamped"), LM(), steps=2)
    np.testing.assert_array_equal(preset.history["cost"], explicit.history["cost"])
    assert explicit.optimizer == "lm" and "auto" not in explicit.message
    diverging = dajax.tune(_objective(), SLOW_FORCE_LOOP, steps=1)
    assert diverging.optimizer == "lbfgs" and "(auto: the start diverges)" in diverging.message

    def force_only(tr):
        return dajax.cost_terms(tr, w_d=SHORT.w_d)["force"]

    assert not _objective(cost=force_only).has_residuals
    assert _objective(cost=force_only, residuals=lambda tr: tr.wrench.ravel()).has_residuals
    plants = dajax.sample_systems(dajax.paper_system(), jax.random.key(0), 2, 0.1)
    for risk, has in (("mean", True), ("cvar", False), ("worst", False)):
        robust = dajax.robust_objective(plants, SHORT, "force_position", risk=risk)
        assert robust.has_residuals is has
    plain = dajax.tune(
        lambda g: jax.numpy.sum((g.K_pb - 3.0) ** 2), dajax.paper_gains("critical"), steps=1
    )
    assert plain.optimizer == "lbfgs" and "(auto: the objective has no residuals)" in plain.message


class _CountedObjective:
    """A nonlinear sum of squares in the 12 log-gains that counts its runs (host callbacks)."""

    def __init__(self):
        self.runs = 0

    def _count(self):
        self.runs += 1

    def residuals(self, gains):
        x = jnp.log(jnp.concatenate([jnp.ravel(v) for v in jax.tree.leaves(gains)]))
        return jnp.concatenate([x - 1.0, 0.3 * (x**2 - 2.0)])

    def __call__(self, gains):
        jax.debug.callback(self._count)
        return jnp.sum(self.residuals(gains) ** 2)


@pytest.mark.slow
def test_a_default_call_runs_the_objective_as_often_as_it_counts_and_no_more():
    """ "auto" scores the start once, LM's first step starts from that value, and the final
    score is the last accepted trial's: every run of the objective is one of the counted
    evaluations (besides one Jacobian per step), and none is repeated."""
    objective = _CountedObjective()
    result = dajax.tune(objective, dajax.paper_gains("critical"), steps=5)
    jax.effects_barrier()
    assert result.optimizer == "lm"
    evaluations, steps = result.history["evaluations"], len(result.history["cost"])
    assert objective.runs == evaluations[-1] - steps, (objective.runs, evaluations)
    assert result.final_cost == pytest.approx(float(objective(result.gains)), rel=1e-12)


class _Valley:
    """Rosenbrock's valley in pairs of log-gains, as residuals (curved: LM rejects some of its
    trials). Counts its values and its residuals' passes (a Jacobian is one pass)."""

    def __init__(self):
        self.values = self.passes = 0

    def _count_value(self):
        self.values += 1

    def _count_pass(self):
        self.passes += 1

    def _residuals(self, gains):
        x = jnp.log(jnp.concatenate([jnp.ravel(v) for v in jax.tree.leaves(gains)])) - 1.0
        return jnp.concatenate([10.0 * (x[1::2] - x[::2] ** 2), 1.0 - x[::2]])

    def residuals(self, gains):
        jax.debug.callback(self._count_pass)
        return self._residuals(gains)

    def __call__(self, gains):
        jax.debug.callback(self._count_value)
        return jnp.sum(self._residuals(gains) ** 2)


class _JointValley(_Valley):
    """The same, with its residuals and value from one pass."""

    def residuals_and_value(self, gains):
        jax.debug.callback(self._count_pass)
        r = self._residuals(gains)
        return r, (jnp.sum(r**2), {})


@pytest.mark.slow
def test_linearising_the_trial_visits_the_same_points_for_fewer_passes():
    """With ``residuals_and_value``, a step's first trial is linearised in the pass that
    values it and the next step computes no Jacobian of its own: the same steps, costs and
    gains as without it, and after every step each pass and value so far is one of the
    counted evaluations."""
    start = dajax.paper_gains("critical")
    runs = {}
    for objective in (_Valley(), _JointValley()):
        counts = []

        def count(ck, objective=objective, counts=counts):
            jax.effects_barrier()
            counts.append((objective.values + objective.passes, ck.history["evaluations"][-1]))

        result = dajax.tune(objective, start, LM_FLAT_OFF, steps=40, certify=False, on_step=count)
        ran, counted = np.array(counts).T
        np.testing.assert_array_equal(ran, counted)
        runs[type(objective)] = result, np.diff(result.history["evaluations"])
    (plain, plain_steps), (joint, joint_steps) = runs[_Valley], runs[_JointValley]
    assert plain.converged and joint.converged
    np.testing.assert_allclose(joint.history["cost"], plain.history["cost"], rtol=1e-12)
    for a, b in zip(jax.tree.leaves(joint.gains), jax.tree.leaves(plain.gains)):
        np.testing.assert_allclose(a, b, rtol=1e-12)
    # Both kinds of step happen: one pass after a first trial taken, more after a rejection.
    assert np.any(joint_steps == 1) and np.any(joint_steps > 2), joint_steps
    assert (
        np.all(plain_steps >= 2)
        and joint.history["evaluations"][-1] < plain.history["evaluations"][-1]
    )


@pytest.mark.slow
def test_a_run_that_the_flat_rule_stops_linearises_nothing_it_does_not_use():
    """The host tells the step that ends the run by the flat-cost rule, as by ``steps``: it
    does not linearise its taken trial (so no Jacobian is left unused), and every run of the
    objective up to each step is counted."""
    start = dajax.paper_gains("critical")
    for options, steps in ((dict(rtol=0.3, model_rtol=0.0), 40), (dict(rtol=0.0), 6)):
        objective, seen, counts = _JointValley(), [], []

        def count(ck, objective=objective, seen=seen, counts=counts):
            jax.effects_barrier()
            seen.append(ck)
            counts.append((objective.values + objective.passes, ck.history["evaluations"][-1]))

        result = dajax.tune(
            objective, start, LM(**options), steps=steps, certify=False, on_step=count
        )
        ran, counted = np.array(counts).T
        np.testing.assert_array_equal(ran, counted)
        last = seen[-1].opt_state
        assert int(last.trials) == 1 and not bool(last.linear), (options, last.trials)
        assert ("flat" if options["rtol"] else "after 6 steps") in result.message
        # (and the run did linearise trials before its last step)
        assert any(bool(ck.opt_state.linear) for ck in seen[:-1]), options


class _Float32Valley(_JointValley):
    """The valley's residuals in float32 (the parameters stay float64), with a vector term in
    its aux, which the history leaves out."""

    def _residuals(self, gains):
        return super()._residuals(gains).astype(jnp.float32)

    def residuals_and_value(self, gains):
        r = self._residuals(gains)
        return r, (jnp.sum(r**2), {"first": r[0] ** 2, "all": r})

    def __call__(self, gains):
        r = self._residuals(gains)
        return jnp.sum(r**2), {"first": r[0] ** 2, "all": r}


class _MismatchedValley(_JointValley):
    def __call__(self, gains):
        return jnp.sum(self._residuals(gains) ** 2), {"first": self._residuals(gains)[0]}


@pytest.mark.slow
def test_linearised_residuals_of_another_dtype_work_and_a_mismatched_aux_is_named():
    start = dajax.paper_gains("critical")
    result = dajax.tune(_Float32Valley(), start, LM(), steps=4, certify=False)
    assert np.all(np.diff(result.history["cost"]) < 0) and set(result.history) >= {"first"}
    with pytest.raises(ValueError, match=r"residuals_and_value must return the aux terms"):
        dajax.tune(_MismatchedValley(), start, LM(), steps=2, certify=False)


def test_the_model_decrease_is_what_the_gauss_newton_step_gains_and_never_less():
    """For residuals linear in the parameters the model is exact: ``model_decrease`` equals
    the decrease of the least-squares step; with a repeated column (a rank-deficient
    Jacobian) it does not fall below it, so the stopping rule cannot stop early."""
    rng = np.random.default_rng(5)
    J, r = rng.normal(size=(40, 5)), rng.normal(size=40)
    step = np.linalg.lstsq(J, -r, rcond=None)[0]
    gained = r @ r - np.sum((r + J @ step) ** 2)
    assert float(model_decrease(J.T @ J, J.T @ r)) == pytest.approx(gained, rel=1e-12)
    J2 = np.concatenate([J, J[:, :1]], axis=1)
    step2 = np.linalg.lstsq(J2, -r, rcond=None)[0]
    assert float(model_decrease(J2.T @ J2, J2.T @ r)) >= (r @ r - np.sum((r + J2 @ step2) ** 2)) * (
        1 - 1e-12
    )
    # A gain that barely matters (the tuner's leader K_pb[0]: a diagonal 1e-8 of the others)
    # is still resolved: the model is scaled to a unit diagonal first.
    J3 = J * np.array([1e-4, 1.0, 3.0, 1.0, 1.0])
    step3 = np.linalg.lstsq(J3, -r, rcond=None)[0]
    gained3 = r @ r - np.sum((r + J3 @ step3) ** 2)
    assert float(model_decrease(J3.T @ J3, J3.T @ r)) == pytest.approx(gained3, rel=1e-10)


class _LinearInLogGains:
    """``|A log(g) - b|**2``: residuals linear in the log-gains, so Gauss-Newton is exact."""

    def __init__(self, seed):
        rng = np.random.default_rng(seed)
        self.A, self.b = rng.normal(size=(30, 12)), rng.normal(size=30)

    def residuals(self, gains):
        x = jnp.log(jnp.concatenate([gains.K_pb, gains.K_db, gains.K_pf, gains.K_df]))
        return self.A @ x - self.b

    def __call__(self, gains):
        return jnp.sum(self.residuals(gains) ** 2)


@pytest.mark.slow
def test_levenberg_marquardt_stops_once_its_model_says_nothing_is_left():
    """On an exactly Gauss-Newton problem LM reaches the least-squares minimum, and the model
    rule (``model_rtol=1e-3``) stops it at the next step, sooner than the flat-cost rule (3
    flat steps), which is what remains with ``model_rtol=0``; the default (3e-3) stops no
    later, within what its rule promises; the message says which rule stopped it."""
    objective, start = _LinearInLogGains(9), dajax.paper_gains("critical")
    x = np.linalg.lstsq(objective.A, objective.b, rcond=None)[0]
    best = float(np.sum((objective.A @ x - objective.b) ** 2))
    by_model = dajax.tune(objective, start, LM(model_rtol=1e-3), certify=False)
    flat = dajax.tune(objective, start, LM(model_rtol=0.0), certify=False)
    for result in (by_model, flat):
        assert result.converged and result.final_cost == pytest.approx(best, rel=1e-9)
    assert "Gauss-Newton model" in by_model.message and "flat" in flat.message
    assert len(by_model.history["cost"]) < len(flat.history["cost"])
    default = dajax.tune(objective, start, LM(), certify=False)
    assert default.converged and "Gauss-Newton model" in default.message
    assert best * (1 - 1e-12) <= default.final_cost <= best * (1 + 3e-3)
    assert len(default.history["cost"]) <= len(by_model.history["cost"])
    with pytest.raises(ValueError, match="model_rtol must be a finite number >= 0, got -1.0"):
        LM(model_rtol=-1.0)


@pytest.mark.slow
def test_each_step_records_the_objective_at_its_gains():
    """A step takes its value and aux from the last step's accepted trial instead of computing
    them again: each recorded cost and term equals the objective at that step's gains (read
    from the checkpoints), to 1e-12 relative."""
    objective, start = _objective(), dajax.paper_gains("critical")
    seen = []
    result = dajax.tune(
        objective, start, LM(rtol=0.0, model_rtol=0.0), steps=4, on_step=seen.append
    )
    points = [start, *(tune_steps.exp_gains(ck.params) for ck in seen[:-1])]
    assert len(points) == len(result.history["cost"]) == 4
    for k, gains in enumerate(points):
        value, aux = objective(gains)
        assert result.history["cost"][k] == pytest.approx(float(value), rel=1e-12), k
        for name in dajax.TERMS:
            assert result.history[name][k] == pytest.approx(float(aux[name]), rel=1e-12), name
