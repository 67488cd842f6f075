"""How long the slow corner takes to coarsen into one shock, against N (issue #17; docs/atlas.md,
"How long the coarsening takes").

In the slow corner a cold start breaks into a lattice of shocks whose shocks merge one by
one until one is left: a free fall through the whole pipe, free-fall ratio
R = -<v> / sqrt(g L / 2) = 1 (1 / sqrt(k) for k equally spaced shocks; docs/atlas.md,
"The slow corner coarsens"). The atlas's thermalization times of these levels double with
N, but they are the detector's doubling windows, not a measurement. This study measures the
time to one shock directly: runs from the plane's starts (validation/free_fall.py's runs:
rho = 100, g = 0.01, the default TC model, the atlas's seeds) to t_end = ``--t-per-grain``
times N, R in ``--points`` windows, and per run

    t_one(threshold) = the end of the last window with R < threshold

(R stays at or above it from there to t_end), censored (> t_end) where the last window is
below it. The thresholds 0.8, 0.9 and 0.95 all lie between the plateaus of two shocks
(R = 0.71) and of one (R = 1), so they give the same time unless a run sits between
plateaus: the result is not the threshold's. Per site and N the median over the starts
(defined while fewer than half are censored), and a power law t_one ~ N^b fitted to the
medians (least squares in log-log; errors from the fit's residuals and, since the starts
scatter by factors of 2-4, from resampling the starts: ``exponent_err_bootstrap``).

Results: ``OUT.json`` (self-describing: every start's R(t) too) and ``OUT.png`` (R
against t / N for every run, and t_one against N with the fits). Runs are kept in
``runs/`` beside OUT and shared with validation/free_fall.py (the same names), so a rerun
computes only what is missing.

Usage::

    python validation/coarsening_time.py [--sites 0.05:0.2,0.1:0.3,0.15:0.35]
        [--grains 500,1000,2000,4000,8000] [--seeds 4] [--t-per-grain 100]
        [--workers 1] [--out data/free-fall/coarsening_time] [--replot]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
from _study import grains_arg, pyplot, replot_or_run, run_all, sites_arg
from free_fall import job, one

from grainpipe.atlas.analysis import fit_power_law
from grainpipe.atlas.modes import RHO, G

THRESHOLDS = (0.8, 0.9, 0.95)


def t_one(t, R, threshold: float) -> float:
    """The end of the last window whose R is below ``threshold`` (0 if none is), or inf if
    the last window is below it (not one shock by the run's end: censored).

    >>> t_one([1.0, 2.0, 3.0, 4.0], [0.5, 0.71, 1.0, 1.0], 0.9)
    2.0
    >>> t_one([1.0, 2.0, 3.0], [0.5, 1.0, 0.71], 0.9)
    inf
    >>> t_one([1.0, 2.0], [1.0, 1.0], 0.9)
    0.0
    """
    R = np.asarray(R, dtype=float)
    below = np.flatnonzero(R < threshold)
    if below.size == 0:
        return 0.0
    if below[-1] == R.size - 1:
        return math.inf
    return float(t[below[-1]])


def censored_median(values: list[float]) -> float:
    """The median of ``values`` where inf marks a censored value (larger than any
    measured): defined while fewer than half are censored, else inf (numpy's median
    orders inf last); nan for no values.

    >>> censored_median([1.0, 3.0, math.inf])
    3.0
    >>> censored_median([1.0, math.inf, math.inf])
    inf
    >>> censored_median([1.0, 2.0, 5.0, math.inf])
    3.5
    """
    return float(np.median(values)) if len(values) else math.nan


def power_law(N, t) -> dict | None:
    """t_one = A N^b fitted to the finite positive medians by the atlas's own least squares
    in log-log (:func:`grainpipe.atlas.analysis.fit_power_law`, unweighted: the error of
    b from the residuals); None under 3 points.

    >>> f = power_law([1000, 2000, 4000, 8000], [3e3, 1.2e4, math.inf, 1.92e5])
    >>> round(f["exponent"], 12), f["exponent_err"] < 1e-9, f["points"], f["range"]
    (2.0, True, 3, [1000.0, 8000.0])
    >>> power_law([1000, 2000], [1.0, 2.0]) is None
    True
    """
    fit = fit_power_law(N, t, law="t_one = A N^b")
    if fit is None:
        return None
    return {k: v for k, v in fit.items() if k not in ("chi2_dof", "holds")} | {
        "exponent": -fit["exponent"]}  # its law is x^-a


def bootstrap_exponent(levels: list[dict], th: str, draws: int = 2000) -> float:
    """The standard deviation of the fitted exponent over ``draws`` resamplings of the
    starts at each N (with replacement; fixed seed): the error the starts' own scatter
    gives the medians, which the residuals of five medians estimate only roughly."""
    rng = np.random.default_rng(0)
    N = [lv["N"] for lv in levels]
    vals = [np.array([st["t_one"][th] for st in lv["starts"]]) for lv in levels]
    b = []
    for _ in range(draws):
        med = [censored_median(list(rng.choice(v, v.size))) for v in vals]
        fit = power_law(N, med)
        if fit:
            b.append(fit["exponent"])
    return float(np.std(b, ddof=1)) if len(b) > 1 else math.nan


def jobs(args) -> list[dict]:
    runs_dir = Path(args.out).parent / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    out = [job(runs_dir, mu, nu, N, k, args.t_per_grain * N, args.t_per_grain * N / args.points,
               args.t_per_grain * N)  # one snapshot, at the end
           for mu, nu in args.sites for N in args.grains
           for k in range(args.seeds)]
    out.sort(key=lambda j: -j["N"])
    return out


def analyse(runs: list[dict]) -> dict:
    """Per site and N: each start's t_one at every threshold and their medians, and per
    site and threshold the power law of the medians against N."""
    sites: dict = {}
    for r in runs:
        if r.get("failed"):
            continue
        key = (r["mu"], r["nu"])
        row = sites.setdefault(key, {}).setdefault(r["N"], {"t_end": r["t_end"],
                                                             "starts": []})
        row["starts"].append({"seed": r["seed"],
                              "t_one": {f"{th:g}": t_one(r["t"], r["R"], th)
                                        for th in THRESHOLDS},
                              "R_end": r["R"][-1],
                              "shocks_end": r["snapshots"][-1]["shocks"][1]
                              if r.get("snapshots") else None,
                              "collapses": len(r.get("collapses") or []),
                              "t": r["t"], "R": r["R"]})
    out = []
    for (mu, nu), by_N in sorted(sites.items()):
        levels = []
        for N, row in sorted(by_N.items()):
            med = {f"{th:g}": censored_median([s["t_one"][f"{th:g}"] for s in row["starts"]])
                   for th in THRESHOLDS}
            levels.append({"N": N, "t_end": row["t_end"], "starts": row["starts"],
                           "median_t_one": med,
                           "fall_time": math.sqrt(2 * N / RHO / G)})
        fits = {f"{th:g}": power_law([lv["N"] for lv in levels],
                                     [lv["median_t_one"][f"{th:g}"] for lv in levels])
                for th in THRESHOLDS}
        for th, fit in fits.items():
            if fit:
                fit["exponent_err_bootstrap"] = bootstrap_exponent(levels, th)
        out.append({"mu": mu, "nu": nu, "levels": levels, "fits": fits})
    return {"sites": out}


def run(args) -> dict:
    runs = run_all(one, jobs(args), args.workers)
    return {"what": "time to one shock (t_one) of cold starts in the slow corner against N",
            "definition": "t_one(threshold): end of the last window with free-fall ratio "
                          "R < threshold (inf: censored, not one shock by t_end); medians "
                          "over starts; fits t_one = A N^b to the medians",
            "rho": RHO, "g": G, "t_c": "the default TC model", "thresholds": list(THRESHOLDS),
            "t_per_grain": args.t_per_grain, "points": args.points, "seeds": args.seeds,
            **analyse(runs)}


def _fmt(t: float) -> str:
    return "> t_end" if math.isinf(t) else f"{t:.3g}"


def plot(data: dict, out: str) -> None:
    plt = pyplot()
    sites = data["sites"]
    fig, axes = plt.subplots(2, max(len(sites), 1), figsize=(4.8 * max(len(sites), 1), 8),
                             layout="constrained", squeeze=False)
    colours = plt.cm.viridis(np.linspace(0, 0.9, 8))
    for j, s in enumerate(sites):
        ax = axes[0, j]
        for c, lv in enumerate(s["levels"]):
            for k, st in enumerate(lv["starts"]):
                ax.plot(np.asarray(st["t"]) / lv["N"], st["R"], color=colours[c % 8], lw=0.8,
                        label=f"N = {lv['N']}" if k == 0 else None)
        for k in (1, 2, 3):
            ax.axhline(1 / math.sqrt(k), color="0.7", lw=0.6, ls=":")
        ax.set_title(f"({s['mu']}, {s['nu']})")
        ax.set_xlabel("t / N")
        ax.set_ylabel("free-fall ratio R")
        ax.legend(fontsize=7)
        ax = axes[1, j]
        N = np.array([lv["N"] for lv in s["levels"]], dtype=float)
        for th, m, col in zip(THRESHOLDS, ("o", "s", "^"), ("C0", "C1", "C2"), strict=True):
            med = np.array([lv["median_t_one"][f"{th:g}"] for lv in s["levels"]])
            ok = np.isfinite(med) & (med > 0)
            fit = s["fits"][f"{th:g}"]
            lab = f"R >= {th:g}" + (f": b = {fit['exponent']:.2f} ± {fit['exponent_err']:.2f}"
                                    f" (bootstrap ± {fit['exponent_err_bootstrap']:.2f})"
                                    if fit else "")
            ax.plot(N[ok], med[ok], m, mfc="none", color=col, label=lab)
            for lv in s["levels"]:
                vals = [st["t_one"][f"{th:g}"] for st in lv["starts"]]
                fin = [v for v in vals if math.isfinite(v) and v > 0]
                ax.plot([lv["N"]] * len(fin), fin, ".", color="0.6", ms=3)
            if fit:
                xs = np.array(fit["range"])
                ax.plot(xs, fit["prefactor"] * xs ** fit["exponent"], lw=0.8, color=col)
        ax.plot(N, [lv["t_end"] for lv in s["levels"]], "k--", lw=0.6, label="t_end")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(plt.NullFormatter())
        ax.set_xlabel("N")
        ax.set_ylabel("t_one (median over starts; grey: each start)")
        ax.legend(fontsize=7)
    fig.suptitle("Time to one shock in the slow corner\n(rho = 100, g = 0.01, TC model)")
    fig.savefig(out + ".png", dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sites", default=[(0.05, 0.2), (0.1, 0.3), (0.15, 0.35)],
                    type=sites_arg, help="mu:nu,mu:nu,...")
    ap.add_argument("--grains", default=[500, 1000, 2000, 4000, 8000], type=grains_arg,
                    help="N,N,...")
    ap.add_argument("--seeds", type=int, default=4, help="starts per site and N")
    ap.add_argument("--t-per-grain", type=float, default=100.0,
                    help="t_end = this times N (natural time units)")
    ap.add_argument("--points", type=int, default=200, help="windows of R per run")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default="data/free-fall/coarsening_time")
    ap.add_argument("--replot", action="store_true")
    args = ap.parse_args()
    replot_or_run(args, run, plot)


if __name__ == "__main__":
    main()
