"""Shared start-up for the tune/ scripts: one XLA host device per core, loops compiled into
one function (dajax.core.xla_flags), float64.

Must be imported before JAX computes anything. On a CPU one device runs a batched scan on
one core, so splitting the host into one device per core lets the sweep's sharding use
every core.
"""

import os

from dajax.core.xla_flags import ONE_FUNCTION_LOOPS, add_xla_flags, host_devices

add_xla_flags(host_devices(os.cpu_count() or 1), ONE_FUNCTION_LOOPS)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

#: The (omega [rad/s], zeta) box searched for each loop, per scheme family.
BOXES = {
    "leader": ((2.0, 100.0), (0.1, 5.0)),
    "force_position": ((5.0, 500.0), (0.05, 5.0)),
    "position_position": ((2.0, 200.0), (0.05, 5.0)),
}
