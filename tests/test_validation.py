"""Bad input raises ValueError, before any tracing, with a message naming the bad value."""

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dajax
from dajax.simulation.start_state import check_start

TABLE = dict(lengths=(1.0, 1.0, 0.5), masses=(2.0, 2.0, 1.0), inertias=(0.2, 0.2, 0.1))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(TABLE, lengths=(1.0, 1.0)), r"Arm.lengths must have shape \(3,\)"),
        (dict(TABLE, masses=(2.0, -2.0, 1.0)), r"Arm.masses must be > 0.*-2"),
        (dict(TABLE, inertias=(0.2, 0.0, 0.1)), r"Arm.inertias must be > 0"),
        (dict(TABLE, lengths=(1.0, np.nan, 0.5)), r"Arm.lengths must be finite"),
        (dict(TABLE, masses=(2.0, np.inf, 1.0)), r"Arm.masses must be finite"),
        (dict(TABLE, lengths="abc"), r"Arm.lengths must be real numbers"),
    ],
)
def test_bad_arm(kwargs, match):
    with pytest.raises(ValueError, match=match):
        dajax.Arm(**kwargs, base=(0.0, 0.0))


def test_bad_base_payload_and_system():
    with pytest.raises(ValueError, match=r"Arm.base must have shape \(2,\)"):
        dajax.Arm(**TABLE, base=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"Arm.base must be finite"):
        dajax.Arm(**TABLE, base=(np.nan, 0.0))
    with pytest.raises(ValueError, match=r"Payload.mass must be > 0"):
        dajax.Payload(length=0.1, mass=-1.0, inertia=0.01)
    good = dajax.paper_system()
    with pytest.raises(ValueError, match=r"DualArm.K_pp must be > 0"):
        dataclasses.replace(good, K_pp=(1000.0, 0.0, 100.0))
    with pytest.raises(ValueError, match=r"DualArm.K_pp must be finite"):
        dataclasses.replace(good, K_pp=(1000.0, np.inf, 100.0))
    with pytest.raises(ValueError, match=r"DualArm.gravity"):
        dataclasses.replace(good, gravity=-9.81)
    with pytest.raises(ValueError, match=r"DualArm.leader must be a Arm"):
        dataclasses.replace(good, leader="arm")


