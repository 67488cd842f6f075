"""The atlas's point function: one steady-state measurement with the density field and
the coldness of the flow, cold or warm started, its final state kept for the next
doubling of N. Module level and with JSON arguments, so that process pools and Dask run it
and the point store keys it.
"""

from __future__ import annotations

import io
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..schema import by_key

__all__ = ["atlas_point", "late_point", "state_path"]

#: the result keys an atlas point keeps (besides the warm-start bookkeeping)
KEEP = ("mu", "nu", "grains", "t_c", "tc_rule", "mu_law", "nu_law", "drag", "masses", "seed",
        "t_therm", "t_steady", "steady", "t_run", "windows", "events", "events_total",
        "elastic_events", "flow_rate",
        "flow_rate_err", "collision_rate", "collision_rate_err", "n_waves", "n_waves_err",
        "grains_per_wave", "grains_per_wave_err", "wave_velocity", "wave_size",
        "wave_fraction", "regime", "flow_rate_drift", "flow_rate_drift_err",
        "n_waves_drift", "n_waves_drift_err", "drift_z", "fano", "fano_err",
        "structure_low_k", "windows_fano", "neighbour_speed", "velocity_spread",
        "cold_ratio", "start", "wall_s", "errors_reliable")


def state_path(store: str | os.PathLike, key: str) -> Path:
    """Where the final state of the point with store key ``key`` is kept."""
    return Path(store) / "states" / f"{key}.npz"


def _save_state(path: Path, sim) -> None:
    x, v = sim.state
    _savez(path, x=x, v=v, N=sim.params.N, L=sim.params.L)


def save_waypoint(path: str | os.PathLike, sim) -> None:
    """Keep the state of ``sim`` (run from the paper's start) at its present time in
    ``path``, with the run's parameters and the time: a later run of the same
    trajectory to that time starts there instead (:func:`load_waypoint`)."""
    x, v = sim.state
    _savez(Path(path), x=x, v=v, t=float(sim.time), trajectory=_trajectory(sim.params))


def _trajectory(params) -> str:
    return json.dumps(params.to_dict(), sort_keys=True)


def _savez(path: Path, **arrays) -> None:
    """``np.savez`` to ``path`` atomically (:func:`grainpipe.files.write_bytes_atomic`:
    never half a file)."""
    from ..files import write_bytes_atomic

    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_bytes_atomic(path, buf.getvalue(), what="atlas state")


