"""Does the plane's steady value last? Each site of the full atlas's plane run on, from its
first point's start, to t = 1e5, against the value the plane measured there.

The plane calls a point steady once a measurement window passes the drift test
(docs/measurement.md). A drift that starts slowly and accelerates passes that test: at
(0.95, 0.95) the flow rate measured at t = 1000-3000 is 8.87, and every start then climbs
over 6e4-1e5 time units to 9.3-9.5 (N = 1000 and 2000). This study asks where else that
happens: every plane site's first point (N = 500, the plane's seed and TC duration, the
paper's start, rho = 100) is run to ``--t-end`` with the flow rate -<v> / sqrt(g / rho)
averaged over windows of ``--window`` time units. The *late* value is the mean of the
windows after ``t_end / 2`` (error: their scatter over the square root of their number),
compared with the plane's own value at that point (``flow_rate`` ± ``flow_rate_err``):
``z`` the difference in combined errors, ``rel`` the relative change. A site whose late
value differs by z > 3 is one whose plane value was a transient at that N.

Results: the runs in the plane store's ``late/`` (the atlas's own late check, the same
points; resumable: an interrupted run keeps the finished ones), ``OUT/plane_late.json``
and ``OUT/plane_late.png``; ``--deep`` keeps its runs in ``OUT/points/``. About 21
minutes on one core for the 361 sites (beside two other jobs on two cores).

Usage::

    python validation/plane_late.py [--t-end 1e5] [--workers 1] [--out data/plane-late]
    python validation/plane_late.py --deep 0.95 0.95 --t-end 2e5   # one site, deeper
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from grainpipe import __version__
from grainpipe.atlas.analysis import late_check
from grainpipe.atlas.modes import MODES
from grainpipe.atlas.points import late_point
from grainpipe.executor import run_points
from grainpipe.files import write_text_atomic
from grainpipe.store import point_seed

PLANE = Path("data/atlas-full/points/full/plane")


def plane_first_points(store: Path, N: int) -> dict:
    """The plane's stored first points (``N`` grains, the first start): (mu, nu) ->
    result; a site measured with a longer TC duration keeps the point that worked."""
    out = {}
    for f in sorted(store.glob(f"mu*_nu*_N{N}_*.json")):
        d = json.loads(f.read_text())
        p = d["point"]
        if p["seed"] != point_seed(1, p["mu"], p["nu"]) or not d.get("ok") or "t_min" in p:
            continue  # the first start's first measurement (not the remeasured one)
        key = (p["mu"], p["nu"])
        if key not in out or d["result"].get("t_c", 0) > out[key].get("t_c", 0):
            out[key] = d["result"]
    return out


def compare(early: dict, late: dict, t_end: float) -> dict:
    """The late value against the plane's early one (the atlas's own rule,
    :func:`grainpipe.atlas.analysis.late_check`)."""
    c = late_check(early["flow_rate"], early.get("flow_rate_err") or math.nan, late["t"],
                   late["flow"], t_end)
    return {**c, "early_t_therm": early.get("t_therm"),
            "early_steady": bool(early.get("steady"))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-end", type=float, default=1e5)
    ap.add_argument("--window", type=float, default=5000.0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default="data/plane-late")
    ap.add_argument("--plane", default=str(PLANE), help="the full atlas's plane store")
    ap.add_argument("--redraw", action="store_true",
                    help="compute nothing: the report and figure from OUT's points")
    ap.add_argument("--deep", nargs=2, type=float, metavar=("MU", "NU"),
                    help="instead: one site from the plane's first 8 starts at N = 1000, "
                         "4 at 2000, 2 at 4000, to --t-end, into OUT/deep_MU_NU.json")
    a = ap.parse_args()
    if a.deep:
        deep(*a.deep, a.t_end, a.window, Path(a.out), a.workers)
        return
    if a.t_end < 4 * a.window:
        ap.error(f"--t-end must be at least 4 windows ({4 * a.window:g}), got {a.t_end:g}")
    plane = Path(a.plane)
    mode = MODES["full"]
    first = plane_first_points(plane, mode.plane_N0)
    if not first:
        ap.error(f"no plane points at N = {mode.plane_N0} in {plane}")
    out = Path(a.out)
    sites = sorted(first)
    pts = [{"mu": mu, "nu": nu, "N": mode.plane_N0, "seed": point_seed(1, mu, nu),
            "t_c": float(first[(mu, nu)].get("t_c", 1e-9)), "t_end": a.t_end,
            "window": a.window} for mu, nu in sites]
    t0 = time.perf_counter()
    # the atlas's own late-check store: the same points (keys) as its plane's check
    entries = run_points(late_point, pts, plane / "late", workers=a.workers,
                         cost=lambda p: p["nu"] / max(p["mu"], 0.05), desc="late",
                         compute=not a.redraw)
    rows = []
    for (mu, nu), e in zip(sites, entries, strict=True):
        row = {"mu": mu, "nu": nu, "N": mode.plane_N0}
        if e.get("ok"):
            row.update(compare(first[(mu, nu)], e["result"], a.t_end))
        else:
            row["error"] = str(e.get("error"))
        rows.append(row)
    res = {"description": __doc__.split("\n\n")[0], "grainpipe_version": __version__,
           "rho": 100.0, "t_end": a.t_end, "window": a.window, "N": mode.plane_N0,
           "plane_store": str(plane), "wall_s": time.perf_counter() - t0, "sites": rows}
    write_text_atomic(out / "plane_late.json", json.dumps(res, indent=1) + "\n")
    report(res)
    figure(res, out / "plane_late.png")


def deep(mu: float, nu: float, t_end: float, window: float, out: Path, workers: int) -> None:
    """A site's late flow from several starts and sizes (the plane's starts: seed bases
    1 ... 8, as its diagonal ensembles)."""
    pts = [{"mu": mu, "nu": nu, "N": N, "seed": point_seed(1 + k, mu, nu), "t_end": t_end,
            "window": window} for N, n in ((1000, 8), (2000, 4), (4000, 2)) for k in range(n)]
    entries = run_points(late_point, pts, out / "points", workers=workers, desc="deep")
    runs = []
    for p, e in zip(pts, entries, strict=True):
        if not e.get("ok"):
            print(f"  N = {p['N']} seed {p['seed']}: {e.get('error')}")
            continue
        f = e["result"]["flow"]
        runs.append({**p, "t": e["result"]["t"], "flow": f})
        print(f"  N = {p['N']:5d} seed {p['seed']:10d}: first window {f[0]:.4f}, "
              f"last {f[-1]:.4f}; every 4th: " + " ".join(f"{x:.3f}" for x in f[::4]))
    for N in sorted({r["N"] for r in runs}):
        last = [r["flow"][-1] for r in runs if r["N"] == N]
        print(f"  N = {N}: last windows {np.mean(last):.4f} ± "
              f"{np.std(last, ddof=1) / math.sqrt(len(last)) if len(last) > 1 else math.nan:.2g}"
              f" over {len(last)} starts")
    res = {"description": f"({mu}, {nu}) from the plane's starts to t = {t_end:g}",
           "grainpipe_version": __version__, "rho": 100.0, "window": window, "runs": runs}
    write_text_atomic(out / f"deep_{mu:g}_{nu:g}.json", json.dumps(res, indent=1) + "\n")


def report(res: dict) -> None:
    rows = [r for r in res["sites"] if "z" in r and math.isfinite(r["z"])]
    moved = sorted((r for r in rows if r["z"] > 3), key=lambda r: -abs(r["rel"]))
    print(f"{len(rows)} sites compared (N = {res['N']}, to t = {res['t_end']:g}); "
          f"{len(moved)} with the late value more than 3 combined errors from the plane's:")
    for r in moved:
        print(f"  ({r['mu']}, {r['nu']}): plane {r['early']:.4g} ± {r['early_err']:.2g} "
              f"(t_therm {r['early_t_therm']:g}), late {r['late']:.4g} ± {r['late_err']:.2g}"
              f" ({r['rel'] * 100:+.1f} %, z = {r['z']:.1f}); late halves "
              f"{r['late_halves'][0]:.4g}, {r['late_halves'][1]:.4g}")
    failed = [r for r in res["sites"] if "error" in r]
    if failed:
        print(f"{len(failed)} sites failed: "
              + ", ".join(f"({r['mu']}, {r['nu']})" for r in failed))


def figure(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in res["sites"] if "rel" in r]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.6))
    grid = sorted({r["mu"] for r in res["sites"]} | {r["nu"] for r in res["sites"]})
    M = np.full((len(grid), len(grid)), np.nan)
    for r in rows:
        M[grid.index(r["nu"]), grid.index(r["mu"])] = r["rel"] * 100
    lim = max(1.0, float(np.nanpercentile(np.abs(M), 98)))
    step = grid[1] - grid[0] if len(grid) > 1 else 0.05
    ext = (grid[0] - step / 2, grid[-1] + step / 2) * 2
    im = ax[0].imshow(M, origin="lower", cmap="RdBu_r", vmin=-lim, vmax=lim, extent=ext)
    for r in rows:
        if r["z"] > 3:
            ax[0].plot(r["mu"], r["nu"], "k.", ms=4)
    ax[0].plot([0, 1], [0, 1], "k:", lw=0.6)
    ax[0].set_xlim(ext[:2])
    ax[0].set_ylim(ext[2:])
    ax[0].set_xlabel(r"$\mu$")
    ax[0].set_ylabel(r"$\nu$")
    ax[0].set_title(f"late (t > {res['t_end'] / 2:g}) over the plane's value, N = "
                    f"{res['N']}\n(dot: more than 3 combined errors)", fontsize=9)
    fig.colorbar(im, ax=ax[0], label="change of the flow rate (%)")
    z = np.array([r["z"] for r in rows])
    rel = np.array([abs(r["rel"]) * 100 for r in rows])
    ax[1].loglog(np.maximum(z, 1e-2), np.maximum(rel, 1e-4), "o", ms=3)
    ax[1].axvline(3.0, color="k", lw=0.6, ls=":")
    ax[1].set_xlabel("|late - plane| in combined errors")
    ax[1].set_ylabel("|relative change| (%)")
    ax[1].set_title("every site", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


if __name__ == "__main__":
    main()
