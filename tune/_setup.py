"""Shared start-up for the tune/ scripts: one XLA host device per core, float64.

Must be imported before JAX. On a CPU one device runs a batched scan on one core, so
splitting the host into one device per core lets the sweep's sharding use every core.
"""

import os

os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={os.cpu_count() or 1}")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

#: The (omega [rad/s], zeta) box searched for each loop, per scheme family.
BOXES = {
    "leader": ((2.0, 100.0), (0.1, 5.0)),
    "force_position": ((5.0, 500.0), (0.05, 5.0)),
    "position_position": ((2.0, 200.0), (0.05, 5.0)),
}
