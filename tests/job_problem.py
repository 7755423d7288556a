"""The problem that tests/test_jobs.py computes in a multi-process job and in one process:
a sweep, a robust evaluation over plants and a few robust-tuning steps, small and cheap.

Run as one process of a job: ``python tests/job_problem.py OUT_DIR [--sweep-and-plants]``
(the latter: only the sweep and the plants' costs) with the job's
settings in ``DAJAX_COORDINATOR``, ``DAJAX_NUM_PROCESSES`` and ``DAJAX_PROCESS_ID``. Every
process writes what it computed to ``OUT_DIR/process_<id>.npz``."""

import sys
from pathlib import Path

import jax
import numpy as np

import dajax

#: The move (built in compute(): making arrays starts JAX's backend, which must wait for
#: the job to be joined).
MOVE = dict(horizon=0.05, motion_time=0.05)
SCHEME = "force_position"
GAIN_FIELDS = ("K_pb", "K_db", "K_pf", "K_df")
#: Plants: 5, so that 2 or 3 processes split them unevenly.
N_PLANTS = 5


def compute(tuning: bool = True) -> dict[str, np.ndarray]:
    """Every number the test compares, as NumPy arrays (without ``tuning``: those of the
    sweep and the plants' costs only)."""
    scenario = dajax.paper_scenario(**MOVE)
    nominal = dajax.paper_system(SCHEME)
    gains, _ = dajax.damping_grid([10.0], [1.0], [20.0, 50.0, 120.0], [0.5, 1.0, 2.0])
    swept = dajax.sweep(nominal, gains, scenario, SCHEME, chunk_size=4)
    plants = dajax.sample_systems(nominal, jax.random.key(3), N_PLANTS, 0.2)
    start = dajax.paper_gains("underdamped", SCHEME)
    report = dajax.evaluate_on_plants(plants, start, scenario, SCHEME, model=nominal)
    out = {"sweep_cost": swept.cost, "sweep_diverged": swept.diverged, "plant_cost": report.cost}
    if not tuning:
        return out
    objective = dajax.robust_objective(plants, scenario, SCHEME, model=nominal, risk="cvar")
    value, grad = jax.jit(jax.value_and_grad(lambda g: objective(g)[0]))(start)
    tuned = dajax.robust_tune(
        plants, start, scenario, SCHEME, model=nominal, steps=2, certify=False
    )
    return {
        **out,
        "cvar": np.asarray(value),
        **{f"cvar_grad_{k}": np.asarray(getattr(grad, k)) for k in GAIN_FIELDS},
        **{f"tuned_{k}": np.asarray(v) for k, v in tuned.gains.to_dict().items()},
        "tuned_cost": np.asarray(tuned.final_cost),
    }


if __name__ == "__main__":
    jax.config.update("jax_enable_x64", True)
    dajax.start_job()
    out = compute(tuning="--sweep-and-plants" not in sys.argv[2:])
    np.savez(Path(sys.argv[1]) / f"process_{jax.process_index()}.npz", **out)
