"""MuJoCo on the same dual-arm model: a dynamics cross-check and open-loop rollout throughput.

    python benchmarks/mujoco_bench.py      # about 2-3 min on 2 cores (3.4 M steps at batch 1024)

The model is the MJCF that :func:`dajax.model.mjcf.dual_arm_mjcf` writes (two 3-link arms on hinges,
payload welded to the leader's link 3, RK4, contacts off). It has no contact spring between the
arms, so MuJoCo's open loop is *not* dajax's plant: it only gives a CPU reference for the cost of
stepping the same two arms (two 3-dof trees, 4 RK4 stages per step) in compiled C.

* :func:`same_system_check`: per-arm mass matrix and ``qfrc_bias`` (= C q' + g) of MuJoCo against
  dajax's ``follower_dynamics`` / ``leader_dynamics`` on random states.
* :func:`mujoco_open_loop`: ``batch`` open-loop rollouts of ``n_steps`` steps through
  ``mujoco.rollout.Rollout(nthread=...).rollout(...)``, timed (median wall time of ``repeats``).

x64: :func:`same_system_check` expects the caller to have run
``jax.config.update("jax_enable_x64", True)`` (as ``benchmarks/run.py`` and :func:`main` do) and
raises ``RuntimeError`` otherwise, rather than compare float32 dajax numbers with MuJoCo's float64.
(The ``jax.experimental.enable_x64`` context manager no longer exists in the installed JAX.)
"""

from __future__ import annotations

import functools
import os
import time

import jax
import mujoco
import mujoco.rollout
import numpy as np

import dajax
from dajax.model.mjcf import FOLLOWER_QPOS, LEADER_QPOS, dual_arm_mjcf

_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
_CTRL_SPEC = mujoco.mjtState.mjSTATE_CTRL.value
_JOINTS = ("a1", "a2", "a3", "b1", "b2", "b3")


def _model(system, dt: float = 1e-3, actuators: bool = False) -> mujoco.MjModel:
    """Compile dajax's MJCF; with ``actuators``, one motor per hinge (gear 1, unlimited ctrl),
    so ``ctrl`` (N m, shape (6,), qpos order) is exactly the joint torque ``qfrc_actuator``."""
    xml = dual_arm_mjcf(system, dt)
    if actuators:
        motors = "".join(
            f'<motor name="m_{j}" joint="{j}" gear="1" ctrllimited="false"/>' for j in _JOINTS
        )
        head, tail = xml.rsplit("</mujoco>", 1)
        xml = f"{head}<actuator>{motors}</actuator>\n</mujoco>{tail}"
    model = mujoco.MjModel.from_xml_string(xml)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4, "model must integrate by RK4"
    assert model.nq == model.nv == 6 and model.nu == (6 if actuators else 0)
    return model


def _full_mass_matrix(model, data) -> np.ndarray:
    """Dense (nv, nv) mass matrix after mj_forward; mj_fullM's signature changed in MuJoCo 4."""
    M = np.zeros((model.nv, model.nv))
    try:
        mujoco.mj_fullM(model, data, M)  # MuJoCo >= 4: (m, d, dst)
    except TypeError:
        mujoco.mj_fullM(model, M, data.qM)  # MuJoCo 3.x: (m, dst, M)
    return M


def same_system_check(system, n_states: int = 20, seed: int = 0) -> dict:
    """Largest |dajax - MuJoCo| over ``n_states`` random states, per quantity, both arms.

    States: q ~ U[-pi, pi]^6 rad, qd ~ U[-2, 2]^6 rad/s. Compared, for each arm's (3,) block of
    qpos: the (3, 3) mass-matrix block (kg m^2) against ``H`` and the (3,) ``qfrc_bias`` block
    (N m) against ``bias = C q' + g``. Requires ``jax_enable_x64`` (see module docstring).

    Returns ``{"mass_matrix": float, "bias": float, "n_states": int}`` (absolute differences).
    """
    if not jax.config.jax_enable_x64:
        raise RuntimeError(
            "same_system_check compares float64 numbers: call "
            'jax.config.update("jax_enable_x64", True) before using dajax'
        )
    model = _model(system)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    arms = (
        (dajax.follower_dynamics, FOLLOWER_QPOS),
        (dajax.leader_dynamics, LEADER_QPOS),
    )
    err_H = err_b = 0.0
    for _ in range(n_states):
        q = rng.uniform(-np.pi, np.pi, 6)
        qd = rng.uniform(-2.0, 2.0, 6)
        data.qpos[:], data.qvel[:] = q, qd
        mujoco.mj_forward(model, data)
        M = _full_mass_matrix(model, data)
        for dynamics, sl in arms:
            H, b = (np.asarray(x, np.float64) for x in dynamics(system, q[sl], qd[sl]))
            err_H = max(err_H, float(np.max(np.abs(H - M[sl, sl]))))
            err_b = max(err_b, float(np.max(np.abs(b - data.qfrc_bias[sl]))))
    return {"mass_matrix": err_H, "bias": err_b, "n_states": n_states}


