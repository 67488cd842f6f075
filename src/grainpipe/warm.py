"""Warm starts: a simulation started from the steady state of another, so that the
thermalization, which diverges where N_w does, is not paid again.

* :func:`doubled`: the ``2N`` system at the same density from two copies of the ``N``
  system placed end to end, the velocities perturbed by a small random factor (without
  it the two halves would stay copies of each other for ever);
* :func:`moved`: the same state under other parameters (a neighbouring grid point).

The result is an ordinary :class:`~grainpipe.simulation.Simulation`, to be thermalized and
measured as any other (:func:`grainpipe.experiment.run_experiment` with ``sim=``): a warm
start only shortens the transient, the drift test decides when it is over.
"""

from __future__ import annotations

import numpy as np

from .errors import ParameterError
from .params import Params
from .simulation import Simulation

__all__ = ["doubled", "moved"]


def doubled(sim: Simulation, *, perturbation: float = 1e-6, seed: int | None = None
            ) -> Simulation:
    """The ``2N`` system (same density, pipe ``2L``) from two copies of ``sim``'s state.

    Parameters
    ----------
    perturbation : float
        Relative size of the random factor ``1 + perturbation xi`` (``xi`` standard
        normal) on every velocity.
    seed : int, optional
        Seed of ``xi``; default the parameters' seed.
    """
    p = sim.params
    x, v = sim.state
    rng = np.random.default_rng(p.seed if seed is None else seed)
    x2 = np.concatenate((x, x + p.L))
    v2 = np.concatenate((v, v)) * (1.0 + perturbation * rng.standard_normal(2 * p.N))
    params = p.replace(N=2 * p.N, positions="equidistant", velocities="uniform:0,1")
    return Simulation.from_state(params, x2, v2)


def moved(sim: Simulation, **changes) -> Simulation:
    """``sim``'s state under parameters changed by ``changes`` (e.g. ``mu``, ``nu``,
    ``t_c``); the grain number and the pipe stay."""
    if {"N", "L", "rho", "d"} & set(changes):
        raise ParameterError("moved() keeps N, L, rho and d; use doubled() for 2N")
    params: Params = sim.params.replace(**changes)
    x, v = sim.state
    return Simulation.from_state(params, x, v)
