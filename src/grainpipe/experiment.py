"""One measurement run: thermalize (fixed time or detected), then measure time averages
with error bars, optionally recording snapshots; a measurement window that still drifts
is not reported as steady.

This is what ``grainpipe run`` does; :func:`run_experiment` is its Python form.
"""

from __future__ import annotations

import math
import time as _time
import warnings
from dataclasses import asdict, dataclass
from typing import Any

from ._progress import bar as progress_bar
from .errors import GrainpipeWarning, ParameterError
from .freefall import free_fall_ratio
from .observables import Measurement
from .params import Params
from .schema import SPECS
from .simulation import Simulation
from .steady import Z_MAX, SteadyState, measurement_drifts, thermalize

__all__ = ["RunResult", "run_experiment"]

#: default budget of an automatic thermalization, in natural time units: no measurement
#: window starts later (coarsening in the slow corner of small mu lasts tens of thousands)
DEFAULT_BUDGET = 1e5
#: a drifting window is followed by one of twice the length, at most 2**MAX_DOUBLINGS t_run
MAX_DOUBLINGS = 3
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
    mu_law, nu_law : str
        The restitution laws (``"constant"``: the paper's model; :mod:`grainpipe.laws`).
    laws : dict
        The laws and their parameters by name, ``{"mu": {"law": ..., ...}, "nu": ...,
        "drag": {"gamma": ..., "u": ...}}``.
    drag : str
        The linear air drag ``GAMMA[,U]`` in natural units (``"0"``: none).
    masses : str
        ``"equal"``, ``"uniform:LOW,HIGH"`` or ``"given"``.
    floor, rest_height
        ``"none"`` and ``None``: a run is of the periodic pipe (the closed pipe's,
        ``--floor``, is a :class:`~grainpipe.sedimentation.Sedimentation`).
    t_therm : float
        Time discarded before the reported measurement window: the fixed ``t_therm``, or
        where the detector of :func:`grainpipe.steady.thermalize` judged the transient
        over, plus any earlier windows that drifted.
    t_steady : float or None
        Detected end of the transient (MSER), ``None`` for a fixed ``t_therm``.
    steady : bool
        Whether the reported window passed the drift test (no trend of the flow rate, the
        collision rate or the number of waves beyond ``Z_MAX`` standard errors across
        it), after a thermalization that passed within its budget, with collisions. When
        false every ``_err`` is nan: an error bar only where the test passed.
    t_run : float
        Duration of the reported measurement window (the requested ``t_run``, or longer
        after drifting windows).
    windows : int
        Measurement windows run (1: the first one passed or was the only one allowed).
    flow_rate_drift, flow_rate_drift_err : float
        Fitted change of the flow rate across the reported window and its error
        (:func:`grainpipe.stats.drift`); likewise ``collision_rate_drift(_err)`` and, with
        waves, ``n_waves_drift(_err)``.
    drift_z : float
        Largest ``|change| / error`` of those drift tests.
    fano, fano_err, structure_low_k, windows_fano : float
        With ``density``: the Fano factor of window counts (windows of 200 grains,
        ``windows_fano`` of them) and the structure factor at ``k = 2 pi / L``
        (:class:`grainpipe.density.DensityField`).
    neighbour_speed, velocity_spread, cold_ratio : float
        With ``density``: the median speed of neighbours relative to each other, the
        spread of all velocities, and their ratio (:class:`grainpipe.density.ColdFlow`;
        small in a cold, nearly collisionless flow); ``cold_ratio`` also with waves (it
        decides the regime, :mod:`grainpipe.waves`).
    cold_level : float
        With waves: the level of ``cold_ratio`` below which the state is flocculent at this
        mu (:func:`grainpipe.density.cold_level`).
    start : str
        How the initial state was made (``"params"``, or a warm start's description).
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
    record : str or None
        Path of the snapshot recording, if any.
    positions, velocities : str
        The initial condition (its scheme, or ``"given"``).
    t_therm_max : float
        The budget of the automatic thermalization, in time units.
    free_fall_ratio, free_fall_ratio_err : float
        ``-mean_velocity / sqrt(g L / 2)`` (:mod:`grainpipe.freefall`): at least
        :data:`~grainpipe.freefall.ONE_SHOCK` where every grain falls from rest through
        the whole pipe (one shock per system; the flow rate ``sqrt(g rho N / 2)`` then
        grows with ``N``), ``1 / sqrt(k)`` for ``k`` equally spaced shocks.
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
    windows: int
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
    flow_rate_drift: float | None = None
    flow_rate_drift_err: float | None = None
    collision_rate_drift: float | None = None
    collision_rate_drift_err: float | None = None
    n_waves_drift: float | None = None
    n_waves_drift_err: float | None = None
    drift_z: float | None = None
    fano: float | None = None
    fano_err: float | None = None
    structure_low_k: float | None = None
    windows_fano: int | None = None
    neighbour_speed: float | None = None
    velocity_spread: float | None = None
    cold_ratio: float | None = None
    cold_level: float | None = None
    free_fall_ratio: float | None = None
    free_fall_ratio_err: float | None = None
    start: str = "params"
    record: str | None = None
    positions: str = "equidistant"
    velocities: str = "uniform:0,1"
    t_therm_max: float | None = None
    mu_law: str = "constant"
    nu_law: str = "constant"
    laws: dict | None = None
    drag: str = "0"
    masses: str = "equal"
    floor: str = "none"  # (the periodic pipe; the closed one is grainpipe.sedimentation's)
    rest_height: float | None = None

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
                   t_therm_max: float | None = None, waves: bool = True,
                   density: bool = False, sim: Simulation | None = None,
                   target_rel_err: float | None = None, start: str = "params",
                   space_check: bool = True, checkpoints=None,
                   resume: tuple[dict, dict] | None = None) -> RunResult:
    """Thermalize, then measure over ``t_run``, and test the window for drift.

    With ``t_therm="auto"`` a window whose flow rate, collision rate or number of waves
    still shows a trend (:func:`grainpipe.steady.measurement_drifts`) counts as part of
    the transient: it is followed by a window of twice the length (up to 8 ``t_run``)
    until one passes, as long as windows start within the budget ``t_therm_max``; the
    last window is reported, with ``steady = False`` if it still drifts. With a fixed
    ``t_therm`` one window is run and tested.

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
        Budget of the automatic detection: no measurement window starts later than this
        (default 1e5 natural time units ``1 / sqrt(rho g)``).
    waves : bool
        Track density waves (needs snapshots of all grains: O(N) per sample).
    density : bool
        Also measure the density field (:class:`grainpipe.density.DensityField`: the Fano
        factor of window counts, the low-k structure factor) and the coldness of the flow
        (:class:`grainpipe.density.ColdFlow`), about once per natural time unit.
    sim : Simulation, optional
        Continue this simulation (e.g. a warm start, :func:`grainpipe.warm.doubled`)
        instead of starting one from ``params`` (which must then be ``sim.params``).
    target_rel_err : float, optional
        Early stopping by the error bar: after a window passed the drift test, if the
        relative error of the flow rate or of N_w exceeds this, one more window is run,
        long enough to reach it by the ``1 / sqrt(t)`` law (at most 8 ``t_run``), and
        reported if it passes the drift test too.
    start : str
        How the initial state was made, recorded in the result (``"params"``: from the
        parameters' initial condition).
    space_check : bool
        Refuse a recording, before anything is computed, whose first window clearly does
        not fit on its disk (snapshots x grains x 17 bytes, against the free space).
    checkpoints : grainpipe.resume.Checkpoints, optional
        Save the automatic thermalization every few minutes, and once it has ended
        (phases ``"thermalize"`` and ``"thermalized"``), and (without ``record``) the
        start of a measurement window if the last save is a few minutes old (phase
        ``"window"``), so that an interrupted run can go on (``resume``) instead of
        starting again.
    resume : (state, arrays), optional
        What ``checkpoints.load()`` returned (with ``sim`` the simulation it loaded): the
        thermalization goes on from there, or is skipped where it had ended, or the
        measurement starts again at the window it was in; the result is the
        uninterrupted run's, ``wall_s`` included the time before.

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
    if t_therm_max is not None:
        t_therm_max = _check_time("t_therm_max", t_therm_max, positive=True)
    if target_rel_err is not None:
        target_rel_err = _check_time("target_rel_err", target_rel_err, positive=True)
    wall0 = _time.perf_counter()
    if sim is None:
        sim = Simulation(params)
    elif sim.params != params:
        raise ParameterError("run_experiment(params, sim=...): params must be sim.params")
    saved = resume[0] if resume is not None else {}
    if saved.get("phase") not in (None, "thermalize", "thermalized", "window"):
        raise ParameterError(f"run_experiment cannot resume a run in phase "
                             f"{saved.get('phase')!r}")
    e_start = saved.get("e_start", sim.events)
    wall0 -= saved.get("wall_s", 0.0)
    unit = params.time_unit
    budget = DEFAULT_BUDGET * unit if t_therm_max is None else t_therm_max
    never = not math.isfinite(sim.next_collision_time)
    if never:
        warnings.warn(
            "no pair of grains ever approaches in this initial condition (all velocities "
            "equal): no collision will ever happen, and the run is a rigid free fall, not a "
            "steady flow (steady: false, no error bars)", GrainpipeWarning, stacklevel=2)

    recorder = None
    if record is not None:
        from .io import SnapshotRecorder, metadata

        # made before the thermalization, so that a bad path or a full disk is found
        # before anything is computed; the final t_therm is set when it closes
        recorder = SnapshotRecorder(record, params.N, metadata(
            params, t_run=t_run, sample_dt=sample_dt), overwrite=overwrite)
    if record is not None and space_check:
        from .files import WriteError, check_space
        from .observables import default_sample_dt

        dt = sample_dt or default_sample_dt(sim)
        try:
            check_space(record, (t_run / dt) * (17.0 * params.N + 40.0),
                        f"a recording of {t_run / dt:.0f} snapshots of {params.N} grains")
        except WriteError:
            recorder.discard()
            raise
    def bar(total, desc):
        # a bar on a terminal, timed lines in a log (grainpipe._progress)
        return progress_bar(total=total, unit="t", desc=desc, progress=bool(progress),
                            leave=False)

    t_steady = None
    therm_ok = True
    def phase(name: str, **more) -> dict:
        return {"phase": name, "e_start": e_start, "start": start,
                "wall_s": _time.perf_counter() - wall0, **more}

    try:
        if saved.get("phase") == "window":
            t_steady, therm_ok = saved["t_steady"], saved["therm_ok"]
        elif auto and not never and saved.get("phase") == "thermalized":
            state = SteadyState(**saved["steady"])
            t_steady, therm_ok = state.t_steady, state.converged
        elif auto and not never:
            offer = None
            if checkpoints is not None:
                def offer(make):
                    def wrapped():
                        st, arrays = make()
                        return phase("thermalize", thermalize=st), arrays
                    checkpoints.offer(sim, wrapped)
            again = ((saved["thermalize"], resume[1]) if saved.get("phase") == "thermalize"
                     else None)
            with bar(None, "thermalizing") as b:
                state = thermalize(sim, t_max=budget, progress=b.update, resume=again,
                                   checkpoint=offer)
            if checkpoints is not None:
                checkpoints.save(sim, phase("thermalized", steady=asdict(state)))
            t_steady, therm_ok = state.t_steady, state.converged
        elif not auto:
            with bar(t_therm, "thermalizing") as b:
                for i in range(1, _PROGRESS_STEPS + 1):
                    before = sim.time
                    sim.run(t_therm * i / _PROGRESS_STEPS)
                    b.update(sim.time - before)
    except BaseException:
        if recorder is not None:  # nothing was recorded: leave no recording behind
            recorder.discard()
        raise
    complete = False
    windows = 0
    window = t_run
    precise = False
    if saved.get("phase") == "window":  # the windows before it are not part of the result
        windows, window, precise = saved["windows"] - 1, saved["window"], saved["precise"]
    try:
        while True:
            windows += 1
            if checkpoints is not None and recorder is None:
                checkpoints.offer(sim, lambda n=windows, w=window, p=precise: (phase(
                    "window", windows=n, window=w, precise=p, t_steady=t_steady,
                    therm_ok=therm_ok), {}))
            t_start, e0 = sim.time, sim.events
            label = "measuring" if windows == 1 else f"measuring (window {windows}, the " \
                "last one drifted)"
            measurement, wave_analysis, extras = _measure_window(
                sim, window, sample_dt, waves, recorder, bar(window, label), density)
            drifts = measurement_drifts(measurement, wave_analysis)
            z = max(abs(d.z) for d in drifts.values())
            passed = z <= Z_MAX and measurement.duration > 0
            if passed and target_rel_err is not None and not precise:
                rel = _relative_error(measurement, wave_analysis)
                if rel > target_rel_err and sim.time <= budget:
                    precise = True  # one more window, long enough for the target
                    window = min(window * 1.2 * (rel / target_rel_err) ** 2,
                                 t_run * 2 ** MAX_DOUBLINGS)
                    continue
            # extend only an automatic thermalization, and only within the budget
            if passed or not auto or never or sim.time > budget:
                break
            window = t_run * 2 ** min(windows, MAX_DOUBLINGS)
        complete = True
    finally:
        if recorder is not None:
            recorder.close(complete=complete, t_end=sim.time, events=sim.events,
                           elastic_events=sim.elastic_events, t_therm=t_start,
                           t_run=window, windows=windows, t_steady=t_steady)
    events = sim.events - e0
    if events == 0 and not never:
        warnings.warn(
            f"no collision happened during the measurement ({window:g} time units): the run "
            "is a free fall, not a steady flow (steady: false, no error bars)",
            GrainpipeWarning, stacklevel=2)
    steady = bool(passed and therm_ok and events > 0)
    m = measurement.results()
    if wave_analysis is not None:
        m |= wave_analysis.results()
    for analysis in extras:
        m |= analysis.results()
    for name, d in drifts.items():
        m[f"{name}_drift"] = d.change
        m[f"{name}_drift_err"] = d.change_err
    m["drift_z"] = z
    if params.g > 0:  # the error on the same scale as the ratio
        m["free_fall_ratio"] = free_fall_ratio(m["mean_velocity"], params.L, params.g)
        m["free_fall_ratio_err"] = abs(free_fall_ratio(m["mean_velocity_err"], params.L,
                                                       params.g))
    else:
        m["free_fall_ratio"] = m["free_fall_ratio_err"] = math.nan
    if not steady:  # an error bar only where the drift test passed
        m = {k: (math.nan if k.endswith("_err") and not k.endswith("_drift_err") else v)
             for k, v in m.items()}
        m["errors_reliable"] = False
    return RunResult(
        **{s.key: getattr(params, s.attr) for s in SPECS
           if s.attr and s.attr not in ("positions", "velocities", "mu_law", "nu_law",
                                        "drag", "masses", "floor")},
        drag=params.drag.spec(),
        masses=params.masses.label,
        mu_law=params.mu_law.spec(), nu_law=params.nu_law.spec(),
        laws={"mu": params.mu_law.describe(), "nu": params.nu_law.describe(),
              "drag": params.drag.describe()},
        t_therm=t_start, t_steady=t_steady, steady=steady, t_run=window, windows=windows,
        events=events, events_total=sim.events - e_start, start=start,
        elastic_events=sim.elastic_events, wall_s=_time.perf_counter() - wall0,
        record=None if record is None else str(record),
        positions=params.positions if isinstance(params.positions, str) else "given",
        velocities=(params.velocities.spec() if isinstance(params.velocities.spec(), str)
                    else "given"),
        t_therm_max=budget, **m)


def _relative_error(measurement: Measurement, wave_analysis) -> float:
    """The larger relative error of the flow rate and of N_w."""
    rel = abs(measurement.flow_rate_err / measurement.flow_rate) \
        if measurement.flow_rate else math.inf
    if wave_analysis is not None and math.isfinite(wave_analysis.grains_per_wave):
        rel = max(rel, wave_analysis.grains_per_wave_err / wave_analysis.grains_per_wave)
    return rel


def _measure_window(sim: Simulation, duration: float, sample_dt, waves: bool, recorder,
                    progress_bar, density: bool = False):
    """One measurement window: a Measurement and (``waves``) a WaveAnalysis and
    (``density``) the density-field analyses, fed by the same samples, snapshots streamed
    to ``recorder`` if given."""
    from .observables import default_sample_dt

    measurement = Measurement(sample_dt=sample_dt)
    dt = sample_dt or default_sample_dt(sim)
    sinks = []
    if recorder is not None:
        sinks.append(recorder.append)
    wave_analysis = None
    strides = []  # of the analyses that take snapshots
    if waves:
        from .waves import WaveAnalysis

        wave_analysis = WaveAnalysis()
        # waves are tracked on every k-th sample, about every 0.25 natural time units
        strides.append(max(1, round(0.25 * sim.params.time_unit / dt)))
        wave_analysis.start(sim, dt, stride=strides[-1])
        sinks.append(wave_analysis.feed)
    extras = []
    if density:
        from .density import ColdFlow, DensityField

        extras = [DensityField()]
        cold = wave_analysis.cold_flow if wave_analysis is not None else None
        if cold is None:
            cold = ColdFlow()
            extras.append(cold)
        stride = max(1, round(sim.params.time_unit / dt))
        for analysis in extras:  # about once per natural time unit
            analysis.start(sim, dt, stride=stride)
            sinks.append(analysis.feed)
        strides.append(stride)
        if cold not in extras:  # fed by the wave analysis, with the same stride
            extras.append(cold)

    def on_chunk(chunk):
        for sink in sinks:
            sink(chunk)

    # snapshots at the samples the analyses use (a recording takes every one): at N =
    # 128000 each cost 0.55 ms, and the rest of a sample 0.05 ms
    every = 1 if recorder is not None or not strides else math.gcd(*strides)
    with progress_bar as b:
        measurement.compute(sim, duration, progress=b.update,
                            on_chunk=on_chunk if sinks else None, snapshot_every=every)
    return measurement, wave_analysis, extras
