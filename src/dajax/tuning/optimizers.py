"""The optimisers [`tune`][dajax.tune] runs, each an object holding its own options and stop
rule, as ``optimistix.LevenbergMarquardt(rtol, atol)`` or ``optax.adam(learning_rate)`` do.

Every optimiser stops once the cost changed by at most ``rtol`` (relative) for ``patience``
steps in a row. Levenberg-Marquardt also stops once its Gauss-Newton model predicts that
less than ``model_rtol`` of the cost (relative) is left to gain. Any
``optax.GradientTransformation`` is accepted as it is, with the default stop rule; wrap it in
``Optax`` to set the rule.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import cache

import numpy as np
import optax

from ..core._validate import check_number

#: The optimisers known by name (a cell file's ``run.optimizer``, the CLI's ``--optimizer``);
#: "auto" lets [`tune`][dajax.tune] choose (``choose``).
OPTIMIZERS = ("auto", "lbfgs", "adam", "lm")


def _check_stop_rule(rtol, patience) -> tuple[float, int]:
    rtol = check_number("rtol", rtol, low=0, strict=False)
    patience = check_number("patience", patience, low=1, strict=False, integer=True)
    return rtol, patience


def _check_max_step(max_step):
    return None if max_step is None else check_number("max_step", max_step, low=0, strict=True)


def _set(obj, **values) -> None:
    for name, value in values.items():
        object.__setattr__(obj, name, value)  # (a frozen dataclass sets its checked fields)


@dataclasses.dataclass(frozen=True)
class LevenbergMarquardt:
    """Levenberg-Marquardt on the objective's residuals, in log-gains.

    The Jacobian is taken in forward mode; the damping sizes the steps
    (``dajax.tuning.least_squares``). Needs an objective with ``residuals(gains)``, as
    [`objective`][dajax.objective] and [`robust_objective`][dajax.robust_objective] give.

    Attributes:
        rtol: the flat-cost rule's relative change, >= 0.
        patience: flat steps in a row that stop the run, >= 1.
        model_rtol: stop once the Gauss-Newton model predicts less than this fraction of the
            cost left to gain, >= 0 (0 turns the rule off).
        max_step: a bound on a step's norm in log-gains, > 0, met by more damping; None for
            no bound.

    Raises:
        ValueError: an option out of its range, naming it and its value.
    """

    rtol: float = 1e-5
    patience: int = 3
    model_rtol: float = 3e-3
    max_step: float | None = None

    name = "lm"

    def __post_init__(self):
        rtol, patience = _check_stop_rule(self.rtol, self.patience)
        model_rtol = check_number("model_rtol", self.model_rtol, low=0, strict=False)
        _set(self, rtol=rtol, patience=patience, model_rtol=model_rtol)
        _set(self, max_step=_check_max_step(self.max_step))

    @property
    def step_bound(self) -> float:
        """The bound on a step's norm in log-gains (inf for none)."""
        return np.inf if self.max_step is None else self.max_step


@dataclasses.dataclass(frozen=True)
class LBFGS:
    """L-BFGS with optax's zoom line search, on log-gains; each step is clipped in norm.

    Attributes:
        rtol: the flat-cost rule's relative change, >= 0.
        patience: flat steps in a row that stop the run, >= 1.
        max_step: the bound on a step's global norm in log-gains, > 0.

    Raises:
        ValueError: an option out of its range, naming it and its value.
    """

    rtol: float = 1e-5
    patience: int = 3
    max_step: float = 1.0

    name = "lbfgs"

    def __post_init__(self):
        rtol, patience = _check_stop_rule(self.rtol, self.patience)
        _set(self, rtol=rtol, patience=patience, max_step=_check_max_step(self.max_step))

    def _optax(self) -> tuple[optax.GradientTransformation, bool]:
        """``(transformation, needs_value_fn)``: the same object for equal options, so that
        the compiled step is reused across [`tune`][dajax.tune] calls."""
        return _lbfgs(self.max_step), True


@dataclasses.dataclass(frozen=True)
class Adam:
    """Adam on log-gains, each step clipped in norm.

    Attributes:
        learning_rate: > 0, or an optax schedule of the step count.
        rtol: the flat-cost rule's relative change, >= 0.
        patience: flat steps in a row that stop the run, >= 1.
        max_step: the bound on a step's global norm in log-gains, > 0.

    Raises:
        ValueError: an option out of its range, naming it and its value.
    """

    learning_rate: float | Callable = 0.05
    rtol: float = 1e-5
    patience: int = 3
    max_step: float = 1.0

    name = "adam"

    def __post_init__(self):
        if not callable(self.learning_rate):
            rate = check_number("learning_rate", self.learning_rate, low=0, strict=True)
            _set(self, learning_rate=rate)
        rtol, patience = _check_stop_rule(self.rtol, self.patience)
        _set(self, rtol=rtol, patience=patience, max_step=_check_max_step(self.max_step))

    def _optax(self) -> tuple[optax.GradientTransformation, bool]:
        """``(transformation, needs_value_fn)``, as ``_optax``."""
        return _adam(self.learning_rate, self.max_step), False