def load_waypoint(path: str | os.PathLike | None, params,
                  t: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The positions and velocities kept in ``path`` (:func:`save_waypoint`) if they are
    the state at time ``t`` of the run from the paper's start under ``params``, else
    None (no file, another run or another time)."""
    if path is None or not Path(path).exists():
        return None
    try:
        with np.load(path) as z:
            if float(z["t"]) != t or str(z["trajectory"]) != _trajectory(params):
                return None
            return np.array(z["x"]), np.array(z["v"])
    except (OSError, ValueError, KeyError):
        return None


def atlas_point(mu: float, nu: float, N: int, rho: float = by_key("density").default_for(
                "sweep"), g: float = by_key("gravity").default, seed: int = 1,
                t_run: float = 1000.0, t_c: float = by_key("t_c").default,
                tc_rule: str = "elastic", t_therm_max: float | None = None,
                target_rel_err: float | None = None, waves: bool = True,
                density: bool = True, warm: bool = False, warm_from: str | None = None,
                save_state: str | None = None, mu_law: str = "constant",
                nu_law: str = "constant", drag: str = "0", masses: str = "equal",
                t_min: float = 0.0, t_from: float = 0.0,
                waypoint: str | None = None) -> dict:
    """One measurement of the atlas.

    Parameters
    ----------
    mu, nu, N, rho, g, seed, t_c, tc_rule
        The model (:class:`grainpipe.params.Params`; the paper's start when cold).
    t_run, t_therm_max, target_rel_err
        As :func:`grainpipe.experiment.run_experiment` (drift-tested windows, early
        stopping by the error bar).
    waves, density
        Track density waves; measure the density field and the coldness of the flow.
    warm : bool
        Start from two copies end to end (:func:`grainpipe.warm.doubled`) of the state at
        ``N / 2`` grains kept in ``warm_from`` (:func:`state_path`); a missing file gives a
        cold start, recorded in ``start``. A parameter of the point (part of its store
        key: warm and cold starts can end in different states); ``warm_from`` only says
        where the file is.
    save_state : path, optional
        Keep the final state here, for the next doubling.
    mu_law, nu_law, drag, masses
        The physics beyond the paper's model (:class:`grainpipe.params.Params`; the
        laws' ``E`` is the point's ``mu`` / ``nu``). Given by the atlas only where they
        differ from these defaults, so that the paper's points keep their store keys.
    t_min : float
        Run at least until this time (natural units) before the detection of the steady
        state starts: for a site whose early steady value did not last (the plane's late
        check, :func:`grainpipe.atlas.run.compute_plane`). Given only where nonzero.
    t_from : float
        Run to this time (natural units) first, then measure as a fresh run started from
        the state reached there (its clock, and so its thermalization budget and
        ``t_therm``, counted from ``t_from``): the measurement again of a site whose
        value did not last to the late check of its last level
        (:func:`grainpipe.atlas.ladder.run_asymptotic`, ``late_retry``). The result has
        ``t_from``. Given only where nonzero; not with ``warm``.
    waypoint : path, optional
        With ``t_from``: the state of this run at ``t_from`` (:func:`save_waypoint`,
        kept there by its late check, :func:`late_point`, or by an earlier measurement
        from ``t_from``); the run starts there if it is this run's state at that time
        (the same state the run to ``t_from`` reaches, bitwise), else runs there and
        keeps it. Not part of the point's store key; the result has
        ``from_waypoint: True`` where it was used (``wall_s`` then leaves out the run
        to ``t_from``).

    Returns
    -------
    dict
        The kept result keys (``KEEP``) of the run; ``wall_s`` includes the run to
        ``t_from`` or ``t_min`` (in this process: after a resume, the part before it is
        left out) and the thermalization before a resume.
    """
    from ..experiment import run_experiment
    from ..params import Params
    from ..simulation import Simulation

    params = Params(N=N, mu=mu, nu=nu, rho=rho, g=g, seed=seed, t_c=t_c, tc_rule=tc_rule,
                    mu_law=mu_law, nu_law=nu_law, drag=drag, masses=masses)
    if t_from > 0 and warm:
        raise ParameterError("atlas_point: t_from is for cold starts, not with warm")
    checkpoints = loaded = None
    if save_state is not None:  # the long parts resume after an interruption
        from ..resume import Checkpoints

        checkpoints = Checkpoints(
            Path(save_state).with_suffix(""),
            {"mu": mu, "nu": nu, "N": N, "rho": rho, "g": g, "seed": seed, "t_run": t_run,
             "t_c": t_c, "tc_rule": tc_rule, "t_therm_max": t_therm_max,
             "target_rel_err": target_rel_err, "waves": waves, "density": density,
             "warm": warm, "mu_law": mu_law, "nu_law": nu_law, "drag": drag,
             "masses": masses, "t_min": t_min, "t_from": t_from})
        loaded = checkpoints.load()
    if loaded is not None:
        sim, saved, arrays = loaded
        start = saved["start"]
        resume = None if saved["phase"] == "pre" else (saved, arrays)
    else:
        sim, start = _start(params, N, seed, warm, warm_from)
        resume = None
    wall0 = time.perf_counter()
    kept = load_waypoint(waypoint, params, t_from) if t_from > 0 and resume is None \
        else None
    try:
        if kept is not None:  # the state at t_from, kept by a run of this trajectory
            sim = Simulation.from_state(params, *kept)
        elif resume is None:  # the run to t_from or t_min, saved on the way
            target = t_from if t_from > 0 else t_min
            while sim.time < target:
                sim.run(min(sim.time + 0.05 * target, target))
                if checkpoints is not None:
                    checkpoints.offer(sim, lambda: ({"phase": "pre", "start": start}, {}))
            if t_from > 0:
                if waypoint is not None:
                    save_waypoint(Path(waypoint), sim)
                sim = Simulation.from_state(params, *sim.state)
        wall_pre = time.perf_counter() - wall0
        r = run_experiment(params, "auto", t_run, waves=waves, density=density, sim=sim,
                           t_therm_max=t_therm_max, target_rel_err=target_rel_err,
                           start=start, checkpoints=checkpoints, resume=resume)
    except Exception:  # a CollapseError would only come again: nothing to resume
        if checkpoints is not None:
            checkpoints.discard()
        raise
    if save_state is not None:
        _save_state(Path(save_state), sim)
    if checkpoints is not None:
        checkpoints.discard()
    d = r.to_dict()
    d["wall_s"] += wall_pre  # (the run to t_from or t_min in this process included)
    out = {k: d[k] for k in KEEP if d.get(k) is not None}
    # the end of the transient: MSER's cut when the first window passed, else the start of
    # the first window that passed (an upper bound, at the resolution of the windows)
    steady_at = d["t_steady"] if d["windows"] == 1 and d["t_steady"] is not None \
        else d["t_therm"]
    out["t_transient"] = steady_at
    if t_from > 0:
        out["t_from"] = float(t_from)
    if kept is not None:
        out["from_waypoint"] = True
    return out


def _start(params, N: int, seed: int, warm: bool, warm_from: str | None):
    """The simulation an atlas point starts from, and how it was made."""
    from ..simulation import Simulation
    from ..warm import doubled

    sim, start = None, "cold"
    if warm and warm_from is not None:
        path = Path(warm_from)
        if path.exists():
            with np.load(path) as z:
                if int(z["N"]) * 2 == N and math.isclose(float(z["L"]) * 2, params.L):
                    half = Simulation.from_state(params.replace(N=N // 2), z["x"], z["v"])
                    sim = doubled(half, seed=seed)
                    start = f"warm: two copies of the steady state at N = {N // 2}"
        if sim is None:
            start = "cold (no state to start from)"
        else:  # the doubled state under exactly these parameters
            sim = Simulation.from_state(params, *sim.state)
    if sim is None:
        sim = Simulation(params)
    return sim, start


def late_point(mu: float, nu: float, N: int, seed: int, t_end: float, window: float,
               rho: float = by_key("density").default_for("sweep"),
               g: float = by_key("gravity").default, t_c: float = by_key("t_c").default,
               tc_rule: str = "elastic", mu_law: str = "constant",
               nu_law: str = "constant", drag: str = "0", masses: str = "equal",
               checkpoint: str | None = None, waypoint: str | None = None,
               extend: str | None = None) -> dict:
    """The atlas's late check of a site: the run of one of its points continued from the
    same start to ``t_end``, its flow rate -<v> / sqrt(g / rho) averaged over consecutive
    windows of ``window`` time units (sampled every 2.5), so that the value measured
    early can be compared with what the flow does late
    (:func:`grainpipe.atlas.analysis.late_check`).

    ``checkpoint``: the stem of its checkpoints (:class:`grainpipe.resume.Checkpoints`,
    saved between windows every 10 minutes, removed at the end; not part of the point's
    store key): interrupted and run again, it goes on from the last one, to the same
    windows. ``waypoint``: where to keep its state at ``t_end / 2``
    (:func:`save_waypoint`), from which the site's measurement again from there
    (:func:`atlas_point`, ``t_from``) starts instead of running there itself; not part
    of the key either. ``extend``: the stem of an exact checkpoint of this trajectory's
    longest late run so far (:class:`grainpipe.resume.Checkpoints`, phase ``"late
    end"``; the same start and window, any ``t_end``): a run to a later ``t_end`` goes
    on from it (its windows so far taken from it), bitwise the run from the start, and
    the run that ends latest keeps its end there; not part of the key.

    Returns
    -------
    dict
        ``t`` (the windows' ends) and ``flow`` (their mean flow rates), lists of floats;
        ``events``, ``wall_s``.
    """
    from ..params import Params
    from ..resume import Checkpoints
    from ..simulation import Simulation

    p = Params(N=N, mu=mu, nu=nu, rho=rho, g=g, seed=seed, t_c=t_c, tc_rule=tc_rule,
               mu_law=mu_law, nu_law=nu_law, drag=drag, masses=masses)
    run = {"late": True, "mu": mu, "nu": nu, "N": N, "seed": seed, "window": window,
           "rho": rho, "g": g, "t_c": t_c, "tc_rule": tc_rule, "mu_law": mu_law,
           "nu_law": nu_law, "drag": drag, "masses": masses}
    n_windows = round(t_end / window)
    ck = loaded = None
    if checkpoint is not None:
        ck = Checkpoints(checkpoint, {**run, "t_end": t_end})
        loaded = ck.load()
    ends = Checkpoints(extend, run) if extend is not None else None
    end = ends.load() if ends is not None else None
    longer = end is not None and len(end[1]["flows"]) > n_windows  # not to be cut short
    if loaded is None and end is not None and not longer:
        loaded = end  # this trajectory's longest late run so far: go on from its end
    t0 = time.perf_counter()
    if loaded is not None:
        sim, saved, _ = loaded
        flows = list(saved["flows"])
        t0 -= saved["wall_s"]
    else:
        sim, flows = Simulation(p), []
    unit = math.sqrt(p.g / p.rho)
    per = max(1, round(window / 2.5))
    def keep_waypoint() -> None:
        if waypoint is not None and sim.time == t_end / 2:
            save_waypoint(Path(waypoint), sim)

    keep_waypoint()  # (a run gone on from a shorter one's end may start there)
    try:
        for _ in range(len(flows), n_windows):
            s = sim.sample(window / per, per)
            flows.append(float(-s.momentum.mean() / N / unit))
            keep_waypoint()
            if ck is not None:
                ck.offer(sim, lambda: ({"phase": "late", "flows": flows,
                                        "wall_s": time.perf_counter() - t0}, {}))
    except Exception:
        if ck is not None:
            ck.discard()
        raise
    if ends is not None and not longer:
        ends.save(sim, {"phase": "late end", "flows": flows,
                        "wall_s": time.perf_counter() - t0})
    if ck is not None:
        ck.discard()
    return {"t": [window * (k + 1) for k in range(len(flows))], "flow": flows,
            "events": int(sim.events), "wall_s": time.perf_counter() - t0}
