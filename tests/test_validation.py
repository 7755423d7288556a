"""Bad input raises ValueError, before any tracing, with a message naming the bad value."""

import dataclasses

import numpy as np
import pytest

import dajax
from dajax.simulation.rollouts import check_start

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
