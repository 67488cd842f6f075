"""What the measured studies of validation/ share: seed means with standard errors, and
writing their data (JSON) and figure (PNG) side by side."""

from __future__ import annotations

import json
import math

import numpy as np


def seed_mean(values) -> tuple[float, float]:
    """Mean over seeds of the finite ``values`` and its standard error (nan where there
    are fewer than 2)."""
    a = np.array([x for x in values if x is not None and math.isfinite(x)])
    if a.size == 0:
        return math.nan, math.nan
    return float(a.mean()), (float(a.std(ddof=1) / math.sqrt(a.size)) if a.size > 1
                             else math.nan)


def scatter_band(starts: int) -> tuple[float, float]:
    """Where the standard deviation of ``starts`` values over their true error falls 95 %
    of the time if that error holds (chi-squared with ``starts - 1`` degrees of freedom)."""
    from scipy.stats import chi2

    k = starts - 1
    lo, hi = np.sqrt(chi2.ppf([0.025, 0.975], k) / k)
    return float(lo), float(hi)


def pyplot():
    """matplotlib's pyplot on the file-only Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write(data: dict, out: str, plot) -> None:
    """``OUT.json`` from ``data`` and ``OUT.png`` by ``plot(data, out)``."""
    with open(out + ".json", "w") as fh:
        json.dump(data, fh, indent=1)
    plot(data, out)
    print(f"wrote {out}.png and {out}.json")


def load(out: str) -> dict:
    """The data of ``OUT.json`` (to redraw its figure)."""
    with open(out + ".json") as fh:
        return json.load(fh)


def parser(doc: str, out: str, *, seeds: int = 3, t_run: float = 4000.0,
           grains: int = 2000):
    """The options every study takes (``--seeds --t-run --grains --workers --out
    --replot``), with its defaults; ``doc`` is the script's docstring."""
    import argparse

    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=seeds)
    ap.add_argument("--t-run", type=float, default=t_run)
    ap.add_argument("--grains", type=int, default=grains)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=out)
    ap.add_argument("--replot", action="store_true", help="redraw OUT.png from OUT.json")
    return ap


def sites_arg(text: str) -> list[tuple[float, float]]:
    """``--sites mu:nu,mu:nu,...`` as an argparse type: the (mu, nu) pairs, each in (0, 1];
    anything else is one line naming the value (argparse exits with status 2).

    >>> sites_arg("0.1:0.3,0.05:0.2")
    [(0.1, 0.3), (0.05, 0.2)]
    """
    import argparse

    out = []
    for site in text.split(","):
        try:
            mu, nu = (float(a) for a in site.split(":"))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{site!r} is not mu:nu (two numbers, e.g. 0.1:0.3)") from None
        if not (0 < mu <= 1 and 0 < nu <= 1):
            raise argparse.ArgumentTypeError(f"{site!r}: mu and nu must be in (0, 1]")
        out.append((mu, nu))
    return out


