"""Is a lattice of shocks a state or a stage of the coarsening? Tile one shock and watch
(issue #17; docs/atlas.md, "A lattice of shocks, built and watched").

In the slow corner a cold start breaks into shocks that merge until one is left
(validation/coarsening_time.py), but at large N the atlas finds lattices whose flow rate
lasted to its late check. Whether such a lattice is a state (it would then hold its
spacing for ever, and an asymptotic N_w exists) or a slow stage of the coarsening cannot
be told from a cold start, whose shocks differ in size and merge at random times. This
study builds the lattice instead: a one-shock state of n grains (a cold start from the
plane's seed run to ``--t-prep`` times n, kept only if one shock is left in each of its
last three snapshots) is copied k times end to end (:func:`grainpipe.warm.tiled`), the
velocities perturbed by the factor 1 + eps xi, into k equal, equally spaced shocks of n
grains each: free-fall ratio R = 1 / sqrt(k) (R = -<v> / sqrt(g L / 2), 1 for one shock).
That system (N = k n, rho = 100, g = 0.01, the default TC model) runs to ``--t-per-grain``
times N with R in windows of ``--window`` and the shocks counted every ``--snap-every``
(:class:`grainpipe.freefall.FreeFall` at min_gap = 0.002, 0.01 and 0.05 of L).

Per run: t_merge = the time of the first snapshot after the last one with more than one
shock (censored, "> t_end", where the last has more), at each min_gap; the shocks and R
at the end; ``split`` where a snapshot counts more shocks than k (a shock broke up). A
lattice that is a state keeps its k shocks (R stays at 1 / sqrt(k)); one that is not
merges, and a perturbation eps smaller by 1000 only delays it by a few e-folding times
(the lattice is linearly unstable) or not at all. A CollapseError is recorded and the run
started again from the same lattice with the atlas's next longer TC duration.

Results: ``OUT.json`` (self-describing, every run's R(t) and shock counts) and ``OUT.png``.
Runs are kept in ``runs/`` beside OUT (``lattice_*``), so a rerun computes only what is
missing.

Usage::

    python validation/lattice_stability.py [--sites 0.05:0.2,0.1:0.3] [--grains 2000,4000]
        [--copies 2,4,8 | --total 32000] [--eps 1e-3] [--small-eps 1e-6] [--noise 2]
        [--t-per-grain 20] [--t-c T] [--workers 1] [--out data/free-fall/lattice_stability]
        [--replot]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from _study import (
    grains_arg,
    int_list,
    longer_t_c,
    pyplot,
    replot_or_run,
    run_all,
    sites_arg,
    watch,
)

from grainpipe.atlas.analysis import fit_power_law
from grainpipe.atlas.modes import MODES, RHO, G
from grainpipe.files import write_text_atomic
from grainpipe.store import point_seed

GAPS = (0.002, 0.01, 0.05)
SITES = [(0.05, 0.2), (0.1, 0.3), (0.15, 0.35), (0.15, 0.3), (0.2, 0.45)]


def _shocks(sim) -> list[int]:
    from grainpipe.freefall import FreeFall

    x, v = sim.state
    p = sim.params
    return [FreeFall(min_gap=m).compute(x, v, p.L, p.g).shocks for m in GAPS]


def prepare(runs_dir: Path, mu: float, nu: float, n: int, t_prep: float) -> dict:
    """The one-shock state of n grains at (mu, nu): a cold start (the plane's seed) run to
    ``t_prep``, its shocks counted every ``t_prep / 20``; kept in ``runs_dir`` (state and
    counts; ``one_shock`` says whether the last three snapshots had one shock each)."""
    from grainpipe import CollapseError, Params, Simulation

    path = runs_dir / f"lattice_prep_mu{mu}_nu{nu}_N{n}_t{t_prep:g}.npz"
    if path.exists():
        z = np.load(path)
        return {"x": z["x"], "v": z["v"], "t_c": float(z["t_c"]),
                "counts": z["counts"].tolist(), "one_shock": bool(z["one_shock"])}
    t_c = None
    while True:
        p = Params(N=n, mu=mu, nu=nu, rho=RHO, g=G,
                   seed=point_seed(MODES["full"].seed, mu, nu),
                   **({"t_c": t_c} if t_c else {}))
        sim, counts = Simulation(p), []
        try:
            for j in range(20):
                sim.run(t_prep * (j + 1) / 20)
                counts.append(_shocks(sim)[1])
            break
        except CollapseError:
            t_c = longer_t_c(t_c)
            if t_c is None:
                raise
    x, v = sim.state
    one_shock = all(c == 1 for c in counts[-3:])
    part = path.with_name(path.stem + ".part.npz")  # whole or not at all
    np.savez(part, x=x, v=v, t_c=p.t_c, counts=np.array(counts), one_shock=one_shock)
    part.replace(path)
    return {"x": x, "v": v, "t_c": p.t_c, "counts": counts, "one_shock": one_shock}


def one(job: dict) -> dict:
    """One tiled run (:func:`prepare`'s state, k copies), or its kept result."""
    path = Path(job["path"])
    if path.exists():
        return json.loads(path.read_text())
    from grainpipe import CollapseError, Params, Simulation
    from grainpipe.warm import tiled

    mu, nu, n, k = job["mu"], job["nu"], job["n"], job["copies"]
    prep = prepare(Path(job["path"]).parent, mu, nu, n, job["t_prep"])
    head = {key: job.get(key) for key in ("mu", "nu", "n", "copies", "eps", "noise",
                                          "t_end", "window", "snap_every", "t_prep", "t_c")}
    if not prep["one_shock"]:
        out = {**head, "skipped": "no single shock at the end of the preparation",
               "prep_counts": prep["counts"]}
        write_text_atomic(path, json.dumps(out))
        return out
    t_c, collapses = job.get("t_c") or prep["t_c"], []
    t0 = time.perf_counter()
    while True:
        p = Params(N=n, mu=mu, nu=nu, rho=RHO, g=G, t_c=t_c,
                   seed=point_seed(MODES["full"].seed, mu, nu))
        sim = tiled(Simulation.from_state(p, prep["x"], prep["v"]), k,
                    perturbation=job["eps"], seed=1000 + job["noise"])
        N = sim.params.N
        try:
            rec = watch(sim, job["t_end"], job["window"], job["snap_every"],
                        lambda sim: {"shocks": _shocks(sim)},
                        {"t": [], "R": [], "snapshots": [{"t": 0.0, "shocks": _shocks(sim)}]})
            break
        except CollapseError as e:
            collapses.append({"t": e.time, "t_c": t_c})
            t_c = longer_t_c(t_c)
            if t_c is None:
                out = {**head, "failed": True, "collapses": collapses}
                write_text_atomic(path, json.dumps(out))
                return out
    out = {**head, "N": N, "t_c": t_c, "collapses": collapses, "prep_counts": prep["counts"],
           **rec, "events": int(sim.events),
           "wall_s": time.perf_counter() - t0}
    write_text_atomic(path, json.dumps(out))
    return out


def t_merge(snaps: list[dict], gap: int) -> float:
    """The time of the first snapshot after the last one that does not count exactly one
    shock (min_gap ``GAPS[gap]``): one shock from there to t_end, merged at most that
    late; inf where the last snapshot has more, or none (censored; 0 shocks: the release
    points cover more than half the pipe, :class:`grainpipe.freefall.FreeFall`, as in
    the soft lattices of t_c = 1e-6); 0 where every snapshot has one."""
    many = [i for i, s in enumerate(snaps) if s["shocks"][gap] != 1]
    if not many:
        return 0.0
    return math.inf if many[-1] == len(snaps) - 1 else float(snaps[many[-1] + 1]["t"])


def jobs(args) -> list[dict]:
    runs_dir = Path(args.out).parent / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    copies = (lambda n: [args.total // n]) if args.total else (lambda n: args.copies)
    plan = [(mu, nu, n, k, args.eps, s) for mu, nu in args.sites for n in args.grains
            for k in copies(n) for s in range(args.noise)]
    if args.small_eps:
        n0 = min(args.grains)
        plan += [(mu, nu, n0, 4, args.small_eps, 0) for mu, nu in args.sites
                 if 4 in copies(n0)]
    out = []
    tag = "" if args.t_c is None else f"_tc{args.t_c:g}"
    for mu, nu, n, k, eps, s in plan:
        t_end = args.t_per_grain * n * k
        out.append({"mu": mu, "nu": nu, "n": n, "copies": k, "eps": eps, "noise": s,
                    "t_end": t_end, "window": args.window, "snap_every": args.snap_every,
                    "t_prep": args.t_prep * n, "t_c": args.t_c,
                    "path": str(runs_dir / (f"lattice_mu{mu}_nu{nu}_n{n}_k{k}_eps{eps:g}"
                                            f"_s{s}_t{t_end:g}{tag}.json"))})
    out.sort(key=lambda j: -j["n"] * j["copies"])
    return out


def analyse(runs: list[dict]) -> list[dict]:
    rows = []
    for r in runs:
        row = {key: r[key] for key in ("mu", "nu", "n", "copies", "eps", "noise", "t_end")}
        if r.get("skipped") or r.get("failed"):
            rows.append({**row, "skipped": r.get("skipped") or "failed (CollapseError at "
                                                                "every TC duration)"})
            continue
        late = np.asarray(r["R"][len(r["R"]) * 3 // 4:])
        rows.append({**row, "N": r["N"], "t_c": r["t_c"], "collapses": len(r["collapses"]),
                     "t_merge": {f"{g:g}": t_merge(r["snapshots"], i)
                                 for i, g in enumerate(GAPS)},
                     "shocks_start": r["snapshots"][0]["shocks"],
                     "max_shocks": max(sn["shocks"][1] for sn in r["snapshots"]),
                     "split": max(sn["shocks"][1] for sn in r["snapshots"]) > r["copies"],
                     "shocks_end": r["snapshots"][-1]["shocks"],
                     "R_start": r["R"][0], "R_end_quarter": float(late.mean()),
                     "lattice_R": 1 / math.sqrt(r["copies"]), "wall_s": r["wall_s"],
                     "t": r["t"], "R": r["R"],
                     "t_snap": [s["t"] for s in r["snapshots"]],
                     "shocks": [s["shocks"][1] for s in r["snapshots"]]})
    return rows


def run(args) -> dict:
    rows = analyse(run_all(one, jobs(args), args.workers))
    done = [r for r in rows if "t_merge" in r]
    return {"what": "k copies of a one-shock state of n grains placed end to end (a lattice "
                    "of k equal shocks), perturbed by 1 + eps xi, run on: does the lattice "
                    "hold or merge into one shock?",
            "definition": "t_merge: the first snapshot after the last one with more than "
                          "one shock (FreeFall at each min_gap; inf: censored); R: free-fall "
                          "ratio "
                          "in windows (1 / sqrt(k) for k equal shocks)",
            "rho": RHO, "g": G,
            "t_c": (f"{args.t_c:g} in the tiled runs" if args.t_c else "the default TC model")
            + " (longer after a collapse: each run's t_c)",
            "min_gaps": list(GAPS), "t_per_grain": args.t_per_grain, "t_prep_per_grain":
            args.t_prep, "runs": rows,
            "summary": {"runs": len(rows), "measured": len(done),
                        "merged": sum(math.isfinite(r["t_merge"]["0.01"]) for r in done),
                        "held": sum(math.isinf(r["t_merge"]["0.01"]) for r in done),
                        "split": sum(r["split"] for r in done),
                        "skipped": len(rows) - len(done)}}


def plot(data: dict, out: str) -> None:
    plt = pyplot()
    rows = [r for r in data["runs"] if "t_merge" in r]
    sites = sorted({(r["mu"], r["nu"]) for r in rows})
    fig, axes = plt.subplots(2, max(len(sites), 1), figsize=(4.2 * max(len(sites), 1), 7.5),
                             layout="constrained", squeeze=False)
    ks = sorted({r["copies"] for r in rows})
    colour = {k: plt.cm.viridis(i / max(len(ks) - 1, 1) * 0.9) for i, k in enumerate(ks)}
    eps = max((r["eps"] for r in rows), default=0.0)  # the study's; smaller: --small-eps
    for j, site in enumerate(sites):
        mine = [r for r in rows if (r["mu"], r["nu"]) == site]
        n0 = min(x["n"] for x in mine)
        ax = axes[0, j]
        for r in mine:
            ls = "-" if r["n"] == n0 else "--"
            lw = 0.5 if r["eps"] < eps else 0.9
            ax.plot(np.asarray(r["t"]) / r["N"], r["R"], ls, color=colour[r["copies"]],
                    lw=lw)
        for k in ks:
            ax.axhline(1 / math.sqrt(k), color=colour[k], lw=0.6, ls=":")
            ax.plot([], [], color=colour[k], label=f"k = {k} (dotted: 1/sqrt(k))")
        ax.plot([], [], "k-", label=f"n = {n0}")
        ax.plot([], [], "k--", label="larger n")
        ax.set_ylim(0, 1.5)
        ax.set_xlabel("t / N")
        ax.set_ylabel("free-fall ratio R")
        ax.set_title(f"({site[0]}, {site[1]}): k shocks of n grains")
        ax.legend(fontsize=6)
        ax = axes[1, j]
        if len({r["N"] for r in mine}) == 1:  # one N from several lattices: where they end
            kk = np.array(sorted({r["copies"] for r in mine}), dtype=float)
            ax.plot(kk, 1 / np.sqrt(kk), "k:", lw=0.7, label="1/sqrt(k): the lattice kept")
            for r in mine:
                ax.plot(r["copies"], r["R_end_quarter"], "o", color=colour[r["copies"]])
                ax.annotate(f"t_c {r['t_c']:g}", (r["copies"], r["R_end_quarter"]),
                            xytext=(4, 4), textcoords="offset points", fontsize=6)
            ax.plot([], [], "ko", label="R over the last quarter of the run")
            ax.set_xscale("log", base=2)
            ax.set_ylim(0, 1.2)
            ax.set_xlabel(f"k shocks at the start (N = {mine[0]['N']})")
            ax.set_ylabel("free-fall ratio R at the end")
            ax.legend(fontsize=6)
            continue
        for r in mine:
            tm = r["t_merge"]["0.01"]
            y = r["t_end"] * 1.5 if math.isinf(tm) else max(tm, 1.0)
            ax.plot(r["N"], y, "^" if math.isinf(tm) else ("o" if r["n"] == n0 else "s"),
                    color=colour[r["copies"]],
                    mfc="none" if r["eps"] < eps else colour[r["copies"]], ms=5)
        Ns = sorted({r["N"] for r in mine})
        ax.plot(Ns, [data["t_per_grain"] * N for N in Ns], "k:", lw=0.7, label="t_end")
        ax.plot([], [], "ko", label="n smallest")
        ax.plot([], [], "ks", label="larger n")
        ax.plot([], [], "ko", mfc="none", label="small eps")
        ax.plot([], [], "k^", label="held to t_end")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("N = k n")
        ax.set_ylabel("t_merge (to one shock)")
        ax.legend(fontsize=6)
    fig.suptitle("Lattices of k equal shocks, tiled from one shock and perturbed "
                 "(rho = 100, g = 0.01, TC model)")
    fig.savefig(out + ".png", dpi=110)
    plt.close(fig)


def settled(r: dict, blocks: int = 10) -> dict:
    """A kept run's flow rate after t = N / 4: F = R sqrt(g rho N / 2) (R = 1: one shock)
    over those windows, its error from ``blocks`` consecutive blocks of them (the
    windows are correlated; the blocks, a few N / 40 long, much less), the two halves'
    means (a drift shows as a gap between them), and the min_gap = 0.01 L shock count
    at the end."""
    t, R = np.asarray(r["t"]), np.asarray(r["R"])
    one_shock = math.sqrt(G * RHO * r["N"] / 2)
    F = R[t > r["N"] / 4] * one_shock
    means = np.array([b.mean() for b in np.array_split(F, blocks)])
    half = F.size // 2
    return {"F": float(F.mean()), "F_err": float(means.std(ddof=1) / math.sqrt(blocks)),
            "F_halves": [float(F[:half].mean()), float(F[half:].mean())],
            "F_one_shock": one_shock, "shocks_end": r["snapshots"][-1]["shocks"][1]}


def by_t_c(args) -> dict:
    """Every tiled run of at least ``--min-total`` grains kept in ``runs/`` at ``--sites``
    (no computation): its settled flow rate (:func:`settled`) against the TC duration it
    ran with, and whether it ended in one shock (merged: F is then the free fall's,
    sqrt(g rho N / 2)) or a lattice. Per site, N and t_c, the mean over the lattices
    that did not merge and their spread."""
    runs_dir = Path(args.out).parent / "runs"
    sites = set(args.sites)
    rows = []
    for f in sorted(runs_dir.glob("lattice_mu*.json")):
        r = json.loads(f.read_text())
        if (r["mu"], r["nu"]) not in sites or "R" not in r or r["N"] < args.min_total:
            continue
        rows.append({**{k: r[k] for k in ("mu", "nu", "n", "copies", "eps", "noise", "N",
                                          "t_c")},
                     "t_end_per_grain": r["t_end"] / r["N"],
                     "collapsed_at": [c["t_c"] for c in r["collapses"]],
                     "merged": math.isfinite(t_merge(r["snapshots"], 1)),
                     "no_shock_snapshots": sum(sn["shocks"][1] == 0 for sn in r["snapshots"]),
                     **settled(r),
                     "file": f.name})
    if not rows:
        asked = ",".join(f"{m}:{n}" for m, n in args.sites)
        print(f"lattice_stability.py: no kept run at --sites {asked} in {runs_dir}/ (run "
              "them first, with the same --out folder)", file=sys.stderr)
        raise SystemExit(2)
    # a run that collapsed and went on at a longer t_c is the same run as the one asked
    # for at that t_c from the start: keep one of each
    seen, unique = set(), []
    for r in rows:
        key = (r["mu"], r["nu"], r["n"], r["copies"], r["eps"], r["noise"], r["t_c"],
               r["t_end_per_grain"], round(r["F"], 9))
        if key not in seen:
            seen.add(key)
            unique.append(r)
    groups: dict[tuple, list[dict]] = {}
    for r in unique:
        if not r["merged"] and r["t_end_per_grain"] >= 20:
            groups.setdefault((r["mu"], r["nu"], r["N"], r["t_c"]), []).append(r)
    summary = []
    for (mu, nu, N, t_c), rs in sorted(groups.items()):
        F = np.array([r["F"] for r in rs])
        within = math.sqrt(np.mean([r["F_err"] ** 2 for r in rs]) / len(rs))
        between = float(F.std(ddof=1) / math.sqrt(len(rs))) if len(rs) > 1 else 0.0
        summary.append({"mu": mu, "nu": nu, "N": N, "t_c": t_c, "lattices": len(rs),
                        "F_mean": float(F.mean()), "F_err": max(within, between),
                        "F_spread": float(F.std(ddof=1)) if len(rs) > 1 else None,
                        "grains_per_shock": float(2 * F.mean() ** 2 / (G * RHO))})
    fits = []
    for mu, nu, N in sorted({(g["mu"], g["nu"], g["N"]) for g in summary}):
        gs = [g for g in summary if (g["mu"], g["nu"], g["N"]) == (mu, nu, N)]
        fit = fit_power_law([g["t_c"] for g in gs], [g["F_mean"] for g in gs],
                            [g["F_err"] for g in gs], law="F = A t_c^-a")
        if fit:
            fits.append({"mu": mu, "nu": nu, "N": N, **fit})
    return {"what": "the settled flow rate of tiled lattices of shocks against the TC "
                    "duration they ran with",
            "definition": "F = R sqrt(g rho N / 2) over the windows after t = N / 4, error "
                          "from 10 blocks; merged: one shock at the end (min_gap 0.01 L); "
                          "lattices: the mean over the runs to t >= 20 N that did not "
                          "merge, its error the larger of their spread's and their "
                          "block errors' (over sqrt(runs)); grains_per_shock = N R^2 = "
                          "2 F^2 / (g rho), the shock size of a lattice of equal shocks "
                          "with that F; fits: F = A t_c^-a by weighted least squares in "
                          "log (grainpipe.atlas.analysis.fit_power_law), per site and N "
                          "with 3 t_c or more",
            "rho": RHO, "g": G, "sites": sorted(sites), "min_total": args.min_total,
            "runs": unique,
            "lattices": summary, "fits": fits}


def plot_by_t_c(data: dict, out: str) -> None:
    plt = pyplot()
    sites = data["sites"]
    fig, axes = plt.subplots(1, len(sites), figsize=(4.4 * len(sites), 4.2),
                             layout="constrained", squeeze=False, sharex=True)
    Ns = sorted({r["N"] for r in data["runs"]})
    colour = {N: plt.cm.plasma(i / max(len(Ns) - 1, 1) * 0.85) for i, N in enumerate(Ns)}
    for ax, (mu, nu) in zip(axes[0], sites, strict=True):
        mine = [r for r in data["runs"] if (r["mu"], r["nu"]) == (mu, nu)]
        for N in sorted({r["N"] for r in mine}):
            rs = [r for r in mine if r["N"] == N]
            tcs = np.array([r["t_c"] for r in rs]) * np.exp(
                0.08 * (np.arange(len(rs)) - (len(rs) - 1) / 2) / max(len(rs), 1))
            for x, r in zip(tcs, rs, strict=True):
                ax.errorbar(x, r["F"], r["F_err"], fmt="s" if r["merged"] else "o",
                            ms=4, color=colour[N], mfc="none" if r["merged"] else colour[N],
                            capsize=2, lw=0.8)
            ax.axhline(math.sqrt(G * RHO * N / 2), color=colour[N], ls=":", lw=0.7)
            ax.plot([], [], "o", color=colour[N], label=f"N = {N}")
        lat = [g for g in data["lattices"] if (g["mu"], g["nu"]) == (mu, nu)]
        for N in sorted({g["N"] for g in lat}):
            gs = sorted((g for g in lat if g["N"] == N), key=lambda g: g["t_c"])
            ax.plot([g["t_c"] for g in gs], [g["F_mean"] for g in gs], "-",
                    color=colour[N], lw=0.8)
        for fit in (f for f in data.get("fits", []) if (f["mu"], f["nu"]) == (mu, nu)):
            x = np.geomspace(*fit["range"], 20)
            ax.plot(x, fit["prefactor"] * x ** -fit["exponent"], "--", color=colour[fit["N"]],
                    lw=1.2, label=f"N = {fit['N']}: F ~ t_c^-a, a = {fit['exponent']:.3f} "
                                  f"± {fit['exponent_err']:.3f} (chi2/dof "
                                  f"{fit['chi2_dof']:.2g}"
                                  + ("" if fit["holds"] else ": not one power law") + ")")
        ax.plot([], [], "ks", mfc="none", label="merged into one shock")
        ax.plot([], [], "k:", label="one shock, sqrt(g rho N / 2)")
        ax.set(xscale="log", yscale="log", xlabel="TC duration t_c (natural units)",
               ylabel="settled flow rate F (t > N / 4)", title=f"({mu}, {nu})")
        ax.legend(fontsize=6, loc="lower left")
    fig.suptitle("Tiled lattices of shocks: the flow rate they settle at against t_c "
                 "(lines: mean of the lattices that held)")
    fig.savefig(out + ".png", dpi=110)
    plt.close(fig)


def _copies(text: str) -> list[int]:
    return int_list(text, 1, "k")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sites", default=SITES, type=sites_arg, help="mu:nu,mu:nu,...")
    ap.add_argument("--grains", default=[2000, 4000], type=grains_arg,
                    help="n, the grains of the one shock tiled: n,n,...")
    ap.add_argument("--copies", default=[2, 4, 8], type=_copies, help="k,k,...")
    ap.add_argument("--total", type=int, default=None,
                    help="instead of --copies: one system of this many grains from shocks "
                         "of each n (k = total / n; every n must divide it)")
    ap.add_argument("--eps", type=float, default=1e-3, help="the velocity perturbation")
    ap.add_argument("--small-eps", type=float, default=1e-6,
                    help="also k = 4 at the smallest n with this perturbation (0: not)")
    ap.add_argument("--noise", type=int, default=2, help="perturbations per lattice")
    ap.add_argument("--t-prep", type=float, default=50.0,
                    help="the one-shock state's cold start runs to this times n")
    ap.add_argument("--t-per-grain", type=float, default=20.0,
                    help="t_end = this times N = k n")
    ap.add_argument("--t-c", type=float, default=None,
                    help="the tiled runs' TC duration (default: the preparation's, the "
                         "default TC model unless it collapsed)")
    ap.add_argument("--window", type=float, default=1000.0)
    ap.add_argument("--snap-every", type=float, default=5000.0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default="data/free-fall/lattice_stability")
    ap.add_argument("--replot", action="store_true", help="redraw OUT.png from OUT.json")
    ap.add_argument("--by-t-c", action="store_true",
                    help="no runs: the settled flow rate against t_c of every tiled run "
                         "kept at --sites (OUT.json, OUT.png)")
    ap.add_argument("--min-total", type=int, default=16000,
                    help="with --by-t-c: only systems of at least this many grains")
    args = ap.parse_args()
    for name in ("eps", "t_prep", "t_per_grain", "window", "snap_every"):
        val = getattr(args, name)
        if not (math.isfinite(val) and val > 0):
            ap.error(f"--{name.replace('_', '-')} must be a positive number, got {val!r}")
    if args.t_c is not None and not (math.isfinite(args.t_c) and args.t_c > 0):
        ap.error(f"--t-c must be a positive number, got {args.t_c!r}")
    if not (math.isfinite(args.small_eps) and args.small_eps >= 0):
        ap.error(f"--small-eps must be >= 0, got {args.small_eps!r}")
    if args.total is not None and (args.total < 2 or any(args.total % n or args.total == n
                                                          for n in args.grains)):
        ap.error(f"--total must be a multiple (at least twice) of every n in --grains, got "
                 f"{args.total} for {','.join(map(str, args.grains))}")
    if args.noise < 1:
        ap.error(f"--noise must be at least 1, got {args.noise}")
    if args.by_t_c:
        replot_or_run(args, by_t_c, plot_by_t_c)
    else:
        replot_or_run(args, run, plot)


if __name__ == "__main__":
    main()
