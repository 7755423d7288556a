"""Print the tuning tables of docs/results.md from runs/compare/compare.json and runs/sweep-*/sweep.json.

python tune/report.py
"""

import json
from pathlib import Path


def fmt(x, digits=4):
    return "–" if x is None else f"{x:.{digits}g}"


def main():
    compare = json.loads(Path("runs/compare/compare.json").read_text())
    print(
        "| scheme | dense sweep (10⁴ isotropic sets) best cost | sweep time [s] | best inside the box |"
    )
    print("|---|---|---|---|")
    for scheme in ("force_position", "position_position"):
        path = Path(f"runs/sweep-{scheme}/sweep.json")
        if path.exists():
            s = json.loads(path.read_text())
            print(
                f"| {scheme} | {fmt(s['best_cost'])} | {s['seconds']:.0f} | {s['best_is_interior']} |"
            )
    print()
    print(
        "| problem | preset cost | best known | LM: cost, rollout-eq. (whole call) | "
        "L-BFGS | Adam | CMA-ES: evaluations to 1 % | Optuna TPE | random | CMA-ES / LM |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for problem, e in compare["problems"].items():
        b = e["to_within_1pct"]

        def whole(m, e=e):
            r = e[m]
            mark = "" if r["whole_call_within_1pct"] is not None else " (not within 1 %)"
            return f"{fmt(r['final_cost'])}, {r['rollout_equivalents']:.0f}{mark}"

        lm = e["lm"]["whole_call_within_1pct"]
        ratio = "–" if lm is None or b["cma-es"] is None else f"{b['cma-es'] / lm:.2g}×"
        print(
            f"| {problem} | {fmt(e['lm']['initial_cost'])} | {fmt(e['best_known'])} | "
            f"{whole('lm')} | {whole('lbfgs')} | {whole('adam')} | "
            f"{fmt(b['cma-es'], 4)} | {fmt(b['optuna'], 4)} | {fmt(b['random'], 4)} | {ratio} |"
        )
    print()
    print(
        "| problem | cost factor (LM) | tracking RMS [mm] preset → tuned (factor) | "
        "force RMS [N] preset → tuned (factor) |"
    )
    print("|---|---|---|---|")
    for problem, e in compare["problems"].items():
        m0, m1 = e["preset_metrics"], e["lm"]["tuned_metrics"]
        print(
            f"| {problem} | {e['lm']['initial_cost'] / e['lm']['final_cost']:.3g}× | "
            f"{1e3 * m0['tracking_rms']:.3g} → {1e3 * m1['tracking_rms']:.3g} "
            f"({m0['tracking_rms'] / m1['tracking_rms']:.3g}×) | "
            f"{m0['force_rms']:.3g} → {m1['force_rms']:.3g} "
            f"({m0['force_rms'] / m1['force_rms']:.3g}×) |"
        )
    times = {
        p: "/".join(f"{1e3 * e[m]['t_forward_s']:.1f}" for m in ("lm", "lbfgs", "adam"))
        for p, e in compare["problems"].items()
    }
    print(f"\none forward rollout [ms] for LM / L-BFGS / Adam, each timed around its call: {times}")


if __name__ == "__main__":
    main()
