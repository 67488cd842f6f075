"""Do the error bars of one run hold near the diagonal? The scatter of the flow rate and
N_w between starts against each run's own error, by the distance nu - mu above the
diagonal (docs/atlas.md, "Near the diagonal one start is not enough").

The full atlas's plane leaves sites 0.05-0.1 above the diagonal unconverged although
they are far from the slow corner: along its N-doubling ladder their flow rate moves by
1-10 % between levels, with errors of 0.1-0.3 % (at (0.8, 0.85): 6.30, 6.19, 6.82, 6.47,
6.39 at N = 500 ... 8000). Each level is another start (the seed is part of the point),
so the rule "unchanged within 2 combined errors between N/2 and N" compares starts. This
study measures, at one N, ``--seeds`` starts of each site with the atlas's own point
(:func:`grainpipe.atlas.points.atlas_point` with the full mode's window, thermalization
budget and error target), and reports for the flow rate and N_w the standard deviation
between starts against the median error of one run, and the spread in units of that
error. Where the ratio is about 1 a run's error bar is the whole uncertainty; where it
is large, the start (or a correlation time longer than the window) sets the value.

Usage::

    python validation/near_diagonal.py [--grains 2000] [--seeds 4] [--t-run 2000]
                                       [--sites "0.3,0.85;0.65,0.75"] [--workers 2]
                                       [--out data/near-diagonal/near_diagonal]

Writes ``OUT.json`` (every run, with its settings) and ``OUT.png``.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _study

from grainpipe import __version__
from grainpipe.atlas.modes import MODES
from grainpipe.atlas.points import atlas_point

#: (mu, nu): three distances above the diagonal at mu = 0.5 and 0.8, the plane's
#: unconverged (0.65, 0.75) and (0.9, 0.95), and the paper's Fig. 2 point (0.3, 0.85)
SITES = [(0.5, 0.55), (0.5, 0.6), (0.5, 0.7), (0.5, 0.85), (0.8, 0.85), (0.8, 0.9),
         (0.8, 0.95), (0.65, 0.75), (0.9, 0.95), (0.3, 0.85)]
KEYS = ("flow_rate", "flow_rate_err", "grains_per_wave", "grains_per_wave_err", "t_therm",
        "steady", "windows", "n_waves")


def _sites(text: str) -> list[tuple[float, float]]:
    """``--sites``: ``MU,NU;MU,NU;...``, each in [0, 1]."""
    import argparse

    try:
        sites = [tuple(float(v) for v in s.split(",")) for s in text.split(";")]
    except ValueError:
        sites = []
    if not sites or any(len(s) != 2 or not all(0 <= v <= 1 for v in s) for s in sites):
        raise argparse.ArgumentTypeError(
            f"{text!r}: give MU,NU pairs in [0, 1] separated by ';', e.g. '0.3,0.85;0.65,0.75'")
    return sites


def one(job: tuple) -> dict:
    mu, nu, N, seed, t_run = job
    mode = MODES["full"]
    t0 = time.perf_counter()
    r = atlas_point(mu, nu, N, t_run=t_run, t_therm_max=mode.t_therm_max,
                    target_rel_err=mode.target_rel_err, seed=seed)
    return {"mu": mu, "nu": nu, "N": N, "seed": seed,
            **{k: r.get(k) for k in KEYS}, "wall_s": time.perf_counter() - t0}


def summarise(runs: list[dict]) -> list[dict]:
    """Per site: the spread between starts (steady runs only) against one run's error."""
    out = []
    for mu, nu in dict.fromkeys((r["mu"], r["nu"]) for r in runs):
        rs = [r for r in runs if (r["mu"], r["nu"]) == (mu, nu) and r["steady"]]
        row = {"mu": mu, "nu": nu, "distance": round(nu - mu, 6), "starts": len(rs),
               "not_steady": sum((r["mu"], r["nu"]) == (mu, nu) and not r["steady"]
                                 for r in runs)}
        for key in ("flow_rate", "grains_per_wave"):
            ok = [r for r in rs if r[key] is not None and math.isfinite(r[key])]
            v = np.array([r[key] for r in ok], float)  # (N_w is inf without waves)
            e = np.array([r[key + "_err"] if r[key + "_err"] is not None else math.nan
                          for r in ok], float)
            sd = float(v.std(ddof=1)) if v.size > 1 else math.nan
            err = float(np.nanmedian(e)) if np.isfinite(e).any() else math.nan
            row[key] = {"mean": float(v.mean()) if v.size else math.nan, "scatter": sd,
                        "median_run_err": err,
                        "ratio": sd / err if err > 0 else math.nan}
        out.append(row)
    return out


