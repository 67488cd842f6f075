"""The raw two-lane event loop against the same two calls run one after the other.

Usage::

    python benchmarks/bench_pair.py [--grains 1000] [--events 4000000] [--repeat 40]
                                    [--json out.json]

No threads and no pairing logic: two simulations (seeds 1 and 2, the benchmark's start at
(0.5, 0.9), TC 1e-9, after 1000 collisions) each hand over one event-loop call of
``--events`` collisions (caught through the kernel's ``runner`` seam, so the arguments
are exactly those ``Simulation.step`` passes), timed once in
:func:`grainpipe._interleave.run_pair` and once as two calls of the single loop (the
script checks that both give the same positions and velocities, bitwise); every
repetition starts from fresh simulations and times both, so that each ratio is of
two measurements seconds apart. It prints every repetition (pair and single events/s,
their ratio) and, since this machine's speed moves by a third between seconds (a
virtual machine whose host's other tenants share its cores), the median ratio by
tercile of the single rate: where the gain of interleaving is issue slots the other
lane would leave empty, a busy host takes them first.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import types
from pathlib import Path

import numpy as np

from grainpipe import Params, Simulation, _interleave
from grainpipe import _kernel as K


class _Caught(Exception):
    pass


def _call_of(sim: Simulation, events: int) -> tuple[tuple, int]:
    """The arguments and physics code of ``sim``'s next event-loop call of ``events``."""
    caught = []

    def catch(args, code):
        caught.append((args, code))
        raise _Caught

    _interleave.using(types.SimpleNamespace(run=catch))  # the runner seam of each call
    try:
        sim.step(events)
    except _Caught:
        pass
    finally:
        _interleave.using(None)
    return caught[0]


def _fresh(N: int, seed: int) -> Simulation:
    sim = Simulation(Params(N=N, mu=0.5, nu=0.9, seed=seed, t_c=1e-9))
    sim.step(1000)
    return sim


def measure(N: int, events: int, repeat: int) -> list[dict]:
    """``repeat`` alternating timings of the pair loop and the two single calls."""
    (a, code), (b, _) = _call_of(_fresh(N, 1), 10), _call_of(_fresh(N, 2), 10)
    _interleave.run_pair(a, b, code)  # compiles (or loads) both loops
    K._run_loop(_call_of(_fresh(N, 1), 10)[0], code)
    rows = []
    for _ in range(repeat):
        (a, code), (b, _) = _call_of(_fresh(N, 1), events), _call_of(_fresh(N, 2), events)
        t0 = time.perf_counter()
        out = _interleave.run_pair(a, b, code)
        pair = (out[1] + out[5]) / (time.perf_counter() - t0)
        (a1, code), (b1, _) = _call_of(_fresh(N, 1), events), _call_of(_fresh(N, 2), events)
        t0 = time.perf_counter()
        n = K._run_loop(a1, code)[1] + K._run_loop(b1, code)[1]
        single = n / (time.perf_counter() - t0)
        same = (n == out[1] + out[5]
                and all(np.array_equal(p, q) for p, q in zip(a[:2] + b[:2], a1[:2] + b1[:2],
                                                             strict=True)))
        rows.append({"pair_events_per_s": pair, "single_events_per_s": single,
                     "ratio": pair / single, "same_state": same})
        print(f"{pair:12.4e} {single:12.4e} {pair / single:7.3f}", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grains", type=int, default=1000)
    ap.add_argument("--events", type=int, default=4_000_000)
    ap.add_argument("--repeat", type=int, default=40)
    ap.add_argument("--json", help="also write every repetition to this JSON file")
    args = ap.parse_args()
    print(f"{'pair ev/s':>12} {'single ev/s':>12} {'ratio':>7}")
    rows = measure(args.grains, args.events, args.repeat)
    ratio = np.array([r["ratio"] for r in rows])
    single = np.array([r["single_events_per_s"] for r in rows])
    same = all(r["same_state"] for r in rows)
    print(f"both lanes' positions and velocities bitwise the single calls': {same}")
    print(f"N = {args.grains}: median ratio {statistics.median(ratio):.3f} "
          f"(min {ratio.min():.3f}, max {ratio.max():.3f}, {len(rows)} repetitions)")
    edges = np.quantile(single, [0, 1 / 3, 2 / 3, 1])
    for i, name in enumerate(("slowest", "middle", "fastest")):
        m = (single >= edges[i]) & (single <= edges[i + 1])
        print(f"  {name} third of single rates ({edges[i]:.3e} - {edges[i + 1]:.3e}): "
              f"median ratio {np.median(ratio[m]):.3f} ({m.sum()} repetitions)")
    if args.json:
        Path(args.json).write_text(json.dumps({"grains": args.grains, "events": args.events,
                                               "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
