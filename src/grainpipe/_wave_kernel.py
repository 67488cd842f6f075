"""Cluster finding for density-wave detection (numba only: arrays in, arrays out).

The definition is that of :func:`grainpipe.waves.find_clusters`, applied to a whole chunk
of snapshots at once.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def workspace_size(m, N, min_size):
    """Lengths ``(floats, ints, bools)`` of the work arrays :func:`clusters_into` needs for
    ``m`` snapshots of ``N`` grains."""
    cap = m * (N // max(min_size, 1) + 1)
    return 3 * N + cap, 2 * N + 5 * (N + 1) + 3 * cap, N


@njit(cache=True)
def clusters_batch(X, L, threshold, min_size, d, window):
    """Clusters of every snapshot in ``X`` (shape (m, N), wrapped positions by label).

    Returns flat arrays ``row, start, size, centre`` (one entry per cluster, rows in
    order, clusters of a row by increasing ``start``).
    """
    nf, ni, nb = workspace_size(X.shape[0], X.shape[1], min_size)
    fwork = np.empty(nf)
    iwork = np.empty(ni, dtype=np.int64)
    bwork = np.empty(nb, dtype=np.bool_)
    return clusters_into(X, L, threshold, min_size, d, window, fwork, iwork, bwork)


@njit(cache=True)
def clusters_into(X, L, threshold, min_size, d, window, fwork, iwork, bwork):
    """:func:`clusters_batch` in the caller's work arrays (lengths at least
    :func:`workspace_size`'s); the results are views into them, valid until the next call.

    At large N a chunk holds one snapshot; allocating the work arrays afresh at every
    call cost 7 % of it (N = 128000, measured).
    """
    m, N = X.shape
    h = min(window // 2, (N - 1) // 2)
    cap = m * (N // max(min_size, 1) + 1)
    gaps = fwork[:N]
    u = fwork[N:3 * N]
    centre = fwork[3 * N:3 * N + cap]
    found = iwork[:N]
    found_n = iwork[N:2 * N]
    o = 2 * N
    rs = iwork[o:o + N + 1]
    re = iwork[o + N + 1:o + 2 * (N + 1)]
    core = iwork[o + 2 * (N + 1):o + 3 * (N + 1)]
    bef = iwork[o + 3 * (N + 1):o + 4 * (N + 1)]
    aft = iwork[o + 4 * (N + 1):o + 5 * (N + 1)]
    o += 5 * (N + 1)
    row = iwork[o:o + cap]
    start = iwork[o + cap:o + 2 * cap]
    size = iwork[o + 2 * cap:o + 3 * cap]
    dense = bwork[:N]
    k_out = 0
    w = 2 * h + 1
    for r in range(m):
        x = X[r]
        # (index and float modulos written out: x[j] - x[i] lies in (-L, L), indices
        # within one period of [0, N); the same values as with %, 4x faster, measured)
        for i in range(N):
            j = i + 1 if i + 1 < N else 0
            g = x[j] - x[i]
            if g < 0.0:
                g += L
            if g >= L:
                g = 0.0
            gaps[i] = g - d
        # locally averaged gaps (cyclic running mean over w gaps)
        acc = 0.0
        for k in range(-h, h + 1):
            acc += gaps[k + N if k < 0 else k]
        n_dense = 0
        for i in range(N):
            dense[i] = acc / w < threshold
            n_dense += dense[i]
            ip = i + h + 1
            if ip >= N:
                ip -= N
            im = i - h
            if im < 0:
                im += N
            acc += gaps[ip] - gaps[im]
        if n_dense == 0:
            continue
        if n_dense == N:
            row[k_out] = r
            start[k_out] = 0
            size[k_out] = N
            s = 0.0
            for i in range(N):
                s += x[i]
            centre[k_out] = (s / N) % L
            k_out += 1
            continue
        first = 0
        while dense[first]:
            first += 1
        # runs of dense pairs, scanning N pairs from just above the sparse pair ``first``;
        # rs[t] = first dense pair (offset from first + 1), re[t] = one past the last
        nf = 0
        inside = False
        for q in range(N):
            p = first + 1 + q
            if dense[p if p < N else p - N]:
                if not inside:
                    rs[nf] = q
                    inside = True
            elif inside:
                re[nf] = q
                nf += 1
                inside = False
        if inside:  # cannot happen: the scan ends on the sparse pair ``first``
            re[nf] = N
            nf += 1
        # grow each run back over raw gaps below the threshold (see find_clusters); the
        # size test applies to the dense core
        for t in range(nf):
            core[t] = re[t] - rs[t] + 1
        for t in range(nf):  # the sparse stretches around each run, before any growth
            bef[t] = rs[t] - (re[t - 1] if t > 0 else re[nf - 1] - N)
            aft[t] = (rs[t + 1] if t + 1 < nf else rs[0] + N) - re[t]
        for t in range(nf):
            before = bef[t]
            after = aft[t]
            for _ in range(min(h, before // 2)):
                if gaps[(first + 1 + rs[t] - 1) % N] < threshold:
                    rs[t] -= 1
                else:
                    break
            for _ in range(min(h, after // 2)):
                if gaps[(first + 1 + re[t]) % N] < threshold:
                    re[t] += 1
                else:
                    break
        kept = 0
        for t in range(nf):
            n = re[t] - rs[t] + 1
            if core[t] >= min_size:
                found[kept] = (first + 1 + rs[t]) % N
                found_n[kept] = n
                kept += 1
        nf = kept
        # unwrapped positions along the labels, as far as the clusters reach (at most twice
        # round); every u[i] is the same sum of gaps from x[0] however far it is taken
        hi = 1
        for t in range(nf):
            hi = max(hi, found[t] + found_n[t])
        u[0] = x[0]
        if d == 0.0:  # point grains: gaps[i] + 0.0 is gaps[i] (gaps are >= +0.0)
            for i in range(1, hi):
                u[i] = u[i - 1] + gaps[i - 1 if i <= N else i - 1 - N]
        else:
            for i in range(1, hi):
                u[i] = u[i - 1] + gaps[i - 1 if i <= N else i - 1 - N] + d
        # order by start label
        order = np.argsort(found[:nf])
        for t in range(nf):
            s0 = found[order[t]]
            n = found_n[order[t]]
            acc_u = 0.0
            for i in range(s0, s0 + n):
                acc_u += u[i]
            row[k_out] = r
            start[k_out] = s0
            size[k_out] = n
            centre[k_out] = (acc_u / n) % L
            k_out += 1
    return row[:k_out], start[:k_out], size[:k_out], centre[:k_out]


@njit(cache=True, inline="always")
def _overlap(s1, n1, s2, n2, N):
    """Grains shared by the cyclic label ranges [s1, s1+n1) and [s2, s2+n2)."""
    shared = 0
    for shift in (-N, 0, N):
        lo = max(s1, s2 + shift)
        hi = min(s1 + n1, s2 + shift + n2)
        if hi > lo:
            shared += hi - lo
    return min(shared, n1, n2)


@njit(cache=True)
def link_batch(times, row, cstart, csize, ccentre, N, L, memory,
               t_start, t_size, t_centre, t_birth, t_birth_index, t_last, t_last_index,
               t_samples, t_size_sum, t_disp, t_turn, act, ist, fst):
    """Link the clusters of a chunk of snapshots to tracks (see ``WaveTracker``).

    ``times`` (m,) snapshot times; ``row, cstart, csize, ccentre``: the clusters of the
    chunk from :func:`clusters_batch`. Track arrays ``t_*`` (capacity >= tracks so far +
    clusters in the chunk) are updated in place; ``act`` lists the active tracks in order.
    ``ist = [n_active, n_tracks, snapshot index]``, ``fst = [smallest snapshot interval]``.
    """
    m = times.shape[0]
    n_act = ist[0]
    n_tracks = ist[1]
    index = ist[2]
    dt_seen = fst[0]
    cap_c = cstart.shape[0]
    best_track = np.empty(cap_c, dtype=np.int64)
    best_share = np.empty(cap_c, dtype=np.int64)
    claim = np.empty(t_start.shape[0], dtype=np.int64)  # per active slot: cluster or -1
    rstart = np.empty(t_start.shape[0], dtype=np.int64)
    rsize = np.empty(t_start.shape[0], dtype=np.int64)
    ra = np.empty(t_start.shape[0], dtype=np.int64)  # range starts in [0, N)
    sa = np.empty(t_start.shape[0], dtype=np.int64)  # the same, sorted
    new_act = np.empty(act.shape[0], dtype=np.int64)
    continued = np.zeros(cap_c, dtype=np.bool_)
    a = 0
    for r in range(m):
        t = times[r]
        b = a
        while b < row.shape[0] and row[b] == r:
            b += 1
        # ranges of the active tracks
        for q in range(n_act):
            i = act[q]
            gap = t - t_last[i]
            if gap <= 1.5 * dt_seen:
                rstart[q] = t_start[i]
                rsize[q] = t_size[i]
            else:
                life = t_last[i] - t_birth[i]
                rate = max(t_turn[i] / life, 0.0) if life > 0 else 0.0
                tol = max(1, t_size[i] // 4)
                rstart[q] = t_start[i] + np.int64(round(rate * gap)) - tol
                rsize[q] = t_size[i] + 2 * tol
        # each cluster's best track: the largest overlap, ties to the earliest active
        # track; only tracks whose range can reach the cluster are tried (the ranges
        # sorted by start: all pairs cost C * A overlaps, 9 ms a snapshot at N = 64000)
        maxlen = 0
        for q in range(n_act):
            ra[q] = rstart[q] % N
            maxlen = max(maxlen, rsize[q])
        order = np.argsort(ra[:n_act])
        for p in range(n_act):
            sa[p] = ra[order[p]]
        for j in range(a, b):
            best_track[j] = -1
            best_share[j] = 0
            continued[j] = False
            span = maxlen + csize[j] - 1  # a range [r, r + len) meets [s, s + n) iff r
            if span >= N:  # lies in [s - len + 1, s + n - 1] (cyclically)
                p0, p1, p2 = 0, n_act, 0
            else:
                lo = (cstart[j] - maxlen + 1) % N
                hi = lo + span
                p0 = np.searchsorted(sa[:n_act], lo)
                p1 = np.searchsorted(sa[:n_act], min(hi, N))
                p2 = np.searchsorted(sa[:n_act], hi - N) if hi > N else 0
            for p in range(p0, p1 + p2):
                q = order[p] if p < p1 else order[p - p1]
                sh = _overlap(cstart[j], csize[j], ra[q], rsize[q], N)
                if 2 * sh >= min(csize[j], t_size[act[q]]) and (
                        sh > best_share[j] or (sh == best_share[j] and 0 <= q < best_track[j])):
                    best_share[j] = sh
                    best_track[j] = q
        for q in range(n_act):
            claim[q] = -1
        for j in range(a, b):
            q = best_track[j]
            if q >= 0 and (claim[q] < 0 or best_share[j] > best_share[claim[q]]):
                claim[q] = j
        n_new = 0
        for q in range(n_act):
            i = act[q]
            j = claim[q]
            if j >= 0:
                ds = (cstart[j] - t_start[i] + N // 2) % N - N // 2
                dc = (ccentre[j] - t_centre[i] + L / 2) % L - L / 2
                t_turn[i] += ds
                t_disp[i] += dc
                t_start[i] = cstart[j]
                t_size[i] = csize[j]
                t_centre[i] = ccentre[j]
                t_last[i] = t
                t_last_index[i] = index
                t_samples[i] += 1
                t_size_sum[i] += csize[j]
                new_act[n_new] = i
                n_new += 1
                continued[j] = True
            elif t - t_last[i] <= memory:
                new_act[n_new] = i
                n_new += 1
        for j in range(a, b):
            if not continued[j]:
                i = n_tracks
                n_tracks += 1
                t_start[i] = cstart[j]
                t_size[i] = csize[j]
                t_centre[i] = ccentre[j]
                t_birth[i] = t
                t_birth_index[i] = index
                t_last[i] = t
                t_last_index[i] = index
                t_samples[i] = 1
                t_size_sum[i] = csize[j]
                t_disp[i] = 0.0
                t_turn[i] = 0
                new_act[n_new] = i
                n_new += 1
        for q in range(n_new):
            act[q] = new_act[q]
        n_act = n_new
        if index > 0:
            dt_seen = min(dt_seen, t - fst[1])
        fst[1] = t
        index += 1
        a = b
    ist[0] = n_act
    ist[1] = n_tracks
    ist[2] = index
    fst[0] = dt_seen
