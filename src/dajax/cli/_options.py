"""The parser's shared parts: one-line errors, help that shows defaults, the checked number
types, and the options several commands take."""

from __future__ import annotations

import argparse
import math

from ..app.fields import RUN_DEFAULTS
from ..app.recorded import PAPER_MOTION_TIME
from ..app.specs import is_margin
from ..tuning.optimizers import OPTIMIZERS


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (no usage block)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


class HelpWithDefaults(argparse.HelpFormatter):
    """Help that shows each option's default, where it has one worth showing."""

    def _get_help_string(self, action):
        text = action.help or ""
        shown = action.default not in (None, False, argparse.SUPPRESS)
        if shown and action.option_strings and "%(default)" not in text:
            listed = isinstance(action.default, list)
            text += (
                f" (default: {' '.join(action.default)})" if listed else " (default: %(default)s)"
            )
        return text


def positive(kind):
    """An argument type: a finite ``kind`` (int or float) > 0."""

    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            what = "an integer" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"must be {what} > 0, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be finite, got {text}")
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return value

    return parse


def margin(text: str) -> float:
    """A stability margin from the command line (``dajax.app.specs.is_margin``)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not is_margin(value):
        raise argparse.ArgumentTypeError(f"must be a damping ratio in [0, 1), got {text!r}")
    return value


FLOAT32 = dict(action="store_true", help="run in float32 (default float64)")
NO_COMPILATION_CACHE = dict(
    action="store_true",
    help="compile afresh, without the persistent compilation cache (default: on, in "
    "$XDG_CACHE_HOME/dajax/jax or ~/.cache/dajax/jax; DAJAX_COMPILATION_CACHE=off turns it "
    "off too, a folder moves it)",
)
CONFIG = dict(
    metavar="TOML",
    help="cell file: system, scenario, cost, run settings (dajax config --paper writes "
    "the paper's); a flag given on the command line overrides it",
)
NO_ANIMATION = dict(action="store_true", help="write no animation (GIF) of the arms")
MOTION_TIME = dict(
    type=positive(float),
    default=PAPER_MOTION_TIME,
    help="duration of the leader's move [s], at most --horizon",
)


def add_command(subparsers, name: str, help_: str) -> argparse.ArgumentParser:
    """A command's parser, which also takes ``--float32`` and ``--no-compilation-cache``
    after the command's name."""
    command = subparsers.add_parser(
        name,
        help=help_,
        allow_abbrev=False,
        formatter_class=HelpWithDefaults,
    )
    # (also after the command; SUPPRESS keeps a --float32 given before it)
    command.add_argument("--float32", **FLOAT32, default=argparse.SUPPRESS)
    command.add_argument(
        "--no-compilation-cache", **NO_COMPILATION_CACHE, default=argparse.SUPPRESS
    )
    return command


def add_scenario(command) -> None:
    """The scenario's flags: --horizon, --dt and --motion-time, each > 0."""
    command.add_argument("--horizon", type=positive(float), default=3.0, help="simulated time [s]")
    command.add_argument("--dt", type=positive(float), default=1e-3, help="integration step [s]")
    command.add_argument("--motion-time", **MOTION_TIME)


def add_run_options(command) -> None:
    """The options of a command that writes a resumable run folder (tune, sweep, pareto)."""
    add_scenario(command)
    command.add_argument("--config", **CONFIG)
    command.add_argument("--out", help="run folder (default runs/<name>)")
    command.add_argument("--name", help="run name under runs/")
    command.add_argument("--quiet", action="store_true", help="no progress bars")
    command.add_argument(
        "--resume",
        metavar="RUN",
        help="continue an interrupted run folder, with its own settings",
    )


def add_tuner_options(command, per: str) -> None:
    """--steps and --optimizer, of a command that tunes (``per``: what each tuning is)."""
    command.add_argument(
        "--steps",
        type=positive(int),
        default=RUN_DEFAULTS["run.steps"],
        help=f"tuner steps per {per}",
    )
    command.add_argument(
        "--optimizer",
        choices=OPTIMIZERS,
        default=RUN_DEFAULTS["run.optimizer"],
        help="auto (lm where the cost is a sum of squares and the start does not diverge, "
        "else lbfgs), L-BFGS, Adam or Levenberg-Marquardt (lm)",
    )
