"""Is the diagonal mu = nu a gas like the rest of its side? (docs/atlas.md, "The diagonal
itself remembers its start")

At mu = nu the collision rule exchanges the two velocities and scales them by nu
(``v_a' = nu v_b``, ``v_b' = nu v_a``; the TC model's fast collisions, mu = nu = 1, are
plain exchanges): a velocity passes from grain to grain as if the grains went through
each other, losing a factor nu at each pass. The full atlas's plane found that none of
its 19 diagonal points converges (the flow rate moves between N and 2N by 0.2-2 %, with
errors of 0.01-0.03 %). This script measures why, from the paper's start at rho = 100
(the atlas's density; TC default), the flow rate -<v> / sqrt(g / rho) of each run
averaged over windows of ``--window`` time units:

* ``diagonal``: on the diagonal and 0.05 below it, seeds 1 ... S at N = 1000: the spread
  of the flow rate between seeds against each run's own error (the scatter of its
  windows);
* ``sizes``: the same spread at (0.3, 0.3) for N = 500 ... 8000;
* ``memory``: at nu = 0.3 - delta (the gas side, next to the diagonal), the integrated
  correlation time of the flow rate (runs of max(1e5, 100 / delta) time units, 4 seeds)
  and its power law in delta: how long the start is remembered off the diagonal;
* ``rules``: at (0.3, 0.3) with the TC model off, with t_c = 1e-6, and with the rule that
  keeps nu in a fast collision (which breaks mu = nu there);
* ``periodic``: how nearly periodic the total momentum of a run is (its largest
  autocorrelation at lags of 10 ... 2000 time units), on the diagonal and 0.01 below;
* ``lanes``: the velocity carriers. At mu = nu a collision hands each grain's velocity
  (times nu) to the other, so a velocity can be followed as a *token* that swaps grains
  at every collision; off the diagonal the same token carries the larger share,
  (nu + mu) / 2, of its velocity. From the event log (after t = 5000, over ``T`` time
  units, N = 1000) each token's mean speed: on the diagonal the tokens settle into two
  lanes of fixed speed, and the flow rate is set by how many tokens the slow lane
  holds; off it the tokens' speeds converge to one (their spread falls as T^-1/2);
* ``observables``: the atlas plane's own measurement (``atlas_point``, the plane's seeds)
  from 8 starts at N = 1000 on the diagonal and 0.05 below it, mu = 0.3, 0.5, 0.7: does
  the start also set the Fano factor and the cold ratio, or only the flow rate?

Results go to ``OUT/diagonal_memory.json`` (self-describing) and
``OUT/diagonal_memory.png``; a rerun recomputes (about 7 minutes on one core: 3 for
the first five parts, 2 each for ``lanes`` and ``observables``; ``--redraw`` only refits
and redraws; ``--lanes-only``, ``--observables-only``, ``--periodic-only`` recompute one
part).

Usage::

    python validation/diagonal_memory.py [--seeds 8] [--out data/diagonal-memory]
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import time
from pathlib import Path

import numpy as np

from grainpipe import Params, Simulation, __version__
from grainpipe.atlas.analysis import fit_power_law
from grainpipe.atlas.points import late_point
from grainpipe.errors import CollapseError
from grainpipe.files import write_text_atomic
from grainpipe.stats import autocorrelation, mean_with_error


def flow_windows(mu: float, nu: float, N: int, seed: int, t_end: float, window: float,
                 **params) -> dict:
    """Flow rate of one run from the paper's start, averaged over consecutive windows of
    ``window`` time units up to ``t_end`` (sampled every 2.5 time units): the atlas's
    late run (:func:`grainpipe.atlas.points.late_point`) at rho = 100, with the run's
    description."""
    r = late_point(mu, nu, N, seed, t_end, window, rho=100.0, **params)
    return {"mu": mu, "nu": nu, "N": N, "seed": seed, "window": window, **r,
            **{k: str(v) for k, v in params.items()}}


def recurrence(mu: float, nu: float, N: int, seed: int, t_skip: float = 5000.0,
               dt: float = 0.5, n: int = 20000, max_lag: float = 2000.0) -> dict:
    """How periodic the total momentum of one run is: the largest autocorrelation at a
    lag between 10 time units and ``max_lag`` (1 for a periodic orbit, about 0 for a
    mixing flow), and that lag, over ``n`` samples ``dt`` apart after ``t_skip``."""
    sim = Simulation(Params(N=N, mu=mu, nu=nu, rho=100.0, seed=seed))
    sim.run(t_skip)
    ac = autocorrelation(sim.sample(dt, n).momentum)
    lo, hi = round(10.0 / dt), round(max_lag / dt)
    k = lo + int(np.argmax(ac[lo:hi]))
    return {"mu": mu, "nu": nu, "N": N, "seed": seed, "peak": float(ac[k]),
            "lag": k * dt}


def periodic_part(seeds: list[int]) -> list[dict]:
    """:func:`recurrence` on the diagonal (0.3, 0.3) and 0.01 below it."""
    return [recurrence(0.3, nu, N, s) for N in (20, 100, 1000) for nu in (0.3, 0.29)
            for s in seeds[:3]]


@functools.cache
def _token_tracker():
    import numba

    @numba.njit(cache=False)
    def track(times, pairs, v_up, v_lo, g, tok, t_last, disp, marks, out, m):
        """Advance the tokens through one chunk of collisions: the token on the upper
        grain and the one on the lower grain swap grains; each token's displacement over
        its free flight since its last collision is added (v_before dt + g dt^2 / 2, from
        the velocity just before this collision). ``out[m]`` gets the displacements at
        each mark time passed; returns the next mark's index."""
        N = tok.size
        for e in range(times.size):
            t = times[e]
            while m < marks.size and t > marks[m]:
                out[m] = disp
                m += 1
            j = pairs[e]
            k = (j + 1) % N
            a = tok[k]
            b = tok[j]
            dt = t - t_last[a]
            disp[a] += v_up[e] * dt + 0.5 * g * dt * dt
            t_last[a] = t
            dt = t - t_last[b]
            disp[b] += v_lo[e] * dt + 0.5 * g * dt * dt
            t_last[b] = t
            tok[k] = b
            tok[j] = a
        return m

    return track


