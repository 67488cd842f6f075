"""Experiment (not used by the package): a calendar queue for the event loop at large N.

Usage::

    python experiments/proto_calendar.py [--grains 1000000] [--events 3900000] [--repeat 3]

Question: at N = 1e6 the tournament tree makes every event wait for one memory latency
(docs/performance.md). A calendar queue (Paul 2007) knows the next events in advance, so
their memory can be fetched several events ahead. This prototype runs the package's event
loop physics (same prediction, collision rule, contact placement and TC model, from the
same initial state) with

* predictions appended to time buckets of width ``W`` (blocks of 32 entries per bucket);
  stale entries are dropped lazily: each entry carries its pair's version counter;
* the current bucket drained, validated and sorted by (time, pair) into a run; predictions
  falling into the current bucket after that go to a small binary heap; the next event is
  the earlier of the run's and the heap's heads, ties to the lower pair, exactly as the
  tree orders them;
* the grains of the next ``AHEAD`` events of the run prefetched.

No rebases, samplers, logging or collapse detection: it is compared with the package over
fewer collisions than the package's first rebase (4 N), on the event sequence (pairs and
times, bitwise), and timed against ``Simulation.step`` in the same process.
"""

from __future__ import annotations

import argparse
import math
import mmap
import statistics
import time

import numpy as np
from numba import njit

from grainpipe import Params, Simulation, initial_state
from grainpipe import _kernel as K
from grainpipe.benchmark import warm_up

BS = 32  # entries per bucket block
AHEAD = 8  # events of the run whose grains are prefetched


@njit(cache=True)
def _heap_push(ht, hk, hv, n, t, k, ver):
    i = n
    ht[i] = t
    hk[i] = k
    hv[i] = ver
    while i > 0:
        p = (i - 1) >> 1
        if ht[p] < ht[i]:
            break
        if ht[p] == ht[i]:
            if hk[p] < hk[i]:
                break
        ht[p], ht[i] = ht[i], ht[p]
        hk[p], hk[i] = hk[i], hk[p]
        hv[p], hv[i] = hv[i], hv[p]
        i = p
    return n + 1


@njit(cache=True)
def _heap_pop(ht, hk, hv, n):
    n -= 1
    ht[0] = ht[n]
    hk[0] = hk[n]
    hv[0] = hv[n]
    i = 0
    while True:
        a = 2 * i + 1
        if a >= n:
            break
        b = a + 1
        c = a
        if b < n:
            if ht[b] < ht[a]:
                c = b
            elif ht[b] == ht[a]:
                if hk[b] < hk[a]:
                    c = b
        if ht[i] < ht[c]:
            break
        if ht[i] == ht[c]:
            if hk[i] < hk[c]:
                break
        ht[c], ht[i] = ht[i], ht[c]
        hk[c], hk[i] = hk[i], hk[c]
        hv[c], hv[i] = hv[i], hv[c]
        i = c
    return n


@njit(cache=True, inline="always")
def _append(slot, j, verj, pool_k, pool_v, blk_next, blk_fill, first, last, free):
    """Append (pair, version) to bucket ``slot``; returns the next free block."""
    blk = last[slot]
    if blk < 0 or blk_fill[blk] == BS:
        nb = free
        free += 1
        if blk < 0:
            first[slot] = nb
        else:
            blk_next[blk] = nb
        last[slot] = nb
        blk = nb
    pool_k[blk * BS + blk_fill[blk]] = j
    pool_v[blk * BS + blk_fill[blk]] = verj
    blk_fill[blk] += 1
    return free


