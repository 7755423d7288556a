"""Run folders: everything a run computed, written atomically so that nothing is half-saved.

A run folder holds ``config.json`` (system, scenario, weights, scheme, versions),
``gains_<label>.json`` (loadable with ``Gains.from_dict``), ``history_<label>.csv``,
figures (PNG) and checkpoints (``.npz``). A checkpoint is plain NumPy arrays plus one JSON
document; object arrays are refused when read, so loading a run folder executes no code.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import os
import re
import secrets
import zipfile
from pathlib import Path
from typing import NamedTuple

import jax
import numpy as np


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and ``os.replace``.

    Args:
        path: the file to write; its folder is made if missing.
        text: the contents, written as UTF-8.

    Returns:
        ``path`` as a ``Path``.
    """
    return atomic_write_bytes(path, text.encode())


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and ``os.replace``.

    A reader sees the old file or the new one, never a part.

    Args:
        path: the file to write; its folder is made if missing.
        data: the contents.

    Returns:
        ``path`` as a ``Path``.
    """
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def _umask() -> int:
    """The process's file-mode creation mask (read by setting it and setting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: The temporary files ``atomic_path`` is writing now (named before they exist, so that
#: no signal can leave one unnamed): what ``remove_partial_files`` deletes.
_IN_FLIGHT: set[Path] = set()


def remove_partial_files() -> None:
    """Delete every temporary file that this process's atomic writes have not finished.

    For a process about to stop without unwinding (``os._exit``), which would leave them
    behind.
    """
    for tmp in list(_IN_FLIGHT):
        tmp.unlink(missing_ok=True)


def remove_stale_partial_files(folder) -> list[Path]:
    """Delete the temporary files that killed processes' atomic writes left in ``folder``.

    For a run folder that is being resumed, which no other process writes to.

    Args:
        folder: the folder.

    Returns:
        The paths deleted.
    """
    stale = [p for p in Path(folder).glob(".*") if _PARTIAL.fullmatch(p.name)]
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


#: The name of ``atomic_path``'s temporary file: ``.<name>.<12 hex digits><suffix>``,
#: the suffix ``.tmp`` or ``.tmp.<ext>`` (an animation's writer needs its extension).
_PARTIAL = re.compile(r"\..+\.[0-9a-f]{12}\.tmp(\.\w+)?")


