"""Are the flocculent plane's waves free-fall shocks? At every asymptotic flocculent point
of the full atlas's plane, the shocks counted from snapshots without the wave detector,
and the flow rate their spacing predicts (issue #17; docs/atlas.md, "The slow corner falls
freely").

Between two shocks a grain that left the upper one at rest falls freely, so k shocks with
fall lengths l_i give the flow rate F = rho sqrt(g / 2) L / sum_i sqrt(l_i) (equal
spacing: F = sqrt(g rho N_s / 2), N_s = N / k grains per shock). The one-shock state of
the slow corner is the extreme case. This script asks whether the rest of the flocculent
regime is the same flow with many shocks.

Each point: the plane's asymptotic level (its N, seed, TC duration; the plane's cold
start, ``rho = 100, g = 0.01``) run from the paper's start to the level's thermalization
time, then ``--t-run`` time units in ``--snapshots`` windows. At the end of each window a
snapshot goes to :class:`grainpipe.freefall.FreeFall` for ``min_gap`` = 0.002, 0.005,
0.01, 0.02 and 0.05 of L (the threshold: the result is shown for all five); the window's
mean velocity gives the measured free-fall ratio R. Per point: the shocks (median over
snapshots), the grains per shock against the detector's N_w (the store's), and R over the
ratio the shocks' spacing predicts (median over snapshots). No point is recomputed in the store.

Results: ``OUT.json`` and ``OUT.png``; each point's run is kept in ``runs/`` beside OUT
(resumable).

Usage::

    python validation/plane_shocks.py [--snapshots 10] [--t-run 2000] [--workers 1]
        [--out data/plane-shocks/plane_shocks] [--replot]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from _study import pyplot, replot_or_run, run_all

from grainpipe.atlas.modes import RHO, G  # the plane's density and gravity
from grainpipe.files import write_text_atomic

GAPS = (0.002, 0.005, 0.01, 0.02, 0.05)


def points() -> list[dict]:
    """The plane's asymptotic flocculent points above the diagonal (converged, finite
    N_w), read from the full atlas's store through
    :func:`grainpipe.atlas.run.compute_plane`."""
    from grainpipe.atlas.modes import MODES
    from grainpipe.atlas.run import compute_plane
    from grainpipe.store import point_seed

    mode = MODES["full"]
    store = Path(__file__).resolve().parents[1] / "data/atlas-full/points/full/plane"
    out = []
    for p in compute_plane(mode, store, compute=False)["plane"]:
        if not (p["converged"] and p["mu"] < p["nu"]
                and math.isfinite(p["grains_per_wave"])):
            continue
        last = p["levels"][-1]
        out.append({"mu": p["mu"], "nu": p["nu"], "N": p["N"],
                    "seed": point_seed(mode.seed, p["mu"], p["nu"]),
                    "t_c": last["t_c"], "t_therm": last["t_therm"],
                    "flow_rate": p["flow_rate"], "flow_rate_err": p["flow_rate_err"],
                    "grains_per_wave": p["grains_per_wave"],
                    "grains_per_wave_err": p["grains_per_wave_err"]})
    return out


def one(job: dict) -> dict:
    """One point's run (read back if kept)."""
    from grainpipe import Params, Simulation
    from grainpipe.freefall import FreeFall, free_fall_ratio

    path = Path(job["path"])
    if path.exists():
        return json.loads(path.read_text())
    N = job["N"]
    p = Params(N=N, mu=job["mu"], nu=job["nu"], rho=RHO, g=G, seed=job["seed"],
               t_c=job["t_c"])
    sim = Simulation(p)
    sim.run(job["t_therm"])
    window = job["t_run"] / job["snapshots"]
    per = max(1, round(window / 2.5))
    snaps = []
    for _ in range(job["snapshots"]):
        s = sim.sample(window / per, per)
        x, v = sim.state
        ffs = [FreeFall(min_gap=m).compute(x, v, p.L, p.g) for m in GAPS]
        snaps.append({"R": free_fall_ratio(s.momentum.mean() / N, p.L, p.g),
                      "shocks": [f.shocks for f in ffs],
                      "covered": [f.covered for f in ffs],
                      "predicted_ratio": [f.predicted_ratio for f in ffs]})
    out = {k: v for k, v in job.items() if k != "path"} | {"L": p.L, "snapshots_": snaps}
    write_text_atomic(path, json.dumps(out), what="run")
    return out


