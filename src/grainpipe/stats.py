"""Statistics of correlated time series: means with honest error bars, and MSER truncation.

The time series of this model (mean velocity, collision rate, window density) are
strongly correlated in time, especially when density waves are present, so the naive
``std / sqrt(n)`` underestimates the error of a time average by the square root of the
statistical inefficiency ``2 tau_int``. Everything here accounts for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ParameterError

__all__ = ["BlockedSeries", "Drift", "MeanEstimate", "autocorrelation", "blocking_error", "drift",
           "integrated_time", "mean_with_error", "mser", "statistical_inefficiency"]

#: fewest blocks of the deepest blocking level used by :func:`blocking_error`
MIN_BLOCKS = 32


def _series(x, name: str = "series") -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim != 1:
        raise ParameterError(f"{name} must be one-dimensional, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"{name} contains non-finite values")
    return a


def autocorrelation(x) -> np.ndarray:
    """Normalised autocorrelation function ``rho(k)``, ``k = 0 .. n-1`` (FFT, O(n log n))."""
    a = _series(x)
    n = a.size
    if n < 2:
        return np.ones(n)
    a = a - a.mean()
    size = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(a, size)
    acf = np.fft.irfft(f * np.conjugate(f), size)[:n]
    if acf[0] == 0:
        out = np.zeros(n)
        out[0] = 1.0
        return out
    return acf / acf[0]


def integrated_time(x, c: float = 5.0) -> tuple[float, int]:
    """Integrated autocorrelation time with Sokal's automatic window.

    ``tau = 1/2 + sum_{k=1}^{M} rho(k)`` with the smallest window ``M >= c tau(M)``
    (Sokal 1997; ``tau = 1/2`` for uncorrelated data). The variance of the mean of ``n``
    samples is then ``2 tau var / n``.

    Returns
    -------
    tau : float
        In units of the sampling interval.
    M : int
        Window used.
    """
    rho = autocorrelation(x)
    taus = np.cumsum(rho) - 0.5
    ok = np.arange(rho.size) >= c * taus
    M = int(np.argmax(ok)) if ok.any() else rho.size - 1
    return max(float(taus[M]), 0.5), M


@dataclass(frozen=True)
class MeanEstimate:
    """A time average with its statistical uncertainty.

    Attributes
    ----------
    mean : float
    err : float
        Standard error, ``sqrt(2 tau var / n)``.
    tau : float
        Integrated autocorrelation time in sampling intervals.
    n : int
        Samples.
    reliable : bool
        False when the series is shorter than 50 ``tau``: the error is then itself
        uncertain (and tends to be underestimated).
    """

    mean: float
    err: float
    tau: float
    n: int
    reliable: bool


def blocking_error(x, min_blocks: int = MIN_BLOCKS) -> float:
    """Standard error of the mean by blocking (Flyvbjerg & Petersen 1989) at the deepest
    level that keeps at least ``min_blocks`` blocks.

    The naive error of block means grows with the block size until the blocks are longer
    than the correlation time; the deepest level with enough blocks is the closest to
    that plateau this series allows.
    """
    a = _series(x)
    if a.size < 2:
        raise ParameterError(f"need at least 2 samples for an error bar, got {a.size}")
    level = a
    while level.size >= 2 * min_blocks:
        m = level.size // 2 * 2
        level = 0.5 * (level[0:m:2] + level[1:m:2])
    return float(level.std(ddof=1) / np.sqrt(level.size)) if level.size > 1 else 0.0


def statistical_inefficiency(x, c: float = 5.0) -> float:
    """``g`` such that the variance of the mean of ``n`` samples is ``g var / n``.

    The larger of two estimates: ``2 tau`` from Sokal's automatic window
    (:func:`integrated_time`) and the blocking estimate (:func:`blocking_error`). Sokal's
    window stops early when a slow component of small amplitude lies under fast noise
    (measured on this model's collision rate at mu = 0.3, nu = 0.85, N = 400: errors 2.8
    times smaller than the scatter over 40 seeds, 1.6 times with blocking; pymbar's
    ``statistical_inefficiency`` gave 2.1 times); on simple processes (AR(1)) both agree.
    """
    a = _series(x)
    var = float(a.var())
    if a.size < 2 or var == 0:
        return 1.0
    tau, _ = integrated_time(a, c)
    g_block = a.size * blocking_error(a) ** 2 / var
    return max(2.0 * tau, g_block, 1.0)


def mean_with_error(x, c: float = 5.0) -> MeanEstimate:
    """Mean of a correlated series and its error, ``sqrt(g var / n)`` with the statistical
    inefficiency ``g`` of :func:`statistical_inefficiency`."""
    a = _series(x)
    n = a.size
    if n < 2:
        raise ParameterError(f"need at least 2 samples for an error bar, got {n}")
    g = statistical_inefficiency(a, c)
    var = a.var()
    err = float(np.sqrt(g * var / n))
    tau = 0.5 * g
    return MeanEstimate(float(a.mean()), err, tau, n, bool(n >= 50 * tau))


def mser(x, batch: int = 5) -> int:
    """MSER truncation point of a series (White 1997), in samples.

    The series is cut into batches of ``batch`` samples; the number ``d`` of leading
    batches to discard minimises ``var(rest) / len(rest)``, the squared standard error of
    the remaining mean. Only ``d`` in the first half is searched (beyond it the statistic
    is known to be erratic). Returns ``d * batch``.
    """
    a = _series(x)
    nb = a.size // batch
    if nb < 4:
        raise ParameterError(f"MSER needs at least {4 * batch} samples, got {a.size}")
    b = a[: nb * batch].reshape(nb, batch).mean(axis=1)
    # suffix sums give var(b[d:]) for every d in O(nb)
    s1 = np.cumsum(b[::-1])[::-1]
    s2 = np.cumsum((b * b)[::-1])[::-1]
    m = np.arange(nb, 0, -1, dtype=float)
    stat = (s2 / m - (s1 / m) ** 2) / m
    half = nb // 2
    d = int(np.argmin(stat[:half + 1]))
    return d * batch


@dataclass(frozen=True)
class Drift:
    """A linear trend across a series, with its correlation-aware error.

    Attributes
    ----------
    change : float
        Fitted change of the series from its first to its last sample (slope times span),
        in the units of the series.
    change_err : float
        Standard error of ``change``.
    z : float
        ``change / change_err`` (0 for a constant series, ``inf`` for a trend without
        noise).
    mean : float
        Mean of the series.
    tau : float
        Half the statistical inefficiency of the residuals, in samples.
    n : int
        Samples.
    """

    change: float
    change_err: float
    z: float
    mean: float
    tau: float
    n: int

    def significant(self, z_max: float) -> bool:
        """Whether the trend exceeds ``z_max`` standard errors."""
        return abs(self.z) > z_max


def drift(x, c: float = 5.0) -> Drift:
    """Least-squares linear trend of a correlated series and its error.

    The slope is fitted by ordinary least squares; its variance is that of uncorrelated
    residuals, ``var(r) / sum (t - <t>)**2``, times the statistical inefficiency ``g`` of
    the residuals ``r`` (:func:`statistical_inefficiency`, as for the error of a mean):
    for large ``n`` the variance of a least-squares slope in stationary noise is set by
    the noise's spectral density at zero frequency, as that of the mean is. ``g`` is
    computed on the residuals, not on the series: a trend would otherwise pass for long
    correlation and hide itself.

    This is the drift test of :mod:`grainpipe.steady` ("steady means steady"): a
    coarsening system shows a trend across a window whose mean looks converged.
    """
    a = _series(x)
    n = a.size
    if n < 4:
        raise ParameterError(f"a drift test needs at least 4 samples, got {n}")
    t = np.arange(n) - 0.5 * (n - 1)
    stt = float(np.dot(t, t))
    mean = float(a.mean())
    slope = float(np.dot(t, a - mean)) / stt
    resid = a - mean - slope * t
    var = float(resid.var())
    span = n - 1
    change = slope * span
    if var <= 1e-30 * max(mean * mean, 1e-300):
        tau = 0.5
        err = 0.0
    else:
        g = statistical_inefficiency(resid, c)
        tau = 0.5 * g
        err = math.sqrt(g * var / stt) * span
    if err > 0:
        z = change / err
    else:
        z = 0.0 if change == 0 else math.copysign(math.inf, change)
    return Drift(change, err, z, mean, tau, n)


class BlockedSeries:
    """A time series kept at bounded memory by averaging neighbours when full.

    Each stored point is the mean of ``block`` consecutive raw samples; when the buffer
    holds ``capacity`` points, pairs are averaged and ``block`` doubles. Means of equal
    blocks keep the mean and (Flyvbjerg & Petersen 1989) the variance of the mean, so the
    error of the time average can be estimated from the blocked series.
    """

    def __init__(self, capacity: int = 1 << 16):
        if capacity < 8 or capacity % 2:
            raise ParameterError(f"capacity must be an even number >= 8, got {capacity}")
        self.capacity = capacity
        self.block = 1
        # the complete blocks: _points followed by the arrays in _new, joined only when
        # read or full (joining at every call copied the whole buffer each time)
        self._points = np.zeros(0)
        self._new: list[np.ndarray] = []
        self._size = 0
        self._pending_sum = 0.0  # raw samples of the incomplete block
        self._pending_n = 0
        self.n_raw = 0

    def _join(self) -> np.ndarray:
        if self._new:
            self._points = np.concatenate((self._points, *self._new))
            self._new = []
        return self._points

    def extend(self, values) -> None:
        """Append raw samples."""
        values = np.asarray(values, dtype=float).ravel()
        self.n_raw += values.size
        head = min(self.block - self._pending_n, values.size)
        self._pending_sum += float(np.sum(values[:head]))
        self._pending_n += head
        if self._pending_n < self.block:
            return
        rest = values[head:]
        nb = rest.size // self.block
        if self.block == 1:  # the mean of one sample, bitwise, without its overhead
            blocks = rest + 0.0  # as the mean does: 0 + x (-0.0 becomes 0.0)
        else:
            blocks = rest[: nb * self.block].reshape(nb, self.block).mean(axis=1)
        self._new += [np.array([self._pending_sum / self.block]), blocks]
        self._size += 1 + nb
        tail = rest[nb * self.block:]
        self._pending_sum, self._pending_n = float(np.sum(tail)), tail.size
        if self._size < self.capacity:
            return
        points = self._join()
        while points.size >= self.capacity:
            m = points.size // 2 * 2
            if m < points.size:  # an unpaired block becomes part of the pending one
                self._pending_sum += points[-1] * self.block
                self._pending_n += self.block
            points = 0.5 * (points[0:m:2] + points[1:m:2])
            self.block *= 2
        self._points, self._size = points, points.size

    @property
    def values(self) -> np.ndarray:
        """The complete blocks (a trailing partial block is left out)."""
        return np.asarray(self._join())

    def estimate(self) -> MeanEstimate:
        """Mean of the complete blocks with its correlation-aware error."""
        return mean_with_error(self.values)

    def state(self) -> dict:
        """Everything the series holds, as arrays and numbers (:meth:`from_state` makes
        the same series again: the same values, and the same future ones)."""
        return {"capacity": self.capacity, "block": self.block,
                "points": self._join().copy(), "pending_sum": self._pending_sum,
                "pending_n": self._pending_n, "n_raw": self.n_raw}

    @classmethod
    def from_state(cls, state: dict) -> BlockedSeries:
        """The series :meth:`state` described."""
        s = cls(int(state["capacity"]))
        s.block = int(state["block"])
        s._points = np.array(state["points"], dtype=float)
        s._size = s._points.size
        s._pending_sum = float(state["pending_sum"])
        s._pending_n = int(state["pending_n"])
        s.n_raw = int(state["n_raw"])
        return s
