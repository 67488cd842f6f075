"""Experiment (not used by the package): one large system on two cores, optimistically.

Usage::

    python experiments/proto_parallel.py [--grains 1000000] [--time 2.0] [--blocks 2]

The system splits into K blocks of consecutive labels, each with an event queue of its
own pairs. A round gives every block the horizon ``H`` (the earliest prediction over the
pairs that touch a boundary grain, ``proto_blocks.py``) and runs the blocks in parallel
(Python threads around ``nogil`` numba calls), each stopping at ``H`` or at its own first
boundary-touching event, logging the state each event overwrites. A block that stopped
early, at ``s < H``, may have left the others past a boundary event that changes their
grains (a quarter of the rounds, ``proto_blocks.py``): every block then undoes its events
after ``s`` from its log. Every event before ``s`` is exact; the event at ``s`` runs alone
(its re-predictions may reach a neighbour block's queue), and the next round starts.

Exactness: within a block events run in time order; across blocks no event before ``s``
involves a boundary grain; and a pair's prediction is a function of its two grains'
states alone (it is re-predicted at the later of their last collisions), so the final
state is bitwise that of the package's serial run to the same time, which is checked
(positions, velocities, clocks, last-collision times, event count). The serial run is the
package's ``Simulation.run`` with the same (warm) state, without rebases.

Answer (seventh session, K = 2, this machine's two cores, the benchmark's start at (0.5,
0.9), TC 1e-9, after 2e6 collisions): bitwise the serial state in every run (up to 8.9e8
collisions at N = 1e7). Without a cap on the rounds 64 % of the collisions are undone
(0.48x at N = 1e6); rounds capped at 1e-6 time units undo 0.1 % and give 0.9-1.3x at
1e6 (the machine's noise spans that), 1.04x at 1e7: below the issue's 1.5x, so not made
the default (docs/performance.md, "One large system on several cores").
"""

from __future__ import annotations

import argparse
import threading
import time

import numpy as np
from numba import njit

from grainpipe import Params, Simulation
from grainpipe import _kernel as K
from grainpipe._physics import collide, regularised

_NF = 12  # logged floats per event: grains k, a (x, v, tc, tl), leaves k-1, k, k+1, time


@njit(cache=True, inline="always")
def _collide_pair(k, te, x, v, tc, tl, N, L, g, d, mu, nu, t_c):
    a = k + 1
    if a == N:
        a = 0
    ua = np.uint64(a)
    ub = np.uint64(k)
    dtb = te - tc[ub]
    xb = x[ub] + dtb * (v[ub] - 0.5 * g * dtb)
    vb = v[ub] - g * dtb
    dta = te - tc[ua]
    va = v[ua] - g * dta
    xa = xb + d
    if a == 0:
        xa -= L
    fast = False
    if t_c > 0.0:
        fast = te - tl[ua] < t_c or te - tl[ub] < t_c
        tl[ua] = te
        tl[ub] = te
    mu_e, nu_e = regularised(fast, mu, nu, False)
    va_new, vb_new = collide(va, vb, mu_e, nu_e)
    x[ua] = xa
    v[ua] = va_new
    tc[ua] = te
    x[ub] = xb
    v[ub] = vb_new
    tc[ub] = te


