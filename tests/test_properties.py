"""Property tests of the public API (hypothesis): its constructors and ``rollout``, on any
value, must give a finite or a flagged result, or refuse clearly.

The contract, for every call here:

- a constructor (``CostWeights``, ``Gains``, ``Arm``, ``Payload``, ``DualArm``, ``Scenario``)
  either builds, or raises ``ValueError`` / ``TypeError`` whose message names the field
  (``Class.field``); any other exception (an ``OverflowError``, say) breaks it;
- a built ``CostWeights`` gives a finite cost and finite residuals, in float64 and float32,
  for a real rollout and for one whose every error component is 1e5 SI units (the bound
  that ``dajax.tuning.costs.SCALE_RANGE``'s comment states);
- ``rollout`` of built inputs either raises ``ValueError`` (an unreachable or singular
  start, a motion longer than the horizon, ...), or returns a Trajectory that is finite
  everywhere and not flagged, or one flagged as diverged (``diverged`` true and
  ``diverged_step`` the first rejected sample) whose accepted states are finite; a
  non-flagged one has a finite cost.

Each property has a fast version (few examples, one scheme, no noise) and a slow one
(``-m slow``: more examples, every scheme, measurement noise). The rollouts share one short
scenario (20 steps), and the values drawn are float arrays of fixed shapes, so one compiled
program serves every example of a scheme. No example database is written
(``database=None``); the fast versions are derandomized, so the fast tier is reproducible.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dajax

FAST = settings(max_examples=40, deadline=None, database=None, derandomize=True)
SLOW = settings(max_examples=400, deadline=None, database=None)
FAST_ROLLOUTS = settings(
    max_examples=25, deadline=None, database=None, derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)  # fmt: skip
SLOW_ROLLOUTS = settings(
    max_examples=300, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow]
)

#: Values at the edges of float64 and of the checks' bounds.
EDGES = [0.0, -0.0, 5e-324, 1e-300, 1e-12, 1e-9, 1e-3, 1.0, 1e3, 1e9, 1e12, 1e300, 1.7e308]
EDGES += [-1.0, -1e-300, -1e300, math.inf, -math.inf, math.nan]

#: Any real number: the edges, any float64 (NaN and the infinities too) and any integer up
#: to 2**70 (past int64).
numbers = st.one_of(st.sampled_from(EDGES), st.floats(), st.integers(-(2**70), 2**70))
#: Anything a user might pass as a number or a vector.
anything = st.one_of(
    numbers,
    st.booleans(),
    st.none(),
    st.text(max_size=3),
    st.complex_numbers(max_magnitude=10.0),
    st.lists(numbers, max_size=4),
    st.tuples(numbers, numbers, numbers),
    st.builds(np.full, st.sampled_from([(), (2,), (3,), (1, 3), (4,)]), numbers),
)
#: A positive float64 of any magnitude, 1e-300 to 1e300, log-uniform, and the edges.
magnitudes = st.one_of(
    st.sampled_from([5e-324, 1e-300, 1e300, 1.7e308]),
    st.floats(-300.0, 300.0).map(lambda e: 10.0**e),
)


def _names_the_field(err: Exception, cls, fields: list[str]) -> None:
    """The contract's refusal: a ValueError or TypeError whose message names one of the
    ``fields`` of ``cls`` it was given bad values for (as ``Class.field`` or ``field=``)."""
    assert isinstance(err, ValueError | TypeError), f"{type(err).__name__}: {err}"
    names = [f"{cls.__name__}.{name}" for name in fields] + [f"{name}=" for name in fields]
    assert any(name in str(err) for name in names), f"{fields}: {err}"


def _build(cls, base: dict, overrides: dict):
    """``cls(**base, **overrides)``, or None after checking that the refusal names one of
    the overridden fields."""
    try:
        return cls(**{**base, **overrides})
    except Exception as err:  # the contract says which are allowed
        _names_the_field(err, cls, list(overrides))
        return None


def _fields(cls, exclude=()) -> list[str]:
    return [f.name for f in dataclasses.fields(cls) if f.name not in exclude]


def overrides(cls, values=anything, exclude=()):
    """A dict of 1 to 3 of ``cls``'s fields, each with a value drawn from ``values``."""
    names = st.lists(st.sampled_from(_fields(cls, exclude)), min_size=1, max_size=3, unique=True)
    return names.flatmap(lambda ns: st.fixed_dictionaries({n: values for n in ns}))


# -- CostWeights: any accepted weights give a finite cost ----------------------------------


