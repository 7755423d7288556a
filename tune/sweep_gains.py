"""Dense isotropic sweep of all four loops' (omega, zeta) and the follower's heatmap.

    python tune/sweep_gains.py --scheme force_position --per-axis 10 --out runs/sweep-fp

Evaluates per_axis**4 gain sets (leader omega, zeta x follower omega, zeta, log-spaced over
the box in tune/_setup.py) with dajax.sweep, writes sweep.json, and draws the
(omega_f, zeta_f) heatmap at the best leader setting with the stability boundary (diverged
cells) and, if --tuned points at a gains JSON, the gradient-tuned point.
"""

import argparse
import json
import time
from pathlib import Path

import _setup  # noqa: F401  (must come before JAX)
import jax
import numpy as np

import dajax
from dajax.core.storage import versions, write_json
from dajax.pictures import save_figure, sweep_heatmap
from dajax.pictures.figures import mean_follower_damping


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scheme", default="force_position", choices=dajax.SCHEMES)
    parser.add_argument("--per-axis", type=int, default=10)
    parser.add_argument("--horizon", type=float, default=3.0, help="simulated time [s]")
    parser.add_argument(
        "--motion-time", type=float, default=2.0, help="the leader's move [s], at most --horizon"
    )
    parser.add_argument(
        "--chunk-size", type=int, default=None, help="gain sets per call (default: sweep's)"
    )
    parser.add_argument("--tuned", help="gains JSON of a tuned run to mark")
    parser.add_argument("--out", default=None)
    parser.add_argument("--replot", action="store_true", help="redraw from the saved grid")
    args = parser.parse_args(argv)

    family = "force_position" if args.scheme.startswith("force") else "position_position"
    (wb, zb), (wf, zf) = _setup.BOXES["leader"], _setup.BOXES[family]
    n = args.per_axis
    axes = [np.geomspace(*r, n) for r in (wb, zb, wf, zf)]
    gains, shape = dajax.damping_grid(*axes, scheme=args.scheme)
    scenario = dajax.paper_scenario(horizon=args.horizon, motion_time=args.motion_time)
    system = dajax.paper_system(args.scheme)
    out = Path(args.out or f"runs/sweep-{args.scheme}")
    names = ("omega_b", "zeta_b", "omega_f", "zeta_f")
    if args.replot:  # redraw from a finished sweep, e.g. to mark a tuned point
        grid = np.load(out / "sweep_grid.npz")
        cost, diverged = grid["cost"], grid["diverged"]
        best = dajax.best_cell(cost, names, diverged).index
        best_point = json.loads((out / "sweep.json").read_text())["best"]
    else:
        t0 = time.perf_counter()
        result = dajax.sweep(
            system, gains, scenario, args.scheme, chunk_size=args.chunk_size, progress=True
        )
        seconds = time.perf_counter() - t0

        cost = result.cost.reshape(shape)
        diverged = result.diverged.reshape(shape)
        cell = dajax.best_cell(cost, names, diverged)
        best = cell.index
        best_point = {k: float(a[i]) for k, a, i in zip(names, axes, best)}
        if cell.note:
            print(f"note: {cell.note}")
        summary = {
            "scheme": args.scheme,
            "gain_sets": int(cost.size),
            "seconds": seconds,
            "steps_per_second": cost.size * scenario.n_steps / seconds,
            "devices": len(__import__("jax").local_devices()),
            "best_cost": float(cost[best]),
            "best": best_point,
            "best_index": [int(i) for i in best],
            "best_is_interior": not cell.edges,
            "best_on_edge": list(cell.edges),
            "diverged": int(diverged.sum()),
            "best_terms": {k: float(v.reshape(shape)[best]) for k, v in result.terms.items()},
            "axes": {k: a for k, a in zip(("omega_b", "zeta_b", "omega_f", "zeta_f"), axes)},
            "versions": versions(),
        }
        write_json(out / "sweep.json", summary)
        np.savez_compressed(
            out / "sweep_grid.npz",
            cost=cost,
            diverged=diverged,
            **{f"term_{k}": v.reshape(shape) for k, v in result.terms.items()},
        )

    marker = None
    if args.tuned:
        tuned = dajax.Gains.from_dict(json.loads(Path(args.tuned).read_text()))
        w, z = mean_follower_damping(tuned, args.scheme)
        marker = (w, z, "gradient-tuned (mean implied)")
    sl = cost[best[0], best[1]]
    div = diverged[best[0], best[1]]
    # (the cells RK4 cannot integrate at dt are crossed, and kept out of the boundary)
    plotted = jax.tree.map(lambda g: np.asarray(g).reshape(*shape, 3)[best[0], best[1]], gains)
    reports = jax.vmap(jax.vmap(lambda g: dajax.pole_report(system, g, scenario, args.scheme)))(
        plotted
    )
    integrator = np.asarray(reports.integrator_limited) & div
    control = div & ~integrator
    fig = sweep_heatmap(
        axes[2],
        axes[3],
        sl,
        diverged=div,
        boundary=control if control.any() and not control.all() else None,
        integrator=integrator,
        marker=marker,
        title=f"{args.scheme}: cost over (omega_f, zeta_f) at omega_b = "
        f"{best_point['omega_b']:.3g}, zeta_b = {best_point['zeta_b']:.3g}",
    )
    save_figure(fig, out / "heatmap.png")
    if not args.replot:
        shown = {k: v for k, v in summary.items() if k not in ("axes", "versions")}
        print(json.dumps(shown, indent=1))


if __name__ == "__main__":
    main()
