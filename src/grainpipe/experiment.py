"""One measurement run: thermalize, then measure time averages over a run interval.

This is what ``grainpipe run`` does; :func:`run_experiment` is its Python form.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import asdict, dataclass
from typing import Any

from tqdm.auto import tqdm

from .errors import ParameterError
from .params import Params
from .simulation import Simulation

__all__ = ["RunResult", "run_experiment"]

#: number of progress-bar updates over a run (each a separate ``Simulation.run`` call; the
#: event sequence does not depend on where runs are split)
_PROGRESS_STEPS = 200


@dataclass(frozen=True)
class RunResult:
    """Time averages of one run, in the paper's arbitrary units.

    Attributes
    ----------
    mu, nu : float
        Restitution coefficients.
    grains, length, density, gravity, diameter : float
        ``N``, ``L``, ``rho = N / L``, ``g``, ``d``.
    seed : int
        Seed of the initial condition.
    t_c : float
        TC-model duration (0: off).
    t_therm, t_run : float
        Thermalization time (discarded) and measurement time.
    events : int
        Collisions during the measurement interval.
    events_total : int
        Collisions including the thermalization.
    mean_velocity : float
        Time average of ``v_av = N^-1 sum_i v_i`` over the measurement interval, exact:
        the mean displacement of the grains divided by ``t_run``. Negative when falling.
    flow_rate : float
        ``-rho * mean_velocity``: grains per unit time through a cross-section, positive
        for downward flow.
    collision_rate : float
        Collisions per grain per unit time, ``2 * events / (N * t_run)`` (each collision
        involves two grains).
    elastic_events : int
        Collisions made elastic by the TC model (whole run).
    wall_s : float
        Wall-clock seconds of the whole run (thermalization included).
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
    t_therm: float
    t_run: float
    events: int
    events_total: int
    mean_velocity: float
    flow_rate: float
    collision_rate: float
    elastic_events: int
    wall_s: float

    def to_dict(self) -> dict[str, Any]:
        """The result as a plain dict (the ``grainpipe run --json`` object)."""
        return asdict(self)


def _run_to(sim: Simulation, until: float, bar) -> None:
    start = sim.time
    if bar is None or until <= start:
        sim.run(until)
        return
    step = (until - start) / _PROGRESS_STEPS
    for i in range(1, _PROGRESS_STEPS + 1):
        target = until if i == _PROGRESS_STEPS else start + i * step
        before = sim.time
        sim.run(target)
        bar.update(sim.time - before)


def run_experiment(params: Params, t_therm: float = 1000.0, t_run: float = 5000.0, *,
                   progress: bool = False) -> RunResult:
    """Thermalize for ``t_therm``, then measure over ``t_run``.

    Parameters
    ----------
    params : Params
        Model parameters and initial condition.
    t_therm : float
        Time discarded as transient, >= 0.
    t_run : float
        Measurement time, > 0.
    progress : bool
        Show a progress bar (with ETA) on standard error.

    Returns
    -------
    RunResult
    """
    for name, value, low_open in (("t_therm", t_therm, False), ("t_run", t_run, True)):
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value) or value < 0 or (low_open and value == 0):
            raise ParameterError(
                f"{name} must be a finite number {'> 0' if low_open else '>= 0'}, got {value!r}")
    wall0 = _time.perf_counter()
    sim = Simulation(params)
    # disable=None: no bar when standard error is not a terminal
    bar = tqdm(total=t_therm + t_run, unit="t", desc="simulating", disable=None,
               dynamic_ncols=True, leave=False) if progress else None
    try:
        _run_to(sim, float(t_therm), bar)
        x0 = sim.mean_position
        e0 = sim.events
        t0 = sim.time
        _run_to(sim, float(t_therm) + float(t_run), bar)
    finally:
        if bar is not None:
            bar.close()
    elapsed = sim.time - t0
    mean_velocity = (sim.mean_position - x0) / elapsed
    events = sim.events - e0
    return RunResult(
        mu=params.mu, nu=params.nu, grains=params.N, length=params.L, density=params.rho,
        gravity=params.g, diameter=params.d, seed=params.seed, t_c=params.t_c,
        t_therm=float(t_therm), t_run=float(t_run), events=events,
        events_total=sim.events, mean_velocity=mean_velocity,
        flow_rate=-params.rho * mean_velocity,
        collision_rate=2.0 * events / (params.N * elapsed),
        elastic_events=sim.elastic_events,
        wall_s=_time.perf_counter() - wall0,
    )
