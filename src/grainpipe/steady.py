"""Detection of the end of the thermalization transient, and the drift test that a
steady state must pass ("steady means steady").

Method (documented in ``docs/measurement.md``): sample the mean velocity ``v_av`` and
the collision rate while the simulation runs; after every doubling of the simulated time
apply MSER-5 (White 1997) to both series. MSER picks the truncation point that minimises
the standard error of the remaining mean. The transient is judged over when, for both
series, the truncation point lies within the first 40 % and the rest shows no linear trend
beyond ``Z_MAX`` standard errors (:func:`grainpipe.stats.drift`): MSER alone accepts a
slowly coarsening series whose fluctuations hide the trend from it. The transient is then
over at ``t_steady`` (the later of the two truncation points) and the measurement may
start at the current time, ``t_therm >= t_steady``. Until then the window keeps doubling,
up to ``t_max``.

A measurement that claims a steady state applies the same drift test to its own window
(:func:`measurement_drifts`): the flow rate, the collision rate and the number of density
waves must each show no trend across it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .simulation import Simulation
from .stats import BlockedSeries, Drift, drift, mser

__all__ = ["Z_MAX", "SteadyState", "measurement_drifts", "thermalize"]

ACCEPT_FRACTION = 0.4
#: a trend of more than this many standard errors across a window is a drift
Z_MAX = 3.0
T_MIN = 500.0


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
    drift_z : float
        Largest ``|z|`` of the drift tests on the series after the truncation at the last
        check (``<= Z_MAX`` when converged).
    """

    t_therm: float
    t_steady: float
    converged: bool
    checks: int
    drift_z: float = 0.0


def thermalize(sim: Simulation, *, t_min: float | None = None, t_max: float | None = None,
               samples_per_window: int = 250, progress=None,
               z_max: float = Z_MAX, resume: tuple[dict, dict] | None = None,
               checkpoint=None, chunk: int | None = None) -> SteadyState:
    """Run ``sim`` until its transient is over (see the module docstring).

    Parameters
    ----------
    t_min : float, optional
        First window; default ``T_MIN`` = 500 natural time units ``1 / sqrt(rho g)``
        (time units for ``g = 0``), or ``t_max`` if that is shorter. A long first window
        costs little (no snapshots are taken) and keeps the slow tail of the paper's
        start (at (0.3, 0.85), N = 400: the collision rate relaxes until t ~ 500, in an
        average over 60 seeds) out of the measurement.
    t_max : float, optional
        Give up (``converged=False``) after this much simulated time; default
        ``2e4`` natural time units, at least ``4 t_min``.
    samples_per_window : int
        Samples in the first window (the sampling interval is ``t_min / samples``).
    progress : callable, optional
        Called with the simulated time advanced after every chunk.
    z_max : float
        Largest trend, in standard errors, allowed after the truncation point.
    checkpoint : callable, optional
        Called after every chunk with ``make``, a function returning ``(state, arrays)``
        (a dict of numbers and a dict of float arrays): the search's whole state at
        that moment, which ``resume`` takes (:class:`grainpipe.resume.Checkpoints`
        offers it to be saved every few minutes).
    resume : (state, arrays), optional
        Go on with a search whose ``make()`` gave these, ``sim`` being the simulation
        of that moment (loaded from its exact checkpoint): the same samples, checks and
        result as the uninterrupted search.
    chunk : int, optional
        Samples per kernel call (:meth:`grainpipe.simulation.Simulation.iter_samples`;
        the result does not depend on it).
    """
    ts = sim.params.time_scale
    ts = ts if math.isfinite(ts) else 1.0
    if t_min is None:
        t_min = T_MIN * ts if t_max is None else min(T_MIN * ts, float(t_max))
    t_min = float(t_min)
    t_max = max(2e4 * ts, 4 * t_min) if t_max is None else float(t_max)
    if not (math.isfinite(t_min) and t_min > 0):
        raise ParameterError(f"t_min must be a finite number > 0, got {t_min!r}")
    if not (math.isfinite(t_max) and t_max >= t_min):
        raise ParameterError(f"t_max must be finite and >= t_min={t_min!r}, got {t_max!r}")
    dt = t_min / samples_per_window
    N = sim.N
    per_call = chunk
    if resume is None:
        start = sim.time
        v_series = BlockedSeries(4096)
        rate_series = BlockedSeries(4096)
        events = sim.events
        window = t_min
        checks = 0
        origin = None
    else:
        st, arrays = resume
        start, events, window, checks = st["start"], st["events"], st["window"], st["checks"]
        v_series = BlockedSeries.from_state(st["v"] | {"points": arrays["v"]})
        rate_series = BlockedSeries.from_state(st["rate"] | {"points": arrays["rate"]})
        origin = (st["window_t0"], st["window_done"])

    def make(t0: float, done: int) -> tuple[dict, dict]:
        v, r = v_series.state(), rate_series.state()
        return ({"start": start, "events": events, "window": window, "checks": checks,
                 "window_t0": t0, "window_done": done,
                 "v": {k: x for k, x in v.items() if k != "points"},
                 "rate": {k: x for k, x in r.items() if k != "points"}},
                {"v": v["points"], "rate": r["points"]})

    while True:
        n = round(window / dt)
        t0, done = (sim.time, 0) if origin is None else origin
        for chunk in sim.iter_samples(dt, n, origin=origin, chunk=per_call):
            v_series.extend(chunk.momentum / N)
            ev = np.concatenate(([events], chunk.events))
            rate_series.extend(2.0 * np.diff(ev) / (N * dt))
            events = int(chunk.events[-1])
            done += len(chunk)
            if progress is not None:
                progress(len(chunk) * dt)
            if checkpoint is not None:
                checkpoint(lambda t0=t0, done=done: make(t0, done))
        origin = None
        checks += 1
        elapsed = sim.time - start
        cut = []
        for series in (v_series, rate_series):
            values = series.values
            cut.append((mser(values), values.size, series.block))
        t_steady = start + max(d * block * dt for d, _, block in cut)
        z = max(abs(drift(series.values[d:]).z)
                for (d, _, _), series in zip(cut, (v_series, rate_series), strict=True))
        if all(d <= ACCEPT_FRACTION * size for d, size, _ in cut) and z <= z_max:
            return SteadyState(sim.time, t_steady, True, checks, z)
        if elapsed >= t_max:
            return SteadyState(sim.time, t_steady, False, checks, z)
        window = min(elapsed, t_max - elapsed) if elapsed < t_max else elapsed


def measurement_drifts(measurement, waves=None) -> dict[str, Drift]:
    """Drift tests over a finished measurement window.

    Parameters
    ----------
    measurement : grainpipe.observables.Measurement
        Computed; its blocked series of ``v_av`` and of the collision rate are tested.
    waves : grainpipe.waves.WaveAnalysis, optional
        Computed over the same window; its number of waves at each tracked snapshot is
        tested.

    Returns
    -------
    dict
        ``"flow_rate"``, ``"collision_rate"`` (and ``"n_waves"``): the :class:`Drift` of
        each across the window, in its own units (the flow rate is ``-rho v_av``).
    """
    rho = measurement._rho
    v = drift(measurement._v.values)
    out = {"flow_rate": Drift(-rho * v.change, rho * v.change_err, -v.z, -rho * v.mean,
                              v.tau, v.n),
           "collision_rate": drift(measurement._rate.values)}
    if waves is not None:
        count = waves.wave_count.astype(float)
        if count.size >= 4:
            out["n_waves"] = drift(count)
    return out
