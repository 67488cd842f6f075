"""Observation overhead: the paper's spectrum run sampled versus unobserved.

Usage::

    python benchmarks/bench_sampling.py [--t-run 100000] [--repeat 5]

System of the paper's Fig. 1d / Fig. 4 (N = 100, L = 1, g = 0.01, mu = 0.30, nu = 0.85),
thermalized to t = 1000, then run for ``--t-run``: (a) unobserved, (b) sampling the window
density (and momentum, energy, crossings) 10 times per time unit, (c) the full
:class:`grainpipe.observables.Measurement`, (d) with snapshots of all grains at the same
rate. Medians of ``--repeat`` runs, each against (a) measured in the same round.
"""

from __future__ import annotations

import argparse
import statistics
import time

from grainpipe import Params, Simulation
from grainpipe.benchmark import warm_up
from grainpipe.observables import Measurement

P = Params(N=100, mu=0.30, nu=0.85, L=1.0, g=0.01, seed=1)


def _fresh() -> Simulation:
    return Simulation(P).run(1000.0)


def bare(T):
    sim = _fresh()
    t0 = time.perf_counter()
    sim.advance(T)
    return time.perf_counter() - t0, sim.events


def window(T):
    sim = _fresh()
    t0 = time.perf_counter()
    for _ in sim.iter_samples(0.1, round(T / 0.1)):
        pass
    return time.perf_counter() - t0, sim.events


def measurement(T):
    sim = _fresh()
    t0 = time.perf_counter()
    Measurement(sample_dt=0.1).compute(sim, T)
    return time.perf_counter() - t0, sim.events


def snapshots(T):
    sim = _fresh()
    t0 = time.perf_counter()
    for _ in sim.iter_samples(0.1, round(T / 0.1), snapshots=True):
        pass
    return time.perf_counter() - t0, sim.events


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-run", type=float, default=1e5)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    warm_up()
    for f in (window, measurement, snapshots):  # compile the sampling paths
        f(10.0)
    ratios = {f.__name__: [] for f in (window, measurement, snapshots)}
    base = []
    for _ in range(args.repeat):
        b, events = bare(args.t_run)
        base.append(b)
        for f in (window, measurement, snapshots):
            w, e = f(args.t_run)
            assert e == events, "observation changed the dynamics"
            ratios[f.__name__].append(w / b)
    print(f"unobserved: {events} collisions in {statistics.median(base):.3f} s "
          f"({events / statistics.median(base):.3e} events/s), "
          f"{round(args.t_run / 0.1)} samples")
    for name, r in ratios.items():
        print(f"{name:>12}: {statistics.median(r):.3f} x unobserved "
              f"(runs: {', '.join(f'{x:.3f}' for x in r)})")


if __name__ == "__main__":
    main()