@functools.cache
def _paper_start() -> np.ndarray:
    """(6,) rad, qpos order (q_a, q_b): first sample of dajax's paper closed-loop rollout."""
    tr = dajax.rollout(
        dajax.paper_system("force_position"),
        dajax.paper_gains("critical"),
        dajax.paper_scenario(),
        "force_position",
    )
    return np.concatenate([np.asarray(tr.q_a[0], float), np.asarray(tr.q_b[0], float)])


def _initial_states_and_torques(model, q0, batch, perturb, seed):
    """Initial FULLPHYSICS states (batch, nstate) at rest at ``q0 + U[-perturb, perturb]`` rad,
    and each one's gravity-compensating torques g(q_i) (batch, 6) N m."""
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    nstate = mujoco.mj_stateSize(model, _STATE_SPEC)
    states = np.empty((batch, nstate))
    torques = np.empty((batch, model.nu))
    for i in range(batch):
        mujoco.mj_resetData(model, data)
        data.qpos[:] = q0 + rng.uniform(-perturb, perturb, model.nq)
        mujoco.mj_forward(model, data)  # qvel = 0, ctrl = 0: qfrc_bias = g(q)
        torques[i] = data.qfrc_bias
        mujoco.mj_getState(model, data, states[i], _STATE_SPEC)
    return states, torques


def _qpos_of(model, state):
    """qpos (..., nq) out of FULLPHYSICS states (..., nstate): [time, qpos, qvel, ...]."""
    start = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME.value)
    return state[..., start : start + model.nq]


