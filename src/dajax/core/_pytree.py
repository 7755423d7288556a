"""Frozen dataclasses registered as JAX pytrees.

Rule: fields listed in ``static`` are hashable Python values that live in the tree
definition (changing them recompiles); every other field is a leaf. Unflattening
bypasses ``__init__``, so the validation done there runs only when a user builds an
object, never when JAX rebuilds one from tracers, ``None`` or ``in_axes`` markers.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import numpy as np


def pytree_dataclass(cls=None, *, static: tuple[str, ...] = ()):
    """Decorate ``cls`` as a frozen dataclass and register it as a pytree.

    Args:
        cls: the class (omitted when called with ``static=`` only).
        static: the fields that live in the tree definition instead of its leaves.

    Returns:
        The class, or the decorator when ``cls`` is None.
    """

    def wrap(cls):
        cls = dataclasses.dataclass(frozen=True)(cls)
        names = [f.name for f in dataclasses.fields(cls)]
        leaves = tuple(n for n in names if n not in static)

        def flatten_with_keys(obj):
            children = tuple((jax.tree_util.GetAttrKey(n), getattr(obj, n)) for n in leaves)
            return children, tuple(getattr(obj, n) for n in static)

        def unflatten(aux, children):
            obj = object.__new__(cls)
            for n, v in zip(leaves, children):
                object.__setattr__(obj, n, v)
            for n, v in zip(static, aux):
                object.__setattr__(obj, n, v)
            return obj

        jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten)
        return cls

    return wrap if cls is None else wrap(cls)


def set_field(obj, name: str, value) -> None:
    """Assign a field of a frozen dataclass from inside its ``__post_init__``.

    Args:
        obj: the instance.
        name: the field.
        value: its value.
    """
    object.__setattr__(obj, name, value)


def _is_array(leaf) -> bool:
    return isinstance(leaf, jax.Array | np.ndarray | np.generic | float | int | complex)


class Static(NamedTuple):
    """The hashable part of a pytree: its structure and its non-array leaves.

    Attributes:
        treedef: the tree definition.
        others: the non-array leaves, None where an array leaf is.
    """

    treedef: object
    others: tuple


def partition(tree) -> tuple[list, Static]:
    """Split ``tree`` into its array leaves, to be traced by jit, and the static rest.

    A pytree of arrays and functions then recompiles only when its structure or its
    non-array parts change; a plain function is static as a whole.

    Args:
        tree: a pytree.

    Returns:
        ``(arrays, static)``: the leaves, None where a leaf is not an array, and the
        ``Static``.
    """
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    arrays = [leaf if _is_array(leaf) else None for leaf in leaves]
    others = tuple(None if _is_array(leaf) else leaf for leaf in leaves)
    return arrays, Static(treedef, others)


def combine(arrays, static: Static):
    """The inverse of ``partition``.

    Args:
        arrays: the array leaves.
        static: the static rest.

    Returns:
        The pytree.
    """
    leaves = [a if o is None else o for a, o in zip(arrays, static.others)]
    return jax.tree_util.tree_unflatten(static.treedef, leaves)


def bind_static(jitted, static: Static, **options):
    """A jitted function with its static arguments bound: one program per kind of pytree.

    When ``static`` cannot be hashed (an objective with an unhashable part, e.g. an
    instance of a plain dataclass with ``__call__``), the undecorated function is jitted
    afresh with them bound instead: compiled again for each call of this, so a mutated
    object is never served a stale program.

    Args:
        jitted: a ``jax.jit`` whose keyword ``static`` and ``options`` are static.
        static: the ``Static`` to bind.
        **options: further static keywords to bind.

    Returns:
        The bound function.
    """
    if not _hashable(static):
        return jax.jit(partial(jitted.__wrapped__, static=static, **options))
    return partial(jitted, static=static, **options)


def _node_data(treedef):
    """The data of every node of ``treedef`` (a pytree's static fields), depth first: the
    tree definition's own hash leaves them out, and jit then matches them by ``==``."""
    yield treedef.node_data()
    for child in treedef.children():
        yield from _node_data(child)


def _hashable(static: Static) -> bool:
    """Whether every static part of ``static`` (its nodes' data and its non-array leaves)
    can be hashed, so that a jit may key a program on it."""
    try:
        hash((tuple(_node_data(static.treedef)), static.others))
    except TypeError:
        return False
    return True
