"""Density waves: detection in snapshots, tracking through time, N_w and wave velocities.

Definition (reasoning in ``docs/waves.md``). A *cluster* in a snapshot is a maximal run of
at least ``min_size`` consecutive grains whose locally averaged gaps (the mean of
``window`` consecutive surface gaps) are below ``gap_factor`` times the mean free gap
``(L - N d) / N``. Clusters in consecutive snapshots
are linked when they share at least half of the smaller one's grains (grains never pass
each other, so a cluster's members are a contiguous range of labels, and a wave sampled
often enough keeps most of its members from one snapshot to the next); when clusters split
or merge, the link with most shared grains continues the track, and a track may stay
undetected for ``memory`` before it ends. A *density wave* is a track that

* lives at least ``min_lifetime`` (default 10 natural time units ``1/sqrt(rho g)``), and
* is traversed: at least ``min_turnover`` times its mean size in grains left it at the
  bottom while it lived (grains enter from above, cross, and leave below), and
* lives in a cold flow: the cold ratio of the state (the neighbours' relative speed over
  the spread of all velocities, :class:`grainpipe.density.ColdFlow`, measured on the same
  snapshots) is below ``cold_level`` (default :func:`grainpipe.density.cold_level` of
  mu: 0.19, and ``1.3 mu`` but at least 0.038 where mu < 0.147).

Chance clusters of a gas dissolve within a few collision times and are not traversed; a
rigid block falling as one is not traversed either. Some clusters of a gas do live long
and are traversed (below the diagonal nu < mu, where the order parameters of the density
and of the velocities say gas: docs/atlas.md): the last condition excludes them, and the
regime is that of the cold ratio. The number of waves at a time is the
number of wave tracks alive then, and ``N_w = N / <number of waves>`` (the paper's
definition; infinite when no wave exists).
"""

from __future__ import annotations

import math

import numpy as np

from .density import COLD_MU_MIN, ColdFlow, cold_level, cold_regime
from .errors import ParameterError
from .simulation import Simulation
from .stats import mean_with_error

__all__ = ["WaveAnalysis", "WaveTracker", "find_clusters"]


