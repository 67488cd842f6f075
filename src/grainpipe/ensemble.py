"""Ensembles: independent simulations advanced together, their events interleaved.

Most of a study's compute is many small independent systems (seeds, neighbouring grid
points). One event of the kernel is a chain of dependent loads; at small N the processor
waits on it, and the events of a second, independent system fill the gaps. An
:class:`Ensemble` runs each replica's work in a thread of its own and pairs their kernel
calls in one compiled loop that takes one event of each in turn
(:mod:`grainpipe._interleave`); each replica's collisions, samples, rebases, collapse
detection and checkpoints are bitwise those of a run on its own.

>>> from grainpipe import Ensemble, Params
>>> ens = Ensemble.from_params([Params(N=100, mu=0.5, nu=0.9, seed=s) for s in (1, 2)])
>>> ens.run(10.0).times
array([10., 10.])

:func:`interleaved` runs any callables that way (the sweeps' executor runs its points
through it when ``GRAINPIPE_REPLICAS`` asks for it: :func:`grainpipe.executor.batch_size`).
Interleaving pays where the event loop is the work (1.2x at N <= 3e3); a measurement that
spends most of its time analysing its samples gains nothing (docs/performance.md).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import TypeVar

import numpy as np

from . import _interleave
from .errors import ParameterError
from .interrupt import check as check_interrupt
from .params import Params
from .simulation import EventLog, Samples, Simulation

__all__ = ["MAX_GRAINS", "Ensemble", "interleaved"]

T = TypeVar("T")

# Above this many grains two interleaved systems no longer fit in the caches together and
# interleaving stops paying (raw pair loop against two runs, medians of 5: 1.2x at N = 100,
# 1e3 and 3e3, 1.08x at 1e4 and 3e4; docs/performance.md)
MAX_GRAINS = 20_000


def interleaved(calls: Sequence[Callable[[], T]]) -> list[T]:
    """Run the callables, each in a thread of its own, their simulations' event loops
    interleaved (:class:`grainpipe._interleave.Interleaver`); their results in order.

    The first exception raised by a callable is raised again once all have stopped; an
    interrupt (Ctrl-C) stops all of them at their next kernel call.
    """
    calls = list(calls)
    if len(calls) <= 1:
        return [c() for c in calls]
    il = _interleave.Interleaver(len(calls))
    results: list = [None] * len(calls)
    errors: list = [None] * len(calls)

    def work(i: int) -> None:
        _interleave.using(il)
        try:
            results[i] = calls[i]()
        except BaseException as exc:  # handed to the caller below
            errors[i] = exc
            if not isinstance(exc, Exception):
                il.abort()
        finally:
            _interleave.using(None)
            il.leave()

    threads = [threading.Thread(target=work, args=(i,), daemon=True,
                                name=f"grainpipe-replica-{i}") for i in range(len(calls))]
    for t in threads:
        t.start()
    try:
        for t in threads:
            while t.is_alive():
                t.join(0.2)
                check_interrupt()
    except BaseException:
        il.abort()
        for t in threads:
            t.join()
        raise
    for exc in errors:
        if exc is not None:
            raise exc
    return results


class Ensemble:
    """Independent simulations (any parameters, equal or different N) advanced together.

    Parameters
    ----------
    replicas : iterable of Simulation
        The systems; they stay usable on their own (``ens[i]`` is the ``Simulation``).

    Notes
    -----
    ``run``, ``advance``, ``step``, ``sample`` and ``record_events`` do what the
    ``Simulation`` methods of the same names do, for every replica, and return per replica
    what those return; :meth:`map` runs any function of a replica. Checkpoints are those
    of the replicas (:meth:`save`, :meth:`load`). The speed-up is in
    docs/performance.md; beyond :data:`MAX_GRAINS` grains per system it is gone and the
    replicas may as well run one after the other.
    """

    def __init__(self, replicas: Iterable[Simulation]):
        self._replicas = tuple(replicas)
        if not self._replicas:
            raise ParameterError("an Ensemble needs at least one Simulation")
        for r in self._replicas:
            if not isinstance(r, Simulation):
                raise ParameterError(f"an Ensemble holds Simulation objects, got "
                                     f"{type(r).__name__}")
        if len({id(r) for r in self._replicas}) != len(self._replicas):
            raise ParameterError("an Ensemble cannot hold the same Simulation twice")

    @classmethod
    def from_params(cls, params: Iterable[Params], **options) -> Ensemble:
        """One fresh ``Simulation(p, **options)`` per parameter set."""
        return cls(Simulation(p, **options) for p in params)

    def __len__(self) -> int:
        return len(self._replicas)

    def __getitem__(self, i: int) -> Simulation:
        return self._replicas[i]

    def __iter__(self):
        return iter(self._replicas)

    @property
    def times(self) -> np.ndarray:
        """Each replica's current time, shape (R,)."""
        return np.array([r.time for r in self._replicas])

    @property
    def events(self) -> np.ndarray:
        """Each replica's collisions so far, shape (R,)."""
        return np.array([r.events for r in self._replicas], dtype=np.int64)

    def map(self, fn: Callable[[Simulation], T]) -> list[T]:
        """``[fn(r) for r in self]``, the replicas' event loops interleaved."""
        return interleaved([lambda r=r: fn(r) for r in self._replicas])

    def _per_replica(self, name: str, value) -> list:
        if isinstance(value, str) or not isinstance(value, Sequence | np.ndarray):
            return [value] * len(self)
        if len(value) != len(self):
            raise ParameterError(f"{name} has {len(value)} values for {len(self)} replicas")
        return list(value)

    def run(self, until: float | Sequence[float]) -> Ensemble:
        """Run every replica to time ``until`` (one time for all, or one per replica)."""
        targets = self._per_replica("until", until)
        interleaved([lambda r=r, t=t: r.run(t) for r, t in zip(self, targets, strict=True)])
        return self

    def advance(self, dt: float | Sequence[float]) -> Ensemble:
        """Run every replica for a further time ``dt`` (one for all, or one per replica)."""
        steps = self._per_replica("dt", dt)
        interleaved([lambda r=r, d=d: r.advance(d) for r, d in zip(self, steps, strict=True)])
        return self

    def step(self, n: int) -> Ensemble:
        """Process the next ``n`` collisions of every replica."""
        interleaved([lambda r=r: r.step(n) for r in self])
        return self

    def sample(self, dt: float, n: int, **kwargs) -> list[Samples]:
        """:meth:`Simulation.sample` of every replica (same arguments for all)."""
        return self.map(lambda r: r.sample(dt, n, **kwargs))

    def record_events(self, n: int) -> list[EventLog]:
        """:meth:`Simulation.record_events` of every replica."""
        return self.map(lambda r: r.record_events(n))

    def save(self, paths: Sequence[str | os.PathLike]) -> list[Path]:
        """Checkpoint every replica (one path each; :meth:`Simulation.save`)."""
        if len(paths) != len(self):
            raise ParameterError(f"{len(paths)} paths for {len(self)} replicas")
        return [r.save(p) for r, p in zip(self, paths, strict=True)]

    @classmethod
    def load(cls, paths: Sequence[str | os.PathLike]) -> Ensemble:
        """The ensemble of the checkpoints ``paths`` (:meth:`Simulation.load`)."""
        return cls(Simulation.load(p) for p in paths)