def token_speeds(mu: float, nu: float, N: int, seed: int, T: float = 4000.0,
                 t_skip: float = 5000.0, chunk: int = 1_000_000,
                 keep_speeds: bool = False) -> dict:
    """Each velocity token's mean speed (in sqrt(g / rho), downward positive) over the
    first T/4, T/2 and T time units after ``t_skip``, from the paper's start; the two
    lanes split at the largest gap of the sorted speeds over T (no threshold): the slow
    lane's size and speed, the fast lane's speed, and the gap against the lanes' own
    widths (``speeds``: every token's, sorted, if ``keep_speeds``)."""
    p = Params(N=N, mu=mu, nu=nu, rho=100.0, seed=seed)
    sim = Simulation(p)
    sim.run(t_skip)
    t0 = sim.time
    track = _token_tracker()
    tok, t_last, disp = np.arange(N), np.full(N, t0), np.zeros(N)
    marks = t0 + T * np.array([0.25, 0.5, 1.0])
    out = np.zeros((marks.size, N))
    m = 0
    while m < marks.size:
        log = sim.record_events(chunk)
        if len(log) == 0:
            raise RuntimeError(f"no collisions left at ({mu}, {nu}), seed {seed}")
        m = track(log.time, log.pair, log.v_upper, log.v_lower, p.g, tok, t_last, disp,
                  marks, out, m)
    unit = math.sqrt(p.g / p.rho)
    speeds = -out / (marks - t0)[:, None] / unit
    v = np.sort(speeds[-1])
    k = int(np.argmax(np.diff(v)))  # the largest gap: slow lane v[:k+1], fast v[k+1:]
    slow, fast = v[:k + 1], v[k + 1:]
    width = max(float(slow.std()), float(fast.std()))
    return {"mu": mu, "nu": nu, "N": N, "seed": seed, "T": T,
            "flow_rate": float(speeds[-1].mean()),
            "token_std": [float(x.std()) for x in speeds], "T_marks": (T * np.array(
                [0.25, 0.5, 1.0])).tolist(),
            "n_slow": int(slow.size), "v_slow": float(slow.mean()),
            "v_fast": float(fast.mean()), "gap": float(v[k + 1] - v[k]),
            "lane_width": width, "gap_over_width": float((v[k + 1] - v[k]) / width)
            if width > 0 else math.inf,
            **({"speeds": v.tolist()} if keep_speeds else {})}


