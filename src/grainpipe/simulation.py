"""The simulation state and its run / checkpoint API.

>>> from grainpipe import Params, Simulation
>>> sim = Simulation(Params(N=100, mu=0.55, nu=0.65, L=1.0, g=0.01, seed=1))
>>> sim.run(until=100.0).time
100.0
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Self

import numpy as np

from . import _interleave, _layout, _physics, _queue
from . import _kernel as K
from ._numba_cache import refresh as _refresh_kernel_cache
from .checkpoint import STATE_ARRAYS, read_checkpoint, write_checkpoint
from .errors import CollapseError, ParameterError, SimulationError
from .interrupt import check as _check_interrupt
from .params import Params, initial_state

__all__ = ["BYTES_PER_GRAIN", "EngineState", "EventLog", "Samples", "Simulation", "check_memory"]

#: memory of a simulation per grain (measured: 581 MB peak at 1e7 grains, 58 bytes a grain,
#: with the arrays of the initial condition), and a base for the interpreter and the kernel
BYTES_PER_GRAIN = 64
BASE_BYTES = 200e6


def check_memory(needed: float, what: str) -> None:
    """Refuse up front what would not fit in the memory available now (an out-of-memory
    kill halfway loses everything); a ParameterError naming the estimate."""
    from .files import _size, available_memory

    free = available_memory()
    if free is not None and needed > 0.9 * free:
        raise ParameterError(f"{what} needs about {_size(needed)} of memory; this machine "
                             f"has {_size(free)} available")

# numba's cache does not see changes to the modules the kernel inlines: check them all
_refresh_kernel_cache([K, _layout, _physics, _queue])


#: collisions per kernel call; between calls Python can react to Ctrl-C
_CHUNK = 1 << 22
_NO_LIMIT = np.int64(2**62)
_SNAPSHOT_CHUNK_BYTES = 1 << 21  # snapshot arrays per kernel call (17 bytes a grain)
_EMPTY_F = np.zeros(0)
_EMPTY_I = np.zeros(0, dtype=np.int64)


@dataclass(frozen=True)
class EventLog:
    """Collisions in the order processed.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Absolute collision times.
    pair : ndarray of int, shape (n,)
        Pair index ``j``: lower grain ``j`` collided with upper grain ``(j + 1) % N``.
    v_upper, v_lower : ndarray, shape (n,)
        Velocities of the upper (``a``) and lower (``b``) grain just before the collision.
    """

    time: np.ndarray
    pair: np.ndarray
    v_upper: np.ndarray
    v_lower: np.ndarray

    def __len__(self) -> int:
        return int(self.time.shape[0])


@dataclass(frozen=True)
class Samples:
    """Observations at equally spaced times (see :meth:`Simulation.iter_samples`).

    Attributes
    ----------
    time : ndarray, shape (n,)
        Sample times.
    momentum : ndarray, shape (n,)
        ``sum_i v_i`` (so ``v_av = momentum / N``).
    sum_v2 : ndarray, shape (n,)
        ``sum_i v_i**2`` (twice the kinetic energy, unit masses).
    events : ndarray of int, shape (n,)
        Collisions processed up to the sample time.
    window_count : ndarray of int, shape (n,)
        Grains in the window ``[lo, lo + length)`` (mod L).
    crossings : ndarray of int, shape (n,)
        ``sum_i floor((u_i - x0) / L)`` over unwrapped positions ``u_i``; its decrease is
        the net number of downward crossings of the cross-section ``x0``.
    positions, velocities : ndarray, shape (rows, N), or None
        Snapshots (positions wrapped into ``[0, L)``), if requested: one row per sample
        (``rows = n``), or with ``snapshot_every = e > 1`` one per sample of the
        sampling's ``0th, e-th, 2e-th ...`` (rows from sample ``snapshot_offset`` of the
        chunk on, every ``e``-th; :meth:`snapshot_rows` picks them).
    side : ndarray of int8, shape (rows, N), or None
        Side of each grain's last collision (-1 below, +1 above, 0 none), with snapshots.
    snapshot_every, snapshot_offset : int
        The snapshots' spacing in samples and the index in this chunk of the first sample
        with one.
    """

    time: np.ndarray
    momentum: np.ndarray
    sum_v2: np.ndarray
    events: np.ndarray
    window_count: np.ndarray
    crossings: np.ndarray
    positions: np.ndarray | None = None
    velocities: np.ndarray | None = None
    side: np.ndarray | None = None
    snapshot_every: int = 1
    snapshot_offset: int = 0

    #: the fields that are arrays, one entry (or snapshot row) per sample
    SERIES: ClassVar[tuple[str, ...]] = ("time", "momentum", "sum_v2", "events",
                                         "window_count", "crossings", "positions",
                                         "velocities", "side")

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def without_snapshots(self) -> Samples:
        """The scalar series only."""
        return Samples(self.time, self.momentum, self.sum_v2, self.events, self.window_count,
                       self.crossings)

    def snapshot_rows(self, stride: int, fed: int) -> tuple[slice, slice]:
        """``(samples, rows)``: the slices of this chunk's samples (``time[samples]``) and
        of its snapshot rows (``positions[rows]``) of the samples whose index, counted
        from a consumer's start, is a multiple of ``stride``, where the consumer had
        ``fed`` samples before this chunk and started with the sampling (the two slices
        select the same samples, in order).

        Raises
        ------
        ParameterError
            If ``stride`` is not a multiple of :attr:`snapshot_every` (some of those
            samples have no snapshot).
        """
        e = self.snapshot_every
        if stride % e:
            raise ParameterError(f"a stride of {stride} samples needs snapshots every "
                                 f"sample or every divisor of {stride}, not every {e}")
        first = (-fed) % stride
        return slice(first, None, stride), slice((first - self.snapshot_offset) // e, None,
                                                 stride // e)

    @classmethod
    def concatenate(cls, parts: list[Samples]) -> Samples:
        """Join consecutive chunks."""
        def cat(name):
            arrays = [getattr(p, name) for p in parts]
            return None if arrays[0] is None else np.concatenate(arrays)
        return cls(*(cat(f) for f in cls.SERIES), snapshot_every=parts[0].snapshot_every,
                   snapshot_offset=parts[0].snapshot_offset)


class EngineState:
    """What every simulation of the kernel's state arrays reports the same way (the
    periodic :class:`Simulation` and the closed pipe's
    :class:`~grainpipe.closed.ClosedPipe`): its parameters, clock, event counts and
    masses, read from ``_params``, ``fs``, ``ic`` and ``m``, and running to a time
    through the subclass's ``_advance``."""

    @property
    def params(self) -> Params:
        """The parameters this simulation was started with."""
        return self._params

    @property
    def N(self) -> int:
        return self._params.N

    @property
    def time(self) -> float:
        """Current simulated time."""
        fs = self.fs
        return float(fs[K.F_EPOCH_HI] + (fs[K.F_EPOCH_LO] + fs[K.F_TNOW]))

    @property
    def events(self) -> int:
        """Events processed so far: collisions (in the closed pipe also its bounces)."""
        return int(self.ic[K.I_EVENTS])

    @property
    def elastic_events(self) -> int:
        """Collisions made elastic by the TC model so far."""
        return int(self.ic[K.I_ELASTIC])

    @property
    def masses(self) -> np.ndarray:
        """The grains' masses, shape (N,) (ones for the paper's equal masses)."""
        return np.ones(self.N) if self.m.size == 0 else self.m.copy()

    def run(self, until: float) -> Self:
        """Process every event up to time ``until`` and stop there.

        Raises
        ------
        CollapseError
            If inelastic collapse is detected (state stays consistent, at the last collision).
        """
        until = _time("until", until)
        if until < self.time:
            raise ParameterError(
                f"until={until!r} is before the current time {self.time!r}; "
                "a simulation cannot run backwards")
        while True:
            status, _ = self._advance(until, _CHUNK)
            if status != K.REACHED_MAX_EVENTS:
                return self
            _check_interrupt()

    def advance(self, dt: float) -> Self:
        """Run for a further time ``dt >= 0``."""
        dt = _time("dt", dt)
        if dt < 0:
            raise ParameterError(f"dt must be >= 0, got {dt!r}")
        return self.run(self.time + dt)


