"""Prefetching of the next event's data: events/s against the number of queue levels
prefetched (0 = off), alternated in one process so that all settings see the same load.

Usage::

    python benchmarks/bench_prefetch.py [--sizes 1000,100000,1000000] [--levels 0,1,2,3,4]
                                        [--events 3000000] [--repeat 3]

Same collisions whatever the setting (the kernel checks nothing differently; the tests
compare the event sequences). The default of :class:`grainpipe.Simulation` is chosen from
this table: see docs/performance.md.
"""

from __future__ import annotations

import argparse
import statistics
import time

from grainpipe import Params, Simulation
from grainpipe._kernel import default_prefetch
from grainpipe.benchmark import warm_up


def rate(N: int, events: int, levels: int) -> float:
    sim = Simulation(Params(N=N, mu=0.5, nu=0.9, seed=1, t_c=1e-9), prefetch=levels)
    t0 = time.perf_counter()
    sim.step(events)
    return events / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="1000,100000,1000000")
    ap.add_argument("--levels", default="0,1,2,3,4")
    ap.add_argument("--events", type=int, default=3_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    warm_up()
    levels = [int(x) for x in args.levels.split(",")]
    print(f"{'N':>9} {'default':>8} " + " ".join(f"{'pf=' + str(lv):>10}" for lv in levels))
    for N in (int(x) for x in args.sizes.split(",")):
        rates = {lv: [] for lv in levels}
        for _ in range(args.repeat):
            for lv in levels:
                rates[lv].append(rate(N, args.events, lv))
        print(f"{N:>9} {default_prefetch(N):>8} "
              + " ".join(f"{statistics.median(rates[lv]):>10.3e}" for lv in levels), flush=True)


if __name__ == "__main__":
    main()
