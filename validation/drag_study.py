"""Does air help or hinder the density waves? Linear drag against N_w, the flow rate and
the mu = nu transition (docs/physics.md).

Every grain feels ``dv/dt = -g - gamma (v - u)`` (gamma in natural units sqrt(rho g), u in
sqrt(g / rho)). Two measurements, each a ``run_experiment`` with detected thermalization
(steady only where the drift test passed), seed means with standard errors:

* at (mu, nu) = (0.3, 0.85): N_w, the flow rate and the Fano factor of the density
  against gamma (still air), and against u at one gamma;
* across the transition at mu = 0.5 (nu from 0.44 to 0.56): the Fano factor of the
  density (waves: F >> 1; gas: F < 1), for three values of gamma;
* (``--parts warm``) hysteresis: each drag of ``WARM_GAMMAS`` started from the steady
  flow without air instead of the paper's start (near the threshold these runs take
  several minutes each at N = 2000).

Usage::

    python validation/drag_study.py [--grains 2000] [--seeds 3] [--t-run 4000]
        [--workers 2] [--out docs/figures/drag] [--replot]
"""

from __future__ import annotations

import math

from _study import load, parser, pyplot, run_all, seed_mean, write

RHO, G = 100.0, 0.01
GAMMAS = [0.0, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0]
U_GAMMA, US = 0.1, [0.0, 3.0, 6.0]
CUT_MU, CUT_NUS, CUT_GAMMAS = 0.5, [0.44, 0.47, 0.5, 0.53, 0.56], [0.0, 0.03, 0.1]
WARM_GAMMAS = [0.2, 0.25, 0.3]


def one(job):
    part, mu, nu, gamma, u, seed, t_run, N = job
    from grainpipe import Params, Simulation
    from grainpipe.experiment import run_experiment

    p = Params(N=N, mu=mu, nu=nu, rho=RHO, g=G, seed=seed, drag=f"{gamma!r},{u!r}")
    sim = None
    if part == "warm":  # start from the steady flow without air (t = 3000), not the paper's
        still = Simulation(p.replace(drag="0"))
        still.run(3000.0)
        sim = Simulation.from_state(p, *still.state())
    r = run_experiment(p, "auto", t_run, density=True, sim=sim,
                       start="params" if sim is None else "warm")
    return {"part": part, "mu": mu, "nu": nu, "gamma": gamma, "u": u, "seed": seed,
            "flow_rate": r.flow_rate, "n_w": r.grains_per_wave, "fano": r.fano,
            "steady": bool(r.steady), "events": r.events_total,
            "collision_rate": r.collision_rate}




def summarise(runs, keys=("gamma", "u"), part="plane"):
    rows = {}
    for r in runs:
        if r["part"] != part:
            continue
        rows.setdefault(tuple(r[k] for k in keys), []).append(r)
    out = []
    for key, rs in sorted(rows.items()):
        row = dict(zip(keys, key, strict=True))
        for q in ("n_w", "flow_rate", "fano", "collision_rate"):
            row[q], row[q + "_err"] = seed_mean(r[q] for r in rs)
        row["steady"] = sum(r["steady"] for r in rs)
        row["runs"] = len(rs)
        out.append(row)
    return out


