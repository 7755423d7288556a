"""Checkpoints of [`tune`][dajax.tune]: everything a run needs to continue where it stopped,
and the check that a checkpoint belongs to the run that resumes it."""

from __future__ import annotations

from functools import cache
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.storage import StoredTree
from ..model.gains import Gains

_GAIN_NAMES = ("K_pb", "K_db", "K_pf", "K_df")


class TuneCheckpoint(NamedTuple):
    """Everything [`tune`][dajax.tune] needs to continue a run exactly where it stopped.

    [`save_checkpoint`][dajax.save_checkpoint] and [`load_checkpoint`][dajax.load_checkpoint] write and read it as
    ``.npz`` arrays beside JSON (no pickle); a loaded one holds its optimiser state as a
    ``StoredTree`` until ``tune`` resumes it.

    Attributes:
        step: steps done.
        params: the current log-gains (a [`Gains`][dajax.Gains] of logarithms).
        opt_state: the optimiser's state.
        history: the history so far, column name -> list of floats.
        best_params: the log-gains of the best cost so far.
        best_cost: the best cost so far.
        quiet: flat steps in a row (the stop rule's counter).
        skipped: steps that were not finite.
        problem: the fingerprint of the problem it belongs to (None: unchecked).
        shortened: steps halved to keep a stability margin.
    """

    step: int
    params: Gains
    opt_state: object
    history: dict
    best_params: Gains
    best_cost: float
    quiet: int
    skipped: int
    problem: str | None = None
    shortened: int = 0

    def to_arrays(self) -> tuple[dict, dict]:
        """``(arrays, meta)``: the numeric leaves by name, and the rest as JSON-ready data."""
        opt = self.opt_state
        opt = opt if isinstance(opt, StoredTree) else StoredTree.of(opt)
        arrays = {f"opt_state/{i}": leaf for i, leaf in enumerate(opt.leaves)}
        for which in ("params", "best_params"):
            for name in _GAIN_NAMES:
                arrays[f"{which}/{name}"] = np.asarray(getattr(getattr(self, which), name))
        meta = {
            "step": int(self.step),
            "history": {k: [float(v) for v in vs] for k, vs in self.history.items()},
            "history_order": list(self.history),
            "best_cost": float(self.best_cost),
            "quiet": int(self.quiet),
            "skipped": int(self.skipped),
            "problem": self.problem,
            "shortened": int(self.shortened),
            "opt_state_treedef": opt.treedef,
        }
        return arrays, meta

    @classmethod
    def from_arrays(cls, arrays: dict, meta: dict) -> TuneCheckpoint:
        """The checkpoint that ``to_arrays`` wrote; ``ValueError`` if it is malformed."""

        def gains(which):
            shapes = [arrays[f"{which}/{n}"].shape for n in _GAIN_NAMES]
            if shapes != [(3,)] * 4:
                raise ValueError(f"{which} must be four (3,) arrays, got shapes {shapes}")
            # log-gains: any finite reals (a Gains built directly would require > 0)
            return jax.tree.unflatten(
                _gains_treedef(), [arrays[f"{which}/{n}"] for n in _GAIN_NAMES]
            )

        n_opt = sum(k.startswith("opt_state/") for k in arrays)
        history = {k: list(meta["history"][k]) for k in meta["history_order"]}
        lengths = {len(v) for v in history.values()}
        if len(lengths) > 1:
            raise ValueError(f"history columns differ in length: {sorted(lengths)}")
        return cls(
            step=_int(meta["step"], "step"),
            params=gains("params"),
            opt_state=StoredTree(
                str(meta["opt_state_treedef"]),
                tuple(arrays[f"opt_state/{i}"] for i in range(n_opt)),
            ),
            history=history,
            best_params=gains("best_params"),
            best_cost=float(meta["best_cost"]),
            quiet=_int(meta["quiet"], "quiet"),
            skipped=_int(meta["skipped"], "skipped"),
            problem=meta["problem"],
            shortened=_int(meta.get("shortened", 0), "shortened"),
        )


def _int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    return value


@cache
def _gains_treedef():
    # (on first use, not at import: a Gains holds JAX arrays, and making one starts JAX's
    # backend, which must wait for a multi-process job's jax.distributed.initialize)
    return jax.tree.structure(Gains(*(np.ones(3),) * 4))


def _int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    return value


def checked_resume(resume, problem: str | None, fresh_state, names) -> TuneCheckpoint:
    """``resume`` with its optimiser state restored; ``ValueError`` unless it is a checkpoint
    of this problem, optimiser and history."""
    if not isinstance(resume, TuneCheckpoint):
        raise ValueError(f"resume must be a TuneCheckpoint or None, got {type(resume).__name__}")
    if resume.problem is not None and resume.problem != problem:
        raise ValueError(
            "resume: the checkpoint belongs to another problem: the objective's fingerprint "
            "differs (for dajax.objective: the system, scenario, model, weights, cost, scheme "
            "or noise key) or the optimiser does"
        )
    state = resume.opt_state
    # (LM's state grew twice on 2026-12-20, the second time with its Gauss-Newton model: its
    # checkpoints from before are refused here, and kept)
    other = (
        "resume: the checkpoint was written by another optimiser, or by an older dajax whose "
        "optimiser state had another layout"
    )
    if isinstance(state, StoredTree):
        state = state.restore(fresh_state, other)
    elif jax.tree.structure(state) != jax.tree.structure(fresh_state):
        raise ValueError(other)
    if not isinstance(resume.history, dict) or set(resume.history) != set(names):
        raise ValueError(
            f"resume: the checkpoint's history has columns {sorted(resume.history)}, this "
            f"objective's are {sorted(names)}"
        )
    # (as device arrays, like a live run's, so that the compiled step is reused as it is)
    return resume._replace(
        params=jax.tree.map(jnp.asarray, resume.params),
        opt_state=jax.tree.map(jnp.asarray, state),
        best_params=jax.tree.map(jnp.asarray, resume.best_params),
    )