def int_list(text: str, minimum: int, name: str) -> list[int]:
    """``NAME,NAME,...`` as integers of at least ``minimum`` (an argparse type's body):
    else one line naming the value.

    >>> int_list("2,4", 1, "k")
    [2, 4]
    """
    import argparse

    try:
        out = [int(n) for n in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not {name},{name},... (integers)") from None
    if min(out) < minimum:
        raise argparse.ArgumentTypeError(
            f"{text!r}: every {name} must be at least {minimum}")
    return out


def thresholds(text: str) -> list[float]:
    """``Z,Z,...``: positive thresholds in combined errors (``inf``: the rule off), an
    argparse type (else one line naming the value).

    >>> thresholds("2,inf")
    [2.0, inf]
    """
    import argparse

    try:
        zs = [float(v) for v in text.split(",")]
    except ValueError:
        zs = []
    if not zs or any(not z > 0 for z in zs):
        raise argparse.ArgumentTypeError(
            f"{text!r}: give positive thresholds separated by ',', e.g. '1.5,2,3'")
    return zs


def apart(p: dict, q: dict, key: str) -> float:
    """``|p - q|`` of two atlas sites' ``key`` in combined errors (its ``KEY_err``; nan
    where an error is missing)."""
    import math

    e = math.hypot(p.get(f"{key}_err") or math.nan, q.get(f"{key}_err") or math.nan)
    return abs(p[key] - q[key]) / e if e > 0 else math.nan


def replay_args(doc: str, zs: list[float], out: str):
    """The arguments of a replay of the full plane's store at other thresholds
    (``--z --store --out --replot``; scatter_rule.py, late_rule.py), parsed and checked:
    ``doc`` is the script's docstring, ``zs`` and ``out`` the defaults."""
    import argparse
    from pathlib import Path

    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    spelled = ",".join(f"{z:g}" for z in zs)
    ap.add_argument("--z", type=thresholds, default=zs,
                    help=f"thresholds in combined errors, e.g. {spelled} (default)")
    ap.add_argument("--store", default="data/atlas-full",
                    help="the atlas's output directory (default data/atlas-full)")
    ap.add_argument("--out", default=out)
    ap.add_argument("--replot", action="store_true", help="redraw OUT.png from OUT.json")
    args = ap.parse_args()
    if not args.replot and not (Path(args.store) / "points" / "full" / "plane").is_dir():
        ap.error(f"--store {args.store}: no full-mode plane store there "
                 "(points/full/plane)")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    return args


def longer_t_c(t_c: float | None) -> float | None:
    """The atlas's next TC duration longer than ``t_c`` (None: the default one), the one a
    run goes on with after a CollapseError (``AtlasMode.collapse_t_c``); None if none is
    left.

    >>> longer_t_c(None), longer_t_c(1e-8), longer_t_c(1e-7)
    (1e-08, 1e-07, None)
    """
    from grainpipe.atlas.modes import MODES
    from grainpipe.schema import by_key

    now = t_c or by_key("t_c").default
    return next((t for t in MODES["full"].collapse_t_c if t > now), None)


def watch(sim, t_end: float, window: float, snap_every: float, snapshot,
          record: dict | None = None) -> dict:
    """Run ``sim`` on by ``t_end`` in windows of ``window`` time units: the free-fall
    ratio R of each window (its mean momentum, sampled every ~2.5 time units; R = 1 for
    one shock, :func:`grainpipe.freefall.free_fall_ratio`) and, every ``snap_every``,
    the dict ``snapshot(sim)`` with the time first.

    Returns ``{"t", "R", "snapshots"}``, the lists of ``record`` (fresh ones if None),
    filled as the run goes: after a CollapseError the caller's ``record`` holds what was
    measured before it.
    """
    from grainpipe.freefall import free_fall_ratio

    rec = record if record is not None else {"t": [], "R": [], "snapshots": []}
    p = sim.params
    per = max(1, round(window / 2.5))
    every = max(1, round(snap_every / window))
    for w in range(round(t_end / window)):
        s = sim.sample(window / per, per)
        rec["t"].append(window * (w + 1))
        rec["R"].append(free_fall_ratio(s.momentum.mean() / p.N, p.L, p.g))
        if (w + 1) % every == 0:
            rec["snapshots"].append({"t": rec["t"][-1], **snapshot(sim)})
    return rec


def grains_arg(text: str) -> list[int]:
    """``--grains N,N,...`` as an argparse type: integers of at least 2, else one line
    naming the value.

    >>> grains_arg("500,1000")
    [500, 1000]
    """
    return int_list(text, 2, "N")


def run_all(one, jobs: list, workers: int) -> list:
    """``[one(job) for job in jobs]`` on ``workers`` processes (one: in this process), in
    order, with a progress bar and an ETA on stderr."""
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    if workers == 1:
        return [one(j) for j in tqdm(jobs, unit="run", smoothing=0.1)]
    with ProcessPoolExecutor(workers) as pool:
        return list(tqdm(pool.map(one, jobs), total=len(jobs), unit="run", smoothing=0.1))


def replot_or_run(args, run, plot) -> None:
    """``--replot``: redraw ``OUT.png`` from ``OUT.json``; else ``write(run(args), ...)``."""
    if args.replot:
        plot(load(args.out), args.out)
    else:
        write(run(args), args.out, plot)
