"""Does the full plane move with the scatter rule's threshold? The atlas's plane measured
again from its store (computing nothing) with the rule that switches a site to several
starts (:func:`grainpipe.atlas.analysis.start_scatter`) at other thresholds ``z``, and
without it (docs/atlas.md, "Near the diagonal one start is not enough").

A single-start ladder is judged to scatter between its starts when the flow rate or N_w
moves by more than ``z`` combined errors from N/4 to N/2 and again, the other way, from
N/2 to N, at sizes the convergence rule accepts (N >= 10 N_w, steady). The atlas uses
the rule's own ``z = 2``. For each ``z`` this reports which sites switch, from which N,
how many sites are asymptotic, and, for every site asymptotic under two thresholds, how
far apart the two values are in combined errors. Sites whose points at another
threshold are not computed yet say so (run the atlas with that threshold to fill them).

Usage::

    python validation/scatter_rule.py [--z 1.5,2,3] [--store data/atlas-full]
                                      [--out data/scatter-rule/scatter_rule] [--replot]

Writes ``OUT.json`` and ``OUT.png``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _study

from grainpipe import __version__
from grainpipe.atlas.modes import MODES
from grainpipe.atlas.run import compute_plane


def run(args) -> dict:
    mode = MODES["full"]
    store = Path(args.store) / "points" / "full" / "plane"
    planes = {}
    for z in [math.inf, *args.z]:
        m = replace(mode, scatter_seeds=0) if math.isinf(z) else mode
        pl = compute_plane(m, store, compute=False, scatter_z=z)["plane"]
        planes[z] = {(p["mu"], p["nu"]): p for p in pl}
    rows = []
    for z, pl in planes.items():
        sw = {s: p["scatter"] for s, p in pl.items() if "scatter" in p}
        rows.append({"z": z, "switched": len(sw),
                     "asymptotic": sum(bool(p["converged"]) for p in pl.values()),
                     "not_computed": sum(p["reason"].startswith("not computed")
                                         for p in pl.values()),
                     "sites": [{"mu": s[0], "nu": s[1], **v} for s, v in sw.items()]})
    flagged = sorted({(s["mu"], s["nu"]) for r in rows for s in r["sites"]})
    values = [{"mu": mu, "nu": nu, "by_z": {str(z): {
        k: planes[z][(mu, nu)].get(k) for k in ("N", "converged", "flow_rate",
                                               "flow_rate_err", "grains_per_wave",
                                               "grains_per_wave_err", "reason",
                                               "seed_spread", "run_err")}
        | {"switched": "scatter" in planes[z][(mu, nu)]} for z in planes}}
        for mu, nu in flagged]
    zs = list(planes)
    pairs = []
    for i, a in enumerate(zs):
        for b in zs[i + 1:]:
            both = [s for s in planes[a] if planes[a][s]["converged"]
                    and planes[b][s]["converged"]]
            d = [(s, _study.apart(planes[a][s], planes[b][s], "flow_rate"),
                  _study.apart(planes[a][s], planes[b][s], "grains_per_wave")) for s in both]
            moved = [(s, f, w) for s, f, w in d
                     if planes[a][s]["flow_rate"] != planes[b][s]["flow_rate"]]
            pairs.append({"z": [a, b], "both_asymptotic": len(both),
                          "different_values": len(moved),
                          "max_flow_rate_apart": max((f for _, f, _ in moved),
                                                     default=0.0),
                          "max_grains_per_wave_apart": max((w for *_, w in moved),
                                                           default=0.0),
                          "moved": [{"mu": s[0], "nu": s[1], "flow_rate_apart": f,
                                     "grains_per_wave_apart": w} for s, f, w in moved]})
    return {"description": "the full plane from its store with the scatter rule at other "
                           "thresholds z (inf: off) (validation/scatter_rule.py)",
            "grainpipe_version": __version__,
            "settings": {"store": str(store), "z": [str(z) for z in zs],
                         "scatter_seeds": mode.scatter_seeds},
            "thresholds": [dict(r, z=str(r["z"])) for r in rows],
            "pairs": [dict(p, z=[str(x) for x in p["z"]]) for p in pairs],
            "values": values}


def plot(data: dict, out: str) -> None:
    plt = _study.pyplot()
    vals = data["values"]
    zs = data["settings"]["z"]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(max(6, 0.45 * len(vals) + 2) + 4, 3.8),
                                  gridspec_kw={"width_ratios": [max(6, 0.45 * len(vals)), 4]})
    width = 0.7 / max(1, len(zs))
    for j, z in enumerate(zs):
        x = np.arange(len(vals)) + (j - (len(zs) - 1) / 2) * width
        for xi, v in zip(x, vals, strict=True):
            p, off = v["by_z"][z], v["by_z"][zs[0]]["flow_rate"]
            if p["flow_rate"] is None or not math.isfinite(p["flow_rate"]) or not off:
                continue
            err = p["flow_rate_err"] if p["flow_rate_err"] is not None else math.nan
            ax.errorbar(xi, 100 * (p["flow_rate"] / off - 1),
                        yerr=100 * err / off if math.isfinite(err) else None,
                        fmt="o" if p["switched"] else "s", color=f"C{j}", ms=4,
                        mfc=f"C{j}" if p["converged"] else "none", capsize=2)
        ax.plot([], [], "o", color=f"C{j}", label=f"z = {z}" if z != "inf" else "rule off")
    ax.plot([], [], "o", color="0.4", mfc="none", label="not asymptotic (last level)")
    ax.plot([], [], "s", color="0.4", label="one start")
    ax.set_xticks(range(len(vals)), [f"({v['mu']}, {v['nu']})" for v in vals],
                  rotation=60, fontsize=7)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_ylabel("flow rate against the rule off (%)" if zs[0] == "inf"
                  else f"flow rate against z = {zs[0]} (%)")
    ax.set_yscale("symlog", linthresh=2)
    ticks = [-30, -10, -3, -1, 0, 1, 3, 10, 30, 100, 300]
    ax.set_yticks(ticks, [f"{t:+d}" if t else "0" for t in ticks])
    ax.set_title("plane sites switched to several starts at some threshold: the flow rate "
                 "reported at each", fontsize=9)
    ax.legend(fontsize=7, ncol=3)
    ref = "2.0" if "2.0" in zs else zs[-1]
    pts = [(v["nu"] - v["mu"], v["by_z"][ref]["seed_spread"] / v["by_z"][ref]["run_err"],
            v["mu"]) for v in vals if v["by_z"][ref]["switched"]
           and v["by_z"][ref].get("run_err") and v["by_z"][ref].get("seed_spread")
           is not None]
    if pts:
        d, r, m = zip(*pts, strict=True)
        sc = ax2.scatter(d, r, c=m, cmap="viridis", vmin=0, vmax=1, s=18)
        fig.colorbar(sc, ax=ax2, label=r"$\mu$")
        ax2.axhspan(*_study.scatter_band(data["settings"]["scatter_seeds"]), color="0.9",
                    zorder=0, label="95 % band if one run's error held")
        ax2.legend(fontsize=7)
    ax2.axhline(1, color="k", lw=0.8, ls="--")
    ax2.set_yscale("log")
    ax2.set_xlabel(r"$\nu - \mu$")
    ax2.set_ylabel("scatter between starts / one run's error")
    ax2.set_title(f"switched sites at z = {ref}, last level", fontsize=9)
    fig.tight_layout()
    fig.savefig(out + ".png", dpi=150)
    plt.close(fig)


def main() -> None:
    args = _study.replay_args(__doc__, [1.5, 2.0, 3.0], "data/scatter-rule/scatter_rule")
    _study.replot_or_run(args, run, plot)
    if not args.replot:
        data = _study.load(args.out)
        for r in data["thresholds"]:
            print(f"z = {r['z']}: {r['switched']} sites switched, {r['asymptotic']} "
                  f"asymptotic, {r['not_computed']} not computed yet")
        for p in data["pairs"]:
            print(f"z = {p['z'][0]} vs {p['z'][1]}: {p['both_asymptotic']} asymptotic "
                  f"under both, {p['different_values']} with different values, at most "
                  f"{p['max_flow_rate_apart']:.2f} (flow rate) and "
                  f"{p['max_grains_per_wave_apart']:.2f} (N_w) combined errors apart")


if __name__ == "__main__":
    main()