def _float32(tree):
    floating = lambda a: jnp.issubdtype(a.dtype, jnp.floating)  # noqa: E731
    return jax.tree.map(lambda a: a.astype(jnp.float32) if floating(a) else a, tree)


@functools.cache
def _trajectories() -> tuple:
    """A short real rollout, and the same with every error component 1e5 SI units, each in
    float64 and float32."""
    scenario = dajax.paper_scenario(horizon=0.02, motion_time=0.02)
    tr = dajax.rollout(
        dajax.paper_system(), dajax.paper_gains("critical"), scenario, "force_position"
    )
    ramp = 1e5 * np.repeat(np.asarray(tr.t)[:, None], 3, 1)
    big = tr._replace(
        x_obj=tr.x_obj_ref + 1e5, wrench=np.full_like(tr.wrench, 1e5), tau_fb_a=ramp,
        tau_fb_b=ramp,
    )  # fmt: skip
    return tr, _float32(tr), big, _float32(big)


def _check_cost_weights(values: dict) -> None:
    weights = _build(dajax.CostWeights, {}, values)
    if weights is None:
        return
    for tr in _trajectories():
        cost = dajax.cost(tr, weights)
        assert np.isfinite(cost), (values, tr.t.dtype, cost)
        assert np.all(np.isfinite(dajax.cost_residuals(tr, weights))), (values, tr.t.dtype)


cost_values = st.one_of(numbers, magnitudes, anything)


@FAST
@given(overrides(dajax.CostWeights, cost_values))
def test_cost_weights(values):
    _check_cost_weights(values)


@pytest.mark.slow
@SLOW
@given(overrides(dajax.CostWeights, cost_values))
def test_cost_weights_more(values):
    _check_cost_weights(values)


# -- the other constructors: build or refuse, naming the field -----------------------------

ARM = dict(lengths=(1.0, 1.0, 0.5), masses=(2.0, 2.0, 1.0), inertias=(0.2, 0.2, 0.1), base=(0, 0))
PAYLOAD = dict(length=0.134, mass=0.5, inertia=0.04)
GAINS = {f: getattr(dajax.paper_gains("critical"), f) for f in _fields(dajax.Gains)}
SYSTEM = {f: getattr(dajax.paper_system(), f) for f in _fields(dajax.DualArm)}
#: (class, valid fields, fields to vary) of each constructor; a Scenario's static fields
#: (dt, horizon, ...) are varied too: only its constructor runs here.
CONSTRUCTORS = [
    (dajax.Arm, ARM, None),
    (dajax.Payload, PAYLOAD, None),
    (dajax.Gains, GAINS, None),
    (dajax.DualArm, SYSTEM, ("leader", "follower", "payload")),
    (dajax.Scenario, {}, None),
]


def _check_constructor(index: int, data) -> None:
    cls, base, exclude = CONSTRUCTORS[index]
    _build(cls, base, data.draw(overrides(cls, anything, exclude or ())))


@FAST
@given(st.integers(0, len(CONSTRUCTORS) - 1), st.data())
def test_constructors(index, data):
    _check_constructor(index, data)


@pytest.mark.slow
@SLOW
@given(st.integers(0, len(CONSTRUCTORS) - 1), st.data())
def test_constructors_more(index, data):
    _check_constructor(index, data)


# -- rollout: finite, or flagged ------------------------------------------------------------

HORIZON = 0.02  # s: 20 steps of the default dt
NOISE = [name for name in _fields(dajax.Scenario) if name.startswith("sigma_")]
STATE = ("q_a", "qd_a", "q_b", "qd_b")  # the Trajectory's fields of the state


#: How far a drawn array is from its nominal value: mostly close (each entry 0.8x to 1.25x),
#: sometimes far (1/100x to 100x) or anywhere (``wide``), so that most problems are reachable.
SPREADS = ["close", "close", "close", "far", "anywhere"]


def near(nominal, wide=magnitudes):
    """Float arrays like ``nominal``: every entry close to its value, or far from it, or
    drawn from ``wide`` (see :data:`SPREADS`)."""
    nominal = np.asarray(nominal, float)
    factors = {
        "close": st.floats(0.8, 1.25),
        "far": st.floats(-2.0, 2.0).map(lambda e: 10.0**e),
    }

    def entries(spread):
        if spread == "anywhere":
            return st.tuples(*[wide] * nominal.size)
        return st.tuples(*[factors[spread]] * nominal.size).map(lambda f: nominal.ravel() * f)

    arrays = st.sampled_from(SPREADS).flatmap(entries)
    return arrays.map(lambda v: np.reshape(np.asarray(v, float), nominal.shape))