def test_bad_gains():
    with pytest.raises(ValueError, match=r"Gains.K_pb must have shape \(3,\)"):
        dajax.Gains(K_pb=(1.0, 1.0), K_db=(1.0,) * 3, K_pf=(1.0,) * 3, K_df=(1.0,) * 3)
    with pytest.raises(ValueError, match=r"Gains.K_df must be > 0"):
        dajax.Gains(K_pb=(1.0,) * 3, K_db=(1.0,) * 3, K_pf=(1.0,) * 3, K_df=(1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match=r"unknown damping case 'soft'"):
        dajax.paper_gains("soft")
    with pytest.raises(ValueError, match=r"gains need exactly the keys"):
        dajax.Gains.from_dict({"K_pb": [1, 1, 1]})


@pytest.mark.parametrize(
    "overrides, match",
    [
        (dict(dt=0.0), r"Scenario.dt must be finite and > 0, got 0.0"),
        (dict(dt=-1e-3), r"Scenario.dt must be finite and > 0"),
        (dict(horizon=float("nan")), r"Scenario.horizon must be finite"),
        (dict(horizon=1.0), r"horizon=1.0 s is shorter than the motion"),
        (dict(w0=(1.0, np.nan, 0.0)), r"Scenario.w0 must be finite"),
        (dict(x_end=(1.8, 0.0)), r"Scenario.x_end must have shape \(3,\)"),
        (dict(motion_time=-2.0), r"Scenario.motion_time must be > 0"),
    ],
)
def test_bad_scenario(overrides, match):
    with pytest.raises(ValueError, match=match):
        dajax.paper_scenario(**overrides)


def test_unknown_scheme_lists_the_valid_ones():
    with pytest.raises(ValueError, match=r"unknown scheme 'hybrid'.*force_position_decoupled"):
        dajax.rollout(
            dajax.paper_system(), dajax.paper_gains("critical"), dajax.paper_scenario(), "hybrid"
        )
    with pytest.raises(ValueError, match=r"unknown scheme"):
        dajax.paper_system("hybrid")


def test_wrong_argument_types():
    with pytest.raises(ValueError, match=r"gains must be a Gains"):
        dajax.rollout(dajax.paper_system(), {"K_pb": 1}, dajax.paper_scenario(), "force_position")


def test_unreachable_end_pose_raises_before_tracing():
    scenario = dajax.paper_scenario(x_end=(3.6, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"leader's end pose.*out of reach.*3.6"):
        dajax.rollout(
            dajax.paper_system(), dajax.paper_gains("critical"), scenario, "force_position"
        )


def test_unreachable_start_raises():
    with pytest.raises(ValueError, match=r"out of reach"):
        check_start(dajax.paper_system(), dajax.paper_scenario(x_start=(-4.0, 0.0, 0.0)))


@pytest.mark.slow
def test_singular_follower_start_raises():
    """Put the follower's base exactly at full reach (l1 + l2) from its start wrist."""
    system, scenario = dajax.paper_system(), dajax.paper_scenario()
    tr = dajax.rollout(system, dajax.paper_gains("critical"), scenario, "force_position")
    q = np.asarray(tr.q_a[0])
    theta = np.cumsum(q)
    l = np.asarray(system.follower.lengths)
    wrist = np.asarray(system.follower.base) + l[:2] @ np.stack(
        [np.cos(theta[:2]), np.sin(theta[:2])], 1
    )
    base = wrist + np.array([l[0] + l[1], 0.0])  # wrist straight to the left, arm stretched
    stretched = dataclasses.replace(
        system, follower=dataclasses.replace(system.follower, base=base)
    )
    with pytest.raises(ValueError, match=r"singular configuration"):
        dajax.rollout(stretched, dajax.paper_gains("critical"), scenario, "force_position")


WEIGHT_FIELDS = [f.name for f in dataclasses.fields(dajax.CostWeights) if "scale" not in f.name]
SCALE_FIELDS = [f.name for f in dataclasses.fields(dajax.CostWeights) if "scale" in f.name]


@pytest.mark.parametrize("name", WEIGHT_FIELDS + SCALE_FIELDS)
def test_cost_weights_bounds(name):
    """Each field is accepted at its bounds (1e-9 and 1e9 for a scale, 0 and 1e9 for a weight)
    and refused, naming the field and the value, just past them (1e300 gave an
    OverflowError, 1e-300 an infinite cost)."""
    low, high = (1e-9, 1e9) if "scale" in name else (0.0, 1e9)
    for value in (low, high):
        dajax.CostWeights(**{name: value})
    outside = [np.nextafter(high, np.inf), 1e300]
    outside += [np.nextafter(low, 0.0), 1e-300] if low > 0 else [-1e-300]
    for value in map(float, outside):
        with pytest.raises(
            ValueError, match=rf"CostWeights.{name} must be .*got {re.escape(repr(value))}$"
        ):
            dajax.CostWeights(**{name: value})


def _float32(tree):
    floating = lambda a: jnp.issubdtype(a.dtype, jnp.floating)  # noqa: E731
    return jax.tree.map(lambda a: a.astype(jnp.float32) if floating(a) else a, tree)


def test_cost_at_the_weights_bounds_is_finite_in_float32_and_float64():
    """At the extreme weights and scales the checks accept, the cost and its residuals stay
    finite, in float64 and in float32, for a real rollout and for one whose every error
    component is 1e5 SI units (the bound SCALE_RANGE's comment states)."""
    system, scenario = dajax.paper_system(), dajax.paper_scenario(horizon=0.05, motion_time=0.05)
    tr = dajax.rollout(system, dajax.paper_gains("critical"), scenario, "force_position")
    assert not bool(tr.diverged)
    ramp = 1e5 * np.repeat(np.asarray(tr.t)[:, None], 3, 1)  # 1e5 N m/s, up to 5e3 N m
    big = tr._replace(
        x_obj=tr.x_obj_ref + 1e5, wrench=np.full_like(tr.wrench, 1e5), tau_fb_a=ramp,
        tau_fb_b=ramp,
    )  # fmt: skip
    extremes = [
        dajax.CostWeights(**dict.fromkeys(WEIGHT_FIELDS, 1e9), **dict.fromkeys(SCALE_FIELDS, 1e-9)),
        dajax.CostWeights(**dict.fromkeys(WEIGHT_FIELDS, 1e-9), **dict.fromkeys(SCALE_FIELDS, 1e9)),
        dajax.CostWeights(**dict.fromkeys(SCALE_FIELDS, 1e-9)),
        dajax.CostWeights(**dict.fromkeys(SCALE_FIELDS, 1e9)),
    ]
    for trajectory in (tr, big):
        for cast in (lambda t: t, _float32):
            t = cast(trajectory)
            for weights in extremes:
                cost = dajax.cost(t, weights)
                assert cost.dtype == t.t.dtype
                assert np.isfinite(cost), (weights, cost)
                assert np.all(np.isfinite(dajax.cost_residuals(t, weights))), weights
