"""Statistics of correlated time series: means with honest error bars, and MSER truncation.

The time series of this model (mean velocity, collision rate, window density) are
strongly correlated in time, especially when density waves are present, so the naive
``std / sqrt(n)`` underestimates the error of a time average by the square root of the
statistical inefficiency ``2 tau_int``. Everything here accounts for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ParameterError

__all__ = ["MeanEstimate", "autocorrelation", "integrated_time", "mean_with_error", "mser"]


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


def mean_with_error(x, c: float = 5.0) -> MeanEstimate:
    """Mean of a correlated series and its error from the integrated autocorrelation time."""
    a = _series(x)
    n = a.size
    if n < 2:
        raise ParameterError(f"need at least 2 samples for an error bar, got {n}")
    tau, _ = integrated_time(a, c)
    var = a.var()
    err = float(np.sqrt(2.0 * tau * var / n))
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
