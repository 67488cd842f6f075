"""Detection of the end of the thermalization transient.

Method (documented in ``docs/measurement.md``): sample the mean velocity ``v_av`` and
the collision rate while the simulation runs; after every doubling of the simulated time
apply MSER-5 (White 1997) to both series. MSER picks the truncation point that minimises
the standard error of the remaining mean; a truncation point within the first 40 % of the
series means the second part shows no detectable drift. The transient is then over at
``t_steady`` (the later of the two truncation points) and the measurement may start at the
current time, ``t_therm >= t_steady``. Until then the window keeps doubling, up to
``t_max``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .observables import BlockedSeries
from .simulation import Simulation
from .stats import mser

__all__ = ["SteadyState", "thermalize"]

ACCEPT_FRACTION = 0.4


@dataclass(frozen=True)
class SteadyState:
    """Outcome of :func:`thermalize`.

    Attributes
    ----------
    t_therm : float
        Time at which the transient was judged over (the measurement starts there).
    t_steady : float
        MSER estimate of the end of the transient (``<= t_therm``).
    converged : bool
        False if ``t_max`` was reached without passing the test.
    checks : int
        Number of MSER checks made.
    """

    t_therm: float
    t_steady: float
    converged: bool
    checks: int


def thermalize(sim: Simulation, *, t_min: float | None = None, t_max: float | None = None,
               samples_per_window: int = 250, progress=None) -> SteadyState:
    """Run ``sim`` until its transient is over (see the module docstring).

    Parameters
    ----------
    t_min : float, optional
        First window; default 100 natural time units ``1 / sqrt(rho g)`` (100 for
        ``g = 0``).
    t_max : float, optional
        Give up (``converged=False``) after this much simulated time; default
        ``2e4`` natural time units, at least ``4 t_min``.
    samples_per_window : int
        Samples in the first window (the sampling interval is ``t_min / samples``).
    progress : callable, optional
        Called with the simulated time advanced after every chunk.
    """
    ts = sim.params.time_scale
    ts = ts if math.isfinite(ts) else 1.0
    t_min = 100.0 * ts if t_min is None else float(t_min)
    t_max = max(2e4 * ts, 4 * t_min) if t_max is None else float(t_max)
    if not (math.isfinite(t_min) and t_min > 0):
        raise ParameterError(f"t_min must be a finite number > 0, got {t_min!r}")
    if not (math.isfinite(t_max) and t_max >= t_min):
        raise ParameterError(f"t_max must be finite and >= t_min={t_min!r}, got {t_max!r}")
    dt = t_min / samples_per_window
    N = sim.N
    start = sim.time
    v_series = BlockedSeries(4096)
    rate_series = BlockedSeries(4096)
    events = sim.events
    window = t_min
    checks = 0
    while True:
        n = round(window / dt)
        for chunk in sim.iter_samples(dt, n):
            v_series.extend(chunk.momentum / N)
            ev = np.concatenate(([events], chunk.events))
            rate_series.extend(2.0 * np.diff(ev) / (N * dt))
            events = int(chunk.events[-1])
            if progress is not None:
                progress(len(chunk) * dt)
        checks += 1
        elapsed = sim.time - start
        cut = []
        for series in (v_series, rate_series):
            values = series.values
            d = mser(values)
            cut.append((d, values.size, series.block))
        if all(d <= ACCEPT_FRACTION * size for d, size, _ in cut):
            t_steady = start + max(d * block * dt for d, _, block in cut)
            return SteadyState(sim.time, t_steady, True, checks)
        if elapsed >= t_max:
            t_steady = start + max(d * block * dt for d, _, block in cut)
            return SteadyState(sim.time, t_steady, False, checks)
        window = min(elapsed, t_max - elapsed) if elapsed < t_max else elapsed
