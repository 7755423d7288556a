"""XLA flags that dajax's applications ask for: the ``dajax`` command, the ``tune/`` scripts
and the benchmarks. Importing dajax sets none.

XLA reads its flags from the ``XLA_FLAGS`` environment variable once, when JAX starts its
backend, and they apply to every program of the process; that is why a library must not set
them, and why an application sets them before it computes anything
([`add_xla_flags`][dajax.add_xla_flags]).

[`ONE_FUNCTION_LOOPS`][dajax.ONE_FUNCTION_LOOPS]: XLA's CPU runtime runs each fused kernel of a loop
body as a task of its own, at a fixed cost per kernel. A rollout's RK4 step is a few hundred small
kernels, so on one gain set, or a few, that cost and not the arithmetic sets the speed. XLA compiles
a ``while`` loop into one function instead when one iteration touches fewer bytes than a
threshold (its ``SmallWhileLoopHoistingPass``; 1 KiB by default, which no rollout meets).
This flag raises it to 1 MB, which takes in one rollout, its gradient, a ``jacfwd`` over the
12 gains and a sweep chunk of up to 64 gain sets, and leaves larger batches as they were.
Results agree to rounding (tests/test_xla_flags.py); the speed-ups are on the benchmarks
page. It is a plain ``XLA_FLAGS`` entry: a library user sets it the same way, or calls
[`add_xla_flags`][dajax.add_xla_flags] before JAX starts.
"""

from __future__ import annotations

import os

#: Loops that touch under 1 MB an iteration compiled into one CPU function (see above).
ONE_FUNCTION_LOOPS = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1000000"


def host_devices(n: int) -> str:
    """The XLA flag that splits the CPU into ``n`` host devices.

    One device per core lets a sharded sweep use every core.

    Args:
        n: the number of host devices.

    Returns:
        The flag, ``--xla_force_host_platform_device_count=n``.
    """
    return f"--xla_force_host_platform_device_count={int(n)}"


def backend_started() -> bool:
    """Whether JAX's backend has started in this process (XLA_FLAGS are read then, once).

    Returns:
        True once started, and when it cannot tell.
    """
    try:
        from jax._src import xla_bridge
    except ImportError:  # (a private module: if it moves, assume the worst)
        return True
    return bool(getattr(xla_bridge, "_backends", True))


def add_xla_flags(*flags: str, environ=None) -> list[str]:
    """Append flags to ``XLA_FLAGS``, each unless a flag of its name is set already.

    A user's own setting wins. Does nothing once JAX's backend has started, when XLA would
    ignore them.

    Args:
        *flags: flags of the form ``--name=value``, e.g. ``dajax.ONE_FUNCTION_LOOPS``.
        environ: the environment to change (default: ``os.environ``).

    Returns:
        The flags added (``[]`` once the backend has started).
    """
    environ = os.environ if environ is None else environ
    if backend_started():
        return []
    current = environ.get("XLA_FLAGS", "")
    added = [f for f in flags if f.split("=", 1)[0] not in current]
    if added:
        environ["XLA_FLAGS"] = " ".join([current, *added]).strip()
    return added
