"""The slow corner's lattices coarsen: runs of ``validation/free_fall.py`` to a late
``--t-end`` (1e6 here), read back, no computation (issue #17; docs/atlas.md, "The slow
corner coarsens into one shock").

For each kept run of ``data/free-fall/runs/`` that reached ``--t-end`` (and, dashed, the
full atlas's late checks of its last levels to the same time: R only): the free-fall
ratio R = -<v> / sqrt(g L / 2) in its windows, the number of shocks at each snapshot
(:class:`grainpipe.freefall.FreeFall`, min_gap 0.01 L, the middle of the three gaps the
runs record; the others are kept in the JSON), and R at the atlas's budgets (t = 2e5, the
full mode's first thermalization budget, and 8e5, its longer one) against R at the end.
R = 1 is one shock per system (every grain falls from rest through the whole pipe),
1 / sqrt(k) for k equally spaced ones. A state whose shocks merge one by one is a
transient, however flat R is between two mergers.

Results: ``OUT.json`` (per run: site, N, t_c, R at 2e5, 8e5 and the end, the shock counts
over time, the first time with one shock) and ``OUT.png`` (R(t) with the 1 / sqrt(k)
levels, and the shock count against t).

Usage::

    python validation/coarsening.py [--t-end 1e6] [--out data/free-fall/coarsening]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from _study import pyplot

from grainpipe.files import write_text_atomic

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "data" / "free-fall" / "runs"
#: the full atlas's late checks (its last levels' runs to t = 1e6: flow rates, no shocks)
LATE = [ROOT / "data" / "atlas-full" / "points" / "full" / part / "late"
        for part in ("plane", "cuts")]
GAP = 1  # index of min_gap = 0.01 L among the runs' three


def summarise(run: dict) -> dict:
    """One run's coarsening: R at the atlas's budgets and at the end, shocks over t."""
    t, R = np.array(run["t"]), np.array(run["R"])

    def R_at(when: float) -> float:
        i = int(np.searchsorted(t, when))
        return float(R[min(i, len(R) - 1)]) if len(R) else math.nan

    snaps = run["snapshots"]
    shocks = [s["shocks"][GAP] for s in snaps]
    one = next((s["t"] for s in snaps if s["shocks"][GAP] == 1), None)
    return {"mu": run["mu"], "nu": run["nu"], "N": run["N"], "t_c": run.get("t_c"),
            "t_end": run["t_end"], "R_2e5": R_at(2e5), "R_8e5": R_at(8e5),
            "R_end": float(R[-1]), "snapshot_t": [s["t"] for s in snaps], "shocks": shocks,
            "shocks_all_gaps": [s["shocks"] for s in snaps], "one_shock_from": one,
            "collapses": [{"t": c["t"], "t_c": c["t_c"]} for c in run.get("collapses", [])],
            "wall_s": run.get("wall_s"), "t": run["t"], "R": run["R"]}


def atlas_late(t_end: float) -> list[dict]:
    """The full atlas's late checks to ``t_end`` (``last_late_check``): R(t) from their
    flow rates, R = F sqrt(2 / N) (F in units of sqrt(g / rho), L = N / rho)."""
    from grainpipe.store import load_result

    out, seen = [], set()
    for store in LATE:
        for f in sorted(store.glob("*.json")) if store.is_dir() else []:
            e = json.loads(f.read_text())
            pt = e.get("point", {})
            if pt.get("t_end") != t_end or not e.get("ok"):
                continue
            key = (pt["mu"], pt["nu"], pt["N"], pt.get("t_c"))
            if key in seen:
                continue
            seen.add(key)
            r = (load_result(store, pt) or {}).get("result") or e["result"]
            k = math.sqrt(2.0 / pt["N"])
            R = [x * k for x in r["flow"]]
            out.append({"mu": pt["mu"], "nu": pt["nu"], "N": pt["N"], "t_c": pt.get("t_c"),
                        "t_end": t_end, "t": r["t"], "R": R,
                        "R_2e5": R[int(np.searchsorted(r["t"], 2e5))],
                        "R_8e5": R[int(np.searchsorted(r["t"], 8e5))], "R_end": R[-1],
                        "wall_s": r.get("wall_s"), "source": str(store)})
    return out


def plot(rows: list[dict], out: str, late: list[dict] | None = None) -> None:
    plt = pyplot()
    fig, (a, b) = plt.subplots(1, 2, figsize=(13, 6.2), layout="constrained")
    for i, r in enumerate(rows):
        lab = f"({r['mu']}, {r['nu']}) N={r['N']} t_c={r['t_c']:g}"
        a.plot(np.array(r["t"]) / 1e3, r["R"], "-", lw=1, color=f"C{i}", label=lab)
        b.plot(np.array(r["snapshot_t"]) / 1e3, r["shocks"], "o-", ms=4, color=f"C{i}",
               label=lab)
    for j, r in enumerate(late or []):
        a.plot(np.array(r["t"]) / 1e3, r["R"], "--", lw=0.9, color=f"C{len(rows) + j}",
               label=f"atlas late check ({r['mu']}, {r['nu']}) N={r['N']} "
                     f"t_c={r['t_c']:g}")
    for k in (1, 2, 3, 4, 6, 10):
        a.axhline(k ** -0.5, color="k", lw=0.5, ls=":")
        a.annotate(f"k={k}", (0, k ** -0.5), fontsize=6, xytext=(2, 2),
                   textcoords="offset points")
    for t_b in (200, 800):
        a.axvline(t_b, color="grey", lw=0.7, ls="--")
    a.set(xlabel="t / 1000", ylabel="R = -<v> / sqrt(g L / 2) (1e4-unit windows)",
          ylim=(0, 1.15),
          title="R(t); dotted: k equally spaced shocks; dashed: the atlas's budgets")
    fig.legend(*a.get_legend_handles_labels(), loc="outside lower center", ncol=3,
               fontsize=7)
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    b.set(xscale="log", yscale="log")
    b.yaxis.set_major_formatter(ScalarFormatter())
    b.yaxis.set_minor_formatter(NullFormatter())
    b.set_yticks([1, 2, 3, 5, 10, 20, 50])
    b.set(xlabel="t / 1000",
          ylabel="shocks (FreeFall, min_gap 0.01 L)", title="the shocks merge")
    fig.savefig(out + ".png", dpi=90)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-end", type=float, default=1e6)
    ap.add_argument("--out", default="data/free-fall/coarsening")
    args = ap.parse_args()
    runs = []
    for f in sorted(RUNS.glob("*.json")):
        r = json.loads(f.read_text())
        if r.get("failed") or r.get("t_end") != args.t_end or r.get("mcnamara_v0"):
            continue
        runs.append(summarise(r))
    if not runs:
        raise SystemExit(f"coarsening.py: no run to t_end = {args.t_end:g} in {RUNS}/ "
                         "(run validation/free_fall.py --t-end first)")
    runs.sort(key=lambda r: (r["mu"], r["nu"], r["N"]))
    late = atlas_late(args.t_end)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(Path(args.out + ".json"), json.dumps(
        {"t_end": args.t_end, "min_gap": 0.01, "runs": runs, "atlas_late": late}),
        what="coarsening summary")
    plot(runs, args.out, late)
    for r in late:
        print(f"atlas late check ({r['mu']}, {r['nu']}) N={r['N']} t_c={r['t_c']:g}: R "
              f"{r['R_2e5']:.2f} at 2e5, {r['R_8e5']:.2f} at 8e5, {r['R_end']:.2f} at end")
    for r in runs:
        print(f"({r['mu']}, {r['nu']}) N={r['N']} t_c={r['t_c']:g}: R {r['R_2e5']:.2f} at "
              f"2e5, {r['R_8e5']:.2f} at 8e5, {r['R_end']:.2f} at {r['t_end']:g}; shocks "
              f"{r['shocks']}; one shock from "
              f"{'-' if r['one_shock_from'] is None else format(r['one_shock_from'], 'g')}")


if __name__ == "__main__":
    main()
