"""How polydispersity moves N_w, the flow rate and the density fluctuations at
(mu, nu) = (0.3, 0.85) (docs/physics.md).

Masses uniform on ``[1 - s, 1 + s]`` (mean 1, relative spread ``s / sqrt(3)``), drawn with
each run's seed; ``s = 0`` is the paper's equal masses. Each point is a
``run_experiment`` with detected thermalization (steady only where the drift test
passed); seed means and their standard errors.

Usage::

    python validation/masses_study.py [--grains 2000] [--seeds 3] [--t-run 4000]
        [--workers 2] [--out docs/figures/masses] [--replot]
"""

from __future__ import annotations

import math

from _study import load, parser, pyplot, run_all, seed_mean, write

MU, NU, RHO, G = 0.3, 0.85, 100.0, 0.01
SPREADS = [0.0, 0.1, 0.3, 0.5, 0.7, 0.9]


def one(args):
    s, seed, t_run, N = args
    from grainpipe import Params
    from grainpipe.experiment import run_experiment

    masses = "equal" if s == 0 else f"uniform:{1 - s!r},{1 + s!r}"
    p = Params(N=N, mu=MU, nu=NU, rho=RHO, g=G, seed=seed, masses=masses)
    r = run_experiment(p, "auto", t_run, density=True)
    return {"spread": s, "seed": seed, "flow_rate": r.flow_rate, "n_w": r.grains_per_wave,
            "fano": r.fano, "steady": bool(r.steady), "events": r.events_total}




def main() -> None:
    ap = parser(__doc__, "docs/figures/masses")
    a = ap.parse_args()
    if a.replot:
        plot(load(a.out), a.out)
        return
    jobs = [(s, k, a.t_run, a.grains) for s in SPREADS for k in range(1, a.seeds + 1)]
    runs = run_all(one, jobs, a.workers)
    rows = []
    print(f"(mu, nu) = ({MU}, {NU}), masses uniform on [1 - s, 1 + s], N = {a.grains}, "
          f"rho = {RHO:g}, t_run = {a.t_run:g}, {a.seeds} seeds: mean +- standard error")
    print(f"{'s':>5} {'N_w':>14} {'flow rate':>17} {'Fano':>13} {'steady':>7}")
    for s in SPREADS:
        rs = [r for r in runs if r["spread"] == s]
        row = {"spread": s, "steady": sum(r["steady"] for r in rs), "runs": len(rs)}
        for q in ("n_w", "flow_rate", "fano"):
            row[q], row[q + "_err"] = seed_mean(r[q] for r in rs)
        rows.append(row)
        print(f"{s:5g} {row['n_w']:7.1f} +- {row['n_w_err']:4.1f} {row['flow_rate']:7.3f} +- "
              f"{row['flow_rate_err']:5.3f} {row['fano']:5.2f} +- {row['fano_err']:4.2f} "
              f"{row['steady']:>4}/{row['runs']}")
    data = {"mu": MU, "nu": NU, "rho": RHO, "g": G, "grains": a.grains, "t_run": a.t_run,
            "seeds": a.seeds, "rows": rows, "runs": runs}
    write(data, a.out, plot)


def plot(data, out) -> None:
    plt = pyplot()

    rows = data["rows"]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), constrained_layout=True)
    x = [r["spread"] / math.sqrt(3) for r in rows]
    for ax, key, label in ((axes[0], "n_w", "grains per wave $N_w$"),
                           (axes[1], "flow_rate", "flow rate $-\\rho\\langle v\\rangle$"),
                           (axes[2], "fano", "Fano factor of the density")):
        ax.errorbar(x, [r[key] for r in rows], [r[key + "_err"] for r in rows], fmt="o-",
                    capsize=3)
        ax.set_xlabel("relative spread of the masses (std / mean)")
        ax.set_ylabel(label)
    fig.suptitle(f"polydispersity at (mu, nu) = ({data['mu']}, {data['nu']}), "
                 f"N = {data['grains']}, {data['seeds']} seeds", fontsize=10)
    fig.savefig(out + ".png", dpi=110)


if __name__ == "__main__":
    main()
