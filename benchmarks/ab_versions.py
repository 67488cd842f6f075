"""Same-run comparison of two source trees of grainpipe: kernel events/s, alternating
processes, so that both see the same machine load.

Usage::

    git worktree add /tmp/base v0.1.0      # or any commit
    python benchmarks/ab_versions.py --base /tmp/base/src --new src \\
        [--sizes 1000,100000,1000000] [--events 5000000] [--repeat 5]

Each run is a fresh process (``PYTHONPATH`` set to the tree's ``src``) that builds the
paper's start (mu 0.5, nu 0.9, TC 1e-9 time units), runs ``--events`` collisions and prints the
rate; the table gives the medians and their ratio. This is how the ratios in
docs/performance.md were measured: on this shared machine absolute rates drift by 20 %
within an hour, ratios measured this way do not.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys

CHILD = """
import sys, time
from grainpipe import Params, Simulation
from grainpipe.benchmark import warm_up
warm_up()
N, E = int(sys.argv[1]), int(sys.argv[2])
p = Params(N=N, mu=0.5, nu=0.9, seed=1, t_c=1e-9)
if hasattr(p, "t_c_abs"):  # t_c in natural time units (0.3.0 on): the same 1e-9 time units
    p = p.replace(t_c=1e-9 / p.time_unit)
sim = Simulation(p)
t0 = time.perf_counter()
sim.step(E)
print(E / (time.perf_counter() - t0))
"""


def rate(src: str, N: int, events: int) -> float:
    env = dict(os.environ, PYTHONPATH=os.path.abspath(src))
    out = subprocess.run([sys.executable, "-c", CHILD, str(N), str(events)], env=env,
                         capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def tree_parser(description: str, sizes: str) -> argparse.ArgumentParser:
    """The arguments of a two-tree comparison: ``--base``, ``--new``, ``--sizes``,
    ``--repeat`` (bench_measurement.py uses it too)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--base", required=True, help="src directory of the baseline tree")
    ap.add_argument("--new", required=True, help="src directory of the tree to compare")
    ap.add_argument("--sizes", default=sizes)
    ap.add_argument("--repeat", type=int, default=5)
    return ap


def check_trees(ap: argparse.ArgumentParser, args) -> None:
    for src in (args.base, args.new):
        if not os.path.isdir(os.path.join(src, "grainpipe")):
            ap.error(f"{src!r} has no grainpipe package (give a tree's src directory)")


def alternate(args, run, *rest) -> tuple[list, list]:
    """``run(tree, *rest)`` for the base and the new tree in turn, ``--repeat`` times
    each, so that both see the same machine load."""
    base, new = [], []
    for _ in range(args.repeat):
        base.append(run(args.base, *rest))
        new.append(run(args.new, *rest))
    return base, new


def main() -> None:
    ap = tree_parser(__doc__.split("\n\n")[0], "1000,100000,1000000")
    ap.add_argument("--events", type=int, default=5_000_000)
    args = ap.parse_args()
    check_trees(ap, args)
    for src in (args.base, args.new):
        rate(src, 100, 1000)  # compile or load the cache first
    print(f"{'N':>9} {'base ev/s':>12} {'new ev/s':>12} {'ratio':>7}")
    for N in (int(x) for x in args.sizes.split(",")):
        base, new = alternate(args, rate, N, args.events)
        b, n = statistics.median(base), statistics.median(new)
        print(f"{N:>9} {b:>12.3e} {n:>12.3e} {n / b:>7.2f}", flush=True)


if __name__ == "__main__":
    main()
