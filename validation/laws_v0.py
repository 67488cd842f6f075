"""How the McNamara law's speed v0 moves N_w and the flow rate at (mu, nu) = (0.3, 0.85)
(docs/physics.md).

``mu`` follows McNamara & Falcon's law ``e(v) = 1 - (1 - e0) (v / v0)**(3/4)`` below
``v0`` with ``e0 = 0.3``; ``nu = 0.85`` stays constant. As ``v0 -> 0`` the law becomes the
constant 0.3, so N_w must tend to the constant model's value. Each point is a
``run_experiment`` with detected thermalization (steady only where the drift test passed);
the table gives seed means and their standard errors, the figure N_w and the flow rate
against ``v0`` in natural velocity units ``sqrt(g / rho)``.

Usage::

    python validation/laws_v0.py [--grains 1000] [--seeds 3] [--t-run 2000]
        [--workers 2] [--out docs/figures/laws_v0]
"""

from __future__ import annotations

import argparse
import json
import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np

MU, NU, RHO, G = 0.3, 0.85, 100.0, 0.01
# v0 in natural velocity units; 0: the constant law
V0S = [0.0, 0.01, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 1000.0]


def one(args):
    v0, seed, t_run, N = args
    from grainpipe import Params
    from grainpipe.experiment import run_experiment

    p = Params(N=N, mu=MU, nu=NU, rho=RHO, g=G, seed=seed)
    if v0 > 0:
        p = p.replace(mu_law=f"mcnamara:{MU},{v0 * math.sqrt(G / RHO)!r}")
    r = run_experiment(p, "auto", t_run)
    return {"v0": v0, "seed": seed, "flow_rate": r.flow_rate, "n_w": r.grains_per_wave,
            "steady": bool(r.steady), "events": r.events_total,
            "elastic_events": r.elastic_events}


def _mean(values):
    a = np.array([x for x in values if math.isfinite(x)])
    if a.size == 0:
        return math.nan, math.nan
    return float(a.mean()), (float(a.std(ddof=1) / math.sqrt(a.size)) if a.size > 1
                             else math.nan)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--t-run", type=float, default=2000.0)
    ap.add_argument("--grains", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="docs/figures/laws_v0")
    ap.add_argument("--replot", action="store_true", help="redraw OUT.png from OUT.json")
    a = ap.parse_args()
    if a.replot:
        with open(a.out + ".json") as fh:
            data = json.load(fh)
        a.grains, a.seeds = data["grains"], data["seeds"]
        plot(data["rows"], a)
        return
    jobs = [(v0, s, a.t_run, a.grains) for v0 in V0S for s in range(1, a.seeds + 1)]
    with ProcessPoolExecutor(a.workers) as pool:
        res = list(pool.map(one, jobs))
    rows = []
    print(f"(mu, nu) = ({MU}, {NU}), mu by McNamara's law (e0 = {MU}), N = {a.grains}, "
          f"rho = {RHO:g}, t_run = {a.t_run:g}, {a.seeds} seeds: mean +- standard error")
    print(f"{'v0 / sqrt(g/rho)':>17} {'N_w':>15} {'flow rate':>19} {'steady':>7}")
    for v0 in V0S:
        rs = [r for r in res if r["v0"] == v0]
        nw, nw_e = _mean(r["n_w"] for r in rs)
        q, q_e = _mean(r["flow_rate"] for r in rs)
        steady = sum(r["steady"] for r in rs)
        rows.append({"v0": v0, "n_w": nw, "n_w_err": nw_e, "flow_rate": q,
                     "flow_rate_err": q_e, "steady": steady, "runs": len(rs)})
        label = "constant" if v0 == 0 else f"{v0:g}"
        print(f"{label:>17} {nw:7.1f} +- {nw_e:5.1f} {q:9.4f} +- {q_e:6.4f} "
              f"{steady:>4}/{len(rs)}")
    with open(a.out + ".json", "w") as fh:
        json.dump({"mu": MU, "nu": NU, "rho": RHO, "g": G, "grains": a.grains,
                   "t_run": a.t_run, "seeds": a.seeds, "rows": rows, "runs": res}, fh,
                  indent=1)
    plot(rows, a)


def plot(rows, a) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), constrained_layout=True)
    law = [r for r in rows if r["v0"] > 0]
    const = rows[0]
    for ax, key, label in ((axes[0], "n_w", "grains per wave $N_w$"),
                           (axes[1], "flow_rate", "flow rate $-\\rho\\langle v\\rangle$")):
        shown = [r for r in law if key != "n_w" or r[key] <= a.grains]
        ax.errorbar([r["v0"] for r in shown], [r[key] for r in shown],
                    [r[key + "_err"] for r in shown], fmt="o-", capsize=3,
                    label="McNamara law, $e_0 = 0.3$")
        gas = [r for r in law if key == "n_w" and r[key] > a.grains]
        if gas:  # fewer than one wave in the pipe on average: a gas
            ax.plot([r["v0"] for r in gas], [a.grains] * len(gas), "^", color="C3",
                    label=f"no waves ($N_w > N$ = {a.grains})")
        ax.axhline(const[key], color="k", ls="--", label="constant $\\mu = 0.3$")
        if math.isfinite(const[key + "_err"]):
            ax.axhspan(const[key] - const[key + "_err"], const[key] + const[key + "_err"],
                       color="k", alpha=0.12)
        ax.set_xscale("log")
        if key == "n_w":
            ax.set_yscale("log")
        ax.set_xlabel("$v_0 / \\sqrt{g/\\rho}$")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"(mu, nu) = ({MU}, {NU}), N = {a.grains}, {a.seeds} seeds", fontsize=10)
    fig.savefig(a.out + ".png", dpi=110)
    print(f"wrote {a.out}.png and {a.out}.json")


if __name__ == "__main__":
    main()
