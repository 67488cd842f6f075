"""Experiment (not used by the package): several independent replicas in one event loop.

Usage::

    python experiments/proto_replicas.py [--grains 1000,1000000] [--replicas 1,2,3]
                                        [--events 2000000] [--repeat 3]

Question: one event of the kernel is a chain (root -> pair -> grains -> predictions ->
walk -> root), and at large N each link waits for memory (docs/performance.md). Events of
*independent* simulations (replicas: other seeds or other (mu, nu) points of a sweep) do
not depend on each other, so one loop that takes one event of each replica in turn lets
the processor overlap their chains. How much throughput per core does that buy?

The loop here is the package's event step stripped to its core (same prediction, collision
rule, contact placement, TC model and 8-ary queue with the package's walks and prefetching;
no running sums, rebases, samplers or collapse detection), so that ``--replicas 1`` is
the baseline of the same code. Each replica's first collisions (before the package's first
rebase) are checked against ``Simulation.record_events`` bitwise; the table gives the
total events/s of all replicas together and the ratio to one replica.

Answer (third session, final kernel, medians of 5, events/s of all replicas together
against one): 1.37-1.41x at N = 100, 1.34-1.35x at 1e3, 1.33x at 3e3, 1.25x at 1e4,
0.96x at 1e5 (two states no longer fit in the caches together), 1.06x at 1e6; three
replicas no better than two. One replica runs as fast as the package's loop (2.2e7 at
N = 100, 1.95e7 at 1e3). So a batch mode that advances two systems in one loop would
make sweeps and ensembles at N <= 1e4 about 1.3x faster per core. (An earlier version
of this script without the TC model timed collapsed systems and showed no gain.)
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from numba import njit

from grainpipe import Params, Simulation, initial_state
from grainpipe import _kernel as K
from grainpipe.benchmark import warm_up

# One collision of replica {i} (the package's event step, stripped, unsigned indices as
# there), written out per replica:
# numba's inlining of a helper of this size (or passing arrays in tuples) made the loop
# 1.6x slower (measured), so the loops are generated from this text.
_EVENT = """
        te = qt{i}[np.uint64(root)]
        k = qk{i}[np.uint64(kroot)]
        b = k
        a = k + 1
        if a == N:
            a = 0
        ua = np.uint64(a)
        ub = np.uint64(k)
        qt{i}[ub] = np.inf
        if pf_levels > 0:
            K._fix_to_root(k, k, qt{i}, qk{i}, qo)
            r = qk{i}[np.uint64(kroot)]
            K._prefetch(x{i}, r - 1)
            K._prefetch(x{i}, r + 2)
            K._prefetch(v{i}, r - 1)
            K._prefetch(v{i}, r + 2)
            K._prefetch(tc{i}, r - 1)
            K._prefetch(tc{i}, r + 2)
            K._prefetch(qt{i}, r - 1)
            K._prefetch(qt{i}, r + 1)
            K._prefetch(tl{i}, r)
            K._prefetch(tl{i}, r + 1)
            node = r >> K.B_SHIFT
            for lev in range(1, pf_levels):
                K._prefetch(qt{i}, qo[lev] + node)
                K._prefetch(qk{i}, qo[lev] - q1 + node)
                node >>= K.B_SHIFT
        dtb = te - tc{i}[ub]
        xb = x{i}[ub] + dtb * (v{i}[ub] - 0.5 * g * dtb)
        vb = v{i}[ub] - g * dtb
        dta = te - tc{i}[ua]
        va = v{i}[ua] - g * dta
        xa = xb + d
        if a == 0:
            xa -= L
        mu_e = mu
        nu_e = nu
        if te - tl{i}[ua] < t_c or te - tl{i}[ub] < t_c:
            mu_e = 1.0
            nu_e = 1.0
        tl{i}[ua] = te
        tl{i}[ub] = te
        va_new, vb_new = K.collide(va, vb, mu_e, nu_e)
        x{i}[ua] = xa
        v{i}[ua] = va_new
        tc{i}[ua] = te
        x{i}[ub] = xb
        v{i}[ub] = vb_new
        tc{i}[ub] = te
        if n < nlog:
            log_k[{i}, n] = k
            log_t[{i}, n] = te
        km = k - 1 if k > 0 else N - 1
        qt{i}[np.uint64(km)] = K._predict(km, te, x{i}, v{i}, tc{i}, N, L, g, d, 0, 0.0, 0.0)
        if a != km:
            qt{i}[ua] = K._predict(a, te, x{i}, v{i}, tc{i}, N, L, g, d, 0, 0.0, 0.0)
        if 0 < k < N - 1:
            if pf_levels > 0:
                K._fix_up(km, a, qt{i}, qk{i}, qo)
            else:
                K._fix_to_root(km, a, qt{i}, qk{i}, qo)
        else:
            K._fix_wrap(k, N, qt{i}, qk{i}, qo)
