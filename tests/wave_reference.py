"""Plain-Python reference of the wave linking of ``grainpipe.waves.WaveTracker``.

Objects and dicts instead of arrays, written for reading, not speed; the compiled linking
(``grainpipe._wave_kernel.link_batch``) must produce the same tracks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def overlap(s1, n1, s2, n2, N):
    shared = 0
    for shift in (-N, 0, N):
        lo, hi = max(s1, s2 + shift), min(s1 + n1, s2 + shift + n2)
        if hi > lo:
            shared += hi - lo
    return min(shared, n1, n2)


@dataclass
class Track:
    id: int
    birth: float
    birth_index: int
    start: int
    size: int
    centre: float
    last: float
    last_index: int
    samples: int = 1
    size_sum: float = 0.0
    displacement: float = 0.0
    turnover: int = 0


class ReferenceLinker:
    def __init__(self, N, L, memory):
        self.N, self.L, self.memory = N, L, memory
        self.active, self.done, self.times = [], [], []
        self.dt_seen = math.inf

    def update(self, t, start, size, centre):
        N, L = self.N, self.L
        index = len(self.times)
        self.times.append(t)
        prev = self.active
        ranges = []
        for tr in prev:
            gap = t - tr.last
            if gap <= 1.5 * self.dt_seen:
                ranges.append((tr.start, tr.size))
            else:
                life = tr.last - tr.birth
                rate = max(tr.turnover / life, 0.0) if life > 0 else 0.0
                tol = max(1, tr.size // 4)
                ranges.append((tr.start + round(rate * gap) - tol, tr.size + 2 * tol))
        best = []
        for j in range(len(start)):
            b, bs = -1, 0
            for i, (rs, rn) in enumerate(ranges):
                sh = overlap(int(start[j]), int(size[j]), rs % N, rn, N)
                if 2 * sh >= min(int(size[j]), prev[i].size) and sh > bs:
                    b, bs = i, sh
            best.append((b, bs))
        claim = {}
        for j, (i, sh) in enumerate(best):
            if i >= 0 and (i not in claim or sh > best[claim[i]][1]):
                claim[i] = j
        active, continued = [], set()
        for i, tr in enumerate(prev):
            if i in claim:
                j = claim[i]
                tr.turnover += (int(start[j]) - tr.start + N // 2) % N - N // 2
                tr.displacement += (centre[j] - tr.centre + L / 2) % L - L / 2
                tr.start, tr.size, tr.centre = int(start[j]), int(size[j]), float(centre[j])
                tr.last, tr.last_index = t, index
                tr.samples += 1
                tr.size_sum += size[j]
                active.append(tr)
                continued.add(j)
            elif t - tr.last <= self.memory:
                active.append(tr)
            else:
                self.done.append(tr)
        n = len(self.done) + len(active)
        for j in range(len(start)):
            if j not in continued:
                active.append(Track(n, t, index, int(start[j]), int(size[j]),
                                    float(centre[j]), t, index, 1, float(size[j])))
                n += 1
        self.active = active
        if index > 0:
            self.dt_seen = min(self.dt_seen, t - self.times[-2])

    def tracks(self):
        return sorted(self.done + self.active, key=lambda tr: tr.id)
