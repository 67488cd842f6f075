"""Does the out-of-reach rule end only ladders that could not have converged? The atlas's
ladders (plane and cuts, from ``atlas.json``) replayed level by level with
:func:`grainpipe.atlas.analysis.out_of_reach` for other numbers of levels in a row
(``--levels``; the atlas uses :data:`grainpipe.atlas.analysis.REACH_LEVELS`, 3) whose
N_w must lie above N_max / 10, and other N_max (docs/atlas.md, "Asymptotic").

A ladder the rule ends at some N is checked against what its stored levels did after
that N (they were computed before the rule existed): an end is *wrong* where a later
level passed the convergence rule or had N_w at or below N_max / 10 (it could still have
converged). The figure shows N_w against N for every ladder the rule ends at any setting,
with N_max / 10 and N / 10 (where N = 10 N_w).

Usage::

    python validation/reach_rule.py [--levels 1,2,3,4] [--n-max 131072,262144]
                                    [--store data/atlas-full] [--out data/reach-rule/reach_rule]

Writes ``OUT.json`` and ``OUT.png``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from grainpipe import __version__
from grainpipe.atlas import analysis as A


def _ints(text: str) -> list[int]:
    try:
        vals = [int(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if not vals or any(v < 1 for v in vals):
        raise argparse.ArgumentTypeError(
            f"{text!r}: give positive whole numbers separated by ',', e.g. '2,3'")
    return vals


def _nw(level: dict) -> float:
    try:
        return float(level.get("grains_per_wave"))
    except (TypeError, ValueError):
        return math.nan


def ladders(store: Path) -> dict[tuple[float, float], dict]:
    """Each site's stored ladder (``levels``: ``grains``, ``grains_per_wave``), whether it
    converged and at which N, from ``store/atlas.json`` (the plane and the cuts)."""
    doc = json.loads((store / "atlas.json").read_text())
    pts = doc["plane"] + [p for c in doc["cuts"] for p in c["points"]]
    out = {}
    for p in pts:
        lv = [{"grains": int(x["N"]), "grains_per_wave": _nw(x)} for x in p.get("levels") or []]
        site = (p["mu"], p["nu"])
        if site not in out or len(lv) > len(out[site]["levels"]):
            out[site] = {"levels": lv, "converged": bool(p["converged"]), "N": p["N"]}
    return out


def replay(sites: dict, n_levels: int, N_max: int) -> list[dict]:
    """Where the rule with ``n_levels`` and ``N_max`` ends each ladder, and whether the
    end is wrong (above)."""
    ends = []
    for site, s in sorted(sites.items()):
        lv = s["levels"]
        for i in range(2, len(lv) + 1):
            far = A.out_of_reach(lv[:i], N_max, n_levels)
            if far is None:
                continue
            later = lv[i:]
            could = [x["grains"] for x in later if x["grains_per_wave"] * A.WAVES_PER_SYSTEM
                     <= N_max]
            conv_later = s["converged"] and s["N"] > lv[i - 1]["grains"]
            ends.append({"mu": site[0], "nu": site[1], "N": lv[i - 1]["grains"], **far,
                         "later_levels": [x["grains"] for x in later],
                         "later_below": could, "converged_later": conv_later,
                         "wrong": bool(could or conv_later)})
            break
    return ends


def plot(sites: dict, result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = sorted({(e["mu"], e["nu"]) for r in result["runs"] for e in r["ends"]})
    fig, ax = plt.subplots(figsize=(10.0, 5.0))
    marks = dict(zip(sorted({r["levels"] for r in result["runs"]}), "v^os*D", strict=False))
    for k, site in enumerate(shown):
        lv = sites[site]["levels"]
        N = [x["grains"] for x in lv if math.isfinite(x["grains_per_wave"])]
        nw = [x["grains_per_wave"] for x in lv if math.isfinite(x["grains_per_wave"])]
        line, = ax.loglog(N, nw, "-", color=f"C{k}", label=f"({site[0]:g}, {site[1]:g})"
                          + (" asymptotic" if sites[site]["converged"] else ""))
        for r in result["runs"]:
            if r["N_max"] != result["N_max"][0]:
                continue
            for e in r["ends"]:
                if (e["mu"], e["nu"]) == site:
                    ax.plot(e["N"] * 1.1 ** (r["levels"] - 1),
                            next(x["grains_per_wave"] for x in lv if x["grains"] == e["N"]),
                            marks[r["levels"]], color=line.get_color(), ms=8,
                            mfc="none" if e["wrong"] else line.get_color())
    nm = result["N_max"][0]
    ax.axhline(nm / A.WAVES_PER_SYSTEM, color="k", ls="--", lw=1,
               label=f"N_max / 10 (N_max = {nm})")
    xs = [min(x["grains"] for s in shown for x in sites[s]["levels"]), nm]
    ax.loglog(xs, [x / A.WAVES_PER_SYSTEM for x in xs], ":", color="grey", label="N = 10 N_w")
    for n, m in marks.items():
        ax.plot([], [], m, color="k", mfc="none",
                label=f"ended, {n} level{'s' if n > 1 else ''} in a row (hollow: wrongly)")
    ax.set_xlabel("N (grains)")
    ax.set_ylabel("N_w (grains per wave)")
    ax.set_title("Where the out-of-reach rule would end a ladder (stored ladders;\n"
                 "markers at the N where it ends, shifted right by the levels in a row)",
                 fontsize=10)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--levels", type=_ints, default=[1, 2, 3, 4],
                    help="levels in a row above N_max / 10, e.g. 1,2,3,4 (default)")
    ap.add_argument("--n-max", type=_ints, default=[131072, 262144],
                    help="N_max values, e.g. 131072,262144 (default)")
    ap.add_argument("--store", default="data/atlas-full",
                    help="the atlas's output directory (default data/atlas-full)")
    ap.add_argument("--out", default="data/reach-rule/reach_rule")
    args = ap.parse_args()
    store = Path(args.store)
    if not (store / "atlas.json").is_file():
        ap.exit(2, f"reach_rule.py: --store {store}: no atlas.json there (run "
                   f"grainpipe atlas --full --out {store} --stored-only first)\n")
    sites = ladders(store)
    runs = [{"levels": n, "N_max": nm, "ends": replay(sites, n, nm)}
            for nm in args.n_max for n in args.levels]
    result = {"grainpipe_version": __version__, "atlas_levels": A.REACH_LEVELS,
              "sites": len(sites), "N_max": args.n_max, "runs": runs,
              "what": "each ladder of the store replayed with the out-of-reach rule; an end "
                      "is wrong where a later stored level converged or had N_w <= N_max/10"}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(result, indent=1))
    plot(sites, result, out.with_suffix(".png"))
    print(f"{len(sites)} ladders (plane and cuts) from {store / 'atlas.json'}")
    for r in runs:
        wrong = [e for e in r["ends"] if e["wrong"]]
        print(f"N_max = {r['N_max']}, {r['levels']} level(s) in a row: ends "
              f"{len(r['ends'])} ladder(s), {len(wrong)} wrongly: "
              + (", ".join(f"({e['mu']:g}, {e['nu']:g}) at N = {e['N']}"
                           + (" [wrong]" if e["wrong"] else "") for e in r["ends"]) or "none"))
    print(f"wrote {out.with_suffix('.json')} and {out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
