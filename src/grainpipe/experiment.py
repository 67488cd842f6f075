"""One measurement run: thermalize (fixed time or detected), then measure time averages
with error bars, optionally recording snapshots.

This is what ``grainpipe run`` does; :func:`run_experiment` is its Python form.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import asdict, dataclass
from typing import Any

from tqdm.auto import tqdm

from .errors import ParameterError
from .observables import Measurement
from .params import Params
from .simulation import Simulation
from .steady import thermalize

__all__ = ["RunResult", "run_experiment"]

#: progress-bar updates over a fixed thermalization (each a ``Simulation.run`` call; the
#: event sequence does not depend on where runs are split)
_PROGRESS_STEPS = 200


@dataclass(frozen=True)
class RunResult:
    """Results of one run, in the paper's arbitrary units.

    Attributes
    ----------
    mu, nu : float
        Restitution coefficients.
    grains, length, density, gravity, diameter : float
        ``N``, ``L``, ``rho = N / L``, ``g``, ``d``.
    seed : int
        Seed of the initial condition.
    t_c : float
        TC-model duration in natural time units ``1 / sqrt(rho g)`` (0: off).
    tc_rule : str
        What the TC model does to a fast collision (``"elastic"`` or ``"mu"``).
    t_therm : float
        Time discarded before the measurement (fixed, or where the detector of
        :func:`grainpipe.steady.thermalize` judged the transient over).
    t_steady : float or None
        Detected end of the transient (MSER), ``None`` for a fixed ``t_therm``.
    steady : bool or None
        Whether the detector passed within its budget (``None`` for a fixed ``t_therm``).
    t_run : float
        Measurement time.
    events, events_total : int
        Collisions during the measurement / in the whole run.
    mean_velocity, mean_velocity_err : float
        Exact time average of ``v_av`` (mean displacement / ``t_run``; < 0 falling) and
        its statistical error (integrated autocorrelation time of the sampled series).
    flow_rate, flow_rate_err : float
        ``-rho * mean_velocity``: grains per unit time through a cross-section, > 0 down.
    cross_section_flux, cross_section_flux_err : float
        Net downward crossings of ``x = 0`` per unit time: an independent measurement of
        the flow rate by counting.
    collision_rate, collision_rate_err : float
        Collisions per grain per unit time, ``2 events / (N t_run)``.
    kinetic_energy, kinetic_energy_cm, kinetic_energy_fluct (and ``_err``) : float
        Time averages of ``sum v^2/2``, of ``N v_av^2/2`` and of their difference.
    window_density, window_density_err : float
        Mean number density in the window ``[0, L/10)``.
    errors_reliable : bool
        False if the run was shorter than 50 autocorrelation times of ``v_av``.
    sample_dt : float
        Sampling interval of the series behind the errors.
    samples : int
        Samples taken during the measurement.
    elastic_events : int
        Collisions regularised by the TC model (whole run).
    wall_s : float
        Wall-clock seconds of the whole run.
    n_waves, n_waves_err : float
        Time-averaged number of density waves (:mod:`grainpipe.waves`) and its error.
    grains_per_wave, grains_per_wave_err : float
        ``N_w = N / n_waves`` (``inf`` without waves).
    wave_velocity, wave_size : float
        Mean velocity of the waves and mean number of grains inside one (nan without).
    wave_fraction : float
        Fraction of the time with at least one wave.
    regime : str
        ``"flocculent"`` (waves at least half of the time) or ``"gaseous"``.
    wave_tracks : int
        Number of distinct waves seen.
    recording : str or None
        Path of the snapshot recording, if any.
    """

    mu: float
    nu: float
    grains: int
    length: float
    density: float
    gravity: float
    diameter: float
    seed: int
    t_c: float
    tc_rule: str
    t_therm: float
    t_steady: float | None
    steady: bool | None
    t_run: float
    events: int
    events_total: int
    mean_velocity: float
    mean_velocity_err: float
    flow_rate: float
    flow_rate_err: float
    cross_section_flux: float
    cross_section_flux_err: float
    collision_rate: float
    collision_rate_err: float
    kinetic_energy: float
    kinetic_energy_err: float
    kinetic_energy_cm: float
    kinetic_energy_cm_err: float
    kinetic_energy_fluct: float
    kinetic_energy_fluct_err: float
    window_density: float
    window_density_err: float
    errors_reliable: bool
    sample_dt: float
    samples: int
    elastic_events: int
    wall_s: float
    n_waves: float | None = None
    n_waves_err: float | None = None
    grains_per_wave: float | None = None
    grains_per_wave_err: float | None = None
    wave_velocity: float | None = None
    wave_size: float | None = None
    wave_fraction: float | None = None
    regime: str | None = None
    wave_tracks: int | None = None
    recording: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The result as a plain dict (the ``grainpipe run --json`` object)."""
        return asdict(self)


