"""Computing the atlas's parts (:data:`grainpipe.atlas.modes.PARTS`): the cuts and the
plane as ladders (:func:`grainpipe.atlas.ladder.run_asymptotic`), the transition, the
regularisation study and the warm check as resumable point batches; what they still
cost (:func:`estimate_cost`).

Every measurement goes through :func:`grainpipe.executor.run_points` into a point store
under ``DIR/points/MODE/PART/``, so an interrupted atlas resumes with the same command and
loses at most the points in flight; the final states kept for warm starts are beside them
(``states/``). Each part's data is also saved as ``DIR/atlas_PART.nc``.
"""

from __future__ import annotations

import math
import time
from functools import partial
from pathlib import Path

import numpy as np

from ..executor import run_points
from ..schema import by_key
from ..store import make_dir, point_key, point_seed
from . import analysis as A
from .ladder import run_asymptotic
from .levels import _slowness
from .modes import (
    CUT_AXES,
    PARTS,
    RHO,
    VELOCITY_UNIT,
    AtlasMode,
    G,
    _diagonal_seeds,
    _sites,
    ladder_sites,
)
from .outlook import _late_rate, _outlook, fmt_duration
from .points import atlas_point, state_path

__all__ = ["compute_cuts", "compute_plane", "compute_regularisation", "compute_transition",
           "compute_warm_check", "cuts_outlook", "estimate_cost", "left_outlook",
           "part_builders", "plane_outlook", "stored_parts"]


def _json_point(mu: float, nu: float, site: dict) -> dict:
    """An atlas.json point: the last level, a lower bound on N_w where not converged."""
    lv = site["levels"]
    if not lv:
        return {"mu": mu, "nu": nu, "N": None, "converged": False,
                "grains_per_wave": math.nan, "grains_per_wave_err": math.nan,
                "flow_rate": math.nan, "flow_rate_err": math.nan, "t_therm": math.nan,
                "t_c": math.nan, "reason": site["reason"],
                "pending_N": site.get("pending_N"), "levels": [],
                **({"late": site["late"]} if "late" in site else {})}
    last = lv[-1]
    return {
        "mu": mu, "nu": nu, "N": last["grains"], "converged": site["converged"],
        "grains_per_wave": last.get("grains_per_wave", math.nan),
        "grains_per_wave_err": last.get("grains_per_wave_err", math.nan),
        "flow_rate": last.get("flow_rate", math.nan),
        "flow_rate_err": last.get("flow_rate_err", math.nan),
        # the end of the cold start's transient (N0, from the paper's start)
        "t_therm": lv[0].get("t_transient", lv[0].get("t_therm", math.nan)),
        "t_therm_final": last.get("t_therm", math.nan),
        "wave_velocity": last.get("wave_velocity", math.nan),
        "wave_size": last.get("wave_size", math.nan),
        "collision_rate": last.get("collision_rate", math.nan),
        "fano": last.get("fano", math.nan), "cold_ratio": last.get("cold_ratio", math.nan),
        "steady": bool(last.get("steady")), "reason": site["reason"],
        "pending_N": site.get("pending_N"), "t_c": last.get("t_c", math.nan),
        "free_fall_ratio": A.free_fall(last.get("flow_rate", math.nan), last["grains"], RHO,
                                       G),
        "free_fall": A.in_free_fall(lv, RHO, G),
        **({k: last[k] for k in ("seeds", "seed_spread", "run_err") if k in last}),
        **({"late": site["late"]} if "late" in site else {}),
        **({"scatter": site["scatter"]} if "scatter" in site else {}),
        **({"last_late": site["last_late"]} if "last_late" in site else {}),
        **({"late_retry": site["late_retry"]} if "late_retry" in site else {}),
        "levels": [{"N": r["grains"], "t_c": r.get("t_c"),
                    **({"t_from": r["t_from"]} if r.get("t_from") else {}),
                    "grains_per_wave": r.get("grains_per_wave"),
                    "flow_rate": r.get("flow_rate"), "steady": bool(r.get("steady")),
                    "free_fall_ratio": A.free_fall(r.get("flow_rate", math.nan),
                                                   r["grains"], RHO, G),
                    "t_therm": r.get("t_therm"), "t_therm_max": r.get("t_therm_max"),
                    "start": r.get("start"), "wall_s": r.get("wall_s"),
                    "events": r.get("events_total"),
                    **({"seed_flow_rates": r["seed_flow_rates"],
                        "seed_free_fall_ratios": [A.free_fall(q, r["grains"], RHO, G)
                                                  for q in r["seed_flow_rates"]]}
                       if r.get("seed_flow_rates") else {})} for r in lv],
    }