class Simulation(EngineState):
    """Exact event-driven simulation of the paper's model.

    Parameters
    ----------
    params : Params
        Model parameters and initial condition.
    rebase_every : int, optional
        Collisions between moves of the time origin and position frame (keeps doubles
        small in long runs). Default ``max(4 N, 1024)``.
    collapse_block : int
        Collisions per block of the inelastic-collapse detector (default 10 000).
    collapse_ratio : float
        A block of ``collapse_block`` collisions that spans less than this fraction of the
        mean span of the earlier blocks raises :class:`~grainpipe.errors.CollapseError`
        (default 1e-6). In a collapse the spans shrink geometrically to zero, so any small
        ratio detects it within a few blocks; nothing physical changes the collision rate
        by such a factor.
    prefetch : int, optional
        Memory prefetching of the next event's data, a speed setting that changes no
        result: the number of bottom levels of the event queue to prefetch, 0 for none.
        Default (:func:`grainpipe._kernel.default_prefetch`): none below 2^17 = 131072
        grains, where the state sits in the caches and prefetching costs more than it saves
        (measured), else the queue levels of at least 8192 slots; from 800000 grains on it
        also prefetches a guess of the event two ahead
        (:func:`grainpipe._kernel.default_lookahead`).

    Notes
    -----
    Time, positions and velocities are those of the paper: ``x`` up, ``v < 0`` falling,
    grain 0 the lowest at the start, labels preserved (grains never pass each other).
    """

    def __init__(self, params: Params, *, rebase_every: int | None = None,
                 collapse_block: int = 10_000, collapse_ratio: float = 1e-6,
                 prefetch: int | None = None):
        if not isinstance(params, Params):
            raise ParameterError(f"Simulation needs a Params object, got {type(params).__name__}")
        if params.floor.closed:
            raise ParameterError(f"floor={params.floor.spec()!r} is a closed pipe: simulate it "
                                 "with grainpipe.ClosedPipe (Simulation is the periodic pipe)")
        self._params = params
        N = params.N
        check_memory(BYTES_PER_GRAIN * N + BASE_BYTES, f"a system of N = {N} grains")
        if rebase_every is None:
            rebase_every = max(4 * N, 1024)
        self._rebase_every = _positive_int("rebase_every", rebase_every)
        self._block = _positive_int("collapse_block", collapse_block)
        if not (isinstance(collapse_ratio, int | float) and 0 < collapse_ratio < 1):
            raise ParameterError(f"collapse_ratio must be in (0, 1), got {collapse_ratio!r}")
        self._ratio = float(collapse_ratio)
        self._prefetch = (K.default_prefetch(N) if prefetch is None
                          else _positive_int("prefetch", prefetch, allow_zero=True))
        x, v = initial_state(params)
        self.x = x
        self.v = v
        self.tc = np.zeros(N)
        self.tlast = np.full(N, -np.inf)
        self.side = np.zeros(N, dtype=np.int8)
        self.qt, self.qk, self.qo = K.empty_queue(N)
        self.fs = np.zeros(K.NF)
        self.ic = np.zeros(K.NI, dtype=np.int64)
        self.recent = np.full(K.RECENT, -1, dtype=np.int64)
        with np.errstate(over="ignore"):  # absurd velocities are reported when they matter
            self.fs[K.F_P] = np.sum(v)
            self.fs[K.F_S2] = np.sum(v * v)
        self._set_engine_arrays()
        p = params
        K.build_queue(self.x, self.v, self.tc, self.qt, self.qk, self.qo, N, p.L, p.g, p.d, 0.0,
                      *self._flight)

    @classmethod
    def from_state(cls, params: Params, positions, velocities, **options) -> Simulation:
        """A simulation of ``params`` started from a given state instead of the
        parameters' initial condition (warm starts: :mod:`grainpipe.warm`).

        Parameters
        ----------
        positions : array, shape (N,)
            Positions by grain label in one frame: non-decreasing, neighbours at least
            ``d`` apart, the highest at most ``L - d`` above the lowest (any whole number
            of pipe lengths may be added; it is removed).
        velocities : array, shape (N,)
        **options
            As for the constructor (``rebase_every``, ``prefetch``, ...).
        """
        x = np.array(positions, dtype=float)
        v = np.array(velocities, dtype=float)
        N, L, d = params.N, params.L, params.d
        if x.shape != (N,) or v.shape != (N,):
            raise ParameterError(f"a state of N={N} grains needs positions and velocities of "
                                 f"shape ({N},), got {x.shape} and {v.shape}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
            raise ParameterError("a state must be finite")
        gaps = np.diff(x)
        if np.any(gaps < d) or x[-1] - x[0] > L - d:
            raise ParameterError(f"a state's positions must increase by at least d={d!r} "
                                 f"within one pipe length L={L!r}")
        x -= L * math.floor(x[0] / L)
        sim = cls(params, **options)
        sim.x[:] = x
        sim.v[:] = v
        with np.errstate(over="ignore"):
            sim.fs[K.F_P] = np.sum(v)
            sim.fs[K.F_S2] = np.sum(v * v)
        K.build_queue(sim.x, sim.v, sim.tc, sim.qt, sim.qk, sim.qo, N, L, params.g, d, 0.0,
                      *sim._flight)
        return sim

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (by label, in one frame, the lowest in ``[0, L)``) and velocities now:
        what :meth:`from_state` takes."""
        x, v = self._state_now()
        return x - self._params.L * math.floor(x[0] / self._params.L), v

    def _set_engine_arrays(self) -> None:
        p = self._params
        self.pf = _layout.engine_floats(L=p.L, g=p.g, d=p.d, mu=p.mu, nu=p.nu, t_c=p.t_c_abs,
                                        collapse_ratio=self._ratio, gamma=p.gamma_abs,
                                        u_air=p.u_abs,
                                        mu_c=p.mu_law.kernel_parameter,
                                        nu_c=p.nu_law.kernel_parameter)
        m = p.masses.sample(p.seed, p.N)
        self.m = np.zeros(0) if m is None else np.ascontiguousarray(m, dtype=float)
        self._physics = K.variant(p.mu_law.code, p.nu_law.code, p.drag.gamma > 0,
                                  m is not None)
        # the physics and the drag's parameters, as the kernel's functions take them
        self._flight = (self._physics, p.gamma_abs, p.u_abs)
        self.pi = _layout.engine_ints(
            rebase_every=self._rebase_every, collapse_block=self._block,
            prefetch=self._prefetch,
            lookahead=self._prefetch > 0 and K.default_lookahead(p.N),
            tc_rule=_layout.TC_MU if p.tc_rule == "mu" else _layout.TC_ELASTIC)

    # ------------------------------------------------------------------ properties
    @property
    def next_collision_time(self) -> float:
        """Absolute time of the next collision; ``inf`` if no pair approaches (then none
        ever will: gravity is common to all grains)."""
        fs = self.fs
        t = float(self.qt[-1])
        return float(fs[K.F_EPOCH_HI] + (fs[K.F_EPOCH_LO] + t)) if math.isfinite(t) else t

    def _state_now(self) -> tuple[np.ndarray, np.ndarray]:
        xs = np.empty(self.N)
        vs = np.empty(self.N)
        K.state_at(self.x, self.v, self.tc, self._params.g, self.fs[K.F_TNOW], xs, vs,
                   *self._flight)
        return xs, vs

    @property
    def positions(self) -> np.ndarray:
        """Positions at the current time, wrapped into ``[0, L)``; shape (N,)."""
        L = self._params.L
        xs = np.mod(self._state_now()[0], L)
        xs[xs >= L] = 0.0
        return xs

    @property
    def unwrapped_positions(self) -> np.ndarray:
        """Positions at the current time without the periodic wrap; shape (N,).

        ``unwrapped_positions[i] - initial position`` is the displacement of grain ``i``.
        """
        return self._state_now()[0] - self.ic[K.I_SHIFTS] * self._params.L

    @property
    def mean_position(self) -> float:
        """Mean unwrapped position (centre of mass) at the current time."""
        return float(np.mean(self._state_now()[0]) - self.ic[K.I_SHIFTS] * self._params.L)

    @property
    def velocities(self) -> np.ndarray:
        """Velocities at the current time; shape (N,)."""
        return self._state_now()[1]

    @property
    def momentum(self) -> float:
        """Total momentum ``sum_i m_i v_i`` at the current time (unit masses: ``sum_i
        v_i``)."""
        v = self._state_now()[1]
        return float(np.sum(v if self.m.size == 0 else self.m * v))

    def window_count(self, lo: float, length: float) -> int:
        """Grains with wrapped position in ``[lo, lo + length)`` (mod L) now; O(log N)."""
        p = self._params
        length = _time("window length", length)
        if not 0 < length <= p.L:
            raise ParameterError(f"window length must be in (0, L={p.L!r}], got {length!r}")
        return int(K.window_count(self.fs[K.F_TNOW], self.x, self.v, self.tc, p.g, p.L,
                                  _time("window start", lo) % p.L, length, *self._flight))

    def crossings(self, x0: float = 0.0) -> int:
        """``sum_i floor((u_i - x0) / L)`` over the unwrapped positions now; O(log N).

        Its decrease between two times is the net number of downward crossings of the
        cross-section at ``x0``.
        """
        p = self._params
        return int(K.crossing_count(self.fs[K.F_TNOW], self.x, self.v, self.tc, p.g, p.L,
                                    _time("cross_section", x0) % p.L, self.ic[K.I_SHIFTS],
                                    *self._flight))

    @property
    def momentum_loss(self) -> float:
        """``sum over collisions of (1 - nu)(m_a v_a + m_b v_b)`` (pre-collision
        velocities; unit masses for the paper's model).

        With it the momentum identity reads
        ``P(t) - P(0) = -M g t - momentum_loss`` (``M = sum_i m_i``; exactly, up to
        round-off; without air drag).
        """
        return float(self.fs[K.F_MLOSS_HI] + self.fs[K.F_MLOSS_LO])

    # ------------------------------------------------------------------ running
    @property
    def _state(self) -> tuple:
        """The kernel's state arguments, in its order."""
        return (self.x, self.v, self.tc, self.tlast, self.side, self.qt, self.qk, self.qo,
                self.fs, self.ic, self.recent, self.pf, self.pi)

    def _advance(self, t_until: float, max_events: int, log: tuple | None = None):
        if log is None:
            log = (_EMPTY_F, _EMPTY_I, _EMPTY_F, _EMPTY_F)
        status, n = K.advance(*self._state, float(t_until), np.int64(max_events), *log,
                              physics=self._physics, masses=self.m,
                              runner=_interleave.current())
        self._check(status, n)
        return status, n

    def _check(self, status: int, n: int) -> None:
        """Raise on collapse or on a state that left the double range."""
        if status == K.COLLAPSE:
            self._raise_collapse()
        if n > 0:
            k = int(self.recent[(self.ic[K.I_RECENT] - 1) % K.RECENT])
            a = (k + 1) % self.N
            values = (self.time, self.x[k], self.x[a], self.v[k], self.v[a])
            if not all(math.isfinite(z) for z in values):
                raise SimulationError(
                    f"the simulation left the double-precision range after {self.events} "
                    f"collisions (time {self.time:g}, grains {k} and {a}): positions, "
                    "velocities or times overflowed; check the initial velocities and g")

    def _raise_collapse(self):
        pairs = [int(k) for k in self.recent if k >= 0]
        grains = sorted({g for k in pairs for g in (k, (k + 1) % self.N)})
        nb = max(int(self.ic[K.I_BLOCKS]), 1)
        span = self.time - float(self.fs[K.F_BLOCK_T0])
        p = self._params
        raise CollapseError(self.time, self.events, tuple(grains), span,
                            float(self.fs[K.F_SPAN_SUM]) / nb, self._block, p.t_c, p.time_unit)

    def step(self, n: int = 1) -> Simulation:
        """Process the next ``n`` collisions; the time becomes that of the last one.

        Stops early if no collision will ever happen again.
        """
        n = _positive_int("n", n, allow_zero=True)
        while n > 0:
            status, done = self._advance(np.inf, min(n, _CHUNK))
            n -= done
            if status == K.NO_MORE_EVENTS:
                break
            _check_interrupt()
        return self

    def record_events(self, n: int) -> EventLog:
        """Process the next ``n`` collisions and return them as an :class:`EventLog`."""
        n = _positive_int("n", n, allow_zero=True)
        log = (np.empty(n), np.empty(n, dtype=np.int64), np.empty(n), np.empty(n))
        done = 0
        while done < n:
            view = tuple(a[done:] for a in log)
            status, k = self._advance(np.inf, min(n - done, _CHUNK), view)
            done += k
            if status == K.NO_MORE_EVENTS:
                break
        return EventLog(*(a[:done] for a in log))

    def iter_samples(self, dt: float, n: int, *, window: tuple[float, float] | None = None,
                     cross_section: float = 0.0, snapshots: bool = False,
                     histogram: np.ndarray | None = None,
                     histogram_range: tuple[float, float] = (0.0, 1.0),
                     chunk: int | None = None, origin: tuple[float, int] | None = None,
                     snapshot_every: int = 1):
        """Run through ``n`` sample times ``t0 + dt, t0 + 2 dt, ...`` (``t0`` = current time),
        yielding :class:`Samples` in chunks of at most ``chunk``.

        Observing changes nothing in the dynamics: the collisions are those of an
        unobserved run. Without snapshots and histogram the cost per sample is O(log N).

        Parameters
        ----------
        dt : float
            Sampling interval (> 0).
        n : int
            Number of samples.
        window : (lo, length), optional
            Window for the grain count; default ``(0, L / 10)`` (the paper's Fig. 4).
        cross_section : float
            Position ``x0`` of the cross-section whose crossings are counted.
        snapshots : bool
            Also record positions, velocities and last-collision sides of all grains.
        histogram : int64 array, shape (3, nbins), optional
            Velocity counts to add to, over ``histogram_range``: all grains, grains whose
            last collision was with the grain below, with the grain above.
        chunk : int, optional
            Samples per kernel call (memory per chunk, responsiveness to Ctrl-C). Default,
            from measurements: with snapshots as many as fill about 2 MiB, at most 4096
            (an atlas window with waves and the density field took 0.75x, 0.76x and 0.63x
            the time of 512 KiB chunks at N = 100, 4000 and 16000: the consumers' work per
            chunk dominated, and at N = 16000 such a chunk held one sample; 8 MiB was no
            faster); without, 16384 for N <= 1000 (the per-chunk Python work of a consumer
            was 10 % of the run at N = 100 with chunks of 4096) and 4096 above (progress
            and Ctrl-C stay responsive at large N).
        origin : (t0, k), optional
            Go on with a sampling that started at ``t0`` and has yielded ``k`` of its
            ``n`` samples (the simulation at its ``k``-th sample time, e.g. loaded from a
            checkpoint saved there): the samples ``k + 1 ... n``, at bitwise the times
            the uninterrupted sampling would have used.
        snapshot_every : int
            With snapshots, take one at the sampling's first sample and every
            ``snapshot_every``-th after it only (:attr:`Samples.snapshot_every`; the
            other observations stay at every sample): for consumers that use every
            k-th snapshot (a measurement window's waves and density field), a snapshot
            costs O(N) and the rest of a sample O(log N). Chunks then hold as many
            samples as their snapshots fill ``chunk``'s bytes.
        """
        p = self._params
        dt = _time("dt", dt)
        if not dt > 0:
            raise ParameterError(f"sampling interval dt must be > 0, got {dt!r}")
        n = _positive_int("n", n, allow_zero=True)
        lo, length = (0.0, p.L / 10) if window is None else window
        lo, length = _time("window start", lo), _time("window length", length)
        if not 0 < length <= p.L:
            raise ParameterError(f"window length must be in (0, L={p.L!r}], got {length!r}")
        lo %= p.L
        x0 = _time("cross_section", cross_section) % p.L
        if histogram is None:
            hist = np.zeros((3, 0), dtype=np.int64)
            h_lo = h_hi = 0.0
        else:
            hist = histogram
            if hist.ndim != 2 or hist.shape[0] != 3 or hist.dtype != np.int64:
                raise ParameterError("histogram must be an int64 array of shape (3, nbins)")
            h_lo, h_hi = (float(histogram_range[0]), float(histogram_range[1]))
            if not h_hi > h_lo:
                raise ParameterError(f"histogram range must be increasing, got "
                                     f"{histogram_range!r}")
        t0, done = self.time, 0
        if origin is not None:
            t0, done = _time("origin time", origin[0]), int(origin[1])
            if not 0 <= done <= n:
                raise ParameterError(f"origin's sample count must be in [0, n={n}], got "
                                     f"{done}")
        every = _positive_int("snapshot_every", snapshot_every)
        N = self.N
        if chunk is None:
            if snapshots:
                chunk = every * max(1, min(4096, _SNAPSHOT_CHUNK_BYTES // (17 * N)))
            else:
                chunk = 1 << 14 if N <= 1000 else 4096
        chunk = _positive_int("chunk", chunk)

        def rows_in(j0, m):  # samples j0 ... j0 + m - 1 (from 0) with a snapshot
            return K.snapshot_rows_before.py_func(j0 + 1, m, every, 1 % every) \
                if snapshots else 0

        while done < n:
            m = min(chunk, n - done)
            out = (np.empty(m), np.empty(m), np.empty(m), np.empty(m, dtype=np.int64),
                   np.empty(m, dtype=np.int64), np.empty(m, dtype=np.int64))
            rows = rows_in(done, m)
            snap = (np.empty((rows, N)), np.empty((rows, N)),
                    np.empty((rows, N), dtype=np.int8))
            # the kernel counts samples from 1 (k0 = done + 1): index j + 1, phase 1
            status, k = K.sample(*self._state, t0, dt, done + 1, m, lo, length, x0, *out, *snap,
                                 hist, h_lo, h_hi, physics=self._physics, masses=self.m,
                                 runner=_interleave.current(), snap_every=every,
                                 snap_phase=1 % every)
            self._check(status, k)  # with a finite target only a collapse stops early
            taken = rows_in(done, k)
            offset = (-done) % every
            done += k
            parts = [a[:k] for a in out] + ([a[:taken] for a in snap] if snapshots
                                            else [None] * 3)
            yield Samples(*parts, snapshot_every=every if snapshots else 1,
                          snapshot_offset=offset if snapshots else 0)
            _check_interrupt()

    def sample(self, dt: float, n: int, **kwargs) -> Samples:
        """All of :meth:`iter_samples` at once, as one :class:`Samples` (refused up front
        when its snapshots would not fit in memory: use :meth:`iter_samples`)."""
        if kwargs.get("snapshots") and isinstance(n, int):
            check_memory(n * self.N * 17.0, f"{n} snapshots of {self.N} grains in memory")
        parts = list(self.iter_samples(dt, n, **kwargs))
        if not parts:
            empty_i = np.empty(0, dtype=np.int64)
            return Samples(np.empty(0), np.empty(0), np.empty(0), empty_i, empty_i, empty_i)
        return Samples.concatenate(parts)

    # ------------------------------------------------------------------ checkpoints
    def save(self, path: str | os.PathLike) -> Path:
        """Write an exact checkpoint to ``path`` (atomically: temp file + rename; the
        format is :mod:`grainpipe.checkpoint`'s).

        A simulation loaded from it produces bitwise the same future collisions as this one.
        """
        arrays = {name: getattr(self, name) for name in STATE_ARRAYS}
        arrays["qleaf"] = self.qt[:self.N]
        engine = {"rebase_every": self._rebase_every, "collapse_block": self._block,
                  "collapse_ratio": self._ratio}
        return write_checkpoint(path, self._params, engine, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Simulation:
        """Read a checkpoint written by :meth:`save` (any format version up to this
        grainpipe's; older ones continue as their version continued them).

        Raises
        ------
        CheckpointError
            If the file is missing, damaged, not a grainpipe checkpoint, or of a newer format.
        """
        params, engine, arrays = read_checkpoint(path)
        sim = cls.__new__(cls)
        sim._params = params
        sim._rebase_every = engine["rebase_every"]
        sim._block = engine["collapse_block"]
        sim._ratio = engine["collapse_ratio"]
        sim._prefetch = K.default_prefetch(params.N)
        sim._set_engine_arrays()
        for name in STATE_ARRAYS:
            setattr(sim, name, arrays[name])
        N = params.N
        sim.qt, sim.qk, sim.qo = K.empty_queue(N)
        sim.qt[:N] = arrays["qleaf"]
        K.build_from_leaves(sim.qt, sim.qk, sim.qo, N)
        return sim


def _time(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ParameterError(f"{name} must be a number, got {value!r}")
    t = float(value)
    if not math.isfinite(t):
        raise ParameterError(f"{name} must be finite, got {t!r}")
    return t


def _positive_int(name: str, value, allow_zero: bool = False) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ParameterError(f"{name} must be an integer, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        raise ParameterError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {value}")
    return int(value)
