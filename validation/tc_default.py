"""Does the default TC-model duration change the measured physics? (docs/engine.md)

Measures the flow rate and N_w at fast points of the paper's plane (N = 400, rho = 100,
the paper's uniform [0, 1] start, detected thermalization) with the default
t_c = 1e-9 natural time units and with 100 times smaller and larger values, over several
seeds, and prints a table of the seed means with their standard errors.

Usage::

    python validation/tc_default.py [--seeds 4] [--t-run 5000] [--workers 2]
"""

from __future__ import annotations

import argparse
import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np

POINTS = [(0.3, 0.85), (0.5, 0.9), (0.55, 0.65), (0.8, 0.3)]
T_CS = [1e-11, 1e-9, 1e-7]


def one(args):
    mu, nu, t_c, seed, t_run, N = args
    from grainpipe import Params
    from grainpipe.experiment import run_experiment

    r = run_experiment(Params(N=N, mu=mu, nu=nu, rho=100.0, seed=seed, t_c=t_c), "auto",
                       t_run)
    return args, r.flow_rate, r.grains_per_wave, r.elastic_events, r.events_total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--t-run", type=float, default=5000.0)
    ap.add_argument("--grains", type=int, default=400)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    jobs = [(mu, nu, tc, s, a.t_run, a.grains) for mu, nu in POINTS for tc in T_CS
            for s in range(1, a.seeds + 1)]
    with ProcessPoolExecutor(a.workers) as pool:
        res = list(pool.map(one, jobs))
    print(f"N = {a.grains}, rho = 100, t_run = {a.t_run:g}, {a.seeds} seeds; mean +- standard "
          "error over seeds; TC share = regularised / all collisions")
    print(f"{'(mu, nu)':>12} {'t_c':>7} {'flow rate':>16} {'N_w':>16} {'TC share':>9}")
    for mu, nu in POINTS:
        for tc in T_CS:
            rows = [r for r in res if r[0][:3] == (mu, nu, tc)]
            q = np.array([r[1] for r in rows])
            nw = np.array([r[2] for r in rows])
            share = sum(r[3] for r in rows) / sum(r[4] for r in rows)
            sq = q.std(ddof=1) / math.sqrt(q.size)
            fin = nw[np.isfinite(nw)]
            nws = (f"{fin.mean():7.1f} +- {fin.std(ddof=1) / math.sqrt(fin.size):4.1f}"
                   if fin.size > 1 else "inf" if fin.size == 0 else f"{fin[0]:.1f}")
            print(f"{f'({mu}, {nu})':>12} {tc:7.0e} {q.mean():8.4f} +- {sq:5.4f} {nws:>16} "
                  f"{share:9.1e}")


if __name__ == "__main__":
    main()
