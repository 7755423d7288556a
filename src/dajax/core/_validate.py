"""Eager input checks. They raise ``ValueError`` naming the bad value.

Value checks (finite, positive) run only on concrete arrays; under a JAX transform
the values are tracers and only shapes can be checked.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def is_concrete(x) -> bool:
    """Whether ``x`` holds values (is not a tracer).

    Args:
        x: any value.

    Returns:
        False for a JAX tracer, True otherwise.
    """
    return not isinstance(x, jax.core.Tracer)


def as_float_array(name: str, value, shape: tuple[int, ...]) -> jax.Array:
    """Convert ``value`` to a float JAX array of exactly ``shape``.

    JAX arrays (tracers included) of an integer or float dtype pass; anything else must
    be integers or floats (Python or NumPy): booleans, strings and None are refused.

    Args:
        name: what the value is called in the error message.
        value: the value.
        shape: the shape it must have.

    Returns:
        The float array.

    Raises:
        ValueError: naming ``name``, for another shape or anything but real numbers.
    """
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
    """Check that a concrete ``arr`` is finite everywhere (a traced one passes).

    Args:
        name: what the value is called in the error message.
        arr: an array.

    Raises:
        ValueError: naming ``name``, for a non-finite entry.
    """
    if is_concrete(arr) and not np.all(np.isfinite(np.asarray(arr))):
        raise ValueError(f"{name} must be finite, got {np.asarray(arr)!r}")


def check_positive(name: str, arr) -> None:
    """Check that a concrete ``arr`` is finite and > 0 everywhere (a traced one passes).

    Args:
        name: what the value is called in the error message.
        arr: an array.

    Raises:
        ValueError: naming ``name``, for an entry not finite or not > 0.
    """
    check_finite(name, arr)
    if is_concrete(arr) and not np.all(np.asarray(arr) > 0):
        raise ValueError(f"{name} must be > 0, got {np.asarray(arr)!r}")


def positive_array(name: str, value, shape: tuple[int, ...]) -> jax.Array:
    """``as_float_array``, checked finite and > 0 (``check_positive``).

    Args:
        name: what the value is called in the error message.
        value: the value.
        shape: the shape it must have.

    Returns:
        The float array.

    Raises:
        ValueError: naming ``name``, as the two checks.
    """
    arr = as_float_array(name, value, shape)
    check_positive(name, arr)
    return arr


def finite_array(name: str, value, shape: tuple[int, ...]) -> jax.Array:
    """``as_float_array``, checked finite (``check_finite``).

    Args:
        name: what the value is called in the error message.
        value: the value.
        shape: the shape it must have.

    Returns:
        The float array.

    Raises:
        ValueError: naming ``name``, as the two checks.
    """
    arr = as_float_array(name, value, shape)
    check_finite(name, arr)
    return arr


def check_number(name: str, value, *, low: float, strict: bool, integer: bool = False):
    """Check that ``value`` is a finite real scalar above ``low``.

    Args:
        name: what the value is called in the error message.
        value: the value.
        low: the bound.
        strict: ``>`` when true, else ``>=``.
        integer: require an integer.

    Returns:
        The value as a Python int or float.

    Raises:
        ValueError: naming ``name``, otherwise.
    """
    arr = None if isinstance(value, bool) else np.asarray(value)
    ok = arr is not None and arr.shape == () and arr.dtype.kind in ("iu" if integer else "iuf")
    ok = ok and bool(np.isfinite(arr)) and bool(arr > low if strict else arr >= low)
    if not ok:
        kind = "an integer" if integer else "a finite number"
        raise ValueError(f"{name} must be {kind} {'>' if strict else '>='} {low}, got {value!r}")
    return arr.item()


def check_type(name: str, value, cls, optional: bool = False):
    """Check that ``value`` is a ``cls`` (or None when ``optional``).

    Args:
        name: what the value is called in the error message.
        value: the value.
        cls: the class.
        optional: whether None passes.

    Returns:
        ``value`` itself.

    Raises:
        ValueError: naming ``name``, otherwise.
    """
    if isinstance(value, cls) or (optional and value is None):
        return value
    what = f"a {cls.__name__} or None" if optional else f"a {cls.__name__}"
    raise ValueError(f"{name} must be {what}, got {type(value).__name__}")
