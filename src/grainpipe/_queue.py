"""The event queue of the kernel: an 8-ary tournament tree over the pairs, stored level
by level in one array (numba only, apart from the numpy set-up functions).

The leaves ``qt[j]``, ``j < N``, are the predicted collision times of pair ``j`` (local
time, ``inf`` if none); each slot of a higher level holds the earliest time of its 8
children (one 64-byte cache line), and ``qk[slot - qo[1]]`` the pair it belongs to (ties
to the lowest pair), so the root (the last slot) is the next event. After a collision the
three changed leaves are adjacent and are fixed in one walk up the tree.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._layout import B_SHIFT, LOOKAHEAD_LEVELS, B


def tree_layout(N: int) -> np.ndarray:
    """Level offsets of the event queue of ``N`` pairs (see the module docstring).

    Level 0 (the leaves, one per pair) starts at offset 0; each level is padded to a
    multiple of ``B`` slots so that every group of ``B`` siblings fills one cache line; the
    last level is the root (one slot). Returns ``offsets``: ``offsets[l] .. offsets[l+1]``
    are the slots of level ``l``, ``offsets[-1]`` is the number of slots.
    """
    sizes = []
    n = max(int(N), 1)
    while True:
        s = -(-n // B) * B
        sizes.append(s)
        n = s // B
        if n == 1:
            sizes.append(1)
            break
    return np.concatenate(([0], np.cumsum(sizes))).astype(np.int64)


def default_prefetch(N: int, min_grains: int = 1 << 17, min_slots: int = 8192) -> int:
    """Queue levels to prefetch for ``N`` grains: none below ``min_grains`` (the state
    then sits in the caches and prefetching costs more than it saves: measured, see
    docs/performance.md), else the levels of at least ``min_slots`` slots."""
    if N < min_grains:
        return 0
    return int(np.sum(np.diff(tree_layout(N)) >= min_slots))


def default_lookahead(N: int, min_grains: int = 800_000) -> bool:
    """Whether prefetching also fetches a guess of the event two ahead (see
    :func:`_guess_next`): from ``min_grains`` on, where it pays (measured: 0.80x at 2e5,
    0.97x at 6e5, 1.03-1.28x at 1e6, 1.38x at 1e7; docs/performance.md)."""
    return N >= min_grains


def _aligned(n: int, dtype) -> np.ndarray:
    item = np.dtype(dtype).itemsize
    raw = np.empty(n + 64 // item, dtype=dtype)
    skip = (-raw.ctypes.data % 64) // item
    return raw[skip:skip + n]


def empty_queue(N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arrays of the event queue of ``N`` pairs: times of all slots, winners of the
    internal slots (slot ``s`` at ``s - offsets[1]``), and the level offsets."""
    qo = tree_layout(N)
    return _aligned(int(qo[-1]), np.float64), _aligned(int(qo[-1] - qo[1]), np.int64), qo


@njit(cache=True, inline="always")
def _min8(a0, a1, a2, a3, a4, a5, a6, a7):
    """Earliest of eight times and its position, leftmost on ties; a balanced tree of
    branch-free minima (the times are data, so branches would mispredict)."""
    c01 = np.int64(a1 < a0)
    c23 = 2 + np.int64(a3 < a2)
    c45 = 4 + np.int64(a5 < a4)
    c67 = 6 + np.int64(a7 < a6)
    m01 = min(a0, a1)
    m23 = min(a2, a3)
    m45 = min(a4, a5)
    m67 = min(a6, a7)
    c0 = c23 if m23 < m01 else c01
    c1 = c67 if m67 < m45 else c45
    m0 = min(m01, m23)
    m1 = min(m45, m67)
    if m1 < m0:
        return m1, c1
    return m0, c0


@njit(cache=True, inline="always")
def _argmin8(qt, base):
    """Earliest of the ``B = 8`` times ``qt[base:base + 8]`` and its offset, leftmost on
    ties (:func:`_min8`). The indices are unsigned, as everywhere in the event step: for a
    signed index numba emits negative-index wrap-around, three instructions a load (68
    against 42 instructions for this function; the event loop 1.09-1.26x faster without
    them)."""
    u = np.uint64(base)
    return _min8(qt[u], qt[u + np.uint64(1)], qt[u + np.uint64(2)], qt[u + np.uint64(3)],
                 qt[u + np.uint64(4)], qt[u + np.uint64(5)], qt[u + np.uint64(6)],
                 qt[u + np.uint64(7)])


@njit(cache=True, inline="always")
def _argmin8_except(qt, base, own):
    """:func:`_argmin8` with slot ``base + own`` counted as ``inf`` (masked without a
    branch: a branch on ``own`` per slot made the look-ahead 0.81x instead of a gain)."""
    u = np.uint64(base)
    return _min8(max(qt[u], np.inf if own == 0 else -np.inf),
                 max(qt[u + np.uint64(1)], np.inf if own == 1 else -np.inf),
                 max(qt[u + np.uint64(2)], np.inf if own == 2 else -np.inf),
                 max(qt[u + np.uint64(3)], np.inf if own == 3 else -np.inf),
                 max(qt[u + np.uint64(4)], np.inf if own == 4 else -np.inf),
                 max(qt[u + np.uint64(5)], np.inf if own == 5 else -np.inf),
                 max(qt[u + np.uint64(6)], np.inf if own == 6 else -np.inf),
                 max(qt[u + np.uint64(7)], np.inf if own == 7 else -np.inf))