def summarise(r: dict) -> dict:
    """Medians over a point's snapshots, per min_gap: shocks, grains per shock (over the
    detector's N_w), R over the predicted ratio; F over sqrt(g rho N_s / 2)."""
    snaps = r["snapshots_"]
    R = np.array([s["R"] for s in snaps])
    row = {k: r[k] for k in ("mu", "nu", "N", "flow_rate", "grains_per_wave")}
    row["R"] = float(np.median(R))
    for i, m in enumerate(GAPS):
        k = np.array([s["shocks"][i] for s in snaps], dtype=float)
        pr = np.array([s["predicted_ratio"][i] for s in snaps])
        ok = k > 0
        ks = float(np.median(k))
        Ns = r["N"] / ks if ks > 0 else math.nan
        row[str(m)] = {
            "shocks": ks, "shocks_range": [int(k.min()), int(k.max())],
            "covered": float(np.median([s["covered"][i] for s in snaps])),
            "grains_per_shock": Ns,
            "per_shock_over_N_w": Ns / r["grains_per_wave"],
            "R_over_predicted": float(np.median(R[ok] / pr[ok])) if ok.any() else math.nan,
            "F_over_equal_spacing": r["flow_rate"] / math.sqrt(G * RHO * Ns / 2),
        }
    return row


def run(args) -> dict:
    runs_dir = Path(args.out).parent / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    jobs = [{**p, "t_run": args.t_run, "snapshots": args.snapshots,
             "path": str(runs_dir / f"mu{p['mu']}_nu{p['nu']}_N{p['N']}.json")}
            for p in points()]
    jobs.sort(key=lambda j: -j["N"] * j["t_therm"])
    runs = run_all(one, jobs, args.workers)
    rows = sorted((summarise(r) for r in runs), key=lambda r: (r["mu"], r["nu"]))
    stats = {}
    for m in GAPS:
        col = [r[str(m)] for r in rows]
        q = {}
        for key in ("per_shock_over_N_w", "R_over_predicted", "F_over_equal_spacing"):
            a = np.array([c[key] for c in col], dtype=float)
            a = a[np.isfinite(a)]
            q[key] = ([float(np.percentile(a, s)) for s in (10, 50, 90)] if a.size
                      else None)
        q["points_with_shocks"] = int(sum(c["shocks"] > 0 for c in col))
        stats[str(m)] = q
    return {"rho": RHO, "g": G, "min_gaps": list(GAPS), "t_run": args.t_run,
            "snapshots": args.snapshots, "points": rows, "percentiles_10_50_90": stats}


def plot(data: dict, out: str) -> None:
    plt = pyplot()
    import matplotlib
    import matplotlib.ticker
    rows = data["points"]
    fig, axs = plt.subplots(1, 3, figsize=(15, 4.6), layout="constrained")
    gaps = [str(m) for m in data["min_gaps"]]
    ax = axs[0]
    for i, m in enumerate(gaps):
        ax.loglog([r["grains_per_wave"] for r in rows],
                  [r[m]["grains_per_shock"] for r in rows], "o", ms=3.5, mfc="none",
                  color=f"C{i}", label=f"min_gap {m} L")
    lim = [10, 3e3]
    ax.plot(lim, lim, "k--", lw=0.7)
    ax.set(xlabel="N_w (the wave detector's, store)", ylabel="grains per shock N / k",
           title="shocks (release points) against waves")
    ax.legend(fontsize=7)
    ax = axs[1]
    for i, m in enumerate(gaps):
        ax.semilogx([r["grains_per_wave"] for r in rows],
                    [r[m]["R_over_predicted"] for r in rows], "o", ms=3.5, mfc="none",
                    color=f"C{i}")
    ax.axhline(1, color="k", lw=0.7, ls="--")
    ax.set(xlabel="N_w", ylabel="R / (1 / sum sqrt(l_i / L))",
           title="flow rate over what\nthe shocks' spacing predicts")
    for a in axs[:2]:
        a.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
        a.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax = axs[2]
    m = gaps[2]
    sc = ax.scatter([r["mu"] for r in rows], [r["nu"] for r in rows],
                    c=[r[m]["R_over_predicted"] for r in rows], cmap="coolwarm",
                    vmin=0.5, vmax=1.5, s=60, marker="s")
    fig.colorbar(sc, ax=ax, label=f"R / predicted (min_gap {m} L)")
    ax.plot([0, 1], [0, 1], "k--", lw=0.7)
    with_shocks = sum(r[m]["shocks"] > 0 for r in rows)
    ax.set(xlim=(0, 1), ylim=(0, 1), xlabel="mu", ylabel="nu",
           title=f"the {with_shocks} of {len(rows)} asymptotic flocculent points\n"
                 f"with shocks at min_gap {m} L")
    fig.savefig(out + ".png", dpi=90)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--snapshots", type=int, default=10)
    ap.add_argument("--t-run", type=float, default=2000.0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default="data/plane-shocks/plane_shocks")
    ap.add_argument("--replot", action="store_true")
    args = ap.parse_args()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    replot_or_run(args, run, plot)


if __name__ == "__main__":
    main()
