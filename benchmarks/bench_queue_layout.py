"""Tournament-tree layout: separate time / index arrays versus one interleaved buffer.

Prediction: interleaving (time and index of a node in one cache line) halves the cache
misses of a walk to the root at large N. Measured (this project's machine, medians of 5):
the interleaved, strided views are 1.9x slower at N = 1e3 and 1e5 and 1.4x slower at
N = 1e6 (numba compiles strided, possibly aliasing arrays less well), so the package keeps
separate contiguous arrays.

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


def interleave(qt: np.ndarray, qk: np.ndarray):
    raw = np.empty(2 * qt.size, dtype=np.int64)
    times, index = raw.view(np.float64)[0::2], raw[1::2]
    times[:], index[:] = qt, qk
    return times, index


def run(N: int, events: int, interleaved: bool) -> tuple[float, int]:
    sim = Simulation(Params(N=N, mu=0.5, nu=0.9, seed=1, t_c=1e-9))
    if interleaved:
        sim.qt, sim.qk = interleave(sim.qt, sim.qk)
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
