"""Run folders: everything a run computed, written atomically so that nothing is half-saved.

A run folder holds ``config.json`` (system, scenario, weights, scheme, versions),
``gains_<label>.json`` (loadable with :meth:`Gains.from_dict`), ``history_<label>.csv`` and
figures (PNG).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import pickle
import tempfile
from pathlib import Path

import numpy as np


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and ``os.replace``."""
    return atomic_write_bytes(path, text.encode())


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and ``os.replace``: a reader sees
    the old file or the new one, never a part."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def to_jsonable(obj):
    """Dataclasses, arrays and scalars as plain JSON values."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {k: to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if hasattr(obj, "shape"):
        arr = np.asarray(obj)
        return arr.tolist() if arr.ndim else arr.item()
    return obj


def write_json(path, data) -> Path:
    return atomic_write_text(path, json.dumps(to_jsonable(data), indent=2) + "\n")


def write_history_csv(path, history: dict) -> Path:
    """One row per step, one column per history entry."""
    names = list(history)
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(["step", *names])
    for i in range(len(history[names[0]]) if names else 0):
        writer.writerow([i, *(repr(float(history[n][i])) for n in names)])
    return atomic_write_text(path, buf.getvalue())


def versions() -> dict[str, str]:
    import jax
    import optax

    from . import __version__

    return {
        "dajax": __version__,
        "jax": jax.__version__,
        "optax": optax.__version__,
        "numpy": np.__version__,
    }


def fingerprint(*trees) -> str:
    """A hash of pytrees' structure (static fields included) and leaf values: equal for the
    same problem, whatever the process, so that a checkpoint can check what it belongs to."""
    import hashlib

    import jax

    leaves, treedef = jax.tree_util.tree_flatten(trees)
    digest = hashlib.sha256(str(treedef).encode())
    for leaf in leaves:
        arr = np.asarray(leaf)
        digest.update(f"{arr.dtype}{arr.shape}".encode())
        digest.update(np.ascontiguousarray(arr).tobytes())
    return digest.hexdigest()


def save_checkpoint(path, checkpoint) -> Path:
    """Write a checkpoint (a :class:`~dajax.tune.TuneCheckpoint` or
    :class:`~dajax.sweep.SweepCheckpoint`; arrays pulled to the host) atomically."""
    import jax

    return atomic_write_bytes(path, pickle.dumps(jax.device_get(checkpoint)))


def load_checkpoint(path, kind=None):
    """Read a checkpoint written by :func:`save_checkpoint`; ``kind``: the class it must be
    (default :class:`~dajax.tune.TuneCheckpoint`). Checkpoints are pickles: load only run
    folders you (or dajax) wrote. Raises ``ValueError`` if it is missing or corrupt."""
    if kind is None:
        from .tune import TuneCheckpoint as kind

    path = Path(path)
    try:
        checkpoint = pickle.loads(path.read_bytes())
    except FileNotFoundError as err:
        raise ValueError(f"no checkpoint at {path}") from err
    except Exception as err:  # truncated or foreign file
        raise ValueError(f"corrupt checkpoint {path}: {err}") from err
    if not isinstance(checkpoint, kind):
        raise ValueError(
            f"corrupt checkpoint {path}: holds a {type(checkpoint).__name__}, not a {kind.__name__}"
        )
    return checkpoint
