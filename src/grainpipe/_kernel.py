"""Event-driven kernel of the paper's model (numba only: arrays and floats in, arrays out):
the event loop, the rebase and the samplers.

Nothing here does I/O or knows about higher-level objects; :mod:`grainpipe.simulation`
owns the arrays and calls these functions. The kernel is four modules: ``_layout`` (the
indices of the state arrays and engine parameters), ``_physics`` (the free-flight law,
the collision time of a pair and the collision rule, inlined wherever they are needed),
``_queue`` (the event queue) and this one.

State layout
------------
Grains are labelled ``0 .. N-1`` from the bottom up and keep their labels for ever (they
never pass each other). Positions are kept *unwrapped within one frame*:
``x[0] < x[1] < ... < x[N-1] < x[0] + L``; the periodic image of grain 0 sits above grain
``N-1``. Pair ``j`` is (lower grain ``j``, upper grain ``j+1 mod N``); its gap is
``x[j+1] - x[j] - d`` (plus ``L`` for ``j = N-1``).

Every grain carries a lazy clock: ``(x[i], v[i])`` hold its state at local time
``tc[i]``; at local time ``t`` it is where a free flight of ``dt = t - tc[i]`` takes it
(:func:`grainpipe._physics.flight_x`, ``flight_v``: ``x + dt (v - g dt / 2)``,
``v - g dt``). Gravity is common to all grains, so the gap of a pair changes linearly in
time and collision times are exact divisions (:func:`grainpipe._physics.meeting_time`).
With linear air drag (a physics variant) the gap still closes in closed form, with one
logarithm (:func:`grainpipe._physics.drag_meeting_time`).

Every function that moves grains takes the physics ``variant`` (:func:`variant`) and the
drag's ``gam, u``; the event loop is compiled for each variant with the variant as a
literal, so the paper's model (variant 0) compiles to the code of free fall alone.

The event queue (:mod:`grainpipe._queue`) is a tournament tree of branching ``B = 8``
over the ``N`` pairs whose root is the next event. For large ``N`` the
kernel retires the colliding pair first, so that the root names the runner-up, and
prefetches that pair's grains and queue lines while it processes the collision; from
800000 grains on also those of a guess of the event after it (:func:`_guess_next`).

Every ``rebase_every`` collisions, and whenever a colliding grain has drifted out of
``[-2L, 4L]``, the time origin moves to the current event and all positions move by a
whole number of pipe lengths (so ``0 <= x[0] < L``), keeping doubles small for runs of
any length. The absolute time is ``epoch_hi + epoch_lo + t_local``
(a compensated sum) and the unwrapped position is ``x - shifts * L``.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from ._layout import *  # noqa: F403  (the state layout, re-exported for the kernel's users)
from ._layout import (
    B_SHIFT,
    COLLAPSE,
    DRAG,
    F_BLOCK_T0,
    F_EPOCH_HI,
    F_EPOCH_LO,
    F_MLOSS_HI,
    F_MLOSS_LO,
    F_P,
    F_S2,
    F_SPAN_SUM,
    F_TNOW,
    F_TP,
    I_BLOCK_COUNT,
    I_BLOCKS,
    I_ELASTIC,
    I_EVENTS,
    I_REBASES,
    I_RECENT,
    I_SHIFTS,
    I_SINCE_REBASE,
    LAW_CONSTANT,
    MASSES,
    NLAWS,
    NO_MORE_EVENTS,
    P_D,
    P_G,
    P_GAMMA,
    P_L,
    P_MU,
    P_MU_C,
    P_NU,
    P_NU_C,
    P_RATIO,
    P_TC,
    P_U,
    Q_BLOCK,
    Q_LOOKAHEAD,
    Q_PREFETCH,
    Q_REBASE,
    Q_TC_RULE,
    REACHED_MAX_EVENTS,
    REACHED_TIME,
    RECENT,
    TC_MU,
)
from ._physics import (
    collide,
    collide_masses,
    fly_dp,
    fly_ds2,
    fly_v,
    fly_x,
    has_masses,
    law_codes,
    meet,
    regularised,
    restitution,
)
from ._queue import (
    _fix_to_root,
    _fix_up,
    _fix_wrap,
    _guess_next,
    build_from_leaves,
    default_lookahead,
    default_prefetch,
    empty_queue,
    tree_layout,
)

__all__ = ["advance", "build_from_leaves", "build_queue", "collide", "crossing_count",
           "default_lookahead", "default_prefetch", "empty_queue", "sample", "state_at",
           "tree_layout", "window_count"]


@intrinsic
def _prefetch(typingctx, arr, idx):
    """Hint the CPU to fetch the cache line of ``arr[idx]`` (no effect on results; an
    index out of bounds is harmless: prefetches never fault)."""
    if not isinstance(arr, types.Array) or not isinstance(idx, types.Integer):
        return None

    def codegen(context, builder, sig, args):
        ary = context.make_array(sig.args[0])(context, builder, args[0])
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fn = builder.module.declare_intrinsic(
            "llvm.prefetch", fnty=ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]))
        ptr = builder.bitcast(builder.gep(ary.data, [args[1]]), i8p)
        builder.call(fn, [ptr, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return types.void(arr, idx), codegen



@njit(cache=True, inline="always")
def _two_sum(a, b):
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@njit(cache=True, inline="always")
def _predict(j, t, x, v, tc, N, L, g, d, variant, gam, u):
    """Local time of the next collision of pair ``j`` seen from local time ``t``."""
    b = np.uint64(j)
    a = np.uint64(j + 1 if j + 1 < N else 0)
    dtb = t - tc[b]
    dta = t - tc[a]
    w = fly_v(variant, v[a], dta, g, gam, u) - fly_v(variant, v[b], dtb, g, gam, u)
    if w >= 0.0:  # (tested before the gap is computed: most pairs separate)
        return np.inf
    gap = (fly_x(variant, x[a], v[a], dta, g, gam, u)
           - fly_x(variant, x[b], v[b], dtb, g, gam, u) - d)
    if j + 1 == N:
        gap += L
    return meet(variant, t, gap, w, gam)


@njit(cache=True)
def build_queue(x, v, tc, qt, qk, qo, N, L, g, d, t, variant, gam, u):
    """Predict every pair from local time ``t`` and build the queue (``variant``,
    ``gam``, ``u``: the physics, :func:`variant`, and the drag's parameters)."""
    for j in range(N):
        qt[j] = _predict(j, t, x, v, tc, N, L, g, d, variant, gam, u)
    build_from_leaves(qt, qk, qo, N)


@njit(cache=True)
def _rebase(te, x, v, tc, tlast, qt, fs, ic, N, L, g):
    """:func:`_rebase_impl` of free fall (a function of its own, so that the paper's event
    loop calls what it always called)."""
    _rebase_impl(te, x, v, tc, tlast, qt, fs, ic, N, L, g, 0, 0.0, 0.0)


@njit(cache=True)
def _rebase_v(te, x, v, tc, tlast, qt, fs, ic, N, L, g, variant, gam, u):
    """:func:`_rebase_impl` of any physics variant."""
    _rebase_impl(te, x, v, tc, tlast, qt, fs, ic, N, L, g, variant, gam, u)


@njit(cache=True, inline="always")
def _rebase_impl(te, x, v, tc, tlast, qt, fs, ic, N, L, g, variant, gam, u):
    """Move the local time origin to ``te``, shift positions by whole pipe lengths, and
    recompute the running sums of ``v`` and ``v**2`` exactly."""
    p = 0.0
    s2 = 0.0
    for i in range(N):
        dt = te - tc[i]
        x[i] = fly_x(variant, x[i], v[i], dt, g, gam, u)
        v[i] = fly_v(variant, v[i], dt, g, gam, u)
        tc[i] = 0.0
        tlast[i] -= te
        p += v[i]
        s2 += v[i] * v[i]
    fs[F_P] = p
    fs[F_S2] = s2
    fs[F_TP] = 0.0
    shift = math.floor(x[0] / L)
    if shift != 0.0:
        s = shift * L
        for i in range(N):
            x[i] -= s
        ic[I_SHIFTS] -= np.int64(shift)
    for i in range(qt.shape[0]):
        qt[i] -= te
    hi, err = _two_sum(fs[F_EPOCH_HI], te)
    fs[F_EPOCH_HI] = hi
    fs[F_EPOCH_LO] += err
    fs[F_TNOW] = 0.0
    ic[I_SINCE_REBASE] = 0
    ic[I_REBASES] += 1


@njit(cache=True, inline="always")
def snapshot_rows_before(k0, n, every, phase):
    """How many of the samples ``k0 ... k0 + n - 1`` take a snapshot (those whose index is
    ``phase`` modulo ``every``): the row of sample ``k0 + n`` in a call that started at
    ``k0``, and the rows a call of ``n`` samples fills."""
    return (k0 + n - 1 - phase) // every - (k0 - 1 - phase) // every


@njit(cache=True)
def _loop(x, v, tc, tlast, side, qt, qk, qo, fs, ic, recent, pf, pi,
          t_until, max_events, log_t, log_k, log_va, log_vb,
          t_start, dt, k0, n_samples, win_lo, win_len, x_cross,
          out_t, out_p, out_s2, out_ev, out_cnt, out_cross,
          snap_x, snap_v, snap_side, snap_every, snap_phase, hist, hist_lo, hist_hi, m,
          variant):
    """The event loop of :func:`advance` and :func:`sample` (see those).

    ``m`` holds the grains' masses in the variants with unequal masses (empty
    otherwise). ``variant`` names the physics (:func:`variant`), compiled as a literal
    (:func:`_run_loop`): each combination of laws is its own machine code, and variant 0
    compiles to exactly the paper's model.

    With ``n_samples = 0`` it stops at ``t_until``; otherwise it observes at the sample
    times and stops after the last one. One loop serves both: a call of the event loop
    per sample cost 0.18 µs a call even when no collision was due (measured), and an
    event step factored into a separate (inlined) function made the event loop 3x slower.

    Returns ``(status, collisions, samples taken)``.
    """
    L = pf[P_L]
    g = pf[P_G]
    d = pf[P_D]
    mu = pf[P_MU]
    nu = pf[P_NU]
    mu_c = pf[P_MU_C]
    nu_c = pf[P_NU_C]
    gam = 0.0
    u = 0.0
    if variant >= DRAG:  # (pruned in the other variants)
        gam = pf[P_GAMMA]
        u = pf[P_U]
    t_c = pf[P_TC]
    collapse_ratio = pf[P_RATIO]
    rebase_every = pi[Q_REBASE]
    block = pi[Q_BLOCK]
    pf_levels = min(pi[Q_PREFETCH], qo.shape[0] - 1)
    lookahead = pi[Q_LOOKAHEAD] != 0
    tc_keeps_nu = pi[Q_TC_RULE] == TC_MU
    N = x.shape[0]
    uroot = np.uint64(qt.shape[0] - 1)
    ukroot = np.uint64(qk.shape[0] - 1)
    q1 = qo[1]
    nlog = log_t.shape[0]
    tcm = t_c > 0.0
    sampling = n_samples > 0
    hints = np.full(3, N // 2, dtype=np.int64)  # the searches' previous answers
    nsnap = snap_x.shape[0]
    nbins = hist.shape[1]
    width = (hist_hi - hist_lo) / nbins if nbins > 0 else 1.0
    ks = 0
    t_target = t_start + k0 * dt if sampling else t_until
    t_loc = (t_target - fs[F_EPOCH_HI]) - fs[F_EPOCH_LO]
    n = 0
    status = REACHED_TIME
    while True:
        if n >= max_events:
            status = REACHED_MAX_EVENTS
            break
        te = qt[uroot]
        if te > t_loc:
            if t_loc > fs[F_TNOW]:
                fs[F_TNOW] = t_loc
            if not sampling:
                break
            ki = np.uint64(ks)
            t = fs[F_TNOW]
            dtp = t - fs[F_TP]
            out_t[ki] = fs[F_EPOCH_HI] + (fs[F_EPOCH_LO] + t)
            out_p[ki] = fs[F_P] - fly_dp(variant, fs[F_P], N, dtp, g, gam, u)
            out_s2[ki] = fs[F_S2] + fly_ds2(variant, fs[F_P], fs[F_S2], N, dtp, g, gam, u)
            out_ev[ki] = ic[I_EVENTS]
            # window count and crossings as differences of floor sums (one search each)
            y0 = _pos(0, t, x, v, tc, g, variant, gam, u)
            s_lo = _floor_sum_near(win_lo, t, x, v, tc, g, L, y0, hints, 0, variant, gam, u)
            out_cnt[ki] = s_lo - _floor_sum_near(win_lo + win_len, t, x, v, tc, g, L, y0,
                                                hints, 1, variant, gam, u)
            if x_cross != win_lo:
                s_lo = _floor_sum_near(x_cross, t, x, v, tc, g, L, y0, hints, 2, variant,
                                       gam, u)
            out_cross[ki] = s_lo - N * ic[I_SHIFTS]
            # its row: the snapshot samples of this call before it (no counter carried
            # through the event loop: one cost 3-6 % of its speed at N = 1000, measured)
            rs = nsnap
            if nsnap > 0 and (k0 + ks) % snap_every == snap_phase:
                rs = snapshot_rows_before(k0, ks, snap_every, snap_phase)
            if rs < nsnap:
                sx = snap_x[rs]
                sv = snap_v[rs]
                ss = snap_side[rs]
                for i in range(N):
                    ddt = t - tc[i]
                    xi = fly_x(variant, x[i], v[i], ddt, g, gam, u)
                    xi -= L * math.floor(xi / L)  # cheaper than fmod; frame is near [0, L)
                    if xi >= L:
                        xi -= L
                    elif xi < 0.0:
                        xi += L
                    sx[i] = xi if 0.0 <= xi < L else 0.0
                    sv[i] = fly_v(variant, v[i], ddt, g, gam, u)
                    ss[i] = side[i]
            if nbins > 0:
                for i in range(N):
                    vi = fly_v(variant, v[i], t - tc[i], g, gam, u)
                    f = (vi - hist_lo) / width
                    j = 0
                    if f >= nbins:
                        j = nbins - 1
                    elif f > 0:
                        j = int(f)
                    hist[0, j] += 1
                    if side[i] < 0:
                        hist[1, j] += 1
                    elif side[i] > 0:
                        hist[2, j] += 1
            ks += 1
            if ks >= n_samples:
                break
            t_target = t_start + (k0 + ks) * dt
            t_loc = (t_target - fs[F_EPOCH_HI]) - fs[F_EPOCH_LO]
            continue
        if te == np.inf:
            status = NO_MORE_EVENTS
            break
        k = qk[ukroot]
        a = k + 1
        if a == N:
            a = 0
        # unsigned indices: no negative-index wrap-around code (see _argmin8)
        ua = np.uint64(a)
        ub = np.uint64(k)
        qt[ub] = np.inf
        if pf_levels > 0:
            # retire this pair first: the root is then the runner-up, the next event unless
            # a re-predicted neighbour comes earlier; fetch its lines while this one is
            # done, and (look-ahead) those of a guess of the event after it (a loop: as an
            # inlined helper the prefetches made the loop 0.92x instead of 1.09x)
            _fix_to_root(k, k, qt, qk, qo)
            r = qk[ukroot]
            p = r
            for ahead in range(2 if lookahead else 1):
                if ahead == 1:
                    p = _guess_next(r, qt, qk, qo)
                _prefetch(x, p - 1)
                _prefetch(x, p + 2)
                _prefetch(v, p - 1)
                _prefetch(v, p + 2)
                _prefetch(tc, p - 1)
                _prefetch(tc, p + 2)
                _prefetch(side, p)
                if tcm:
                    _prefetch(tlast, p)
                    _prefetch(tlast, p + 1)
                _prefetch(qt, p - 1)
                _prefetch(qt, p + 1)
                node = p >> B_SHIFT
                for lev in range(1, pf_levels):
                    _prefetch(qt, qo[lev] + node)
                    _prefetch(qk, qo[lev] - q1 + node)
                    node >>= B_SHIFT
        dtb = te - tc[ub]
        xb = fly_x(variant, x[ub], v[ub], dtb, g, gam, u)
        vb = fly_v(variant, v[ub], dtb, g, gam, u)
        dta = te - tc[ua]
        va = fly_v(variant, v[ua], dta, g, gam, u)
        xa = xb + d
        if a == 0:
            xa -= L
        fast = False
        if tcm:
            fast = te - tlast[ua] < t_c or te - tlast[ub] < t_c
            if fast:
                ic[I_ELASTIC] += 1
            tlast[ua] = te
            tlast[ub] = te
        if variant == 0:  # the paper's model (pruned by numba in every other variant)
            mu_e, nu_e = regularised(fast, mu, nu, tc_keeps_nu)
            va_new, vb_new = collide(va, vb, mu_e, nu_e)
            loss = (1.0 - nu_e) * (va + vb)
        else:  # the laws see the approach speed and the (mass-weighted) cm speed; unit
            # masses make the cm speed |va + vb| / 2 and the loss (1 - nu)(va + vb) exactly
            ma = m[ua] if has_masses(variant) else 1.0
            mb = m[ub] if has_masses(variant) else 1.0
            mu_law, nu_law = law_codes(variant)
            mu_e = restitution(mu_law, mu, math.fabs(vb - va), mu_c)
            nu_e = restitution(nu_law, nu, math.fabs(ma * va + mb * vb) / (ma + mb), nu_c)
            mu_e, nu_e = regularised(fast, mu_e, nu_e, tc_keeps_nu)
            if has_masses(variant):
                va_new, vb_new = collide_masses(va, vb, mu_e, nu_e, ma, mb)
            else:
                va_new, vb_new = collide(va, vb, mu_e, nu_e)
            loss = (1.0 - nu_e) * (ma * va + mb * vb)  # of the mass-weighted momentum
        dtp = te - fs[F_TP]
        p_old = fs[F_P]
        fs[F_P] = p_old - fly_dp(variant, p_old, N, dtp, g, gam, u) + (va_new + vb_new) \
            - (va + vb)
        fs[F_S2] += (fly_ds2(variant, p_old, fs[F_S2], N, dtp, g, gam, u)
                     + (va_new * va_new + vb_new * vb_new) - (va * va + vb * vb))
        fs[F_TP] = te
        side[ua] = -1
        side[ub] = 1
        x[ua] = xa
        v[ua] = va_new
        tc[ua] = te
        x[ub] = xb
        v[ub] = vb_new
        tc[ub] = te
        hi, err = _two_sum(fs[F_MLOSS_HI], loss)
        fs[F_MLOSS_HI] = hi
        fs[F_MLOSS_LO] += err
        fs[F_TNOW] = te
        if n < nlog:
            log_t[n] = fs[F_EPOCH_HI] + (fs[F_EPOCH_LO] + te)
            log_k[n] = k
            log_va[n] = va
            log_vb[n] = vb
        recent[ic[I_RECENT]] = k
        ic[I_RECENT] = (ic[I_RECENT] + 1) % RECENT
        n += 1
        ic[I_EVENTS] += 1

        # the colliding pair now separates (v_a' - v_b' = -mu (v_a - v_b) >= 0 exactly,
        # by monotone rounding of cm +- h); its neighbours are re-predicted
        km = k - 1 if k > 0 else N - 1
        qt[np.uint64(km)] = _predict(km, te, x, v, tc, N, L, g, d, variant, gam, u)
        if a != km:
            qt[ua] = _predict(a, te, x, v, tc, N, L, g, d, variant, gam, u)
        if 0 < k < N - 1:
            if pf_levels > 0:
                _fix_up(km, a, qt, qk, qo)
            else:  # k was not retired: its old time is on every level above it
                _fix_to_root(km, a, qt, qk, qo)
        else:
            _fix_wrap(k, N, qt, qk, qo)

        ic[I_BLOCK_COUNT] += 1
        if ic[I_BLOCK_COUNT] >= block:
            t_abs = fs[F_EPOCH_HI] + (fs[F_EPOCH_LO] + te)
            span = t_abs - fs[F_BLOCK_T0]
            nb = ic[I_BLOCKS]
            if nb > 0 and span < collapse_ratio * (fs[F_SPAN_SUM] / nb):
                status = COLLAPSE
                break
            fs[F_SPAN_SUM] += span
            ic[I_BLOCKS] = nb + 1
            fs[F_BLOCK_T0] = t_abs
            ic[I_BLOCK_COUNT] = 0

        ic[I_SINCE_REBASE] += 1
        if ic[I_SINCE_REBASE] >= rebase_every or xb < -2.0 * L or xb > 4.0 * L:
            if variant < DRAG:
                _rebase(te, x, v, tc, tlast, qt, fs, ic, N, L, g)
            else:
                _rebase_v(te, x, v, tc, tlast, qt, fs, ic, N, L, g, variant, gam, u)
            t_loc = (t_target - fs[F_EPOCH_HI]) - fs[F_EPOCH_LO]
    return status, n, ks


_EMPTY_F = np.zeros(0)
_EMPTY_I = np.zeros(0, dtype=np.int64)
# the sampling arguments of the event loop when it only advances: no outputs, snapshots or
# histogram bins, histogram range (0, 1)
_NO_SAMPLES = (_EMPTY_F, _EMPTY_F, _EMPTY_F, _EMPTY_I, _EMPTY_I, _EMPTY_I, np.zeros((0, 0)),
               np.zeros((0, 0)), np.zeros((0, 0), dtype=np.int8), np.int64(1), np.int64(0),
               np.zeros((3, 0), dtype=np.int64), 0.0, 1.0)


_COMPILED: dict = {}


def _type_key(a):
    if isinstance(a, np.ndarray):
        return a.dtype.num, a.ndim, a.flags.c_contiguous
    return type(a)


def variant(mu_law: int = LAW_CONSTANT, nu_law: int = LAW_CONSTANT,
            drag: bool = False, masses: bool = False) -> int:
    """The code of the event loop's physics: the restitution laws of ``mu`` and ``nu``
    (``LAW_*``), whether the grains feel linear air drag and whether their masses differ;
    0 is the paper's model."""
    return mu_law * NLAWS + nu_law + (DRAG if drag else 0) + (MASSES if masses else 0)


def call_literal(fn, args: tuple, *literals: int, compiling=None):
    """Call the jitted ``fn`` compiled for the types of ``args`` followed by the integer
    ``literals`` as numba literals, through its machine code's entry point (numba's
    dispatch would retype a literal argument at every call: 22 ms a call, measured).
    The first call for a signature compiles (or loads from numba's cache), inside the
    context ``compiling()`` if one is given."""
    key = (fn, literals, *map(_type_key, args))
    entry = _COMPILED.get(key)
    if entry is None:
        sig = (*map(numba.typeof, args), *map(types.literal, literals))
        if compiling is None:
            fn.compile(sig)
        else:
            with compiling():
                fn.compile(sig)
        entry = _COMPILED[key] = fn.overloads[sig].entry_point
    return entry(*args, *literals)


def _run_loop(args: tuple, code: int):
    """Call the event loop for the physics ``code`` (:func:`variant`) as a literal
    (:func:`call_literal`)."""
    return call_literal(_loop, args, code)


def advance(x, v, tc, tlast, side, qt, qk, qo, fs, ic, recent, pf, pi,
            t_until, max_events, log_t, log_k, log_va, log_vb, physics=0, masses=None,
            runner=None):
    """Process collisions in time order up to absolute time ``t_until``.

    Parameters
    ----------
    x, v, tc, tlast : float64 arrays, shape (N,)
        Grain positions, velocities, clocks and last-collision times (local time).
    side : int8 array, shape (N,)
        Side of each grain's last collision: -1 with the grain below, +1 with the grain
        above, 0 none yet.
    qt, qk, qo : float64, int64, int64 arrays
        Event queue (8-ary tournament tree of predicted pair collisions): times of all
        slots, pairs of the internal slots, level offsets (:func:`empty_queue`).
    fs, ic : float64 array (NF,), int64 array (NI,)
        Scalar state (see the ``F_*`` and ``I_*`` indices).
    recent : int64 array (RECENT,)
        Ring of the pairs of the latest collisions (diagnostics).
    pf : float64 array (NPF,)
        ``L, g, d, mu, nu, t_c`` (``t_c = 0``: TC model off; in time units) and the
        collapse ratio: a
        block spanning less than it times the mean span of the earlier blocks is a collapse.
    pi : int64 array (NPI,)
        Collisions between rebases; collisions per collapse-detection block; bottom
        levels of the queue to prefetch for the next event (0: no prefetching); whether
        prefetching also fetches a guess of the event two ahead (1) or not (0); the TC
        rule (``TC_ELASTIC``: a collision within ``t_c`` gets ``mu = nu = 1``; ``TC_MU``:
        ``mu = 1``, ``nu`` kept).
    t_until : float
        Absolute time to stop at (may be ``inf`` when ``max_events`` bounds the call).
    max_events : int
        Stop after this many collisions in this call.
    log_t, log_k, log_va, log_vb : arrays
        If non-empty, the first collisions of this call are logged there: absolute time,
        pair index, pre-collision velocities of the upper (a) and lower (b) grain.
    runner : callable, optional
        ``runner(args, physics)`` runs the event loop instead of a call on its own (the
        interleaved loop of :mod:`grainpipe._interleave`; same results).

    Returns
    -------
    status : int
        ``REACHED_TIME`` (the current time is then ``t_until``), ``REACHED_MAX_EVENTS``,
        ``COLLAPSE`` or ``NO_MORE_EVENTS`` (the current time is then that of the last
        collision).
    n : int
        Collisions processed in this call.
    """
    run = runner or _run_loop
    status, n, _ = run((x, v, tc, tlast, side, qt, qk, qo, fs, ic, recent, pf, pi,
                       float(t_until), np.int64(max_events), log_t, log_k, log_va,
                       log_vb, 0.0, 0.0, np.int64(0), np.int64(0), 0.0, 1.0, 0.0,
                       *_NO_SAMPLES, _EMPTY_F if masses is None else masses),
              physics)
    return status, n


@njit(cache=True, inline="always")
def _pos(i, t, x, v, tc, g, variant, gam, u):
    k = np.uint64(i)  # unsigned: no wrap-around code (see _argmin8)
    dt = t - tc[k]
    return fly_x(variant, x[k], v[k], dt, g, gam, u)


@njit(cache=True)
def _below(z, t, x, v, tc, g, variant, gam, u):
    """Number of grains whose frame position at local time ``t`` is below ``z``.

    Frame positions increase with the grain index, so this is a binary search with
    O(log N) lazy position evaluations.
    """
    lo = 0
    hi = x.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if _pos(mid, t, x, v, tc, g, variant, gam, u) < z:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, inline="always")
def _pos_ext(i, t, x, v, tc, g, variant, gam, u):
    """:func:`_pos` extended by ``-inf`` below grain 0 and ``+inf`` above grain ``N - 1``."""
    N = x.shape[0]
    p = _pos(min(max(i, 0), N - 1), t, x, v, tc, g, variant, gam, u)
    p = -np.inf if i < 0 else p
    return np.inf if i >= N else p


# not inlined (unlike its callers): its three call sites in the event loop would each be
# compiled in full, 10 % of every variant's compile time (measured; no slower to run)
@njit(cache=True)
def _below_near(z, t, x, v, tc, g, hints, slot, variant, gam, u):
    """:func:`_below` when the answer is probably within one of ``hints[slot]``.

    Between two samples a window edge moves past a grain or two at most (at N = 100 and 10
    samples per time unit: within one in 89 % of the samples, measured), so the four
    positions around the previous answer ``h`` are evaluated (independently, no branch):
    if ``p(h - 2) < z <= p(h + 1)`` the answer is ``h - 1 + [p(h - 1) < z] + [p(h) < z]``;
    anything else falls back to the binary search. Same result as :func:`_below` for
    sorted positions.
    """
    h = hints[slot]
    p0 = _pos_ext(h - 2, t, x, v, tc, g, variant, gam, u)
    p1 = _pos_ext(h - 1, t, x, v, tc, g, variant, gam, u)
    p2 = _pos_ext(h, t, x, v, tc, g, variant, gam, u)
    p3 = _pos_ext(h + 1, t, x, v, tc, g, variant, gam, u)
    if p0 < z <= p3:
        c = h - 1 + np.int64(p1 < z) + np.int64(p2 < z)
    else:
        c = _below(z, t, x, v, tc, g, variant, gam, u)
    hints[slot] = c
    return c


@njit(cache=True, inline="always")
def _floor_sum_near(z, t, x, v, tc, g, L, y0, hints, slot, variant, gam, u):
    """``sum_i floor((y_i - z) / L)`` over the frame positions ``y_i`` at local time ``t``
    (``y0``: that of grain 0), its search started from ``hints[slot]``.

    All ``y_i`` lie in ``[y0, y0 + L)``, so the floors are ``m = floor((y0 - z) / L)`` or
    ``m + 1``, the latter for the grains at or above ``z + (m + 1) L``. Where rounding
    could make ``m`` one too small (``y0 - z`` a multiple of ``L`` to within rounding)
    the sum comes out the same, as no grain lies below ``z + m L``.

    Differences of these sums count grains: ``S(lo) - S(lo + length)`` is the number in
    the window ``[lo, lo + length)`` mod L, and the decrease of ``S(x0)`` over time the net
    number of downward crossings of ``x0``.
    """
    N = x.shape[0]
    m = math.floor((y0 - z) / L)
    # the slot as an int64, not the literal of its call site: one compile of _below_near
    # per variant, not one per slot (0.5-0.7 s each, measured)
    return np.int64(N * (m + 1)) - _below_near(z + (m + 1) * L, t, x, v, tc, g, hints,
                                               np.int64(slot), variant, gam, u)


@njit(cache=True)
def window_count(t, x, v, tc, g, L, lo, length, variant, gam, u):
    """Grains with wrapped position in ``[lo, lo + length)`` (mod L) at local time ``t``:
    ``S(lo) - S(lo + length)`` (:func:`_floor_sum_near`).

    ``0 <= lo < L`` and ``0 < length <= L``. O(log N).
    """
    y0 = _pos(0, t, x, v, tc, g, variant, gam, u)
    hints = np.full(2, x.shape[0] // 2, dtype=np.int64)
    return (_floor_sum_near(lo, t, x, v, tc, g, L, y0, hints, 0, variant, gam, u)
            - _floor_sum_near(lo + length, t, x, v, tc, g, L, y0, hints, 1, variant, gam, u))


@njit(cache=True)
def crossing_count(t, x, v, tc, g, L, x0, shifts, variant, gam, u):
    """``sum_i floor((u_i - x0) / L)`` over the unwrapped positions ``u_i`` at time ``t``.

    Its decrease between two times is the net number of grains that crossed the
    cross-section ``x0`` downwards. O(log N): all frame positions lie in one period.
    """
    y0 = _pos(0, t, x, v, tc, g, variant, gam, u)
    hints = np.full(1, x.shape[0] // 2, dtype=np.int64)
    return (_floor_sum_near(x0, t, x, v, tc, g, L, y0, hints, 0, variant, gam, u)
            - x.shape[0] * shifts)


def sample(x, v, tc, tlast, side, qt, qk, qo, fs, ic, recent, pf, pi,
           t_start, dt, k0, n, win_lo, win_len, x_cross,
           out_t, out_p, out_s2, out_ev, out_cnt, out_cross,
           snap_x, snap_v, snap_side, hist, hist_lo, hist_hi, physics=0, masses=None,
           runner=None, snap_every=1, snap_phase=0):
    """Run to the sample times ``t_start + (k0 + k) dt`` (absolute, ``0 <= k < n``),
    observing at each.

    A plain function, like :func:`advance`: both call the one compiled event loop with
    arguments of the same types, so it is compiled once (compiling it twice, for two
    jitted callers, doubled the cold start).

    The dynamics is exactly that of :func:`advance` (observation changes no state that
    the event loop reads). Per sample, O(log N): time, total momentum ``sum v``,
    ``sum v**2``, collisions so far, the grain count in the window ``[win_lo, win_lo +
    win_len)`` and :func:`crossing_count` at ``x_cross``. If ``snap_x`` has rows, O(N):
    wrapped positions, velocities and last-collision sides of all grains, at the samples
    whose index ``k0 + k`` is ``snap_phase`` modulo ``snap_every``, one row each in
    order while rows are left. If ``hist`` has
    bins, O(N): velocities binned on ``[hist_lo, hist_hi)`` into ``hist[0]`` (all),
    ``hist[1]`` (last collision with the grain below), ``hist[2]`` (with the grain above);
    the first and last bins also take the values beyond the range.

    Returns
    -------
    status : int
        As :func:`advance`; anything but ``REACHED_TIME`` stops sampling.
    k : int
        Samples taken.
    """
    run = runner or _run_loop
    status, _, k = run((x, v, tc, tlast, side, qt, qk, qo, fs, ic, recent, pf, pi,
                       np.inf, np.int64(2**62), _EMPTY_F, _EMPTY_I, _EMPTY_F,
                       _EMPTY_F, float(t_start), float(dt), np.int64(k0), np.int64(n),
                       float(win_lo), float(win_len), float(x_cross),
                       out_t, out_p, out_s2, out_ev, out_cnt, out_cross,
                       snap_x, snap_v, snap_side, np.int64(snap_every),
                       np.int64(snap_phase), hist, float(hist_lo),
                       float(hist_hi), _EMPTY_F if masses is None else masses),
              physics)
    return status, k


@njit(cache=True)
def state_at(x, v, tc, g, t, out_x, out_v, variant, gam, u):
    """Positions (same frame as ``x``) and velocities of all grains at local time ``t``."""
    for i in range(x.shape[0]):
        dt = t - tc[i]
        out_x[i] = fly_x(variant, x[i], v[i], dt, g, gam, u)
        out_v[i] = fly_v(variant, v[i], dt, g, gam, u)