def compute_cuts(mode: AtlasMode, store: Path, only=None, **run) -> dict:
    """The three divergence cuts: asymptotic points and power-law fits of N_w and of the
    cold start's thermalization time. ``only``: the sites computed (:func:`_split`)."""
    sites = _sites(mode)
    unique = ladder_sites(mode, "cuts")  # (the cuts share points)
    warm = {(mu, nu) for c, mu, nu in sites if c in mode.warm_cuts}
    res: dict = {}
    for part, r in _split(unique, only, run):
        res |= run_asymptotic(part, store, warm=warm, N0=mode.N0, desc="cuts",
                              shared=(Path(store).parent / "plane",), **_ladder_args(mode),
                              **r)
    reg = _cut_regularisation(mode, store, res, only, **run)
    cuts = []
    for cut, (fixed, _values) in mode.cuts.items():
        fixed_name, _var = CUT_AXES[cut]
        pts = [_json_point(mu, nu, res[(mu, nu)]) | {"regularisation": reg.get((mu, nu))}
               for c, mu, nu in sites if c == cut]
        x = [(1.0 - p["nu"]) if cut == "nu_to_1" else p["mu"] for p in pts]
        law = "(1 - nu)^-a" if cut == "nu_to_1" else "mu^-a"
        fit = A.cut_fit(x, pts, law=f"N_w ~ {law}")
        fit_t = A.fit_power_law(x, [p["t_therm"] for p in pts], None,
                                law=f"t_therm ~ {law}")
        cuts.append({"name": cut, fixed_name: fixed, "points": pts,
                     "fit": fit,
                     "fit_t_therm": fit_t})
    return {"cuts": cuts}


def _cut_regularisation(mode: AtlasMode, store: Path, res: dict, only=None, **run) -> dict:
    """Every cut point at its last N (at most ``cut_regularisation_N``) with the mode's
    other regularisations, cold-started, against the default's result at that N: how its
    flow rate and N_w move, and whether they depend on it
    (:func:`grainpipe.atlas.analysis.depends_on_regularisation`)."""
    if not mode.cut_regularisation:
        return {}
    specs, base = [], {}
    for (mu, nu), site in res.items():
        lv = [r for r in site["levels"] if r["grains"] <= mode.cut_regularisation_N]
        if not lv:
            continue
        base[(mu, nu)] = lv[-1]
        for t_c, rule in mode.cut_regularisation:
            specs.append((mu, nu, lv[-1]["grains"], t_c, rule))
    def t_min(mu, nu):  # a site whose first value did not last: from t_min here too
        tm = (res[(mu, nu)].get("late") or {}).get("t_min")
        return {"t_min": tm} if tm else {}

    points = [{"mu": mu, "nu": nu, "N": N, "seed": point_seed(mode.seed, mu, nu), "t_c": t_c,
               "tc_rule": rule, "t_run": mode.t_run, "t_therm_max": mode.t_therm_max,
               "target_rel_err": mode.target_rel_err, **mode.point_physics(mu, nu),
               **t_min(mu, nu)}
              for mu, nu, N, t_c, rule in specs]
    entries: list = [None] * len(points)
    for part, r in _split(range(len(points)), only, run,
                          lambda i: (points[i]["mu"], points[i]["nu"])):
        got = run_points(atlas_point, [points[i] for i in part], store,
                         desc="cuts: regularisation",
                         cost=lambda p: p["N"] * _slowness(p["mu"], p["nu"]), **r)
        for i, e in zip(part, got, strict=True):
            entries[i] = e
    out: dict = {}
    for (mu, nu, N, t_c, rule), e in zip(specs, entries, strict=True):
        r = e.get("result", {}) if e.get("ok") else {}
        row = out.setdefault((mu, nu), {"N": N, "t_c": [], "tc_rule": [], "flow_rate": [],
                                        "flow_rate_err": [], "grains_per_wave": [],
                                        "grains_per_wave_err": [], "steady": [],
                                        "error": []})
        for k in ("flow_rate", "flow_rate_err", "grains_per_wave", "grains_per_wave_err"):
            row[k].append(r.get(k, math.nan))
        row["t_c"].append(t_c)
        row["tc_rule"].append(rule)
        row["steady"].append(bool(r.get("steady")))
        row["error"].append(None if e.get("ok") else e.get("error"))
    for (mu, nu), row in out.items():
        b = base[(mu, nu)]
        q = [(b.get("flow_rate", math.nan), b.get("flow_rate_err", math.nan)),
             *zip(row["flow_rate"], row["flow_rate_err"], strict=True)]
        nw = [(b.get("grains_per_wave", math.nan), b.get("grains_per_wave_err", math.nan)),
              *zip(row["grains_per_wave"], row["grains_per_wave_err"], strict=True)]
        row["default"] = {"t_c": b.get("t_c"), "flow_rate": b.get("flow_rate"),
                          "grains_per_wave": b.get("grains_per_wave"),
                          "steady": bool(b.get("steady"))}
        row["depends"] = A.depends_on_regularisation(q) or A.depends_on_regularisation(nw)
    return out


