"""JAX's persistent compilation cache, set up for dajax's programs: a folder of compiled
executables that a later process loads instead of compiling again.

JAX keys each entry by the program itself (its HLO, without source locations), the JAX and
XLA versions, the XLA flags, the compile options and the devices, so a changed program, a
changed flag or another JAX never reuses an entry compiled for another: it compiles and adds
its own. Nothing here runs at import: :func:`use_compilation_cache` is the user's (or a
command's) choice, as x64 is.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

from ._validate import check_number

#: The size past which :func:`use_compilation_cache` prunes the folder, in bytes (2 GiB).
DEFAULT_MAX_BYTES = 2 * 2**30


def default_folder() -> Path:
    """The user's cache folder for dajax's compiled programs.

    Returns:
        ``$XDG_CACHE_HOME/dajax/jax``, or ``~/.cache/dajax/jax`` where that is not set.
    """
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "dajax" / "jax"


#: The endings of the files JAX writes into a cache folder; ``prune`` touches no other file.
ENTRY_SUFFIXES = ("-cache", "-atime")


def prune(folder, max_bytes: int) -> int:
    """Delete the least recently used entries of a cache folder whose entries hold more than
    ``max_bytes``, down to half of it. Only JAX's entry files are counted and deleted (names
    ending in ``ENTRY_SUFFIXES``); an entry that another process removed first is skipped.

    Args:
        folder: the cache folder.
        max_bytes: its bound, in bytes.

    Returns:
        The bytes deleted (0 when the folder is within its bound).
    """
    entries = []
    for path in Path(folder).glob("*"):
        if not path.name.endswith(ENTRY_SUFFIXES):
            continue
        try:
            info = path.stat()
        except FileNotFoundError:
            continue
        entries.append((max(info.st_atime, info.st_mtime), info.st_size, path))
    total = sum(size for _, size, _ in entries)
    if total <= max_bytes:
        return 0
    deleted = 0
    for _, size, path in sorted(entries):  # (least recently used first)
        if total - deleted <= max_bytes // 2:
            break
        path.unlink(missing_ok=True)
        deleted += size
    return deleted


def use_compilation_cache(path=None, *, max_bytes: int = DEFAULT_MAX_BYTES) -> Path:
    """Turn on JAX's persistent compilation cache for this process, for every program.

    JAX's default leaves out programs that compile in under a second, which is most of
    dajax's; here every program is cached. The folder is pruned to half of ``max_bytes``
    (least recently used first) when it holds more. This changes JAX's configuration, so
    call it before the first computation; importing dajax never does.

    Args:
        path: the cache folder; None for the folder JAX is already set to (its
            ``jax_compilation_cache_dir``, e.g. from ``JAX_COMPILATION_CACHE_DIR``), else
            ``default_folder()``'s.
        max_bytes: the folder's bound, in bytes, > 0.

    Returns:
        The cache folder (made if it did not exist).

    Raises:
        ValueError: ``max_bytes`` not a positive integer, or a folder that cannot be made.
    """
    max_bytes = check_number("max_bytes", max_bytes, low=0, strict=True, integer=True)
    if path is None:
        path = jax.config.jax_compilation_cache_dir or default_folder()
    folder = Path(path).expanduser()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"compilation cache folder {str(folder)!r}: {err}") from err
    prune(folder, max_bytes)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
