"""Print the README's tuning tables from runs/compare/compare.json and runs/sweep-*/sweep.json.

python tune/report.py
"""

import json
from pathlib import Path

import dajax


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
        "| problem | preset cost | L-BFGS cost (rollout-eq.) | Adam cost (rollout-eq.) | "
        "CMA-ES at L-BFGS budget | random at L-BFGS budget | best known | "
        "budget to within 1 %: L-BFGS / Adam / CMA-ES / random |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for problem, e in compare["problems"].items():
        b = e["budget_to_within_1pct"]
        print(
            f"| {problem} | {fmt(e['lbfgs']['initial_cost'])} | "
            f"{fmt(e['lbfgs']['final_cost'])} ({e['lbfgs']['rollout_equivalents']:.0f}) | "
            f"{fmt(e['adam']['final_cost'])} ({e['adam']['rollout_equivalents']:.0f}) | "
            f"{fmt(e['cma-es']['best_at_gradient_budget'])} | "
            f"{fmt(e['random']['best_at_gradient_budget'])} | {fmt(e['best_known'])} | "
            f"{' / '.join(fmt(b[m], 3) for m in (*dajax.OPTIMIZERS, 'cma-es', 'random'))} |"
        )
    print()
    print(
        "| problem | cost factor | tracking RMS [mm] preset → tuned (factor) | "
        "force RMS [N] preset → tuned (factor) |"
    )
    print("|---|---|---|---|")
    for problem, e in compare["problems"].items():
        m0, m1 = e["lbfgs"]["preset_metrics"], e["lbfgs"]["tuned_metrics"]
        print(
            f"| {problem} | {e['lbfgs']['initial_cost'] / e['lbfgs']['final_cost']:.3g}× | "
            f"{1e3 * m0['tracking_rms']:.3g} → {1e3 * m1['tracking_rms']:.3g} "
            f"({m0['tracking_rms'] / m1['tracking_rms']:.3g}×) | "
            f"{m0['force_rms']:.3g} → {m1['force_rms']:.3g} "
            f"({m0['force_rms'] / m1['force_rms']:.3g}×) |"
        )
    ratios = {p: e["grad_to_forward_ratio"] for p, e in compare["problems"].items()}
    print(f"\nvalue-and-grad / forward time ratio used for the budget: {ratios}")


if __name__ == "__main__":
    main()
