"""The closed pipe: a floor at ``x = 0`` instead of the periodic wrap (sedimentation).

>>> from grainpipe import ClosedPipe, Params
>>> pipe = ClosedPipe(Params(N=50, mu=0.5, nu=0.9, rho=100.0, floor=0.8))
>>> t = pipe.settle(t_max=1e4)
>>> pipe.settled, pipe.n_rest, pipe.kinetic_energy
(True, 50, 0.0)

Grains fall onto the floor, bounce (restitution :attr:`Params.floor`), collide with each
other by the paper's rule (or its laws and masses) and settle into a column at rest. A
grain comes to rest on the floor, or on the resting column, when its next bounce would
last less than the TC duration ``t_c`` (the kernel's docstring, :mod:`grainpipe._closed`,
has the rules). The paper's observables of a steady flow (flow rate, density waves) need
the periodic pipe; this one reports the energies, the column and the settling time.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from . import _closed as C
from . import _kernel as K
from . import _layout
from .checkpoint import read_checkpoint, write_checkpoint
from .errors import CollapseError, ParameterError, SimulationError
from .interrupt import check as _check_interrupt
from .params import Params, initial_state
from .schema import check_real
from .simulation import (
    BASE_BYTES,
    BYTES_PER_GRAIN,
    EngineState,
    EventLog,
    _positive_int,
    _time,
    check_memory,
)

__all__ = ["DEFAULT_REST_HEIGHT", "ClosedPipe"]

_CHUNK = 1 << 22
#: default height (natural units 1 / rho) below which a bounce is a rest
DEFAULT_REST_HEIGHT = 1e-6
_EMPTY_F = np.zeros(0)
_EMPTY_I = np.zeros(0, dtype=np.int64)
class ClosedPipe(EngineState):
    """Exact event-driven simulation of grains above a floor (a closed pipe).

    Parameters
    ----------
    params : Params
        Model parameters with a floor (``Params(floor=E)`` or a law); the initial
        condition is that of the periodic pipe (positions in ``[0, L)``, all above the
        floor). Air drag, laws and masses as in the periodic pipe.
    rest_height : float
        A grain bouncing on the floor or the column comes to rest when it would rise less
        than this, in natural length units ``1 / rho`` (the mean spacing); default 1e-6.
        Also at rest: a grain whose bounce comes within ``t_c`` of its previous event (a
        lasting contact). 0 leaves only the contact rule.
    rebase_every, collapse_block, collapse_ratio
        As for :class:`~grainpipe.simulation.Simulation` (the collapse detector stays on:
        it catches the collapse of the exact model, ``t_c = 0``, in the air).

    Notes
    -----
    Units as everywhere: ``x`` up from the floor, ``v < 0`` falling. Energies are
    ``sum m v**2 / 2`` and ``sum m g x`` with unit masses unless ``params.masses`` says
    otherwise.
    """

    def __init__(self, params: Params, *, rest_height: float = DEFAULT_REST_HEIGHT,
                 rebase_every: int | None = None, collapse_block: int = 10_000,
                 collapse_ratio: float = 1e-6):
        if not isinstance(params, Params):
            raise ParameterError(f"ClosedPipe needs a Params object, got "
                                 f"{type(params).__name__}")
        if not params.floor.closed:
            raise ParameterError("ClosedPipe needs a floor (Params(floor=E)); the periodic "
                                 "pipe is grainpipe.Simulation")
        self._params = params
        N = params.N
        check_memory(BYTES_PER_GRAIN * N + BASE_BYTES, f"a system of N = {N} grains")
        self._rebase_every = _positive_int(
            "rebase_every", max(4 * N, 1024) if rebase_every is None else rebase_every)
        self._block = _positive_int("collapse_block", collapse_block)
        if not (isinstance(collapse_ratio, int | float) and 0 < collapse_ratio < 1):
            raise ParameterError(f"collapse_ratio must be in (0, 1), got {collapse_ratio!r}")
        self._ratio = float(collapse_ratio)
        self._rest_height = check_real("rest_height", rest_height, low=0.0)
        if self._rest_height == 0 and params.t_c == 0:
            raise ParameterError("rest_height=0 with t_c=0 leaves no rule by which a bouncing "
                                 "grain comes to rest (it would bounce infinitely often); "
                                 "give rest_height > 0 or t_c > 0")
        self.x, self.v = initial_state(params)
        self.tc = np.zeros(N)
        self.tlast = np.full(N, -np.inf)
        self.fs = np.zeros(K.NF)
        self.ic = np.zeros(K.NI, dtype=np.int64)
        self.cl = np.zeros(C.NCL, dtype=np.int64)
        self.recent = np.full(K.RECENT, -1, dtype=np.int64)
        self._set_engine_arrays()
        self._rebuild_queue()

    def _set_engine_arrays(self) -> None:
        p = self._params
        self.pf = _layout.engine_floats(L=p.L, g=p.g, d=p.d, mu=p.mu, nu=p.nu, t_c=p.t_c_abs,
                                        collapse_ratio=self._ratio, gamma=p.gamma_abs,
                                        u_air=p.u_abs,
                                        mu_c=p.mu_law.kernel_parameter,
                                        nu_c=p.nu_law.kernel_parameter)
        self.pi = _layout.engine_ints(
            rebase_every=self._rebase_every, collapse_block=self._block, prefetch=0,
            lookahead=0, tc_rule=_layout.TC_MU if p.tc_rule == "mu" else _layout.TC_ELASTIC)
        floor = p.floor
        self.ff = np.array([floor.e, floor.law.kernel_parameter,
                            2.0 * p.g * self._rest_height / p.rho])
        m = p.masses.sample(p.seed, p.N)
        self.m = np.zeros(0) if m is None else np.ascontiguousarray(m, dtype=float)
        self._physics = K.variant(p.mu_law.code, p.nu_law.code, p.drag.gamma > 0,
                                  m is not None)
        self._floor_law = floor.law.code
        self._flight = (self._physics, p.gamma_abs, p.u_abs)

    def _rebuild_queue(self) -> None:
        p = self._params
        self.qt, self.qk, self.qo = K.empty_queue(p.N)
        C.build_queue(self.x, self.v, self.tc, self.qt, self.qk, self.qo, self.cl, p.g, p.d,
                      self.fs[K.F_TNOW], *self._flight)

    # ------------------------------------------------------------------ properties
    @property
    def bounces(self) -> int:
        """Bounces on the floor or on the resting column so far."""
        return int(self.cl[C.C_BOUNCES])

    @property
    def collisions(self) -> int:
        """Collisions of two flying grains so far."""
        return self.events - self.bounces

    @property
    def rest_height(self) -> float:
        """The rest height in natural length units ``1 / rho``."""
        return self._rest_height

    @property
    def n_rest(self) -> int:
        """Grains at rest (the lowest ``n_rest``, a column on the floor)."""
        return int(self.cl[C.C_REST])

    @property
    def rest_times(self) -> np.ndarray:
        """The times at which the grains at rest came to rest, by label (the lowest
        first, so non-decreasing); shape (n_rest,)."""
        epoch = self.fs[K.F_EPOCH_HI] + self.fs[K.F_EPOCH_LO]
        return self.tlast[:self.n_rest] + epoch  # (a resting grain's last event)

    @property
    def settled(self) -> bool:
        """Whether every grain is at rest (then nothing ever moves again)."""
        return self.n_rest == self.N

    def _state_now(self) -> tuple[np.ndarray, np.ndarray]:
        xs = np.empty(self.N)
        vs = np.empty(self.N)
        C.closed_state_at(self.x, self.v, self.tc, self.n_rest, self._params.g,
                          self.fs[K.F_TNOW], xs, vs, *self._flight)
        return xs, vs

    @property
    def positions(self) -> np.ndarray:
        """Heights above the floor now, by label; shape (N,)."""
        return self._state_now()[0]

    @property
    def velocities(self) -> np.ndarray:
        """Velocities now; shape (N,)."""
        return self._state_now()[1]

    @property
    def kinetic_energy(self) -> float:
        """``sum_i m_i v_i**2 / 2`` now."""
        v = self._state_now()[1]
        return float(0.5 * np.sum(self.masses * v * v))

    @property
    def potential_energy(self) -> float:
        """``sum_i m_i g x_i`` now (0 at the floor)."""
        return float(self._params.g * np.sum(self.masses * self._state_now()[0]))

    @property
    def energy(self) -> float:
        """Kinetic plus potential energy now (it only decreases, except through the TC
        model's elastic collisions, which keep it, and air pushed up the pipe, u > 0)."""
        xs, vs = self._state_now()
        m = self.masses
        return float(np.sum(m * (0.5 * vs * vs + self._params.g * xs)))

    # ------------------------------------------------------------------ running
    def _advance(self, t_until: float, max_events: int, log: tuple | None = None):
        if log is None:
            log = (_EMPTY_F, _EMPTY_I, _EMPTY_F, _EMPTY_F)
        args = (self.x, self.v, self.tc, self.tlast, self.qt, self.qk, self.qo, self.fs,
                self.ic, self.cl, self.recent, self.pf, self.pi, self.ff, float(t_until),
                np.int64(max_events), *log, self.m)
        status, n = K.call_literal(C.closed_loop, args, self._physics, self._floor_law)
        if status == K.COLLAPSE:
            self._raise_collapse()
        if n > 0 and not (math.isfinite(self.time) and np.all(np.isfinite(self.v))):
            raise SimulationError(f"the simulation left the double-precision range after "
                                  f"{self.events} events (time {self.time:g})")
        return status, n

    def _raise_collapse(self):
        N = self.N  # the kernel's ring: pair k of grains k, k + 1; N + i a bounce of i
        grains = sorted({g for k in self.recent if k >= 0
                         for g in ((k - N,) if k >= N else (k, k + 1))})
        nb = max(int(self.ic[K.I_BLOCKS]), 1)
        p = self._params
        raise CollapseError(self.time, self.events, tuple(int(g) for g in grains),
                            self.time - float(self.fs[K.F_BLOCK_T0]),
                            float(self.fs[K.F_SPAN_SUM]) / nb, self._block, p.t_c,
                            p.time_unit)

    def settle(self, t_max: float, *, chunk: int | None = None) -> float | None:
        """Run until every grain is at rest, or until time ``t_max``.

        Returns the time at which the last grain came to rest (``None`` if they had not
        by ``t_max``; the simulation is then at ``t_max``).
        """
        t_max = _time("t_max", t_max)
        while not self.settled and self.time < t_max:
            self._advance(t_max, _CHUNK if chunk is None else int(chunk))
            _check_interrupt()
        return self.settle_time

    @property
    def settle_time(self) -> float | None:
        """The time at which the last grain came to rest (``None`` while any flies)."""
        return float(self.fs[K.F_SETTLED]) if self.settled else None

    def record_events(self, n: int) -> EventLog:
        """Process the next ``n`` events and return them as an
        :class:`~grainpipe.simulation.EventLog`: a collision of grains ``k`` and ``k + 1``
        as pair ``k`` with the upper and lower grain's velocities before it, a bounce of
        grain ``i`` as pair ``-(i + 1)`` with its velocity before and after."""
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

    def sample(self, dt: float, n: int) -> dict[str, np.ndarray]:
        """Observe at ``n`` times ``t0 + dt, t0 + 2 dt, ...`` (``t0`` the current time).

        Returns arrays of shape (n,): ``time``, ``kinetic`` and ``potential`` energy,
        ``n_rest`` (grains at rest), ``top`` (height of the highest grain) and ``events``.
        """
        dt = _time("dt", dt)
        if dt <= 0:
            raise ParameterError(f"dt must be > 0, got {dt!r}")
        n = _positive_int("n", n, allow_zero=True)
        out = {k: np.empty(n) for k in ("time", "kinetic", "potential", "top")}
        out["n_rest"] = np.empty(n, dtype=np.int64)
        out["events"] = np.empty(n, dtype=np.int64)
        t0 = self.time
        m = self.masses
        g = self._params.g
        for k in range(n):
            self.run(t0 + (k + 1) * dt)
            xs, vs = self._state_now()
            out["time"][k] = self.time
            out["kinetic"][k] = 0.5 * np.sum(m * vs * vs)
            out["potential"][k] = g * np.sum(m * xs)
            out["top"][k] = xs[-1]
            out["n_rest"][k] = self.n_rest
            out["events"][k] = self.events
        return out

    # ------------------------------------------------------------------ checkpoints
    def save(self, path: str | os.PathLike) -> Path:
        """Write an exact checkpoint (the format of :mod:`grainpipe.checkpoint`, with the
        closed pipe's ``cl``); :meth:`load` continues it bitwise."""
        arrays = {"x": self.x, "v": self.v, "tc": self.tc, "tlast": self.tlast,
                  "side": np.zeros(self.N, dtype=np.int8), "fs": self.fs, "ic": self.ic,
                  "recent": self.recent, "qleaf": self.qt[:self.N], "cl": self.cl}
        engine = {"rebase_every": self._rebase_every, "collapse_block": self._block,
                  "collapse_ratio": self._ratio, "rest_height": self._rest_height}
        return write_checkpoint(path, self._params, engine, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> ClosedPipe:
        """Read a checkpoint written by :meth:`save`."""
        params, engine, arrays = read_checkpoint(path)
        if not params.floor.closed or "cl" not in arrays:
            raise ParameterError(f"{str(path)!r} is a checkpoint of the periodic pipe: "
                                 "load it with Simulation.load")
        pipe = cls.__new__(cls)
        pipe._params = params
        pipe._rebase_every = engine["rebase_every"]
        pipe._block = engine["collapse_block"]
        pipe._ratio = engine["collapse_ratio"]
        pipe._rest_height = engine["rest_height"]
        pipe._set_engine_arrays()
        for name in ("x", "v", "tc", "tlast", "fs", "ic", "recent", "cl"):
            setattr(pipe, name, arrays[name])
        N = params.N
        pipe.qt, pipe.qk, pipe.qo = K.empty_queue(N)
        pipe.qt[:N] = arrays["qleaf"]
        K.build_from_leaves(pipe.qt, pipe.qk, pipe.qo, N)
        return pipe
