"""The paper's cell as a model file is one case of the general model: read from the MJCF
that dajax.mjcf writes, its loaded rollout (rigid-body dynamics, task-space laws) from the
same start gives dajax.rollout's closed-form trajectories in all four schemes, over the
paper's 3 s (measured: 1e-13 relative and below, against the 1e-9 asked)."""

import jax.numpy as jnp
import numpy as np
import pytest

import dajax
from dajax.model.loaded_system import load_system
from dajax.model.mjcf import dual_arm_mjcf
from dajax.simulation.loaded_rollouts import LOADED_SCHEMES, loaded_rollout
from dajax.simulation.start_state import _start


@pytest.fixture(scope="module")
def paper_cell(tmp_path_factory):
    path = tmp_path_factory.mktemp("cell") / "paper.xml"
    system = dajax.paper_system()
    path.write_text(dual_arm_mjcf(system))
    return load_system(path, "a_tip", "b_tip", system.K_pp, contact="contact_point")


def _relative(a, b) -> float:
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))))


def _compare(paper_cell, scheme: str, horizon: float):
    system = dajax.paper_system(scheme)
    loaded = paper_cell
    if scheme.startswith("position"):  # (the position schemes' softer sensor)
        loaded = load_system(loaded.source, "a_tip", "b_tip", system.K_pp, contact="contact_point")
    scenario = dajax.paper_scenario(horizon=horizon, motion_time=min(2.0, horizon))
    gains = dajax.paper_gains("underdamped", scheme)
    closed = dajax.rollout(system, gains, scenario, scheme)
    start = _start(system, system, scenario)
    general = loaded_rollout(
        loaded, gains, scheme, start.x0[np.array([0, 1, 2, 6, 7, 8, 3, 4, 5, 9, 10, 11])],
        start.qr0, start.qrf, motion_time=scenario.motion_time, dt=scenario.dt,
        n_steps=scenario.n_steps, w_d=scenario.w_d,
    )  # fmt: skip
    assert not bool(closed.diverged)
    return {
        "q_a": _relative(general.q[:, :3], closed.q_a),
        "q_b": _relative(general.q[:, 3:], closed.q_b),
        "qd": _relative(general.qd, jnp.concatenate([closed.qd_a, closed.qd_b], axis=1)),
        "wrench": _relative(general.wrench, closed.wrench),
        "tau": _relative(general.tau, jnp.concatenate([closed.tau_a, closed.tau_b], axis=1)),
    }


def test_a_short_rollout_of_the_paper_cell_is_the_closed_forms(paper_cell):
    """(The fast tier's: one scheme, the one whose law reads the most, over 0.2 s.)"""
    errors = _compare(paper_cell, "force_position_decoupled", horizon=0.2)
    assert max(errors.values()) <= 1e-9, errors


@pytest.mark.slow
@pytest.mark.parametrize("scheme", list(LOADED_SCHEMES))
def test_the_papers_3_s_rollout_is_the_closed_forms(paper_cell, scheme):
    errors = _compare(paper_cell, scheme, horizon=3.0)
    assert max(errors.values()) <= 1e-9, errors