def moved(nominal):
    """Poses (or vectors) like ``nominal``: each entry within 0.1 of it, or (now and then)
    all anywhere in [-4, 4]."""
    nominal = np.asarray(nominal, float)
    close = st.tuples(*[st.floats(-0.1, 0.1)] * nominal.size).map(lambda d: nominal + d)
    anywhere = st.tuples(*[st.floats(-4.0, 4.0)] * nominal.size).map(np.asarray)
    return st.sampled_from([close, close, close, anywhere]).flatmap(lambda s: s)


@st.composite
def problems(draw, scheme: str, noise: bool):
    """(system, gains, scenario or None, key) for ``scheme``: the paper's, each value moved
    a little, a lot, or to any size; the Scenario is None where its check refused it (and
    named the field)."""
    paper, gains = dajax.paper_system(scheme), dajax.paper_gains("critical", scheme)

    def arm(arm):
        return dajax.Arm(
            lengths=draw(near(arm.lengths, st.floats(0.05, 5.0))),
            masses=draw(near(arm.masses)),
            inertias=draw(near(arm.inertias)),
            base=draw(moved(arm.base)),
        )

    limits = st.one_of(st.just(math.inf), magnitudes)
    system = dajax.DualArm(
        leader=arm(paper.leader),
        follower=arm(paper.follower),
        payload=dajax.Payload(
            **{k: draw(near(v, st.floats(1e-3, 1.0))) for k, v in PAYLOAD.items()}
        ),
        K_pp=draw(near(paper.K_pp)),
        gravity=draw(st.one_of(st.just(0.0), near(paper.gravity))),
        tau_max_a=draw(st.tuples(limits, limits, limits)),
        tau_max_b=draw(st.tuples(limits, limits, limits)),
    )
    gains = dajax.Gains(**{name: draw(near(getattr(gains, name))) for name in GAINS})
    sigmas = {}
    if noise:
        sigma = st.one_of(st.just(0.0), magnitudes)
        sigmas = {name: draw(st.tuples(sigma, sigma, sigma)) for name in NOISE}
    scenario = dajax.paper_scenario()
    task = dict(
        horizon=HORIZON,
        motion_time=draw(
            st.one_of(st.floats(0.5 * HORIZON, HORIZON), st.floats(1e-6, 1.2 * HORIZON))
        ),
        x_start=draw(moved(scenario.x_start)),
        x_end=draw(moved(scenario.x_end)),
        w0=draw(near(scenario.w0, st.floats(-1e6, 1e6))),
        w_d=draw(moved(scenario.w_d)),
        **sigmas,
    )
    scenario = _build(dajax.Scenario, {}, task)  # (a motion longer than the horizon: refused)
    return system, gains, scenario, jax.random.key(draw(st.integers(0, 2**31 - 1)))


def _check_rollout(scheme: str, problem) -> None:
    system, gains, scenario, key = problem
    if scenario is None:
        return
    noisy = any(np.any(np.asarray(getattr(scenario, n)) > 0) for n in NOISE)
    try:
        tr = dajax.rollout(system, gains, scenario, scheme, key=key if noisy else None)
    except ValueError as err:  # (an unreachable or singular start: the message gives the pose)
        assert re.search(r"\d", str(err)), f"the value is not named: {err}"
        return
    fields = [f for f in tr._fields if f not in ("diverged", "diverged_step")]
    step = int(tr.diverged_step)
    if bool(tr.diverged):  # (step 0: the start itself was rejected)
        assert 0 <= step <= scenario.n_steps, step
        for f in STATE:  # (what a step is accepted on; a row's outputs, e.g. torques from
            # readings with a noise of 1e308, may be non-finite in a flagged run)
            assert np.all(np.isfinite(np.asarray(getattr(tr, f))[:step])), (f, step)
    else:
        assert step == -1, step
        for f in fields:
            assert np.all(np.isfinite(np.asarray(getattr(tr, f)))), f
        assert np.isfinite(dajax.cost(tr, w_d=scenario.w_d))


@FAST_ROLLOUTS
@given(problems("force_position", noise=False))
def test_rollout(problem):
    _check_rollout("force_position", problem)


@pytest.mark.slow
@SLOW_ROLLOUTS
@given(st.sampled_from(dajax.SCHEMES).flatmap(lambda s: st.tuples(st.just(s), problems(s, True))))
def test_rollout_more(case):
    _check_rollout(*case)
