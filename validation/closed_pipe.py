"""The closed pipe (docs/physics.md, "A closed pipe"): the bouncing ball, the power-law
bounces under a restitution law, and how a column of grains comes to rest.

Three parts, one figure:

* a grain dropped on the floor: its bounce times against the geometric series
  (constant restitution) and its bounce speeds under McNamara's law, which fall only as a
  power of the bounce number (so a law alone never brings a grain to rest);
* sedimentation of N grains from the paper's start (equidistant, velocities uniform on
  [0, 1]) at (mu, nu) = (0.5, 0.9): the kinetic energy and the grains at rest against
  time, for a constant floor, McNamara's and the viscoelastic laws (floor and mu), and the
  exact model (t_c = 0); seed means;
* the rest rule's threshold: the settling time and the number of events against the rest
  height (1e-9 ... 1e-3 mean spacings).

Usage::

    python validation/closed_pipe.py [--grains 1000] [--seeds 10] [--t-run 4000]
        [--workers 2] [--out docs/figures/closed_pipe] [--replot]
"""

from __future__ import annotations

import math

import numpy as np
from _study import parser, pyplot, replot_or_run, run_all, seed_mean

MU, NU, RHO, G = 0.5, 0.9, 100.0, 0.01
CASES = {
    "constant floor 0.8": {"floor": 0.8},
    "McNamara (floor 0.8, mu 0.5; V0 = 0.01)": {
        "floor": "mcnamara:0.8,0.01", "mu_law": "mcnamara:0.5,0.01", "mu": None},
    "viscoelastic (floor 0.8, mu 0.5 at 0.01)": {
        "floor": "viscoelastic:0.8,0.01", "mu_law": "viscoelastic:0.5,0.01", "mu": None},
    "exact model (t_c = 0), constant floor 0.8": {"floor": 0.8, "t_c": 0.0},
}
REST_HEIGHTS = [1e-9, 1e-7, 1e-6, 1e-5, 1e-3]


def ball() -> dict:
    """One grain dropped from h = 1 (g = 1) on the floor: constant e = 0.8, and
    McNamara's law (e0 = 0.8, V0 = 1) with a tiny rest height, to see its tail."""
    from grainpipe import ClosedPipe, Params

    out = {}
    for name, floor in (("constant", 0.8), ("mcnamara", "mcnamara:0.8,1.0")):
        p = Params(N=2, mu=0.5, nu=0.9, L=1e7, g=1.0, floor=floor,
                   positions=[1.0, 9e6], velocities="constant:0", t_c=1e-15)
        pipe = ClosedPipe(p, rest_height=1e-30)  # (and t_c 1e-15: neither rule acts)
        log = pipe.record_events(200 if name == "constant" else 200_000)
        keep = log.pair == -1
        t, speed = log.time[keep], -log.v_upper[keep]
        v1 = math.sqrt(2.0)
        k = np.arange(t.size)
        series = math.sqrt(2.0) + 2 * v1 * 0.8 * (1 - 0.8**k) / (1 - 0.8)
        pick = np.unique(np.geomspace(1, t.size, 400).astype(int)) - 1
        out[name] = {"n": int(t.size), "speed": speed[pick].tolist(),
                     "index": k[pick].tolist(),
                     "rel_error_vs_series": (np.abs(t / series - 1).tolist()
                                             if name == "constant" else None),
                     "t_last": float(t[-1])}
    return out


def one(args):
    case, seed, N, t_max, rest = args
    from grainpipe import CollapseError, Params
    from grainpipe.sedimentation import Sedimentation

    p = Params(N=N, **{"mu": MU, **CASES[case]}, nu=NU, rho=RHO, g=G, seed=seed)
    try:
        s = Sedimentation(t_max=t_max, sample_dt=t_max / 500, rest_height=rest).compute(p)
    except CollapseError as exc:
        return {"case": case, "seed": seed, "rest": rest, "collapse": exc.time}
    return {"case": case, "seed": seed, "rest": rest, "settle_time": s.settle_time,
            "t50": s.rest_fraction_time(0.5), "t90": s.rest_fraction_time(0.9),
            "settled": s.settled, "events": s.pipe.events, "bounces": s.pipe.bounces,
            "time": s.samples["time"].tolist(), "kinetic": s.samples["kinetic"].tolist(),
            "n_rest": s.samples["n_rest"].tolist()}