@njit(cache=True, nogil=True)
def block_round(lo, H, t_end, x, v, tc, tl, qt, qk, qo, L, g, d, mu, nu, t_c, is_bt,
                log_f, log_k, pf_levels):
    """Events of the block whose leaf ``j`` is pair ``lo + j``, in time order, while they
    come before ``H`` (and at most ``t_end``) and touch no boundary grain; each logged
    (the state it overwrites) in ``log_f``, ``log_k``. With ``pf_levels > 0`` the
    colliding pair is retired first and the runner-up's lines prefetched, as in the
    package's loop. Returns the number done and the block's next event time."""
    N = x.shape[0]
    uroot = np.uint64(qt.shape[0] - 1)
    ukroot = np.uint64(qk.shape[0] - 1)
    q1 = qo[1]
    cap = log_k.shape[0]
    n = 0
    while True:
        te = qt[uroot]
        if not (te < H and te <= t_end) or n >= cap:
            return n, te
        leaf = qk[ukroot]
        k = lo + leaf
        if is_bt[k]:
            return n, te
        a = k + 1
        f = log_f[n]
        f[0] = x[k]
        f[1] = v[k]
        f[2] = tc[k]
        f[3] = tl[k]
        f[4] = x[a]
        f[5] = v[a]
        f[6] = tc[a]
        f[7] = tl[a]
        f[8] = qt[leaf - 1]
        f[9] = qt[leaf]
        f[10] = qt[leaf + 1]
        f[11] = te
        log_k[n] = k
        qt[np.uint64(leaf)] = np.inf
        if pf_levels > 0:
            K._fix_to_root(leaf, leaf, qt, qk, qo)
            r = qk[ukroot]
            pr = lo + r
            K._prefetch(x, pr - 1)
            K._prefetch(x, pr + 2)
            K._prefetch(v, pr - 1)
            K._prefetch(v, pr + 2)
            K._prefetch(tc, pr - 1)
            K._prefetch(tc, pr + 2)
            K._prefetch(tl, pr)
            K._prefetch(tl, pr + 1)
            K._prefetch(qt, r - 1)
            K._prefetch(qt, r + 1)
            node = r >> K.B_SHIFT
            for lev in range(1, pf_levels):
                K._prefetch(qt, qo[lev] + node)
                K._prefetch(qk, qo[lev] - q1 + node)
                node >>= K.B_SHIFT
        _collide_pair(k, te, x, v, tc, tl, N, L, g, d, mu, nu, t_c)
        qt[np.uint64(leaf - 1)] = K._predict(k - 1, te, x, v, tc, N, L, g, d, 0, 0.0, 0.0)
        qt[np.uint64(leaf + 1)] = K._predict(a, te, x, v, tc, N, L, g, d, 0, 0.0, 0.0)
        if pf_levels > 0:
            K._fix_up(leaf - 1, leaf + 1, qt, qk, qo)
        else:
            K._fix_to_root(leaf - 1, leaf + 1, qt, qk, qo)
        n += 1


@njit(cache=True, nogil=True)
def undo(lo, keep, n, x, v, tc, tl, qt, qk, qo, log_f, log_k):
    """Undo the logged events ``keep .. n - 1`` of a block, latest first."""
    for i in range(n - 1, keep - 1, -1):
        k = log_k[i]
        a = k + 1
        leaf = k - lo
        f = log_f[i]
        x[k] = f[0]
        v[k] = f[1]
        tc[k] = f[2]
        tl[k] = f[3]
        x[a] = f[4]
        v[a] = f[5]
        tc[a] = f[6]
        tl[a] = f[7]
        qt[leaf - 1] = f[8]
        qt[leaf] = f[9]
        qt[leaf + 1] = f[10]
        K._fix_to_root(leaf - 1, leaf + 1, qt, qk, qo)


@njit(cache=True)
def lone_event(k, te, x, v, tc, tl, L, g, d, mu, nu, t_c):
    """The event of pair ``k`` on its own; returns the new predictions of the pairs
    below and above it (their leaves may be in a neighbouring block's queue)."""
    N = x.shape[0]
    _collide_pair(k, te, x, v, tc, tl, N, L, g, d, mu, nu, t_c)
    km = k - 1 if k > 0 else N - 1
    a = k + 1 if k + 1 < N else 0
    return (K._predict(km, te, x, v, tc, N, L, g, d, 0, 0.0, 0.0),
            K._predict(a, te, x, v, tc, N, L, g, d, 0, 0.0, 0.0))


