"""How sudden is the jump at mu = nu? The Fano factor and the cold ratio just above the
diagonal, nu = mu + delta for delta from 8e-4 down to 2.5e-5 (docs/atlas.md, "What was
found: the full mode's transition"), with the full atlas's transition settings (rho = 100,
the paper's start, thermalization detected with the drift test up to its budget, a
2000-unit window; :func:`grainpipe.atlas.points.atlas_point`). The points are kept in
``--store`` (resumable).

Usage::

    python validation/transition_fine.py [--grains 10000] [--mu 0.3 --mu 0.5] [--workers 1]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from grainpipe.atlas.modes import MODES
from grainpipe.atlas.points import atlas_point
from grainpipe.executor import run_points
from grainpipe.store import point_seed

DELTAS = (8e-4, 4e-4, 2e-4, 1e-4, 5e-5, 2.5e-5)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grains", type=int, default=10_000)
    ap.add_argument("--mu", type=float, action="append")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--store", default="transition_fine_points")
    a = ap.parse_args()
    m = MODES["full"]
    pts = []
    for mu in a.mu or (0.3, 0.5):
        for d in (0.0, *DELTAS):
            nu = round(mu + d, 7)
            pts.append({"mu": mu, "nu": nu, "N": a.grains,
                        "seed": point_seed(m.seed, mu, nu, a.grains),
                        "waves": a.grains <= 10_000, "t_run": m.transition_t_run,
                        "t_therm_max": m.transition_t_therm_max, **m.point_physics(mu, nu)})
    out = run_points(atlas_point, pts, Path(a.store), workers=a.workers)
    print(f"{'mu':>5} {'delta':>8} {'F':>7} {'cold':>7} {'flow':>6}  steady")
    for p, e in zip(pts, out, strict=True):
        r = e.get("result") or {}
        print(f"{p['mu']:5.2f} {p['nu'] - p['mu']:8.1e} {r.get('fano', float('nan')):7.3g} "
              f"{r.get('cold_ratio', float('nan')):7.3g} "
              f"{r.get('flow_rate', float('nan')):6.3g}  {r.get('steady')}")


if __name__ == "__main__":
    main()
