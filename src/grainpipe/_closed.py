"""Event loop of the closed pipe (numba only): a floor at ``x = 0`` instead of the
periodic wrap, and a column of grains at rest on it.

The geometry differs from the periodic pipe's in three places, so it has a loop of its
own (the paper's loop, :func:`grainpipe._kernel._loop`, is untouched); the physics is the
same seam (:mod:`grainpipe._physics`: the collision rule, the restitution laws, the
masses, the drag's flight), compiled per variant from the same functions. Under drag a
grain's impact on the surface has no closed form (:func:`drop_time_drag`).

State
-----
Grains ``0 .. N-1`` from the bottom up, ``0 <= x[0] <= x[1] - d <= ...``, lazy clocks as
in the periodic loop. The lowest ``c = cl[C_REST]`` grains are *at rest*: grain ``i < c``
sits at ``x[i] = i d`` with ``v[i] = 0`` and does not move (its clock is not used). The
lowest flying grain ``c`` flies above the *surface* ``c d``: the floor (``c = 0``) or the
top of the resting column.

Queue slots (the tournament tree of :mod:`grainpipe._queue`, ``N`` leaves): slot ``j <
N - 1`` is the pair ``(j, j + 1)``: ``inf`` when both rest, the bounce of grain ``j + 1``
on the column when ``j = c - 1``, their collision when both fly. Slot ``N - 1`` is the
bounce of grain 0 on the floor while nothing rests (``inf`` after).

A bounce at impact speed ``s`` leaves at ``e(s) s``: the floor's restitution on the floor,
the grain-grain ``mu`` (or its law) on the column (the column, held by the floor, does not
move: the collision rule with an immovable partner). The grain comes to rest instead when
it would rise less than ``h_rest`` (``(e s)**2 <= 2 g h_rest``), or when its previous
event was less than the TC duration ``t_c`` before (a lasting contact, e.g. a grain
squeezed between the column and the grain above). Without such a rule a bouncing grain
makes infinitely many bounces in a finite time: the bouncing ball's geometric series
under a constant restitution, a series whose terms shrink only as a power of their number
under a law that tends to 1 at low speed (McNamara's: the speeds fall as ``n**(-4/3)``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._kernel import _two_sum
from ._layout import (
    COLLAPSE,
    F_BLOCK_T0,
    F_EPOCH_HI,
    F_EPOCH_LO,
    F_SETTLED,
    F_SPAN_SUM,
    F_TNOW,
    I_BLOCK_COUNT,
    I_BLOCKS,
    I_ELASTIC,
    I_EVENTS,
    I_REBASES,
    I_RECENT,
    I_SINCE_REBASE,
    NO_MORE_EVENTS,
    P_D,
    P_G,
    P_GAMMA,
    P_MU,
    P_MU_C,
    P_NU,
    P_NU_C,
    P_RATIO,
    P_TC,
    P_U,
    Q_BLOCK,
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
    fly_v,
    fly_x,
    has_drag,
    has_masses,
    law_codes,
    meet,
    phi1,
    phi2,
    regularised,
    restitution,
)
from ._queue import _fix_to_root, build_from_leaves

# the closed pipe's own integer scalars ``cl``
C_REST = 0  # grains at rest (the lowest ones)
C_BOUNCES = 1  # bounces on the floor or the column
NCL = 2
# the floor's parameters ``ff``: its restitution (the law's E) and the law's parameter
FF_E = 0
FF_C = 1
FF_VREST2 = 2  # 2 g h_rest: a bounce that would rise less than h_rest is a rest
NFF = 3


@njit(cache=True, inline="always")
def drop_time(t, gap, w, g):
    """Local time at which a grain ``gap`` above a fixed surface, moving at ``w`` at local
    time ``t`` under gravity ``g``, reaches it: the positive root of ``gap + w s - g s**2 /
    2``, each branch in the form without cancellation (``t`` if it is there already and
    not rising, ``inf`` if it never arrives)."""
    if g <= 0.0:
        if w >= 0.0:
            return np.inf
        return t if gap <= 0.0 else t + gap / (-w)
    disc = w * w + 2.0 * g * gap
    r = math.sqrt(disc) if disc > 0.0 else 0.0  # (a gap a rounding error below 0)
    if w > 0.0:
        return t + (w + r) / g
    if gap <= 0.0:
        return t
    return t + 2.0 * gap / (r - w)


@njit(cache=True, inline="always")
def _fall(s, gap, w, k, gam):
    """Height above the surface after a flight of ``s`` under gravity and drag."""
    z = gam * s
    return gap + s * (w * phi1(z) + k * s * phi2(z))


@njit(cache=True)
def drop_time_drag(t, gap, w, g, gam, u):
    """:func:`drop_time` under linear drag ``gam`` towards the air velocity ``u``: the
    root of ``gap + s (w phi1(gam s) + (gam u - g) s phi2(gam s))`` (the displacement of
    :func:`grainpipe._physics.drag_x`), bracketed between the apex (or now) and a time
    below the surface, then found by Newton's method safeguarded by bisection, to
    rounding. ``inf`` if the grain never arrives (its terminal velocity ``u - g / gam`` is
    not downwards and it does not fall far enough before slowing to it)."""
    if gap <= 0.0 and w <= 0.0:
        return t
    k = gam * u - g
    c = u - g / gam  # the terminal velocity
    lo = 0.0
    if w > 0.0:  # rising: from the apex (velocity 0) on it only falls
        if c >= 0.0:
            return np.inf
        lo = math.log1p(w / -c) / gam
    if c >= 0.0:  # falling towards c >= 0: its lowest point is where the velocity is 0
        if c > 0.0:
            hi = math.log1p(-w / c) / gam
            if _fall(hi, gap, w, k, gam) > 0.0:
                return np.inf
        else:
            if gap + w / gam > 0.0:
                return np.inf
            hi = 1.0 / gam
            while _fall(hi, gap, w, k, gam) > 0.0:
                hi *= 2.0
    else:
        hi = lo + max(gap / -c, 1.0 / gam)
        while _fall(hi, gap, w, k, gam) > 0.0:
            hi = lo + 2.0 * (hi - lo)
    s = 0.5 * (lo + hi)
    for _ in range(200):
        z = gam * s
        f = _fall(s, gap, w, k, gam)
        if f > 0.0:
            lo = s
        else:
            hi = s
        vel = w * (1.0 + math.expm1(-z)) + k * s * phi1(z)
        new = s - f / vel if vel < 0.0 else 0.5 * (lo + hi)
        if not lo < new < hi:
            new = 0.5 * (lo + hi)
        if new == s or hi - lo <= 4e-16 * hi:
            s = new
            break
        s = new
    return t + s


@njit(cache=True, inline="always")
def _drop(variant, t, gap, w, g, gam, u):
    if has_drag(variant):
        return drop_time_drag(t, gap, w, g, gam, u)
    return drop_time(t, gap, w, g)


@njit(cache=True, inline="always")
def _predict(j, t, x, v, tc, N, c, g, d, variant, gam, u):
    """Local time of the next event of slot ``j`` seen from local time ``t``."""
    if j == N - 1:
        if c > 0:
            return np.inf
        dt = t - tc[0]
        return _drop(variant, t, fly_x(variant, x[0], v[0], dt, g, gam, u),
                     fly_v(variant, v[0], dt, g, gam, u), g, gam, u)
    if j + 1 < c:
        return np.inf
    a = j + 1
    dta = t - tc[a]
    xa = fly_x(variant, x[a], v[a], dta, g, gam, u)
    va = fly_v(variant, v[a], dta, g, gam, u)
    if j + 1 == c:
        return _drop(variant, t, xa - c * d, va, g, gam, u)
    dtb = t - tc[j]
    w = va - fly_v(variant, v[j], dtb, g, gam, u)
    if w >= 0.0:
        return np.inf
    return meet(variant, t, xa - fly_x(variant, x[j], v[j], dtb, g, gam, u) - d, w, gam)


@njit(cache=True)
def build_queue(x, v, tc, qt, qk, qo, cl, g, d, t, variant, gam, u):
    """Predict every slot from local time ``t`` and build the queue."""
    N = x.shape[0]
    for j in range(N):
        qt[j] = _predict(j, t, x, v, tc, N, cl[C_REST], g, d, variant, gam, u)
    build_from_leaves(qt, qk, qo, N)


@njit(cache=True)
def _set(j, t, x, v, tc, qt, qk, qo, N, c, g, d, variant, gam, u):
    qt[j] = _predict(j, t, x, v, tc, N, c, g, d, variant, gam, u)
    _fix_to_root(j, j, qt, qk, qo)


@njit(cache=True)
def _rebase(te, x, v, tc, tlast, qt, fs, ic, c, g, variant, gam, u):
    """Move the local time origin to ``te`` (positions stay: there is no wrap)."""
    N = x.shape[0]
    for i in range(N):
        if i >= c:
            dt = te - tc[i]
            x[i] = fly_x(variant, x[i], v[i], dt, g, gam, u)
            v[i] = fly_v(variant, v[i], dt, g, gam, u)
        tc[i] = 0.0
        tlast[i] -= te
    for i in range(qt.shape[0]):
        qt[i] -= te
    hi, err = _two_sum(fs[F_EPOCH_HI], te)
    fs[F_EPOCH_HI] = hi
    fs[F_EPOCH_LO] += err
    fs[F_TNOW] = 0.0
    ic[I_SINCE_REBASE] = 0
    ic[I_REBASES] += 1


@njit(cache=True)
def closed_loop(x, v, tc, tlast, qt, qk, qo, fs, ic, cl, recent, pf, pi, ff,
                t_until, max_events, log_t, log_k, log_va, log_vb, m, variant, floor_law):
    """Process the events of the closed pipe in time order up to absolute time
    ``t_until`` or ``max_events`` of them.

    ``variant`` (:func:`grainpipe._kernel.variant`) and ``floor_law`` (a
    ``LAW_*`` code) are compile-time literals. A bounce of grain ``i`` is logged as pair
    ``-(i + 1)`` with its velocity before (``log_va``) and after (``log_vb``).

    Returns ``(status, events)`` as :func:`grainpipe._kernel.advance`.
    """
    g = pf[P_G]
    d = pf[P_D]
    mu = pf[P_MU]
    nu = pf[P_NU]
    mu_c = pf[P_MU_C]
    nu_c = pf[P_NU_C]
    t_c = pf[P_TC]
    collapse_ratio = pf[P_RATIO]
    gam = 0.0
    u = 0.0
    if has_drag(variant):
        gam = pf[P_GAMMA]
        u = pf[P_U]
    fe = ff[FF_E]
    fc = ff[FF_C]
    vrest2 = ff[FF_VREST2]
    rebase_every = pi[Q_REBASE]
    block = pi[Q_BLOCK]
    tc_keeps_nu = pi[Q_TC_RULE] == TC_MU
    tcm = t_c > 0.0
    N = x.shape[0]
    root = qt.shape[0] - 1
    kroot = qk.shape[0] - 1
    nlog = log_t.shape[0]
    mu_law, nu_law = law_codes(variant)
    t_loc = (t_until - fs[F_EPOCH_HI]) - fs[F_EPOCH_LO]
    n = 0
    status = REACHED_TIME
    while True:
        if n >= max_events:
            status = REACHED_MAX_EVENTS
            break
        te = qt[root]
        if te > t_loc:
            if t_loc > fs[F_TNOW]:
                fs[F_TNOW] = t_loc
            break
        if te == np.inf:
            status = NO_MORE_EVENTS
            break
        k = qk[kroot]
        c = cl[C_REST]
        if k == N - 1 or k + 1 == c:  # a bounce of the lowest flying grain
            i = c
            dt = te - tc[i]
            vi = fly_v(variant, v[i], dt, g, gam, u)
            s = math.fabs(vi)
            if c == 0:
                e = restitution(floor_law, fe, s, fc)
            else:
                e = restitution(mu_law, mu, s, mu_c)
            out = e * s
            contact = te - tlast[i] < t_c  # the previous event within t_c: lasting contact
            x[i] = c * d
            tc[i] = te
            tlast[i] = te
            cl[C_BOUNCES] += 1
            if n < nlog:
                log_t[n] = fs[F_EPOCH_HI] + (fs[F_EPOCH_LO] + te)
                log_k[n] = -(i + 1)
                log_va[n] = vi
                log_vb[n] = out
            if out * out <= vrest2 or contact:
                v[i] = 0.0
                c += 1
                cl[C_REST] = c
                if c == N:
                    fs[F_SETTLED] = fs[F_EPOCH_HI] + (fs[F_EPOCH_LO] + te)
            else:
                v[i] = out
            _set(k, te, x, v, tc, qt, qk, qo, N, c, g, d, variant, gam, u)
            if i < N - 1:
                _set(i, te, x, v, tc, qt, qk, qo, N, c, g, d, variant, gam, u)
            recent[ic[I_RECENT]] = N + i  # (pairs are 0 .. N - 2)
        else:  # a collision of two flying grains: b = k below, a = k + 1 above
            a = k + 1
            dtb = te - tc[k]
            xb = fly_x(variant, x[k], v[k], dtb, g, gam, u)
            vb = fly_v(variant, v[k], dtb, g, gam, u)
            va = fly_v(variant, v[a], te - tc[a], g, gam, u)
            fast = False
            if tcm:
                fast = te - tlast[a] < t_c or te - tlast[k] < t_c
                if fast:
                    ic[I_ELASTIC] += 1
                tlast[a] = te
                tlast[k] = te
            ma = m[a] if has_masses(variant) else 1.0
            mb = m[k] if has_masses(variant) else 1.0
            mu_e = restitution(mu_law, mu, math.fabs(vb - va), mu_c)
            nu_e = restitution(nu_law, nu, math.fabs(ma * va + mb * vb) / (ma + mb), nu_c)
            mu_e, nu_e = regularised(fast, mu_e, nu_e, tc_keeps_nu)
            if has_masses(variant):
                va_new, vb_new = collide_masses(va, vb, mu_e, nu_e, ma, mb)
            else:
                va_new, vb_new = collide(va, vb, mu_e, nu_e)
            x[a] = xb + d
            v[a] = va_new
            tc[a] = te
            x[k] = xb
            v[k] = vb_new
            tc[k] = te
            if n < nlog:
                log_t[n] = fs[F_EPOCH_HI] + (fs[F_EPOCH_LO] + te)
                log_k[n] = k
                log_va[n] = va
                log_vb[n] = vb
            _set(k, te, x, v, tc, qt, qk, qo, N, c, g, d, variant, gam, u)
            _set(k - 1 if k > 0 else N - 1, te, x, v, tc, qt, qk, qo, N, c, g, d, variant, gam, u)
            if a < N - 1:
                _set(a, te, x, v, tc, qt, qk, qo, N, c, g, d, variant, gam, u)
            recent[ic[I_RECENT]] = k
        ic[I_RECENT] = (ic[I_RECENT] + 1) % RECENT
        fs[F_TNOW] = te
        n += 1
        ic[I_EVENTS] += 1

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
        if ic[I_SINCE_REBASE] >= rebase_every:
            _rebase(te, x, v, tc, tlast, qt, fs, ic, cl[C_REST], g, variant, gam, u)
            t_loc = (t_until - fs[F_EPOCH_HI]) - fs[F_EPOCH_LO]
    return status, n


@njit(cache=True)
def closed_state_at(x, v, tc, c, g, t, out_x, out_v, variant, gam, u):
    """Positions and velocities of all grains at local time ``t`` (the lowest ``c`` at
    rest)."""
    for i in range(x.shape[0]):
        if i < c:
            out_x[i] = x[i]
            out_v[i] = 0.0
        else:
            dt = t - tc[i]
            out_x[i] = fly_x(variant, x[i], v[i], dt, g, gam, u)
            out_v[i] = fly_v(variant, v[i], dt, g, gam, u)
