"""The problem that tests/test_jobs.py computes in a multi-process job and in one process:
a sweep, a robust evaluation over plants and a few robust-tuning steps, small and cheap.

Run as one process of a job: ``python tests/job_problem.py OUT_DIR [--sweep-and-plants]``
(the latter: only the sweep and the plants' costs) with the job's
settings in ``DAJAX_COORDINATOR``, ``DAJAX_NUM_PROCESSES`` and ``DAJAX_PROCESS_ID``. Every
process writes what it computed to ``OUT_DIR/process_<id>.npz``."""

import functools
import json
import re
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


COLLECTIVE = re.compile(r" (all-reduce|all-gather|all-to-all|collective-permute|reduce-scatter)")
CALLED = re.compile(
    r"(?:body|condition|to_apply|calls|true_computation|false_computation)=%?([\w.\-]+)"
)
BRANCHES = re.compile(r"branch_computations=\{([^}]*)\}")
LOOP_BODY = re.compile(r" while\(.*body=%?([\w.\-]+)")


def collectives_in_loops(hlo: str) -> tuple[int, int]:
    """How many collectives (all-reduce, all-gather, ...) XLA's optimised ``hlo`` text runs
    inside a while loop's body, the computations it calls included (in a job each costs a
    round trip between the processes at every pass), and how many while loops it has."""
    own, calls, loops, current = {}, {}, set(), None
    for line in hlo.splitlines():
        if line and not line[0].isspace() and line.endswith("{"):
            current = line.removeprefix("ENTRY ").split()[0].lstrip("%")
            own[current], calls[current] = 0, set()
        elif current is not None:
            own[current] += bool(COLLECTIVE.search(line))
            calls[current] |= set(CALLED.findall(line))
            for group in BRANCHES.findall(line):
                calls[current] |= {c.strip().lstrip("%") for c in group.split(",")}
            loops |= set(LOOP_BODY.findall(line))

    def inside(name, seen=frozenset()):
        if name in seen or name not in own:
            return 0
        return own[name] + sum(inside(c, seen | {name}) for c in calls[name])

    return sum(inside(body) for body in loops), len(loops)


@functools.cache
def _problem():
    """The move, the nominal plant, the sampled plants, the start gains, and the jitted
    value_and_grad of the CVaR over the plants: made once per process, so that
    :func:`structure` lowers the very function that :func:`compute` traced (from JAX's
    cache of its trace) instead of tracing a new one."""
    scenario, nominal = dajax.paper_scenario(**MOVE), dajax.paper_system(SCHEME)
    plants = dajax.sample_systems(nominal, jax.random.key(3), N_PLANTS, 0.2)
    start = dajax.paper_gains("underdamped", SCHEME)
    objective = dajax.robust_objective(plants, scenario, SCHEME, model=nominal, risk="cvar")
    cvar_grad = jax.jit(jax.value_and_grad(lambda g: objective(g)[0]))
    return scenario, nominal, plants, start, cvar_grad


def structure() -> dict[str, int]:
    """After :func:`compute` in this process: the collectives inside loops of the CVaR's
    compiled value_and_grad, and how many programs the LM step was compiled to."""
    _, _, _, start, cvar_grad = _problem()
    hlo = cvar_grad.lower(start).compile().as_text()
    in_loops, loops = collectives_in_loops(hlo)
    return {
        "loops": loops,
        "collectives_in_loops": in_loops,
        "collectives": len(COLLECTIVE.findall(hlo)),
        "lm_step_programs": dajax.tuning.tune_steps.lm_tune_step._cache_size(),
    }


def compute(tuning: bool = True) -> dict[str, np.ndarray]:
    """Every number the test compares, as NumPy arrays (without ``tuning``: those of the
    sweep and the plants' costs only)."""
    scenario, nominal, plants, start, cvar_grad = _problem()
    gains, _ = dajax.damping_grid([10.0], [1.0], [20.0, 50.0, 120.0], [0.5, 1.0, 2.0])
    swept = dajax.sweep(nominal, gains, scenario, SCHEME, chunk_size=4)
    report = dajax.evaluate_on_plants(plants, start, scenario, SCHEME, model=nominal)
    out = {"sweep_cost": swept.cost, "sweep_diverged": swept.diverged, "plant_cost": report.cost}
    if not tuning:
        return out
    value, grad = cvar_grad(start)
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


def _every_process_writes_the_cache():
    """JAX writes compilation-cache entries from process 0 only, and on CPU every process's
    keys differ (they hash the process's own topology), so without this a process other than
    0 compiles every program afresh in every run. Each process writes its own entries here;
    an entry is still what XLA compiled, under JAX's own key. It reaches into JAX's private
    compiler module: if that changes, this does nothing and process 1 compiles, slower, to
    the same results."""
    from jax._src import compiler, distributed

    write = getattr(compiler, "_cache_write", None)
    if write is None or not hasattr(distributed, "global_state"):
        return

    def as_process_0(*args, **kwargs):
        own, distributed.global_state.process_id = distributed.global_state.process_id, 0
        try:
            return write(*args, **kwargs)
        finally:
            distributed.global_state.process_id = own

    compiler._cache_write = as_process_0


if __name__ == "__main__":
    jax.config.update("jax_enable_x64", True)
    _every_process_writes_the_cache()
    dajax.start_job()
    tuning = "--sweep-and-plants" not in sys.argv[2:]
    out = compute(tuning)
    np.savez(Path(sys.argv[1]) / f"process_{jax.process_index()}.npz", **out)
    if tuning:  # (how the job ran them: collectives in loops, and the tuner's step compiles)
        print(json.dumps(structure()))