@njit(cache=True, inline="always")
def _winner(lev, grp, c, base, qk, q1):
    """Pair of the winner ``c`` of group ``grp`` of level ``lev`` (slots ``base ..``): a
    leaf is its own pair, an internal slot stores its winner's."""
    return B * grp + c if lev == 0 else qk[np.uint64(base + c - q1)]


@njit(cache=True, inline="always")
def _fix_up(lo, hi, qt, qk, qo):
    """Restore the queue above the leaves ``lo .. hi`` (just written): each level
    recomputes the one or two groups above the changed range, until nothing changes.
    A group's winner is its leftmost earliest child (ties to the lowest pair)."""
    nlev = qo.shape[0] - 1
    q1 = qo[1]
    for lev in range(nlev - 1):
        glo = lo >> B_SHIFT
        ghi = hi >> B_SHIFT
        changed = False
        for grp in range(glo, ghi + 1):
            base = qo[lev] + B * grp
            t, c = _argmin8(qt, base)
            j = _winner(lev, grp, c, base, qk, q1)
            pos = np.uint64(qo[lev + 1] + grp)
            kpos = np.uint64(qo[lev + 1] + grp - q1)
            if qt[pos] != t or qk[kpos] != j:
                qt[pos] = t
                qk[kpos] = j
                changed = True
        if not changed:
            return
        lo = glo
        hi = ghi


@njit(cache=True, inline="always")
def _fix_to_root(lo, hi, qt, qk, qo):
    """:func:`_fix_up` without its change tests: always walks to the root (same result).
    For callers that know every level above ``lo .. hi`` changes (a leaf of the root's
    winner was written): the tests then cost more than they save (measured: 1.06-1.10x
    at N = 1e3 and 1e6)."""
    q1 = qo[1]
    for lev in range(qo.shape[0] - 2):
        glo = lo >> B_SHIFT
        ghi = hi >> B_SHIFT
        for grp in range(glo, ghi + 1):
            base = qo[lev] + B * grp
            t, c = _argmin8(qt, base)
            qt[np.uint64(qo[lev + 1] + grp)] = t
            qk[np.uint64(qo[lev + 1] + grp - q1)] = _winner(lev, grp, c, base, qk, q1)
        lo = glo
        hi = ghi


@njit(cache=True, inline="always")
def _guess_next(r, qt, qk, qo):
    """A guess of the event after the root's pair ``r``: the earliest sibling of ``r``'s
    ancestors on the ``LOOKAHEAD_LEVELS`` levels below the root (cached lines). Wrong only
    when the true one lies in ``r``'s own subtree at that depth or is a prediction still
    to be made; for prefetching only (measured right for about 99 % of events at N = 1e6
    with all levels from 2 up, which cost more: their lines are not yet cached). Among
    equal times it takes the first found, from the bottom level up."""
    nlev = qo.shape[0] - 1
    q1 = qo[1]
    lev0 = max(1, nlev - 1 - LOOKAHEAD_LEVELS)
    node = r >> (lev0 * B_SHIFT)
    best = np.inf
    slot = np.int64(qo[-1] - 1)  # the root: a valid slot whatever happens
    for lev in range(lev0, nlev - 1):
        base = qo[lev] + (node & ~(B - 1))
        t, c = _argmin8_except(qt, base, node & (B - 1))
        slot = base + c if t < best else slot
        best = min(best, t)
        node >>= B_SHIFT
    return qk[np.uint64(slot - q1)]


@njit(cache=True)
def _fix_wrap(k, N, qt, qk, qo):
    """:func:`_fix_up` after a collision of pair 0 or of the wrapping pair ``N - 1``
    (leaves ``k - 1 .. k + 1`` mod N written); a call, not inlined: it is rare."""
    if k == 0:
        _fix_up(0, 1, qt, qk, qo)
        _fix_up(N - 1, N - 1, qt, qk, qo)
    else:
        _fix_up(k - 1, k, qt, qk, qo)
        _fix_up(0, 0, qt, qk, qo)


@njit(cache=True)
def build_from_leaves(qt, qk, qo, N):
    """Set the padding leaves (``N ..``) to ``inf`` and build the levels above the leaves."""
    for j in range(N, qo[1]):
        qt[j] = np.inf
    nlev = qo.shape[0] - 1
    for lev in range(nlev - 1):
        for grp in range(qo[lev + 2] - qo[lev + 1]):
            pos = qo[lev + 1] + grp
            base = qo[lev] + B * grp
            if base < qo[lev + 1]:
                t, c = _argmin8(qt, base)
                qt[pos] = t
                qk[pos - qo[1]] = _winner(lev, grp, c, base, qk, qo[1])
            else:
                qt[pos] = np.inf
                qk[pos - qo[1]] = 0