def compute_plane(mode: AtlasMode, store: Path, only=None, **run) -> dict:
    """Fig. 3 again with every grid point asymptotic (cold starts at every N: warm ones are
    unsafe in the slow corner), or a lower bound on N_w where the mode's N_max does not
    suffice; the N used at each point. ``only``: the sites computed (:func:`_split`)."""
    sites = ladder_sites(mode, "plane")
    if not sites:
        return {}
    res: dict = {}
    for part, r in _split(sites, only, run):
        res |= run_asymptotic(part, store, warm=False, N0=mode.plane_N0, desc="plane",
                              seeds=partial(_diagonal_seeds, mode.diagonal_seeds),
                              shared=(Path(store).parent / "cuts",), **_ladder_args(mode),
                              **r)
    return {"plane": [_json_point(mu, nu, res[(mu, nu)]) for mu, nu in sites]}


def _ladder_args(mode: AtlasMode) -> dict:
    """The :func:`~grainpipe.atlas.ladder.run_asymptotic` arguments of the mode that the
    cuts and the plane share (each site's ladder in one worker where it can)."""
    return {"N_max": mode.N_max, "t_run": mode.t_run, "t_therm_max": mode.t_therm_max,
            "target_rel_err": mode.target_rel_err, "seed": mode.seed,
            "physics": mode.point_physics, "collapse_t_c": mode.collapse_t_c,
            "late": mode.late_check, "scatter_seeds": mode.scatter_seeds, "by_site": True,
            "longer_t_therm": mode.longer_t_therm, "last_late": mode.last_late_check,
            "late_retry": mode.late_retry}


def _split(items: list, only, run: dict, site=lambda item: item) -> list[tuple[list, dict]]:
    """A part's items (sites, or points: ``site(item)`` their ``(mu, nu)``) with the run
    each is computed with: those at a site of ``only`` with ``run``, the others read from
    the store (``compute`` False, no progress bar), so that a run computes the sites
    picked (``grainpipe atlas --site``) and reports the rest as stored. All with ``run``
    where ``only`` is None or ``run`` computes nothing."""
    if only is None or not run.get("compute", True):
        return [(list(items), run)]
    read = {**run, "compute": False, "progress": False}
    picked = set(only)
    return [(part, r) for part, r in (([x for x in items if site(x) not in picked], read),
                                       ([x for x in items if site(x) in picked], run))
            if part]


