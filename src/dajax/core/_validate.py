"""Eager input checks. They raise ``ValueError`` naming the bad value.

Value checks (finite, positive) run only on concrete arrays; under a JAX transform
the values are tracers and only shapes can be checked.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def is_concrete(x) -> bool:
    """True when ``x`` holds values (not a tracer)."""
    return not isinstance(x, jax.core.Tracer)


def as_float_array(name: str, value, shape: tuple[int, ...]) -> jax.Array:
    """Convert ``value`` to a float JAX array of exactly ``shape``, or raise.

    JAX arrays (tracers included) of an integer or float dtype pass; anything else must
    be integers or floats (Python or NumPy): booleans, strings and None are refused."""
    if isinstance(value, jax.Array):
        arr = value
    else:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as err:
            raise ValueError(
                f"{name} must be real numbers of shape {shape}, got {value!r}"
            ) from err
    if tuple(np.shape(arr)) != shape:
        raise ValueError(
            f"{name} must have shape {shape}, got shape {tuple(np.shape(arr))}: {value!r}"
        )
    if not isinstance(value, jax.Array) and np.asarray(value).dtype.kind not in "iuf":
        # The conversion above also takes booleans, numeric strings and None (as NaN).
        # (Checked after the shape, so that None where a vector belongs reports its shape.)
        raise ValueError(f"{name} must be real numbers of shape {shape}, got {value!r}")
    if not jnp.issubdtype(arr.dtype, jnp.floating):
        if jnp.issubdtype(arr.dtype, jnp.complexfloating) or arr.dtype == bool:
            raise ValueError(f"{name} must be real numbers, got dtype {arr.dtype}")
        arr = arr.astype(float)
    return jnp.asarray(arr)


def check_finite(name: str, arr) -> None:
    if is_concrete(arr) and not np.all(np.isfinite(np.asarray(arr))):
        raise ValueError(f"{name} must be finite, got {np.asarray(arr)!r}")


def check_positive(name: str, arr) -> None:
    check_finite(name, arr)
    if is_concrete(arr) and not np.all(np.asarray(arr) > 0):
        raise ValueError(f"{name} must be > 0, got {np.asarray(arr)!r}")


def positive_array(name: str, value, shape: tuple[int, ...]) -> jax.Array:
    arr = as_float_array(name, value, shape)
    check_positive(name, arr)
    return arr


def finite_array(name: str, value, shape: tuple[int, ...]) -> jax.Array:
    arr = as_float_array(name, value, shape)
    check_finite(name, arr)
    return arr


def check_number(name: str, value, *, low: float, strict: bool, integer: bool = False):
    """``value`` as a Python int or float if it is a finite real scalar above ``low`` (``>``
    when ``strict``, else ``>=``); otherwise raise ``ValueError`` naming it."""
    arr = None if isinstance(value, bool) else np.asarray(value)
    ok = arr is not None and arr.shape == () and arr.dtype.kind in ("iu" if integer else "iuf")
    ok = ok and bool(np.isfinite(arr)) and bool(arr > low if strict else arr >= low)
    if not ok:
        kind = "an integer" if integer else "a finite number"
        raise ValueError(f"{name} must be {kind} {'>' if strict else '>='} {low}, got {value!r}")
    return arr.item()


def check_type(name: str, value, cls, optional: bool = False):
    """Return ``value`` if it is a ``cls`` (or None when ``optional``), else raise."""
    if isinstance(value, cls) or (optional and value is None):
        return value
    what = f"a {cls.__name__} or None" if optional else f"a {cls.__name__}"
    raise ValueError(f"{name} must be {what}, got {type(value).__name__}")