def lanes_part(n_seeds: int = 8) -> list[dict]:
    """:func:`token_speeds` on the diagonal (mu = 0.1 ... 0.9, every seed) and 0.05 and
    0.01 below it at mu = 0.3 (two seeds)."""
    out = []
    every = range(1, n_seeds + 1)
    for mu, nu, N, seeds in ([(m, m, 1000, every) for m in (0.1, 0.3, 0.5, 0.7, 0.9)]
                             + [(0.3, 0.29, 1000, (1, 2)), (0.3, 0.25, 1000, (1, 2))]
                             + [(0.3, 0.3, n, every) for n in (500, 2000, 4000, 8000)]):
        for s in seeds:
            r = token_speeds(mu, nu, N, s, keep_speeds=s == 1 and N == 1000)
            out.append(r)
            print(f"  lanes ({mu}, {nu}) N = {N} seed {s}: flow {r['flow_rate']:.4f}, token spread "
                  + " ".join(f"{x:.3f}" for x in r["token_std"])
                  + f"; slow lane {r['n_slow']} at {r['v_slow']:.3f}, fast at "
                  f"{r['v_fast']:.3f}, gap / width {r['gap_over_width']:.3g}", flush=True)
    return out


def lane_summary(lanes: list[dict]) -> list[dict]:
    """Per (mu, nu): how frozen the tokens' speeds are (their spread over T against that
    over T/4: 1 if frozen, 0.5 if they converge as T^-1/2), how sharp the two lanes are,
    the slow lane's share, and, where there are 4 or more seeds, how much of the seeds'
    flow rates a straight line in the slow lane's share explains (R^2) and the lane
    balance (v_slow / v_fast) / (n_slow / n_fast) (1 if each token's pass rate times its
    speed is the same in both lanes).

    ``meeting_law`` (on the diagonal): a token that gains g per time unit and loses a
    factor nu at each meeting has the mean speed g (1 + nu) / (2 (1 - nu) r) if it meets
    others at regular intervals 1 / r, and 2 / (1 + nu) times that at Poisson times; a
    token of one lane meets the other lane's n tokens at r = n (v_fast - v_slow) / L. The
    measured lane speed over the regular-meeting value, per lane."""
    out = []
    for key in dict.fromkeys((r["mu"], r["nu"], r["N"]) for r in lanes):
        rs = [r for r in lanes if (r["mu"], r["nu"], r["N"]) == key]
        f = np.array([r["n_slow"] / r["N"] for r in rs])
        q = np.array([r["flow_rate"] for r in rs])
        g = [r["gap_over_width"] for r in rs]
        row = {"mu": key[0], "nu": key[1], "N": key[2], "runs": len(rs),
               "slow_fraction_std": float(f.std(ddof=1)) if len(rs) > 1 else math.nan,
               "spread_change": float(np.median([r["token_std"][-1] / r["token_std"][0]
                                                 for r in rs])),
               "gap_over_width": [float(min(g)), float(max(g))],
               "slow_fraction": [float(f.min()), float(f.max())]}
        if len(rs) >= 4 and np.ptp(f) > 0:
            b, a = np.polyfit(f, q, 1)
            resid = q - (a + b * f)
            bal = [(r["v_slow"] / r["v_fast"]) / (r["n_slow"] / (r["N"] - r["n_slow"]))
                   for r in rs]
            row.update(slope=float(b), intercept=float(a),
                       r2=float(1.0 - resid.var() / q.var()),
                       balance=[float(min(bal)), float(max(bal))])
        if key[0] == key[1]:
            # a lane's mean speed against that of a token that meets the other lane's
            # tokens at regular intervals (1) or at Poisson times (2 / (1 + nu))
            per = (1.0 + key[1]) / (2.0 * (1.0 - key[1]))
            ks, kf = [], []
            for r in rs:
                n_s, n_f, du = r["n_slow"], r["N"] - r["n_slow"], r["v_fast"] - r["v_slow"]
                ks.append(r["v_slow"] * du / (per * r["N"] / n_f))
                kf.append(r["v_fast"] * du / (per * r["N"] / n_s))
            row["meeting_law"] = {"slow": [float(min(ks)), float(max(ks))],
                                  "fast": [float(min(kf)), float(max(kf))],
                                  "poisson": 2.0 / (1.0 + key[1])}
            if len(rs) >= 4:  # each seed's flow rate from its share alone, one law per mu
                K_s, K_f = float(np.median(ks)), float(np.median(kf))
                x = f
                ratio = (K_s / K_f) * x / (1.0 - x)  # v_slow / v_fast
                v_f = np.sqrt(K_f * per / (x * (1.0 - ratio)))
                pred = v_f * (x * ratio + 1.0 - x)
                row["meeting_law"].update(
                    K_slow=K_s, K_fast=K_f,
                    r2=float(1.0 - np.mean((pred - q) ** 2) / q.var()))
        out.append(row)
    return out