@dataclasses.dataclass(frozen=True)
class Optax:
    """Any optax transformation, run on log-gains as it is, with a stop rule of your choice.

    Attributes:
        transformation: an ``optax.GradientTransformation`` (its updates are added to the
            log-gains unclipped).
        rtol: the flat-cost rule's relative change, >= 0.
        patience: flat steps in a row that stop the run, >= 1.

    Raises:
        ValueError: not a transformation, or a stop-rule option out of its range.
    """

    transformation: optax.GradientTransformation
    rtol: float = 1e-5
    patience: int = 3

    name = "custom"

    def __post_init__(self):
        if not isinstance(self.transformation, optax.GradientTransformation):
            raise ValueError(
                f"Optax takes an optax.GradientTransformation, got {self.transformation!r}"
            )
        _set(self, **dict(zip(("rtol", "patience"), _check_stop_rule(self.rtol, self.patience))))

    def _optax(self) -> tuple[optax.GradientTransformation, bool]:
        """``(transformation, needs_value_fn)``: the user's, needing no value function."""
        return self.transformation, False


@cache
def _lbfgs(max_step: float) -> optax.GradientTransformation:
    # The line search needs the objective; the step in log-gains is then clipped.
    return optax.chain(optax.lbfgs(), optax.clip_by_global_norm(max_step))


@cache
def _adam(learning_rate, max_step: float) -> optax.GradientTransformation:
    return optax.chain(optax.clip_by_global_norm(max_step), optax.adam(learning_rate))


#: What [`tune`][dajax.tune] takes as its ``optimizer``.
Optimizer = LevenbergMarquardt | LBFGS | Adam | Optax


def as_optimizer(optimizer) -> Optimizer | None:
    """``optimizer`` as an optimiser object: None stays None (choose for the problem), a name
    of ``OPTIMIZERS`` is that optimiser at its defaults (as a cell file's ``run.optimizer``),
    and an optax transformation is wrapped in ``Optax``.

    Args:
        optimizer: None, an optimiser object, a name ("auto", "lm", "lbfgs", "adam"), or an
            ``optax.GradientTransformation``.

    Returns:
        The optimiser object, or None.

    Raises:
        ValueError: anything else, naming it.
    """
    if optimizer is None or isinstance(optimizer, Optimizer):
        return optimizer
    if isinstance(optimizer, optax.GradientTransformation):
        return Optax(optimizer)
    if isinstance(optimizer, str) and optimizer in OPTIMIZERS:
        return named_optimizer(optimizer)
    raise ValueError(
        f"unknown optimizer {optimizer!r}; valid: None (auto), dajax.LevenbergMarquardt(), "
        "dajax.LBFGS(), dajax.Adam(), dajax.Optax(...), an optax.GradientTransformation, or "
        f"a name: {', '.join(OPTIMIZERS)}"
    )


def named_optimizer(name: str, **options) -> Optimizer | None:
    """The optimiser a name of ``OPTIMIZERS`` stands for, with the options it takes.

    Args:
        name: "auto" (None: [`tune`][dajax.tune] chooses), "lm", "lbfgs" or "adam".
        **options: options of that optimiser's class (those it does not take are ignored,
            so that one set of command-line options serves every name).

    Returns:
        The optimiser object, or None for "auto".

    Raises:
        ValueError: an unknown name, or an option out of its range.
    """
    classes = {"lm": LevenbergMarquardt, "lbfgs": LBFGS, "adam": Adam}
    if name == "auto":
        return None
    if name not in classes:
        raise ValueError(f"unknown optimizer {name!r}; valid: {', '.join(OPTIMIZERS)}")
    cls = classes[name]
    fields = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: v for k, v in options.items() if k in fields and v is not None})


def choose(objective, value_at) -> tuple[Optimizer, str, tuple | None]:
    """The optimiser to run when none is given, and why.

    Levenberg-Marquardt for an objective with residuals whose start has a finite cost and
    does not diverge; else L-BFGS, which escapes a diverging start and needs only a gradient.

    Args:
        objective: the objective to tune.
        value_at: a function of nothing returning the start's ``(value, aux dict)``.

    Returns:
        ``(optimizer, reason, at_start)``: ``at_start`` is the start's ``(value, aux)`` if it
        was computed, else None.
    """
    if not getattr(objective, "has_residuals", callable(getattr(objective, "residuals", None))):
        return LBFGS(), "the objective has no residuals", None
    value, aux = value_at()
    if not np.isfinite(float(value)):
        return LBFGS(), "the start's cost is not finite", (value, aux)
    if float(aux.get("divergence", 0.0)) > 0:
        return LBFGS(), "the start diverges", (value, aux)
    return (
        LevenbergMarquardt(),
        "the objective has residuals and the start does not diverge",
        (
            value,
            aux,
        ),
    )