def run_parallel(sim: Simulation, t_end: float, blocks: int, cap: int = 4_000_000,
                 span: float = np.inf, prefetch: bool = True):
    """Advance ``sim``'s state (no rebase since its start) to ``t_end`` on ``blocks``
    threads, each round at most ``span`` time units past the last lone event; returns
    (collisions, rounds, undone collisions, wall seconds)."""
    p = sim.params
    N = p.N
    size = N // blocks
    if size * blocks != N or size < 8:
        raise SystemExit("--grains must be a multiple of --blocks, at least 8 per block")
    x, v, tc, tl = sim.x, sim.v, sim.tc, sim.tlast
    qts, qks = [], []
    for b in range(blocks):  # the serial queue's leaves, as they are
        qt, qk, qo = K.empty_queue(size)
        qt[:size] = sim.qt[b * size:(b + 1) * size]
        K.build_from_leaves(qt, qk, qo, size)
        qts.append(qt)
        qks.append(qk)
    pf_levels = min(K.default_prefetch(size), qo.shape[0] - 1) if prefetch else 0
    edges = {(b * size + s) % N for b in range(blocks) for s in (-1, 0)}
    is_bt = np.array([j in edges or (j + 1) % N in edges for j in range(N)])
    bt = np.flatnonzero(is_bt)
    bt_block = np.minimum(bt // size, blocks - 1)
    bt_leaf = bt - bt_block * size
    logs = [(np.empty((cap, _NF)), np.empty(cap, dtype=np.int64)) for _ in range(blocks)]
    args = (p.L, p.g, p.d, p.mu, p.nu, p.t_c_abs)
    root = qts[0].shape[0] - 1
    kroot = qks[0].shape[0] - 1
    events = rounds = undone = 0
    out = [None] * blocks
    start = threading.Barrier(blocks + 1)
    done = threading.Barrier(blocks + 1)
    job = {"H": 0.0, "stop": False}

    def worker(b):
        while True:
            start.wait()
            if job["stop"]:
                return
            out[b] = block_round(b * size, job["H"], t_end, x, v, tc, tl, qts[b], qks[b],
                                 qo, *args, is_bt, *logs[b], pf_levels)
            done.wait()

    threads = [threading.Thread(target=worker, args=(b,), daemon=True)
               for b in range(blocks)]
    for t in threads:
        t.start()
    t0 = time.perf_counter()
    t_now = sim.time
    try:
        while True:
            h = min(float(qts[b][bt_leaf[bt_block == b]].min()) for b in range(blocks))
            job["H"] = min(h, t_now + span)
            start.wait()
            done.wait()
            rounds += 1
            s = min(o[1] for o in out)
            for b, (n, nxt) in enumerate(out):
                lf, lk = logs[b]
                keep = int(np.searchsorted(lf[:n, 11], s, side="right")) if nxt > s else n
                if keep < n:
                    undo(b * size, keep, n, x, v, tc, tl, qts[b], qks[b], qo, lf, lk)
                    undone += n - keep
                events += keep
            b = int(np.argmin([q[root] for q in qts]))
            te = float(qts[b][root])
            if not te <= t_end:
                break
            k = b * size + int(qks[b][kroot])
            below, above = lone_event(k, te, x, v, tc, tl, *args)
            for j, value in ((k, np.inf), ((k - 1) % N, below), ((k + 1) % N, above)):
                bj = min(j // size, blocks - 1)
                leaf = j - bj * size
                qts[bj][leaf] = value
                K._fix_to_root(leaf, leaf, qts[bj], qks[bj], qo)
            events += 1
            t_now = te
    finally:
        job["stop"] = True
        start.wait()
    return events, rounds, undone, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grains", type=int, default=1_000_000)
    ap.add_argument("--time", type=float, default=2.0,
                    help="time units to run after the warm-up (default 2)")
    ap.add_argument("--blocks", type=int, default=2)
    ap.add_argument("--warm", type=int, default=2_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-prefetch", action="store_true")
    ap.add_argument("--span", type=float, default=np.inf,
                    help="longest round in time units (default: up to the horizon)")
    args = ap.parse_args()
    p = Params(N=args.grains, mu=0.5, nu=0.9, seed=1, t_c=1e-9)

    def warm():
        sim = Simulation(p, rebase_every=2**62)
        sim.step(args.warm)
        return sim

    tiny = Simulation(Params(N=64, mu=0.5, nu=0.9, seed=1, t_c=1e-9), rebase_every=2**62)
    tiny.step(1000)
    run_parallel(tiny, tiny.time + 1.0, 2)  # compile
    for _ in range(args.repeat):
        ser = warm()
        t_end = ser.time + args.time
        e0 = ser.events
        t0 = time.perf_counter()
        ser.run(t_end)
        w_ser = time.perf_counter() - t0
        par = warm()
        n, rounds, undone, w_par = run_parallel(par, t_end, args.blocks, span=args.span,
                                                prefetch=not args.no_prefetch)
        same = all(np.array_equal(getattr(ser, a), getattr(par, a))
                   for a in ("x", "v", "tc", "tlast")) and n == ser.events - e0
        print(f"N={args.grains} K={args.blocks} span={args.span:g} collisions={n} "
              f"rounds={rounds} "
              f"undone={undone} ({undone / max(n, 1):.1%}) serial {w_ser:.2f} s "
              f"({n / w_ser:.3g}/s) parallel {w_par:.2f} s ({n / w_par:.3g}/s) "
              f"speed-up {w_ser / w_par:.2f}  bitwise the serial state: {same}", flush=True)


if __name__ == "__main__":
    main()
