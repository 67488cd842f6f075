"""Cluster finding for density-wave detection (numba only: arrays in, arrays out).

The definition is that of :func:`grainpipe.waves.find_clusters`, applied to a whole chunk
of snapshots at once.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def clusters_batch(X, L, threshold, min_size, d, window):
    """Clusters of every snapshot in ``X`` (shape (m, N), wrapped positions by label).

    Returns flat arrays ``row, start, size, centre`` (one entry per cluster, rows in
    order, clusters of a row by increasing ``start``).
    """
    m, N = X.shape
    h = min(window // 2, (N - 1) // 2)
    cap = m * (N // max(min_size, 1) + 1)
    row = np.empty(cap, dtype=np.int64)
    start = np.empty(cap, dtype=np.int64)
    size = np.empty(cap, dtype=np.int64)
    centre = np.empty(cap)
    gaps = np.empty(N)
    dense = np.empty(N, dtype=np.bool_)
    u = np.empty(2 * N)
    found = np.empty(N, dtype=np.int64)
    found_n = np.empty(N, dtype=np.int64)
    rs = np.empty(N + 1, dtype=np.int64)
    re = np.empty(N + 1, dtype=np.int64)
    core = np.empty(N + 1, dtype=np.int64)
    k_out = 0
    w = 2 * h + 1
    for r in range(m):
        x = X[r]
        for i in range(N):
            j = i + 1 if i + 1 < N else 0
            g = (x[j] - x[i]) % L
            if g >= L:
                g = 0.0
            gaps[i] = g - d
        # locally averaged gaps (cyclic running mean over w gaps)
        acc = 0.0
        for k in range(-h, h + 1):
            acc += gaps[k % N]
        n_dense = 0
        for i in range(N):
            dense[i] = acc / w < threshold
            n_dense += dense[i]
            acc += gaps[(i + h + 1) % N] - gaps[(i - h) % N]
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
        # unwrapped positions along the labels, twice round
        u[0] = x[0]
        for i in range(1, 2 * N):
            u[i] = u[i - 1] + gaps[(i - 1) % N] + d
        first = 0
        while dense[first]:
            first += 1
        # runs of dense pairs, scanning N pairs from just above the sparse pair ``first``;
        # rs[t] = first dense pair (offset from first + 1), re[t] = one past the last
        nf = 0
        inside = False
        for q in range(N):
            if dense[(first + 1 + q) % N]:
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
        for t in range(nf):
            before = rs[t] - (re[t - 1] if t > 0 else re[nf - 1] - N)
            after = (rs[t + 1] if t + 1 < nf else rs[0] + N) - re[t]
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
