"""Time-averaged observables of a running simulation, with error bars.

Follows the freud pattern: configure a :class:`Measurement`, ``compute(sim, duration)``,
then read the results as properties::

    m = Measurement(histogram_bins=120).compute(sim, duration=5000.0)
    m.flow_rate, m.flow_rate_err, m.velocity_histogram

Sampling never perturbs the dynamics (the collisions are those of an unobserved run) and
costs O(log N) per sample; memory is bounded for any duration (series are block-averaged
into at most ``max_points`` points, which keeps the error estimates valid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .simulation import Samples, Simulation
from .stats import BlockedSeries, MeanEstimate, mean_with_error

__all__ = ["Measurement", "default_sample_dt"]


def default_sample_dt(sim: Simulation) -> float:
    """One tenth of the natural time unit ``1 / sqrt(rho g)`` (the paper's 10 samples per
    time unit for ``rho = 100, g = 0.01``); 0.1 when ``g = 0``."""
    ts = sim.params.time_scale
    return 0.1 * ts if math.isfinite(ts) else 0.1


@dataclass(frozen=True)
class _Window:
    lo: float
    length: float


class Measurement:
    """Time averages over a measurement interval, with statistical errors.

    Parameters
    ----------
    sample_dt : float, optional
        Sampling interval; default :func:`default_sample_dt`.
    window : (lo, length), optional
        Window of the density series; default ``(0, L / 10)`` (the paper's Fig. 4).
    cross_section : float
        Position of the cross-section whose crossings are counted (default 0).
    histogram_bins : int
        Bins of the velocity histogram (0: none).
    histogram_range : (low, high), optional
        Velocity range of the histogram; default: six times the spread of the velocities
        at the start of the measurement around their mean (values outside land in the
        first / last bin).
    keep_series : bool
        Keep the raw sampled series (memory O(duration / sample_dt)) for :attr:`series`.
    max_points : int
        Points kept per blocked series (memory bound).

    Examples
    --------
    >>> from grainpipe import Params, Simulation
    >>> sim = Simulation(Params(N=100, mu=0.8, nu=0.3)).run(500.0)
    >>> m = Measurement().compute(sim, duration=1000.0)
    >>> round(m.flow_rate, 1), bool(m.flow_rate_err < 0.01)
    (1.4, True)

    Notes
    -----
    ``mean_velocity`` is exact (mean displacement / duration); its error, and those of the
    other averages, come from the sampled series via their statistical inefficiency
    (:func:`grainpipe.stats.mean_with_error`).
    """

    def __init__(self, sample_dt: float | None = None, window: tuple[float, float] | None = None,
                 cross_section: float = 0.0, histogram_bins: int = 0,
                 histogram_range: tuple[float, float] | None = None, keep_series: bool = False,
                 max_points: int = 1 << 14):
        if sample_dt is not None and not (isinstance(sample_dt, int | float)
                                          and math.isfinite(sample_dt) and sample_dt > 0):
            raise ParameterError(f"sample_dt must be a finite number > 0, got {sample_dt!r}")
        if not isinstance(histogram_bins, int) or histogram_bins < 0:
            raise ParameterError(f"histogram_bins must be an integer >= 0, got "
                                 f"{histogram_bins!r}")
        self.sample_dt = sample_dt
        self.window = window
        self.cross_section = cross_section
        self.histogram_bins = histogram_bins
        self.histogram_range = histogram_range
        self.keep_series = keep_series
        self.max_points = max_points
        self._computed = False

    # ------------------------------------------------------------------ compute
    def compute(self, sim: Simulation, duration: float, *, progress=None,
                on_chunk=None, snapshot_every: int = 1) -> Measurement:
        """Run ``sim`` for ``duration`` while measuring; returns ``self``.

        Parameters
        ----------
        progress : callable, optional
            Called with the simulated time advanced after every chunk of samples.
        on_chunk : callable, optional
            Called with every :class:`~grainpipe.simulation.Samples` chunk (snapshots are
            then recorded too), e.g. to stream them to a file.
        snapshot_every : int
            With ``on_chunk``, a snapshot at every ``snapshot_every``-th sample only
            (:meth:`Simulation.iter_samples`), for consumers that use no others.
        """
        if not isinstance(duration, int | float) or not math.isfinite(duration) \
                or duration <= 0:
            raise ParameterError(f"duration must be a finite number > 0, got {duration!r}")
        p = sim.params
        dt = self.sample_dt if self.sample_dt is not None else default_sample_dt(sim)
        n = math.floor(duration / dt + 1e-9)
        if n < 2:
            raise ParameterError(f"duration {duration!r} holds fewer than 2 samples of "
                                 f"sample_dt={dt!r}")
        window = self.window if self.window is not None else (0.0, p.L / 10)
        self._window = _Window(float(window[0]) % p.L, float(window[1]))
        hist = None
        if self.histogram_bins:
            if self.histogram_range is None:
                v = sim.velocities
                centre, spread = float(np.mean(v)), float(np.std(v))
                spread = spread if spread > 0 else max(abs(centre), 1e-300)
                self._hist_range = (centre - 6 * spread, centre + 6 * spread)
            else:
                self._hist_range = (float(self.histogram_range[0]),
                                    float(self.histogram_range[1]))
            hist = np.zeros((3, self.histogram_bins), dtype=np.int64)
        self._N, self._L, self._rho = p.N, p.L, p.rho
        self._dt = dt
        self._t0 = sim.time
        x0 = sim.mean_position
        cross0 = sim.crossings(self.cross_section)
        prev = {"events": sim.events, "cross": cross0}
        self._v = BlockedSeries(self.max_points)
        self._rate = BlockedSeries(self.max_points)
        self._flux = BlockedSeries(self.max_points)
        self._ke = BlockedSeries(self.max_points)
        self._ke_cm = BlockedSeries(self.max_points)
        self._count = BlockedSeries(self.max_points)
        kept: list[Samples] = []
        events0 = sim.events
        for chunk in sim.iter_samples(dt, n, window=window, cross_section=self.cross_section,
                                      snapshots=on_chunk is not None, histogram=hist,
                                      snapshot_every=snapshot_every,
                                      histogram_range=getattr(self, "_hist_range", (0, 1))):
            self._accumulate(chunk, prev)
            if self.keep_series:
                kept.append(chunk.without_snapshots())
            if on_chunk is not None:
                on_chunk(chunk)
            if progress is not None:
                progress(len(chunk) * dt)
        self._t1 = sim.time
        self._events = sim.events - events0
        self._mean_velocity = (sim.mean_position - x0) / (self._t1 - self._t0)
        self._cross_total = prev["cross"] - cross0
        self._hist = hist
        self._series = Samples.concatenate(kept) if kept else None
        self._computed = True
        return self

    def _accumulate(self, chunk: Samples, prev: dict) -> None:
        N, dt = self._N, self._dt
        v_av = chunk.momentum / N
        self._v.extend(v_av)
        ev = np.concatenate(([prev["events"]], chunk.events))
        self._rate.extend(2.0 * np.diff(ev) / (N * dt))
        prev["events"] = int(chunk.events[-1])
        cr = np.concatenate(([prev["cross"]], chunk.crossings))
        self._flux.extend(-np.diff(cr) / dt)
        prev["cross"] = int(chunk.crossings[-1])
        ke = 0.5 * chunk.sum_v2
        ke_cm = 0.5 * N * v_av * v_av
        self._ke.extend(ke)
        self._ke_cm.extend(ke_cm)
        self._count.extend(chunk.window_count.astype(float))

    # ------------------------------------------------------------------ results
    def _need(self):
        if not self._computed:
            raise ParameterError("call compute(sim, duration) first")

    @property
    def duration(self) -> float:
        """Simulated time measured over."""
        self._need()
        return self._t1 - self._t0

    @property
    def samples(self) -> int:
        self._need()
        return self._v.n_raw

    @property
    def mean_velocity(self) -> float:
        """Exact time average of ``v_av`` (mean displacement / duration); < 0 falling."""
        self._need()
        return self._mean_velocity

    @property
    def mean_velocity_err(self) -> float:
        self._need()
        return self._v.estimate().err

    @property
    def flow_rate(self) -> float:
        """``-rho * mean_velocity``: grains per unit time through a cross-section (down > 0)."""
        self._need()
        return -self._rho * self.mean_velocity

    @property
    def flow_rate_err(self) -> float:
        self._need()
        return self._rho * self.mean_velocity_err

    @property
    def cross_section_flux(self) -> float:
        """Net grains crossing the cross-section downwards per unit time (integer count /
        duration): an independent measurement of the flow rate."""
        self._need()
        return -float(self._cross_total) / self.duration

    @property
    def cross_section_flux_err(self) -> float:
        self._need()
        return self._flux.estimate().err

    @property
    def collision_rate(self) -> float:
        """Collisions per grain per unit time, ``2 events / (N duration)``."""
        self._need()
        return 2.0 * self._events / (self._N * self.duration)

    @property
    def collision_rate_err(self) -> float:
        self._need()
        return self._rate.estimate().err

    @property
    def kinetic_energy(self) -> float:
        """Time average of ``sum_i v_i**2 / 2`` (unit masses)."""
        self._need()
        return self._ke.estimate().mean

    @property
    def kinetic_energy_err(self) -> float:
        self._need()
        return self._ke.estimate().err

    @property
    def kinetic_energy_cm(self) -> float:
        """Centre-of-mass part, time average of ``N v_av**2 / 2``."""
        self._need()
        return self._ke_cm.estimate().mean

    @property
    def kinetic_energy_cm_err(self) -> float:
        self._need()
        return self._ke_cm.estimate().err

    def _fluct(self) -> MeanEstimate:
        return mean_with_error(self._ke.values - self._ke_cm.values)

    @property
    def kinetic_energy_fluct(self) -> float:
        """Fluctuation part ``sum_i (v_i - v_av)**2 / 2``, time averaged."""
        self._need()
        return self._fluct().mean

    @property
    def kinetic_energy_fluct_err(self) -> float:
        self._need()
        return self._fluct().err

    @property
    def window_density(self) -> float:
        """Time-averaged number density in the window (grains per unit length)."""
        self._need()
        return self._count.estimate().mean / self._window.length

    @property
    def window_density_err(self) -> float:
        self._need()
        return self._count.estimate().err / self._window.length

    @property
    def errors_reliable(self) -> bool:
        """False if the measurement is shorter than 50 statistical inefficiencies of the
        mean velocity: its error bars are then themselves uncertain."""
        self._need()
        return bool(self._v.estimate().reliable)

    @property
    def velocity_histogram(self):
        """Time-weighted velocity distribution as an ``xarray.DataArray``.

        Dims ``(population, velocity)``; populations ``all``, ``last_below`` (grains whose
        last collision was with the grain below them), ``last_above``. Values are
        probability densities (each population normalised by the total count).
        """
        self._need()
        if self._hist is None:
            raise ParameterError("no histogram: construct Measurement(histogram_bins=...)")
        import xarray as xr

        lo, hi = self._hist_range
        nb = self._hist.shape[1]
        edges = np.linspace(lo, hi, nb + 1)
        width = edges[1] - edges[0]
        total = self._hist[0].sum()
        dens = self._hist / (total * width)
        return xr.DataArray(
            dens, dims=("population", "velocity"),
            coords={"population": ["all", "last_below", "last_above"],
                    "velocity": 0.5 * (edges[1:] + edges[:-1])},
            name="velocity_pdf",
            attrs={"units": "1/velocity", "long_name": "time-weighted velocity density",
                   "bin_width": width, "counts": int(total)})

    @property
    def two_populations(self) -> dict[str, float | bool]:
        """How far the velocities split into the paper's two populations (its mu = nu case).

        The paper (Sec. III) finds the velocities "organised about two values": grains whose
        last collision was with the grain below them, and grains whose last collision was
        with the grain above. This measures that split on the velocity histogram:

        ``overlap``
            overlap coefficient ``sum min(p_below, p_above) dv`` of the two normalised
            population densities (0: disjoint, 1: identical);
        ``ashman_d``
            ``|m_below - m_above| / sqrt((s_below**2 + s_above**2) / 2)``;
        ``mean_below``, ``mean_above``
            the two mean velocities;
        ``bimodal``
            ``overlap < 0.2``.

        Measured in this package's development (N = 100, L = 1, g = 0.01, 5 seeds,
        2e4 time units): overlap 0.06-0.12 at mu = nu = 0.55, 0.31-0.32 at the gaseous
        mu = 0.8, nu = 0.3. A mode count of the full histogram does not separate the two
        reliably at N = 100: the gaseous distribution has a weak secondary bump of
        upward-moving grains (dip ratio 0.83) and the slow peak at mu = nu is noisy.
        """
        h = self.velocity_histogram
        v = h["velocity"].values
        width = float(h.attrs["bin_width"])
        out: dict[str, float | bool] = {}
        dens = []
        for name in ("last_below", "last_above"):
            c = h.sel(population=name).values
            total = c.sum()
            if total == 0:
                raise ParameterError(f"no grain in population {name!r} yet")
            w = c / total
            m = float(np.sum(w * v))
            out[f"mean_{name[5:]}"] = m
            out[f"std_{name[5:]}"] = float(np.sqrt(np.sum(w * (v - m) ** 2)))
            dens.append(w / width)
        out["overlap"] = float(np.sum(np.minimum(dens[0], dens[1])) * width)
        out["ashman_d"] = abs(out["mean_below"] - out["mean_above"]) / math.sqrt(
            0.5 * (out["std_below"] ** 2 + out["std_above"] ** 2))
        out["bimodal"] = out["overlap"] < 0.2
        return out

    @property
    def series(self):
        """The sampled series as an ``xarray.Dataset`` (needs ``keep_series=True``)."""
        self._need()
        if self._series is None:
            raise ParameterError("series were not kept: construct Measurement(keep_series=True)")
        import xarray as xr

        s, N = self._series, self._N
        return xr.Dataset(
            {"v_av": ("time", s.momentum / N, {"long_name": "mean velocity", "units":
                                               "length/time"}),
             "kinetic_energy": ("time", 0.5 * s.sum_v2, {"units": "mass length^2/time^2"}),
             "window_count": ("time", s.window_count, {"long_name": "grains in window"}),
             "events": ("time", s.events, {"long_name": "collisions so far"}),
             "crossings": ("time", s.crossings,
                           {"long_name": "sum_i floor((u_i - x0) / L)"})},
            coords={"time": ("time", s.time, {"units": "time"})},
            attrs={"window_lo": self._window.lo, "window_length": self._window.length,
                   "cross_section": float(self.cross_section), "N": N, "L": self._L})

    def plot(self, ax=None):
        """The velocity distribution by population if a histogram was taken, else the
        flow rate ``-rho v_av`` along the measurement (block averages); returns the axes."""
        import matplotlib.pyplot as plt

        self._need()
        if ax is None:
            _, ax = plt.subplots()
        if self._hist is not None:
            h = self.velocity_histogram
            for name in h["population"].values:
                ax.plot(h["velocity"], h.sel(population=name), label=str(name))
            ax.set_xlabel("$v$")
            ax.set_ylabel("probability density")
            ax.legend()
            return ax
        q = -self._rho * self._v.values
        t = self._t0 + self._dt * self._v.block * (np.arange(q.size) + 0.5)
        ax.plot(t, q, lw=0.8)
        ax.axhline(self.flow_rate, color="k", lw=0.8, ls="--")
        ax.set_xlabel("$t$")
        ax.set_ylabel(r"flow rate $-\rho v_{av}$")
        return ax

    def results(self) -> dict[str, float]:
        """The scalar results as a dict (the ``grainpipe run --json`` measurement keys)."""
        self._need()
        return {
            "mean_velocity": self.mean_velocity, "mean_velocity_err": self.mean_velocity_err,
            "flow_rate": self.flow_rate, "flow_rate_err": self.flow_rate_err,
            "cross_section_flux": self.cross_section_flux,
            "cross_section_flux_err": self.cross_section_flux_err,
            "collision_rate": self.collision_rate,
            "collision_rate_err": self.collision_rate_err,
            "kinetic_energy": self.kinetic_energy, "kinetic_energy_err": self.kinetic_energy_err,
            "kinetic_energy_cm": self.kinetic_energy_cm,
            "kinetic_energy_cm_err": self.kinetic_energy_cm_err,
            "kinetic_energy_fluct": self.kinetic_energy_fluct,
            "kinetic_energy_fluct_err": self.kinetic_energy_fluct_err,
            "window_density": self.window_density,
            "window_density_err": self.window_density_err,
            "errors_reliable": self.errors_reliable,
            "sample_dt": self._dt, "samples": self.samples,
        }
