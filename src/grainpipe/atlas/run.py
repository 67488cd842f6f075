"""Computing the atlas: its modes, the parts and their resumable point batches.

Every measurement goes through :func:`grainpipe.executor.run_points` into a point store
under ``DIR/points/MODE/PART/``, so an interrupted atlas resumes with the same command and
loses at most the points in flight; the final states kept for warm starts are beside them
(``states/``). Each part's data is also saved as ``DIR/atlas_PART.nc``.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import shutil
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path

import numpy as np

from ..executor import run_points
from ..laws import law_at
from ..schema import by_key
from ..store import load_result, make_dir, point_key, point_seed, result_path, save_result
from . import analysis as A
from .points import atlas_point, late_point, state_path

__all__ = ["MODES", "PARTS", "AtlasMode", "compute_cuts", "compute_plane", "compute_regularisation",
           "compute_transition", "compute_warm_check", "estimate_cost", "plane_outlook",
           "point_store", "run_asymptotic"]

#: the density and gravity of the atlas' points (the sweep's)
RHO = by_key("density").default_for("sweep")
G = by_key("gravity").default_for("sweep")
#: the natural velocity unit sqrt(g / rho) of the atlas' points
VELOCITY_UNIT = math.sqrt(G / RHO)
CUT_AXES = {"nu_to_1": ("mu", "nu"), "mu_to_0": ("nu", "mu"), "mu_to_0_slow": ("nu", "mu")}


@dataclass(frozen=True)
class AtlasMode:
    """Sizes of one atlas mode (``quick``: minutes; ``full``: hours, resumable)."""

    name: str
    #: cut name -> (the fixed coefficient's value, the values along the cut)
    cuts: dict = field(default_factory=dict)
    N0: int = 500
    N_max: int = 8000
    t_run: float = 1000.0
    t_therm_max: float = 1e5
    #: cuts whose doublings start warm (two copies of the previous steady state); the
    #: others start every N from the paper's start (in the slow corner a doubled state
    #: keeps its wave spacing for longer than any budget: docs/atlas.md)
    warm_cuts: tuple[str, ...] = ("nu_to_1",)
    target_rel_err: float | None = None
    transition_mus: tuple[float, ...] = (0.5,)
    transition_half: float = 0.15
    transition_step: float = 0.05
    transition_N: tuple[int, ...] = (1000, 10000)
    transition_refine: int = 3
    transition_t_run: float = 1000.0
    transition_t_therm_max: float = 5e4
    regularisation_points: tuple[tuple[float, float], ...] = ((0.2, 0.4), (0.3, 0.85))
    regularisation_N: int = 2000
    regularisation_t_c: tuple[float, ...] = (1e-10, 1e-8, 1e-6)
    regularisation_t_run: float = 1000.0
    map_grid: tuple[float, ...] = (0.1, 0.3, 0.5, 0.7, 0.9)
    map_N: int = 500
    map_t_c: tuple[float, ...] = (1e-10, 1e-6)
    warm_check: tuple[tuple[str, float], ...] = (("nu_to_1", 0.95), ("mu_to_0", 0.15),
                                                 ("mu_to_0_slow", 0.2))
    #: every cut point measured again with these regularisations (t_c, rule) at its last
    #: N (at most ``cut_regularisation_N``), against the default
    cut_regularisation: tuple[tuple[float, str], ...] = ((1e-10, "elastic"),
                                                         (1e-6, "elastic"), (1e-6, "mu"))
    cut_regularisation_N: int = 4000
    #: the asymptotic plane (Fig. 3 with every point asymptotic): its grid (empty: none)
    plane_grid: tuple[float, ...] = ()
    plane_N0: int = 500
    #: TC durations a cut or plane point that ends in a CollapseError is measured again
    #: with, in turn (its site keeps the one that worked for its larger N; empty: none);
    #: the regularisation part finds the slow corner's flow the same for t_c <= 1e-7
    collapse_t_c: tuple[float, ...] = ()
    #: independent starts each plane point on the diagonal mu = nu is measured from: a
    #: run there keeps a flow rate set by its start, so the asymptotic value is the mean
    #: over starts and its error their scatter (:func:`grainpipe.atlas.analysis.ensemble`)
    diagonal_seeds: int = 1
    #: starts a cold cut or plane site off the diagonal is measured from once its
    #: single-start ladder scatters between starts
    #: (:func:`grainpipe.atlas.analysis.start_scatter`; 0: never)
    scatter_seeds: int = 0
    #: longer thermalization budgets a cut or plane point not steady within
    #: ``t_therm_max`` is measured again with, in turn (the same start: the budget only
    #: bounds the search, so where the shorter one sufficed the result is the same)
    longer_t_therm: tuple[float, ...] = ()
    #: the late check of a site called asymptotic in a lattice of shocks (free-fall ratio
    #: below :data:`grainpipe.atlas.analysis.FREE_FALL`) at ``N >= from_N``,
    #: ``(t_end, window, from_N)``: its last level's first start run on to ``t_end``;
    #: a value that does not last is no asymptotic value (:func:`run_asymptotic`,
    #: ``last_late``). None: none
    last_late_check: tuple[float, float, int] | None = None
    #: a cold site whose value did not last to ``last_late_check`` is measured again at
    #: its last two levels from the late check's half-way time, and again from twice
    #: that with a late check twice as long where it still moved, up to this many
    #: stages (:func:`run_asymptotic`, ``late_retry``; True: one, False: none)
    late_retry: int = 0
    #: the late check of every cut and plane site, ``(t_end, window)``
    #: (:func:`run_asymptotic`, ``late``); None: none
    late_check: tuple[float, float] | None = None
    seed: int = 1
    #: the physics beyond the paper's model of every point, as ``(key, spelling)`` pairs
    #: (``mu_law``, ``nu_law``: sweep templates such as ``mcnamara:mu,V0``; ``drag``,
    #: ``masses``); empty: the paper's model (and the points of earlier versions)
    physics: tuple[tuple[str, str], ...] = ()
    #: the regularisation study's other physics at each of its points: McNamara's law on
    #: mu with these V0 (natural velocity units) and t_c = 0, and these drags (gamma in
    #: sqrt(rho g)) with the default TC model
    regularisation_v0: tuple[float, ...] = ()
    regularisation_drag: tuple[float, ...] = ()

    def point_physics(self, mu: float, nu: float) -> dict:
        """The physics keys of a point at ``(mu, nu)`` (a law's ``E`` is the point's)."""
        out = {}
        for key, spec in self.physics:
            if key in ("mu_law", "nu_law"):
                spec = law_at(spec, mu if key == "mu_law" else nu, key[:2])
            out[key] = spec
        return out


#: the atlas's parts, in the order they run
PARTS = ("cuts", "transition", "regularisation", "warm", "plane")

MODES = {
    "quick": AtlasMode(
        "quick",
        cuts={"nu_to_1": (0.3, (0.85, 0.9, 0.95, 0.99)),
              "mu_to_0": (0.85, (0.3, 0.15, 0.07, 0.03)),
              "mu_to_0_slow": (0.5, (0.45, 0.3, 0.2, 0.1))}),
    "full": AtlasMode(
        "full",
        cuts={"nu_to_1": (0.3, (0.85, 0.9, 0.93, 0.95, 0.97, 0.98, 0.99)),
              "mu_to_0": (0.85, (0.3, 0.2, 0.15, 0.1, 0.07, 0.05, 0.03)),
              "mu_to_0_slow": (0.5, (0.45, 0.4, 0.3, 0.25, 0.2, 0.15, 0.1, 0.05))},
        N0=1000, N_max=1 << 17, t_run=2000.0, t_therm_max=2e5, target_rel_err=0.03,
        transition_mus=(0.15, 0.3, 0.5, 0.7), transition_step=0.025,
        transition_N=(1000, 10000, 100000), transition_refine=4,
        transition_t_run=2000.0, transition_t_therm_max=1e5,
        regularisation_points=((0.2, 0.4), (0.3, 0.85), (0.1, 0.6), (0.15, 0.65),
                               (0.3, 0.5), (0.3, 0.7)),
        regularisation_N=4000, regularisation_t_c=(1e-11, 1e-10, 1e-9, 1e-8, 1e-7, 1e-6),
        regularisation_t_run=2000.0, cut_regularisation_N=16384,
        regularisation_v0=(0.01, 0.1, 1.0), regularisation_drag=(1e-4, 1e-3, 1e-2),
        map_grid=tuple(np.round(np.arange(0.1, 0.91, 0.1), 2)), map_N=1000,
        plane_grid=tuple(np.round(np.arange(0.05, 0.951, 0.05), 2)),
        collapse_t_c=(1e-8, 1e-7), diagonal_seeds=8, scatter_seeds=4,
        late_check=(1e5, 5000.0), longer_t_therm=(8e5,),
        last_late_check=(1e6, 1e4, 16000), late_retry=2),
}


def _sites(mode: AtlasMode) -> list[tuple[str, float, float]]:
    out = []
    for cut, (fixed, values) in mode.cuts.items():
        fixed_name, _ = CUT_AXES[cut]
        for v in values:
            mu, nu = (fixed, v) if fixed_name == "mu" else (v, fixed)
            out.append((cut, float(mu), float(nu)))
    return out


# ---------------------------------------------------------------------------- asymptotic
def run_asymptotic(sites: list[tuple[float, float]], store: Path, *, N0: int, N_max: int,
                   t_run: float, t_therm_max: float | None, target_rel_err: float | None,
                   seed: int = 1, workers=None, client=None, progress=False, desc="levels",
                   accept_old=False, extra: dict | None = None,
                   warm: bool | set = True, physics=None, compute: bool = True,
                   tally: dict | None = None, collapse_t_c: tuple[float, ...] = (),
                   seeds=None, late: tuple[float, float] | None = None,
                   shared: tuple[Path, ...] = (), scatter_seeds: int = 0,
                   scatter_z: float = A.Z_SAME, by_site: bool = False,
                   longer_t_therm: tuple[float, ...] = (),
                   last_late: tuple[float, float, int] | None = None,
                   late_retry: int = 0) -> dict:
    """The asymptotic limit at each ``(mu, nu)`` site: N doubles from ``N0`` at fixed
    density, each doubling warm-started from two copies of the previous steady state
    (sites in ``warm``, or all if it is True; the others start from the paper's start),
    until the point is asymptotic (:func:`grainpipe.atlas.analysis.asymptotic`) or the
    next N would exceed ``N_max``. ``physics(mu, nu)``, if given, adds a point's physics
    keys (:meth:`AtlasMode.point_physics`).

    A point that ends in a CollapseError is measured again at the same N with the next
    TC duration of ``collapse_t_c`` (larger than the default and than the one that
    failed), which its site then keeps for its larger N; each level's result records
    its ``t_c``. Empty: a CollapseError ends the site (``reason`` says so).

    A point not steady within ``t_therm_max`` is measured again from the same start with
    the next budget of ``longer_t_therm`` (larger), in turn, until one is steady or none
    is left (its level is the last one measured; its site's later levels begin again
    with ``t_therm_max``). Where the shorter budget sufficed a longer one gives the same
    result (it only bounds the search), so only the points that need it are run again.

    ``last_late = (t_end, window, from_N)``: a site found asymptotic at
    ``N >= from_N`` in a lattice of shocks (free-fall ratio below
    :data:`grainpipe.atlas.analysis.FREE_FALL`: in the slow corner such a lattice can
    coarsen, its shocks merging tens of thousands of time units apart, too slowly for a
    window's drift test) has its last level's first start run on to ``t_end``
    (:func:`grainpipe.atlas.points.late_point`, in ``store/late``); where the value
    does not last (:func:`grainpipe.atlas.analysis.late_check`) the site is not
    asymptotic (``reason`` says so, ``last_late`` has the check).

    ``late_retry`` (with ``last_late``): such a site, started cold, is then measured
    again at its last two levels, every start of each, from ``t_end / 2`` on (each a
    fresh run from its own start's state there, its budgets counted from there:
    :func:`grainpipe.atlas.points.atlas_point`, ``t_from``), where the late check found
    the value it kept. It is asymptotic if those two levels pass the rule and their
    first start's value is the late check's, which no longer moves
    (:func:`grainpipe.atlas.analysis.retry_lasts`). Where the rule fails, N doubles on
    from ``t_end / 2`` up to ``N_max`` (every start; each new level has its own late
    check, against which its first start's value is judged); where the last of its
    levels ends in a CollapseError it is measured again with the next TC duration of
    ``collapse_t_c``, with its own late check at it, as a level doubled on. A site that
    passes the rule but whose value is not the late one (still moving) goes on, with
    ``late_retry`` an
    integer above 1, to the next stage: its last level's late check to twice ``t_end``,
    then its last two levels measured again from ``t_end``, and so on for up to
    ``late_retry`` stages (True: one). Otherwise ``reason`` says why. Its levels are the
    new ones; ``late_retry`` has the judgement of its last stage, the values before,
    (``doubled``) the late checks of the levels added and (``earlier``) the stages
    before.

    ``seeds(mu, nu)``, if given, is how many independent starts a site is measured from
    at each N (the first keeps the single run's seed and store key; replica k the seed
    of base ``seed + k``): its level is their :func:`grainpipe.atlas.analysis.ensemble`,
    with the error of the mean from their scatter, for sites whose runs keep a value set
    by their start. Such sites start cold at every N. A CollapseError of any replica
    sends the whole site to the next TC duration.

    ``scatter_seeds`` (> 1): a single-start site started cold at every N (not in
    ``warm``: each of its levels is another start) whose ladder scatters between its
    starts (:func:`grainpipe.atlas.analysis.start_scatter`: the rule fails twice in a
    row in opposite directions at sizes it accepts) is measured from that many starts
    from the N the judgement names on, its single-start levels from there on set aside;
    the rule then compares two such ensembles. Its result has ``scatter``
    (``trigger_N``, ``from_N``, ``seeds``). ``scatter_z``: the judgement's threshold in
    combined errors (the rule's own by default; validation/scatter_rule.py varies it).

    ``late = (t_end, window)``: first the late check. Every site's first point (N0, its
    first start) is also run on to ``t_end`` (:func:`grainpipe.atlas.points.late_point`,
    kept in ``store/late``); a site whose early value does not last
    (:func:`grainpipe.atlas.analysis.late_check`) is measured, at every N and from every
    start, only from ``t_min = t_end / 2`` on (a slow drift that starts slowly passes the
    drift test of a window). Each site's result then has ``late`` (the check, and
    ``after``: the same comparison for the value measured from ``t_min``).

    Every active site's next point runs in one batch (in parallel, resumable): a round
    lasts as long as its slowest point. ``by_site`` (computing on a local pool of more
    than one worker, no ``client``): each site's whole ladder runs in one worker instead,
    the sites expected to cost most first (by their stored wall times where they have
    levels), so that no worker waits for another's point
    (a site's starts then run one after another); the same points, the same results.
    By rounds all the same where an argument cannot be pickled (a lambda).

    ``shared``: the stores of the atlas's other parts. A point not in ``store`` that one
    of them holds, computed by this version, is copied from there instead of computed
    again (the same key is the same computation: the plane and the cuts share their cold
    starts); a point whose final state its site's next, warm-started level needs is
    copied only with that state. Only when computing (``compute``).

    Returns
    -------
    dict
        ``(mu, nu) -> {"levels": [result, ...], "converged": bool, "reason": str,
        "pending_N": int | None}``; ``pending_N`` is the N of the level not computed yet
        (``compute=False``), None where the ladder has ended.
    """
    store = make_dir(store, "the atlas point store")
    sites = list(dict.fromkeys(sites))
    n_workers = (os.cpu_count() or 1) if workers is None else workers
    if by_site and compute and client is None and n_workers > 1 and len(sites) > 1:
        ladder = {"N0": N0, "N_max": N_max, "t_run": t_run, "t_therm_max": t_therm_max,
                  "target_rel_err": target_rel_err, "seed": seed, "accept_old": accept_old,
                  "extra": extra, "warm": warm, "physics": physics,
                  "collapse_t_c": collapse_t_c, "seeds": seeds, "late": late,
                  "shared": shared, "scatter_seeds": scatter_seeds, "scatter_z": scatter_z,
                  "desc": desc, "longer_t_therm": longer_t_therm, "last_late": last_late,
                  "late_retry": late_retry}
        try:  # (a lambda among the arguments cannot reach a worker: then by rounds)
            pickle.dumps(ladder)
        except (pickle.PicklingError, AttributeError, TypeError):
            pass
        else:
            return _by_site(sites, store, n_workers, progress, tally, ladder)
    run = {"workers": workers, "client": client, "progress": progress,
           "accept_old": accept_old, "compute": compute, "tally": tally}
    args = {"N0": N0, "t_run": t_run, "t_therm_max": t_therm_max,
            "target_rel_err": target_rel_err, "seed": seed, "extra": extra, "warm": warm,
            "collapse_t_c": collapse_t_c, "seeds": seeds, "shared": shared, **run}
    common = {"t_run": t_run, "t_therm_max": t_therm_max, "target_rel_err": target_rel_err,
              **(extra or {})}
    ctx = _Late(store, physics, seed, desc, run, shared, collapse_t_c, common,
                tuple(longer_t_therm), N_max)
    checks: dict[tuple[float, float], dict] = {}
    if late is not None:
        checks = _late_checks(sites, late, args, ctx)
        if any(c.get("t_min") for c in checks.values()):
            physics = _starting_later(physics, checks)
            ctx = replace(ctx, physics=physics)
    levels: dict[tuple[float, float], list[dict]] = {s: [] for s in sites}
    verdict: dict[tuple[float, float], tuple[bool, str]] = {}
    pending: dict[tuple[float, float], int] = {}
    # per site: its next N, the TC duration it runs with (None: the default, which
    # keeps the paper's points' store keys) and the key of its last finished level
    N_of = dict.fromkeys(sites, N0)
    tc_of: dict[tuple[float, float], float | None] = dict.fromkeys(sites)
    last_key: dict[tuple[float, float], str | None] = dict.fromkeys(sites)
    n_seeds = {s: max(1, int(seeds(*s))) if seeds else 1 for s in sites}
    scattered: dict[tuple[float, float], dict] = {}
    far_of: dict[tuple[float, float], str] = {}  # out of reach of N_max: why

    def warm_site(s: tuple[float, float]) -> bool:  # its next N starts from its last state
        return n_seeds[s] == 1 and (warm is True or (warm is not False and s in warm))

    default_tc = by_key("t_c").default
    active = list(sites)
    while active:
        points, owner = [], []
        for mu, nu in active:
            N = N_of[(mu, nu)]
            S = n_seeds[(mu, nu)]
            starts_warm = N > N0 and warm_site((mu, nu))
            phys = physics(mu, nu) if physics else {}
            tc = {} if tc_of[(mu, nu)] is None else {"t_c": tc_of[(mu, nu)]}
            for k in range(S):
                pt = {"mu": mu, "nu": nu, "N": N, "seed": point_seed(seed + k, mu, nu),
                      **common, **phys, **tc, **({"warm": True} if starts_warm else {})}
                pt["save_state"] = str(state_path(store, point_key(pt)))
                if starts_warm:
                    pt["warm_from"] = str(state_path(store, last_key[(mu, nu)]))
                points.append(pt)
                owner.append((mu, nu))
        Ns = sorted({p["N"] for p in points})
        entries = [None] * len(points)
        for stored in (False, True):  # a site out of reach of N_max: only a stored level
            idx = [i for i, s_ in enumerate(owner) if (s_ in far_of) == stored]
            if not idx:
                continue
            pts = [points[i] for i in idx]
            got = _measure(pts, store, desc=f"{desc} N={'/'.join(map(str, Ns))}",
                           longer_t_therm=longer_t_therm, shared=shared,
                           warm_of=lambda p: warm_site((p["mu"], p["nu"])), desc_of=desc,
                           run={**run, "compute": False} if stored else run)
            for i, q, e in zip(idx, pts, got, strict=True):
                points[i], entries[i] = q, e
        of_site: dict[tuple[float, float], list] = {s: [] for s in active}
        for s_, pt, e in zip(owner, points, entries, strict=True):
            of_site[s_].append((pt, e))
        still = []
        for mu, nu in active:
            pts, es = zip(*of_site[(mu, nu)], strict=True)
            pt, N = pts[0], pts[0]["N"]
            if (mu, nu) in far_of and any(e.get("missing") for e in es):
                verdict[(mu, nu)] = (False, far_of.pop((mu, nu)))
                continue
            if any(e.get("missing") for e in es):
                verdict[(mu, nu)] = (False, f"not computed yet at N = {N}")
                pending[(mu, nu)] = N
                continue
            bad = next((e for e in es if not e.get("ok")), None)
            if bad is not None:
                tc = pt.get("t_c", default_tc)
                longer = _next_t_c(bad, tc, collapse_t_c)
                if longer is not None:
                    tc_of[(mu, nu)] = longer
                    still.append((mu, nu))
                    continue
                verdict[(mu, nu)] = (False, f"failed at N = {N}"
                                     + (f" (t_c = {tc:g})" if "t_c" in pt else "")
                                     + f": {bad.get('error')}")
                continue
            r = _level(pts, es)
            levels[(mu, nu)].append(r)
            last_key[(mu, nu)] = point_key(pt)
            far_of.pop((mu, nu), None)
            if scatter_seeds > 1 and n_seeds[(mu, nu)] == 1 and not warm_site((mu, nu)):
                n_from = A.start_scatter(levels[(mu, nu)], z=scatter_z, rho=RHO, g=G)
                if n_from is not None:
                    scattered[(mu, nu)] = {"trigger_N": N, "from_N": n_from,
                                           "seeds": scatter_seeds}
                    n_seeds[(mu, nu)] = scatter_seeds
                    levels[(mu, nu)] = [x for x in levels[(mu, nu)] if x["grains"] < n_from]
                    N_of[(mu, nu)] = n_from
                    still.append((mu, nu))
                    continue
            prev = levels[(mu, nu)][-2] if len(levels[(mu, nu)]) > 1 else None
            if prev is not None and (mu, nu) in scattered \
                    and prev["grains"] < scattered[(mu, nu)]["from_N"]:
                prev = None  # the rule compares two ensembles
            ok, why = A.asymptotic(prev, r, rho=RHO, g=G)
            far = None if ok or prev is None else A.out_of_reach(levels[(mu, nu)], N_max)
            if ok:
                verdict[(mu, nu)] = (True, "")
            elif 2 * N > N_max:
                verdict[(mu, nu)] = (False, f"N_max = {N_max} reached: {why}")
            elif far is not None:  # ends here unless its next level is stored
                last = levels[(mu, nu)][-3:]
                N_of[(mu, nu)] = 2 * N
                still.append((mu, nu))
                far_of[(mu, nu)] = (
                    f"N_max = {N_max} out of reach: 10 N_w above it at N = "
                    + ", ".join(str(x["grains"]) for x in last) + " (N_w "
                    + ", ".join(f"{x['grains_per_wave']:.3g}" for x in last)
                    + f"), and above N = {far['N_last']} there with N_w falling at its last "
                    f"doubling's rate ({far['rate']:.2f}) to {far['projected']:.3g}")
            else:
                N_of[(mu, nu)] = 2 * N
                still.append((mu, nu))
        active = still
    lasting = _last_late(levels, verdict, pending, last_late, ctx) if last_late else {}
    retried = (_late_retry(levels, verdict, pending, lasting, last_late, ctx,
                           {s for s in sites if warm_site(s)}, int(late_retry))
               if last_late and late_retry else {})
    out = {s: {"levels": levels[s], "converged": verdict[s][0], "reason": verdict[s][1],
               "pending_N": pending.get(s),
               **({"last_late": lasting[s]} if s in lasting else {}),
               **({"late_retry": retried[s]} if s in retried else {}),
               **({"scatter": scattered[s]} if s in scattered else {})} for s in sites}
    for s_, c in checks.items():
        if c.get("t_min") and levels[s_]:  # the value measured from t_min
            r = levels[s_][0]
            early, err = _first_start(r)
            c["after"] = A.late_check(early, err, c["t"], c["flow"], c["t_end"])
        out[s_]["late"] = {k: v for k, v in c.items() if k not in ("t", "flow")}
    return out


def _level(points: list[dict], entries: list[dict]) -> dict:
    """One level of a site from its starts' points and (successful) entries: their
    :func:`grainpipe.atlas.analysis.ensemble`, with the longest thermalization budget
    any of them needed."""
    r = A.ensemble([e["result"] for e in entries])
    r["t_therm_max"] = max((q["t_therm_max"] for q in points
                            if q.get("t_therm_max") is not None), default=None)
    return r


def _measure(points: list[dict], store: Path, *, desc: str, longer_t_therm, shared, warm_of,
             desc_of: str, run: dict) -> list[dict]:
    """The entries of ``points`` (:func:`atlas_point`; copied from the ``shared`` stores
    where they hold them, ``warm_of(point)``: whether it needs its final state too), each
    not steady within its budget measured again with the next budget of
    ``longer_t_therm`` in turn: ``points`` is updated in place to the points finally
    measured (:func:`run_asymptotic`)."""
    compute, tally = run["compute"], run.get("tally")
    if compute and shared:
        _adopt(points, store, shared, warm_of)
    entries = run_points(atlas_point, points, store, desc=desc,
                         cost=lambda p: _slowness(p["mu"], p["nu"]), **run)
    if shared and not compute:
        _read_shared(points, entries, store, shared, warm_of, tally)
    for budget in sorted(longer_t_therm):  # not steady within the budget: a longer one
        redo = [i for i, (pt, e) in enumerate(zip(points, entries, strict=True))
                if e.get("ok") and not e["result"].get("steady")
                and pt.get("t_therm_max") is not None and pt["t_therm_max"] < budget]
        if not redo:
            break
        again = []
        for i in redo:
            q = {k: v for k, v in points[i].items() if k != "save_state"}
            q["t_therm_max"] = budget
            q["save_state"] = str(state_path(store, point_key(q)))
            again.append(q)
        if compute and shared:
            _adopt(again, store, shared, warm_of)
        redone = run_points(atlas_point, again, store,
                            desc=f"{desc_of}: longer thermalization ({budget:g})",
                            cost=lambda p: _slowness(p["mu"], p["nu"]), **run)
        if shared and not compute:
            _read_shared(again, redone, store, shared, warm_of, tally)
        for i, q, e in zip(redo, again, redone, strict=True):
            points[i], entries[i] = q, e
    return entries


def _last_late(levels: dict, verdict: dict, pending: dict,
               last_late: tuple[float, float, int], ctx: _Late) -> dict:
    """The late check of the sites found asymptotic in a lattice at large N
    (:func:`run_asymptotic`, ``last_late``); updates ``verdict`` and ``pending`` where the
    value does not last or the check is not computed yet. Returns the checks by site.

    A check whose run ends in a CollapseError is run again with the next longer TC
    duration of ``ctx.collapse_t_c`` (as the first late check and the points are), its
    ``t_c`` in the check; the value it judges keeps the level's."""
    t_end, _, from_N = last_late
    sites = []
    for s_, (ok, _) in verdict.items():
        r = levels[s_][-1] if levels[s_] else None
        if not ok or r is None or r["grains"] < from_N:
            continue
        if not A.free_fall(r.get("flow_rate"), r["grains"], RHO, G) < A.FREE_FALL:
            continue
        sites.append(s_)
    if not sites:
        return {}
    pts = [_late_point(s_, levels[s_][-1], last_late, ctx) for s_ in sites]
    entries = _late_runs(pts, ctx)
    out = {}
    for s_, pt, e in zip(sites, pts, entries, strict=True):
        N = pt["N"]
        if e.get("missing"):
            verdict[s_] = (False, f"not computed yet at N = {N} (its late check to "
                                  f"t = {t_end:g})")
            pending[s_] = N
            out[s_] = {"N": N, "pending": True}
            continue
        if not e.get("ok"):
            verdict[s_] = (False, f"the late check at N = {N} failed: {e.get('error')}")
            out[s_] = {"error": str(e.get("error"))}
            continue
        early, err = _first_start(levels[s_][-1])
        res = e["result"]
        c = A.late_check(early, err, res["t"], res["flow"], t_end)
        out[s_] = {"N": N, **{k: v for k, v in c.items() if k != "t_min"},
                   **({"t_c": pt["t_c"]} if pt.get("t_c") != levels[s_][-1].get("t_c")
                      else {})}
        if c["lasts"] is False:
            verdict[s_] = (False, f"did not last: F = {early:.3g} at N = {N}, "
                                  f"{c['late']:.3g} ± {c['late_err']:.2g} after "
                                  f"t = {t_end / 2:g} (late check to t = {t_end:g})")
    return out


@dataclass(frozen=True)
class _Late:
    """What the late checks and the measurements again from the late state of a ladder
    run with (:func:`run_asymptotic`'s arguments)."""
    store: Path
    physics: object
    seed: int
    desc: str
    run: dict
    shared: tuple[Path, ...] = ()
    collapse_t_c: tuple[float, ...] = ()
    common: dict = field(default_factory=dict)
    longer_t_therm: tuple[float, ...] = ()
    N_max: float = math.inf


def _late_point(site: tuple[float, float], level: dict, last_late: tuple[float, float, int],
                ctx: _Late) -> dict:
    """The late point (:func:`grainpipe.atlas.points.late_point`) of a level (``grains``,
    ``t_c``) of ``site``: its first start run to ``last_late``'s t_end, keeping its state
    at t_end / 2 (``waypoint``, in ``store/late/states``) for the measurement again from
    there (:func:`_late_retry`), and its end (``extend``, one for every t_end of the
    same start and window), from which a longer late check of it goes on."""
    t_end, window, _ = last_late
    tc = level.get("t_c")
    pt = {"mu": site[0], "nu": site[1], "N": level["grains"],
          "seed": point_seed(ctx.seed, *site), "t_end": t_end, "window": window,
          **({"t_c": float(tc)} if tc is not None else {}), **_phys(ctx.physics, site)}
    states = Path(ctx.store) / "late" / "states"
    pt["waypoint"] = str(states / f"{point_key(pt)}.waypoint.npz")
    trajectory = point_key({k: v for k, v in pt.items() if k != "t_end"})
    pt["extend"] = str(states / f"{trajectory}.end")
    return pt


def _phys(physics, site: tuple[float, float]) -> dict:
    """A site's physics keys (:meth:`AtlasMode.point_physics`) but ``t_min``: the late
    runs and the measurements from the late state start from the paper's start."""
    return {k: v for k, v in (physics(*site) if physics else {}).items() if k != "t_min"}


def _late_runs(pts: list[dict], ctx: _Late, what: str = "last late check") -> list[dict]:
    """The entries of the late points ``pts`` in ``store/late`` (copied from the
    ``shared`` stores' where they hold them), a CollapseError run again with a longer
    t_c (:func:`_late_with_longer_t_c`; ``pts`` updated in place); ``what`` names them
    on the progress bar."""
    folder = Path(ctx.store) / "late"
    shared = tuple(Path(o) / "late" for o in ctx.shared)
    _late_checkpoints(pts, folder)
    if ctx.run["compute"] and shared:  # the cuts and the plane share sites
        _adopt(pts, make_dir(folder, "the atlas point store"), shared, lambda p: False)

    def checks(batch):
        entries = run_points(late_point, batch, folder, desc=f"{ctx.desc} {what}",
                             cost=lambda p: p["N"] * _slowness(p["mu"], p["nu"]), **ctx.run)
        if shared and not ctx.run["compute"]:
            _read_shared(batch, entries, folder, shared, lambda p: False,
                         ctx.run.get("tally"))
        return entries

    return _late_with_longer_t_c(pts, checks, ctx.collapse_t_c, folder)


def _late_retry(levels: dict, verdict: dict, pending: dict, lasting: dict,
                last_late: tuple[float, float, int], ctx: _Late, warm: set,
                stages: int = 1) -> dict:
    """The sites whose last value did not last (:func:`_last_late`) measured again from
    ``t_from = t_end / 2`` (:func:`run_asymptotic`, ``late_retry``): their last two
    levels, every start, each a fresh run from its own start's state at ``t_from``; the
    rule on those, and the first start's value against the late check's
    (:func:`A.retry_lasts`). Where the rule fails, N doubles on from ``t_from`` (every
    start, and the new level's own late check, against which its first start's value is
    judged) up to ``N_max``; a last level that collapses is measured again so with the
    next longer t_c of ``ctx.collapse_t_c`` (``longer_t_c``). A site still moving (the
    rule passed, the value not the late one) goes on to the next of ``stages``: t_end
    doubled (its last level's late check run to it first), the last two levels measured
    again from the new ``t_end / 2``. Updates ``levels``, ``verdict`` and ``pending``;
    returns the retries by site (its last stage's; ``doubled``: the levels added beyond
    the last two; ``earlier``: the stages before)."""
    sites = [s_ for s_, c in lasting.items() if c.get("lasts") is False and s_ not in warm
             and len(levels[s_]) >= 2]
    out: dict = {}
    check_of = {s_: lasting[s_] for s_ in sites}
    for j in range(max(1, stages)):
        ll = (last_late[0] * 2 ** j, *last_late[1:])
        if j > 0:  # the late check of each last level to the longer t_end
            sites = _stage_checks(sites, ll, levels, verdict, pending, check_of, ctx, out)
        sites = _retry_stage(sites, ll, levels, verdict, pending, check_of, ctx, out)
    return out


def _stage_checks(sites: list, last_late: tuple[float, float, int], levels: dict,
                  verdict: dict, pending: dict, check_of: dict, ctx: _Late,
                  out: dict) -> list:
    """The late check to ``last_late``'s t_end of the last level of each site whose
    value still moved at the stage before (:func:`_late_retry`): into ``check_of``, the
    stage before's judgement into ``out[site]["earlier"]``. Returns the sites whose check
    is computed; the others wait for it (``verdict``, ``pending``) or failed."""
    t_end = last_late[0]
    pts = [_late_point(s_, levels[s_][-1], last_late, ctx) for s_ in sites]
    # the measurements from t_end / 2 that follow, offered to an idle worker meanwhile
    after, _ = _retry_points({s_: [(r["grains"], r.get("t_c"), _starts(r))
                                   for r in levels[s_][-2:]] for s_ in sites}, last_late, ctx)
    with _ahead(after, ctx):
        entries = _late_runs(pts, ctx) if pts else []
    ready = []
    for s_, pt, e in zip(sites, pts, entries, strict=True):
        before = out[s_]
        out[s_] = {**_retry_info(t_end / 2, verdict[s_][1], levels[s_]),
                   "earlier": [*before.pop("earlier", []), before]}
        if e.get("missing"):
            verdict[s_] = (False, f"not computed yet at N = {pt['N']} (its late check to "
                                  f"t = {t_end:g}; {verdict[s_][1]})")
            pending[s_] = pt["N"]
            out[s_] |= {"pending": True, "pending_late_N": pt["N"], "pending_runs": [
                {"N": r["grains"], "starts": _starts(r)} for r in levels[s_][-2:]]}
            continue
        if not e.get("ok"):
            verdict[s_] = (False, f"{verdict[s_][1]}; its late check to t = {t_end:g} "
                                  f"failed: {e.get('error')}")
            out[s_]["error"] = str(e.get("error"))
            continue
        value, err = _first_start(levels[s_][-1])
        res = e["result"]
        check_of[s_] = A.late_check(value, err, res["t"], res["flow"], t_end)
        out[s_]["check"] = {k: v for k, v in check_of[s_].items() if k != "t_min"}
        ready.append(s_)
    return ready


def _retry_info(t_from: float, before: str, levels: list[dict]) -> dict:
    """The record a measurement again from ``t_from`` starts with (``late_retry``): the
    site's reason before it and its last two levels' values."""
    return {"t_from": t_from, "before": before,
            "before_levels": [{"N": r["grains"], "flow_rate": r.get("flow_rate"),
                               "grains_per_wave": r.get("grains_per_wave")}
                              for r in levels[-2:]]}


def _starts(level: dict) -> int:
    """How many starts a level (:func:`_level`) was measured from."""
    return len(level.get("seed_flow_rates") or [None])


def _retry_stage(sites: list, last_late: tuple[float, float, int], levels: dict,
                 verdict: dict, pending: dict, check_of: dict, ctx: _Late,
                 out: dict) -> list:
    """One stage of :func:`_late_retry`: ``sites`` measured again from ``last_late``'s
    ``t_end / 2``, each judged against its late check ``check_of[site]``, doubling on
    where the rule fails. Returns the sites still moving."""
    t_end = last_late[0]
    t_from = t_end / 2
    moving = []
    # per site, the levels to measure from t_from in this round: (grains, t_c, starts)
    step = {s_: [(r["grains"], r.get("t_c"), _starts(r)) for r in levels[s_][-2:]]
            for s_ in sites}
    firsts = set(sites)
    while step:
        points, owner = _retry_points(step, last_late, ctx)
        # doubling on: each new level's late check, first (its state at t_from serves the
        # level's first start; the other starts are offered to an idle worker meanwhile)
        on = [s_ for s_ in step if s_ not in firsts]
        late_pts = [_late_point(s_, {"grains": step[s_][0][0], "t_c": step[s_][0][1]},
                                last_late, ctx) for s_ in on]
        with _ahead(points if on else [], ctx):
            late_of = dict(zip(on, _late_runs(late_pts, ctx) if on else [], strict=True))
        entries = _measure(points, ctx.store,
                           desc=f"{ctx.desc} measured again from t = {t_from:g}",
                           longer_t_therm=ctx.longer_t_therm, shared=ctx.shared,
                           warm_of=lambda p: False, desc_of=f"{ctx.desc} from t = {t_from:g}",
                           run=ctx.run)
        nxt = {}
        for s_ in step:
            first = s_ in firsts
            if first:
                out.setdefault(s_, _retry_info(t_from, verdict[s_][1], levels[s_]))
            info = out[s_]
            before = info["before"]
            mine = [(i, pt, e) for (o, i), pt, e in zip(owner, points, entries, strict=True)
                    if o == s_]
            missing = next((pt["N"] for _, pt, e in mine if e.get("missing")), None)
            if missing is None and not first and late_of[s_].get("missing"):
                missing = step[s_][0][0]
            if missing is not None:
                verdict[s_] = (False, f"not computed yet at N = {missing} (measured again "
                                      f"from t = {t_from:g}: {before})")
                pending[s_] = missing
                info["pending"] = True  # and what is left: the runs to t_from, a late run
                left = [pt["N"] for _, pt, e in mine if e.get("missing")]
                # (a first start whose late check kept its state at t_from starts there)
                served = [pt["N"] for _, pt, e in mine if e.get("missing")
                          and pt.get("waypoint") and Path(pt["waypoint"]).exists()]
                info["pending_runs"] = [{"N": N, "starts": left.count(N),
                                         **({"from_waypoint": served.count(N)}
                                            if N in served else {})}
                                        for N in sorted(set(left))]
                info["pending_late_N"] = (step[s_][0][0] if not first
                                          and late_of[s_].get("missing") else None)
                continue
            bad = next(((pt["N"], e) for _, pt, e in mine if not e.get("ok")), None)
            longer = _after_collapse(bad, step[s_], mine, ctx.collapse_t_c)
            if longer is not None:  # its last level again with a longer t_c, and its own
                # late check, as a level doubled on (as a ladder's level would be)
                last = len(step[s_]) - 1
                levels[s_] = (levels[s_][:-2] if first else levels[s_]) + _levels_of(mine,
                                                                                     last)
                nxt[s_] = [(step[s_][last][0], longer, step[s_][last][2])]
                info.setdefault("longer_t_c", []).append({"N": step[s_][last][0],
                                                          "t_c": longer})
                continue
            if bad is None and not first and not late_of[s_].get("ok"):
                bad = (step[s_][0][0], {"error": f"its late check: "
                                                 f"{late_of[s_].get('error')}"})
            if bad is not None:
                verdict[s_] = (False, f"{before}; measured again from t = {t_from:g}, failed "
                                      f"at N = {bad[0]}: {bad[1].get('error')}")
                info["error"] = str(bad[1].get("error"))
                continue
            levels[s_] = ((levels[s_][:-2] if first else levels[s_])
                          + _levels_of(mine, len(step[s_])))
            prev, cur = levels[s_][-2], levels[s_][-1]
            value, err = _first_start(cur)
            if first:
                check = check_of[s_]
            else:
                res = late_of[s_]["result"]
                check = A.late_check(value, err, res["t"], res["flow"], t_end)
                info.setdefault("doubled", []).append(
                    {"N": cur["grains"], **{k: v for k, v in check.items() if k != "t_min"}})
            ok, why = A.asymptotic(prev, cur, rho=RHO, g=G)
            c = A.retry_lasts(value, err, check)
            info |= {"rule": ok, "why": why, **c}
            N = cur["grains"]
            if ok and c["lasts"]:
                verdict[s_] = (True, "")
            elif not ok and 2 * N <= ctx.N_max:
                nxt[s_] = [(2 * N, cur.get("t_c"), step[s_][-1][2])]
            elif not ok:
                verdict[s_] = (False, f"{before}; measured again from t = {t_from:g}: "
                                      f"N_max = {ctx.N_max:g} reached: {why}")
            else:
                moved = (f"its late windows' halves {c['halves_z']:.1f} errors apart"
                         if not c["halves_z"] <= A.Z_LATE else
                         f"F = {c['value']:.3g} ± {c['value_err']:.2g} against the late "
                         f"{c['late']:.3g} ± {c['late_err']:.2g}")
                verdict[s_] = (False, f"{before}; measured again from t = {t_from:g} at "
                                      f"N = {N}: still moving ({moved})")
                moving.append(s_)
        step = nxt
        firsts = set()
    return moving


def _levels_of(mine: list, n: int) -> list[dict]:
    """The first ``n`` levels (:func:`_level`) of a site's ``(level index, point,
    entry)`` triples in a step of :func:`_retry_stage`."""
    return [_level([pt for j, pt, _ in mine if j == i], [e for j, _, e in mine if j == i])
            for i in range(n)]


def _after_collapse(bad: tuple | None, specs: list, mine: list,
                    collapse_t_c: tuple[float, ...]) -> float | None:
    """The TC duration to measure a site's last level of a measurement from the late
    state again with (:func:`_retry_stage`): the next of ``collapse_t_c`` above the
    level's where a start of that level, and of it only, ended in a CollapseError
    (``bad``: the first failed ``(N, entry)``; ``specs``: the step's levels, ``mine``:
    their ``(level index, point, entry)``); else None."""
    last = len(specs) - 1
    if bad is None or any(not e.get("ok") for j, _, e in mine if j != last):
        return None
    return _next_t_c(bad[1], specs[last][1], collapse_t_c)


def _next_t_c(entry: dict, tc: float | None,
              collapse_t_c: tuple[float, ...]) -> float | None:
    """The TC duration a point that failed (``entry``) with ``tc`` (None: the default)
    is measured again with: where it ended in a CollapseError, the first of
    ``collapse_t_c`` above ``tc``; else None."""
    if not str(entry.get("error", "")).startswith("CollapseError"):
        return None
    tc = by_key("t_c").default if tc is None else tc
    return next((t for t in collapse_t_c if t > tc), None)


def _retry_points(step: dict, last_late: tuple[float, float, int],
                  ctx: _Late) -> tuple[list[dict], list]:
    """The points of a measurement again from ``last_late``'s ``t_end / 2``
    (:func:`_retry_stage`): for each site of ``step`` (``site -> [(grains, t_c,
    starts), ...]``), every start of each of its levels, and their owners ``(site,
    level index)``. A level's first start is its late check's run, whose state at
    ``t_end / 2`` (``waypoint``) it starts from."""
    t_from = last_late[0] / 2
    points, owner = [], []
    for s_, specs in step.items():
        phys = _phys(ctx.physics, s_)
        for i, (N, tc, starts) in enumerate(specs):
            for k in range(starts):
                pt = {"mu": s_[0], "nu": s_[1], "N": N,
                      "seed": point_seed(ctx.seed + k, *s_), **ctx.common, **phys,
                      **({"t_c": float(tc)} if tc is not None else {}), "t_from": t_from}
                pt["save_state"] = str(state_path(ctx.store, point_key(pt)))
                if k == 0:
                    pt["waypoint"] = _late_point(s_, {"grains": N, "t_c": tc}, last_late,
                                                 ctx)["waypoint"]
                points.append(pt)
                owner.append((s_, i))
    return points, owner


@contextmanager
def _ahead(points: list[dict], ctx: _Late):
    """While the block runs (a late check), offer ``points`` (:func:`_retry_points`,
    asked for next) to an idle worker (:func:`grainpipe.executor.offer`): those not
    stored yet (those a shared store holds are copied first), but a first start whose
    waypoint the block's check is still to write (it would run there again)."""
    from ..executor import offer

    if not points or not ctx.run["compute"]:
        yield
        return
    if ctx.shared:
        _adopt(points, ctx.store, ctx.shared, lambda p: False)
    free = [p for p in points if load_result(ctx.store, p) is None
            and ("waypoint" not in p or Path(p["waypoint"]).exists())]
    with offer(atlas_point, ctx.store, free, ctx.run["accept_old"]):
        yield


def _late_with_longer_t_c(pts: list[dict], run, collapse_t_c: tuple[float, ...],
                          folder: Path) -> list[dict]:
    """The entries of the late points ``pts`` (``run(batch)``), a run that ends in a
    CollapseError run again with the next longer TC duration of ``collapse_t_c`` while
    there is one (``pts`` updated in place with the ``t_c`` each was run with)."""
    entries = run(pts)
    for _ in collapse_t_c:
        again = [i for i, e in enumerate(entries)
                 if str(e.get("error", "")).startswith("CollapseError")
                 and any(t > pts[i].get("t_c", 0.0) for t in collapse_t_c)]
        if not again:
            break
        for i in again:
            pts[i] = {**pts[i], "t_c": min(t for t in collapse_t_c
                                           if t > pts[i].get("t_c", 0.0))}
        _late_checkpoints([pts[i] for i in again], folder)
        for i, e in zip(again, run([pts[i] for i in again]), strict=True):
            entries[i] = e
    return entries


def _late_checkpoints(points: list[dict], folder: Path) -> None:
    """Give each late point the stem of its checkpoints, in ``folder/states``
    (:func:`grainpipe.atlas.points.late_point`; a location, not part of its key)."""
    for pt in points:
        pt["checkpoint"] = str(state_path(folder, point_key(pt)).with_suffix(""))


def _slowness(mu: float, nu: float) -> float:
    """The expected relative cost of a point at ``(mu, nu)`` (slow at small mu and large
    nu, where waves are large and thermalization long), to start the costly ones first."""
    return nu / max(mu, 0.05)


def _add_tally(into: dict, other: dict) -> None:
    """Add a :func:`grainpipe.executor.run_points` tally (counts, ``"files"``: a set,
    and ``"old"``: ``{store: {version: count}}``) into another."""
    for k, v in other.items():
        if k == "old":
            for st, versions in v.items():
                mine = into.setdefault("old", {}).setdefault(st, {})
                for ver, n in versions.items():
                    mine[ver] = mine.get(ver, 0) + n
        elif k == "files":
            into.setdefault("files", set()).update(v)
        else:
            into[k] = into.get(k, 0) + v


def _one_ladder(site: tuple[float, float] | None, store: Path, ladder: dict,
                offers: str | None = None) -> dict:
    """One site's :func:`run_asymptotic` in this process (a worker of :func:`_by_site`),
    with its tally, offering the points of its levels to the helpers in ``offers``
    (:func:`grainpipe.executor.offering`); ``site`` None: a helper, computing offered
    points until every ladder has ended (:func:`grainpipe.executor.help_with_offers`)."""
    from ..executor import help_with_offers, offering

    if site is None:
        return {"helped": help_with_offers(offers)}
    tally: dict = {}
    with offering(offers):
        result = run_asymptotic([site], store, workers=1, tally=tally, **ladder)[site]
    return {"site": result, "tally": tally}


def _by_site(sites: list, store: Path, workers: int, progress: bool, tally: dict | None,
             ladder: dict) -> dict:
    """:func:`run_asymptotic` with each site's ladder in one worker of a local pool (the
    executor's), the sites expected to cost most submitted first (:func:`_ladder_costs`:
    by their stored levels' wall times, else many starts, small mu, large nu), so that a
    resumed run does not start its longest ladder last. Once every ladder has started, a
    worker that would be idle helps the running ones with their levels' points
    (:func:`_one_ladder`): the same points, the same results and tally."""
    import tempfile
    import threading
    import warnings

    from .._progress import bar as progress_bar
    from .._progress import tick
    from ..errors import GrainpipeError, GrainpipeWarning
    from ..executor import _run_pool
    from ..store import Claims

    cost = _ladder_costs(sites, store, ladder)
    _clear_old_offers()
    offers = tempfile.mkdtemp(prefix=f"grainpipe-offers-{os.getpid()}-")
    jobs = [{"site": s, "store": store, "ladder": ladder, "offers": offers} for s in sites]
    # the helpers last: a worker takes one only once every ladder has started
    jobs += [{"site": None, "store": store, "ladder": {}, "offers": offers}] * (workers - 1)
    order = [*sorted(range(len(sites)), key=lambda i: -cost[sites[i]]),
             *range(len(sites), len(jobs))]
    out: dict = {}
    bar = progress_bar(total=len(sites), desc=f"{ladder['desc']} (sites)", unit="site",
                       progress=progress)

    def finish(i: int, outcome: dict) -> None:
        if i >= len(sites):  # a helper: the ladders compute what it left
            if not outcome.get("ok"):
                warnings.warn(f"a worker helping the ladders stopped: "
                              f"{outcome.get('error')}", GrainpipeWarning, stacklevel=2)
            return
        if not outcome.get("ok"):
            raise GrainpipeError(f"the ladder of site {sites[i]} failed: "
                                 f"{outcome.get('error')}\n{outcome.get('traceback', '')}")
        out[sites[i]] = outcome["result"]["site"]
        if tally is not None:
            _add_tally(tally, outcome["result"]["tally"])
        bar.update(1)
        if len(out) == len(sites):  # the helpers stop
            Path(offers, "done").touch()

    stop = threading.Event()

    def beat():  # a line in a log while the ladders run (one can take hours)
        while not stop.wait(Claims.HEARTBEAT):
            tick(bar)

    threading.Thread(target=beat, daemon=True).start()
    try:
        _run_pool(workers, _one_ladder, jobs, order, finish, lambda i: True)
    finally:
        stop.set()
        bar.close()
        shutil.rmtree(offers, ignore_errors=True)
    return {s: out[s] for s in sites}


def _clear_old_offers() -> None:
    """Remove the offers folders (:func:`_by_site`) of runs whose process is gone (killed
    before it could remove its own)."""
    import tempfile

    for folder in Path(tempfile.gettempdir()).glob("grainpipe-offers-*-*"):
        try:
            os.kill(int(folder.name.split("-")[2]), 0)
        except ValueError:
            continue
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except OSError:
            continue


def _ladder_costs(sites: list, store: Path, ladder: dict) -> dict:
    """Each site's expected cost, in seconds, to submit the dearest ladder first: from what
    ``store`` holds, the wall time of its next level
    (:func:`_next_level_cost`; 0 where its ladder has ended); for a site without stored
    levels, :func:`_slowness` times its starts, in seconds by the median ratio of the two
    over the sites that have both (only their order matters where none has)."""
    seeds = ladder["seeds"] or (lambda mu, nu: 1)

    def model(s):
        return max(1, int(seeds(*s))) * _slowness(*s)
    read = {k: v for k, v in ladder.items() if k != "desc"}
    stored = run_asymptotic(sites, store, workers=1, compute=False, desc="costs", **read)
    folders = (Path(store), *(Path(o) for o in ladder.get("shared") or ()))
    rate = _late_rate(ladder.get("last_late"), folders)
    known: dict = {}
    for s in sites:
        r = stored.get(s) or {}
        if not r.get("pending_N"):
            known[s] = 0.0 if r.get("levels") else None
            continue
        work = _late_work(r, ladder.get("last_late"))
        if work is not None:  # a late run, or runs to t_from: priced as late checks are
            known[s] = work * rate(s) if rate else None
            continue
        c = _next_level_cost({**r, "mu": s[0], "nu": s[1]}, seeds)
        known[s] = c[1] if c else None
    ratios = [known[s] / model(s) for s in sites if known[s]]
    scale = float(np.median(ratios)) if ratios else 1.0
    return {s: model(s) * scale if known[s] is None else known[s] for s in sites}


def _next_level_cost(p: dict, seeds) -> tuple[float, float] | None:
    """The wall time (s) of the next level of a site's ladder (``p``: its result, with
    ``mu``, ``nu``, ``levels`` and ``pending_N``; ``seeds(mu, nu)``: a level's starts
    where the scatter rule did not switch it): its levels' median wall time per grain and
    start times the next level's grains and starts, and the same from its last level's
    rate where that is higher (a slow site's last levels often cost more per grain: longer
    thermalizations). The last level's rate is its collisions (``events``) times the
    site's median wall time per collision over its levels, where they are stored: a
    level's own wall time can hold a machine's pause or overload (one took 5830 s for
    7.4e7 collisions at (0.25, 0.4), N = 4000, 79 us each against the site's median 1.6;
    its next level's starts then took 80 s each). None without a stored wall time."""
    N = p["pending_N"]
    levels = [lv for lv in p.get("levels", []) if lv.get("wall_s")]
    if not levels:
        return None
    # (a level's grains: ``N`` in atlas.json, ``grains`` in a ladder's own results)
    grains = [lv.get("N") or lv["grains"] for lv in levels]
    starts = [_level_starts(p, n, seeds) for n in grains]
    per = [lv["wall_s"] / n / k for lv, n, k in zip(levels, grains, starts, strict=True)]
    median = float(np.median(per))
    last = per[-1]
    per_event = [lv["wall_s"] / lv["events"] for lv in levels if lv.get("events")]
    if per_event and levels[-1].get("events"):
        last = levels[-1]["events"] * float(np.median(per_event)) / grains[-1] / starts[-1]
    n = _level_starts(p, N, seeds)
    return median * N * n, max(median, last) * N * n


def _level_starts(p: dict, n: int, seeds) -> int:
    """How many starts measure level ``n`` of a site's ladder (``p``: its result): the
    scatter rule's from the N it names on, else ``seeds(mu, nu)``."""
    return (p["scatter"]["seeds"] if "scatter" in p and n >= p["scatter"]["from_N"]
            else seeds(p["mu"], p["nu"]))


def _shared_entry(pt: dict, store: Path, shared: tuple[Path, ...], keeps_state):
    """``(other, entry)``: the first store of ``shared`` (not ``store`` itself) that holds
    ``pt`` computed successfully by this version, with its final state where
    ``keeps_state(pt)`` asks for one; None if none does."""
    for other in shared:
        if Path(other).resolve() == Path(store).resolve():
            continue
        e = load_result(other, pt, accept_old=False)
        if e is None or not e.get("ok"):
            continue
        if keeps_state(pt) and not state_path(other, point_key(pt)).exists():
            continue
        return other, e
    return None


def _adopt(points: list[dict], store: Path, shared: tuple[Path, ...], keeps_state) -> int:
    """Copy into ``store`` the points that a store of ``shared`` already holds
    (:func:`_shared_entry`), with their final states where those exist. Returns how
    many."""
    n = 0
    for pt in points:
        if load_result(store, pt) is not None:
            continue
        found = _shared_entry(pt, store, shared, keeps_state)
        if found is None:
            continue
        other, e = found
        key = point_key(pt)
        src = state_path(other, key)
        if src.exists():
            dst = state_path(store, key)
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
        save_result(store, pt, {"ok": True, "result": e["result"],
                                "adopted_from": str(other)})
        n += 1
    return n


def _read_shared(points: list[dict], entries: list[dict], store: Path,
                 shared: tuple[Path, ...], keeps_state, tally: dict | None) -> None:
    """Computing nothing, what a run would adopt (:func:`_adopt`): each entry of
    ``entries`` (:func:`grainpipe.executor.run_points`'s, for ``points``) still missing is
    replaced by the one a store of ``shared`` holds, read there and copied nowhere, and
    ``tally`` counts it as stored."""
    for i, pt in enumerate(points):
        if not entries[i].get("missing"):
            continue
        found = _shared_entry(pt, store, shared, keeps_state)
        if found is not None:
            entries[i] = found[1]
            if tally is not None:
                tally["missing"] -= 1
                tally["stored"] = tally.get("stored", 0) + 1
                tally.setdefault("files", set()).add(str(result_path(found[0], pt)))


def _starting_later(physics, checks: dict):
    """``physics`` with ``t_min`` added for the sites whose early value did not last."""
    def with_t_min(mu, nu):
        t_min = checks.get((mu, nu), {}).get("t_min")
        return {**(physics(mu, nu) if physics else {}), **({"t_min": t_min} if t_min else {})}
    return with_t_min


def _first_start(r: dict) -> tuple[float, float]:
    """The flow rate and error of a level's first start (the level itself for one)."""
    if r.get("seed_flow_rates"):
        return r["seed_flow_rates"][0], r["seed_flow_rate_errs"][0]
    err = r.get("flow_rate_err")
    return r["flow_rate"], math.nan if err is None else err


def _late_checks(sites, late: tuple[float, float], args: dict, ctx: _Late) -> dict:
    """The late check of every site (:func:`run_asymptotic`, ``late``): its first level
    (the ladder's own points, ``args``: computed here or read from the store) and the
    late run of its first start (:func:`_late_point`, :func:`_late_runs`)."""
    t_end, window = late
    N0 = args["N0"]
    first = run_asymptotic(sites, ctx.store, N_max=N0, physics=ctx.physics,
                           desc=f"{ctx.desc} (first points)", **args)
    owner = [s_ for s_ in sites if first[s_]["levels"]]
    pts = [_late_point(s_, first[s_]["levels"][0], (t_end, window, N0), ctx)
           for s_ in owner]
    entries = _late_runs(pts, ctx, "late check")
    checks = {}
    for s_, e, pt in zip(owner, entries, pts, strict=True):
        if not e.get("ok"):
            checks[s_] = {"error": str(e.get("error")), "missing": bool(e.get("missing"))}
            continue
        early, err = _first_start(first[s_]["levels"][0])
        res = e["result"]
        checks[s_] = {**A.late_check(early, err, res["t"], res["flow"], t_end),
                      "t_c": pt.get("t_c"), "t": res["t"], "flow": res["flow"]}
    return checks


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


def compute_cuts(mode: AtlasMode, store: Path, **run) -> dict:
    """The three divergence cuts: asymptotic points and power-law fits of N_w and of the
    cold start's thermalization time."""
    sites = _sites(mode)
    unique = list(dict.fromkeys((mu, nu) for _, mu, nu in sites))  # cuts share points
    warm = {(mu, nu) for c, mu, nu in sites if c in mode.warm_cuts}
    res = run_asymptotic(unique, store, warm=warm, N0=mode.N0,
                         N_max=mode.N_max, t_run=mode.t_run, t_therm_max=mode.t_therm_max,
                         target_rel_err=mode.target_rel_err, seed=mode.seed, desc="cuts",
                         physics=mode.point_physics, collapse_t_c=mode.collapse_t_c,
                         late=mode.late_check, shared=(Path(store).parent / "plane",),
                         scatter_seeds=mode.scatter_seeds, by_site=True,
                         longer_t_therm=mode.longer_t_therm,
                         last_late=mode.last_late_check, late_retry=mode.late_retry,
                         **run)
    reg = _cut_regularisation(mode, store, res, **run)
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


def _cut_regularisation(mode: AtlasMode, store: Path, res: dict, **run) -> dict:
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
    entries = run_points(atlas_point, points, store, desc="cuts: regularisation",
                         cost=lambda p: p["N"] * _slowness(p["mu"], p["nu"]), **run)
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


def _diagonal_seeds(n: int, mu: float, nu: float) -> int:
    """The plane's starts per level: ``n`` on the diagonal, one elsewhere."""
    return n if mu == nu else 1


def compute_plane(mode: AtlasMode, store: Path, **run) -> dict:
    """Fig. 3 again with every grid point asymptotic (cold starts at every N: warm ones are
    unsafe in the slow corner), or a lower bound on N_w where the mode's N_max does not
    suffice; the N used at each point."""
    sites = [(float(mu), float(nu)) for mu in mode.plane_grid for nu in mode.plane_grid]
    if not sites:
        return {}
    res = run_asymptotic(sites, store, warm=False, N0=mode.plane_N0, N_max=mode.N_max,
                         t_run=mode.t_run, t_therm_max=mode.t_therm_max,
                         target_rel_err=mode.target_rel_err, seed=mode.seed, desc="plane",
                         physics=mode.point_physics, collapse_t_c=mode.collapse_t_c,
                         seeds=partial(_diagonal_seeds, mode.diagonal_seeds),
                         late=mode.late_check, shared=(Path(store).parent / "cuts",),
                         scatter_seeds=mode.scatter_seeds, by_site=True,
                         longer_t_therm=mode.longer_t_therm,
                         last_late=mode.last_late_check, late_retry=mode.late_retry,
                         **run)
    return {"plane": [_json_point(mu, nu, res[(mu, nu)]) for mu, nu in sites]}


# ---------------------------------------------------------------------------- transition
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


# ---------------------------------------------------------------------------- regularisation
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


# ---------------------------------------------------------------------------- warm starts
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


# ---------------------------------------------------------------------------- cost
def point_store(out: str | Path, mode: AtlasMode) -> Path:
    """Where :func:`grainpipe.atlas.run_atlas` keeps a mode's points under ``out`` (one
    folder per part)."""
    return Path(out) / "points" / mode.name


def plane_outlook(mode: AtlasMode, store: Path, workers: int) -> str | None:
    """What the asymptotic plane still costs, from its stored points (``store``: the
    mode's :func:`point_store`): the sites still doubling, the N of their next level and
    its cost, each site's median wall time per grain and start over its stored levels
    times the next level's grains and starts. The median, because one level of a site can
    cost a thousand times another (a time unit costs what its collisions cost: a free fall
    has few, a state near collapse very many). None if nothing of the plane is stored.

    Computes nothing, and creates nothing in ``store``.
    """
    plane = Path(store) / "plane"
    if not mode.plane_grid or not plane.is_dir() or not any(plane.glob("*.json")):
        return None
    points = compute_plane(mode, plane, compute=False)["plane"]
    return _outlook(points, partial(_diagonal_seeds, mode.diagonal_seeds), mode,
                    workers, "plane sites",
                    _late_rate(mode.last_late_check, (plane, Path(store) / "cuts")))


def cuts_outlook(mode: AtlasMode, store: Path, workers: int) -> str | None:
    """:func:`plane_outlook` for the divergence cuts (a site on two cuts counted once; one
    start a level unless the scatter rule switched the site to several). None if nothing
    of the cuts is stored."""
    cuts = Path(store) / "cuts"
    if not cuts.is_dir() or not any(cuts.glob("*.json")):
        return None
    found = compute_cuts(mode, cuts, workers=1, compute=False)["cuts"]
    points = list({(p["mu"], p["nu"]): p for c in found for p in c["points"]}.values())
    return _outlook(points, lambda mu, nu: 1, mode, workers, "cut sites",
                    _late_rate(mode.last_late_check, (cuts, Path(store) / "plane")))


@dataclass(frozen=True)
class LateRates:
    """Wall time (s) per grain and time unit of the stored late checks
    (:func:`_late_rate`): ``by_site``, the median of each site's own checks; called
    with a site, its own rate, else the median over all checks (``median``)."""

    median: float
    by_site: dict = field(default_factory=dict)

    def __call__(self, site) -> float:
        return self.by_site.get(tuple(site), self.median)


def _late_rate(last_late: tuple[float, float, int] | None,
               folders: tuple[Path, ...]) -> LateRates | None:
    """The wall time (s) per grain and time unit of the late checks to ``last_late``'s
    t_end (a mode's ``last_late_check``) stored under ``folders`` (their ``late``
    subfolders), by site (:class:`LateRates`: a site's own checks', else the median of
    all), None if there is none. By site, because it varies: 6e-9 to 9e-8 s over the
    full plane's late checks, with the collisions per grain and time unit. Measured,
    because a level's own wall time is a poor guide: it samples waves and snapshots,
    which a late check, recording the flow rate only, does not (its time unit cost 2-13
    times less in the twentieth session's seven late checks)."""
    if not last_late:
        return None
    t_end = last_late[0]
    rates: list[float] = []
    by_site: dict = {}
    for folder in folders:
        for f in sorted((Path(folder) / "late").glob("*.json")):
            try:
                doc = json.loads(f.read_text())
                point, wall = doc["point"], float(doc["result"]["wall_s"])
                ok = bool(doc.get("ok")) and point["t_end"] == t_end and wall > 0
                rate = wall / point["N"] / t_end
            except (OSError, ValueError, KeyError, TypeError, ZeroDivisionError):
                continue
            if ok:
                rates.append(rate)
                if "mu" in point and "nu" in point:
                    by_site.setdefault((point["mu"], point["nu"]), []).append(rate)
    if not rates:
        return None
    return LateRates(float(np.median(rates)),
                     {s_: float(np.median(r)) for s_, r in by_site.items()})


def _late_work(p: dict, last_late: tuple[float, float, int] | None) -> float | None:
    """The grains times time units still to run for a site (``p``: a ladder's result
    or its atlas.json point) that waits for its last level's late check (a run to
    ``last_late``'s t_end) or for its measurement from the late state (each start of
    its levels to run to ``t_from`` but a first start whose late check kept its state
    there, and a late check's run from there to ``2 t_from``, whose state at ``t_from``
    serves the first start); None for any other site."""
    if (p.get("last_late") or {}).get("pending") and last_late:
        return float(p["last_late"].get("N") or p["pending_N"]) * last_late[0]
    lr = p.get("late_retry") or {}
    if not lr.get("pending"):
        return None
    return (sum(r["N"] * (r["starts"] - r.get("from_waypoint", 0)) * lr["t_from"]
                for r in lr.get("pending_runs") or ())
            + (lr.get("pending_late_N") or 0) * lr["t_from"])


def _outlook(points: list[dict], seeds, mode: AtlasMode, workers: int,
             what: str, late_rate=None) -> str:
    """The sites still doubling among ``points`` (atlas.json points), their next level's
    N and its wall time (:func:`plane_outlook`); ``seeds(mu, nu)``: a level's starts
    where the scatter rule did not switch the site; ``late_rate``: the wall time per
    grain and time unit of a late check (:func:`_late_rate`'s, by site, or one number),
    which prices the sites waiting for theirs or for their measurement from the late
    state (None: they are counted, not priced). The three dearest next
    levels are named with their cost on one worker (where a site's ladder runs in one
    worker, no number of workers finishes sooner)."""
    done = sum(bool(p.get("converged")) for p in points)
    pending, nexts, cost, cost_hi, unknown, late, late_s = 0, [], 0.0, 0.0, 0, 0, 0.0
    retry, retry_s, retry_from = 0, 0.0, set()
    rate = (late_rate if callable(late_rate) or late_rate is None
            else lambda site: late_rate)
    dearest: list[tuple[float, str]] = []
    for p in points:
        N = p.get("pending_N")
        if p.get("converged") or not N:
            continue
        pending += 1
        work = _late_work(p, mode.last_late_check)
        site_rate = rate((p["mu"], p["nu"])) if rate else None
        if (p.get("last_late") or {}).get("pending"):
            late += 1  # a run to t_end from one start, not a level
            late_s += (work or 0.0) * (site_rate or 0.0)
            continue
        if work is not None:
            retry += 1
            retry_s += work * (site_rate or 0.0)
            retry_from.add(p["late_retry"]["t_from"])
            continue
        nexts.append(N)
        c = _next_level_cost(p, seeds)
        if c is None:
            unknown += 1
            continue
        cost += c[0]
        site_hi = c[1]
        cost_hi += site_hi
        n = _level_starts(p, N, seeds)
        dearest.append((site_hi, f"({p['mu']:g}, {p['nu']:g}) at N = {N}"
                        + (f" from {n} starts" if n > 1 else "")
                        + f" ({fmt_duration(site_hi)})"))
    ended = len(points) - done - pending
    head = (f"{done} of {len(points)} {what} asymptotic"
            + (f", {ended} ended short of it" if ended else ""))
    if not pending:
        return head + ", none left to compute"
    one = late == 1
    waits = ""
    if late and mode.last_late_check:
        t_end = mode.last_late_check[0]
        if rate:
            took = fmt_duration(late_s / max(workers, 1))
            priced = (f"{'' if took.startswith('under') else 'about '}{took} on {workers} "
                      f"worker(s), at each site's own late checks' wall time per grain and "
                      f"time unit, or the median of all stored where it has none")
        else:
            priced = "not in this estimate"
        waits = (f"{late} wait{'s' if one else ''} for the late check of "
                 f"{'its' if one else 'their'} last level (a run to t = {t_end:g} each, "
                 f"{priced})")
    if retry:
        priced = (f"the runs there about {fmt_duration(retry_s / max(workers, 1))} on "
                  f"{workers} worker(s) at the sites' late checks' wall time per grain and "
                  "time unit" if rate else "not in this estimate")
        waits = ("; ".join(filter(None, [waits, (
            f"{retry} to be measured again from the late state (the last two levels, or "
            f"the next one and its late check where the rule failed there, or still moving, "
            f"every start from t = {' or '.join(f'{t:g}' for t in sorted(retry_from))}; "
            f"{priced})")])))
    if not nexts:
        return f"{head}, {waits}"
    span = (f"N = {min(nexts)}" if min(nexts) == max(nexts)
            else f"N = {min(nexts)}-{max(nexts)}")
    took = fmt_duration(cost / max(workers, 1))
    took_hi = fmt_duration(cost_hi / max(workers, 1))
    took = took if took_hi == took else f"{took} to {took_hi}"
    return (f"{head}, {pending - late - retry} still doubling: their next level ({span}) "
            f"{'' if took.startswith('under') else 'about '}{took} on {workers} worker(s)"
            + (f" ({unknown} of them without a stored wall time)" if unknown else "")
            + f" (each site's median wall time per grain and start over its levels, or its "
            f"last level's where higher, from its collisions at the site's median wall "
            f"time per collision where they are stored, times the next level's); each may "
            f"double on to "
            f"N_max = {mode.N_max}, each doubling about twice the cost of the last"
            + ("; the dearest next levels (on one worker each): "
               + ", ".join(t for _, t in sorted(dearest, reverse=True)[:3])
               if len(dearest) > 1 else "")
            + (f"; {waits}" if waits else ""))


def fmt_duration(s: float) -> str:
    """A wall time in words: minutes below an hour, else hours to one decimal."""
    if s >= 3600:
        return f"{s / 3600:.1f} hours"
    m = round(s / 60)
    return "under a minute" if m < 1 else "1 minute" if m == 1 else f"{m} minutes"


def part_builders(mode: AtlasMode, store: Path) -> dict:
    """Each part's compute function over the mode's point store ``store``
    (:func:`point_store`), called with the run's keyword arguments as one dict."""
    store = Path(store)
    return {
        "cuts": lambda r: compute_cuts(mode, store / "cuts", **r),
        "transition": lambda r: compute_transition(mode, store / "transition", **r),
        "regularisation": lambda r: compute_regularisation(mode, store / "regularisation",
                                                           **r),
        "warm": lambda r: compute_warm_check(mode, store / "warm", store / "cuts", **r),
        "plane": lambda r: compute_plane(mode, store / "plane", **r),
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
                  store: Path | None = None) -> str:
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
    """
    per = 1.4e-6
    therm = 1.4e-8
    sites = _sites(mode)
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
    cut_outlook = (cuts_outlook(mode, store, workers)
                   if store is not None and "cuts" in cost and "cuts" not in done else None)
    skip = [*done, *(["cuts"] if cut_outlook else [])]  # (the cuts' ladders tell theirs)
    low = sum(lo for part, (lo, _) in cost.items() if part not in skip) / workers
    high = sum(hi for part, (_, hi) in cost.items() if part not in skip) / workers
    outlook = (plane_outlook(mode, store, workers)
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
