"""The tests run in float64: JAX x64 is enabled before any test module builds arrays."""

import jax
import pytest

jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="session")
def random_system():
    """A non-Table-1 dual arm with random positive parameters (fixed seed)."""
    import numpy as np

    import dajax

    rng = np.random.default_rng(7)

    def arm(base):
        return dajax.Arm(
            lengths=rng.uniform([0.9, 0.8, 0.3], [1.3, 1.2, 0.6]),
            masses=rng.uniform(0.5, 3.0, 3),
            inertias=rng.uniform(0.02, 0.4, 3),
            base=base,
        )

    return dajax.DualArm(
        leader=arm((0.1, -0.05)),
        follower=arm((2.9, 0.08)),
        payload=dajax.Payload(length=0.2, mass=0.8, inertia=0.05),
        K_pp=(800.0, 1200.0, 80.0),
        gravity=9.0,
    )


def pytest_collection_modifyitems(items):
    """Start the slowest tests (the notebooks, several minutes each) first, so that with
    pytest-xdist they do not leave one worker busy at the end while the others idle."""
    items.sort(key=lambda item: "test_notebook_runs" not in item.nodeid)