def find_clusters(x: np.ndarray, L: float, threshold: float, min_size: int, d: float = 0.0,
                  window: int = 5):
    """Clusters of one snapshot.

    A pair of neighbours is *dense* when the mean of the ``window`` surface gaps centred on
    it is below ``threshold``; a cluster is a maximal run of dense pairs, grown at each end
    over raw gaps below ``threshold`` (at most ``window // 2`` pairs, and never more than
    half-way to the next cluster: the running mean erodes the edges of a tight cluster),
    whose dense core joins at least ``min_size`` grains. Averaging over a few gaps makes the
    test robust to the alternating gaps inside a wave (grains there travel in loose pairs) and to
    single wide gaps.

    Parameters
    ----------
    x : ndarray, shape (N,)
        Wrapped positions, indexed by grain label (labels are in cyclic order).
    L : float
        Pipe length.
    threshold : float
        Largest mean surface gap inside a cluster.
    min_size : int
        Fewest grains in a cluster.
    d : float
        Grain diameter.
    window : int
        Odd number of gaps averaged (1: no averaging).

    Returns
    -------
    start : ndarray of int
        Label of the lowest grain of each cluster, increasing.
    size : ndarray of int
        Grains in each cluster (the cluster is labels ``start .. start + size - 1`` mod N).
    centre : ndarray
        Mean position of the members, wrapped into ``[0, L)``.
    """
    N = x.shape[0]
    gaps = (np.roll(x, -1) - x) % L - d  # surface gap above grain i
    h = min(window // 2, (N - 1) // 2)
    if h > 0:
        ext = np.concatenate((gaps[N - h:], gaps, gaps[:h]))
        c = np.concatenate(([0.0], np.cumsum(ext)))
        local = (c[2 * h + 1:] - c[:-2 * h - 1]) / (2 * h + 1)
    else:
        local = gaps
    small = local < threshold
    empty = np.zeros(0, dtype=np.int64)
    if not small.any():
        return empty, empty, np.zeros(0)
    if small.all():  # the whole ring is dense: one cluster
        return np.array([0]), np.array([N]), np.array([float(np.mean(x))])
    k = int(np.argmin(small))  # a wide gap: start the scan just above it
    rolled = np.roll(small, -(k + 1))
    raw = np.roll(gaps, -(k + 1))
    edges = np.diff(np.concatenate(([0], rolled.astype(np.int8), [0])))
    run_start = np.flatnonzero(edges == 1)  # first dense pair, in rolled gap indices
    run_end = np.flatnonzero(edges == -1)  # one past the last dense pair
    # the running mean erodes up to h pairs at each edge of a tight cluster: grow each run
    # back over raw gaps below the threshold, by at most h pairs and half the stretch of
    # sparse pairs that separates it from its neighbour
    core = run_end - run_start + 1  # grains joined by the dense pairs
    before = run_start - np.concatenate(([run_end[-1] - N], run_end[:-1]))
    after = np.concatenate((run_start[1:], [run_start[0] + N])) - run_end
    for r in range(run_start.size):
        for _ in range(min(h, before[r] // 2)):
            if raw[(run_start[r] - 1) % N] < threshold:
                run_start[r] -= 1
            else:
                break
        for _ in range(min(h, after[r] // 2)):
            if raw[run_end[r] % N] < threshold:
                run_end[r] += 1
            else:
                break
    sizes = run_end - run_start + 1  # a run of m pairs joins m + 1 grains
    keep = core >= min_size
    start = (run_start[keep] + k + 1) % N
    size = sizes[keep]
    order = np.argsort(start)
    start, size = start[order].astype(np.int64), size[order].astype(np.int64)
    # unwrapped positions along the labels, twice round, and their prefix sums
    u = x[0] + np.concatenate(([0.0], np.cumsum(gaps + d)))[:N]
    u2 = np.concatenate((u, u + L))
    cu = np.concatenate(([0.0], np.cumsum(u2)))
    centre = ((cu[start + size] - cu[start]) / size) % L
    return start, size, centre


class WaveTracker:
    """Streaming wave tracking; feed snapshots in time order with :meth:`update`.

    Parameters
    ----------
    N, L, d : model size
    rho : float
        Number density (sets the mean free gap).
    gap_factor : float
        Cluster threshold on the locally averaged gap, in units of the mean free gap
        (default 0.5: at least twice the mean density).
    min_size : int
        Fewest grains in a cluster (default 5).
    min_lifetime : float
        Shortest lifetime of a wave (time units).
    min_turnover : float
        Fewest grains, in units of the wave's mean size, that must leave a wave at its
        bottom during its life (default 1).
    window : int
        Gaps averaged for the local density (odd, default 5).
    memory : float
        How long a track may go undetected and still be continued (time units).

    Attributes
    ----------
    in_cold_flow : bool
        Whether the flow is cold (set by :class:`WaveAnalysis` from the velocities;
        True by default): no track of a hot flow is a wave.
    """

    in_cold_flow: bool = True

    def __init__(self, N: int, L: float, d: float, *, min_lifetime: float,
                 gap_factor: float = 0.5, min_size: int = 5, min_turnover: float = 1.0,
                 window: int = 5, memory: float = 0.0):
        for name, value, ok in (("gap_factor", gap_factor, 0 < gap_factor < 1),
                                ("min_lifetime", min_lifetime, min_lifetime >= 0),
                                ("min_turnover", min_turnover, min_turnover >= 0),
                                ("memory", memory, memory >= 0)):
            if not (isinstance(value, int | float) and math.isfinite(value) and ok):
                raise ParameterError(f"{name}={value!r} is out of range")
        if not isinstance(min_size, int) or min_size < 2:
            raise ParameterError(f"min_size must be an integer >= 2, got {min_size!r}")
        if not isinstance(window, int) or window < 1 or window % 2 == 0:
            raise ParameterError(f"window must be an odd integer >= 1, got {window!r}")
        self.window = window
        self.N, self.L, self.d = N, L, d
        self.threshold = gap_factor * (L - N * d) / N
        self.gap_factor, self.min_size = gap_factor, min_size
        self.min_lifetime, self.min_turnover = float(min_lifetime), float(min_turnover)
        self.memory = float(memory)
        self.times: list[float] = []
        self._ist = np.zeros(3, dtype=np.int64)  # active tracks, tracks, snapshots
        self._fst = np.array([math.inf, math.nan])  # smallest interval, last time
        self._cap = 0
        self._grow(256)
        self._work: tuple[np.ndarray, ...] | None = None  # clusters_into's, reused

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_work"] = None  # scratch (MBs at large N), not state
        return state

    _FIELDS = (("start", np.int64), ("size", np.int64), ("centre", np.float64),
               ("birth", np.float64), ("birth_index", np.int64), ("last", np.float64),
               ("last_index", np.int64), ("samples", np.int64), ("size_sum", np.float64),
               ("disp", np.float64), ("turn", np.int64))

    def _grow(self, need: int) -> None:
        """Make room for ``need`` tracks (arrays doubled as required)."""
        if need <= self._cap:
            return
        cap = max(need, 2 * self._cap)
        n = int(self._ist[1])
        for name, dtype in self._FIELDS:
            new = np.zeros(cap, dtype=dtype)
            if self._cap:
                new[:n] = getattr(self, "_t_" + name)[:n]
            setattr(self, "_t_" + name, new)
        act = np.zeros(cap, dtype=np.int64)
        if self._cap:
            act[: int(self._ist[0])] = self._act[: int(self._ist[0])]
        self._act = act
        self._cap = cap

    def update(self, t: float, x: np.ndarray) -> None:
        """Add the snapshot ``x`` (wrapped positions by label) at time ``t``."""
        start, size, centre = find_clusters(x, self.L, self.threshold, self.min_size, self.d,
                                            self.window)
        self._link(np.array([float(t)]), np.zeros(start.size, dtype=np.int64), start, size,
                   centre)

    def update_many(self, times: np.ndarray, X: np.ndarray) -> None:
        """Add the snapshots ``X`` (shape (m, N)) at ``times`` (compiled search and links)."""
        from ._wave_kernel import clusters_into, workspace_size

        if len(times) == 0:
            return
        X = np.ascontiguousarray(X, dtype=np.float64)
        need = workspace_size(X.shape[0], X.shape[1], self.min_size)
        if self._work is None or any(a.size < n for a, n in zip(self._work, need, strict=True)):
            self._work = (np.empty(need[0]), np.empty(need[1], dtype=np.int64),
                          np.empty(need[2], dtype=np.bool_))
        row, start, size, centre = clusters_into(
            X, float(self.L), float(self.threshold), int(self.min_size), float(self.d),
            int(self.window), *self._work)
        # contiguous: a strided view of the chunk's times would be a second compiled
        # signature of link_batch (5-7 s of compiling, measured)
        self._link(np.ascontiguousarray(times, dtype=np.float64), row, start, size, centre)

    def _link(self, times, row, start, size, centre) -> None:
        from ._wave_kernel import link_batch

        self._grow(int(self._ist[1]) + start.size + 1)
        link_batch(times, row, start, size, centre, self.N, float(self.L), self.memory,
                   *(getattr(self, "_t_" + name) for name, _ in self._FIELDS), self._act,
                   self._ist, self._fst)
        self.times.extend(float(t) for t in times)

    def is_wave(self) -> np.ndarray:
        """Whether each track so far is a wave (the test of :meth:`tracks`), by id; shape
        (tracks,)."""
        n = int(self._ist[1])
        life = self._t_last[:n] - self._t_birth[:n]
        mean_size = self._t_size_sum[:n] / self._t_samples[:n]
        return (life >= self.min_lifetime) & (self._t_turn[:n] >= self.min_turnover
                                              * mean_size) & bool(self.in_cold_flow)

    def tracks(self):
        """All tracks so far (ended and alive) as a list of dicts, by id (birth order)."""
        out = []
        waves = self.is_wave()
        for i in range(int(self._ist[1])):
            birth, last = float(self._t_birth[i]), float(self._t_last[i])
            life = last - birth
            mean_size = float(self._t_size_sum[i] / self._t_samples[i])
            turnover = int(self._t_turn[i])
            out.append({
                "id": i, "birth": birth, "death": last, "lifetime": life,
                "birth_index": int(self._t_birth_index[i]),
                "death_index": int(self._t_last_index[i]),
                "mean_size": mean_size, "turnover": turnover,
                "velocity": float(self._t_disp[i]) / life if life > 0 else math.nan,
                "is_wave": bool(waves[i]),
            })
        return out


class WaveAnalysis:
    """Density waves of a running simulation (freud pattern: configure, compute, read).

    Parameters
    ----------
    sample_dt : float, optional
        Snapshot interval; default 0.25 natural time units (``1 / sqrt(rho g)``): N_w
        measured with 0.1 and 0.25 agree within errors for every system of docs/waves.md,
        at 2.5 times less cost.
    gap_factor, min_size, min_turnover, window : see :class:`WaveTracker`
    min_lifetime : float, optional
        Default 10 natural time units.
    memory : float, optional
        Default 0.5 natural time units.
    cold_level : float, "auto" or None
        A track is a wave only if the cold ratio of the flow (:attr:`cold_ratio`, from the
        same snapshots, about once per natural time unit) is below this level; default
        ``"auto"``: :func:`grainpipe.density.cold_level` of the system's mu (0.19 for mu >=
        0.147, ``1.3 mu`` below, at least 0.038), which separates nu > mu from nu <= mu at
        854 of 855 runs over the plane and the corner mu >= 0.01 (validation/
        cold_regime.py), the exception at mu = 0.01, below :data:`grainpipe.density.
        COLD_MU_MIN` (docs/waves.md). A number: that level at every mu. None: no such
        condition (the definition before grainpipe 0.5; the regime then from the waves'
        presence).

    Examples
    --------
    >>> from grainpipe import Params, Simulation
    >>> sim = Simulation(Params(N=400, mu=0.3, nu=0.85, rho=100.0)).run(500.0)
    >>> w = WaveAnalysis().compute(sim, duration=500.0)
    >>> w.regime, bool(20 < w.grains_per_wave < 80)
    ('flocculent', True)
    """

    def __init__(self, sample_dt: float | None = None, *, gap_factor: float = 0.5,
                 min_size: int = 5, min_lifetime: float | None = None,
                 min_turnover: float = 1.0, window: int = 5, memory: float | None = None,
                 cold_level: float | str | None = "auto"):
        if not (cold_level is None or cold_level == "auto"
                or (isinstance(cold_level, int | float) and not isinstance(cold_level, bool)
                    and math.isfinite(cold_level) and cold_level > 0)):
            raise ParameterError(f"cold_level must be a number > 0, 'auto' or None, got "
                                 f"{cold_level!r}")
        self.cold_level = cold_level
        self._level = None if cold_level in (None, "auto") else float(cold_level)
        self._cold = None
        self.sample_dt = sample_dt
        self.window = window
        self.memory = memory
        self.gap_factor = gap_factor
        self.min_size = min_size
        self.min_lifetime = min_lifetime
        self.min_turnover = min_turnover
        self._tracker: WaveTracker | None = None

    def _scale(self, sim: Simulation) -> float:
        ts = sim.params.time_scale
        return ts if math.isfinite(ts) else 1.0

    def start(self, sim: Simulation, sample_dt: float | None = None,
              stride: int = 1) -> WaveTracker:
        """Set up the tracker for ``sim`` (for feeding snapshots yourself).

        ``sample_dt`` is the interval of the snapshots that will be fed; with ``stride``
        only every ``stride``-th of them is used (tracking costs more than sampling).
        """
        p = sim.params
        ts = self._scale(sim)
        self._dt = sample_dt or self.sample_dt or 0.25 * ts
        if not isinstance(stride, int) or stride < 1:
            raise ParameterError(f"stride must be an integer >= 1, got {stride!r}")
        self._stride = stride
        self._fed = 0
        self._N = p.N
        self._tracker = WaveTracker(
            p.N, p.L, p.d, gap_factor=self.gap_factor, min_size=self.min_size,
            min_lifetime=10.0 * ts if self.min_lifetime is None else self.min_lifetime,
            min_turnover=self.min_turnover, window=self.window,
            memory=0.5 * ts if self.memory is None else self.memory)
        self._cold = None
        if self.cold_level is not None:
            if self.cold_level == "auto":
                self._level = cold_level(p.mu)
            self._cold = ColdFlow()
            self._cold.start(sim, self._dt, max(1, round(ts / self._dt)))  # of all fed
        if (self.cold_level is not None and p.mu is not None and p.nu is not None
                and p.mu < COLD_MU_MIN and p.nu <= 1.5 * p.mu):
            import warnings

            from .errors import GrainpipeWarning

            warnings.warn(
                f"(mu, nu) = ({p.mu:g}, {p.nu:g}): the waves' cold-flow condition (cold "
                f"ratio < {self._level:g}) is established for mu >= {COLD_MU_MIN:g} only; "
                "near and below the diagonal the gas of so small a mu is itself about as "
                "cold as the flocculent flow, so its regime and waves are uncertain "
                "(docs/waves.md)", GrainpipeWarning, stacklevel=2)
        return self._tracker

    def feed(self, chunk) -> None:
        """Add a chunk of :class:`~grainpipe.simulation.Samples` with snapshots."""
        samples, rows = chunk.snapshot_rows(self._stride, self._fed)
        self._fed += len(chunk)
        self._tracker.update_many(chunk.time[samples], chunk.positions[rows])
        if self._cold is not None:
            self._cold.feed(chunk)

    def compute(self, sim: Simulation, duration: float, *, progress=None) -> WaveAnalysis:
        """Run ``sim`` for ``duration``, tracking waves; returns ``self``."""
        if not (isinstance(duration, int | float) and math.isfinite(duration)
                and duration > 0):
            raise ParameterError(f"duration must be a finite number > 0, got {duration!r}")
        self.start(sim)
        n = math.floor(duration / self._dt + 1e-9)
        if n < 2:
            raise ParameterError(f"duration {duration!r} holds fewer than 2 snapshots")
        for chunk in sim.iter_samples(self._dt, n, snapshots=True):
            self.feed(chunk)
            if progress is not None:
                progress(len(chunk) * self._dt)
        return self

    # ------------------------------------------------------------------ results
    def _need(self) -> WaveTracker:
        if self._tracker is None or not self._tracker.times:
            raise ParameterError("call compute(sim, duration) first")
        cold = self.cold_ratio  # nan (not measured, or no spread of velocities): no gate
        self._tracker.in_cold_flow = not (self._level is not None and cold >= self._level)
        return self._tracker

    @property
    def cold_ratio(self) -> float:
        """Cold ratio of the flow over the snapshots fed (:class:`ColdFlow`); nan if it
        was not measured (``cold_level=None``)."""
        if self._tracker is None or not self._tracker.times:
            raise ParameterError("call compute(sim, duration) first")
        if self._cold is None or not self._cold._rel:
            return math.nan
        return self._cold.cold_ratio

    @property
    def cold_flow(self) -> ColdFlow | None:
        """The :class:`ColdFlow` fed with every sample given to :meth:`feed` (about once
        per natural time unit), or None with ``cold_level=None``; a caller that wants the
        coldness too reads it here instead of feeding a second one."""
        return self._cold

    @property
    def table(self):
        """Every track (waves and discarded clusters) as a ``pandas.DataFrame``.

        Columns: ``id, birth, death, lifetime, mean_size, turnover, velocity, is_wave``.
        """
        import pandas as pd

        tr = self._need()
        df = pd.DataFrame(tr.tracks(), columns=[
            "id", "birth", "death", "lifetime", "birth_index", "death_index", "mean_size",
            "turnover", "velocity", "is_wave"])
        return df.set_index("id")

    @property
    def waves(self):
        """The wave tracks only (``table[table.is_wave]``)."""
        t = self.table
        return t[t["is_wave"]]

    @property
    def wave_count(self) -> np.ndarray:
        """Number of waves alive at each snapshot; shape (snapshots,)."""
        tr = self._need()
        n = len(tr.times)
        diff = np.zeros(n + 1, dtype=np.int64)
        waves = tr.is_wave()
        m = waves.size
        np.add.at(diff, tr._t_birth_index[:m][waves], 1)
        np.add.at(diff, tr._t_last_index[:m][waves] + 1, -1)
        return np.cumsum(diff[:-1])

    @property
    def times(self) -> np.ndarray:
        return np.asarray(self._need().times)

    @property
    def n_waves(self) -> float:
        """Time-averaged number of waves."""
        return float(np.mean(self.wave_count))

    @property
    def n_waves_err(self) -> float:
        c = self.wave_count.astype(float)
        return mean_with_error(c).err if c.size > 1 and np.ptp(c) > 0 else 0.0

    @property
    def grains_per_wave(self) -> float:
        """``N_w = N / <number of waves>``; ``inf`` when no wave exists."""
        m = self.n_waves
        return self._N / m if m > 0 else math.inf

    @property
    def grains_per_wave_err(self) -> float:
        m = self.n_waves
        return self._N * self.n_waves_err / m**2 if m > 0 else math.nan

    @property
    def wave_velocity(self) -> float:
        """Mean velocity of the waves (lifetime-weighted); nan without waves."""
        w = self.waves
        if w.empty:
            return math.nan
        return float(np.average(w["velocity"], weights=w["lifetime"]))

    @property
    def wave_size(self) -> float:
        """Mean number of grains inside a wave (lifetime-weighted); nan without waves."""
        w = self.waves
        if w.empty:
            return math.nan
        return float(np.average(w["mean_size"], weights=w["lifetime"]))

    @property
    def wave_fraction(self) -> float:
        """Fraction of snapshots with at least one wave."""
        return float(np.mean(self.wave_count > 0))

    @property
    def level(self) -> float | None:
        """The cold-ratio level in use (``cold_level``, or :func:`grainpipe.density.
        cold_level` of the system's mu for ``"auto"``); None with ``cold_level=None``."""
        if self.cold_level is not None and self._level is None:
            raise ParameterError("call compute(sim, duration) or start(sim) first")
        return self._level

    @property
    def regime(self) -> str:
        """``"flocculent"`` if the flow is cold (:attr:`cold_ratio` below
        ``cold_level``), else ``"gaseous"``; with ``cold_level=None``, flocculent if waves
        are present at least half of the time."""
        if self.cold_level is not None and math.isfinite(self.cold_ratio):
            return cold_regime(self.cold_ratio, self.level)
        return "flocculent" if self.wave_fraction >= 0.5 else "gaseous"

    def plot(self, ax=None):
        """The number of waves at each tracked snapshot, with its mean; returns the axes."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots()
        ax.step(self.times, self.wave_count, where="post", lw=0.8)
        ax.axhline(self.n_waves, color="k", lw=0.8, ls="--")
        ax.set_xlabel("$t$")
        ax.set_ylabel("number of waves")
        return ax

    def results(self) -> dict:
        """Scalar results (the ``grainpipe run --json`` wave keys)."""
        return {"n_waves": self.n_waves, "n_waves_err": self.n_waves_err,
                "grains_per_wave": self.grains_per_wave,
                "grains_per_wave_err": self.grains_per_wave_err,
                "wave_velocity": self.wave_velocity, "wave_size": self.wave_size,
                "wave_fraction": self.wave_fraction, "regime": self.regime,
                "wave_tracks": int(self.waves.shape[0]), "cold_ratio": self.cold_ratio,
                "cold_level": self.level}