def observables_part(n_seeds: int = 8) -> list[dict]:
    """The spread over starts of the plane's observables (flow rate, Fano factor, cold
    ratio) at N = 1000, measured exactly as the full atlas's plane measures a point."""
    from grainpipe.atlas.points import atlas_point
    from grainpipe.store import point_seed

    out = []
    for mu in (0.3, 0.5, 0.7):
        for nu in (mu, round(mu - 0.05, 10)):
            rs = [atlas_point(mu, nu, 1000, seed=point_seed(1 + k, mu, nu), t_run=2000.0,
                              t_therm_max=2e5, target_rel_err=0.03) for k in range(n_seeds)]
            row = {"mu": mu, "nu": nu, "N": 1000, "seeds": n_seeds}
            for key, err in (("flow_rate", "flow_rate_err"), ("fano", "fano_err"),
                             ("cold_ratio", None)):
                v = np.array([r[key] for r in rs])
                row[key] = v.tolist()
                row[f"{key}_mean"] = float(v.mean())
                row[f"{key}_seed_std"] = float(v.std(ddof=1))
                if err:
                    row[f"{key}_run_err"] = float(np.median([r[err] for r in rs]))
            out.append(row)
            print(f"  observables ({mu}, {nu}): flow {row['flow_rate_seed_std']:.2g} "
                  f"(run {row['flow_rate_run_err']:.2g}), F {row['fano_seed_std']:.2g} "
                  f"(run {row['fano_run_err']:.2g}), cold ratio "
                  f"{row['cold_ratio_seed_std']:.2g}", flush=True)
    return out


def steady_value(run: dict, skip: float = 1000.0) -> tuple[float, float]:
    """Mean of a run's windows after ``skip`` time units and its error (the windows'
    scatter over the square root of their number: they are long against the flow's
    correlation time off the diagonal)."""
    f = np.asarray(run["flow"])[np.asarray(run["t"]) > skip]
    return float(f.mean()), float(f.std(ddof=1) / math.sqrt(f.size))


