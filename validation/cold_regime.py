"""Which order parameter separates the flocculent regime from the gas at every point of
the plane? (docs/atlas.md, "A second order parameter")

Measures, over the 9 x 9 plane mu, nu = 0.1 ... 0.9 at N = 1000 (rho = 100, the paper's
start, detected thermalization, a 500-unit window, the atlas's point function), the cold
ratio of the flow (median neighbour relative speed over the spread of all velocities,
:class:`grainpipe.density.ColdFlow`), the Fano factor of 200-grain windows and the wave
detector's number of waves, and prints each as a table (rows nu, columns mu) with the
largest value above the diagonal and the smallest on or below it. The points are kept in
``--store`` (resumable).

Usage::

    python validation/cold_regime.py [--grains 1000] [--step 0.1] [--t-run 500] [--workers 2]
    python validation/cold_regime.py --small-mu [--grains 4000 --seed 12]
        # the corner mu = 0.01 ... 0.1, nu = mu/2 ... 0.99
"""

from __future__ import annotations

import argparse
from pathlib import Path

from grainpipe.atlas.points import atlas_point
from grainpipe.executor import run_points


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grains", type=int, default=1000)
    ap.add_argument("--step", type=float, default=0.1, help="grid step in mu and nu")
    ap.add_argument("--t-run", type=float, default=500.0)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--store", default="cold_regime_points")
    ap.add_argument("--small-mu", action="store_true",
                    help="the corner mu <= 0.05 instead of the plane")
    a = ap.parse_args()
    if a.small_mu:
        small(a)
        return
    n = round(1.0 / a.step)
    grid = [round(a.step * i, 6) for i in range(1, n)]
    pts = [{"mu": mu, "nu": nu, "N": a.grains, "seed": a.seed, "t_run": a.t_run,
            "t_therm_max": 2e4, "waves": True} for mu in grid for nu in grid]
    out = run_points(atlas_point, pts, Path(a.store), workers=a.workers,
                     cost=lambda p: p["nu"] / p["mu"])
    res = {(p["mu"], p["nu"]): e.get("result") or {} for p, e in zip(pts, out, strict=True)}
    for key, fmt in (("cold_ratio", "{:6.3f}"), ("fano", "{:6.2f}"), ("n_waves", "{:6.1f}")):
        print(f"\n{key} at N = {a.grains} (rows nu, columns mu = {grid[0]} ... {grid[-1]})")
        for nu in reversed(grid):
            print(f"{nu:.1f} " + " ".join(fmt.format(res[(mu, nu)].get(key, float("nan")))
                                          for mu in grid))
        above = [res[(mu, nu)].get(key, float("nan")) for mu in grid for nu in grid
                 if nu > mu]
        below = [res[(mu, nu)].get(key, float("nan")) for mu in grid for nu in grid
                 if nu <= mu]
        print(f"nu > mu: {min(above):.3g} ... {max(above):.3g};   "
              f"nu <= mu: {min(below):.3g} ... {max(below):.3g}")
    from grainpipe.density import cold_regime

    wrong = [(mu, nu, round(r.get("cold_ratio", float("nan")), 3))
             for (mu, nu), r in res.items()
             if cold_regime(r.get("cold_ratio", float("nan")), mu=mu)
             != ("flocculent" if nu > mu else "gaseous")]
    print("\npoints cold_level(mu) classifies otherwise than nu > mu: "
          f"{len(wrong)} of {len(res)} {wrong}")


def small(a) -> None:
    """The corner of small mu, where the gas's cold ratio falls below the plane's level
    and :func:`grainpipe.density.cold_level` follows mu."""
    from grainpipe.density import cold_level, cold_regime

    pts = [{"mu": mu, "nu": nu, "N": a.grains, "seed": a.seed, "t_run": a.t_run,
            "t_therm_max": 2e4, "waves": True}
           for mu in (0.01, 0.02, 0.03, 0.05, 0.07, 0.08, 0.09, 0.1)
           for nu in sorted({round(mu / 2, 4), mu, round(1.25 * mu, 4), round(1.5 * mu, 4),
                             round(2 * mu, 4), 0.1, 0.3, 0.6, 0.8, 0.9, 0.95, 0.99})]
    out = run_points(atlas_point, pts, Path(a.store), workers=a.workers)
    print(f"{'mu':>5} {'nu':>6} {'cold':>7} {'level':>6} {'F':>6} {'waves':>6}  regime "
          "(nu > mu?)")
    wrong = []
    for p, e in zip(pts, out, strict=True):
        r = e.get("result") or {}
        c = r.get("cold_ratio", float("nan"))
        regime = cold_regime(c, mu=p["mu"])
        if regime != ("flocculent" if p["nu"] > p["mu"] else "gaseous"):
            wrong.append((p["mu"], p["nu"], round(c, 4)))
        print(f"{p['mu']:5.2f} {p['nu']:6.4g} {c:7.3g} {cold_level(p['mu']):6.3f} "
              f"{r.get('fano', float('nan')):6.3g} {r.get('n_waves', float('nan')):6.2f}  "
              f"{regime} ({p['nu'] > p['mu']})")
    print(f"\npoints cold_level(mu) classifies otherwise than nu > mu: {len(wrong)} of "
          f"{len(pts)} {wrong}")


if __name__ == "__main__":
    main()
