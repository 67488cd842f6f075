"""Kernel throughput: events per second for N = 10^2 ... 10^6 against a pure-Python baseline.

Usage::

    python benchmarks/bench_kernel.py [--sizes 100,1000,...] [--events 5000000]
                                      [--repeat 5] [--json out.json]

Every system starts as the paper's Fig. 1 (equidistant, velocities uniform on [0, 1],
L = 1, g = 0.01) with mu = 0.5, nu = 0.9 and the TC model at t_c = 1e-9 (so that a
collapse cannot end a measurement). The kernel figure is the median over ``--repeat``
fresh simulations of ``--events`` collisions, compilation excluded. The baseline is the
pure-Python reference implementation ``grainpipe.reference`` (heapq, every grain
advanced at every event: O(N) per event), run for as many events as fit in a few seconds.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from grainpipe import Params, Simulation, initial_state
from grainpipe.benchmark import warm_up
from grainpipe.reference import ReferenceSimulation


def kernel_rate(N: int, events: int, repeat: int) -> tuple[float, list[float]]:
    p = Params(N=N, mu=0.5, nu=0.9, seed=1, t_c=1e-9)
    rates = []
    for _ in range(repeat):
        sim = Simulation(p)
        t0 = time.perf_counter()
        sim.step(events)
        rates.append(sim.events / (time.perf_counter() - t0))
    return statistics.median(rates), rates


def python_rate(N: int, budget_s: float = 3.0) -> float:
    p = Params(N=N, mu=0.5, nu=0.9, seed=1)
    x, v = initial_state(p)
    ref = ReferenceSimulation(x, v, p.L, p.g, p.mu, p.nu, p.d)
    n = 0
    t0 = time.perf_counter()
    while n < 3 or time.perf_counter() - t0 < budget_s:
        ref.next_event()
        n += 1
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="100,1000,10000,100000,1000000")
    ap.add_argument("--events", type=int, default=5_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--python-budget", type=float, default=3.0,
                    help="seconds of pure-Python baseline per size")
    ap.add_argument("--json", help="also write the table to this JSON file")
    args = ap.parse_args()
    print(f"compile / cache load: {warm_up():.2f} s")
    rows = []
    print(f"{'N':>9} {'kernel ev/s (median)':>22} {'min':>10} {'max':>10} "
          f"{'python ev/s':>12} {'ratio':>8}")
    for N in (int(s) for s in args.sizes.split(",")):
        med, rates = kernel_rate(N, args.events, args.repeat)
        py = python_rate(N, args.python_budget)
        rows.append({"N": N, "kernel_events_per_s": med, "kernel_runs": rates,
                     "python_events_per_s": py, "ratio": med / py})
        print(f"{N:>9} {med:>22.3e} {min(rates):>10.3e} {max(rates):>10.3e} {py:>12.3e} "
              f"{med / py:>8.0f}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
