"""A slow, obviously-correct reference implementation of the model, in pure Python.

Written independently of ``grainpipe._kernel``: every event advances *all* grains to the
event time, the collision rule is the paper's eq. (1) as printed, and the event queue is
a ``heapq`` with lazy invalidation (each pair carries a version number; stale entries are
skipped when popped). No rebasing, no tournament tree, no lazy clocks.

The TC model (``t_c > 0``): a collision within ``t_c`` (time units) of either grain's
previous collision has ``mu = nu = 1`` (rule ``"elastic"``) or ``mu = 1`` (rule ``"mu"``).

Restitution laws (``mu_law``, ``nu_law``: any callable of the speed, e.g. a
:class:`grainpipe.laws.RestitutionLaw`) replace the constants: ``mu`` is evaluated at the
approach speed ``|v_a - v_b|``, ``nu`` at the centre-of-mass speed ``|v_a + v_b| / 2``.

Linear air drag (``gamma > 0``, air velocity ``u``, both in time and length units): every
grain follows ``v(t) = c + (v0 - c) exp(-gamma t)`` with the terminal velocity
``c = u - g / gamma``, and collision times are found by a root finder (``brentq``) on the
gap, not by the kernel's closed form.

Unequal masses (``masses``): the collision keeps the pair's relative velocity times
``-mu`` and its mass-weighted centre-of-mass velocity times ``nu``.
"""

from __future__ import annotations

import heapq
import math

from scipy.optimize import brentq


class ReferenceSimulation:
    """Pure-Python event-driven simulation of N grains on a periodic line.

    Grain ``i`` has position ``x[i]`` (unwrapped: ``x[0] < ... < x[N-1] < x[0] + L``) and
    velocity ``v[i]``. Pair ``j`` is lower grain ``j`` and upper grain ``(j + 1) % N``.
    """

    def __init__(self, x, v, L, g, mu, nu, d=0.0, t=0.0, t_c=0.0, tc_rule="elastic",
                 tlast=None, mu_law=None, nu_law=None, gamma=0.0, u=0.0, masses=None):
        self.x = [float(a) for a in x]
        self.v = [float(a) for a in v]
        self.N = len(self.x)
        self.L, self.g, self.mu, self.nu, self.d = float(L), float(g), float(mu), float(nu), \
            float(d)
        self.t = float(t)
        self.t_c, self.tc_rule = float(t_c), tc_rule
        self.mu_law, self.nu_law = mu_law, nu_law
        self.gamma, self.u = float(gamma), float(u)
        self.m = None if masses is None else [float(a) for a in masses]
        self.tlast = [-math.inf] * self.N if tlast is None else [float(a) for a in tlast]
        self.elastic = 0
        self.heap: list[tuple[float, int, int]] = []
        self.version = [0] * self.N
        for j in range(self.N):
            self._schedule(j)

    def _schedule(self, j: int) -> None:
        self.version[j] += 1
        b, a = j, (j + 1) % self.N
        w = self.v[a] - self.v[b]  # upper minus lower: negative when approaching
        if w < 0:
            gap = max(self.x[a] - self.x[b] - self.d + (self.L if a == 0 else 0.0), 0.0)
            if self.gamma == 0.0:
                dt = gap / -w
            else:  # gap(s) = gap + w (1 - exp(-gamma s)) / gamma, falling to gap + w / gamma
                k = self.gamma

                def f(s):
                    return gap + w * (-math.expm1(-k * s)) / k

                if gap == 0.0:
                    dt = 0.0
                elif f(math.inf) >= 0.0:
                    return
                else:
                    hi = gap / -w
                    while f(hi) > 0.0:
                        hi *= 2.0
                    dt = brentq(f, 0.0, hi, xtol=1e-300, rtol=8.9e-16, maxiter=500)
            heapq.heappush(self.heap, (self.t + dt, j, self.version[j]))

    def next_event(self):
        """Process the next collision; return (time, pair, v_upper_before, v_lower_before)."""
        while True:
            if not self.heap:
                return None
            t, j, ver = heapq.heappop(self.heap)
            if ver == self.version[j]:
                break
        dt = t - self.t
        if self.gamma == 0.0:
            for i in range(self.N):
                self.x[i] += self.v[i] * dt - 0.5 * self.g * dt * dt
                self.v[i] -= self.g * dt
        else:
            k = self.gamma
            c = self.u - self.g / k
            decay = math.exp(-k * dt)
            for i in range(self.N):
                self.x[i] += c * dt + (self.v[i] - c) * (1.0 - decay) / k
                self.v[i] = c + (self.v[i] - c) * decay
        self.t = t
        b, a = j, (j + 1) % self.N
        va, vb = self.v[a], self.v[b]
        mu, nu = self.mu, self.nu
        ma, mb = (1.0, 1.0) if self.m is None else (self.m[a], self.m[b])
        if self.mu_law is not None:
            mu = float(self.mu_law(abs(va - vb)))
        if self.nu_law is not None:
            nu = float(self.nu_law(abs(ma * va + mb * vb) / (ma + mb)))
        if self.t_c > 0:
            if t - self.tlast[a] < self.t_c or t - self.tlast[b] < self.t_c:
                mu = 1.0
                nu = 1.0 if self.tc_rule == "elastic" else nu
                self.elastic += 1
            self.tlast[a] = self.tlast[b] = t
        if self.m is None:
            self.v[a] = 0.5 * (nu - mu) * va + 0.5 * (nu + mu) * vb
            self.v[b] = 0.5 * (nu + mu) * va + 0.5 * (nu - mu) * vb
        else:  # centre of mass V' = nu V, relative velocity w' = -mu w
            V = (ma * va + mb * vb) / (ma + mb)
            w = va - vb
            self.v[a] = nu * V - mu * w * mb / (ma + mb)
            self.v[b] = nu * V + mu * w * ma / (ma + mb)
        for jj in {(j - 1) % self.N, j, (j + 1) % self.N}:
            self._schedule(jj)
        return t, j, va, vb

    def run_events(self, n: int):
        """Process ``n`` collisions and return their (time, pair, v_a, v_b) tuples."""
        out = []
        for _ in range(n):
            ev = self.next_event()
            if ev is None:
                break
            out.append(ev)
        return out

    def kinetic_energy(self) -> float:
        return 0.5 * math.fsum(v * v for v in self.v)


