"""Frozen dataclasses registered as JAX pytrees.

Rule: fields listed in ``static`` are hashable Python values that live in the tree
definition (changing them recompiles); every other field is a leaf. Unflattening
bypasses ``__init__``, so the validation done there runs only when a user builds an
object, never when JAX rebuilds one from tracers, ``None`` or ``in_axes`` markers.
"""

from __future__ import annotations

import dataclasses

import jax


def pytree_dataclass(cls=None, *, static: tuple[str, ...] = ()):
    """Decorate ``cls`` as a frozen dataclass and register it as a pytree."""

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
    """Assign a field of a frozen dataclass from inside its ``__post_init__``."""
    object.__setattr__(obj, name, value)
