"""The slow corner falls freely: its flow rate is that of one free fall through the whole
pipe, F = sqrt(g rho N / 2), and grows as N^(1/2) (issue #17; docs/atlas.md, "The slow
corner falls freely").

Two parts.

* **The plane** (no computation: the full atlas's stored points). At every level of every
  plane site, the free-fall ratio R = -<v> / sqrt(g L / 2)
  (:func:`grainpipe.freefall.free_fall_ratio`): R = 1 for one shock per system,
  1 / sqrt(k) for k equally spaced ones, falling as N^(-1/2) where the flow rate has a
  limit. The map of R at each site's largest N, and R against N.
* **Runs** (``--sites``, ``--grains``): each from the paper's start (the plane's seed,
  rho = 100, g = 0.01, the default TC model) to ``--t-end``; R in windows of ``--window``
  time units, and every ``--snap-every`` a snapshot analysed by
  :class:`grainpipe.freefall.FreeFall` (the grains' release points x + v^2 / 2g: the
  number of shocks, for min_gap = 0.002, 0.01 and 0.05 of L, the fraction of the circle
  they cover, and the ratio predicted from the shocks' spacing). The late value of R:
  the mean of the windows after t_end / 2, error from their scatter.

Results: ``OUT.json`` and ``OUT.png`` (the plane's map and R(N), the runs' R(t), and the
phase portrait of the largest run at each site). Resumable: each finished run is kept in
``runs/`` beside OUT (named by its site, N, t_end, regularisation and start), and every
OUT of one folder shares them. ``--by-regularisation``: no runs; the late flow rate
against N of every kept run at ``--sites``, by regularisation (TC duration, McNamara's
law), with the collapses met. ``--seeds K``: K starts per site and N, start k with the
seed the atlas gives it (base seed + k).

Usage::

    python validation/free_fall.py [--sites 0.1:0.5,0.2:0.3] [--grains 1000,8000,32000]
        [--t-end 2e5] [--t-c T | --mcnamara V0 --t-c 0] [--seeds 1] [--workers 1]
        [--out data/free-fall/free_fall] [--replot]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from _study import grains_arg, longer_t_c, pyplot, replot_or_run, run_all, sites_arg, watch

from grainpipe.atlas.modes import MODES, RHO, G  # the plane's rho and g
from grainpipe.atlas.run import compute_plane
from grainpipe.files import write_text_atomic
from grainpipe.schema import by_key
from grainpipe.store import point_seed

DEFAULT_TC = by_key("t_c").default

GAPS = (0.002, 0.01, 0.05)
SITES = "0.1:0.5,0.2:0.3,0.05:0.6,0.15:0.4,0.05:0.75,0.3:0.5"


def one(job: dict) -> dict:
    """One run: R in windows and the shocks of its snapshots. A CollapseError is recorded
    (``collapses``: time and t_c) and the run started again with the atlas's next longer
    TC duration (``AtlasMode.collapse_t_c``)."""
    path = Path(job["path"])
    if path.exists():
        return json.loads(path.read_text())
    collapses = []
    t_c = job.get("t_c")
    while True:
        try:
            out = _one(job, t_c)
            break
        except _Collapsed as c:
            e = c.error
            collapses.append({"t": e.time, "t_c": t_c, "t_windows": c.partial["t"],
                              "R": c.partial["R"], "snapshots": c.partial["snapshots"]})
            t_c = longer_t_c(t_c)
            if t_c is None:
                out = {**{k: job[k] for k in ("mu", "nu", "N", "seed", "t_end")},
                       "failed": True}
                break
    out["collapses"] = collapses
    write_text_atomic(path, json.dumps(out), what="run")
    return out


class _Collapsed(Exception):
    """A CollapseError with what the run measured before it."""

    def __init__(self, error, partial: dict):
        super().__init__(str(error))
        self.error, self.partial = error, partial


def _one(job: dict, t_c: float | None) -> dict:
    from grainpipe import CollapseError, Params, Simulation
    from grainpipe.freefall import FreeFall

    mu, nu, N = job["mu"], job["nu"], job["N"]
    law = job.get("mcnamara")
    p = Params(N=N, mu=None if law else mu, nu=nu, rho=RHO, g=G, seed=job["seed"],
               **({"t_c": t_c} if t_c is not None else {}),
               **({"mu_law": f"mcnamara:{mu!r},{law * math.sqrt(G / RHO)!r}"} if law else {}))
    sim = Simulation(p)
    t0 = time.perf_counter()

    def snapshot(sim) -> dict:
        x, v = sim.state
        ffs = [FreeFall(min_gap=m).compute(x, v, p.L, p.g) for m in GAPS]
        return {"shocks": [f.shocks for f in ffs], "events": int(sim.events),
                "elastic_events": int(sim.elastic_events), "covered": ffs[1].covered,
                "ratio": ffs[1].ratio, "predicted_ratio": ffs[1].predicted_ratio,
                "positions": ffs[1].positions.tolist()}

    rec = {"t": [], "R": [], "snapshots": []}
    try:
        watch(sim, job["t_end"], job["window"], job["snap_every"], snapshot, rec)
    except CollapseError as e:
        raise _Collapsed(e, rec) from None
    t, R, snaps = rec["t"], rec["R"], rec["snapshots"]
    x, v = sim.state
    keep = np.linspace(0, N - 1, min(N, 3000)).astype(int)
    late = np.array(R[len(R) // 2:])
    return {**{k: job[k] for k in ("mu", "nu", "N", "seed", "t_end", "window")},
            "t_c": p.t_c, "mcnamara_v0": law, "elastic_events": int(sim.elastic_events),
            "t": t, "R": R, "snapshots": snaps,
            "R_late": float(late.mean()),
            "R_late_err": float(late.std(ddof=1) / math.sqrt(late.size)),
            "x": x[keep].tolist(), "v": v[keep].tolist(), "L": p.L,
            "events": int(sim.events), "wall_s": time.perf_counter() - t0}


def plane_levels() -> list[dict]:
    """R at every stored level of every site of the full atlas's plane (the atlas's own
    levels, :func:`grainpipe.atlas.run.compute_plane` reading its store)."""
    store = Path(__file__).resolve().parents[1] / "data/atlas-full/points/full/plane"
    out = []
    for p in compute_plane(MODES["full"], store, compute=False)["plane"]:
        lv = [(l_["N"], l_["free_fall_ratio"]) for l_ in p["levels"]
              if math.isfinite(l_["free_fall_ratio"])]
        out.append({"mu": p["mu"], "nu": p["nu"], "N": [n for n, _ in lv],
                    "R": [r for _, r in lv], "converged": p["converged"]})
    return out


def summary(plane: list[dict]) -> dict:
    """The sites in free fall at their largest N (R >= 0.9), and those whose R stays at
    least 0.9 from N = 2000 on (two or more levels)."""
    top = [p for p in plane if p["N"]]
    free = [p for p in top if p["R"][-1] >= 0.9]
    kept = [p for p in free if len([n for n in p["N"] if n >= 2000]) >= 2
            and min(r for n, r in zip(p["N"], p["R"], strict=True) if n >= 2000) >= 0.9]
    return {"sites": len(top), "free_at_largest_N": len(free),
            "free_from_2000_on": len(kept),
            "R_free": [min(p["R"][-1] for p in free), max(p["R"][-1] for p in free)]
            if free else None,
            "largest_N_free": sorted({p["N"][-1] for p in free}),
            "converged_among_free": sum(p["converged"] for p in free)}


def job(runs_dir: Path, mu: float, nu: float, N: int, k: int, t_end: float, window: float,
        snap_every: float, t_c: float | None = None, mcnamara: float | None = None) -> dict:
    """One run's job for :func:`one`: start k of site (mu, nu) with the atlas's seed of
    base seed + k, kept as ``runs_dir/mu{mu}_nu{nu}_N{N}_t{t_end}[_tc..][_mcnamara..][_sk]``
    (the names every study of this folder shares)."""
    tag = ("" if t_c is None else f"_tc{t_c:g}") + (
        "" if mcnamara is None else f"_mcnamara{mcnamara:g}") + (f"_s{k}" if k else "")
    return {"mu": mu, "nu": nu, "N": N, "seed": point_seed(MODES["full"].seed + k, mu, nu),
            "start": k, "t_end": t_end, "window": window, "snap_every": snap_every,
            "t_c": t_c, "mcnamara": mcnamara,
            "path": str(Path(runs_dir) / f"mu{mu}_nu{nu}_N{N}_t{t_end:g}{tag}.json")}


def run(args) -> dict:
    runs_dir = Path(args.out).parent / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    jobs = [job(runs_dir, mu, nu, N, k, args.t_end, args.window, args.snap_every,
                args.t_c, args.mcnamara)
            for mu, nu in args.sites for N in args.grains
            for k in range(args.seeds)]
    jobs.sort(key=lambda j: -j["N"])
    runs = run_all(one, jobs, args.workers)
    plane = plane_levels()
    return {"rho": RHO, "g": G, "min_gaps": list(GAPS), "plane": plane,
            "plane_summary": summary(plane), "runs": runs}


def plot(data: dict, out: str) -> None:
    plt = pyplot()
    runs = [r for r in data["runs"] if not r.get("failed")]
    sites = list(dict.fromkeys((r["mu"], r["nu"]) for r in runs))
    cols = max(3, len(sites))
    fig = plt.figure(figsize=(max(14.0, 2.6 * cols), 8), layout="constrained")
    gs = fig.add_gridspec(2, 3 * cols)
    w = cols  # each top panel: a third of the width
    ax = fig.add_subplot(gs[0, 0:w])
    plane = data["plane"]
    grid = sorted({p["mu"] for p in plane})
    M = np.full((len(grid), len(grid)), np.nan)
    for p in plane:
        if p["R"]:
            M[grid.index(p["nu"]), grid.index(p["mu"])] = p["R"][-1]
    im = ax.imshow(M, origin="lower", extent=(grid[0] - 0.025, grid[-1] + 0.025,
                                              grid[0] - 0.025, grid[-1] + 0.025),
                   vmin=0, vmax=1.2, cmap="magma")
    fig.colorbar(im, ax=ax, label="R at the largest N")
    ax.plot([0, 1], [0, 1], "w--", lw=0.7)
    ax.set(xlabel="mu", ylabel="nu", title="R = -<v> / sqrt(gL/2), plane store")
    ax = fig.add_subplot(gs[0, w:2 * w])
    for p in plane:
        if len(p["N"]) > 1:
            free = p["R"][-1] >= 0.9
            ax.plot(p["N"], p["R"], "-", lw=0.6, alpha=0.8 if free else 0.25,
                    color="C3" if free else "C0")
    for k in (1, 2, 4):
        ax.axhline(k ** -0.5, color="k", lw=0.5, ls=":")
    ax.set(xscale="log", yscale="log", xlabel="N", ylabel="R",
           title="plane sites: red = R >= 0.9 at the largest N")
    ax = fig.add_subplot(gs[0, 2 * w:3 * w])
    for i, s in enumerate(sites):
        big = max((r for r in runs if (r["mu"], r["nu"]) == s), key=lambda r: r["N"])
        ax.plot(np.array(big["t"]) / 1e3, big["R"], "-", lw=0.8, color=f"C{i}",
                label=f"{s} N={big['N']}")
    for k in (1, 2, 4):
        ax.axhline(k ** -0.5, color="k", lw=0.5, ls=":")
    ax.set(xlabel="t / 1000", ylabel="R (windows)", ylim=(0, 1.3), title="runs: R(t)")
    ax.legend(fontsize=6, loc="center right")
    from grainpipe.freefall import FreeFall

    for i, s in enumerate(sites):
        big = max((r for r in runs if (r["mu"], r["nu"]) == s), key=lambda r: r["N"])
        ax = fig.add_subplot(gs[1, 3 * i:3 * i + 3])
        ff = FreeFall().compute(np.array(big["x"]), np.array(big["v"]), big["L"], G)
        ff.plot(ax)
        if i:
            ax.set_ylabel("")
        ax.set_title(f"{s} N={big['N']} t={big['t_end']:g}\n{ff.shocks} shocks, "
                     f"R late {big['R_late']:.3f}", fontsize=8)
    fig.savefig(out + ".png", dpi=90)
    plt.close(fig)


def regularisation_of(r: dict) -> str:
    """A kept run's regularisation, as a label: the TC duration it ended with, or
    McNamara's law and its V0 (with the TC duration where one was used too)."""
    t_c = r.get("t_c", DEFAULT_TC)  # the first version of the script kept no t_c
    if r.get("mcnamara_v0"):
        return f"McNamara V0 = {r['mcnamara_v0']:g}" + (f", TC {t_c:g}" if t_c else "")
    return f"TC {t_c:g}"