def _check_time(name: str, value, *, positive: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise ParameterError(
            f"{name} must be a finite number {'> 0' if positive else '>= 0'}"
            + (" or 'auto'" if name == "t_therm" else "") + f", got {value!r}")
    return float(value)


def run_experiment(params: Params, t_therm: float | str = "auto", t_run: float = 5000.0, *,
                   sample_dt: float | None = None, record: str | None = None,
                   overwrite: bool = False, progress: bool = False,
                   t_therm_max: float | None = None, waves: bool = True) -> RunResult:
    """Thermalize, then measure over ``t_run``.

    Parameters
    ----------
    params : Params
        Model parameters and initial condition.
    t_therm : float or "auto"
        Time discarded as transient, or ``"auto"`` to detect the end of the transient
        (:func:`grainpipe.steady.thermalize`).
    t_run : float
        Measurement time, > 0.
    sample_dt : float, optional
        Sampling interval of the measurement (and of the snapshots if recording); default
        a tenth of the natural time unit.
    record : path, optional
        Stream snapshots of the measurement to this netCDF file
        (:class:`grainpipe.io.SnapshotRecorder`).
    overwrite : bool
        Allow ``record`` to replace an existing file.
    progress : bool
        Progress bars (with ETA) on standard error, if it is a terminal.
    t_therm_max : float, optional
        Budget of the automatic detection (its default: 2e4 natural time units).
    waves : bool
        Track density waves (needs snapshots of all grains: O(N) per sample).

    Returns
    -------
    RunResult
    """
    auto = isinstance(t_therm, str)
    if auto and t_therm != "auto":
        raise ParameterError(f"t_therm must be a number >= 0 or 'auto', got {t_therm!r}")
    if not auto:
        t_therm = _check_time("t_therm", t_therm, positive=False)
    t_run = _check_time("t_run", t_run, positive=True)
    wall0 = _time.perf_counter()
    sim = Simulation(params)

    def bar(total, desc):
        # disable=None: no bar when standard error is not a terminal
        return tqdm(total=total, unit="t", desc=desc, disable=None if progress else True,
                    dynamic_ncols=True, leave=False)

    if auto:
        with bar(None, "thermalizing") as b:
            state = thermalize(sim, t_max=t_therm_max, progress=b.update)
        t_start, t_steady, steady = state.t_therm, state.t_steady, state.converged
    else:
        with bar(t_therm, "thermalizing") as b:
            for i in range(1, _PROGRESS_STEPS + 1):
                before = sim.time
                sim.run(t_therm * i / _PROGRESS_STEPS)
                b.update(sim.time - before)
        t_start, t_steady, steady = sim.time, None, None
    e0 = sim.events
    recorder = None
    if record is not None:
        from .io import SnapshotRecorder, metadata

        recorder = SnapshotRecorder(record, params.N, metadata(
            params, t_therm=t_start, t_run=t_run, sample_dt=sample_dt,
            t_steady=t_steady), overwrite=overwrite)
    measurement = Measurement(sample_dt=sample_dt)
    sinks = []
    if recorder is not None:
        sinks.append(recorder.append)
    wave_analysis = None
    if waves:
        from .observables import default_sample_dt
        from .waves import WaveAnalysis

        wave_analysis = WaveAnalysis()
        dt = sample_dt or default_sample_dt(sim)
        ts = params.time_scale if math.isfinite(params.time_scale) else 1.0
        # waves are tracked on every k-th sample, about every 0.25 natural time units
        wave_analysis.start(sim, dt, stride=max(1, round(0.25 * ts / dt)))
        sinks.append(wave_analysis.feed)

    def on_chunk(chunk):
        for sink in sinks:
            sink(chunk)

    complete = False
    try:
        with bar(t_run, "measuring") as b:
            measurement.compute(sim, t_run, progress=b.update,
                                on_chunk=on_chunk if sinks else None)
        complete = True
    finally:
        if recorder is not None:
            recorder.close(complete=complete, t_end=sim.time, events=sim.events,
                           elastic_events=sim.elastic_events)
    m = measurement.results()
    if wave_analysis is not None:
        m |= wave_analysis.results()
    return RunResult(
        mu=params.mu, nu=params.nu, grains=params.N, length=params.L, density=params.rho,
        gravity=params.g, diameter=params.d, seed=params.seed, t_c=params.t_c,
        tc_rule=params.tc_rule,
        t_therm=t_start, t_steady=t_steady, steady=steady, t_run=t_run,
        events=sim.events - e0, events_total=sim.events,
        elastic_events=sim.elastic_events, wall_s=_time.perf_counter() - wall0,
        recording=None if record is None else str(record), **m)
