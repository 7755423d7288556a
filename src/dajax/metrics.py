"""Scalar performance measures of a :class:`~dajax.Trajectory` (what users compare gains by)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

#: Force settling band [N]: settled once |f - f_d| stays below this to the end.
SETTLE_BAND = 0.1


def settling_time(t: np.ndarray, error: np.ndarray, band: float = SETTLE_BAND) -> float:
    """First time after which ``|error|`` stays below ``band`` [same units]; ``inf`` if never."""
    outside = np.nonzero(np.abs(error) >= band)[0]
    if outside.size == 0:
        return 0.0
    if outside[-1] == len(t) - 1:
        return float("inf")
    return float(t[outside[-1] + 1])


def trajectory_metrics(tr, w_d=(0.0, 0.0, 0.0)) -> dict[str, float]:
    """Tracking, force and effort summaries of one rollout.

    tracking_rms / tracking_peak [m]: payload-centre position error against its reference.
    orientation_peak [rad]; force_rms / force_peak [N]: |(fx, fy) - desired|;
    moment_rms [N m]; force_settling [s]: time to enter the 0.1 N band for good;
    torque_peak_a / torque_peak_b [N m]; diverged, diverged_step.
    """
    t = np.asarray(tr.t)
    pos_err = np.linalg.norm(np.asarray(tr.x_obj[:, :2] - tr.x_obj_ref[:, :2]), axis=1)
    dw = np.asarray(tr.wrench) - np.asarray(w_d)
    force_err = np.linalg.norm(dw[:, :2], axis=1)
    return {
        "tracking_rms": float(np.sqrt(np.mean(pos_err**2))),
        "tracking_peak": float(pos_err.max()),
        "orientation_peak": float(np.max(np.abs(np.asarray(tr.x_obj[:, 2] - tr.x_obj_ref[:, 2])))),
        "force_rms": float(np.sqrt(np.mean(force_err**2))),
        "force_peak": float(force_err.max()),
        "moment_rms": float(np.sqrt(np.mean(dw[:, 2] ** 2))),
        "force_settling": settling_time(t, force_err),
        "torque_peak_a": float(jnp.max(jnp.abs(tr.tau_a))),
        "torque_peak_b": float(jnp.max(jnp.abs(tr.tau_b))),
        "diverged": bool(tr.diverged),
        "diverged_step": int(tr.diverged_step),
    }