def spread(runs: list[dict]) -> dict:
    """Between-seed spread of the steady flow rate against the runs' own errors: their
    ratio is about 1 for an ergodic steady state, >> 1 where each run keeps its own."""
    vals = [steady_value(r) for r in runs]
    m = np.array([v for v, _ in vals])
    e = np.array([err for _, err in vals])
    return {"mean": float(m.mean()), "seed_std": float(m.std(ddof=1)),
            "seed_rel": float(m.std(ddof=1) / m.mean()), "run_err": float(np.median(e)),
            "ratio": float(m.std(ddof=1) / np.median(e)), "values": m.tolist(),
            "errors": e.tolist()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--out", default="data/diagonal-memory")
    ap.add_argument("--redraw", action="store_true",
                    help="compute nothing: the fits, figure and report from OUT's JSON")
    ap.add_argument("--periodic-only", action="store_true",
                    help="compute only the recurrence part, into OUT's JSON")
    ap.add_argument("--observables-only", action="store_true",
                    help="compute only the observables part, into OUT's JSON")
    ap.add_argument("--lanes-only", action="store_true",
                    help="compute only the lanes part, into OUT's JSON")
    a = ap.parse_args()
    if a.seeds < 4:
        ap.error(f"--seeds must be at least 4 (the memory part uses 4), got {a.seeds}")
    out = Path(a.out)
    partial = a.redraw or a.periodic_only or a.observables_only or a.lanes_only
    if partial and not (out / "diagonal_memory.json").is_file():
        ap.error(f"--redraw and --*-only need {out / 'diagonal_memory.json'}, which "
                 "does not exist: run without them first")
    if partial:
        res = json.loads((out / "diagonal_memory.json").read_text())
        if a.periodic_only:
            res["periodic"] = periodic_part(list(range(1, a.seeds + 1)))
        if a.observables_only:
            res["observables"] = observables_part(a.seeds)
        if a.lanes_only:
            res["lanes"] = lanes_part(a.seeds)
        res["memory_fits"] = memory_fits(res["memory"])
        write_text_atomic(out / "diagonal_memory.json", json.dumps(res, indent=1) + "\n")
        figure(res, out / "diagonal_memory.png")
        report(res)
        return
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(1, a.seeds + 1))
    t_start = time.perf_counter()

    def runs(mu, nu, N, t_end, window, **kw):
        rs = [flow_windows(mu, nu, N, s, t_end, window, **kw) for s in seeds]
        print(f"  mu={mu} nu={nu} N={N} {kw or ''}: {spread(rs)['ratio']:.1f} x "
              f"({time.perf_counter() - t_start:.0f} s)", flush=True)
        return rs

    res: dict = {"description": __doc__.split("\n\n")[0], "grainpipe_version": __version__,
                 "rho": 100.0, "start": "the paper's (Params defaults)", "seeds": list(seeds)}
    res["diagonal"] = []
    for mu in (0.1, 0.3, 0.5, 0.7, 0.9):
        for nu in (mu, round(mu - 0.05, 10)):
            rs = runs(mu, nu, 1000, 6000.0, 500.0)
            res["diagonal"].append({"mu": mu, "nu": nu, "N": 1000, **spread(rs)})
    # the same seeds' values after 1e5 time units: frozen, or relaxing slowly?
    late = []
    for s in (1, 4):
        r = flow_windows(0.3, 0.3, 1000, s, 1.0e5, 5000.0)
        late.append({"seed": s, "t": r["t"], "flow": r["flow"]})
    res["late"] = late
    res["sizes"] = []
    for N in (500, 1000, 2000, 4000, 8000):
        rs = runs(0.3, 0.3, N, 4000.0, 500.0)
        res["sizes"].append({"N": N, **spread(rs)})
    res["memory"] = []
    for delta in (3e-2, 1e-2, 3e-3, 1e-3, 3e-4, 1e-4):
        nu = round(0.3 - delta, 10)
        t_end = max(1.0e5, 100.0 / delta)  # >= 50 correlation times if tau ~ 1 / delta
        rs = [flow_windows(0.3, nu, 1000, s, t_end, 50.0) for s in seeds[:4]]
        est = [mean_with_error(np.asarray(r["flow"])[20:]) for r in rs]
        m = np.array([e.mean for e in est])
        res["memory"].append({
            "mu": 0.3, "nu": nu, "delta": delta, "N": 1000, "t_end": t_end,
            "tau": [e.tau * 50.0 for e in est], "mean": m.tolist(),
            "err": [e.err for e in est], "seed_std": float(m.std(ddof=1)),
            "ratio": float(m.std(ddof=1) / np.median([e.err for e in est])),
            "reliable": [e.reliable for e in est]})
        print(f"  mu=0.3 nu={nu}: tau {np.median(res['memory'][-1]['tau']):.3g}, ratio "
              f"{res['memory'][-1]['ratio']:.1f} ({time.perf_counter() - t_start:.0f} s)",
              flush=True)
    res["rules"] = []
    for kw in ({"t_c": 0.0}, {"t_c": 1e-6}, {"t_c": 1e-6, "tc_rule": "mu"}):
        try:
            rs = runs(0.3, 0.3, 1000, 6000.0, 500.0, **kw)
        except CollapseError as exc:  # a collapse without the TC model is a result too
            res["rules"].append({**{k: str(v) for k, v in kw.items()}, "error": str(exc)})
            continue
        res["rules"].append({**{k: str(v) for k, v in kw.items()}, **spread(rs)})
    res["memory_fits"] = memory_fits(res["memory"])
    res["periodic"] = periodic_part(seeds)
    res["observables"] = observables_part(a.seeds)
    res["lanes"] = lanes_part(a.seeds)
    res["wall_s"] = time.perf_counter() - t_start
    write_text_atomic(out / "diagonal_memory.json", json.dumps(res, indent=1) + "\n")
    figure(res, out / "diagonal_memory.png")
    report(res)


