"""What a run folder's ``config.json`` must hold for each command, to be resumed, animated
or certified: ``spec[key] = (test, what it must be)``, and ``check_config``."""

from __future__ import annotations

import math

from ..model.gains import DAMPING_CASES
from ..model.system import SCHEMES
from ..tuning.optimizers import OPTIMIZERS
from ..tuning.pareto import TRADED_TERMS


def positive_number(v) -> bool:
    """Whether ``v`` is a finite number > 0 (not a bool)."""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def positive_int(v) -> bool:
    """Whether ``v`` is an integer > 0 (not a bool)."""
    return isinstance(v, int) and not isinstance(v, bool) and v > 0


def is_margin(v) -> bool:
    """Whether ``v`` is a stability margin ``--require-stable`` takes: a number in [0, 1)."""
    return isinstance(v, int | float) and not isinstance(v, bool) and 0 <= v < 1


def one_of(valid):
    """A test: one of the strings ``valid``."""
    return lambda v: isinstance(v, str) and v in valid


def list_of(test):
    """A test: a non-empty list whose every entry passes ``test``."""
    return lambda v: isinstance(v, list) and len(v) > 0 and all(test(x) for x in v)


def check_config(where: str, config: dict, spec: dict) -> None:
    """Raise ``ValueError`` (starting with ``where``) unless ``config`` has every setting
    ``spec`` names, each passing its test: ``spec[key] = (test, what it must be)``."""
    for key, (test, what) in spec.items():
        if key not in config and not test(None):  # a setting that may be null may be absent
            raise ValueError(f"{where}: config.json has no {key!r}")
        if not test(config.get(key)):
            raise ValueError(f"{where}: config.json's {key} must be {what}, got {config[key]!r}")


_SCHEME = (one_of(SCHEMES), f"one of {', '.join(SCHEMES)}")
_OPTIMIZER = (one_of(OPTIMIZERS), " or ".join(OPTIMIZERS))

#: What every run's config.json must hold.
RUN_SPEC = {
    "horizon": (positive_number, "a number > 0"),
    "dt": (positive_number, "a number > 0"),
}

#: What a tune run's config.json must hold, to be resumed or animated.
TUNE_SPEC = {
    **RUN_SPEC,
    "schemes": (list_of(one_of(SCHEMES)), f"a list of {', '.join(SCHEMES)}"),
    "presets": (list_of(one_of(DAMPING_CASES)), f"a list of {', '.join(DAMPING_CASES)}"),
    "steps": (positive_int, "an integer > 0"),
    "optimizer": _OPTIMIZER,
    "grad_checkpoint": (lambda v: v is None or positive_int(v), "null or an integer > 0"),
    "require_stable": (
        lambda v: v is None or is_margin(v),
        "null or a number in [0, 1)",
    ),
    "check_gradients": (lambda v: v is None or isinstance(v, bool), "null, true or false"),
}

#: What a simulate run's config.json must hold, to be animated.
SIMULATE_SPEC = {
    "scheme": _SCHEME,
    "scenario": (
        lambda v: isinstance(v, dict) and all(positive_number(v.get(k)) for k in ("horizon", "dt")),
        "an object with a horizon and a dt > 0",
    ),
}

_AXIS = (list_of(positive_number), "a non-empty list of numbers > 0")

#: What a sweep's config.json must hold, to be resumed.
SWEEP_SPEC = {
    **RUN_SPEC,
    "scheme": _SCHEME,
    "omega": _AXIS,
    "zeta": _AXIS,
    "chunk_size": (positive_int, "an integer > 0"),
}

#: What a Pareto front's config.json must hold, to be resumed.
PARETO_SPEC = {
    **RUN_SPEC,
    "scheme": _SCHEME,
    "preset": (one_of(DAMPING_CASES), f"one of {', '.join(DAMPING_CASES)}"),
    "trades": (list_of(positive_number), "a non-empty list of numbers > 0"),
    "terms": (list_of(one_of(TRADED_TERMS)), f"a list of {', '.join(TRADED_TERMS)}"),
    "optimizer": _OPTIMIZER,
    "steps": (positive_int, "an integer > 0"),
}