class ReferenceClosedPipe:
    """Pure-Python event-driven simulation of N grains above a floor at ``x = 0`` (the
    closed pipe of :class:`grainpipe.closed.ClosedPipe`), written from the rules, not from
    the kernel: at each event every candidate (each approaching pair, the lowest flying
    grain's bounce) is predicted afresh from the current state, the earliest wins, and all
    grains are advanced to it.

    The lowest ``rest`` grains are at rest at heights ``0, d, 2 d, ...``; the lowest flying
    grain bounces on the floor (restitution ``floor_law(speed)``) or on the column
    (``mu``, or ``mu_law(speed)``) and comes to rest when it would rise less than
    ``h_rest`` (a length; measured as the free flight's ``s**2 / 2 g``, as the kernel
    does, with drag too) or when its previous event was less than ``t_c`` before.
    Collisions of flying grains follow eq. (1) with the TC model. Under linear drag
    (``gamma``, ``u``) flights are exponential and every event time is found by
    ``brentq``.
    """

    def __init__(self, x, v, g, mu, nu, floor_law, d=0.0, t=0.0, t_c=0.0, rest=0,
                 tlast=None, tc_rule="elastic", mu_law=None, nu_law=None, masses=None,
                 h_rest=0.0, gamma=0.0, u=0.0):
        self.x = [float(a) for a in x]
        self.v = [float(a) for a in v]
        self.N = len(self.x)
        self.g, self.mu, self.nu, self.d = float(g), float(mu), float(nu), float(d)
        self.floor_law = floor_law
        self.h_rest = float(h_rest)
        self.gamma, self.u = float(gamma), float(u)
        self.t, self.t_c, self.rest, self.tc_rule = float(t), float(t_c), int(rest), tc_rule
        self.mu_law, self.nu_law = mu_law, nu_law
        self.m = None if masses is None else [float(a) for a in masses]
        self.tlast = [-math.inf] * self.N if tlast is None else [float(a) for a in tlast]

    def _flight(self, x, v, s):
        """Position and velocity after a flight of ``s`` (free fall, or the exponential
        approach to the terminal velocity ``u - g / gamma`` under drag)."""
        if self.gamma == 0.0:
            return x + v * s - 0.5 * self.g * s * s, v - self.g * s
        k = self.gamma
        c = self.u - self.g / k
        return (x + c * s + (v - c) * -math.expm1(-k * s) / k,
                c + (v - c) * math.exp(-k * s))

    def _root(self, f, lo, hi_guess):
        """The first time after ``lo`` at which ``f`` (positive at ``lo``, concave after
        it) reaches 0, by brentq on a bracket found by doubling (inf if none within
        1e12 of the guess)."""
        hi = max(hi_guess, lo + 1e-300)
        while f(hi) > 0.0:
            hi = lo + 2.0 * (hi - lo)
            if hi - lo > 1e12 * max(hi_guess - lo, 1.0):
                return math.inf
        if f(lo) <= 0.0:
            return lo
        return brentq(f, lo, hi, xtol=1e-300, rtol=8.9e-16, maxiter=500)

    def _bounce_dt(self):
        i = self.rest
        h = self.x[i] - i * self.d  # height above the floor or the column's top
        w = self.v[i]
        if self.gamma == 0.0:
            if self.g == 0.0:
                return h / -w if w < 0 else math.inf
            # h + w s - g s^2 / 2 = 0, the positive root
            return max((w + math.sqrt(max(w * w + 2.0 * self.g * h, 0.0))) / self.g, 0.0)
        if h <= 0.0 and w <= 0.0:
            return 0.0
        c = self.u - self.g / self.gamma
        if c >= 0.0 and w >= 0.0:
            return math.inf
        lo = math.log((w - c) / -c) / self.gamma if w > 0.0 else 0.0  # the apex
        if c >= 0.0:  # its lowest point: where the velocity is 0 (c > 0) or never
            low = (math.log((c - w) / c) / self.gamma if c > 0.0 else math.inf)
            if self._flight(h, w, low)[0] > 0.0:
                return math.inf
            return brentq(lambda s: self._flight(h, w, s)[0], lo, low, xtol=1e-300,
                          rtol=8.9e-16, maxiter=500)
        return self._root(lambda s: self._flight(h, w, s)[0], lo, lo + h / -c + 1.0)

    def _pair_dt(self, j):
        w = self.v[j + 1] - self.v[j]  # upper minus lower: negative when approaching
        if w >= 0:
            return math.inf
        gap = max(self.x[j + 1] - self.x[j] - self.d, 0.0)
        if self.gamma == 0.0:
            return gap / -w
        k = self.gamma  # the gap closes as gap + w (1 - exp(-k s)) / k

        def f(s):
            return gap + w * (-math.expm1(-k * s)) / k

        if gap == 0.0:
            return 0.0
        if f(math.inf) >= 0.0:
            return math.inf
        return self._root(f, 0.0, gap / -w)

    def next_event(self):
        """Process the next event; return ``(time, pair, before, after)``: a collision of
        grains ``j`` and ``j + 1`` as ``(t, j, v_upper, v_lower)`` before it, a bounce of
        grain ``i`` as ``(t, -(i + 1), v_before, speed_after)``; ``None`` if none is left."""
        if self.rest == self.N:
            return None
        best, which = self._bounce_dt(), -1
        for j in range(self.rest, self.N - 1):
            dt = self._pair_dt(j)
            if dt < best:
                best, which = dt, j
        if best == math.inf:
            return None
        for i in range(self.rest, self.N):
            self.x[i], self.v[i] = self._flight(self.x[i], self.v[i], best)
        self.t += best
        t = self.t
        if which < 0:
            i = self.rest
            speed = abs(self.v[i])
            e = self.floor_law(speed) if i == 0 else (
                self.mu if self.mu_law is None else float(self.mu_law(speed)))
            before, out = self.v[i], e * speed
            contact = t - self.tlast[i] < self.t_c
            self.x[i] = i * self.d
            self.tlast[i] = t
            if out * out / (2.0 * self.g) <= self.h_rest or contact:
                self.v[i] = 0.0
                self.rest += 1
            else:
                self.v[i] = out
            return t, -(i + 1), before, out
        j, a = which, which + 1
        va, vb = self.v[a], self.v[j]
        ma, mb = (1.0, 1.0) if self.m is None else (self.m[a], self.m[j])
        mu = self.mu if self.mu_law is None else float(self.mu_law(abs(va - vb)))
        nu = self.nu if self.nu_law is None else float(
            self.nu_law(abs(ma * va + mb * vb) / (ma + mb)))
        if self.t_c > 0:
            if t - self.tlast[a] < self.t_c or t - self.tlast[j] < self.t_c:
                mu = 1.0
                nu = 1.0 if self.tc_rule == "elastic" else nu
            self.tlast[a] = self.tlast[j] = t
        V = (ma * va + mb * vb) / (ma + mb)
        w = va - vb
        self.v[a] = nu * V - mu * w * mb / (ma + mb)
        self.v[j] = nu * V + mu * w * ma / (ma + mb)
        self.x[a] = self.x[j] + self.d
        return t, j, va, vb