def compute_transition(mode: AtlasMode, store: Path, **run) -> dict:
    """Fano factor along cuts across the diagonal, refined by bisection of the bracket of
    :func:`grainpipe.atlas.analysis.transition` (the largest jump of log F, or where it
    crosses half-way between its extremes if there is none), at every N of the mode; its
    decision per cut and N."""
    store = make_dir(store, "the atlas point store")
    data: dict[tuple[float, int], dict[float, dict]] = {}
    common = {"t_run": mode.transition_t_run, "t_therm_max": mode.transition_t_therm_max}

    def batch(pairs):
        points = [{"mu": mu, "nu": nu, "N": N, "seed": point_seed(mode.seed, mu, nu, N),
                   "waves": N <= 10_000, **common, **mode.point_physics(mu, nu)}
                  for mu, nu, N in pairs]
        entries = run_points(atlas_point, points, store, desc="transition",
                             cost=lambda p: p["N"], **run)
        for (mu, nu, N), e in zip(pairs, entries, strict=True):
            if e.get("ok"):
                data.setdefault((mu, N), {})[nu] = e["result"]

    coarse = []
    for mu in mode.transition_mus:
        n = round(2 * mode.transition_half / mode.transition_step)
        nus = [round(mu - mode.transition_half + i * mode.transition_step, 6)
               for i in range(n + 1)]
        coarse += [(mu, nu, N) for N in mode.transition_N for nu in nus if 0 <= nu <= 1]
    batch(coarse)
    for _ in range(mode.transition_refine):
        more = []
        for (mu, N), pts in data.items():
            nus = sorted(pts)
            nxt = A.refine_between(nus, [pts[v]["fano"] for v in nus])
            if nxt is not None and nxt not in pts:
                more.append((mu, nxt, N))
        if not more:
            break
        batch(more)
    entries, curves = [], []
    for (mu, N), pts in sorted(data.items()):
        nus = sorted(pts)
        c = {"mu": mu, "N": N, "nu": nus, "fano": [pts[v]["fano"] for v in nus],
             "fano_err": [pts[v].get("fano_err", math.nan) for v in nus],
             "steady": [bool(pts[v].get("steady")) for v in nus]}
        c |= {k: [pts[v].get(k, math.nan) for v in nus]
              for k in ("t_therm", "n_waves", "cold_ratio", "flow_rate")}
        t = A.transition(nus, c["fano"], step=mode.transition_step)
        t |= A.cold_crossing(nus, c["cold_ratio"])
        t["above"] = A.above_diagonal(mu, nus, c["fano"], c["fano_err"], c["steady"],
                                      c["t_therm"])
        entries.append({"mu": mu, "N": N, **t,
                        "steady_fraction": float(np.mean(c["steady"]))})
        curves.append(c)
    return {"transition": entries, "transition_curves": curves}


