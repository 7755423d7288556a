"""What a run records of its results, as JSON, and the one line printed for each: stability
certificates, gradient checks and the points of a Pareto front."""

from __future__ import annotations

from ..tuning.certificates import EQUILIBRIUM_TOLERANCE

#: What the table of ``dajax tune`` reads from each result_<label>.json.
RESULT_KEYS = ("run", "initial_cost", "final_cost", "before", "after")


def certificate_record(c) -> dict | None:
    """A [`Certificate`][dajax.Certificate] as the JSON a run records (None: no certificate)."""
    if c is None:
        return None
    return {
        "stable": c.stable,
        "margin": c.margin,
        "zeta": c.zeta,
        "omega": c.omega,
        "worst_pose": c.worst + 1,
        "times": c.times,
        "growth": c.growth,
        "digital": c.digital,
        "coupling_margin": c.coupling_margin,
        "abscissa": c.abscissa,
        "residual": float(c.residual.max()),
    }


def certificate_line(label: str, c: dict) -> str:
    """One line of a certificate's record (``certificate_record``)."""
    verdict = "stable" if c["stable"] else "NOT stable"
    growth = (
        f"spectral radius {max(c['growth']):.4f} per period"
        if c["digital"]
        else f"spectral abscissa {max(c['growth']):.4g} 1/s"
    )
    line = (
        f"{label:<36} {verdict:<10} margin {c['margin']:+.3f} (least damped mode: zeta "
        f"{c['zeta']:.3f} at {c['omega']:.3g} rad/s, pose {c['worst_pose']} of "
        f"{len(c['times'])}); {growth}"
    )
    if c["coupling_margin"] is not None:
        line += f"; coupling margin {c['coupling_margin']:+.3f}"
    if c["residual"] > EQUILIBRIUM_TOLERANCE:
        line += f"; no equilibrium found at some pose (residual {c['residual']:.2g})"
    return line


def gradient_record(check) -> dict:
    """A [`GradientCheck`][dajax.GradientCheck] as the JSON a run records."""
    return {
        "ok": check.ok,
        "warning": check.warning,
        "step": check.step,
        "tolerance": check.tolerance,
        **{k: getattr(check, k) for k in ("reverse", "forward", "richardson", "mismatch")},
        "cosine": check.cosine,
        "relative_error": check.relative_error,
    }


def gradient_line(check: dict) -> str:
    """One line of a gradient check's record (``gradient_record``)."""
    agree = ", ".join(
        f"{pair} cosine {c:.9f} error {check['relative_error'][pair]:.2g}"
        for pair, c in check["cosine"].items()
    )
    verdict = (
        f"trusted (mismatch {max(check['mismatch']):.2g} <= {check['tolerance']:g})"
        if check["ok"]
        else f"WARNING: {check['warning']}"
    )
    return f"{verdict}; {agree}"


def pareto_rows(points) -> list[dict]:
    """The done points of a front as rows: trade, metrics in mm / N / N m, cost, gains."""
    rows = []
    for p in sorted(points, key=lambda p: p.trade):
        row = {
            "trade": p.trade,
            "tracking_rms_mm": 1e3 * p.tracking_rms,
            "force_rms_N": p.force_rms,
            "effort_rms_Nm": p.effort_rms,
            "cost": p.cost,
            "diverged": p.diverged,
            "evaluations": p.evaluations,
        }
        for name, values in p.gains.to_dict().items():
            row.update({f"{name}_{i + 1}": float(v) for i, v in enumerate(values)})
        rows.append(row)
    return rows