def run(args) -> dict:
    jobs = [(c, seed, args.grains, args.t_run, 1e-6) for c in CASES
            for seed in range(1, args.seeds + 1)]
    jobs += [(next(iter(CASES)), seed, args.grains, args.t_run, r) for r in REST_HEIGHTS
             if r != 1e-6 for seed in range(1, args.seeds + 1)]
    jobs += [(list(CASES)[1], seed, args.grains, args.t_run, r) for r in REST_HEIGHTS
             if r != 1e-6 for seed in range(1, args.seeds + 1)]
    runs = run_all(one, jobs, args.workers)
    table = []
    for case in list(CASES)[:2]:
        for r in REST_HEIGHTS:
            sel = [x for x in runs if x["case"] == case and x["rest"] == r and "events" in x]
            row = {"case": case, "rest_height": r,
                   "settled": sum(bool(x["settled"]) for x in sel), "runs": len(sel)}
            for key in ("settle_time", "t50", "t90", "events"):
                row[key], row[key + "_err"] = seed_mean([x[key] for x in sel])
            table.append(row)
    return {"mu": MU, "nu": NU, "rho": RHO, "g": G, "N": args.grains, "seeds": args.seeds,
            "t_max": args.t_run, "ball": ball(),
            "runs": [x for x in runs if x["rest"] == 1e-6], "rest_table": table}


def plot(data: dict, out: str) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.5))
    b = data["ball"]
    a = ax[0, 0]
    a.semilogy(b["constant"]["index"], b["constant"]["speed"], ".", ms=3,
               label=f"constant e = 0.8 ({b['constant']['n']} bounces)")
    a.loglog(np.array(b["mcnamara"]["index"]) + 1, b["mcnamara"]["speed"], "-",
             label=f"McNamara e0 = 0.8, V0 = 1 (first {b['mcnamara']['n']})")
    n = np.logspace(1, math.log10(b["mcnamara"]["n"]), 20)
    a.loglog(n, 30 * n ** (-4 / 3), "k:", label="n^(-4/3)")
    a.set_xlabel("bounce n")
    a.set_ylabel("impact speed (g = 1, dropped from h = 1)")
    err = max(b["constant"]["rel_error_vs_series"])
    a.set_title(f"one grain on the floor (constant e: times = geometric series to {err:.0e})",
                fontsize=9)
    a.legend(fontsize=7)
    for i, case in enumerate(CASES):
        runs = [x for x in data["runs"] if x["case"] == case]
        drawn = [x for x in runs if "time" in x]
        for k, x in enumerate(drawn):
            lab = case if k == 0 else None
            ke = np.array(x["kinetic"])
            ax[0, 1].semilogy(x["time"], np.where(ke > 0, ke, np.nan), color=f"C{i}",
                              lw=0.8, label=lab)
            ax[1, 0].plot(x["time"], np.array(x["n_rest"]) / data["N"], color=f"C{i}",
                          lw=0.8, label=lab)
        collapsed = [x["collapse"] for x in runs if "collapse" in x]
        if collapsed:
            ax[1, 0].plot([], [], color=f"C{i}", label=f"   {len(collapsed)} of {len(runs)}: "
                          f"inelastic collapse in the air, t = {min(collapsed):.2g} - "
                          f"{max(collapsed):.2g}")
    ax[0, 1].set_xlabel("time (1/sqrt(rho g))")
    ax[0, 1].set_ylabel("kinetic energy")
    ax[0, 1].set_title(f"sedimentation, N = {data['N']}, (mu, nu) = ({MU}, {NU})",
                       fontsize=9)
    ax[1, 0].set_xlabel("time (1/sqrt(rho g))")
    ax[1, 0].set_ylabel("fraction of grains at rest")
    ax[1, 0].legend(fontsize=7, loc="lower right")
    tw = ax[1, 1].twinx()
    for i, case in enumerate(list(CASES)[:2]):
        rows = [r for r in data["rest_table"] if r["case"] == case]
        h = [r["rest_height"] for r in rows]
        for key, mark, what in (("t50", "o-", "half at rest"), ("t90", "^-", "90 %"),
                                ("settle_time", "v:", "all")):
            ax[1, 1].errorbar(h, [r[key] for r in rows], yerr=[r[key + "_err"] for r in rows],
                              fmt=mark, color=f"C{i}", ms=4,
                              label=f"{what}: {case.split(' (')[0]}")
        tw.loglog(h, [r["events"] for r in rows], "s--", color=f"C{i}", alpha=0.4)
    ax[1, 1].set_xscale("log")
    ax[1, 1].set_xlabel("rest height (mean spacings 1/rho)")
    ax[1, 1].set_ylabel("time until a fraction of the grains rests")
    tw.set_ylabel("events (dashed squares)")
    ax[1, 1].legend(fontsize=7, loc="center right")
    ax[1, 1].set_title("the rest rule's threshold", fontsize=9)
    fig.tight_layout()
    fig.savefig(out + ".png", dpi=110)


def main() -> None:
    ap = parser(__doc__, "docs/figures/closed_pipe", seeds=10, t_run=4000.0, grains=1000)
    args = ap.parse_args()
    replot_or_run(args, run, plot)


if __name__ == "__main__":
    main()