@njit(cache=True)
def run_calendar(x, v, tc, tlast, L, g, d, mu, nu, t_c, n_events, W, NB,
                 log_t, log_k, qt, ver, pool_k, pool_v):
    N = x.shape[0]
    ver[:] = 0
    nblk = pool_k.shape[0] // BS
    blk_next = np.full(nblk, -1, dtype=np.int64)
    blk_fill = np.zeros(nblk, dtype=np.int64)
    free = 0  # blocks are never reused in this prototype
    first = np.full(NB + 1, -1, dtype=np.int64)  # slot NB: overflow
    last = np.full(NB + 1, -1, dtype=np.int64)
    cap = 1 << 16
    ht = np.empty(cap)
    hk = np.empty(cap, dtype=np.int64)
    hv = np.empty(cap, dtype=np.int64)
    hn = 0
    run_t = np.empty(1 << 20)
    run_k = np.empty(1 << 20, dtype=np.int64)
    run_v = np.empty(1 << 20, dtype=np.int64)
    sc_t = np.empty(1 << 20)
    sc_k = np.empty(1 << 20, dtype=np.int64)
    sc_v = np.empty(1 << 20, dtype=np.int64)
    rn = 0
    ri = 0
    cur = -1  # absolute number of the current bucket
    cur_end = -np.inf

    for j in range(N):
        qt[j] = K._predict(j, 0.0, x, v, tc, N, L, g, d, 0, 0.0, 0.0)
    # every initial prediction into its bucket
    for j in range(N):
        t = qt[j]
        if t == np.inf:
            continue
        b = math.floor(t / W)
        free = _append(b if b < NB else NB, j, 0, pool_k, pool_v, blk_next, blk_fill, first,
                       last, free)

    n = 0
    while n < n_events:
        # next event: earlier of the run's head and the heap's head (stale ones dropped)
        while ri < rn:
            if run_v[ri] == ver[run_k[ri]]:
                break
            ri += 1
        while hn > 0:
            if hv[0] == ver[hk[0]]:
                break
            hn = _heap_pop(ht, hk, hv, hn)
        if ri >= rn and hn == 0:
            # next bucket: drain, validate, sort
            cur += 1
            if cur >= NB:
                break  # the prototype does not re-bucket the overflow
            cur_end = (cur + 1) * W
            rn = 0
            blk = first[cur]
            while blk >= 0:
                for e in range(blk_fill[blk]):
                    k = pool_k[blk * BS + e]
                    if pool_v[blk * BS + e] == ver[k]:
                        run_t[rn] = qt[k]
                        run_k[rn] = k
                        run_v[rn] = ver[k]
                        rn += 1
                blk = blk_next[blk]
            o = np.argsort(run_t[:rn])
            # equal times: lower pair first (insertion sort of each tie run)
            i = 1
            while i < rn:
                if run_t[o[i]] == run_t[o[i - 1]]:
                    j = i
                    while j > 0:
                        if run_t[o[j]] != run_t[o[j - 1]]:
                            break
                        if run_k[o[j]] >= run_k[o[j - 1]]:
                            break
                        o[j], o[j - 1] = o[j - 1], o[j]
                        j -= 1
                i += 1
            for i in range(rn):
                sc_t[i] = run_t[o[i]]
                sc_k[i] = run_k[o[i]]
                sc_v[i] = run_v[o[i]]
            for i in range(rn):
                run_t[i] = sc_t[i]
                run_k[i] = sc_k[i]
                run_v[i] = sc_v[i]
            ri = 0
            continue
        use_run = ri < rn
        if use_run:
            if hn > 0:
                if run_t[ri] > ht[0]:
                    use_run = False
                elif run_t[ri] == ht[0]:
                    use_run = run_k[ri] < hk[0]
        if use_run:
            k = run_k[ri]
            te = run_t[ri]
            ri += 1
            if ri + AHEAD - 1 < rn:  # each event's lines once, AHEAD events before it
                r = run_k[ri + AHEAD - 1]
                K._prefetch(x, r - 1)
                K._prefetch(x, r + 2)
                K._prefetch(v, r - 1)
                K._prefetch(v, r + 2)
                K._prefetch(tc, r - 1)
                K._prefetch(tc, r + 2)
                K._prefetch(tlast, r)
                K._prefetch(ver, r - 1)
                K._prefetch(ver, r + 2)
                K._prefetch(qt, r)
        else:
            k = hk[0]
            te = ht[0]
            hn = _heap_pop(ht, hk, hv, hn)
        b = k
        a = k + 1
        if a == N:
            a = 0
        dtb = te - tc[b]
        xb = x[b] + dtb * (v[b] - 0.5 * g * dtb)
        vb = v[b] - g * dtb
        dta = te - tc[a]
        va = v[a] - g * dta
        xa = xb + d
        if a == 0:
            xa -= L
        mu_e = mu
        nu_e = nu
        if t_c > 0.0:
            if te - tlast[a] < t_c or te - tlast[b] < t_c:  # as in the package
                mu_e = 1.0
                nu_e = 1.0
            tlast[a] = te
            tlast[b] = te
        va_new, vb_new = K.collide(va, vb, mu_e, nu_e)
        x[a] = xa
        v[a] = va_new
        tc[a] = te
        x[b] = xb
        v[b] = vb_new
        tc[b] = te
        log_t[n] = te
        log_k[n] = k
        n += 1
        qt[k] = np.inf
        ver[k] += 1
        km = k - 1 if k > 0 else N - 1
        for i in range(2):
            j = km
            if i == 1:
                if a == km:
                    break
                j = a
            t = K._predict(j, te, x, v, tc, N, L, g, d, 0, 0.0, 0.0)
            qt[j] = t
            ver[j] += 1
            if t == np.inf:
                continue
            if t < cur_end:
                hn = _heap_push(ht, hk, hv, hn, t, j, ver[j])
            else:
                bb = math.floor(t / W)
                # _append written out: as an inlined helper the loop ran 4.1e6 events/s
                # at N = 1e5, written out 5.5e6 (numba)
                slot = bb if bb < NB else NB
                blk = last[slot]
                if blk < 0 or blk_fill[blk] == BS:
                    nb = free
                    free += 1
                    if blk < 0:
                        first[slot] = nb
                    else:
                        blk_next[blk] = nb
                    last[slot] = nb
                    blk = nb
                pool_k[blk * BS + blk_fill[blk]] = j
                pool_v[blk * BS + blk_fill[blk]] = ver[j]
                blk_fill[blk] += 1
    return n