def memory_fits(memory: list[dict]) -> list[dict]:
    """The correlation time as ``A delta^-c`` (each run a point, unweighted: the error is
    their scatter), over every delta and over delta <= 1e-3, with the runs whose time is
    reliable by the package's rule (a run of at least 50 correlation times) counted."""
    fits = []
    for name, sel in (("all", memory), ("delta <= 1e-3", [d for d in memory
                                                         if d["delta"] <= 1e-3])):
        x = [d["delta"] for d in sel for _ in d["tau"]]
        y = [t for d in sel for t in d["tau"]]
        fit = fit_power_law(x, y, None, law="delta^-c")
        if fit is not None:
            fits.append({"deltas": name, **fit,
                         "reliable_runs": sum(sum(d["reliable"]) for d in sel),
                         "runs": len(y)})
    return fits


def report(res: dict) -> None:
    print("between-seed spread of the flow rate / each run's error:")
    for d in res["diagonal"]:
        print(f"  ({d['mu']}, {d['nu']}): {d['mean']:.4f}, seeds {d['seed_rel'] * 100:.2f} %"
              f", run error {d['run_err']:.2g}: ratio {d['ratio']:.1f}")
    for d in res["sizes"]:
        print(f"  (0.3, 0.3) N = {d['N']}: seeds {d['seed_rel'] * 100:.2f} %, ratio "
              f"{d['ratio']:.1f}")
    for d in res["rules"]:
        print("  (0.3, 0.3)", {k: v for k, v in d.items() if k in ("t_c", "tc_rule")},
              d.get("error") or f"seeds {d['seed_rel'] * 100:.2f} %, ratio {d['ratio']:.1f}")
    for d in res["late"]:
        print(f"  seed {d['seed']} windows of 5000 to 1e5:",
              " ".join(f"{v:.4f}" for v in d["flow"]))
    for d in res["memory"]:
        print(f"  nu = 0.3 - {d['delta']:g}: correlation time of the flow rate "
              + ", ".join(f"{t:.3g}" for t in d["tau"])
              + f" (4 seeds; {sum(d['reliable'])} of them long enough by the 50 tau "
              f"rule); between-seed spread / error {d['ratio']:.1f}")
    for d in res.get("periodic", []):
        print(f"  ({d['mu']}, {d['nu']}) N = {d['N']} seed {d['seed']}: momentum "
              f"autocorrelation {d['peak']:.3f} at a lag of {d['lag']:g}")
    for d in res.get("observables", []):
        print(f"  ({d['mu']}, {d['nu']}) plane measurement, {d['seeds']} starts: flow rate "
              f"{d['flow_rate_mean']:.4f} spread {d['flow_rate_seed_std']:.2g} (a run's "
              f"error {d['flow_rate_run_err']:.2g}); F {d['fano_mean']:.3f} spread "
              f"{d['fano_seed_std']:.2g} (a run's error {d['fano_run_err']:.2g}); cold "
              f"ratio {d['cold_ratio_mean']:.3f} spread {d['cold_ratio_seed_std']:.2g}")
    for row in lane_summary(res.get("lanes", [])):
        print(f"  lanes ({row['mu']}, {row['nu']}) N = {row['N']}, {row['runs']} seeds: "
              f"slow lane's share {row['slow_fraction_std']:.2g} between seeds; token spread "
              f"T/4 -> T x {row['spread_change']:.2f} (frozen: 1, mixing: 0.5), gap / lane "
              f"width {row['gap_over_width'][0]:.3g}-{row['gap_over_width'][1]:.3g}, slow "
              f"lane {row['slow_fraction'][0]:.3f}-{row['slow_fraction'][1]:.3f} of the "
              f"tokens" + (f"; flow rate = a + b f_slow: b = {row['slope']:.2f}, explains "
                           f"{row['r2'] * 100:.0f} % of the seeds' variance; (v_slow / "
                           f"v_fast) / (n_slow / n_fast) = {row['balance'][0]:.2f}-"
                           f"{row['balance'][1]:.2f}" if "slope" in row else "")
              + (f"; lane speed / regular-meeting law: slow {ml['slow'][0]:.2f}-"
                 f"{ml['slow'][1]:.2f}, fast {ml['fast'][0]:.2f}-{ml['fast'][1]:.2f} "
                 f"(Poisson meetings: {ml['poisson']:.2f})"
                 + (f", the two laws with one constant each predict the seeds' flow rates "
                    f"from the share with R^2 = {ml['r2']:.2f}" if "r2" in ml else "")
                 if (ml := row.get("meeting_law")) else ""))
    for f in res.get("memory_fits", []):
        print(f"  correlation time = A delta^-c over {f['deltas']}: c = {f['exponent']:.2f} "
              f"± {f['exponent_err']:.2f}, A = {f['prefactor']:.3g} ({f['runs']} runs, "
              f"{f['reliable_runs']} reliable)")


