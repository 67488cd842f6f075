"""Free fall between shocks: the state of the slow corner (small mu, mu < nu).

In this model the wall dissipates only at collisions. Where mu is small and nu larger,
the flow can organise itself into ``k`` *shocks*: thin zones where grains arriving from
above at speed are stopped by a cascade of inelastic collisions and from which grains
leave at rest, falling freely to the next shock below. A grain then cycles through all
the shocks; released from rest, it falls a height ``l_i`` in ``sqrt(2 l_i / g)``, so its
mean velocity, and hence every grain's, is

    <v> = -L / sum_i sqrt(2 l_i / g),   R = -<v> / sqrt(g L / 2) = 1 / sum_i sqrt(l_i / L),

``R = 1`` for one shock and ``1 / sqrt(k)`` for ``k`` equally spaced ones. The free-fall
ratio ``R`` needs no detector: it is the measured mean velocity over the speed of one free
fall through the whole pipe. With ``F = -rho <v>``, one shock means
``F = sqrt(g rho N / 2)`` (``sqrt(N / 2)`` in the natural unit ``sqrt(g rho)``): the flow
rate grows as ``N^(1/2)`` and has no limit of large N (docs/atlas.md, "The slow corner
falls freely").

A snapshot shows the structure itself: a grain falling freely from rest at ``x0`` has
``x0 = x + v^2 / (2 g)``, its *release point*; in the free-fall state the release points
of all grains gather at the ``k`` shocks (:class:`FreeFall`).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ParameterError

__all__ = ["ONE_SHOCK", "FreeFall", "free_fall_ratio", "release_points"]

#: a flow whose free-fall ratio is at least this falls through one shock per system (one
#: shock: 1, slightly more where it moves down; two equally spaced: 0.71)
ONE_SHOCK = 0.9


def free_fall_ratio(mean_velocity: float, L: float, g: float) -> float:
    """``R = -<v> / sqrt(g L / 2)``: the mean velocity in units of that of a free fall from
    rest through the whole pipe (1 for one shock, ``1 / sqrt(k)`` for ``k`` equally
    spaced ones, small for a gas whose speed does not grow with ``L``).

    Parameters
    ----------
    mean_velocity : float
        The grains' mean velocity (length/time; negative when falling).
    L, g : float
        Pipe length and gravity (> 0).

    Examples
    --------
    >>> round(free_fall_ratio(-(0.01 * 10 / 2) ** 0.5, L=10.0, g=0.01), 12)
    1.0
    """
    if not (L > 0 and g > 0):
        raise ParameterError(f"L and g must be > 0, got L = {L!r}, g = {g!r}")
    return -float(mean_velocity) / math.sqrt(g * L / 2.0)


def release_points(x: np.ndarray, v: np.ndarray, L: float, g: float) -> np.ndarray:
    """``(x + v^2 / (2 g)) mod L``: where each grain would have started at rest, had it
    fallen freely since (shape of ``x``; length units)."""
    x = np.asarray(x, dtype=float)
    v = np.asarray(v, dtype=float)
    return np.mod(x + v * v / (2.0 * g), L)


class FreeFall:
    """The shocks of one snapshot, from its grains' release points (freud pattern:
    parameters here, :meth:`compute` returns self, results as properties).

    Release points are sorted on the circle ``[0, L)``; a gap wider than ``min_gap * L``
    between consecutive ones separates two shocks. For a gas the release points cover
    the circle (:attr:`covered` near 1) and no shock is found (:attr:`shocks` is 0);
    in free fall they cover almost none of it. The count depends on ``min_gap`` only
    where two shocks come closer than that (the validation study shows it flat from
    ``min_gap = 0.002`` to ``0.05``).

    Parameters
    ----------
    min_gap : float
        The smallest gap between two shocks, as a fraction of ``L`` (0 < min_gap < 0.5).
    max_covered : float
        A snapshot whose release points cover more than this fraction of the circle is
        not in free fall (no shocks).

    Examples
    --------
    >>> g, L = 0.01, 10.0
    >>> h = np.linspace(0.0, L, 200, endpoint=False)   # one shock at x = 4: fallen h
    >>> ff = FreeFall().compute((4.0 - h) % L, -np.sqrt(2 * g * h), L, g)
    >>> ff.shocks, round(ff.predicted_ratio, 6), bool(ff.covered < 0.01)
    (1, 1.0, True)
    """

    def __init__(self, min_gap: float = 0.01, max_covered: float = 0.5):
        if not 0.0 < min_gap < 0.5:
            raise ParameterError(f"min_gap must be in (0, 0.5), got {min_gap!r}")
        if not 0.0 < max_covered <= 1.0:
            raise ParameterError(f"max_covered must be in (0, 1], got {max_covered!r}")
        self.min_gap = float(min_gap)
        self.max_covered = float(max_covered)
        self._done = False

    def compute(self, x: np.ndarray, v: np.ndarray, L: float, g: float) -> FreeFall:
        """Analyse one snapshot: positions ``x`` (wrapped or not) and velocities ``v``
        (shape (N,)) of a pipe of length ``L`` under gravity ``g``."""
        x = np.asarray(x, dtype=float)
        v = np.asarray(v, dtype=float)
        if x.shape != v.shape or x.ndim != 1 or x.size < 2:
            raise ParameterError("x and v must be 1-d arrays of the same length >= 2")
        self._L, self._g = float(L), float(g)
        self._x, self._v = np.mod(x, L), v
        r = np.sort(release_points(x, v, L, g))
        gaps = np.diff(np.concatenate([r, [r[0] + L]]))  # gaps[i]: after r[i]
        wide = np.flatnonzero(gaps > self.min_gap * L)
        self._covered = float(1.0 - gaps[wide].sum() / L)
        if wide.size == 0 or self._covered > self.max_covered:
            self._centres = np.empty(0)
        else:
            centres = []
            starts = np.roll(wide, 1) + 1  # a shock: r[start .. end] (cyclic)
            for s, e in zip(starts, wide, strict=True):
                idx = np.arange(s, e + 1) if s <= e else np.r_[s:r.size, 0:e + 1]
                a = np.exp(2j * np.pi * r[idx] / L).mean()
                centres.append((np.angle(a) / (2 * np.pi) * L) % L)
            self._centres = np.sort(np.array(centres))
        self._done = True
        return self

    def _need(self):
        if not self._done:
            raise RuntimeError("call compute() first")

    @property
    def shocks(self) -> int:
        """Number of shocks (0: not in free fall)."""
        self._need()
        return int(self._centres.size)

    @property
    def positions(self) -> np.ndarray:
        """The shocks' positions, sorted (shape (shocks,); length units)."""
        self._need()
        return self._centres.copy()

    @property
    def fall_lengths(self) -> np.ndarray:
        """The heights fallen from each shock to the next one below (shape (shocks,),
        summing to ``L``), in the order of :attr:`positions`."""
        self._need()
        c = self._centres
        if c.size == 0:
            return np.empty(0)
        return np.diff(np.concatenate([[c[-1] - self._L], c]))

    @property
    def covered(self) -> float:
        """Fraction of the circle ``[0, L)`` the release points cover (gaps below
        ``min_gap * L`` counted as covered): near 0 in free fall, near 1 for a gas."""
        self._need()
        return self._covered

    @property
    def ratio(self) -> float:
        """The measured free-fall ratio of this snapshot (:func:`free_fall_ratio`)."""
        self._need()
        return free_fall_ratio(self._v.mean(), self._L, self._g)

    @property
    def predicted_ratio(self) -> float:
        """``1 / sum_i sqrt(l_i / L)`` from the shocks' fall lengths: what :attr:`ratio`
        is if every grain falls freely from rest between them (nan without shocks)."""
        self._need()
        if self._centres.size == 0:
            return math.nan
        return float(1.0 / np.sqrt(self.fall_lengths / self._L).sum())

    def plot(self, ax=None):
        """Phase portrait ``(x, v)`` with the free fall from each shock; returns the axes."""
        self._need()
        if ax is None:
            import matplotlib.pyplot as plt

            ax = plt.gca()
        ax.plot(self._x, self._v, ".", ms=1.5, color="C0", label="grains")
        for c, ln in zip(self._centres, self.fall_lengths, strict=True):
            h = np.linspace(0.0, ln, 400)
            ax.plot((c - h) % self._L, -np.sqrt(2 * self._g * h), ".", ms=0.4,
                    color="C3")
        ax.set(xlabel="x (length)", ylabel="v (length/time)")
        return ax