def by_regularisation(args) -> dict:
    """Every run kept in ``runs/`` at ``--sites`` (no computation): the late flow rate
    F = R rho sqrt(g L / 2) against N, grouped by regularisation; the collapses met on
    the way (the run then went on with a longer t_c) are listed with the t_c and time."""
    runs_dir = Path(args.out).parent / "runs"
    sites = set(args.sites)
    rows = []
    for f in sorted(runs_dir.glob("*.json")):
        r = json.loads(f.read_text())
        if (r["mu"], r["nu"]) not in sites:
            continue
        row = {k: r[k] for k in ("mu", "nu", "N", "seed", "t_end")}
        row["collapses"] = [{"t": c["t"], "t_c": DEFAULT_TC if c["t_c"] is None else c["t_c"]}
                            for c in r.get("collapses", [])]
        if r.get("failed"):
            rows.append(row | {"failed": True})
            continue
        L = r["L"]
        late = [sn for sn in r["snapshots"] if sn["t"] > r["t_end"] / 2]
        shocks = [sn["shocks"][1] for sn in late]
        rows.append(row | {
            "regularisation": regularisation_of(r), "R": r["R_late"], "R_err": r["R_late_err"],
            "F": r["R_late"] * RHO * math.sqrt(G * L / 2),
            "F_err": r["R_late_err"] * RHO * math.sqrt(G * L / 2),
            "F_one_shock": math.sqrt(G * RHO * r["N"] / 2),
            "shocks_late": [min(shocks), max(shocks)] if shocks else None,
            "elastic_fraction": (r["elastic_events"] / r["events"]
                                 if "elastic_events" in r else None),
            "wall_s": r.get("wall_s")})
    if not rows:
        asked = ",".join(f"{m}:{n}" for m, n in args.sites)
        print(f"free_fall.py: no kept run at --sites {asked} in {runs_dir}/ (run them "
              "first, with the same --out folder)", file=sys.stderr)
        raise SystemExit(2)
    rows.sort(key=lambda r: (r.get("regularisation", ""), r["N"], r["seed"]))
    return {"rho": RHO, "g": G, "sites": sorted(sites), "shock_gap": GAPS[1], "runs": rows}


