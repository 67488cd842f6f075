"""Does the full plane move with the late rule's threshold? The atlas's plane measured
again from its store (computing nothing) with the threshold of its late checks,
:data:`grainpipe.atlas.analysis.Z_LATE` (3 combined errors), set to other values ``z``
(docs/atlas.md, "Does the result move with the late threshold?").

The threshold decides three things: whether a site's first value lasts to its first late
check (t = 1e5; if not, the ladder measures from t_min = 5e4), whether its last level's
value lasts to the last late check (t = 1e6; if not, the site is measured again from
t = 5e5), and whether that value measured again is the late one, with the late windows'
two halves agreeing (:func:`grainpipe.atlas.analysis.retry_lasts`). A smaller z ends or
reopens more sites, a larger one accepts more. For each ``z`` this reports how many sites
are asymptotic, ended or not computed yet (their points at that threshold are not in the
store: the atlas run with that threshold would compute them), which sites differ from
the atlas's own ``z = 3``, and, for every site asymptotic under both, how far apart the
two values are in combined errors; and the same at the atlas's threshold with the late
windows' error from their statistical inefficiency (``LATE_ERROR = "correlated"``; the
atlas takes the windows as independent), and with a level measured again from the late
state judged by its first start with that run's own error (``RETRY_VALUE = "first
start"``, the atlas's rule before the thirty-second session) instead of by its mean
over its starts with their scatter's error. It also shows the
distribution of the stored checks' own z values: how many sites sit near any threshold.

Usage::

    python validation/late_rule.py [--z 2,2.5,3,4,inf] [--store data/atlas-full]
                                   [--out data/late-rule/late_rule] [--replot]

Writes ``OUT.json`` and ``OUT.png``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _study

from grainpipe import __version__
from grainpipe.atlas import analysis as A
from grainpipe.atlas.modes import MODES
from grainpipe.atlas.run import compute_plane

#: the stored checks whose z the threshold judges: (key of a plane entry, label)
CHECKS = (("late", "first value vs late check to 1e5"),
          ("last_late", "last level vs late check to 1e6"),
          ("late_retry", "measured again from 5e5 vs late value"))


def _state(p: dict) -> str:
    if p["converged"]:
        return "asymptotic"
    return "not computed" if p["reason"].startswith("not computed") else "ended"


def plane_at(z: float, store: Path, error: str = "naive", value: str = "level") -> dict:
    """The stored-only plane with the late threshold ``z``, the late windows' error
    estimate ``error`` (:data:`grainpipe.atlas.analysis.LATE_ERROR`) and the value of a
    level measured again from the late state that is judged (``value``:
    :data:`grainpipe.atlas.analysis.RETRY_VALUE`), by site."""
    saved = A.Z_LATE, A.LATE_ERROR, A.RETRY_VALUE
    A.Z_LATE, A.LATE_ERROR, A.RETRY_VALUE = z, error, value
    try:
        pl = compute_plane(MODES["full"], store, compute=False)["plane"]
    finally:
        A.Z_LATE, A.LATE_ERROR, A.RETRY_VALUE = saved
    return {(p["mu"], p["nu"]): p for p in pl}


def run(args) -> dict:
    store = Path(args.store) / "points" / "full" / "plane"
    ref_z = A.Z_LATE
    zs = sorted(set(args.z) | {ref_z})
    planes = {str(z): plane_at(z, store) for z in zs}
    ref = planes[str(ref_z)]
    # the atlas's threshold with the windows' correlation in their error
    planes[f"{ref_z:g} (correlated)"] = plane_at(ref_z, store, "correlated")
    # and with a retried level's first start judged, not its mean over its starts
    planes[f"{ref_z:g} (first start)"] = plane_at(ref_z, store, value="first start")
    # the checks as the store holds them (at the atlas's threshold: the checks a site
    # needs at another one may not have been run)
    checks = {key: [{"mu": s[0], "nu": s[1], "z": float(p[key]["z"]),
                     "halves_z": float(p[key].get("halves_z", math.nan))}
                    for s, p in ref.items() if isinstance(p.get(key), dict)
                    and p[key].get("z") is not None and math.isfinite(p[key]["z"])]
              for key, _ in CHECKS}
    rows = []
    for z, pl in planes.items():
        states = {s: _state(p) for s, p in pl.items()}
        changed = [{"mu": s[0], "nu": s[1], "here": states[s], "at_ref": _state(ref[s]),
                    "reason": pl[s]["reason"]}
                   for s in pl if states[s] != _state(ref[s])]
        both = [s for s in pl if pl[s]["converged"] and ref[s]["converged"]]
        moved = [(s, _study.apart(pl[s], ref[s], "flow_rate"),
                  _study.apart(pl[s], ref[s], "grains_per_wave")) for s in both
                 if pl[s]["flow_rate"] != ref[s]["flow_rate"]]
        rows.append({
            "z": z, **{k: sum(v == k for v in states.values())
                            for k in ("asymptotic", "ended", "not computed")},
            "changed": changed, "both_asymptotic": len(both),
            "different_values": len(moved),
            "max_flow_rate_apart": max((f for _, f, _ in moved), default=0.0),
            "max_grains_per_wave_apart": max((w for *_, w in moved), default=0.0),
            "moved": [{"mu": s[0], "nu": s[1], "flow_rate_apart": f,
                       "grains_per_wave_apart": w} for s, f, w in moved]})
    return {"description": "the full plane from its store with the late checks' threshold "
                           "at other values z (inf: every value lasts) "
                           "(validation/late_rule.py)",
            "grainpipe_version": __version__,
            "settings": {"store": str(store), "z": [str(z) for z in zs],
                         "reference_z": str(ref_z)},
            "thresholds": rows, "checks": checks}


def _label(z: str) -> str:
    if z.endswith("(correlated)"):
        return f"z = {z.split()[0]},\ncorrelated\nerrors"
    if z.endswith("(first start)"):
        return f"z = {z.split()[0]},\nfirst\nstart"
    return f"z = {float(z):g}" if math.isfinite(float(z)) else "no late rule"


def plot(data: dict, out: str) -> None:
    plt = _study.pyplot()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    zs = [float(z) for z in data["settings"]["z"]]
    finite = [z for z in zs if math.isfinite(z)]
    for j, (key, label) in enumerate(CHECKS):
        v = np.sort([c["z"] for c in data["checks"][key]])
        if v.size:
            ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", color=f"C{j}",
                    label=f"{label} ({v.size} sites)")
    grid = np.logspace(-3, 2, 300)
    ax.plot(grid, [math.erf(g / math.sqrt(2)) for g in grid], color="0.5", ls="--",
            lw=0.9, label="|z| of pure noise (half-normal)")
    for z in finite:
        ax.axvline(z, color="k" if z == float(data["settings"]["reference_z"]) else "0.6",
                   lw=0.9, ls="-" if z == float(data["settings"]["reference_z"]) else ":")
    ax.set_xscale("log")
    ax.set_xlabel("z of the stored check (combined errors)")
    ax.set_ylabel("fraction of the checked sites with a smaller z")
    ax.set_title("the late checks' own z (vertical: thresholds; black: the atlas's)",
                 fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    x = np.arange(len(data["thresholds"]))
    for j, k in enumerate(("asymptotic", "ended", "not computed")):
        n = [r[k] for r in data["thresholds"]]
        ax2.bar(x + (j - 1) * 0.27, n, 0.27, color=f"C{j + 3}", label=k)
        for xi, ni in zip(x + (j - 1) * 0.27, n, strict=True):
            ax2.text(xi, ni, str(ni), ha="center", va="bottom", fontsize=7)
    ax2.set_xticks(x, [_label(r["z"]) for r in data["thresholds"]], fontsize=7)
    ax2.set_yscale("log")
    ax2.set_ylabel("plane sites (of 361)")
    ax2.set_title("the plane at each threshold, from the store", fontsize=9)
    ax2.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.2))
    fig.tight_layout()
    fig.savefig(out + ".png", dpi=150)
    plt.close(fig)


def main() -> None:
    args = _study.replay_args(__doc__, [2.0, 2.5, 3.0, 4.0, math.inf], "data/late-rule/late_rule")
    _study.replot_or_run(args, run, plot)
    if not args.replot:
        data = _study.load(args.out)
        for r in data["thresholds"]:
            print(f"z = {r['z']}: {r['asymptotic']} asymptotic, {r['ended']} ended, "
                  f"{r['not computed']} not computed yet; {len(r['changed'])} sites "
                  f"differ from z = {data['settings']['reference_z']}; "
                  f"{r['both_asymptotic']} asymptotic under both, {r['different_values']} "
                  f"with other values, at most {r['max_flow_rate_apart']:.2f} (flow rate) "
                  f"and {r['max_grains_per_wave_apart']:.2f} (N_w) combined errors apart")
            for c in r["changed"]:
                print(f"    ({c['mu']}, {c['nu']}): {c['at_ref']} -> {c['here']}: "
                      f"{c['reason'][:100]}")


if __name__ == "__main__":
    main()