def figure(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lanes = res.get("lanes", [])
    fig, axs = plt.subplots(2 if lanes else 1, 3, figsize=(12, 7.2 if lanes else 3.6),
                            squeeze=False)
    ax = axs[0]
    for d in res["diagonal"]:
        on = d["mu"] == d["nu"]
        x = d["mu"] + (0.0 if on else 0.012)
        ax[0].errorbar([x] * len(d["values"]), d["values"], yerr=d["errors"], fmt="o",
                       ms=3, color="C3" if on else "C0",
                       label=None if d["mu"] != 0.1 else ("nu = mu" if on else
                                                          "nu = mu - 0.05"))
    ax[0].set_xlabel(r"$\mu$")
    ax[0].set_ylabel("flow rate of each seed (natural units)")
    ax[0].set_title("each seed's steady flow rate, N = 1000", fontsize=9)
    ax[0].legend(fontsize=7)
    N = np.array([d["N"] for d in res["sizes"]])
    rel = np.array([d["seed_rel"] for d in res["sizes"]])
    err = np.array([d["run_err"] / d["mean"] for d in res["sizes"]])
    ax[1].loglog(N, rel, "o-", color="C3", label="between seeds")
    ax[1].loglog(N, err, "s--", color="C7", label="each run's error")
    ax[1].loglog(N, rel[0] * (N / N[0]) ** -0.5, ":", color="k", lw=0.8,
                 label=r"$\propto N^{-1/2}$")
    ax[1].set_xticks(N, [str(n) for n in N], minor=False)
    ax[1].set_xticks([], minor=True)
    ax[1].set_xlabel("N")
    ax[1].set_ylabel("relative spread of the flow rate")
    ax[1].set_title(r"on the diagonal ($\mu = \nu = 0.3$)", fontsize=9)
    ax[1].legend(fontsize=7)
    dl = np.array([d["delta"] for d in res["memory"]])
    for d in res["memory"]:
        for t, ok in zip(d["tau"], d["reliable"], strict=True):
            ax[2].loglog([d["delta"]], [t], "o", ms=3, color="C0",
                         mfc="C0" if ok else "none")
    fit = next((f for f in res.get("memory_fits", []) if f["deltas"] != "all"), None)
    if fit:
        xs = np.geomspace(*fit["range"], 20)
        ax[2].loglog(xs, fit["prefactor"] * xs ** -fit["exponent"], "-", color="C0", lw=0.8,
                     label=f"$\\delta^{{-{fit['exponent']:.2f} \\pm "
                           f"{fit['exponent_err']:.2f}}}$")
    ax[2].loglog(dl, 1.0 / dl, ":", color="k", lw=0.8, label=r"$1/\delta$")
    ax[2].set_xlabel(r"$\delta = \mu - \nu$ ($\mu = 0.3$, N = 1000)")
    ax[2].set_ylabel("correlation time of the flow rate")
    ax[2].set_title("below the diagonal: how long a run remembers\n(open: run shorter "
                    "than 50 correlation times)", fontsize=9)
    ax[2].legend(fontsize=7)
    if lanes:
        _lane_panels(axs[1], lanes)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def _lane_panels(ax, lanes: list[dict]) -> None:
    diag = [r for r in lanes if r["mu"] == r["nu"] and r["N"] == 1000]
    off = [r for r in lanes if r["mu"] != r["nu"]]
    mus = sorted({r["mu"] for r in diag})
    for i, mu in enumerate(mus):
        rs = [r for r in diag if r["mu"] == mu]
        f = np.array([r["n_slow"] / r["N"] for r in rs])
        q = np.array([r["flow_rate"] for r in rs])
        ax[0].plot(f - f.mean(), (q - q.mean()) / q.mean(), "o", ms=4, color=f"C{i}",
                   label=f"$\\mu = \\nu = {mu}$ (slow lane {f.mean():.2f})")
    ax[0].axhline(0.0, color="k", lw=0.5)
    ax[0].axvline(0.0, color="k", lw=0.5)
    ax[0].set_xlabel("slow lane's share of the tokens, from its mean over seeds")
    ax[0].set_ylabel("relative flow rate, from its mean over seeds")
    ax[0].set_title("on the diagonal each seed's flow rate is set by\nthe size of its slow "
                    "lane (8 seeds, N = 1000)", fontsize=9)
    ax[0].legend(fontsize=6)
    for r in diag[:1] + [r for r in diag if r["mu"] == 0.9][:1] + off:
        on = r["mu"] == r["nu"]
        ax[1].loglog(r["T_marks"], r["token_std"], "o-" if on else "s--", ms=3,
                     color="C3" if on else "C0",
                     label=f"({r['mu']}, {r['nu']}) seed {r['seed']}")
    T = np.array(diag[0]["T_marks"]) if diag else np.array([1000.0, 4000.0])
    ref = off[0]["token_std"][0] if off else 1.0
    ax[1].loglog(T, ref * (T / T[0]) ** -0.5, ":", color="k", lw=0.8, label=r"$T^{-1/2}$")
    ax[1].set_xlabel("averaging time T")
    ax[1].set_ylabel("spread of the tokens' mean speeds")
    ax[1].set_title("frozen on the diagonal, mixing off it", fontsize=9)
    ax[1].set_ylim(top=ax[1].get_ylim()[1] * 6)
    ax[1].legend(fontsize=6, loc="upper center", ncol=2)
    for r, c in ((next((r for r in diag if r["mu"] == 0.3), None), "C3"),
                 (next((r for r in off if r["nu"] == 0.29), None), "C0")):
        if r is None:
            continue
        ax[2].hist(r.get("speeds", []), bins=np.linspace(0.0, 3.5, 71), color=c, alpha=0.6,
                   label=f"({r['mu']}, {r['nu']}): slow lane {r['n_slow']}, gap / width "
                         f"{r['gap_over_width']:.3g}")
    ax[2].set_yscale("log")
    ax[2].set_ylim(0.5, 2e4)
    ax[2].set_xlabel("a token's mean speed over T = 4000")
    ax[2].set_ylabel("tokens")
    ax[2].set_title("two lanes on the diagonal, one off it (seed 1)", fontsize=9)
    ax[2].legend(fontsize=7)


if __name__ == "__main__":
    main()
