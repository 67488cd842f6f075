"""The density field's structure factor (numba only: arrays in, arrays out).

The definition is that of :func:`grainpipe.density.structure_factor`, for a whole chunk of
snapshots in one pass over the grains.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def structure_batch(X, L, modes):
    """``|sum_j exp(i k_n x_j)|^2 / N`` for ``k_n = 2 pi n / L``, ``n = 1 .. modes``, of
    every snapshot in ``X`` (shape (m, N)); shape (m, modes).

    ``exp(i k_n x) = exp(i k_1 x)^n``: one cosine and one sine per grain, the powers by
    complex products, summed in the same pass. Two grains at a time: their chains of
    products are independent and run side by side (2.2x faster at N = 128000, measured),
    while every sum still adds the grains in label order, so the result is bitwise that
    of one grain at a time.
    """
    m, N = X.shape
    s = np.empty((m, modes))
    re = np.empty(modes)
    im = np.empty(modes)
    k1 = 2.0 * math.pi / L
    for r in range(m):
        re[:] = 0.0
        im[:] = 0.0
        j = 0
        while j + 1 < N:
            pa = k1 * X[r, j]
            pb = k1 * X[r, j + 1]
            ca, sa = math.cos(pa), math.sin(pa)
            cb, sb = math.cos(pb), math.sin(pb)
            ar, ai = ca, sa
            br, bi = cb, sb
            re[0] += ar
            re[0] += br
            im[0] += ai
            im[0] += bi
            for n in range(1, modes):
                ar, ai = ar * ca - ai * sa, ar * sa + ai * ca
                br, bi = br * cb - bi * sb, br * sb + bi * cb
                re[n] += ar
                re[n] += br
                im[n] += ai
                im[n] += bi
            j += 2
        if j < N:  # the last grain of an odd N
            phase = k1 * X[r, j]
            c, sn = math.cos(phase), math.sin(phase)
            zr, zi = c, sn
            re[0] += zr
            im[0] += zi
            for n in range(1, modes):
                zr, zi = zr * c - zi * sn, zr * sn + zi * c
                re[n] += zr
                im[n] += zi
        for n in range(modes):
            s[r, n] = (re[n] * re[n] + im[n] * im[n]) / N
    return s
