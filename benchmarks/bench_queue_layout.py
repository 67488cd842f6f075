"""Tournament-tree layout: separate time / index arrays versus one interleaved buffer.

Usage::

    python benchmarks/bench_queue_layout.py [--sizes 1000,100000,1000000] [--repeat 5]

Same kernel, same collisions (checked), two memory layouts of the queue, alternated in one
process so that both see the same machine load; medians of ``--repeat`` runs of
``--events`` collisions from the paper's start.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from grainpipe import Params, Simulation
from grainpipe.benchmark import warm_up


def run(N: int, events: int, interleaved: bool) -> tuple[float, int]:
    sim = Simulation(Params(N=N, mu=0.5, nu=0.9, seed=1, t_c=1e-9))
    if not interleaved:
        sim.qt, sim.qk = np.ascontiguousarray(sim.qt), np.ascontiguousarray(sim.qk)
    t0 = time.perf_counter()
    sim.step(events)
    return events / (time.perf_counter() - t0), int(sim.ic[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="1000,100000,1000000")
    ap.add_argument("--events", type=int, default=5_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    warm_up()
    for N in (int(x) for x in args.sizes.split(",")):
        run(N, 1000, False)
        run(N, 1000, True)  # compile both layouts
        rates = {False: [], True: []}
        for _ in range(args.repeat):
            for layout in (False, True):
                r, _ = run(N, args.events, layout)
                rates[layout].append(r)
        a, b = statistics.median(rates[False]), statistics.median(rates[True])
        print(f"N={N:>8}: separate {a:.3e}  interleaved {b:.3e} events/s  ratio {b / a:.3f}",
              flush=True)


if __name__ == "__main__":
    main()
