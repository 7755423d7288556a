"""Gradient checkpointing of the scan changes memory, never values or gradients."""

import jax
import numpy as np
import pytest

import dajax
from dajax import cost


@pytest.mark.slow
@pytest.mark.default_codegen  # (bit for bit, as XLA's default codegen fuses the two programs)
def test_checkpointed_rollout_and_gradient_equal_plain_ones():
    # 50 steps in chunks of 7: seven full chunks and one padded partial chunk.
    system, gains = dajax.paper_system(), dajax.paper_gains("underdamped")
    scenario = dajax.paper_scenario(horizon=0.05, motion_time=0.05)

    # (the cost jitted: one program of its own, shared by both chunkings, instead of each of
    # its operations compiled one by one under the eager value_and_grad)
    jit_cost = jax.jit(cost)

    def loss(g, chunk):
        tr = dajax.rollout(system, g, scenario, "force_position", grad_checkpoint=chunk)
        return jit_cost(tr), tr

    # (the trajectory comes back as aux: one compiled program per chunking gives all three)
    (v0, plain), g0 = jax.value_and_grad(loss, has_aux=True)(gains, None)
    (v1, chunked), g1 = jax.value_and_grad(loss, has_aux=True)(gains, 7)
    for field, a, b in zip(dajax.Trajectory._fields, plain, chunked):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=field)
    assert float(v0) == float(v1)
    for a, b in zip(jax.tree.leaves(g0), jax.tree.leaves(g1)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=0)
    assert all(np.all(np.asarray(g) != 0) for g in (g0.K_pb, g0.K_pf))
    # ... and so are rollouts outside autodiff (a program of its own, fused differently, so
    # compared with the plain forward rollout rather than with the above).
    forward = dajax.rollout(system, gains, scenario, "force_position")
    chunked_forward = dajax.rollout(system, gains, scenario, "force_position", grad_checkpoint=7)
    for field, a, b in zip(dajax.Trajectory._fields, forward, chunked_forward):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=field)


@pytest.mark.parametrize("bad", [0, -3, 2.5, "10", True])
def test_bad_grad_checkpoint_is_a_clear_error(bad):
    with pytest.raises(ValueError, match="grad_checkpoint"):
        dajax.rollout(
            dajax.paper_system(),
            dajax.paper_gains("critical"),
            dajax.paper_scenario(),
            "force_position",
            grad_checkpoint=bad,
        )