def compute_regularisation(mode: AtlasMode, store: Path, **run) -> dict:
    """Flow rate, N_w, collision rate and coldness against the TC duration (and the rule
    that keeps the wall's nu) at a few points, and a coarse map of where the flow rate
    depends on it."""
    store = make_dir(store, "the atlas point store")
    specs = []  # (part, mu, nu, N, t_c, rule, physics): the study's points, the map's
    for mu, nu in mode.regularisation_points:
        phys = mode.point_physics(mu, nu)
        for t_c in mode.regularisation_t_c:
            specs.append(("point", mu, nu, mode.regularisation_N, t_c, "elastic", phys))
        specs.append(("point", mu, nu, mode.regularisation_N, mode.regularisation_t_c[-1],
                      "mu", phys))
        for v0 in mode.regularisation_v0:  # McNamara's law on mu instead of the TC model
            law = f"mcnamara:{mu!r},{v0 * VELOCITY_UNIT!r}"
            specs.append(("point", mu, nu, mode.regularisation_N, 0.0, "elastic",
                          phys | {"mu_law": law}))
        for gamma in mode.regularisation_drag:  # a continuous dissipation
            specs.append(("point", mu, nu, mode.regularisation_N, by_key("t_c").default,
                          "elastic", phys | {"drag": f"{gamma!r}"}))
    for mu in mode.map_grid:
        for nu in mode.map_grid:
            for t_c in mode.map_t_c:
                specs.append(("map", mu, nu, mode.map_N, t_c, "elastic",
                              mode.point_physics(mu, nu)))
    points = [{"mu": mu, "nu": nu, "N": N, "seed": point_seed(mode.seed, mu, nu, N),
               "t_c": t_c, "tc_rule": rule, "t_run": mode.regularisation_t_run,
               "t_therm_max": mode.t_therm_max, **phys}
              for _, mu, nu, N, t_c, rule, phys in specs]
    entries = run_points(atlas_point, points, store, desc="regularisation",
                         cost=lambda p: p["N"] * _slowness(p["mu"], p["nu"]), **run)
    out, grid = [], {}
    for (part, mu, nu, N, t_c, rule, phys), e in zip(specs, entries, strict=True):
        r = e["result"] if e.get("ok") else {}
        row = {"mu": mu, "nu": nu, "N": N, "t_c": t_c, "tc_rule": rule,
               "mu_law": phys.get("mu_law", "constant"), "drag": phys.get("drag", "0"),
               "flow_rate": r.get("flow_rate", math.nan),
               "flow_rate_err": r.get("flow_rate_err", math.nan),
               "collision_rate": r.get("collision_rate", math.nan),
               "grains_per_wave": r.get("grains_per_wave", math.nan),
               "grains_per_wave_err": r.get("grains_per_wave_err", math.nan),
               "cold_ratio": r.get("cold_ratio", math.nan),
               "elastic_events": r.get("elastic_events", 0),
               "events_total": r.get("events_total", 0),
               "steady": bool(r.get("steady")), "t_therm": r.get("t_therm", math.nan),
               "error": None if e.get("ok") else e.get("error"),
               "missing": bool(e.get("missing"))}
        if part == "map":
            grid.setdefault((mu, nu), []).append(row)
        else:
            out.append(row)
    dep = []
    for (mu, nu), rows in sorted(grid.items()):
        if any(r["missing"] for r in rows):
            nan = [math.nan] * len(rows)
            dep.append({"mu": mu, "nu": nu, "N": mode.map_N, "t_c": [r["t_c"] for r in rows],
                        "flow_rate": nan, "grains_per_wave": nan, "collision_rate": nan,
                        "cold_ratio": nan, "steady": [False] * len(rows), "missing": True,
                        "depends": False})
            continue
        q = [(r["flow_rate"], r["flow_rate_err"]) for r in rows]
        nw = [(r["grains_per_wave"], r["grains_per_wave_err"]) for r in rows]
        dep.append({"mu": mu, "nu": nu, "N": mode.map_N, "t_c": [r["t_c"] for r in rows],
                    "flow_rate": [r["flow_rate"] for r in rows],
                    "grains_per_wave": [r["grains_per_wave"] for r in rows],
                    "collision_rate": [r["collision_rate"] for r in rows],
                    "cold_ratio": [r["cold_ratio"] for r in rows],
                    "steady": [r["steady"] for r in rows], "missing": False,
                    "depends": A.depends_on_regularisation(q)
                    or A.depends_on_regularisation(nw)})
    return {"regularisation": out, "regularisation_map": dep}


