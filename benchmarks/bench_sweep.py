"""Sweep throughput: points per minute with 1 and 2 local workers (and Dask).

Usage::

    python benchmarks/bench_sweep.py [--repeat 3] [--grains 200] [--t-run 500] [--dask]

A 4 x 4 grid (mu, nu in 0.2 ... 0.8) measured with ``measure_point``; each repetition runs
the whole grid into a fresh store, so nothing is reused. Medians of ``--repeat`` runs; the
1- and 2-worker runs alternate so that both see the same machine load.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from grainpipe.benchmark import warm_up
from grainpipe.sweep import SweepSpec, run_sweep


def once(spec, workers=None, client=None) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run_sweep(spec, Path(tmp) / "s.nc", workers=workers, client=client, progress=False)
        return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--grains", type=int, default=200)
    ap.add_argument("--t-run", type=float, default=500.0)
    ap.add_argument("--dask", action="store_true", help="also a 2-worker LocalCluster")
    args = ap.parse_args()
    warm_up()
    grid = (0.2, 0.4, 0.6, 0.8)
    spec = SweepSpec(mu=grid, nu=grid, N=args.grains, t_run=args.t_run)
    n = len(grid) ** 2
    once(SweepSpec(mu=(0.5,), nu=(0.6,), N=20, t_run=20.0), workers=2)  # compile in pools
    walls = {"1 worker": [], "2 workers": []}
    for _ in range(args.repeat):
        walls["1 worker"].append(once(spec, workers=1))
        walls["2 workers"].append(once(spec, workers=2))
    if args.dask:
        from distributed import Client, LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as c, \
                Client(c) as client:
            walls["dask 2 workers"] = [once(spec, client=client) for _ in range(args.repeat)]
    base = statistics.median(walls["1 worker"])
    for name, w in walls.items():
        med = statistics.median(w)
        print(f"{name:>15}: {60 * n / med:6.1f} points/min (median of {len(w)}: "
              f"{', '.join(f'{x:.1f}' for x in w)} s), speed-up {base / med:.2f}")


if __name__ == "__main__":
    main()
