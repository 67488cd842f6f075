"""Power spectrum of the density in a window (the paper's Fig. 4).

The paper records the number of grains in a region of length ``L/10`` ten times per time
unit, about 1e7 samples, cuts the series into sub-samples (200 in its figure), Fourier
transforms each and averages the power. :class:`DensitySpectrum` does the same while the
simulation runs, segment by segment, so memory does not grow with the number of samples.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ParameterError
from .simulation import Simulation

__all__ = ["DensitySpectrum"]


class DensitySpectrum:
    """Segment-averaged power spectrum of the window grain count.

    Parameters
    ----------
    sample_dt : float
        Sampling interval (paper: 0.1, i.e. 10 per time unit).
    segments : int
        Number of sub-samples averaged (paper: 200).
    window : (lo, length), optional
        Window; default ``(0, L / 10)``.
    fit_range : (f_min, f_max), optional
        Frequencies of the power-law fit behind :attr:`exponent`; default 1/20 to 1/2 of
        the Nyquist frequency (0.25 to 2.5 for the paper's 10 samples per time unit).

    Examples
    --------
    >>> from grainpipe import Params, Simulation
    >>> sim = Simulation(Params(N=100, mu=0.3, nu=0.85)).run(500.0)
    >>> s = DensitySpectrum(0.1, 20).compute(sim, 2000.0)
    >>> s.frequency.shape, bool(s.exponent < 0)
    ((500,), True)

    Notes
    -----
    Each segment of ``n`` samples has its mean removed and gives the one-sided power
    density ``P(f) = 2 dt |X(f)|^2 / n`` at ``f = k / (n dt)``, ``1 <= k <= n/2``
    (units: count^2 x time). ``power`` is the mean over segments, ``power_err`` its
    standard error.
    """

    def __init__(self, sample_dt: float = 0.1, segments: int = 200,
                 window: tuple[float, float] | None = None,
                 fit_range: tuple[float, float] | None = None):
        if not (isinstance(sample_dt, int | float) and math.isfinite(sample_dt)
                and sample_dt > 0):
            raise ParameterError(f"sample_dt must be a finite number > 0, got {sample_dt!r}")
        if not isinstance(segments, int) or segments < 2:
            raise ParameterError(f"segments must be an integer >= 2, got {segments!r}")
        self.sample_dt = float(sample_dt)
        self.segments = segments
        self.window = window
        self.fit_range = fit_range
        self._sum = None

    def compute(self, sim: Simulation, duration: float, *, progress=None) -> DensitySpectrum:
        """Run ``sim`` for ``duration`` (``duration / sample_dt`` samples, cut into
        ``segments``); returns ``self``."""
        if not (isinstance(duration, int | float) and math.isfinite(duration)
                and duration > 0):
            raise ParameterError(f"duration must be a finite number > 0, got {duration!r}")
        samples = round(duration / self.sample_dt)
        if samples < 4 * self.segments:
            raise ParameterError(
                f"duration {duration!r} holds {samples} samples of sample_dt="
                f"{self.sample_dt!r}; need at least 4 * segments = {4 * self.segments}")
        n = samples // self.segments
        self._n = n
        self._L = sim.params.L
        nf = n // 2
        self._sum = np.zeros(nf)
        self._sum2 = np.zeros(nf)
        self._done = 0
        self._mean_count = 0.0
        buf = np.zeros(0)
        for chunk in sim.iter_samples(self.sample_dt, n * self.segments, window=self.window,
                                      chunk=min(1 << 16, n * self.segments)):
            buf = np.concatenate((buf, chunk.window_count.astype(float)))
            while buf.size >= n:
                self._add_segment(buf[:n])
                buf = buf[n:]
            if progress is not None:
                progress(len(chunk) * self.sample_dt)
        return self

    def _add_segment(self, seg: np.ndarray) -> None:
        n = seg.size
        self._mean_count += seg.mean()
        x = seg - seg.mean()
        p = 2.0 * self.sample_dt * np.abs(np.fft.rfft(x)[1:n // 2 + 1]) ** 2 / n
        self._sum += p
        self._sum2 += p * p
        self._done += 1

    def _need(self):
        if self._sum is None or self._done == 0:
            raise ParameterError("call compute(sim, samples) first")

    @property
    def frequency(self) -> np.ndarray:
        """Frequencies ``k / (n dt)``; shape (n/2,)."""
        self._need()
        return np.arange(1, self._n // 2 + 1) / (self._n * self.sample_dt)

    @property
    def power(self) -> np.ndarray:
        self._need()
        return self._sum / self._done

    @property
    def power_err(self) -> np.ndarray:
        self._need()
        m = self.power
        var = np.maximum(self._sum2 / self._done - m * m, 0.0)
        return np.sqrt(var / max(self._done - 1, 1))

    @property
    def mean_count(self) -> float:
        """Mean number of grains in the window."""
        self._need()
        return self._mean_count / self._done

    def peaks(self, prominence: float = 0.3, smooth: int = 5, max_peaks: int = 6):
        """Frequencies of the most prominent spectral peaks.

        The log10 power, smoothed over ``smooth`` frequency bins, is searched with
        ``scipy.signal.find_peaks``; peaks need a prominence of ``prominence`` decades.
        Returns at most ``max_peaks`` frequencies, most prominent first.
        """
        from scipy.signal import find_peaks

        logp = np.log10(np.maximum(self.power, 1e-300))
        if smooth > 1:
            k = np.ones(smooth) / smooth
            logp = np.convolve(np.pad(logp, smooth // 2, mode="edge"), k, mode="valid")
        idx, props = find_peaks(logp, prominence=prominence)
        order = np.argsort(props["prominences"])[::-1][:max_peaks]
        return self.frequency[idx[order]]

    @property
    def exponent(self) -> float:
        """Exponent ``a`` of ``P ~ f^a`` over ``fit_range`` (the paper's Fig. 4: -2)."""
        lo, hi = self.fit_range or (None, None)
        return self.fit_power_law(lo, hi)[0]

    @property
    def exponent_err(self) -> float:
        lo, hi = self.fit_range or (None, None)
        return self.fit_power_law(lo, hi)[1]

    def plot(self, ax=None):
        """The spectrum on log-log axes with its error band and the fitted power law;
        returns the axes."""
        import matplotlib.pyplot as plt

        self._need()
        if ax is None:
            _, ax = plt.subplots()
        f, p, e = self.frequency, self.power, self.power_err
        ax.fill_between(f, np.maximum(p - e, p * 1e-3), p + e, alpha=0.3, lw=0)
        ax.loglog(f, p, lw=0.8)
        nyq = 0.5 / self.sample_dt
        lo, hi = self.fit_range or (nyq / 20, nyq / 2)
        sel = (f >= lo) & (f <= hi)
        if sel.any():
            a = self.exponent
            f0 = f[sel][0]
            ax.loglog(f[sel], p[sel][0] * (f[sel] / f0) ** a, "k--", lw=1,
                      label=f"$f^{{{a:.2f}}}$")
            ax.legend()
        ax.set_xlabel("$f$")
        ax.set_ylabel("power")
        return ax

    def fit_power_law(self, f_min: float | None = None,
                      f_max: float | None = None) -> tuple[float, float]:
        """Exponent ``a`` of ``P ~ f^a`` over ``[f_min, f_max]``, with its error.

        Weighted least squares of ``log10 P`` on ``log10 f``, each point weighted by its
        inverse variance ``(P ln 10 / power_err)^2``; the error is the fit's, inflated by the
        square root of the reduced chi-square when that exceeds 1. Default range: 1/20 to
        1/2 of the Nyquist frequency (above it aliasing of the sampled step signal flattens
        the spectrum).
        """
        f = self.frequency
        nyq = 0.5 / self.sample_dt
        lo = nyq / 20 if f_min is None else f_min
        hi = nyq / 2 if f_max is None else f_max
        err_p = self.power_err
        sel = (f >= lo) & (f <= hi) & (self.power > 0) & (err_p > 0)
        if sel.sum() < 3:
            raise ParameterError(f"fewer than 3 frequencies in [{lo!r}, {hi!r}]")
        x = np.log10(f[sel])
        y = np.log10(self.power[sel])
        w = (self.power[sel] * math.log(10) / err_p[sel]) ** 2
        A = np.vstack([x, np.ones_like(x)]).T
        AtW = A.T * w
        cov = np.linalg.inv(AtW @ A)
        coef = cov @ AtW @ y
        resid = y - A @ coef
        chi2 = float(np.sum(w * resid * resid)) / max(int(sel.sum()) - 2, 1)
        return float(coef[0]), float(math.sqrt(cov[0, 0] * max(chi2, 1.0)))