def plot_by_regularisation(data: dict, out: str) -> None:
    plt = pyplot()
    sites = data["sites"]
    cols = min(2, len(sites))
    rows_ = -(-len(sites) // cols)
    fig, axs = plt.subplots(rows_, cols, figsize=(7 * cols, 5 * rows_), squeeze=False,
                            layout="constrained")
    for ax in axs.flat[len(sites):]:
        ax.set_visible(False)
    for ax, (mu, nu) in zip(axs.flat, sites, strict=False):
        rows = [r for r in data["runs"] if (r["mu"], r["nu"]) == (mu, nu)]
        labels = sorted({r["regularisation"] for r in rows if not r.get("failed")})
        for i, lab in enumerate(labels):
            rs = sorted((r for r in rows if r.get("regularisation") == lab),
                        key=lambda r: r["N"])
            ax.errorbar([r["N"] for r in rs], [r["F"] for r in rs],
                        [r["F_err"] for r in rs], fmt="o-" if "TC" == lab[:2] else "s--",
                        ms=5, mfc="none", color=f"C{i}", label=lab, capsize=2)
        low = 0.8 * min(r["F"] for r in rows if not r.get("failed"))
        met: dict[int, list[str]] = {}  # N -> the collapses met there, over all runs
        for r in rows:
            for c in r["collapses"]:
                met.setdefault(r["N"], []).append(f"TC {c['t_c']:g}" if c["t_c"]
                                                   else "no TC")
        for N, what in met.items():
            ax.plot(N, low, "x", color="k", ms=7)
            ax.annotate("collapse: " + ", ".join(what), (N, low), fontsize=6,
                        xytext=(-20, 6), textcoords="offset points")
        Ns = np.geomspace(min(r["N"] for r in rows), max(r["N"] for r in rows), 50)
        ax.plot(Ns, np.sqrt(G * RHO * Ns / 2), "k:", lw=1,
                label="one shock: sqrt(g rho N / 2)")
        ax.set(xscale="log", yscale="log", xlabel="N", ylabel="flow rate F (late)",
               title=f"({mu}, {nu}): F against N by regularisation")
        ax.legend(fontsize=7)
    fig.savefig(out + ".png", dpi=90)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sites", default=sites_arg(SITES), type=sites_arg,
                    help="mu:nu,mu:nu,...")
    ap.add_argument("--grains", default=[1000, 4000, 16000], type=grains_arg,
                    help="N,N,...")
    ap.add_argument("--t-end", type=float, default=2e5)
    ap.add_argument("--window", type=float, default=2000.0)
    ap.add_argument("--snap-every", type=float, default=10000.0)
    ap.add_argument("--t-c", type=float, default=None,
                    help="TC duration (natural units; default: the package's)")
    ap.add_argument("--mcnamara", type=float, default=None, metavar="V0",
                    help="McNamara's law on mu instead of the constant, V0 in sqrt(g/rho) "
                         "(give --t-c 0 for no TC model)")
    ap.add_argument("--seeds", type=int, default=1,
                    help="starts per site and N (the first: the plane's seed)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default="data/free-fall/free_fall")
    ap.add_argument("--replot", action="store_true")
    ap.add_argument("--by-regularisation", action="store_true",
                    help="no runs: F against N by regularisation from every run kept at "
                         "--sites (OUT.json, OUT.png)")
    args = ap.parse_args()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    if args.by_regularisation:
        replot_or_run(args, by_regularisation, plot_by_regularisation)
    else:
        replot_or_run(args, run, plot)


if __name__ == "__main__":
    main()
