"""Is the jump at mu = nu a budget effect? The Fano factor and the cold ratio just above the
diagonal as functions of time, far past the atlas's thermalization budget (docs/atlas.md,
"Closer still").

At N = 1e4 the atlas's points nu = mu + delta still coarsen at the end of their budget of
1e5 time units, and their F falls below delta ~ 1e-4 (5.4 at delta = 2.5e-5 against a
plateau of 25-28 at 2e-4 ... 1.6e-3, mu = 0.3). If clusters take a time growing like
1 / delta to form, F(t) at small delta climbs later to the same plateau (the jump is
real down to delta -> 0); if F(t) levels off lower, the onset is continuous there. Each
run starts from the paper's start with the atlas's parameters (rho = 100, TC default,
the atlas's seed of the point) and every ``--every`` time units measures F (windows of
200 grains) and the cold ratio over ``--span`` snapshots one time unit apart.

Each run is kept as ``OUT/mu{mu}_delta{delta}_N{N}.json`` (self-describing: the
parameters, the grainpipe version, the series); a rerun skips the runs already there and
redraws the figures (``OUT/transition_time_N*.png``: F and the cold ratio against time;
``OUT/onset.png``: the onset times against delta) and ``OUT/onset_fits.json``.

Usage::

    python validation/transition_time.py [--grains 10000] [--mu 0.3] [--t-end 4e5]
        [--out data/transition-time]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from grainpipe import Params, Simulation, __version__
from grainpipe.atlas.analysis import fit_power_law
from grainpipe.atlas.modes import MODES
from grainpipe.density import ColdFlow, DensityField
from grainpipe.files import write_text_atomic
from grainpipe.store import point_seed

DELTAS = (0.0, 2.5e-5, 1e-4, 4e-4, 1.6e-3)


#: the levels of F, and the fractions of the gas's cold ratio, that define an onset (the
#: gas at delta = 0 stays below F = 1.1 over 1e6 time units)
ONSET_F = (2.0, 3.0, 5.0)
ONSET_COLD = (0.5, 0.25)


def duration(t: float, span: float) -> float:
    """How long the measurement ending at ``t`` lasts: ``span``, shorter early on (a
    quarter of ``t``, at least 10 time units) so that early onsets are resolved."""
    return float(min(span, max(10.0, round(t / 4))))


def sample_times(t_end: float, every: float, span: float, per_decade: int = 20,
                 t0: float = 500.0) -> list[float]:
    """Measurement end times: ``per_decade`` per decade from ``t0`` (the onsets of small
    delta are early) together with one every ``every`` (the late coarsening), each at
    least its measurement's :func:`duration` after the one before."""
    n = round(per_decade * math.log10(t_end / t0)) + 1
    t = np.concatenate([np.geomspace(t0, t_end, n), np.arange(every, t_end + 1e-9, every)])
    out: list[float] = []
    for v in np.unique(np.round(t)):
        d = duration(v, span)
        if v >= d and (not out or v - out[-1] >= d):
            out.append(float(v))
    return out


def onsets(r: dict, cold_gas: float) -> dict:
    """The first measurement time at which F reaches each level of ``ONSET_F``
    (``F2``, ...), and at which the cold ratio has fallen to each fraction of
    ``ONSET_COLD`` of the gas's (``cold_gas``: the median over every run at delta = 0 of
    the same mu and N) (``cold0.5``, ...); nan where it never does."""
    t, f, c = (np.asarray(r[k], float) for k in ("t", "fano", "cold_ratio"))
    out = {}
    for lv in ONSET_F:
        i = np.flatnonzero(f >= lv)
        out[f"F{lv:g}"] = float(t[i[0]]) if i.size else math.nan
    for fr in ONSET_COLD:
        i = np.flatnonzero(c <= fr * cold_gas)
        out[f"cold{fr:g}"] = float(t[i[0]]) if i.size else math.nan
    return out


def series(mu: float, delta: float, N: int, t_end: float, every: float, span: int,
           replica: int = 0, t0: float = 500.0, log=print) -> dict:
    """F(t) and the cold ratio at ``(mu, mu + delta)`` from the paper's start; replica 0
    has the atlas's seed of the point, replica k that of the atlas's seed + k."""
    m = MODES["full"]
    nu = round(mu + delta, 7)
    seed = point_seed(m.seed + replica, mu, nu, N)
    p = Params(N=N, mu=mu, nu=nu, rho=100.0, seed=seed, **m.point_physics(mu, nu))
    sim = Simulation(p)
    out = {"mu": mu, "nu": nu, "delta": delta, "N": N, "rho": p.rho, "seed": seed,
           "replica": replica, "t_c": p.t_c, "window_grains": 200, "span": span,
           "every": every,
           "grainpipe_version": __version__, "t": [], "fano": [], "cold_ratio": [],
           "collisions": []}
    t_start = time.time()
    for t in sample_times(t_end, every, span, t0=t0):
        d = duration(t, span)
        sim.run(t - d)
        f = DensityField(window_grains=200.0, sample_dt=1.0).compute(sim, d / 2).fano
        c = ColdFlow(sample_dt=1.0).compute(sim, d / 2).cold_ratio
        out["t"].append(sim.time)
        out["fano"].append(float(f))
        out["cold_ratio"].append(float(c))
        out["collisions"].append(sim.events)
        el = time.time() - t_start
        log(f"  mu={mu} delta={delta:g} t={sim.time:.0f} F={f:.3g} cold={c:.3g} "
            f"({el:.0f} s, ETA {el * (t_end - t) / t:.0f} s)")
    out["wall_s"] = time.time() - t_start
    return out


