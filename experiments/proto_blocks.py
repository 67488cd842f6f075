"""Experiment (not used by the package): can one large system run on several cores?

Usage::

    python experiments/proto_blocks.py [--grains 1000000] [--events 10000000] [--blocks 2]

The idea (issue #14, part 2): grains keep their order, so a system splits into K blocks
of consecutive labels that interact only through the K boundary pairs. Each block
processes its own events in time order, in parallel, up to a horizon ``H``: the earliest
predicted time of the pairs that touch a boundary grain (the boundary pairs and the two
pairs next to each); those events are done one at a time, then the next parallel round
starts.

This script measures, on the serial event sequence of the package's own loop, whether
that protocol is exact and what it would gain. It runs the kernel's event step (the
prediction, collision rule, TC model and queue of ``grainpipe._kernel``, no rebase, no
prefetching) for ``--events`` collisions from the benchmark's start, and records, for
every window between two consecutive boundary-touching events:

* the horizon ``H`` the window would have been given at its start (the smallest
  prediction over the boundary-touching pairs after the event that opened it);
* whether an event inside the window re-predicted a boundary-touching pair to a time
  before ``H`` (the window is then *broken*: the block that owns the pair must stop
  there, while the other blocks, told ``H``, run past it);
* the window's length in collisions, and, for a broken window, the collisions of the
  serial run between the window's true end and ``H`` (the work other blocks would have
  done too early, which an exact scheme has to avoid or undo).

A window is broken when an internal event next to a boundary-touching pair makes that
pair's next collision earlier than the horizon: in hard-core event-driven dynamics a
collision can be re-predicted to any later time, however close, so no block has a
guaranteed look-ahead over its neighbour (a chain of collisions crosses a cluster of
nearly touching grains in almost no time).

Answer (seventh session, K = 2, the benchmark's start at (0.5, 0.9), TC 1e-9, 1e7
collisions after 2e6 of warm-up): at N = 1e6, 78 windows (median 20000 collisions), 26 %
of them broken, 3.8e6 of the 1e7 collisions past a broken window's horizon; at 1e5, 29 %
broken; at 1e7 (6e7 collisions), 24 % of 45 windows. The protocol as planned is not
exact. ``proto_parallel.py`` is an exact (optimistic) version of it, and its answer
(docs/performance.md, "One large system on several cores").
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit
from proto_parallel import _collide_pair  # the kernel's collision step (a sibling script)

from grainpipe import Params, Simulation
from grainpipe import _kernel as K


@njit(cache=True)
def _run(x, v, tc, tl, qt, qk, qo, L, g, d, mu, nu, t_c, n_events, is_b, bpairs,
         log_t, log_k, win_h):
    """The kernel's event step (no rebase, no prefetching; the collision is
    ``proto_parallel._collide_pair``) for ``n_events`` collisions,
    logging time and pair; ``win_h[n]`` is the horizon of the window opened by event
    ``n`` (NaN where event ``n`` is not boundary-touching)."""
    N = x.shape[0]
    uroot = np.uint64(qt.shape[0] - 1)
    ukroot = np.uint64(qk.shape[0] - 1)
    for n in range(n_events):
        te = qt[uroot]
        k = qk[ukroot]
        a = k + 1
        if a == N:
            a = 0
        qt[np.uint64(k)] = np.inf
        _collide_pair(k, te, x, v, tc, tl, N, L, g, d, mu, nu, t_c)
        log_t[n] = te
        log_k[n] = k
        km = k - 1 if k > 0 else N - 1
        qt[np.uint64(km)] = K._predict(km, te, x, v, tc, N, L, g, d, 0, 0.0, 0.0)
        if a != km:
            qt[np.uint64(a)] = K._predict(a, te, x, v, tc, N, L, g, d, 0, 0.0, 0.0)
        if 0 < k < N - 1:
            K._fix_to_root(km, a, qt, qk, qo)
        else:
            K._fix_wrap(k, N, qt, qk, qo)
        win_h[n] = np.nan
        if is_b[k]:
            h = np.inf
            for j in bpairs:
                h = min(h, qt[j])
            win_h[n] = h


def analyse(log_t, log_k, win_h, is_b, blocks, N):
    """Window statistics of a logged run (see the module docstring)."""
    b_idx = np.flatnonzero(is_b[log_k])
    starts, ends = b_idx[:-1], b_idx[1:]
    lengths = ends - starts - 1
    horizon = win_h[starts]
    t_end = log_t[ends]
    broken = t_end < horizon
    # collisions of the serial run between a broken window's true end and its horizon
    finite = broken & np.isfinite(horizon)
    early = np.searchsorted(log_t, horizon[finite], side="left") - ends[finite]
    size = N // blocks
    # a window runs in parallel as well as its busiest block lets it
    block_of = np.minimum(log_k // size, blocks - 1)
    busiest = np.empty(len(starts))
    for w, (s, e) in enumerate(zip(starts, ends, strict=True)):
        counts = np.bincount(block_of[s + 1:e], minlength=blocks)
        busiest[w] = counts.max() if counts.size else 0
    return {
        "windows": len(starts),
        "collisions_per_window_median": float(np.median(lengths)),
        "collisions_per_window_mean": float(np.mean(lengths)),
        "broken_fraction": float(np.mean(broken)),
        "broken_windows": int(broken.sum()),
        "early_collisions_median": float(np.median(early)) if early.size else 0.0,
        "early_collisions_total": int(early.sum()),
        "parallel_bound": float(lengths.sum() / max(busiest.sum(), 1.0)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grains", type=int, default=1_000_000)
    ap.add_argument("--events", type=int, default=10_000_000)
    ap.add_argument("--blocks", type=int, default=2)
    ap.add_argument("--warm", type=int, default=2_000_000,
                    help="collisions of the package's loop first (default 2e6)")
    args = ap.parse_args()
    N, B = args.grains, args.blocks
    p = Params(N=N, mu=0.5, nu=0.9, seed=1, t_c=1e-9)
    sim = Simulation(p, rebase_every=2**62)
    sim.step(args.warm)
    edges = [b * (N // B) for b in range(B)]
    grains = {g % N for e in edges for g in (e - 1, e)}
    is_b = np.zeros(N, dtype=np.bool_)
    for j in range(N):
        if j in grains or (j + 1) % N in grains:
            is_b[j] = True
    bpairs = np.flatnonzero(is_b).astype(np.uint64)
    n = args.events
    log_t, log_k, win_h = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n)
    t0 = time.perf_counter()
    _run(sim.x, sim.v, sim.tc, sim.tlast, sim.qt, sim.qk, sim.qo, p.L, p.g, p.d, p.mu, p.nu,
         p.t_c_abs, n, is_b, bpairs, log_t, log_k, win_h)
    wall = time.perf_counter() - t0
    # the loop is the package's: its events are those of the package's own run
    ref = Simulation(p, rebase_every=2**62)
    ref.step(args.warm)
    check = min(n, 200_000)
    log = ref.record_events(check)
    same = bool(np.array_equal(log.pair, log_k[:check])
                and np.array_equal(log.time, log_t[:check]))
    r = analyse(log_t, log_k, win_h, is_b, B, N)
    print(f"N={N} blocks={B} collisions={n} ({n / wall:.3g}/s serial, this loop); first "
          f"{check} collisions as the package's: {same}")
    for key, val in r.items():
        print(f"  {key}: {val}")


if __name__ == "__main__":
    main()
