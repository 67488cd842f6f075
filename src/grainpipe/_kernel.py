"""Event-driven kernel of the paper's model (numba only: arrays and floats in, arrays out).

Nothing here does I/O or knows about higher-level objects; :mod:`grainpipe.simulation`
owns the arrays and calls these functions.

State layout
------------
Grains are labelled ``0 .. N-1`` from the bottom up and keep their labels for ever (they
never pass each other). Positions are kept *unwrapped within one frame*:
``x[0] < x[1] < ... < x[N-1] < x[0] + L``; the periodic image of grain 0 sits above grain
``N-1``. Pair ``j`` is (lower grain ``j``, upper grain ``j+1 mod N``); its gap is
``x[j+1] - x[j] - d`` (plus ``L`` for ``j = N-1``).

Every grain carries a lazy clock: ``(x[i], v[i])`` hold its state at local time
``tc[i]``; at local time ``t`` it is at ``x[i] + dt (v[i] - g dt / 2)`` with velocity
``v[i] - g dt``, ``dt = t - tc[i]``. Gravity is common to all grains, so the gap of a
pair changes linearly in time and collision times are exact divisions.

The event queue is a tournament tree over the ``N`` pairs: ``P`` (a power of two >= N)
leaves at ``qt[P + j]`` (predicted collision time of pair ``j``, local, ``inf`` if none)
and ``qk[P + j] = j``; each internal node ``i`` holds the earlier of its children
``2i, 2i+1`` (ties to the left), so the root ``qt[1], qk[1]`` is the next event.

Every ``rebase_every`` collisions, and whenever a colliding grain has drifted out of
``[-2L, 4L]``, the time origin moves to the current event and all positions move by a
whole number of pipe lengths (so ``0 <= x[0] < L``), keeping doubles small for runs of
any length. The absolute time is ``epoch_hi + epoch_lo + t_local``
(a compensated sum) and the unwrapped position is ``x - shifts * L``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# float scalars ``fs``
F_TNOW = 0  # current local time
F_EPOCH_HI = 1  # absolute time of the local origin, high part
F_EPOCH_LO = 2  # ... low part (compensated sum)
F_MLOSS_HI = 3  # sum over collisions of (1 - nu_eff) (v_a + v_b), high part
F_MLOSS_LO = 4  # ... low part
F_BLOCK_T0 = 5  # absolute time at the start of the current collapse-detection block
F_SPAN_SUM = 6  # sum of the spans of completed blocks
F_TP = 7  # local time at which F_P and F_S2 hold
F_P = 8  # total momentum sum_i v_i at local time F_TP
F_S2 = 9  # sum_i v_i**2 at local time F_TP
NF = 12

# model parameters ``pf`` and engine settings ``pi``
P_L, P_G, P_D, P_MU, P_NU, P_TC, P_RATIO = range(7)
NPF = 7
Q_REBASE, Q_BLOCK = range(2)
NPI = 2

# integer scalars ``ic``
I_EVENTS = 0  # collisions processed
I_SINCE_REBASE = 1  # collisions since the last rebase
I_SHIFTS = 2  # pipe lengths added to all positions so far
I_BLOCK_COUNT = 3  # collisions in the current collapse-detection block
I_BLOCKS = 4  # completed blocks
I_ELASTIC = 5  # collisions made elastic by the TC model
I_REBASES = 6  # number of rebases
I_RECENT = 7  # write position in the ``recent`` ring
NI = 8

RECENT = 32  # pairs of the most recent collisions kept for collapse diagnostics

# status codes returned by ``advance``
REACHED_TIME = 0
REACHED_MAX_EVENTS = 1
COLLAPSE = 2
NO_MORE_EVENTS = 3


def tree_size(N: int) -> int:
    """Number of leaves ``P`` of the tournament tree: the smallest power of two >= N."""
    P = 1
    while P < N:
        P *= 2
    return P


@njit(cache=True, inline="always")
def _two_sum(a, b):
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@njit(cache=True, inline="always")
def collide(va, vb, mu, nu):
    """Post-collision velocities of the upper grain ``a`` and the lower grain ``b``.

    The paper's eq. (1): ``v_a' = (nu-mu)/2 v_a + (nu+mu)/2 v_b`` and
    ``v_b' = (nu+mu)/2 v_a + (nu-mu)/2 v_b``, evaluated as centre-of-mass velocity times
    ``nu`` plus / minus half the relative velocity times ``-mu``. For approaching grains
    (``v_a < v_b``) this guarantees ``v_a' >= v_b'`` in floating point (rounding is
    monotone), so the pair never re-collides through round-off.
    """
    cm = 0.5 * nu * (va + vb)
    h = 0.5 * mu * (vb - va)
    return cm + h, cm - h


@njit(cache=True, inline="always")
def _predict(j, t, x, v, tc, N, L, g, d):
    """Local time of the next collision of pair ``j`` seen from local time ``t``."""
    b = j
    a = j + 1
    if a == N:
        a = 0
    dtb = t - tc[b]
    dta = t - tc[a]
    w = (v[a] - g * dta) - (v[b] - g * dtb)
    if w >= 0.0:
        return np.inf
    gap = (x[a] + dta * (v[a] - 0.5 * g * dta)) - (x[b] + dtb * (v[b] - 0.5 * g * dtb)) - d
    if a == 0:
        gap += L
    if gap <= 0.0:
        return t
    return t + gap / (-w)


@njit(cache=True, inline="always")
def _set_leaf(j, te, qt, qk, P):
    """Set the time of leaf ``j`` and replay the matches up to the root."""
    i = P + j
    qt[i] = te
    i >>= 1
    while i >= 1:
        left = 2 * i
        right = left + 1
        if qt[left] <= qt[right]:
            nt = qt[left]
            nk = qk[left]
        else:
            nt = qt[right]
            nk = qk[right]
        if qt[i] == nt and qk[i] == nk:
            break
        qt[i] = nt
        qk[i] = nk
        i >>= 1


@njit(cache=True)
def build_queue(x, v, tc, qt, qk, N, L, g, d, t):
    """Predict every pair from local time ``t`` and build the tournament tree."""
    P = qt.shape[0] // 2
    for j in range(P):
        qk[P + j] = j
        qt[P + j] = _predict(j, t, x, v, tc, N, L, g, d) if j < N else np.inf
    for i in range(P - 1, 0, -1):
        left = 2 * i
        right = left + 1
        if qt[left] <= qt[right]:
            qt[i] = qt[left]
            qk[i] = qk[left]
        else:
            qt[i] = qt[right]
            qk[i] = qk[right]


@njit(cache=True)
def _rebase(te, x, v, tc, tlast, qt, fs, ic, N, L, g):
    """Move the local time origin to ``te``, shift positions by whole pipe lengths, and
    recompute the running sums of ``v`` and ``v**2`` exactly."""
    p = 0.0
    s2 = 0.0
    for i in range(N):
        dt = te - tc[i]
        x[i] += dt * (v[i] - 0.5 * g * dt)
        v[i] -= g * dt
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
    for i in range(1, qt.shape[0]):
        qt[i] -= te
    hi, err = _two_sum(fs[F_EPOCH_HI], te)
    fs[F_EPOCH_HI] = hi
    fs[F_EPOCH_LO] += err
    fs[F_TNOW] = 0.0
    ic[I_SINCE_REBASE] = 0
    ic[I_REBASES] += 1


@njit(cache=True)
def _loop(x, v, tc, tlast, side, qt, qk, fs, ic, recent, pf, pi,
          t_until, max_events, log_t, log_k, log_va, log_vb,
          t_start, dt, k0, n_samples, win_lo, win_len, x_cross,
          out_t, out_p, out_s2, out_ev, out_cnt, out_cross,
          snap_x, snap_v, snap_side, hist, hist_lo, hist_hi):
    """The event loop of :func:`advance` and :func:`sample` (see those).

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
    t_c = pf[P_TC]
    collapse_ratio = pf[P_RATIO]
    rebase_every = pi[Q_REBASE]
    block = pi[Q_BLOCK]
    N = x.shape[0]
    P = qt.shape[0] // 2
    nlog = log_t.shape[0]
    tcm = t_c > 0.0
    sampling = n_samples > 0
    hints = np.full(4, N // 2, dtype=np.int64)  # the searches' previous answers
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
        te = qt[1]
        if te > t_loc:
            if t_loc > fs[F_TNOW]:
                fs[F_TNOW] = t_loc
            if not sampling:
                break
            k = ks
            t = fs[F_TNOW]
            dtp = t - fs[F_TP]
            out_t[k] = fs[F_EPOCH_HI] + (fs[F_EPOCH_LO] + t)
            out_p[k] = fs[F_P] - N * g * dtp
            out_s2[k] = fs[F_S2] + dtp * (N * g * g * dtp - 2.0 * g * fs[F_P])
            out_ev[k] = ic[I_EVENTS]
            out_cnt[k] = _window_count_near(t, x, v, tc, g, L, win_lo, win_len, hints)
            out_cross[k] = _crossing_count_near(t, x, v, tc, g, L, x_cross, ic[I_SHIFTS],
                                                hints)
            if k < nsnap or nbins > 0:
                for i in range(N):
                    ddt = t - tc[i]
                    vi = v[i] - g * ddt
                    if k < nsnap:
                        xi = x[i] + ddt * (v[i] - 0.5 * g * ddt)
                        xi -= L * math.floor(xi / L)  # cheaper than fmod; frame is near [0, L)
                        if xi >= L:
                            xi -= L
                        elif xi < 0.0:
                            xi += L
                        snap_x[k, i] = xi if 0.0 <= xi < L else 0.0
                        snap_v[k, i] = vi
                        snap_side[k, i] = side[i]
                    if nbins > 0:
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
        k = qk[1]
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
        if tcm:
            if te - tlast[a] < t_c or te - tlast[b] < t_c:
                mu_e = 1.0
                nu_e = 1.0
                ic[I_ELASTIC] += 1
            tlast[a] = te
            tlast[b] = te
        va_new, vb_new = collide(va, vb, mu_e, nu_e)
        dtp = te - fs[F_TP]
        p_old = fs[F_P]
        fs[F_P] = p_old - N * g * dtp + (va_new + vb_new) - (va + vb)
        fs[F_S2] += (dtp * (N * g * g * dtp - 2.0 * g * p_old)
                     + (va_new * va_new + vb_new * vb_new) - (va * va + vb * vb))
        fs[F_TP] = te
        side[a] = -1
        side[b] = 1
        x[a] = xa
        v[a] = va_new
        tc[a] = te
        x[b] = xb
        v[b] = vb_new
        tc[b] = te
        hi, err = _two_sum(fs[F_MLOSS_HI], (1.0 - nu_e) * (va + vb))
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
        _set_leaf(k, np.inf, qt, qk, P)
        km = k - 1 if k > 0 else N - 1
        _set_leaf(km, _predict(km, te, x, v, tc, N, L, g, d), qt, qk, P)
        if a != km:
            _set_leaf(a, _predict(a, te, x, v, tc, N, L, g, d), qt, qk, P)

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
            _rebase(te, x, v, tc, tlast, qt, fs, ic, N, L, g)
            t_loc = (t_target - fs[F_EPOCH_HI]) - fs[F_EPOCH_LO]
    return status, n, ks


@njit(cache=True)
def advance(x, v, tc, tlast, side, qt, qk, fs, ic, recent, pf, pi,
            t_until, max_events, log_t, log_k, log_va, log_vb):
    """Process collisions in time order up to absolute time ``t_until``.

    Parameters
    ----------
    x, v, tc, tlast : float64 arrays, shape (N,)
        Grain positions, velocities, clocks and last-collision times (local time).
    side : int8 array, shape (N,)
        Side of each grain's last collision: -1 with the grain below, +1 with the grain
        above, 0 none yet.
    qt, qk : float64 / int64 arrays, shape (2P,)
        Tournament tree of predicted pair collisions.
    fs, ic : float64 array (NF,), int64 array (NI,)
        Scalar state (see the ``F_*`` and ``I_*`` indices).
    recent : int64 array (RECENT,)
        Ring of the pairs of the latest collisions (diagnostics).
    pf : float64 array (NPF,)
        ``L, g, d, mu, nu, t_c`` (``t_c = 0``: TC model off) and the collapse ratio: a
        block spanning less than it times the mean span of the earlier blocks is a collapse.
    pi : int64 array (NPI,)
        Collisions between rebases; collisions per collapse-detection block.
    t_until : float
        Absolute time to stop at (may be ``inf`` when ``max_events`` bounds the call).
    max_events : int
        Stop after this many collisions in this call.
    log_t, log_k, log_va, log_vb : arrays
        If non-empty, the first collisions of this call are logged there: absolute time,
        pair index, pre-collision velocities of the upper (a) and lower (b) grain.

    Returns
    -------
    status : int
        ``REACHED_TIME`` (the current time is then ``t_until``), ``REACHED_MAX_EVENTS``,
        ``COLLAPSE`` or ``NO_MORE_EVENTS`` (the current time is then that of the last
        collision).
    n : int
        Collisions processed in this call.
    """
    z1 = np.zeros(0)
    z1i = np.zeros(0, dtype=np.int64)
    z2 = np.zeros((0, 0))
    status, n, _ = _loop(x, v, tc, tlast, side, qt, qk, fs, ic, recent, pf, pi,
                         t_until, max_events, log_t, log_k, log_va, log_vb,
                         0.0, 0.0, 0, 0, 0.0, 1.0, 0.0, z1, z1, z1, z1i, z1i, z1i,
                         z2, z2, np.zeros((0, 0), dtype=np.int8),
                         np.zeros((3, 0), dtype=np.int64), 0.0, 1.0)
    return status, n


@njit(cache=True, inline="always")
def _pos(i, t, x, v, tc, g):
    dt = t - tc[i]
    return x[i] + dt * (v[i] - 0.5 * g * dt)


@njit(cache=True)
def _below(z, t, x, v, tc, g):
    """Number of grains whose frame position at local time ``t`` is below ``z``.

    Frame positions increase with the grain index, so this is a binary search with
    O(log N) lazy position evaluations.
    """
    lo = 0
    hi = x.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if _pos(mid, t, x, v, tc, g) < z:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def _below_near(z, t, x, v, tc, g, hints, slot):
    """:func:`_below` when the answer is probably ``hints[slot]`` or a neighbour of it.

    Between two samples a window edge moves past a grain or two at most, so the previous
    answer is checked first (two lazy positions, branches that predict well) and its
    neighbours next; anything else falls back to the binary search. Same result as
    :func:`_below` for sorted positions.
    """
    N = x.shape[0]
    h = hints[slot]
    for c in (h, h + 1, h - 1):
        if 0 <= c <= N and (c == 0 or _pos(c - 1, t, x, v, tc, g) < z) \
                and (c == N or _pos(c, t, x, v, tc, g) >= z):
            hints[slot] = c
            return c
    c = _below(z, t, x, v, tc, g)
    hints[slot] = c
    return c


@njit(cache=True)
def _window_count_near(t, x, v, tc, g, L, lo, length, hints):
    """:func:`window_count`, its searches started from ``hints`` (slots 0-2)."""
    y0 = _pos(0, t, x, v, tc, g)
    a = lo + L * math.ceil((y0 - lo) / L)
    if a < y0:
        a += L
    elif a >= y0 + L:
        a -= L
    top = y0 + L
    b = a + length
    if b > top:  # the window straddles the top of the frame: two pieces
        return (x.shape[0] - _below_near(a, t, x, v, tc, g, hints, 0)
                + _below_near(b - L, t, x, v, tc, g, hints, 2))
    return (_below_near(b, t, x, v, tc, g, hints, 1)
            - _below_near(a, t, x, v, tc, g, hints, 0))


@njit(cache=True)
def _crossing_count_near(t, x, v, tc, g, L, x0, shifts, hints):
    """:func:`crossing_count`, its search started from ``hints`` (slot 3)."""
    N = x.shape[0]
    y0 = _pos(0, t, x, v, tc, g)
    m = math.floor((y0 - x0) / L)
    above = N - _below_near(x0 + (m + 1) * L, t, x, v, tc, g, hints, 3)
    return np.int64(N * m + above) - N * shifts


@njit(cache=True)
def window_count(t, x, v, tc, g, L, lo, length):
    """Grains with wrapped position in ``[lo, lo + length)`` (mod L) at local time ``t``.

    ``0 <= lo < L`` and ``0 < length <= L``. O(log N).
    """
    return _window_count_near(t, x, v, tc, g, L, lo, length,
                              np.full(4, x.shape[0] // 2, dtype=np.int64))


@njit(cache=True)
def crossing_count(t, x, v, tc, g, L, x0, shifts):
    """``sum_i floor((u_i - x0) / L)`` over the unwrapped positions ``u_i`` at time ``t``.

    Its decrease between two times is the net number of grains that crossed the
    cross-section ``x0`` downwards. O(log N): all frame positions lie in one period.
    """
    return _crossing_count_near(t, x, v, tc, g, L, x0, shifts,
                                np.full(4, x.shape[0] // 2, dtype=np.int64))


@njit(cache=True)
def sample(x, v, tc, tlast, side, qt, qk, fs, ic, recent, pf, pi,
           t_start, dt, k0, n, win_lo, win_len, x_cross,
           out_t, out_p, out_s2, out_ev, out_cnt, out_cross,
           snap_x, snap_v, snap_side, hist, hist_lo, hist_hi):
    """Run to the sample times ``t_start + (k0 + k) dt`` (absolute, ``0 <= k < n``),
    observing at each.

    The dynamics is exactly that of :func:`advance` (observation changes no state that
    the event loop reads). Per sample, O(log N): time, total momentum ``sum v``,
    ``sum v**2``, collisions so far, the grain count in the window ``[win_lo, win_lo +
    win_len)`` and :func:`crossing_count` at ``x_cross``. If ``snap_x`` has rows, O(N):
    wrapped positions, velocities and last-collision sides of all grains. If ``hist`` has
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
    e0 = np.zeros(0)
    i0 = np.zeros(0, dtype=np.int64)
    status, _, k = _loop(x, v, tc, tlast, side, qt, qk, fs, ic, recent, pf, pi,
                         np.inf, np.int64(2**62), e0, i0, e0, e0,
                         t_start, dt, k0, n, win_lo, win_len, x_cross,
                         out_t, out_p, out_s2, out_ev, out_cnt, out_cross,
                         snap_x, snap_v, snap_side, hist, hist_lo, hist_hi)
    return status, k


@njit(cache=True)
def state_at(x, v, tc, g, t, out_x, out_v):
    """Positions (same frame as ``x``) and velocities of all grains at local time ``t``."""
    for i in range(x.shape[0]):
        dt = t - tc[i]
        out_x[i] = x[i] + dt * (v[i] - 0.5 * g * dt)
        out_v[i] = v[i] - g * dt
