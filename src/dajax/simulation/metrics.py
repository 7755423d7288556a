"""Scalar performance measures of a ``Trajectory``, by which users compare gains."""

from __future__ import annotations

import numpy as np

#: Force settling band [N]: settled once |f - f_d| stays below this to the end.
SETTLE_BAND = 0.1
#: Tracking settling band [m]: settled once the payload's position error stays below this.
TRACKING_BAND = 1e-3
#: The initial force transient [s] that ``force_peak_late`` leaves out (the preload's step
#: from ``w0`` to ``w_d``; the presets' force loops settle within about 0.1 s).
TRANSIENT = 0.2

#: Units of [`trajectory_metrics`][dajax.trajectory_metrics]' entries.
UNITS = {
    "tracking_rms": "m",
    "tracking_peak": "m",
    "tracking_settling": "s",
    "overshoot": "m",
    "orientation_peak": "rad",
    "force_rms": "N",
    "force_rms_move": "N",
    "force_rms_hold": "N",
    "force_peak": "N",
    "force_peak_late": "N",
    "moment_rms": "N m",
    "force_settling": "s",
    "torque_peak_a": "N m",
    "torque_peak_b": "N m",
    "torque_rate_peak_a": "N m/s",
    "torque_rate_peak_b": "N m/s",
}


def settling_time(t: np.ndarray, error: np.ndarray, band: float = SETTLE_BAND) -> float:
    """The first time after which ``|error|`` stays below ``band``.

    Args:
        t: sample times, shape (n,), s.
        error: the error at each sample, shape (n,).
        band: the band, in the error's units.

    Returns:
        The time, s: 0.0 if always inside, ``inf`` if still outside at the end.
    """
    outside = np.nonzero(np.abs(error) >= band)[0]
    if outside.size == 0:
        return 0.0
    if outside[-1] == len(t) - 1:
        return float("inf")
    return float(t[outside[-1] + 1])


def move_end(tr) -> float:
    """The time the leader's reference stops: the first row from which ``q_ref`` stays put.

    Args:
        tr: a ``Trajectory`` of one rollout.

    Returns:
        The time, s.
    """
    q_ref = np.asarray(tr.q_ref)
    moving = np.nonzero(np.any(q_ref != q_ref[-1], axis=1))[0]
    return float(np.asarray(tr.t)[moving[-1] + 1]) if moving.size else float(tr.t[0])


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def trajectory_metrics(tr, w_d=(0.0, 0.0, 0.0), *, transient: float = TRANSIENT) -> dict:
    """Tracking, force and effort summaries of one rollout, as Python numbers.

    Args:
        tr: the ``Trajectory`` of one rollout (no batch axis).
        w_d: the desired contact wrench, shape (3,), (N, N, N m).
        transient: how long after the start ``force_peak_late`` begins, s.

    Returns:
        A dict (units in ``UNITS``). Tracking, of the payload centre's position against
        its reference: ``tracking_rms``, ``tracking_peak`` [m]; ``tracking_settling`` [s],
        when the error enters ``TRACKING_BAND`` for good; ``overshoot`` [m], how far
        the payload passes its end point along the move (0 if never, nan for a move of zero
        length); ``orientation_peak`` [rad]. Force, ``|(fx, fy) - w_d|`` [N]:
        ``force_rms`` over the run, ``force_rms_move`` while the reference moves and
        ``force_rms_hold`` after (``move_end``; nan for an empty part); ``force_peak``
        and ``force_peak_late``, after ``transient`` (nan for a shorter run);
        ``force_settling`` [s], when it enters the 0.1 N band for good; ``moment_rms``
        [N m]. Effort: ``torque_peak_a``, ``torque_peak_b`` [N m], and
        ``torque_rate_peak_a``, ``torque_rate_peak_b`` [N m/s], the largest change of an
        applied torque between rows over the row spacing (a step in the torque reads as its
        jump over ``dt``). Then ``diverged`` and ``diverged_step``.
    """
    t = np.asarray(tr.t)
    x_obj, x_ref = np.asarray(tr.x_obj), np.asarray(tr.x_obj_ref)
    pos_err = np.linalg.norm(x_obj[:, :2] - x_ref[:, :2], axis=1)
    dw = np.asarray(tr.wrench) - np.asarray(w_d)
    force_err = np.linalg.norm(dw[:, :2], axis=1)
    travel = x_ref[-1, :2] - x_ref[0, :2]
    length = float(np.linalg.norm(travel))
    beyond = (x_obj[:, :2] - x_ref[-1, :2]) @ (travel / length) if length > 0 else None
    end, dt = move_end(tr), float(t[1] - t[0]) if t.size > 1 else float("nan")
    late = force_err[t >= transient]

    def rate_peak(tau) -> float:
        tau = np.asarray(tau)
        return float(np.max(np.abs(np.diff(tau, axis=0))) / dt) if len(tau) > 1 else 0.0

    return {
        "tracking_rms": _rms(pos_err),
        "tracking_peak": float(pos_err.max()),
        "tracking_settling": settling_time(t, pos_err, TRACKING_BAND),
        "overshoot": float("nan") if beyond is None else float(max(0.0, beyond.max())),
        "orientation_peak": float(np.max(np.abs(x_obj[:, 2] - x_ref[:, 2]))),
        "force_rms": _rms(force_err),
        "force_rms_move": _rms(force_err[t <= end]),
        "force_rms_hold": _rms(force_err[t > end]),
        "force_peak": float(force_err.max()),
        "force_peak_late": float(late.max()) if late.size else float("nan"),
        "moment_rms": _rms(dw[:, 2]),
        "force_settling": settling_time(t, force_err),
        "torque_peak_a": float(np.max(np.abs(np.asarray(tr.tau_a)))),
        "torque_peak_b": float(np.max(np.abs(np.asarray(tr.tau_b)))),
        "torque_rate_peak_a": rate_peak(tr.tau_a),
        "torque_rate_peak_b": rate_peak(tr.tau_b),
        "diverged": bool(tr.diverged),
        "diverged_step": int(tr.diverged_step),
    }
