"""Density fluctuations of the whole pipe: an order parameter for the flocculent regime
that needs no wave detector.

The *Fano factor* of the grain counts in windows that tile the pipe, ``F = var(n) /
<n>``, each window holding ``window_grains`` grains on average, is 1 for independent
uniformly placed grains (``1 - 1/M`` exactly for ``N`` grains in ``M`` windows: the counts
are multinomial), below 1 for grains more regular than that, and of the order of the
grains per cluster when clusters hold them. The low-wavenumber *structure factor*
``S(k) = |sum_j exp(i k x_j)|^2 / N`` at ``k = 2 pi n / L`` is 1 for uniform random grains
(on average) and grows with clustering on the scale ``L / n``. Both are computed on
snapshots of all grains and averaged over time (freud pattern: configure, compute,
read).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ParameterError
from .simulation import Simulation
from .stats import mean_with_error

__all__ = ["COLD_FLOCCULENT", "COLD_FLOOR", "COLD_MU_MIN", "COLD_SLOPE", "ColdFlow",
           "DensityField", "cold_level", "cold_regime",
           "fano_factor", "structure_factor"]


def fano_factor(positions: np.ndarray, L: float, windows: int) -> np.ndarray:
    """Fano factor of the counts in ``windows`` equal windows tiling ``[0, L)``.

    Parameters
    ----------
    positions : ndarray, shape (N,) or (n, N)
        Wrapped positions (one snapshot, or one per row).
    L : float
        Pipe length.
    windows : int
        Number of windows ``M >= 2``.

    Returns
    -------
    ndarray, shape () or (n,)
        ``var(counts) / mean(counts)`` per snapshot (population variance over windows).
    """
    x = np.atleast_2d(np.asarray(positions, dtype=float))
    if windows < 2:
        raise ParameterError(f"windows must be >= 2, got {windows}")
    idx = np.minimum((x * (windows / L)).astype(np.int64), windows - 1)
    # one bincount over (row, window) pairs: the counts of np.add.at, 5x faster
    idx += np.arange(x.shape[0])[:, None] * windows
    counts = np.bincount(idx.ravel(), minlength=x.shape[0] * windows).reshape(
        x.shape[0], windows).astype(float)
    f = counts.var(axis=1) / counts.mean(axis=1)
    return f if np.ndim(positions) == 2 else f[0]


def structure_factor(positions: np.ndarray, L: float, modes: int) -> np.ndarray:
    """``S(k_n) = |sum_j exp(i k_n x_j)|^2 / N`` for ``k_n = 2 pi n / L``, ``n = 1 ..
    modes``; shape ``(modes,)`` or ``(snapshots, modes)``."""
    from ._density_kernel import structure_batch

    x = np.ascontiguousarray(np.atleast_2d(np.asarray(positions, dtype=float)))
    # exp(i k_n x) = exp(i k_1 x)^n: one cosine and one sine per grain instead of one per
    # mode; the products agree with the direct n k_1 x to a few ulp (1e-13 in S at 8
    # modes, tested). One numba pass over the grains: 3x numpy's (whose cosine and sine
    # are scalar here, and whose complex temporaries cost as much again), measured
    s = structure_batch(x, float(L), int(modes))
    return s if np.ndim(positions) == 2 else s[0]


class DensityField:
    """Time-averaged density fluctuations: the Fano factor of window counts and the
    low-wavenumber structure factor.

    Parameters
    ----------
    window_grains : float
        Mean grains per window of the Fano factor (default 200: several hundred grains,
        larger than the clusters of a gas, smaller than the pipe).
    sample_dt : float, optional
        Interval between snapshots; default 1 natural time unit ``1 / sqrt(rho g)``.
    modes : int
        Wavenumbers ``2 pi n / L``, ``n = 1 .. modes``, of the structure factor.

    Examples
    --------
    >>> from grainpipe import Params, Simulation
    >>> sim = Simulation(Params(N=1000, mu=0.3, nu=0.85, rho=100.0)).run(1000.0)
    >>> d = DensityField(window_grains=100).compute(sim, 500.0)
    >>> d.windows, bool(d.fano > 1.5)  # a gas of this model: F ~ 0.1-0.2
    (10, True)
    """

    def __init__(self, window_grains: float = 200.0, sample_dt: float | None = None,
                 modes: int = 8):
        if not (isinstance(window_grains, int | float) and window_grains > 0):
            raise ParameterError(f"window_grains must be > 0, got {window_grains!r}")
        if not isinstance(modes, int) or modes < 1:
            raise ParameterError(f"modes must be an integer >= 1, got {modes!r}")
        self.window_grains = float(window_grains)
        self.sample_dt = sample_dt
        self.modes = modes
        self._fparts: list[np.ndarray] = []
        self._sparts: list[np.ndarray] = []
        self._f = None

    def compute(self, sim: Simulation, duration: float, *, progress=None) -> DensityField:
        """Run ``sim`` for ``duration``, taking snapshots; returns ``self``."""
        p = sim.params
        dt = self.sample_dt if self.sample_dt is not None else p.time_unit
        if not (isinstance(duration, int | float) and math.isfinite(duration)
                and duration > 0):
            raise ParameterError(f"duration must be a finite number > 0, got {duration!r}")
        n = math.floor(duration / dt + 1e-9)
        if n < 2:
            raise ParameterError(f"duration {duration!r} holds fewer than 2 snapshots of "
                                 f"sample_dt={dt!r}")
        self.start(sim, dt)
        for chunk in sim.iter_samples(dt, n, snapshots=True):
            self.feed(chunk)
            if progress is not None:
                progress(len(chunk) * dt)
        return self

    def start(self, sim: Simulation, sample_dt: float, stride: int = 1) -> None:
        """Set up for feeding snapshot chunks taken every ``sample_dt`` yourself (as
        :class:`grainpipe.waves.WaveAnalysis`); every ``stride``-th snapshot is used."""
        p = sim.params
        self._windows = max(2, round(p.N / self.window_grains))
        self._L = p.L
        self._dt = sample_dt * stride
        self._stride = stride
        self._fed = 0
        self._fparts, self._sparts = [], []
        self._f = None

    def feed(self, chunk) -> None:
        """Add a chunk of :class:`~grainpipe.simulation.Samples` with snapshots."""
        _, rows = chunk.snapshot_rows(self._stride, self._fed)
        self._fed += len(chunk)
        x = chunk.positions[rows]
        if len(x):
            self._fparts.append(fano_factor(x, self._L, self._windows))
            self._sparts.append(structure_factor(x, self._L, self.modes))
            self._f = None  # joined when read: joining at every chunk was quadratic

    def _need(self):
        if self._f is None:
            if not self._fparts:
                raise ParameterError("call compute(sim, duration) first")
            self._f = np.concatenate(self._fparts)
            self._s = np.concatenate(self._sparts)
            self._fparts, self._sparts = [self._f], [self._s]

    @property
    def windows(self) -> int:
        """Number of windows ``M`` of the Fano factor."""
        self._need()
        return self._windows

    @property
    def fano(self) -> float:
        """Time average of the Fano factor."""
        self._need()
        return float(self._f.mean())

    @property
    def fano_err(self) -> float:
        self._need()
        f = self._f
        return mean_with_error(f).err if f.size > 1 and np.ptp(f) > 0 else 0.0

    @property
    def fano_series(self) -> np.ndarray:
        """The Fano factor of every snapshot; shape (snapshots,)."""
        self._need()
        return self._f.copy()

    @property
    def wavenumbers(self) -> np.ndarray:
        """``k_n = 2 pi n / L``; shape (modes,)."""
        self._need()
        return 2.0 * np.pi * np.arange(1, self.modes + 1) / self._L

    @property
    def structure(self) -> np.ndarray:
        """Time-averaged ``S(k_n)``; shape (modes,)."""
        self._need()
        return self._s.mean(axis=0)

    @property
    def structure_low_k(self) -> float:
        """``S`` at the smallest wavenumber ``2 pi / L``."""
        return float(self.structure[0])

    def plot(self, ax=None):
        """The Fano factor along the run, with its mean; returns the axes."""
        import matplotlib.pyplot as plt

        self._need()
        if ax is None:
            _, ax = plt.subplots()
        t = self._dt * np.arange(1, self._f.size + 1)
        ax.plot(t, self._f, lw=0.8)
        ax.axhline(self.fano, color="k", lw=0.8, ls="--")
        ax.set_xlabel("time into the measurement")
        ax.set_ylabel("Fano factor")
        return ax

    def results(self) -> dict[str, float]:
        """Scalar results: ``fano``, ``fano_err``, ``structure_low_k``, ``windows_fano``."""
        return {"fano": self.fano, "fano_err": self.fano_err,
                "structure_low_k": self.structure_low_k, "windows_fano": self.windows}


#: ``cold_ratio`` below which a steady state is flocculent, for mu >= 0.147 (below,
#: :func:`cold_level`; validation/cold_regime.py). Every point with nu > mu of the 9 x 9
#: plane mu, nu = 0.1 ... 0.9 has a ratio of at most 0.151 at N = 1000 (0.148 at N =
#: 4000), every point with nu <= mu at least 0.241 (0.209); on the 19 x 19 plane at N =
#: 400 it is 0.166 against 0.209. On the atlas's transition cuts (mu = 0.15 ... 0.7, N =
#: 1e3 ... 1e5) the gas has 0.207-0.81 and the flocculent side 1e-4-0.11.
COLD_FLOCCULENT = 0.19

#: below mu = COLD_FLOCCULENT / COLD_SLOPE the gas's own ratio falls with mu (a collision
#: leaves the pair's relative velocity times -mu), so the level does: ``COLD_SLOPE * mu``,
#: never below :data:`COLD_FLOOR`
COLD_SLOPE = 1.3

#: the level at mu <= COLD_FLOOR / COLD_SLOPE (0.029)
COLD_FLOOR = 0.038

#: smallest mu at which :func:`cold_level` was found to separate the regimes: at mu =
#: 0.01 the gas (0.041 at nu = mu / 2) and the cold flow (up to 0.036 at nu = 0.8 ... 0.95,
#: and 0.12 for one seed of three at nu = 1.25 mu) overlap
COLD_MU_MIN = 0.02


def cold_level(mu: float | None) -> float:
    """The cold ratio below which a steady state at this ``mu`` is flocculent:
    ``min(0.19, max(0.038, 1.3 mu))`` (:data:`COLD_FLOCCULENT`, :data:`COLD_SLOPE`,
    :data:`COLD_FLOOR`); 0.19 if ``mu`` is not a number.

    Measured (validation/cold_regime.py, 855 runs: the 19 x 19 plane at N = 400, the 9 x 9
    one at N = 1000 and 4000, and the corner mu = 0.01 ... 0.1 at N = 1000 and 4000, three
    seeds) it puts every point with nu > mu below the level and every point with nu <= mu
    above it, for mu >= :data:`COLD_MU_MIN`, with margins of at least 1.14 in the
    flocculent ratio (at (0.8, 0.85), N = 400) and 1.10 in the gas's (at (0.9, 0.9), N =
    4000), both where the plane's 0.19 applies, and of 1.61 and 1.37 in the corner 0.02 <=
    mu < 0.147; a fixed 0.19 misplaced 54 of them, all below mu = 0.1, where the gas is
    itself cold.

    Examples
    --------
    >>> cold_level(0.5), cold_level(0.05), cold_level(0.01)
    (0.19, 0.065, 0.038)
    """
    if not (isinstance(mu, int | float) and math.isfinite(mu)):
        return COLD_FLOCCULENT
    return float(min(COLD_FLOCCULENT, max(COLD_FLOOR, round(COLD_SLOPE * mu, 12))))


def cold_regime(cold_ratio: float, level: float | None = None, *,
                mu: float | None = None) -> str:
    """``"flocculent"`` where the flow is cold (``cold_ratio < level``), ``"gaseous"``
    where it is not, ``"unknown"`` for a ratio that is not a number; ``level`` defaults
    to :func:`cold_level` of ``mu``."""
    if not (isinstance(cold_ratio, int | float) and math.isfinite(cold_ratio)):
        return "unknown"
    if level is None:
        level = cold_level(mu)
    return "flocculent" if cold_ratio < level else "gaseous"


class ColdFlow:
    """How cold the flow is locally: the speed of neighbours relative to each other
    against the spread of all velocities.

    In the slow corner of small ``mu`` the long-time flow is nearly collisionless: streams
    of grains move together (neighbour relative speeds ~1e-4) and fall almost freely
    between large voids, while the global spread of velocities stays large. The ratio
    ``cold_ratio = median |v_{i+1} - v_i| / std(v)`` (medians over the neighbour pairs of a
    snapshot, then over snapshots) is then small; in a gas it is of order 1.

    Parameters
    ----------
    sample_dt : float, optional
        Interval between snapshots; default 1 natural time unit.

    Examples
    --------
    >>> from grainpipe import Params, Simulation
    >>> gas = Simulation(Params(N=400, mu=0.8, nu=0.3, rho=100.0)).run(500.0)
    >>> bool(ColdFlow().compute(gas, 200.0).cold_ratio > 0.3)
    True
    """

    def __init__(self, sample_dt: float | None = None):
        self.sample_dt = sample_dt
        self._rel = None
        self._mu = None

    def start(self, sim: Simulation, sample_dt: float, stride: int = 1) -> None:
        """Set up for feeding snapshot chunks yourself (see :class:`DensityField`)."""
        self._stride, self._fed = stride, 0
        self._rel, self._spread = [], []
        self._mu = sim.params.mu

    def feed(self, chunk) -> None:
        _, rows = chunk.snapshot_rows(self._stride, self._fed)
        self._fed += len(chunk)
        v = chunk.velocities[rows]
        if len(v):
            # per snapshot (memory O(snapshots), not O(N snapshots))
            self._rel.append(np.median(np.abs(np.diff(v, axis=1, append=v[:, :1])), axis=1))
            self._spread.append(v.std(axis=1))

    def compute(self, sim: Simulation, duration: float) -> ColdFlow:
        """Run ``sim`` for ``duration``, taking snapshots; returns ``self``."""
        dt = self.sample_dt if self.sample_dt is not None else sim.params.time_unit
        n = math.floor(duration / dt + 1e-9)
        if not (isinstance(duration, int | float) and n >= 1):
            raise ParameterError(f"duration {duration!r} holds no snapshot of {dt!r}")
        self.start(sim, dt)
        for chunk in sim.iter_samples(dt, n, snapshots=True):
            self.feed(chunk)
        return self

    def _need(self):
        if not self._rel:
            raise ParameterError("call compute(sim, duration) first")

    @property
    def neighbour_speed(self) -> float:
        """Median over snapshots of the median ``|v_{i+1} - v_i|`` over neighbour pairs
        (the wrap pair included)."""
        self._need()
        return float(np.median(np.concatenate(self._rel)))

    @property
    def velocity_spread(self) -> float:
        """Mean over snapshots of the standard deviation of all velocities."""
        self._need()
        return float(np.mean(np.concatenate(self._spread)))

    @property
    def cold_ratio(self) -> float:
        """``neighbour_speed / velocity_spread``."""
        spread = self.velocity_spread
        return self.neighbour_speed / spread if spread > 0 else math.nan

    @property
    def regime(self) -> str:
        """:func:`cold_regime` of :attr:`cold_ratio` at the system's mu
        (:func:`cold_level`): a classification of the state by its velocities, independent
        of the wave detector."""
        return cold_regime(self.cold_ratio, mu=self._mu)

    def results(self) -> dict[str, float]:
        return {"neighbour_speed": self.neighbour_speed,
                "velocity_spread": self.velocity_spread, "cold_ratio": self.cold_ratio}