def run(args) -> dict:
    sites = args.sites or SITES
    jobs = [(mu, nu, args.grains, s, args.t_run) for mu, nu in sites
            for s in range(1, args.seeds + 1)]
    runs = _study.run_all(one, jobs, args.workers)
    mode = MODES["full"]
    return {"description": "scatter of the flow rate and N_w between starts against one "
                           "run's own error, near the diagonal (validation/near_diagonal.py)",
            "grainpipe_version": __version__,
            "settings": {"grains": args.grains, "seeds": list(range(1, args.seeds + 1)),
                         "rho": 100.0, "t_c": 1e-9, "t_run": args.t_run,
                         "t_therm_max": mode.t_therm_max,
                         "target_rel_err": mode.target_rel_err,
                         "point": "grainpipe.atlas.points.atlas_point (the paper's start)"},
            "runs": runs, "sites": summarise(runs)}


def plot(data: dict, out: str) -> None:
    plt = _study.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.4))
    for ax, key, name in ((axes[0], "flow_rate", "flow rate"),
                          (axes[1], "grains_per_wave", "$N_w$")):
        for mu, marker in ((0.5, "o"), (0.8, "s"), (None, "^")):
            rows = [s for s in data["sites"] if (s["mu"] == mu if mu is not None
                                                 else s["mu"] not in (0.5, 0.8))]
            if not rows:
                continue
            ax.plot([s["distance"] for s in rows], [s[key]["ratio"] for s in rows], marker,
                    ls="-" if mu is not None else "none", mfc="none",
                    label=f"mu = {mu}" if mu is not None else "others")
            if mu is None:
                for s in rows:
                    ax.annotate(f"({s['mu']}, {s['nu']})", (s["distance"], s[key]["ratio"]),
                                fontsize=6, xytext=(3, 3), textcoords="offset points")
        ax.axhline(1, color="k", lw=0.8, ls="--")
        ax.axhspan(*_study.scatter_band(len(data["settings"]["seeds"])), color="0.9",
                   zorder=0, label="95 % band if the errors hold")
        ax.set_yscale("log")
        ax.set_xlabel(r"$\nu - \mu$")
        ax.set_title(name, fontsize=9)
        ax.set_ylabel("scatter between starts\n/ one run's error")
        ax.legend(fontsize=7)
    n = data["settings"]["grains"]
    fig.suptitle(f"near the diagonal, N = {n}, {len(data['settings']['seeds'])} starts each",
                 fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    fig.savefig(out + ".png", dpi=150)
    plt.close(fig)


def main() -> None:
    ap = _study.parser(__doc__, "data/near-diagonal/near_diagonal", seeds=4, grains=2000,
                       t_run=MODES["full"].t_run)
    ap.add_argument("--sites", type=_sites,
                    help="MU,NU;MU,NU;... instead of the default ten")
    args = ap.parse_args()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    _study.replot_or_run(args, run, plot)
    if not args.replot:
        for s in _study.load(args.out)["sites"]:
            f, w = s["flow_rate"], s["grains_per_wave"]
            print(f"({s['mu']}, {s['nu']}): F {f['mean']:.3f}, scatter {f['scatter']:.4f} "
                  f"= {f['ratio']:.1f} run errors; N_w {w['mean']:.1f}, scatter "
                  f"{w['scatter']:.2f} = {w['ratio']:.1f} run errors "
                  f"({s['starts']} steady starts, {s['not_steady']} not)")


if __name__ == "__main__":
    main()
