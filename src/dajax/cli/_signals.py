"""SIGINT and SIGTERM: the handler that stops a command cleanly, and the watchdog that stops
the process when the signal finds the main thread inside a long native call."""

from __future__ import annotations

import os
import signal
import sys
import threading

from ..core.storage import remove_partial_files

SIGNALS = (signal.SIGINT, signal.SIGTERM)

#: Seconds a signal waits for the main thread before the process stops without it.
SIGNAL_GRACE = 2.0


class Interrupted(BaseException):
    """Raised by the SIGINT / SIGTERM handler. A BaseException (like KeyboardInterrupt), so
    that no ``except Exception`` on the way up swallows it."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


class Watchdog:
    """Stops the process when SIGINT or SIGTERM finds the main thread inside a long native
    call that releases the GIL (XLA's and LAPACK's do): such a call runs no Python until it
    returns, so ``on_signal`` cannot run there; and where it runs inside a garbage
    collector's callback, its exception is dropped. The C-level handler writes the signal to
    a pipe (``signal.set_wakeup_fd``); if ``dajax.cli.main`` has not caught the handler's
    exception ``SIGNAL_GRACE`` s later, this thread deletes the temporary file of any write
    in progress, prints the command's one line and exits with 128 + the signal. Every file is
    written atomically, so none is left half-written, and a run folder keeps every finished
    step."""

    def __init__(self, message):
        self.handled = threading.Event()
        self._message = message
        self._read, self._write = os.pipe()
        os.set_blocking(self._write, False)
        self._previous = signal.set_wakeup_fd(self._write)
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()

    def _watch(self):
        while True:
            data = os.read(self._read, 1)
            if not data:  # closed: the command returned
                return
            if data[0] in SIGNALS:
                break
        if self.handled.wait(SIGNAL_GRACE):
            return
        remove_partial_files()  # (os._exit unwinds nothing: an unfinished write's temp file)
        sys.stderr.write(self._message(data[0]) + "\n")
        sys.stderr.flush()
        os._exit(128 + data[0])

    def close(self):
        signal.set_wakeup_fd(self._previous)
        os.close(self._write)  # (the thread reads end-of-file and ends)
        self._thread.join(timeout=SIGNAL_GRACE + 1.0)
        os.close(self._read)


def on_signal(signum, frame):
    """The SIGINT / SIGTERM handler of a command: raises ``Interrupted``."""
    # (The watchdog stands down only once main() catches the exception: raised inside a
    # garbage-collector callback or a __del__, it is dropped, and the command would go on
    # to finish as if never stopped; the watchdog then ends it.)
    for sig in SIGNALS:  # one clean exit is enough: ignore repeats while it runs
        signal.signal(sig, signal.SIG_IGN)
    raise Interrupted(signum)
