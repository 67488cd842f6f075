"""The slow corner under continuous dissipation and a velocity law instead of the TC
model (issue #17, item 0b (i) and (v); docs/atlas.md, "Regularisation").

At (mu, nu) = (0.2, 0.4), N = 4000, rho = 100, the flow rate reached from the paper's
start depends on the TC duration (41.9 - 51.1 for t_c <= 1e-7, 12 and 7.8 for 1e-6 and
1e-5). Two questions: does the high-flow state survive a small linear air drag
(gamma in sqrt(rho g) from 1e-4 up, with the default TC model), and what does McNamara's
law on mu (V0 in sqrt(g/rho)) give in place of the TC model (t_c = 0)? Each run: detected
thermalization with the drift test (budget ``--t-therm-max``), then ``--t-run``; seed
means where the runs were steady.

Usage::

    python validation/slow_corner.py [--grains 4000] [--seeds 4] [--t-run 5000]
        [--t-therm-max 60000] [--workers 1] [--out docs/figures/slow_corner] [--replot]
"""

from __future__ import annotations

import math

from _study import parser, pyplot, replot_or_run, run_all, seed_mean

MU, NU, RHO, G = 0.2, 0.4, 100.0, 0.01
VS = math.sqrt(G / RHO)  # the natural velocity unit
CASES = (
    [("TC 1e-9 (default)", {})]
    + [(f"drag {g:g}", {"drag": f"{g!r}"}) for g in (1e-4, 1e-3, 1e-2, 0.1)]
    + [(f"McNamara V0 {v:g}, t_c 0", {"mu_law": f"mcnamara:{MU!r},{v * VS!r}", "mu": None,
                                      "t_c": 0.0}) for v in (1e-3, 1e-2, 0.1)]
)


def one(args):
    name, seed, N, t_run, t_therm_max = args
    from grainpipe import CollapseError, Params
    from grainpipe.experiment import run_experiment

    kw = {"mu": MU, **dict(CASES)[name]}
    p = Params(N=N, nu=NU, rho=RHO, g=G, seed=seed, **kw)
    try:
        r = run_experiment(p, "auto", t_run, t_therm_max=t_therm_max, density=True)
    except CollapseError as exc:
        return {"case": name, "seed": seed, "collapse": exc.time}
    return {"case": name, "seed": seed, "flow_rate": r.flow_rate,
            "flow_rate_err": r.flow_rate_err, "n_w": r.grains_per_wave,
            "steady": bool(r.steady), "t_therm": r.t_therm, "collision_rate": r.collision_rate,
            "cold_ratio": r.cold_ratio, "fano": r.fano, "events": r.events_total,
            "elastic": r.elastic_events}


def run(args) -> dict:
    jobs = [(name, s, args.grains, args.t_run, args.t_therm_max) for name, _ in CASES
            for s in range(1, args.seeds + 1)]
    runs = run_all(one, jobs, args.workers)
    rows = []
    for name, _ in CASES:
        sel = [x for x in runs if x["case"] == name]
        ok = [x for x in sel if x.get("steady")]
        q, q_err = seed_mean([x["flow_rate"] for x in ok])
        nw, nw_err = seed_mean([x["n_w"] for x in ok])
        rows.append({"case": name, "runs": len(sel), "steady": len(ok),
                     "collapsed": sum("collapse" in x for x in sel),
                     "flow_rate": q, "flow_rate_err": q_err, "n_w": nw, "n_w_err": nw_err,
                     "flow_rates": [x.get("flow_rate") for x in sel],
                     "t_therm": [x.get("t_therm") for x in sel],
                     "collision_rate": seed_mean([x["collision_rate"] for x in ok])[0],
                     "cold_ratio": seed_mean([x["cold_ratio"] for x in ok])[0]})
    return {"mu": MU, "nu": NU, "rho": RHO, "g": G, "N": args.grains, "seeds": args.seeds,
            "t_run": args.t_run, "t_therm_max": args.t_therm_max, "runs": runs,
            "table": rows}


def plot(data: dict, out: str) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    rows = data["table"]
    for i, r in enumerate(rows):
        for x in data["runs"]:
            if x["case"] == r["case"] and x.get("flow_rate") is not None:
                ax.plot(i + 0.08 * (x["seed"] - 1), x["flow_rate"],
                        "o" if x["steady"] else "x", ms=5, color="C1"
                        if (x.get("collision_rate") or 0) > 0.1 else "C0")
    ax.set_xticks(range(len(rows)), [r["case"] for r in rows], rotation=30, ha="right",
                  fontsize=8)
    ax.set_ylabel("flow rate")
    ax.set_title(f"(mu, nu) = ({MU}, {NU}), N = {data['N']}, after t = "
                 f"{data['t_therm_max']:g}: one mark per seed (o steady, x drifting)\n"
                 "blue: < 0.1 collisions per grain and time unit, orange: more", fontsize=8)
    fig.tight_layout()
    fig.savefig(out + ".png", dpi=110)


def main() -> None:
    ap = parser(__doc__, "docs/figures/slow_corner", seeds=4, t_run=5000.0, grains=4000)
    ap.add_argument("--t-therm-max", type=float, default=60000.0)
    args = ap.parse_args()
    replot_or_run(args, run, plot)


if __name__ == "__main__":
    main()