def figure(runs: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mus = sorted({r["mu"] for r in runs})
    fig, axes = plt.subplots(2, len(mus), figsize=(4.2 * len(mus), 5.6), squeeze=False)
    for j, mu in enumerate(mus):
        rs = sorted((r for r in runs if r["mu"] == mu),
                    key=lambda r: (r["delta"], r.get("replica", 0)))
        deltas = sorted({r["delta"] for r in rs})
        for r in rs:
            k = deltas.index(r["delta"])
            first = r.get("replica", 0) == 0
            lab = ("delta = 0" if r["delta"] == 0 else f"delta = {r['delta']:g}") \
                if first else None
            kw = {"lw": 0.8 if first else 0.5, "alpha": 1.0 if first else 0.5,
                  "color": f"C{k}", "label": lab}
            axes[0, j].plot(r["t"], r["fano"], "-", **kw)
            axes[1, j].plot(r["t"], r["cold_ratio"], "-", **kw)
        for i, name in enumerate(("Fano factor $F$ (200-grain windows)", "cold ratio")):
            ax = axes[i, j]
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("time (natural units)")
            ax.set_ylabel(name)
            ax.axvline(1e5, color="0.5", lw=0.6, ls="--")
        N = rs[0]["N"] if rs else 0
        axes[0, j].set_title(f"$\\mu = {mu}$, $\\nu = \\mu + \\delta$, N = {N}\n"
                             "dashed: the atlas's budget; thin: other seeds", fontsize=8)
        axes[0, j].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grains", type=int, default=10_000)
    ap.add_argument("--mu", type=float, action="append")
    ap.add_argument("--delta", type=float, action="append")
    ap.add_argument("--t-end", type=float, default=4e5)
    ap.add_argument("--every", type=float, default=2000.0)
    ap.add_argument("--span", type=int, default=200)
    ap.add_argument("--t0", type=float, default=500.0,
                    help="the first measurement's end time")
    ap.add_argument("--replicas", type=int, default=1,
                    help="runs per point, the first with the atlas's seed")
    ap.add_argument("--out", default="data/transition-time")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for mu in a.mu or (0.3,):
        for delta in a.delta or DELTAS:
            for k in range(a.replicas):
                path = out / (f"mu{mu:g}_delta{delta:g}_N{a.grains}"
                              + (f"_r{k}" if k else "") + ".json")
                if path.exists() and json.loads(path.read_text())["t"][-1] >= a.t_end - 1:
                    continue
                r = series(mu, delta, a.grains, a.t_end, a.every, a.span, replica=k,
                           t0=a.t0)
                write_text_atomic(path, json.dumps(r, indent=1) + "\n")
    runs = [json.loads(p.read_text()) for p in sorted(out.glob("mu*_delta*_N*.json"))]
    gas: dict[tuple, list[dict]] = {}  # the runs at delta = 0 by (mu, N), every seed
    for r in runs:
        if r["delta"] == 0:
            gas.setdefault((r["mu"], r["N"]), []).append(r)
    gas_cold = {k: float(np.median(np.concatenate([r["cold_ratio"] for r in rs])))
                for k, rs in gas.items()}
    gas_f = {k: max(max(r["fano"]) for r in rs) for k, rs in gas.items()}
    for r in runs:
        r["onsets"] = onsets(r, gas_cold.get((r["mu"], r["N"]), math.nan))
    fits = onset_fits(runs, gas_f)
    for N in sorted({r["N"] for r in runs}):
        figure([r for r in runs if r["N"] == N], out / f"transition_time_N{N}.png")
    onset_figure(runs, fits, out / "onset.png")
    write_text_atomic(out / "onset_fits.json", json.dumps(
        {"description": "onset time = C delta^-b of F(t) reaching each level (F2 ...) and "
                        "of the cold ratio falling to each fraction of the gas's (cold0.5 "
                        "...), fitted over the runs of validation/transition_time.py in "
                        "this directory (each run a point, the error from their scatter)",
         "grainpipe_version": __version__, "fits": fits}, indent=1) + "\n")
    print("mu delta N replica: F at 1e5, at the end, max; onset times (F = "
          + ", ".join(f"{v:g}" for v in ONSET_F) + "; cold ratio at "
          + ", ".join(f"{v:g}" for v in ONSET_COLD)
          + " of the gas's, delta = 0) and onset x delta")
    for r in sorted(runs, key=lambda r: (r["mu"], r["N"], r["delta"], r.get("replica", 0))):
        f = np.asarray(r["fano"])
        i = min(int(np.searchsorted(r["t"], 1e5)), f.size - 1)
        on = r["onsets"]
        print(f"{r['mu']} {r['delta']:g} {r['N']} {r.get('replica', 0)}: {f[i]:.3g}, "
              f"{f[-1]:.3g} (t = {r['t'][-1]:.0f}), {f.max():.3g}; "
              + " ".join(f"{v:.3g}" for v in on.values())
              + ("; x delta " + " ".join(f"{v * r['delta']:.2f}" for v in on.values())
                 if r["delta"] > 0 else "") + f"; {r['wall_s']:.0f} s")
    print("onset time = C delta^-b over the runs with delta > 0 (each run a point; the "
          "error from their scatter):")
    for f in fits:
        print(f"  mu = {f['mu']}, N = {f['N']}, {f['level']} (delta {f['deltas']}): "
              f"b = {f['exponent']:.2f} ± "
              f"{f['exponent_err']:.2f}, C = {f['prefactor']:.3g} over delta = "
              f"{f['range'][0]:g} ... {f['range'][1]:g} ({f['points']} runs)"
              + (f"; {f['not_reached']} runs never reached it (delta = "
                 + ", ".join(f"{d:g}" for d in f["not_reached_delta"]) + ")"
                 if f["not_reached"] else ""))


def onset_fits(runs: list[dict], gas_fano_max: dict) -> list[dict]:
    """The power law of the onset time in delta per (mu, N, level), over the runs with
    delta > 0 that reached the level (:func:`grainpipe.atlas.analysis.fit_power_law`,
    unweighted: its error is the runs' scatter); ``not_reached`` counts the others (their
    onset is later than their run: the fit leaves out the slowest, it does not hide them).
    A level of F that the gas at delta = 0 reaches itself (``gas_fano_max`` per (mu, N))
    is no onset and is not fitted."""
    fits = []
    for mu in sorted({r["mu"] for r in runs}):
        for N in sorted({r["N"] for r in runs if r["mu"] == mu}):
            rs = [r for r in runs if r["mu"] == mu and r["N"] == N and r["delta"] > 0]
            for key in rs[0]["onsets"] if rs else ():
                if key.startswith("F") and float(key[1:]) <= gas_fano_max.get((mu, N), 0.0):
                    continue  # the gas itself reaches this F: not an onset
                for part, sel in (("all", rs), *_halves(rs)):
                    fit = fit_power_law([r["delta"] for r in sel],
                                        [r["onsets"][key] for r in sel], None,
                                        law="delta^-b")
                    if fit is None:
                        continue
                    late = sorted({r["delta"] for r in sel if math.isnan(r["onsets"][key])})
                    fits.append({"mu": mu, "N": N, "level": key, "deltas": part, **fit,
                                 "not_reached": sum(math.isnan(r["onsets"][key])
                                                    for r in sel),
                                 "not_reached_delta": late})
    return fits


def _halves(rs: list[dict]) -> list[tuple[str, list[dict]]]:
    """The runs of the smaller and of the larger deltas (split at the middle delta, which
    both keep), where there are at least five deltas: whether the exponent drifts with
    delta (b -> 1 as delta -> 0 if the onset is C / delta plus a relaxation of fixed
    length)."""
    deltas = sorted({r["delta"] for r in rs})
    if len(deltas) < 5:
        return []
    mid = deltas[len(deltas) // 2]
    return [(f"<= {mid:g}", [r for r in rs if r["delta"] <= mid]),
            (f">= {mid:g}", [r for r in rs if r["delta"] >= mid])]


def onset_figure(runs: list[dict], fits: list[dict], path: Path) -> None:
    """Onset time against delta, log-log: each run at two levels, the fits."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mus = sorted({r["mu"] for r in runs})
    Ns = sorted({r["N"] for r in runs})
    fig, axes = plt.subplots(1, len(mus), figsize=(4.0 * len(mus), 3.4), squeeze=False)
    for j, mu in enumerate(mus):
        ax = axes[0, j]
        for k, N in enumerate(Ns):
            rs = [r for r in runs if r["mu"] == mu and r["N"] == N and r["delta"] > 0]
            for level, marker in (("F3", "o"), ("cold0.5", "s")):
                x = [r["delta"] for r in rs]
                y = [r["onsets"][level] for r in rs]
                ax.plot(x, y, marker, ms=4, mfc="none" if marker == "s" else f"C{k}",
                        color=f"C{k}", label=f"N = {N}, {level}" if rs else None)
                fit = next((f for f in fits if (f["mu"], f["N"], f["level"], f["deltas"])
                            == (mu, N, level, "all")), None)
                if fit:
                    xs = np.geomspace(*fit["range"], 20)
                    ax.plot(xs, fit["prefactor"] * xs ** -fit["exponent"],
                            "-" if marker == "o" else ":", lw=0.7, color=f"C{k}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(r"$\delta = \nu - \mu$")
        ax.set_ylabel("onset time (natural units)")
        ax.set_title(f"$\\mu = {mu}$: onset of F = 3 (filled, line)\nand of a cold ratio "
                     "half the gas's (open, dotted)", fontsize=8)
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)

if __name__ == "__main__":
    main()
