"""The core simulator's headline numbers, measured in one run (float64).

    python benchmarks/core_numbers.py

Prints: parity with the NumPy reference (all four schemes, 3 s), passive energy drift,
error against the analytic force response, and the time of one jitted 3 s rollout and of
its value_and_grad (median of repeats, after compilation).
"""

import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import dajax  # noqa: E402
from dajax.simulation.stepping import passive_rollout  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
# the NumPy oracle lives with the tests, outside the installed package
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import numpy_reference as reference  # noqa: E402
from _timing import median_time  # noqa: E402


def main():
    scenario = dajax.paper_scenario()
    print("parity |JAX - NumPy reference|, max over all fields, 3 s, critical presets:")
    for scheme in dajax.SCHEMES:
        system, gains = dajax.paper_system(scheme), dajax.paper_gains("critical", scheme)
        tr = dajax.rollout(system, gains, scenario, scheme)
        ref = reference.rollout(system, gains, scenario, scheme)
        err = max(
            float(np.max(np.abs(np.asarray(getattr(tr, f), float) - getattr(ref, f))))
            for f in dajax.Trajectory._fields
        )
        print(f"  {scheme:<31} {err:.2e}")

    system = dajax.paper_system()
    tr = dajax.rollout(system, dajax.paper_gains("critical"), scenario, "force_position")
    x0 = jnp.concatenate(
        [tr.q_a[0], jnp.array([0.5, -1.0, 0.3]), tr.q_b[0], jnp.array([-0.4, 0.8, 1.0])]
    )
    xs = passive_rollout(system, x0, 1e-3, 3000)
    energy = jax.vmap(lambda x: dajax.total_energy(system, x[0:3], x[3:6], x[6:9], x[9:12]))(xs)
    drift = float(jnp.max(jnp.abs(energy - energy[0])) / jnp.abs(energy[0]))
    print(f"passive energy drift, 3 s at dt = 1 ms (relative): {drift:.2e}")

    gains = dajax.paper_gains("critical")
    tr = dajax.rollout(system, gains, scenario, "force_position_decoupled")
    t, w = np.asarray(tr.t), 50.0
    exact = np.asarray(scenario.w0)[None, :] * ((1 + w * t) * np.exp(-w * t))[:, None]
    print(
        f"force_position_decoupled vs closed form (critical): {np.max(np.abs(np.asarray(tr.wrench) - exact)):.2e} N"
    )

    def loss(g):
        tr = dajax.rollout(system, g, scenario, "force_position")
        return jnp.mean(tr.wrench**2) + 1e3 * jnp.mean((tr.x_obj - tr.x_obj_ref) ** 2)

    forward = jax.jit(lambda g: dajax.rollout(system, g, scenario, "force_position"))
    vg = jax.jit(jax.value_and_grad(loss))
    t_fwd = median_time(lambda: forward(gains))
    t_vg = median_time(lambda: vg(gains))
    print(
        f"jitted 3 s rollout (force_position): {t_fwd * 1e3:.1f} ms; value_and_grad: "
        f"{t_vg * 1e3:.1f} ms (ratio {t_vg / t_fwd:.2f})"
    )


if __name__ == "__main__":
    main()
