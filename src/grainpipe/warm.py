"""Warm starts: a simulation started from the steady state of another, so that the
thermalization, which diverges where N_w does, is not paid again.

* :func:`doubled`: the ``2N`` system at the same density from two copies of the ``N``
  system placed end to end, the velocities perturbed by a small random factor (without
  it the two halves would stay copies of each other for ever); :func:`tiled`: any
  number of copies (a lattice of the state);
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

__all__ = ["doubled", "moved", "tiled"]


def tiled(sim: Simulation, copies: int, *, perturbation: float = 1e-6,
          seed: int | None = None) -> Simulation:
    """The ``copies * N`` system (same density, pipe ``copies * L``) from ``copies``
    copies of ``sim``'s state placed end to end: a lattice of whatever ``sim`` holds
    (one shock in free fall: ``copies`` equally spaced shocks).

    Parameters
    ----------
    copies : int
        How many copies (at least 1).
    perturbation : float
        Relative size of the random factor ``1 + perturbation xi`` (``xi`` standard
        normal) on every velocity (without it the copies would stay copies for ever).
    seed : int, optional
        Seed of ``xi``; default the parameters' seed.

    Unequal masses are copied with their grains (not drawn again).

    Examples
    --------
    >>> s = Simulation(Params(N=100, mu=0.3, nu=0.85, rho=100.0)).run(50.0)
    >>> t = tiled(s, 3)
    >>> t.params.N, t.params.L == 3 * s.params.L
    (300, True)
    """
    p = sim.params
    if isinstance(copies, bool) or not isinstance(copies, int | np.integer) or copies < 1:
        raise ParameterError(f"copies must be an integer >= 1, got {copies!r}")
    x, v = sim.state
    rng = np.random.default_rng(p.seed if seed is None else seed)
    xk = np.concatenate([x + i * p.L for i in range(copies)])
    vk = np.tile(v, copies) * (1.0 + perturbation * rng.standard_normal(copies * p.N))
    masses = {} if p.masses.equal else {"masses": np.tile(sim.masses, copies)}
    params = p.replace(N=copies * p.N, positions="equidistant", velocities="uniform:0,1",
                       **masses)
    return Simulation.from_state(params, xk, vk)


def doubled(sim: Simulation, *, perturbation: float = 1e-6, seed: int | None = None
            ) -> Simulation:
    """The ``2N`` system (same density, pipe ``2L``) from two copies of ``sim``'s state
    (:func:`tiled` with two copies).

    Parameters
    ----------
    perturbation : float
        Relative size of the random factor ``1 + perturbation xi`` (``xi`` standard
        normal) on every velocity.
    seed : int, optional
        Seed of ``xi``; default the parameters' seed.
    """
    return tiled(sim, 2, perturbation=perturbation, seed=seed)


def moved(sim: Simulation, **changes) -> Simulation:
    """``sim``'s state under parameters changed by ``changes`` (e.g. ``mu``, ``nu``,
    ``t_c``); the grain number and the pipe stay."""
    if {"N", "L", "rho", "d"} & set(changes):
        raise ParameterError("moved() keeps N, L, rho and d; use doubled() for 2N")
    params: Params = sim.params.replace(**changes)
    x, v = sim.state
    return Simulation.from_state(params, x, v)
