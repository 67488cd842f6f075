"""Reproduce the paper: the data behind Figs. 1-4 and the conclusion, the figures, and a
report of every claim with our measurement (``grainpipe reproduce``).

Each ``compute_*`` function returns an ``xarray.Dataset`` (saved as netCDF next to the
figure); each figure is drawn from its dataset alone. Runs of many points go through
:func:`grainpipe.executor.run_points`, so an interrupted reproduction resumes where it stopped.
All runs use the TC model with ``t_c = 1e-9`` (the paper's uniform [0, 1] start can
otherwise collapse in its transient; see docs/engine.md).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._version import __version__
from .errors import ParameterError
from .executor import run_points
from .files import check_writable, write_netcdf_atomic
from .io import metadata
from .params import DEFAULT_T_C, Params
from .points import asymptotic_point, measure_point
from .report import claims, write_report, write_report_html
from .schema import output_attrs
from .simulation import Simulation
from .store import make_dir, point_seed

__all__ = ["FIG1_PAIRS", "MODES", "Mode", "claims", "compute_conclusion", "compute_fig1",
           "compute_fig2", "compute_fig3", "compute_fig4", "reproduce"]

FIG1_PAIRS = [(0.8, 0.3), (0.55, 0.55), (0.55, 0.65), (0.30, 0.85), (0.70, 0.95),
              (0.15, 0.85)]
FIG2_PAIRS = [(0.30, 0.85), (0.50, 0.90), (0.70, 0.95)]
T_C = DEFAULT_T_C  # natural time units; 1 time unit here (rho g = 1)


@dataclass(frozen=True)
class Mode:
    """Sizes of one reproduction mode."""

    name: str
    fig1_window: float = 80.0
    fig1_measure: float = 2000.0
    fig2_N: tuple[int, ...] = (50, 100, 200, 400, 800)
    fig2_t_run: float = 1000.0
    fig3_grid: tuple[float, ...] = tuple(np.round(np.arange(0.1, 0.91, 0.1), 2))
    fig3_N: int = 400
    fig3_t_run: float = 1000.0
    fig3_asymptotic: bool = False
    fig4_samples: int = 1_000_000
    conclusion_N: int = 1000
    conclusion_t_run: float = 10_000.0
    conclusion_seeds: tuple[int, ...] = (1, 2, 3)
    extra: dict = field(default_factory=dict)


MODES = {
    "quick": Mode("quick"),
    "full": Mode("full", fig2_N=(50, 100, 200, 400, 800, 1600, 3200), fig2_t_run=5000.0,
                 fig3_grid=tuple(np.round(np.arange(0.05, 0.951, 0.05), 2)),
                 fig3_N=500, fig3_t_run=2000.0, fig3_asymptotic=True,
                 fig4_samples=10_000_000, conclusion_t_run=20_000.0,
                 conclusion_seeds=tuple(range(1, 11))),
}


def _paper_params(mu, nu, N=100, seed=1, **kw) -> Params:
    return Params(N=N, mu=mu, nu=nu, L=kw.pop("L", None), rho=kw.pop("rho", None),
                  g=0.01, seed=seed, t_c=T_C, **kw)


def _common_attrs(params: Params, drop=()) -> dict:
    """The parameters shared by a figure's runs, spelled as everywhere
    (:func:`grainpipe.schema.output_attrs`); ``drop`` those that vary across it."""
    return {k: v for k, v in output_attrs(params).items() if k not in drop and k != "seed"}


# ---------------------------------------------------------------------------- Fig. 1
def compute_fig1(mode: Mode, progress: bool = False):
    """Trajectories of the six parameter pairs (N = 100, L = 1, g = 0.01, uniform [0, 1]),
    a window of ``mode.fig1_window`` after the detected thermalization, plus the velocity
    populations (paper: two values at mu = nu) and the wave count of each panel."""
    import xarray as xr

    from .observables import Measurement
    from .steady import thermalize
    from .waves import WaveAnalysis

    dt = 0.05
    n = round(mode.fig1_window / dt)
    pos, overlap, nwaves, t_start = [], [], [], []
    for mu, nu in FIG1_PAIRS:
        sim = Simulation(_paper_params(mu, nu, L=1.0))
        thermalize(sim)
        t_start.append(sim.time)
        m = Measurement(sample_dt=0.1, histogram_bins=80)
        w = WaveAnalysis()
        w.start(sim, 0.1, stride=2)
        m.compute(sim, mode.fig1_measure, on_chunk=w.feed)
        overlap.append(m.two_populations["overlap"])
        nwaves.append(w.n_waves)
        s = sim.sample(dt, n, snapshots=True)
        pos.append(s.positions)
    time_rel = dt * np.arange(1, n + 1)
    return xr.Dataset(
        {"position": (("panel", "time", "grain"), np.array(pos),
                      {"units": "length", "long_name": "position wrapped into [0, L)"}),
         "window_start": ("panel", np.array(t_start) + mode.fig1_measure,
                          {"long_name": "absolute time of the window start"}),
         "population_overlap": ("panel", overlap,
                                {"long_name": "overlap of the last-below / last-above "
                                              "velocity populations"}),
         "n_waves": ("panel", nwaves, {"long_name": "mean number of waves"})},
        coords={"panel": list("abcdef"), "time": ("time", time_rel, {"units": "time"}),
                "grain": np.arange(100),
                "mu": ("panel", [p[0] for p in FIG1_PAIRS]),
                "nu": ("panel", [p[1] for p in FIG1_PAIRS])},
        attrs={**_common_attrs(_paper_params(0.5, 0.9, L=1.0), drop=("mu", "nu")),
               "sample_dt": dt, "measure_time": mode.fig1_measure,
               "description": "Fig. 1 trajectories"})


# ---------------------------------------------------------------------------- Fig. 2
def compute_fig2(mode: Mode, store: Path, workers: int | None = None,
                 progress: bool = False, accept_old: bool = False):
    """N_w and mean velocity against N at rho = 100 for three flocculent pairs."""
    import xarray as xr

    points = [{"mu": mu, "nu": nu, "N": N, "rho": 100.0, "g": 0.01,
               "seed": point_seed(1, mu, nu, N), "t_run": mode.fig2_t_run, "t_c": T_C}
              for mu, nu in FIG2_PAIRS for N in mode.fig2_N]
    entries = run_points(measure_point, points, store, workers=workers,
                         cost=lambda p: p["N"], progress=progress, desc="fig2",
                         accept_old=accept_old)
    keys = ["grains_per_wave", "grains_per_wave_err", "mean_velocity",
            "mean_velocity_err", "n_waves", "flow_rate", "wave_velocity", "steady",
            "t_therm"]
    shape = (len(FIG2_PAIRS), len(mode.fig2_N))
    data = {k: np.full(shape, np.nan) for k in keys}
    for e in entries:
        p = e["point"]
        i = FIG2_PAIRS.index((p["mu"], p["nu"]))
        j = mode.fig2_N.index(p["N"])
        if e.get("ok"):
            for k in keys:
                data[k][i, j] = e["result"].get(k, np.nan)
    return xr.Dataset({k: (("pair", "N"), v) for k, v in data.items()},
                      coords={"pair": [f"({mu:g}, {nu:g})" for mu, nu in FIG2_PAIRS],
                              "N": list(mode.fig2_N),
                              "mu": ("pair", [p[0] for p in FIG2_PAIRS]),
                              "nu": ("pair", [p[1] for p in FIG2_PAIRS])},
                      attrs={**_common_attrs(_paper_params(0.5, 0.9, rho=100.0),
                                             drop=("mu", "nu", "grains", "length")),
                             "t_run": mode.fig2_t_run,
                             "failed": sum(not e.get("ok") for e in entries)})


# ---------------------------------------------------------------------------- Fig. 3
def compute_fig3(mode: Mode, store: Path, workers: int | None = None,
                 progress: bool = False, accept_old: bool = False):
    """N_w and flow rate over the (mu, nu) plane at rho = 100 (asymptotic N in full mode)."""
    import xarray as xr

    grid = list(mode.fig3_grid)
    if mode.fig3_asymptotic:
        func = asymptotic_point
        points = [{"mu": mu, "nu": nu, "N0": mode.fig3_N, "N_max": 4000, "rho": 100.0,
                   "g": 0.01, "seed": 1, "t_run": mode.fig3_t_run, "t_c": T_C}
                  for mu in grid for nu in grid]
    else:
        func = measure_point
        points = [{"mu": mu, "nu": nu, "N": mode.fig3_N, "rho": 100.0, "g": 0.01,
                   "seed": point_seed(1, mu, nu, mode.fig3_N), "t_run": mode.fig3_t_run,
                   "t_c": T_C} for mu in grid for nu in grid]
    # small mu and nu -> 1 are the slow corners (many collisions per grain)
    entries = run_points(func, points, store, workers=workers,
                         cost=lambda p: p["nu"] / max(p["mu"], 0.05), progress=progress,
                         desc="fig3", accept_old=accept_old)
    keys = ["grains_per_wave", "grains_per_wave_err", "flow_rate", "flow_rate_err",
            "n_waves", "wave_velocity", "mean_velocity", "collision_rate", "N_used",
            "converged", "steady", "windows", "t_therm", "flow_rate_drift",
            "flow_rate_drift_err", "elastic_events"]
    data = {k: np.full((len(grid), len(grid)), np.nan) for k in keys}
    regime = np.full((len(grid), len(grid)), "", dtype=object)
    for e in entries:
        p = e["point"]
        i, j = grid.index(p["mu"]), grid.index(p["nu"])
        if e.get("ok"):
            r = e["result"]
            defaults = {"N_used": p.get("N", np.nan), "converged": 1.0}
            for k in keys:
                data[k][i, j] = float(r.get(k, defaults.get(k, np.nan)))
            regime[i, j] = r.get("regime", "")
    ds = xr.Dataset({k: (("mu", "nu"), v) for k, v in data.items()},
                    coords={"mu": grid, "nu": grid},
                    attrs={**_common_attrs(_paper_params(0.5, 0.9, rho=100.0),
                                           drop=("mu", "nu", "grains", "length")),
                           "t_run": mode.fig3_t_run, "asymptotic": int(mode.fig3_asymptotic),
                           "failed": sum(not e.get("ok") for e in entries)})
    ds["regime"] = (("mu", "nu"), regime.astype(str))
    return ds


# ---------------------------------------------------------------------------- Fig. 4
def compute_fig4(mode: Mode, progress: bool = False):
    """Density power spectrum of the Fig. 1d system (window L/10, 10 samples per time)."""
    import xarray as xr

    from .spectrum import DensitySpectrum
    from .steady import thermalize

    sim = Simulation(_paper_params(0.30, 0.85, L=1.0))
    thermalize(sim)
    f_lo, f_hi = 0.25, 2.5
    spec = DensitySpectrum(0.1, 200, fit_range=(f_lo, f_hi)).compute(
        sim, mode.fig4_samples * 0.1)
    a, da = spec.exponent, spec.exponent_err
    return xr.Dataset(
        {"power": ("frequency", spec.power, {"units": "count^2 time"}),
         "power_err": ("frequency", spec.power_err)},
        coords={"frequency": ("frequency", spec.frequency, {"units": "1/time"})},
        attrs={**_common_attrs(_paper_params(0.30, 0.85, L=1.0)), "window": "[0, L/10)",
               "sample_dt": 0.1, "samples": mode.fig4_samples, "segments": 200,
               "mean_count": spec.mean_count, "peaks": spec.peaks(),
               "exponent": a, "exponent_err": da, "fit_f_min": f_lo, "fit_f_max": f_hi})


# ---------------------------------------------------------------------------- conclusion
def compute_conclusion(mode: Mode, store: Path, workers: int | None = None,
                       progress: bool = False, accept_old: bool = False):
    """Flow rate at mu = 0.3 for nu = 0.5 and 0.7 (N = 1000, rho = 100), over seeds."""
    import xarray as xr

    nus = (0.5, 0.7)
    points = [{"mu": 0.3, "nu": nu, "N": mode.conclusion_N, "rho": 100.0, "g": 0.01,
               "seed": seed, "t_run": mode.conclusion_t_run, "t_c": T_C, "waves": False}
              for nu in nus for seed in mode.conclusion_seeds]
    entries = run_points(measure_point, points, store, workers=workers, progress=progress,
                         desc="conclusion", accept_old=accept_old)
    q = np.full((2, len(mode.conclusion_seeds)), np.nan)
    for e in entries:
        if e.get("ok"):
            p = e["point"]
            q[nus.index(p["nu"]), mode.conclusion_seeds.index(p["seed"])] = \
                e["result"]["flow_rate"]
    return xr.Dataset({"flow_rate": (("nu", "seed"), q)},
                      coords={"nu": list(nus), "seed": list(mode.conclusion_seeds)},
                      attrs={**_common_attrs(_paper_params(0.3, 0.5, N=mode.conclusion_N,
                                                           rho=100.0), drop=("nu",)),
                             "t_run": mode.conclusion_t_run})


FIGURES = ("fig1", "fig2", "fig3", "fig4", "conclusion")


def _point_cost(N: float, t_run: float, waves: bool = True) -> float:
    """Rough CPU seconds of one measure_point, from this project's 2-core machine: ~1e7
    collisions per second, ~2 collisions per grain and time unit at rho = 100, snapshots
    ~1e-8 s per grain, compiled wave tracking ~2e-5 s + 5e-8 s per grain per tracked
    snapshot (measured: 1.2 s for N = 1600 and 1e4 snapshots, collisions included)."""
    t_total = t_run + 400.0
    events = N * 2.0 * t_total / 2
    cost = events / 1e7
    if waves:  # snapshots every 0.1, tracking every 0.2
        cost += (t_run / 0.1) * 1e-8 * N + (t_run / 0.2) * (5e-8 * N + 2e-5)
    return cost


def estimate_cost(mode: str, only=FIGURES, workers: int | None = None) -> str:
    """One line stating what a mode will cost, printed before it starts."""
    import os

    m = MODES[mode]
    w = workers or os.cpu_count() or 1
    cost = 0.0
    if "fig1" in only:
        cost += 6 * _point_cost(100, 2000.0)
    if "fig2" in only:
        cost += len(FIG2_PAIRS) * sum(_point_cost(N, m.fig2_t_run) for N in m.fig2_N) / w
    if "fig3" in only:
        per = (sum(_point_cost(N, m.fig3_t_run) for N in (500, 1000, 2000, 4000))
               if m.fig3_asymptotic else _point_cost(m.fig3_N, m.fig3_t_run))
        cost += len(m.fig3_grid) ** 2 * per / w
    if "fig4" in only:
        cost += m.fig4_samples / 1e6 * 1.5
    if "conclusion" in only:
        cost += 2 * len(m.conclusion_seeds) * _point_cost(m.conclusion_N,
                                                         m.conclusion_t_run, False) / w
    hours = cost / 3600
    span = (f"{max(cost / 60, 1):.0f} minute(s)" if hours < 1 else f"{hours:.1f} hours")
    return (f"grainpipe: {mode} reproduction of {', '.join(only)}: expected about {span} "
            f"on {w} worker(s) (a rough estimate from typical collision rates; points at "
            "small mu or nu near 1 can cost several times more). "
            "Interrupt at any time: rerunning the same command resumes.")


def reproduce(out: str | Path, mode: str = "quick", *, only: tuple[str, ...] = FIGURES,
              workers: int | None = None, progress: bool = False, log=print,
              accept_old: bool = False) -> dict:
    """Compute, plot and report; returns the paths written.

    Finished points are kept in ``out/points/``, finished datasets as ``out/*.nc``: a rerun
    of an interrupted reproduction continues where it stopped. Points and datasets of
    another grainpipe version are recomputed (with a message), unless ``accept_old``.
    """
    import xarray as xr

    from . import figures as F

    if mode not in MODES:
        raise ParameterError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    bad = set(only) - set(FIGURES)
    if bad:
        raise ParameterError(f"unknown figure(s) {', '.join(sorted(bad))}; allowed: "
                             f"{', '.join(FIGURES)}")
    m = MODES[mode]
    out = make_dir(out, "the output directory")
    check_writable(out, "the reproduction")  # before anything is computed
    store = out / "points" / mode
    written: dict[str, list[str]] = {}
    timings: dict[str, float] = {}
    data = {}
    meta = metadata(_paper_params(0.5, 0.6), mode=mode)
    builders = {
        "fig1": lambda: compute_fig1(m, progress),
        "fig2": lambda: compute_fig2(m, store / "fig2", workers, progress, accept_old),
        "fig3": lambda: compute_fig3(m, store / "fig3", workers, progress, accept_old),
        "fig4": lambda: compute_fig4(m, progress),
        "conclusion": lambda: compute_conclusion(m, store / "conclusion", workers, progress,
                                                 accept_old),
    }
    marks = [(letter, mu, nu) for letter, (mu, nu) in zip("abcdef", FIG1_PAIRS, strict=True)]
    for name in only:
        path = out / f"{name}.nc"
        t0 = time.perf_counter()
        cached = None
        if path.exists():
            with xr.open_dataset(path, engine="h5netcdf") as ds:
                cached = ds.load()
            made_by = cached.attrs.get("grainpipe_version", "before 0.3.0")
            if made_by != __version__ and not accept_old:
                log(f"{name}: {path} was computed by grainpipe {made_by}; recomputing it "
                    f"with {__version__} (--accept-old-points would reuse it)")
                cached = None
        if cached is not None:
            data[name] = cached
            log(f"{name}: reusing {path}")
            timings[name] = float(cached.attrs.get("wall_s", math.nan))
        else:
            log(f"{name}: computing ({mode})")
            ds = builders[name]()
            timings[name] = time.perf_counter() - t0
            ds.attrs.update({k: v for k, v in meta.items() if k in
                             ("grainpipe_version", "command", "created", "mode")})
            ds.attrs["wall_s"] = timings[name]  # the time it took, kept for resumed reports
            write_netcdf_atomic(ds, path, what="figure data",
                                safe=f"the finished points are kept in {store}/; free "
                                     "space and rerun the same command")
            data[name] = ds
        if name != "conclusion":
            fig = {"fig1": F.figure1, "fig2": F.figure2,
                   "fig3": lambda d: F.figure3(d, marks), "fig4": F.figure4}[name](data[name])
            written[name] = [*F.save(fig, out / name), str(path)]
        else:
            written[name] = [str(path)]
    if set(FIGURES) <= set(data):
        rows = claims(data["fig1"], data["fig2"], data["fig3"], data["fig4"],
                      data["conclusion"], mode)
        written["report"] = [str(p) for p in write_report(out, rows, m.name, timings, T_C)]
        written["report"].append(str(write_report_html(
            out, rows, m.name, T_C, intro="Every claim of Ellingsen, Gjerden, Grøva & "
            "Hansen, arXiv:1001.0669, with our measurement; each figure beside its claims "
            "and linked to its data.")))
    return written
