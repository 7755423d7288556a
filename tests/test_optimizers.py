"""The optimiser objects that ``dajax.tune`` takes: their options, their stop rules, and the
compiled step that equal options share."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import optax
import pytest

import dajax
from dajax.tuning import tune_steps
from dajax.tuning.optimizers import as_optimizer, named_optimizer


def bowl(gains):
    """Least at K_pb = 1: a plain function of the gains (no residuals)."""
    return jnp.sum(jnp.log(gains.K_pb) ** 2)


class LinearValley:
    """``|log(K_pb) - 1|**2`` with residuals: Levenberg-Marquardt solves it in one step."""

    def residuals(self, gains):
        return jnp.log(gains.K_pb) - 1.0

    def __call__(self, gains):
        return jnp.sum(self.residuals(gains) ** 2)


START = dajax.paper_gains("critical")


def test_equal_options_give_the_same_transformation_and_one_compiled_step():
    assert dajax.Adam()._optax()[0] is dajax.Adam()._optax()[0]
    assert dajax.LBFGS(max_step=0.5)._optax()[0] is dajax.LBFGS(max_step=0.5)._optax()[0]
    assert dajax.Adam(0.1)._optax()[0] is not dajax.Adam(0.2)._optax()[0]
    dajax.tune(bowl, START, dajax.Adam(0.1), steps=2)
    compiled = tune_steps.optax_tune_step._cache_size()
    dajax.tune(bowl, START, dajax.Adam(0.1), steps=3)
    assert tune_steps.optax_tune_step._cache_size() == compiled


def test_options_are_frozen_checked_and_named():
    lm = dajax.LevenbergMarquardt(model_rtol=1e-3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        lm.model_rtol = 0.0
    assert (lm.name, dajax.LBFGS().name, dajax.Adam().name) == ("lm", "lbfgs", "adam")
    assert lm.step_bound == np.inf and dajax.LevenbergMarquardt(max_step=2.0).step_bound == 2.0
    for make, pattern in (
        (lambda: dajax.LBFGS(rtol=-1.0), "rtol must be a finite number >= 0, got -1.0"),
        (lambda: dajax.Adam(patience=1.5), "patience must be an integer >= 1, got 1.5"),
        (lambda: dajax.Adam(max_step=np.inf), "max_step must be a finite number > 0, got inf"),
        (lambda: dajax.Optax(optax.adam(0.1), patience=0), "patience must be an integer >= 1"),
    ):
        with pytest.raises(ValueError, match=pattern):
            make()


def test_a_raw_optax_transformation_runs_as_it_is_and_optax_sets_its_stop_rule():
    raw = dajax.tune(bowl, START, optax.sgd(0.1), steps=40)
    assert raw.optimizer == "custom" and raw.final_cost < 0.01 * raw.initial_cost
    assert as_optimizer(optax.sgd(0.1)).patience == 3  # (the default stop rule)
    # A loose flat-cost rule stops the same descent sooner (each step keeps 0.64 of the cost).
    loose = dajax.tune(bowl, START, dajax.Optax(optax.sgd(0.1), rtol=0.9, patience=1), steps=40)
    assert loose.converged and "rtol=0.9 for 1 steps" in loose.message
    assert len(loose.history["cost"]) < len(raw.history["cost"])


def test_the_default_chooses_by_the_objective_and_says_why():
    plain = dajax.tune(bowl, START, steps=3)
    assert plain.optimizer == "lbfgs" and "(auto: the objective has no residuals)" in plain.message
    valley = dajax.tune(LinearValley(), START, steps=5, certify=False)
    assert valley.optimizer == "lm" and valley.final_cost < 1e-12


def test_names_stand_for_the_objects_and_unknown_ones_are_refused():
    assert named_optimizer("auto") is None
    assert named_optimizer("lm", model_rtol=0.0) == dajax.LevenbergMarquardt(model_rtol=0.0)
    # (an option that a class does not take is left out: one set of CLI options serves all)
    assert named_optimizer("lbfgs", learning_rate=0.3) == dajax.LBFGS()
    assert named_optimizer("adam", learning_rate=0.3) == dajax.Adam(0.3)
    with pytest.raises(ValueError, match="unknown optimizer 'sgd'; valid: auto, lbfgs, adam, lm"):
        named_optimizer("sgd")
    # (tune takes the names too, as a cell file's run.optimizer)
    assert as_optimizer("lbfgs") == dajax.LBFGS() and as_optimizer("auto") is None
    assert dajax.tune(bowl, START, "adam", steps=2).optimizer == "adam"
    with pytest.raises(ValueError, match=r"unknown optimizer 'LM'; valid: None \(auto\)"):
        dajax.tune(bowl, START, "LM")