def main() -> None:
    ap = parser(__doc__, "docs/figures/drag")
    ap.add_argument("--gammas", help="comma list of drags at (0.3, 0.85) instead of the "
                    "default " + ",".join(map(str, GAMMAS)))
    ap.add_argument("--parts", default="plane,u,cut,warm", help="which measurements: "
                    "plane (gamma at (0.3, 0.85)), u (the air velocity), cut (the "
                    "transition), warm (gamma from the steady flow without air)")
    ap.add_argument("--merge", action="store_true",
                    help="add these runs to those in OUT.json (same N, t_run, seeds)")
    a = ap.parse_args()
    gammas = [float(x) for x in a.gammas.split(",")] if a.gammas else GAMMAS
    parts = set(a.parts.split(","))
    if a.replot:
        plot(load(a.out), a.out)
        return
    seeds = range(1, a.seeds + 1)
    jobs = []
    if "plane" in parts:
        jobs += [("plane", 0.3, 0.85, gm, 0.0, s, a.t_run, a.grains) for gm in gammas
                 for s in seeds]
    if "u" in parts:
        jobs += [("plane", 0.3, 0.85, U_GAMMA, u, s, a.t_run, a.grains) for u in US if u
                 for s in seeds]
    if "warm" in parts:  # hysteresis: does a flowing pipe keep colliding at these drags?
        jobs += [("warm", 0.3, 0.85, gm, 0.0, s, a.t_run, a.grains) for gm in WARM_GAMMAS
                 for s in seeds]
    if "cut" in parts:
        jobs += [("cut", CUT_MU, nu, gm, 0.0, s, a.t_run, a.grains // 2)
                 for gm in CUT_GAMMAS for nu in CUT_NUS for s in seeds]
    runs = run_all(one, jobs, a.workers)
    if a.merge:
        old = load(a.out)
        new = {(r["part"], r["mu"], r["nu"], r["gamma"], r["u"], r["seed"]) for r in runs}
        runs += [r for r in old["runs"]
                 if (r["part"], r["mu"], r["nu"], r["gamma"], r["u"], r["seed"]) not in new]
    data = {"rho": RHO, "g": G, "grains": a.grains, "t_run": a.t_run, "seeds": a.seeds,
            "plane": summarise(runs), "cut": summarise(runs, ("gamma", "nu"), "cut"),
            "warm": summarise(runs, ("gamma", "u"), "warm"),
            "runs": runs}
    print(f"(0.3, 0.85), N = {a.grains}, rho = {RHO:g}, t_run = {a.t_run:g}, {a.seeds} "
          "seeds: mean +- standard error (gamma in sqrt(rho g), u in sqrt(g/rho))")
    print(f"{'gamma':>6} {'u':>4} {'N_w':>14} {'flow rate':>17} {'Fano':>13} {'steady':>7}")
    for r in data["plane"]:
        print(f"{r['gamma']:6g} {r['u']:4g} {r['n_w']:7.1f} +- {r['n_w_err']:4.1f} "
              f"{r['flow_rate']:7.3f} +- {r['flow_rate_err']:5.3f} {r['fano']:5.2f} +- "
              f"{r['fano_err']:4.2f} {r['steady']:>4}/{r['runs']}")
    print("started from the steady flow without air:")
    for r in data["warm"]:
        print(f"gamma {r['gamma']:5g}: N_w = {r['n_w']:.1f} +- {r['n_w_err']:.1f}, flow rate "
              f"{r['flow_rate']:.3f} +- {r['flow_rate_err']:.3f}, steady "
              f"{r['steady']}/{r['runs']}")
    print(f"mu = {CUT_MU} across nu, N = {a.grains // 2}: Fano factor")
    for r in data["cut"]:
        print(f"gamma {r['gamma']:5g} nu {r['nu']:.2f}: F = {r['fano']:.3f} +- "
              f"{r['fano_err']:.3f}, N_w = {r['n_w']:.1f}, steady {r['steady']}/{r['runs']}")
    write(data, a.out, plot)


def plot(data, out) -> None:
    plt = pyplot()

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    still = [r for r in data["plane"] if r["u"] == 0.0]
    x = [max(r["gamma"], 1e-3) for r in still]  # gamma = 0 drawn at the left edge
    for ax, key, label in ((axes[0], "n_w", "grains per wave $N_w$"),
                           (axes[1], "flow_rate", "flow rate $-\\rho\\langle v\\rangle$")):
        ax.errorbar(x, [r[key] for r in still], [r[key + "_err"] for r in still], fmt="o-",
                    capsize=3, label="still air ($u = 0$)")
        ax.set_xscale("log")
        ax.set_xlabel("drag $\\gamma / \\sqrt{\\rho g}$ (leftmost: $\\gamma = 0$)")
        ax.set_ylabel(label)
    moving = sorted((r for r in data["plane"] if r["gamma"] == U_GAMMA),
                    key=lambda r: r["u"])
    for r in moving:
        if r["u"]:
            axes[1].errorbar([U_GAMMA], [r["flow_rate"]], [r["flow_rate_err"]], fmt="s",
                             capsize=3, label=f"$\\gamma = {U_GAMMA}$, $u = {r['u']:g}$")
            axes[0].errorbar([U_GAMMA], [r["n_w"]], [r["n_w_err"]], fmt="s", capsize=3,
                             label=f"$u = {r['u']:g}$")
    axes[1].plot(x[1:], [1.0 / gm for gm in x[1:]], "k:", lw=1,
                 label="terminal velocity $g/\\gamma$")
    fall = [r for r in still if not math.isfinite(r["n_w"])]
    if fall:  # no collision in the measurement: every grain at the terminal velocity
        top = max(r["n_w"] for r in still if math.isfinite(r["n_w"]))
        axes[0].plot([r["gamma"] for r in fall], [top] * len(fall), "v", color="C3",
                     label="no collisions: free fall\nat the terminal velocity")
    axes[1].set_ylim(0, 1.3 * max(r["flow_rate"] for r in still))
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=7)
    for gm in CUT_GAMMAS:
        rs = [r for r in data["cut"] if r["gamma"] == gm]
        axes[2].errorbar([r["nu"] for r in rs], [r["fano"] for r in rs],
                         [r["fano_err"] for r in rs], fmt="o-", capsize=3,
                         label=f"$\\gamma = {gm:g}$")
    axes[2].axvline(CUT_MU, color="k", lw=0.8, ls="--")
    axes[2].axhline(1.0, color="grey", lw=0.8)
    axes[2].set_yscale("log")
    axes[2].set_xlabel(f"$\\nu$ at $\\mu = {CUT_MU}$")
    axes[2].set_ylabel("Fano factor of the density")
    axes[2].legend(fontsize=7)
    fig.suptitle(f"linear air drag; (0.3, 0.85) at N = {data['grains']}, the cut at "
                 f"N = {data['grains'] // 2}; {data['seeds']} seeds", fontsize=10)
    fig.savefig(out + ".png", dpi=110)


if __name__ == "__main__":
    main()
