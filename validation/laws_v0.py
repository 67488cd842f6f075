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

import math

from _study import load, parser, pyplot, run_all, seed_mean, write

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




def main() -> None:
    ap = parser(__doc__, "docs/figures/laws_v0", t_run=2000.0, grains=1000)
    a = ap.parse_args()
    if a.replot:
        plot(load(a.out), a.out)
        return
    jobs = [(v0, s, a.t_run, a.grains) for v0 in V0S for s in range(1, a.seeds + 1)]
    res = run_all(one, jobs, a.workers)
    rows = []
    print(f"(mu, nu) = ({MU}, {NU}), mu by McNamara's law (e0 = {MU}), N = {a.grains}, "
          f"rho = {RHO:g}, t_run = {a.t_run:g}, {a.seeds} seeds: mean +- standard error")
    print(f"{'v0 / sqrt(g/rho)':>17} {'N_w':>15} {'flow rate':>19} {'steady':>7}")
    for v0 in V0S:
        rs = [r for r in res if r["v0"] == v0]
        nw, nw_e = seed_mean(r["n_w"] for r in rs)
        q, q_e = seed_mean(r["flow_rate"] for r in rs)
        steady = sum(r["steady"] for r in rs)
        rows.append({"v0": v0, "n_w": nw, "n_w_err": nw_e, "flow_rate": q,
                     "flow_rate_err": q_e, "steady": steady, "runs": len(rs)})
        label = "constant" if v0 == 0 else f"{v0:g}"
        print(f"{label:>17} {nw:7.1f} +- {nw_e:5.1f} {q:9.4f} +- {q_e:6.4f} "
              f"{steady:>4}/{len(rs)}")
    write({"mu": MU, "nu": NU, "rho": RHO, "g": G, "grains": a.grains, "t_run": a.t_run,
           "seeds": a.seeds, "rows": rows, "runs": res}, a.out, plot)


def plot(data, out) -> None:
    plt = pyplot()
    rows, grains = data["rows"], data["grains"]

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), constrained_layout=True)
    law = [r for r in rows if r["v0"] > 0]
    const = rows[0]
    for ax, key, label in ((axes[0], "n_w", "grains per wave $N_w$"),
                           (axes[1], "flow_rate", "flow rate $-\\rho\\langle v\\rangle$")):
        shown = [r for r in law if key != "n_w" or r[key] <= grains]
        ax.errorbar([r["v0"] for r in shown], [r[key] for r in shown],
                    [r[key + "_err"] for r in shown], fmt="o-", capsize=3,
                    label="McNamara law, $e_0 = 0.3$")
        gas = [r for r in law if key == "n_w" and r[key] > grains]
        if gas:  # fewer than one wave in the pipe on average: a gas
            ax.plot([r["v0"] for r in gas], [grains] * len(gas), "^", color="C3",
                    label=f"no waves ($N_w > N$ = {grains})")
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
    fig.suptitle(f"(mu, nu) = ({MU}, {NU}), N = {grains}, {data['seeds']} seeds",
                 fontsize=10)
    fig.savefig(out + ".png", dpi=110)


if __name__ == "__main__":
    main()