HUGE = True


def huge(a: np.ndarray) -> np.ndarray:
    """``a`` copied into 2 MiB-aligned memory advised for transparent huge pages (if
    ``HUGE``), else returned as it is."""
    if not HUGE or a.nbytes < (4 << 20):
        return a
    buf = mmap.mmap(-1, a.nbytes + (2 << 20), flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    base = np.frombuffer(buf, dtype=np.uint8, count=1).ctypes.data
    off = -base % (2 << 20)
    buf.madvise(mmap.MADV_HUGEPAGE, off, a.nbytes - a.nbytes % mmap.PAGESIZE)
    out = np.frombuffer(buf, dtype=a.dtype, count=a.size, offset=off).reshape(a.shape)
    out[...] = a
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grains", type=int, default=1_000_000)
    ap.add_argument("--events", type=int, default=3_900_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--per-bucket", type=float, default=512.0,
                    help="target events per bucket (sets the width W)")
    ap.add_argument("--no-huge", action="store_true",
                    help="plain NumPy arrays instead of transparent huge pages")
    args = ap.parse_args()
    global HUGE
    HUGE = not args.no_huge
    warm_up()
    p = Params(N=args.grains, mu=0.5, nu=0.9, seed=1, t_c=1e-9)
    ref = Simulation(p).record_events(args.events)
    rate_ref = ref.time.size / (ref.time[-1] - ref.time[0])  # events per time unit
    W = args.per_bucket / rate_ref
    NB = int(4 * ref.time[-1] / W) + 16
    tree, cal = [], []
    for rep in range(args.repeat + 1):
        sim = Simulation(p)
        t0 = time.perf_counter()
        sim.step(args.events)
        wt = time.perf_counter() - t0
        x, v = initial_state(p)
        x, v = huge(x), huge(v)
        tc = huge(np.zeros(p.N))
        tlast = huge(np.full(p.N, -np.inf))
        lt = np.empty(args.events)
        lk = np.empty(args.events, dtype=np.int64)
        nblk = (p.N + 2 * args.events) // BS + NB + 16
        qt, ver = huge(np.empty(p.N)), huge(np.zeros(p.N, dtype=np.int64))
        pool_k = huge(np.empty(nblk * BS, dtype=np.int64))
        pool_v = huge(np.empty(nblk * BS, dtype=np.int64))
        t0 = time.perf_counter()
        n = run_calendar(x, v, tc, tlast, p.L, p.g, p.d, p.mu, p.nu, p.t_c, args.events,
                         W, NB, lt, lk, qt, ver, pool_k, pool_v)
        wc = time.perf_counter() - t0
        if rep == 0:  # the first calendar run includes compilation
            same = n == args.events and np.array_equal(lk, ref.pair) and \
                np.array_equal(lt, ref.time)
            print(f"same event sequence as the package over {n} collisions: {same}"
                  + (f" (not expected: the package rebases after 4 N = {4 * p.N} "
                     "collisions, this prototype never)" if n > 4 * p.N else ""))
            continue
        tree.append(args.events / wt)
        cal.append(n / wc)
    print(f"N = {p.N}: tree {statistics.median(tree):.3e} events/s, calendar "
          f"{statistics.median(cal):.3e} (medians of {args.repeat}); ratio "
          f"{statistics.median(cal) / statistics.median(tree):.2f}")


if __name__ == "__main__":
    main()