def mujoco_open_loop(
    system,
    dt: float = 1e-3,
    n_steps: int = 3000,
    batch: int = 1,
    nthread: int = 1,
    repeats: int = 5,
    *,
    q0=None,
    perturb: float = 1e-2,
    seed: int = 0,
) -> dict:
    """Time ``batch`` open-loop MuJoCo rollouts of ``n_steps`` RK4 steps of ``dt`` s each.

    Model: :func:`dual_arm_mjcf` plus a gear-1 motor on each hinge. Initial states: at rest
    (qd = 0) at ``q0`` (6,) rad in qpos order (q_a, q_b) -- default the first sample of dajax's
    paper rollout (``paper_gains('critical')``, ``paper_scenario()``, ``'force_position'``) --
    each rollout perturbed by its own U[-perturb, perturb] rad so no two are identical. Controls:
    each rollout's constant gravity-compensating torques g(q_i) (N m), so the arms should stay
    put: ``max_drift_rad`` = max |q(t) - q(0)| over all rollouts and steps. For contrast,
    ``max_drift_rad_zero_torque`` is the same for rollout 0 with zero torques (the arms fall).
    ``rollout_vs_mj_step`` = max |q| difference of rollout 0 against a Python ``mj_step`` loop.

    Timing: one ``mujoco.rollout.Rollout(nthread=nthread)`` (data: ``max(1, nthread)`` MjData),
    one warm-up call, then the median wall time (``time.perf_counter``) of ``repeats`` calls of
    ``Rollout.rollout(..., skip_checks=True)`` on preallocated control (batch, n_steps, 6) and
    state (batch, n_steps, nstate) arrays. Each call is a single C++ call with the GIL released:
    per step there is no Python, but there is MuJoCo's own per-step work (mj_setState of ctrl,
    mj_step = 4-stage RK4, mj_getState into the output).

    Returns ``{"steps_per_s": batch * n_steps / median_s, "median_s", "nthread", "batch",
    "n_steps", "dt", "max_drift_rad", "max_drift_rad_zero_torque", "rollout_vs_mj_step"}``.
    """
    model = _model(system, dt, actuators=True)
    q0 = _paper_start() if q0 is None else np.asarray(q0, float).reshape(6)
    state0, torques = _initial_states_and_torques(model, q0, batch, perturb, seed)
    control = np.ascontiguousarray(np.broadcast_to(torques[:, None, :], (batch, n_steps, 6)))
    state = np.empty((batch, n_steps, state0.shape[1]))
    models = [model] * batch
    datas = [mujoco.MjData(model) for _ in range(max(1, nthread))]

    with mujoco.rollout.Rollout(nthread=nthread) as runner:
        # Warm-up, with the wrapper's shape checks on.
        runner.rollout(models, datas, state0, control, control_spec=_CTRL_SPEC, state=state)

        def call():
            runner.rollout(
                models, datas, state0, control, control_spec=_CTRL_SPEC,
                skip_checks=True, nstep=n_steps, state=state,
            )  # fmt: skip

        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            call()
            times.append(time.perf_counter() - t0)
        median = float(np.median(times))

        drift = float(np.max(np.abs(_qpos_of(model, state) - _qpos_of(model, state0)[:, None])))
        falling, _ = runner.rollout(
            model, datas, state0[:1], np.zeros((1, n_steps, 6)), control_spec=_CTRL_SPEC
        )
    drift_free = float(np.max(np.abs(_qpos_of(model, falling[0]) - _qpos_of(model, state0[0]))))

    # Rollout 0 again, by hand: the same mj_step (RK4) called from Python.
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, state0[0], _STATE_SPEC)
    data.ctrl[:] = torques[0]
    q_py = np.empty((n_steps, model.nq))
    for t in range(n_steps):
        mujoco.mj_step(model, data)
        q_py[t] = data.qpos
    vs_step = float(np.max(np.abs(q_py - _qpos_of(model, state[0]))))

    return {
        "steps_per_s": batch * n_steps / median,
        "median_s": median,
        "nthread": nthread,
        "batch": batch,
        "n_steps": n_steps,
        "dt": dt,
        "max_drift_rad": drift,
        "max_drift_rad_zero_torque": drift_free,
        "rollout_vs_mj_step": vs_step,
    }


def main():
    jax.config.update("jax_enable_x64", True)
    system = dajax.paper_system("force_position")
    print(f"mujoco {mujoco.__version__}, model integrator RK4, dt = 1 ms")
    check = same_system_check(system)
    print(
        f"same system, {check['n_states']} random states, max |dajax - MuJoCo|: "
        f"mass matrix {check['mass_matrix']:.2e} kg m^2, bias {check['bias']:.2e} N m"
    )
    print(f"start q0 (rad, q_a then q_b) = {np.round(_paper_start(), 4).tolist()}")
    print("open loop, gravity-compensating constant torques, 3000 steps (3 s):")
    print(f"  {'batch':>5} {'nthread':>7} {'repeats':>7} {'median s':>10} {'steps/s':>12}"
          f" {'drift rad':>10}")  # fmt: skip
    drift_free = vs_step = None
    for batch, nthread, repeats in ((1, 1, 5), (64, 1, 5), (64, 2, 5), (1024, 2, 3)):
        r = mujoco_open_loop(system, n_steps=3000, batch=batch, nthread=nthread, repeats=repeats)
        drift_free, vs_step = r["max_drift_rad_zero_torque"], r["rollout_vs_mj_step"]
        print(
            f"  {batch:>5} {nthread:>7} {repeats:>7} {r['median_s']:>10.4f} {r['steps_per_s']:>12.4g}"
            f" {r['max_drift_rad']:>10.1e}"
        )
    print(f"  zero torques instead (rollout 0): max |q - q0| = {drift_free:.2f} rad")
    print(f"  rollout vs Python mj_step loop (rollout 0): max |dq| = {vs_step:.1e} rad")
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"load average (1, 5, 15 min) = {load} on {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