@contextlib.contextmanager
def atomic_path(path, suffix: str = ".tmp"):
    """A context manager: a temporary path beside ``path``, moved onto it when the block ends.

    For a writer that wants a file name. When the block ends, the file is synced and moved
    onto ``path`` with ``os.replace``; if the block raises, it is removed and ``path`` is
    left as it was.

    Args:
        path: the file to write in the end; its folder is made if missing.
        suffix: how the temporary file's name ends.

    Yields:
        The temporary ``Path``, an empty file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = None
    try:
        while tmp is None:
            name = path.parent / f".{path.name}.{secrets.token_hex(6)}{suffix}"
            # (named and registered before it exists: from here on an exception removes it)
            _IN_FLIGHT.add(name)
            tmp = name
            try:
                # (private until done; O_EXCL: never another writer's file)
                os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
            except FileExistsError:  # (another writer's name: not ours to remove)
                tmp = None
                _IN_FLIGHT.discard(name)
        yield tmp
        with open(tmp, "r+b") as f:  # (a writer may have closed it unsynced)
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # as open() would
        os.replace(tmp, path)
    except BaseException:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise
    finally:
        if tmp is not None:
            _IN_FLIGHT.discard(tmp)


def to_jsonable(obj):
    """Dataclasses, dicts, sequences, arrays and scalars as plain JSON values.

    Args:
        obj: the value.

    Returns:
        The value with dataclasses as dicts, tuples as lists and arrays as (nested) lists
        or scalars.
    """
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
    """Write ``data`` (see ``to_jsonable``) to ``path`` as indented JSON, atomically.

    Args:
        path: the file to write.
        data: the value.

    Returns:
        ``path`` as a ``Path``.
    """
    return atomic_write_text(path, json.dumps(to_jsonable(data), indent=2) + "\n")


def write_rows_csv(path, rows: list[dict], names: list[str] | None = None) -> Path:
    """Write ``rows`` to ``path`` as a CSV file, atomically.

    Floats are written as ``repr`` (they read back exactly), anything else as ``str``.

    Args:
        path: the file to write.
        rows: dicts with the same keys, which make the header, in order.
        names: the header when there are no rows.

    Returns:
        ``path`` as a ``Path``.
    """
    names = list(rows[0]) if rows else list(names or [])
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(names)
    for row in rows:
        writer.writerow([repr(v) if isinstance(v, float) else str(v) for v in row.values()])
    return atomic_write_text(path, buf.getvalue())


def write_history_csv(path, history: dict) -> Path:
    """Write a history to ``path`` as a CSV file: one row per step, one column per entry.

    Args:
        path: the file to write.
        history: entry name -> a sequence of floats, one per step, all of one length.

    Returns:
        ``path`` as a ``Path``.
    """
    names = list(history)
    n = len(history[names[0]]) if names else 0
    rows = [{"step": i, **{k: float(history[k][i]) for k in names}} for i in range(n)]
    return write_rows_csv(path, rows, ["step", *names])


def versions() -> dict[str, str]:
    """The versions of dajax, JAX, optax and NumPy in this process.

    Returns:
        Package name -> version string.
    """
    import optax

    from .._version import __version__

    return {
        "dajax": __version__,
        "jax": jax.__version__,
        "optax": optax.__version__,
        "numpy": np.__version__,
    }


def fingerprint(*trees) -> str:
    """A hash of pytrees' structure (static fields included) and leaf values.

    Equal for the same problem whatever the process, so that a checkpoint can check what it
    belongs to.

    Args:
        *trees: the pytrees.

    Returns:
        The SHA-256 hex digest.
    """
    import hashlib

    leaves, treedef = jax.tree_util.tree_flatten(trees)
    digest = hashlib.sha256(str(treedef).encode())
    for leaf in leaves:
        arr = np.asarray(leaf)
        digest.update(f"{arr.dtype}{arr.shape}".encode())
        digest.update(np.ascontiguousarray(arr).tobytes())
    return digest.hexdigest()


def gains_record(gains, scheme: str, system, scenario) -> dict:
    """What a run folder's gains file holds; ``Gains.from_dict`` reads it back.

    Args:
        gains: one gain set.
        scheme: the scheme they are for.
        system: the system, fingerprinted.
        scenario: the scenario, fingerprinted.

    Returns:
        ``gains.to_dict()`` with ``scheme`` and the ``fingerprint`` of ``system`` and
        ``scenario`` added.
    """
    return {**gains.to_dict(), "scheme": scheme, "fingerprint": fingerprint(system, scenario)}


#: The name of the JSON document inside a checkpoint file.
_META = "__meta__.json"


def write_arrays(path, arrays: dict[str, np.ndarray], meta: dict) -> Path:
    """Write named arrays and a JSON-able ``meta`` dict to ``path`` (an ``.npz``), atomically.

    Args:
        path: the file to write.
        arrays: name -> array.
        meta: a dict ``to_jsonable`` makes JSON.

    Returns:
        ``path`` as a ``Path``.

    Raises:
        ValueError: if an array takes the name reserved for ``meta``.
    """
    buffer = io.BytesIO()
    arrays = {name: np.asarray(value) for name, value in arrays.items()}
    if _META in arrays:
        raise ValueError(f"{_META} is reserved")
    meta_bytes = np.frombuffer(json.dumps(to_jsonable(meta)).encode(), dtype=np.uint8)
    np.savez(buffer, **arrays, **{_META: meta_bytes})
    return atomic_write_bytes(path, buffer.getvalue())


def read_arrays(path) -> tuple[dict[str, np.ndarray], dict]:
    """Read the arrays and the meta dict that ``write_arrays`` wrote.

    Object arrays are refused (NumPy's default), so reading executes no code.

    Args:
        path: the ``.npz`` file.

    Returns:
        ``(arrays, meta)``: name -> array, and the meta dict.

    Raises:
        ValueError: naming ``path``, if it is missing, truncated or not such a file.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            magic = f.read(4)
        if magic != b"PK\x03\x04":
            raise ValueError("not an .npz file")
        with np.load(path) as data:  # (object arrays refused: NumPy's default)
            arrays = {name: data[name] for name in data.files}
    except FileNotFoundError:
        raise ValueError(f"no checkpoint at {path}") from None
    except (zipfile.BadZipFile, EOFError) as err:
        raise ValueError(f"corrupt checkpoint {path}: truncated or damaged ({err})") from None
    except ValueError as err:
        if "object" in str(err).lower():
            err = "it holds object arrays, which are never loaded"
        raise ValueError(f"corrupt checkpoint {path}: {err}") from None
    except OSError as err:
        raise ValueError(f"corrupt checkpoint {path}: {err}") from None
    try:
        meta = json.loads(arrays.pop(_META).tobytes().decode())
    except (KeyError, UnicodeDecodeError, ValueError) as err:
        raise ValueError(f"corrupt checkpoint {path}: no readable {_META} ({err})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"corrupt checkpoint {path}: {_META} is not a JSON object")
    return arrays, meta


class StoredTree(NamedTuple):
    """A pytree as a checkpoint stores it; ``restore`` rebuilds it on a live tree.

    Attributes:
        treedef: the tree's structure in words (``str`` of the treedef).
        leaves: its leaves, NumPy arrays.
    """

    treedef: str
    leaves: tuple

    @classmethod
    def of(cls, tree) -> StoredTree:
        """The StoredTree of ``tree``.

        Args:
            tree: a pytree.

        Returns:
            Its structure and its leaves as NumPy arrays.
        """
        leaves, treedef = jax.tree_util.tree_flatten(tree)
        return cls(str(treedef), tuple(np.asarray(leaf) for leaf in leaves))

    def restore(self, like, what: str):
        """The stored tree, rebuilt on the structure of ``like``.

        Args:
            like: a live tree of the same structure, shapes and dtypes.
            what: what the tree is, to start an error message with.

        Returns:
            The stored tree, leaves as NumPy arrays.

        Raises:
            ValueError: unless structure, shapes and dtypes all match.
        """
        leaves, treedef = jax.tree_util.tree_flatten(like)
        if str(treedef) != self.treedef or len(leaves) != len(self.leaves):
            raise ValueError(f"{what}: the stored structure differs from this run's")
        for i, (live, stored) in enumerate(zip(leaves, self.leaves)):
            live = np.asarray(live)
            if live.shape != stored.shape or live.dtype != stored.dtype:
                raise ValueError(
                    f"{what}: leaf {i} is {stored.dtype}{list(stored.shape)}, this run's is "
                    f"{live.dtype}{list(live.shape)}"
                )
        return jax.tree_util.tree_unflatten(treedef, [np.asarray(x) for x in self.leaves])


def save_checkpoint(path, checkpoint) -> Path:
    """Write a checkpoint to ``path`` (an ``.npz``), atomically.

    Args:
        path: the file to write.
        checkpoint: a ``dajax.TuneCheckpoint`` or ``dajax.SweepCheckpoint``: anything with
            ``to_arrays() -> (arrays, meta)``.

    Returns:
        ``path`` as a ``Path``.
    """
    arrays, meta = checkpoint.to_arrays()
    return write_arrays(path, arrays, {"kind": type(checkpoint).__name__, **meta})


def load_checkpoint(path, kind):
    """Read a checkpoint that [`save_checkpoint`][dajax.save_checkpoint] wrote; executes no code.

    Args:
        path: the ``.npz`` file.
        kind: the checkpoint's class, e.g. ``dajax.TuneCheckpoint``: anything with
            ``from_arrays(arrays, meta)``.

    Returns:
        The checkpoint, an instance of ``kind``.

    Raises:
        ValueError: if the file is missing, truncated, tampered with or of another kind; the
            file and its folder are left as they are.
    """
    arrays, meta = read_arrays(path)
    found = meta.get("kind")
    if found != kind.__name__:
        what = "no checkpoint kind" if found is None else f"a {found!r}"
        raise ValueError(f"corrupt checkpoint {path}: holds {what}, not a {kind.__name__}")
    try:
        return kind.from_arrays(arrays, meta)
    except KeyError as err:
        raise ValueError(f"corrupt checkpoint {path}: missing entry {err}") from None
    except (TypeError, ValueError) as err:
        raise ValueError(f"corrupt checkpoint {path}: {err}") from None