def compute_warm_check(mode: AtlasMode, store: Path, cuts_store: Path, **run) -> dict:
    """At three cut points: the second level (2 N0, warm-started from the N0 state)
    against a cold start at the same N: the same steady state within errors, and the
    simulated time the warm start saved."""
    store = make_dir(store, "the atlas point store")
    specs = []
    for cut, value in mode.warm_check:
        fixed, _ = mode.cuts[cut]
        fixed_name, _ = CUT_AXES[cut]
        mu, nu = (fixed, value) if fixed_name == "mu" else (value, fixed)
        specs.append((cut, float(mu), float(nu)))
    N = 2 * mode.N0
    common = {"t_run": mode.t_run, "t_therm_max": mode.t_therm_max,
              "target_rel_err": mode.target_rel_err}
    cold = [{"mu": mu, "nu": nu, "N": N, "seed": point_seed(mode.seed, mu, nu), **common,
             **mode.point_physics(mu, nu)} for _, mu, nu in specs]
    warm = [{**p, "warm": True} for p in cold]
    for p in warm:  # the cuts' second level (already computed there, or computed now)
        prev = {k: v for k, v in p.items() if k != "warm"} | {"N": N // 2}
        p["save_state"] = str(state_path(cuts_store, point_key(p)))
        p["warm_from"] = str(state_path(cuts_store, point_key(prev)))
    first = [{**p, "N": N // 2, "save_state": str(state_path(cuts_store, point_key(
        {**p, "N": N // 2})))} for p in cold]
    run_points(atlas_point, first, cuts_store, desc="warm check (N0)", **run)
    we = run_points(atlas_point, warm, cuts_store, desc="warm check (warm)", **run)
    ce = run_points(atlas_point, cold, store, desc="warm check (cold)", **run)
    out = []
    for (cut, mu, nu), w, c in zip(specs, we, ce, strict=True):
        missing = bool(w.get("missing") or c.get("missing"))
        w, c = w.get("result", {}), c.get("result", {})
        same_q = A.same_within_errors(w.get("flow_rate", math.nan),
                                      w.get("flow_rate_err", math.nan),
                                      c.get("flow_rate", math.nan),
                                      c.get("flow_rate_err", math.nan))
        same_nw = A.same_within_errors(w.get("grains_per_wave", math.nan),
                                       w.get("grains_per_wave_err", math.nan),
                                       c.get("grains_per_wave", math.nan),
                                       c.get("grains_per_wave_err", math.nan))
        out.append({"cut": cut, "mu": mu, "nu": nu, "N": N,
                    "warm": {k: w.get(k) for k in ("flow_rate", "flow_rate_err",
                                                   "grains_per_wave", "grains_per_wave_err",
                                                   "t_therm", "steady", "start", "wall_s")},
                    "cold": {k: c.get(k) for k in ("flow_rate", "flow_rate_err",
                                                   "grains_per_wave", "grains_per_wave_err",
                                                   "t_therm", "steady", "start", "wall_s")},
                    "same_flow_rate": same_q, "same_grains_per_wave": same_nw,
                    "missing": missing,
                    "thermalization_saved": (c.get("t_therm", math.nan)
                                             - w.get("t_therm", math.nan))})
    return {"warm_starts": out}


def plane_outlook(mode: AtlasMode, store: Path, workers: int,
                  only: tuple[tuple[float, float], ...] | None = None) -> str | None:
    """What the asymptotic plane still costs, from its stored points (``store``: the
    mode's :func:`point_store`): the sites still doubling, the N of their next level and
    its cost, each site's median wall time per grain and start over its stored levels
    times the next level's grains and starts. The median, because one level of a site can
    cost a thousand times another (a time unit costs what its collisions cost: a free fall
    has few, a state near collapse very many). None if nothing of the plane is stored.

    ``only``: the sites a run computes (``--site``), the others left out.

    Computes nothing, and creates nothing in ``store``.
    """
    plane = Path(store) / "plane"
    if not mode.plane_grid or not plane.is_dir() or not any(plane.glob("*.json")):
        return None
    points = _picked(compute_plane(mode, plane, compute=False)["plane"], only)
    return _outlook(points, partial(_diagonal_seeds, mode.diagonal_seeds), mode,
                    workers, "plane sites",
                    _late_rate(mode.last_late_check, (plane, Path(store) / "cuts")))


def cuts_outlook(mode: AtlasMode, store: Path, workers: int,
                 only: tuple[tuple[float, float], ...] | None = None) -> str | None:
    """:func:`plane_outlook` for the divergence cuts (a site on two cuts counted once; one
    start a level unless the scatter rule switched the site to several). None if nothing
    of the cuts is stored."""
    cuts = Path(store) / "cuts"
    if not cuts.is_dir() or not any(cuts.glob("*.json")):
        return None
    found = compute_cuts(mode, cuts, workers=1, compute=False)["cuts"]
    points = _picked(list({(p["mu"], p["nu"]): p for c in found for p in c["points"]}.values()),
                     only)
    return _outlook(points, lambda mu, nu: 1, mode, workers, "cut sites",
                    _late_rate(mode.last_late_check, (cuts, Path(store) / "plane")))


def left_outlook(mode: AtlasMode, store: Path, workers: int, parts: tuple[str, ...],
                 only: tuple[tuple[float, float], ...] | None = None) -> str | None:
    """What the cuts and the plane among ``parts`` still cost (:func:`cuts_outlook`,
    :func:`plane_outlook`, at the sites of ``only``), for a run that computes nothing;
    None where neither has stored points."""
    told = [f"{name}: {text}" for name, text in (
        ("the cuts", cuts_outlook(mode, store, workers, only) if "cuts" in parts else None),
        ("the asymptotic plane", plane_outlook(mode, store, workers, only)
         if "plane" in parts else None)) if text]
    return "; ".join(told) or None


def _picked(points: list[dict], only) -> list[dict]:
    """The atlas.json points at the sites of ``only`` (all where it is None)."""
    if only is None:
        return points
    picked = set(only)
    return [p for p in points if (p["mu"], p["nu"]) in picked]


def part_builders(mode: AtlasMode, store: Path, only=None) -> dict:
    """Each part's compute function over the mode's point store ``store``
    (:func:`point_store`), called with the run's keyword arguments as one dict; ``only``:
    the ladders' sites computed, the others read from the store (:func:`_split`)."""
    store = Path(store)
    return {
        "cuts": lambda r: compute_cuts(mode, store / "cuts", only=only, **r),
        "transition": lambda r: compute_transition(mode, store / "transition", **r),
        "regularisation": lambda r: compute_regularisation(mode, store / "regularisation",
                                                           **r),
        "warm": lambda r: compute_warm_check(mode, store / "warm", store / "cuts", **r),
        "plane": lambda r: compute_plane(mode, store / "plane", only=only, **r),
    }


def stored_parts(mode: AtlasMode, store: Path, parts: tuple[str, ...]) -> list[str]:
    """The parts among ``parts`` (not the plane) whose every point is stored under
    ``store`` (the mode's :func:`point_store`), computed by this version: a resumed run
    has nothing left to compute there. Computes nothing, and creates nothing."""
    store = Path(store)
    read = part_builders(mode, store)
    done = []
    for part in parts:
        if part == "plane" or not (store / part).is_dir():
            continue
        tally: dict = {}
        read[part]({"workers": 1, "compute": False, "tally": tally})
        if tally.get("stored") and not tally.get("missing") and not tally.get("old"):
            done.append(part)
    return done


def estimate_cost(mode: AtlasMode, workers: int, parts: tuple[str, ...] = PARTS,
                  store: Path | None = None,
                  only: tuple[tuple[float, float], ...] | None = None) -> str:
    """One line with a rough estimate of the wall time of ``parts``, printed before the
    atlas starts.

    The model: a measurement window with waves and the density field costs about
    1.4e-6 s per grain per time unit, windows drift and are redone about twice on
    average near the slow corner and the diagonal, and a thermalization costs about
    1.4e-8 s per grain per time unit of its budget where it is spent (calibrated on this
    project's 2-core machine: the quick atlas took 9.7 minutes against an estimate of
    9-10 with 2e-6 and 2e-8, and 6.8 after the analysis got faster in 0.5.0.dev1). The
    asymptotic plane (full mode) is not modelled in advance; with ``store`` (the mode's
    :func:`point_store`) holding plane points, the line has :func:`plane_outlook`, and
    the parts whose every point is stored there (:func:`stored_parts`) cost nothing.
    ``only``: the ladders' sites a run computes (``--site``; ``parts`` then the ladder
    parts that hold them), the others left out.
    """
    per = 1.4e-6
    therm = 1.4e-8
    picked = None if only is None else set(only)
    sites = [s for s in _sites(mode) if picked is None or s[1:] in picked]
    levels = int(math.log2(mode.N_max / mode.N0)) + 1
    n_trans = len(mode.transition_mus) * (2 * mode.transition_half / mode.transition_step
                                          + 1 + mode.transition_refine)
    cost: dict[str, tuple[float, float]] = {}
    if "cuts" in parts:
        cuts = sum(mode.N0 * 2 ** k * mode.t_run * 2 * per for k in range(levels)) * len(sites)
        cost["cuts"] = (cuts, cuts + therm * mode.t_therm_max * len(sites) * mode.N_max / 4)
    if "warm" in parts:  # at each check point N0, then 2 N0 warm and 2 N0 cold
        n = len(mode.warm_check)
        warm = n * 5 * mode.N0 * mode.t_run * 2 * per
        cost["warm"] = (warm, warm + therm * mode.t_therm_max * n * 3 * mode.N0)
    if "transition" in parts:
        trans = sum(N * mode.transition_t_run * per for N in mode.transition_N) * n_trans
        cost["transition"] = (trans, trans + therm * mode.transition_t_therm_max * n_trans
                              * max(mode.transition_N) / 2)
    if "regularisation" in parts:
        per_site = (len(mode.regularisation_t_c) + 1 + len(mode.regularisation_v0)
                    + len(mode.regularisation_drag))
        reg = (len(mode.regularisation_points) * per_site * mode.regularisation_N
               + len(mode.map_grid) ** 2 * len(mode.map_t_c) * mode.map_N) \
            * mode.regularisation_t_run * per
        cost["regularisation"] = (reg, reg)
    done = (stored_parts(mode, store, tuple(p for p in PARTS if p in cost))
            if store is not None else [])
    cut_outlook = (cuts_outlook(mode, store, workers, only)
                   if store is not None and "cuts" in cost and "cuts" not in done else None)
    skip = [*done, *(["cuts"] if cut_outlook else [])]  # (the cuts' ladders tell theirs)
    low = sum(lo for part, (lo, _) in cost.items() if part not in skip) / workers
    high = sum(hi for part, (_, hi) in cost.items() if part not in skip) / workers
    outlook = (plane_outlook(mode, store, workers, only)
               if store is not None and "plane" in parts else None)
    told = [(name, text) for name, text in (("the cuts", cut_outlook),
                                            ("the asymptotic plane", outlook)) if text]
    plane = "".join(f" plus {name} ({text})" for name, text in told)
    if not outlook and "plane" in parts and mode.plane_grid:
        plane += " plus the asymptotic plane (many hours; its cost is not estimated in advance)"
    which = "" if set(parts) >= set(PARTS) else f" ({', '.join(parts)})"
    if done:
        which += f" ({', '.join(done)}: every point stored)"
    lo, hi = fmt_duration(low), fmt_duration(high)
    span = f"{lo} to {hi}" if lo != hi else hi if high < 30 else f"about {hi}"
    tail = ("(a rough estimate; slow points may need their whole thermalization budget). "
            "Interrupt at any time: rerunning the same command resumes.")
    if not plane and high == 0 and done:
        return (f"grainpipe: {mode.name} atlas{which}: nothing left to compute (the report "
                "is written again from the stored points)")
    if plane and high == 0:
        if told and (outlook or not ("plane" in parts and mode.plane_grid)):
            said = "; ".join(f"{name}: {text}" for name, text in told)
            return f"grainpipe: {mode.name} atlas{which}: {said} {tail}"
        if not told:
            span, plane = ("many hours (the asymptotic plane's cost is not estimated in "
                           "advance: it depends on how far each point must double N)"), ""
    return f"grainpipe: {mode.name} atlas{which}: expected {span}{plane} on {workers} " \
        f"worker(s) {tail}"


def timed(fn, *args, **kw):
    """``(result, seconds)`` of ``fn(*args, **kw)``."""
    t0 = time.perf_counter()
    return fn(*args, **kw), time.perf_counter() - t0
