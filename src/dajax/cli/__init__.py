"""The ``dajax`` command line.

A bad argument prints one line and exits with status 2 (an I/O error: status 1). SIGINT or
SIGTERM stops any command cleanly with status 130 or 143, within ``SIGNAL_GRACE`` s also
inside a long XLA computation (see ``_signals.Watchdog``): every file is written atomically
and ``tune`` and ``sweep`` checkpoint after every step or chunk, so a stopped run keeps all
it finished, and ``--resume RUN`` continues it to the result an uninterrupted run gives.
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
import tempfile
import threading

from ..core.compile_cache import use_compilation_cache
from ..core.jobs import start_job
from ..core.xla_flags import ONE_FUNCTION_LOOPS, add_xla_flags
from ._animate import add_parser as _animate_parser
from ._certify import add_parser as _certify_parser
from ._config import add_parser as _config_parser
from ._figures import add_parser as _figures_parser
from ._options import FLOAT32, NO_COMPILATION_CACHE, Parser
from ._pareto import add_parser as _pareto_parser
from ._signals import SIGNAL_GRACE, SIGNALS, Interrupted, Watchdog, on_signal
from ._simulate import add_parser as _simulate_parser
from ._sweep import add_parser as _sweep_parser
from ._timing import Ledger, process_age
from ._tune import add_parser as _tune_parser

__all__ = ["SIGNAL_GRACE", "Interrupted", "build_parser", "console", "main"]

#: The commands' parsers, in the order ``dajax --help`` lists them: each command's module
#: (``_tune.py`` for ``dajax tune``) has an ``add_parser``, which adds its parser with
#: its ``run`` as the default that runs it.
COMMANDS = (
    _simulate_parser,
    _tune_parser,
    _sweep_parser,
    _pareto_parser,
    _animate_parser,
    _certify_parser,
    _config_parser,
    _figures_parser,
)

_watchdog: Watchdog | None = None  # the dajax command's (console()), if running
_running = None  # the parsed arguments of the command that main() runs
_startup = None  # the seconds the dajax command's process took to start (console())


def build_parser() -> argparse.ArgumentParser:
    """The parser of the ``dajax`` command line: one sub-command per module of
    ``COMMANDS``."""
    # No abbreviated options: ``--resume`` checks which options were given by their names.
    parser = Parser(
        prog="dajax",
        description=__doc__,
        allow_abbrev=False,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--float32", **FLOAT32)
    parser.add_argument("--no-compilation-cache", **NO_COMPILATION_CACHE)
    subparsers = parser.add_subparsers(dest="command", required=True)
    for add_parser in COMMANDS:
        add_parser(subparsers)
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    args.given = {a.split("=", 1)[0] for a in argv if a.startswith("--")}
    args.folder = None  # the run folder, once it holds a config.json
    global _running
    _running = args
    handlers = {}  # the previous ones, restored on the way out
    try:
        if threading.current_thread() is threading.main_thread():
            for sig in SIGNALS:
                handlers[sig] = signal.signal(sig, on_signal)
        # (an application: XLA's flags are its to set, before JAX starts; dajax.core.xla_flags)
        add_xla_flags(ONE_FUNCTION_LOOPS)
        if not args.float32:
            import jax

            # The command line is an application: it picks float64 unless told otherwise.
            # (Importing the dajax package never changes JAX's configuration.)
            jax.config.update("jax_enable_x64", True)
        _use_cache(
            None if args.no_compilation_cache else os.environ.get("DAJAX_COMPILATION_CACHE", "")
        )
        if args.command == "sweep":
            start_job(args.coordinator, args.num_processes, args.process_id, detect=args.detect_job)
        with Ledger(_startup) as ledger:
            code = args.run(args)
        if code == 0 and args.command != "config":  # (config prints a cell file, only that)
            sys.stdout.flush()  # (the line goes last, on stderr: stdout stays the command's own)
            print(ledger.line(args.command), file=sys.stderr)
        return code
    except ValueError as err:
        if _out_of_memory(err):
            print(_memory_line(args, err), file=sys.stderr)
            return 1
        print(f"dajax {args.command}: error: {err}", file=sys.stderr)
        return 2
    except (MemoryError, RuntimeError) as err:  # (NumPy's and XLA's allocation failures)
        if not _out_of_memory(err):
            raise
        print(_memory_line(args, err), file=sys.stderr)
        return 1
    except BrokenPipeError:  # (stdout closed early, as by `| head`: nothing left to say)
        sys.stdout = open(os.devnull, "w")  # (so that the interpreter's flush at exit is quiet)
        return 0
    except OSError as err:
        print(f"dajax {args.command}: error: {err}", file=sys.stderr)
        return 1
    except Interrupted as stop:
        if _watchdog is not None:
            _watchdog.handled.set()
        print(_interrupted(args, stop.signum), file=sys.stderr)
        return 128 + stop.signum
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)


def _use_cache(setting: str | None) -> None:
    """The command's persistent compilation cache: ``setting`` None ("--no-compilation-cache")
    or "off" (``DAJAX_COMPILATION_CACHE=off``, or "0") turns JAX's off for this process; ""
    (unset) uses the user's cache folder (or JAX's own setting), anything else is a folder."""
    import jax

    if setting is None or setting.strip().lower() in ("off", "0", "false", "no", "none"):
        jax.config.update("jax_enable_compilation_cache", False)
        return
    try:
        folder = use_compilation_cache(setting or None)
        probe = tempfile.NamedTemporaryFile(dir=folder, prefix=".dajax-probe-")
        probe.close()  # (deleted: the folder takes a new file)
    except (ValueError, OSError) as err:
        jax.config.update("jax_enable_compilation_cache", False)
        print(f"dajax: note: compilation cache off for this run: {err}", file=sys.stderr)


def _out_of_memory(err: BaseException) -> bool:
    """Whether ``err`` is an allocation failure (NumPy's MemoryError, XLA's
    RESOURCE_EXHAUSTED)."""
    return isinstance(err, MemoryError) or str(err).startswith("RESOURCE_EXHAUSTED")


def _memory_line(args, err: BaseException) -> str:
    """The one line of a command that ran out of memory."""
    said = str(err).splitlines()[0] if str(err) else type(err).__name__
    return (
        f"dajax {args.command}: error: out of memory ({said}); ask for less at once: a "
        "smaller sweep grid or --chunk-size, fewer robust plants, or a shorter horizon"
    )


def _interrupted(args, signum: int) -> str:
    """The one line printed when a signal stops a command."""
    said = f"dajax {args.command}: stopped by {signal.Signals(signum).name}"
    if args.command not in ("tune", "sweep"):
        return said
    if args.folder is None:
        return f"{said} before it wrote a run folder; nothing to resume"
    flag = "--float32 " if args.float32 else ""
    return (
        f"{said}; {args.folder} keeps every finished step; continue with: "
        f"dajax {flag}{args.command} --resume {shlex.quote(str(args.folder))}"
    )


def console() -> None:
    """The ``dajax`` command: ``main``, and after SIGINT or SIGTERM an exit that skips
    the interpreter's teardown, which can crash (SIGSEGV) when the signal stopped the command
    while XLA's threads were compiling. Everything was written and flushed by then."""
    global _watchdog, _startup

    _startup = process_age()

    def line(signum: int) -> str:
        if _running is None:
            return f"dajax: stopped by {signal.Signals(signum).name}"
        return _interrupted(_running, signum)

    # (only here, in the command's own process: main() also runs inside other programs,
    # a test or a notebook, which a watchdog must never exit)
    _watchdog = Watchdog(line)
    unraisable = sys.unraisablehook

    def dropped(info):  # (the handler's exception, dropped in a GC callback: no traceback)
        if not isinstance(info.exc_value, Interrupted):
            unraisable(info)

    sys.unraisablehook = dropped
    try:
        code = main()
    finally:
        sys.unraisablehook = unraisable
        _watchdog.close()
        _watchdog = None
    if code in (128 + signal.SIGINT, 128 + signal.SIGTERM):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    console()
