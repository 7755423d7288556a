"""Where a command's time went, in one line: start-up (Python importing dajax and JAX),
compiling or loading programs, running them, and writing figures and files.

Compile-or-load time is JAX's own account (its monitoring events for tracing, lowering and
the backend's compile, which on a cache hit is the cache's load), with the persistent
cache's hits and misses; writing is what ran inside ``writing()``; the run is the rest.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import time
import warnings

import jax

#: JAX's events whose durations make up compiling (or loading) a program.
COMPILE_EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)
#: JAX's warning when a cache entry cannot be read (corrupt) or written (read-only, full).
CACHE_ERROR = re.compile(
    r"Error (reading|writing) persistent compilation cache entry for '[^']*': (.*)", re.S
)
_HIT, _MISS = "/jax/compilation_cache/cache_hits", "/jax/compilation_cache/cache_misses"


class Ledger:
    """The seconds of one command, kept by JAX's monitoring listeners while it is current."""

    current: Ledger | None = None  # (the running command's; listeners add to it)
    _listening = False

    def __init__(self, startup: float | None = None):
        """``startup``: the seconds before the command began (the ``dajax`` process's import
        of Python, JAX and dajax), None where unknown or not the command's own process."""
        self.started = time.perf_counter()
        self.startup = startup
        self.compiling, self.writing = [], []  # ((start, end) of each, perf_counter s)
        self.programs = self.hits = self.misses = self.cache_errors = 0
        self.cache_error = ""  # (the last such error, as JAX gave it)

    def __enter__(self) -> Ledger:
        if not Ledger._listening:  # (JAX's listeners cannot be removed: one pair, for good)
            jax.monitoring.register_event_duration_secs_listener(_on_duration)
            jax.monitoring.register_event_listener(_on_event)
            Ledger._listening = True
        Ledger.current = self
        self._show, warnings.showwarning = warnings.showwarning, self._warned
        return self

    def __exit__(self, *exc) -> None:
        Ledger.current = None
        warnings.showwarning = self._show
        if self.cache_errors:
            print(
                f"dajax: note: {self.cache_errors} programs compiled because the compilation "
                f"cache could not read or write their entries (last: {self.cache_error})",
                file=sys.stderr,
            )

    def _warned(self, message, category, *args, **kwargs) -> None:
        """Count JAX's warnings of a cache entry it could not read or write (one per
        program: a corrupt or unwritable folder would print dozens); show the rest."""
        said = CACHE_ERROR.match(str(message))
        if said:
            self.cache_errors += 1
            self.cache_error = f"{said[1]} an entry: {said[2].splitlines()[0][:200]}"
            return
        self._show(message, category, *args, **kwargs)

    def line(self, command: str) -> str:
        """The command's last line: where its wall time went, in seconds."""
        total = time.perf_counter() - self.started
        compiling, writing = _merged(self.compiling), _merged(self.writing)
        compile_s = _length(compiling)  # (JAX traces inner programs inside outer ones)
        write_s = _length(writing) - _length(_common(writing, compiling))
        run = max(0.0, total - compile_s - write_s)
        if self.hits or self.misses:
            cached = f": {self.hits} loaded from the cache, {self.misses} compiled"
        else:
            cached = ", no persistent cache"
        startup = "" if self.startup is None else f"start-up {self.startup:.1f} s, "
        return (
            f"dajax {command}: {(self.startup or 0.0) + total:.1f} s: {startup}"
            f"compile or load {compile_s:.1f} s ({self.programs} programs{cached}), "
            f"run {run:.1f} s, write {write_s:.1f} s"
        )


def process_age() -> float | None:
    """Seconds since this process started (Linux's /proc), else None where unknown."""
    try:
        with open("/proc/self/stat") as stat, open("/proc/uptime") as uptime:
            started = int(stat.read().rsplit(")", 1)[1].split()[19])  # (field 22: ticks)
            return max(0.0, float(uptime.read().split()[0]) - started / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return None


def _on_duration(event: str, seconds: float, **_) -> None:
    ledger = Ledger.current
    if ledger is not None and event in COMPILE_EVENTS:
        end = time.perf_counter()
        ledger.compiling.append((end - seconds, end))
        ledger.programs += event == COMPILE_EVENTS[-1]


def _on_event(event: str, **_) -> None:
    ledger = Ledger.current
    if ledger is not None:
        ledger.hits += event == _HIT
        ledger.misses += event == _MISS


@contextlib.contextmanager
def writing():
    """Count the time inside as writing (figures, animations, files) for the current
    command, less any compiling it did."""
    ledger, start = Ledger.current, time.perf_counter()
    try:
        yield
    finally:
        if ledger is not None:
            ledger.writing.append((start, time.perf_counter()))


def _merged(spans: list) -> list:
    """The union of (start, end) spans, as sorted disjoint spans."""
    out = []
    for start, end in sorted(spans):
        if out and start <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], end))
        else:
            out.append((start, end))
    return out


def _common(a: list, b: list) -> list:
    """The intersection of two lists of sorted disjoint spans."""
    out, i, j = [], 0, 0
    while i < len(a) and j < len(b):
        start, end = max(a[i][0], b[j][0]), min(a[i][1], b[j][1])
        if start < end:
            out.append((start, end))
        i, j = (i + 1, j) if a[i][1] < b[j][1] else (i, j + 1)
    return out


def _length(spans: list) -> float:
    return sum(end - start for start, end in spans)
