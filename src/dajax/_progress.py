"""A minimal progress bar on stderr (no dependency); silent when disabled."""

from __future__ import annotations

import sys
import time


class Progress:
    """``with Progress(total, "sweep") as bar: bar.update(n)``; prints to stderr."""

    def __init__(self, total: int, label: str, enabled: bool = True, stream=None):
        self.total, self.label, self.enabled = max(int(total), 1), label, enabled
        self.done, self.start = 0, time.perf_counter()
        self.stream = sys.stderr if stream is None else stream

    def update(self, n: int = 1, note: str = "") -> None:
        self.done = min(self.done + n, self.total)
        if not self.enabled:
            return
        frac = self.done / self.total
        bar = "#" * int(30 * frac)
        elapsed = time.perf_counter() - self.start
        self.stream.write(
            f"\r{self.label} [{bar:<30}] {self.done}/{self.total} {elapsed:6.1f}s {note}"
        )
        self.stream.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
        return False