"""


def _make_loop(R: int):
    """The event loop over ``R`` replicas: arguments ``x0, v0, tc0, tl0, qt0, qk0, x1, ...,
    qo, L, g, d, mu, nu, t_c, n_events, pf_levels, log_k, log_t``."""
    arrays = ", ".join(f"x{i}, v{i}, tc{i}, tl{i}, qt{i}, qk{i}" for i in range(R))
    src = (f"def loop({arrays}, qo, L, g, d, mu, nu, t_c, n_events, pf_levels, log_k, "
           "log_t):\n"
           "    N = x0.shape[0]\n    q1 = qo[1]\n    root = qo[-1] - 1\n"
           "    kroot = root - q1\n    nlog = log_k.shape[1]\n"
           "    for n in range(n_events):\n"
           + "".join(_EVENT.format(i=i) for i in range(R)))
    namespace = {"np": np, "K": K}
    exec(src, namespace)
    return njit(namespace["loop"])


_LOOPS: dict = {}


def run_replicas(states, qo, p, n_events, pf_levels, log_k, log_t):
    if len(states) not in _LOOPS:
        _LOOPS[len(states)] = _make_loop(len(states))
    _LOOPS[len(states)](*[a for st in states for a in st], qo, p.L, p.g, p.d, p.mu, p.nu,
                        p.t_c, n_events, pf_levels, log_k, log_t)


def make(N: int, R: int, seed0: int = 1):
    """Initial states ``(x, v, tc, t_last, qt, qk)`` of ``R`` replicas (seeds ``seed0 ..``),
    the paper's start with the TC model at 1e-9 as in ``bench_kernel.py`` (without it the
    systems collapse within 1e5 collisions and the loop then times a collapsed cluster)."""
    states, params = [], []
    for i in range(R):
        p = Params(N=N, mu=0.5, nu=0.9, seed=seed0 + i, t_c=1e-9)
        x, v = initial_state(p)
        tc = np.zeros(N)
        tl = np.full(N, -np.inf)
        qt, qk, qo = K.empty_queue(N)
        K.build_queue(x, v, tc, qt, qk, qo, N, p.L, p.g, p.d, 0.0, 0, 0.0, 0.0)
        states.append((x, v, tc, tl, qt, qk))
        params.append(p)
    return params, states, qo


def check(N: int, R: int, events: int) -> None:
    """Every replica's first ``events`` collisions match the package's, bitwise."""
    params, states, qo = make(N, R)
    log_k = np.zeros((R, events), dtype=np.int64)
    log_t = np.zeros((R, events))
    run_replicas(states, qo, params[0], events, K.default_prefetch(N), log_k, log_t)
    for i, pi in enumerate(params):
        ref = Simulation(pi).record_events(events)
        if not (np.array_equal(ref.pair, log_k[i]) and np.array_equal(ref.time, log_t[i])):
            raise SystemExit(f"replica {i} (N = {N}) differs from the package")


def rate(N: int, R: int, events: int) -> float:
    params, states, qo = make(N, R)
    empty_k, empty_t = np.zeros((R, 0), dtype=np.int64), np.zeros((R, 0))
    t0 = time.perf_counter()
    run_replicas(states, qo, params[0], events // R, K.default_prefetch(N), empty_k, empty_t)
    return R * (events // R) / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grains", default="1000,1000000")
    ap.add_argument("--replicas", default="1,2,3")
    ap.add_argument("--events", type=int, default=2_000_000, help="total over all replicas")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    warm_up()
    reps = [int(r) for r in args.replicas.split(",")]
    for r in reps:  # compile the generated loops before any timing
        rate(100, r, 10 * r)
    print(f"{'N':>9} " + " ".join(f"{'R=' + str(r):>18}" for r in reps))
    for N in (int(n) for n in args.grains.split(",")):
        n_check = min(4 * N - 1, 2000)  # before the package's first rebase
        check(N, max(reps), n_check)
        print(f"{N:>9} every replica's first {n_check} collisions as the package's: True")
        res = {r: [] for r in reps}
        for _ in range(args.repeat):
            for r in reps:
                res[r].append(rate(N, r, args.events))
        base = statistics.median(res[reps[0]])
        print(f"{N:>9} " + " ".join(
            f"{statistics.median(res[r]):>10.3e} ({statistics.median(res[r]) / base:4.2f})"
            for r in reps), flush=True)


if __name__ == "__main__":
    main()
