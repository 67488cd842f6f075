"""The asymptotic limit of a site (:func:`run_asymptotic`): N doubles at fixed density
until the rule holds, with the late checks (:mod:`grainpipe.atlas.late`); computed by
rounds over all sites, or each site's whole ladder in one worker of a local pool
(:func:`_by_site`), idle workers helping the running ladders point by point."""

from __future__ import annotations

import os
import pickle
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..schema import by_key
from ..store import make_dir, point_key, point_seed
from . import analysis as A
from .late import _last_late, _Late, _late_point, _late_retry, _late_runs, _starting_later
from .levels import _first_start, _level, _measure, _next_t_c, _slowness
from .modes import RHO, G
from .outlook import _late_rate, _late_work, _next_level_cost
from .points import state_path

__all__ = ["run_asymptotic"]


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
    the value it kept. It is asymptotic if those two levels pass the rule and the
    last one's value (:func:`grainpipe.atlas.late._retry_value`: the mean over its
    starts) is the late check's, which no longer moves
    (:func:`grainpipe.atlas.analysis.retry_lasts`). Where the rule fails, N doubles on
    from ``t_end / 2`` up to ``N_max`` (every start; each new level has its own late
    check, against which its value is judged); where the last of its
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
    levels), so that no worker waits for another's point, and the workers left without
    a ladder help the running ones point by point (so one site on two workers keeps both
    busy, also while its late check runs); the same points, the same results.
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
    if by_site and compute and client is None and n_workers > 1 and sites:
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
    lad = _Rounds(sites, N0, N_max, warm, {s: max(1, int(seeds(*s))) if seeds else 1
                                           for s in sites}, collapse_t_c, scatter_seeds,
                  scatter_z)
    active = list(sites)
    while active:
        points, owner = [], []
        for s_ in active:
            pts = lad.points(s_, store, seed, common, physics)
            points += pts
            owner += [s_] * len(pts)
        Ns = sorted({p["N"] for p in points})
        entries = [None] * len(points)
        for stored in (False, True):  # a site out of reach of N_max: only a stored level
            idx = [i for i, s_ in enumerate(owner) if (s_ in lad.far_of) == stored]
            if not idx:
                continue
            pts = [points[i] for i in idx]
            got = _measure(pts, store, desc=f"{desc} N={'/'.join(map(str, Ns))}",
                           longer_t_therm=longer_t_therm, shared=shared,
                           warm_of=lambda p: lad.warm_site((p["mu"], p["nu"])),
                           desc_of=desc, run={**run, "compute": False} if stored else run)
            for i, q, e in zip(idx, pts, got, strict=True):
                points[i], entries[i] = q, e
        of_site: dict[tuple[float, float], list] = {s_: [] for s_ in active}
        for s_, pt, e in zip(owner, points, entries, strict=True):
            of_site[s_].append((pt, e))
        active = [s_ for s_ in active if lad.judge(s_, *zip(*of_site[s_], strict=True))]
    levels, verdict, pending = lad.levels, lad.verdict, lad.pending
    lasting = _last_late(levels, verdict, pending, last_late, ctx) if last_late else {}
    retried = (_late_retry(levels, verdict, pending, lasting, last_late, ctx,
                           {s for s in sites if lad.warm_site(s)}, int(late_retry))
               if last_late and late_retry else {})
    out = {s: {"levels": levels[s], "converged": verdict[s][0], "reason": verdict[s][1],
               "pending_N": pending.get(s),
               **({"last_late": lasting[s]} if s in lasting else {}),
               **({"late_retry": retried[s]} if s in retried else {}),
               **({"scatter": lad.scattered[s]} if s in lad.scattered else {})}
           for s in sites}
    for s_, c in checks.items():
        if c.get("t_min") and levels[s_]:  # the value measured from t_min
            r = levels[s_][0]
            early, err = _first_start(r)
            c["after"] = A.late_check(early, err, c["t"], c["flow"], c["t_end"])
        out[s_]["late"] = {k: v for k, v in c.items() if k not in ("t", "flow")}
    return out


@dataclass
class _Rounds:
    """The ladders of :func:`run_asymptotic` by rounds: each site's levels so far, its
    verdict and pending N once it has them, and what its next level is: its N, its TC
    duration (None: the default, which keeps the paper's points' store keys), the key of
    its last finished level (a warm start's state), its starts (``n_seeds``, switched by
    the scatter rule: ``scattered``) and why it is out of reach of N_max (``far_of``: it
    ends unless its next level is stored)."""

    sites: list
    N0: int
    N_max: int
    warm: bool | set
    n_seeds: dict
    collapse_t_c: tuple[float, ...] = ()
    scatter_seeds: int = 0
    scatter_z: float = A.Z_SAME
    levels: dict = field(init=False)
    verdict: dict = field(init=False, default_factory=dict)
    pending: dict = field(init=False, default_factory=dict)
    N_of: dict = field(init=False)
    tc_of: dict = field(init=False)
    last_key: dict = field(init=False)
    scattered: dict = field(init=False, default_factory=dict)
    far_of: dict = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        self.levels = {s: [] for s in self.sites}
        self.N_of = dict.fromkeys(self.sites, self.N0)
        self.tc_of = dict.fromkeys(self.sites)
        self.last_key = dict.fromkeys(self.sites)

    def warm_site(self, s: tuple[float, float]) -> bool:
        """Whether the site's next N starts from its last state."""
        return self.n_seeds[s] == 1 and (self.warm is True or (self.warm is not False
                                                               and s in self.warm))

    def points(self, s: tuple[float, float], store: Path, seed: int, common: dict,
               physics) -> list[dict]:
        """The points of the site's next level, one a start."""
        mu, nu = s
        N = self.N_of[s]
        starts_warm = N > self.N0 and self.warm_site(s)
        phys = physics(mu, nu) if physics else {}
        tc = {} if self.tc_of[s] is None else {"t_c": self.tc_of[s]}
        out = []
        for k in range(self.n_seeds[s]):
            pt = {"mu": mu, "nu": nu, "N": N, "seed": point_seed(seed + k, mu, nu),
                  **common, **phys, **tc, **({"warm": True} if starts_warm else {})}
            pt["save_state"] = str(state_path(store, point_key(pt)))
            if starts_warm:
                pt["warm_from"] = str(state_path(store, self.last_key[s]))
            out.append(pt)
        return out

    def judge(self, s: tuple[float, float], pts: tuple[dict, ...],
              es: tuple[dict, ...]) -> bool:
        """Take the site's level (its points and entries) and judge it; True where the
        site goes on to another level (the next N, or the same with a longer t_c or more
        starts)."""
        N = pts[0]["N"]
        if any(e.get("missing") for e in es):
            far = self.far_of.pop(s, None)
            self.verdict[s] = (False, far or f"not computed yet at N = {N}")
            if far is None:
                self.pending[s] = N
            return False
        bad = next((e for e in es if not e.get("ok")), None)
        if bad is not None:
            tc = pts[0].get("t_c", by_key("t_c").default)
            longer = _next_t_c(bad, tc, self.collapse_t_c)
            if longer is not None:
                self.tc_of[s] = longer
                return True
            self.verdict[s] = (False, f"failed at N = {N}"
                               + (f" (t_c = {tc:g})" if "t_c" in pts[0] else "")
                               + f": {bad.get('error')}")
            return False
        r = _level(list(pts), list(es))
        levels = self.levels[s]
        levels.append(r)
        self.last_key[s] = point_key(pts[0])
        self.far_of.pop(s, None)
        if self.scatter_seeds > 1 and self.n_seeds[s] == 1 and not self.warm_site(s):
            n_from = A.start_scatter(levels, z=self.scatter_z, rho=RHO, g=G)
            if n_from is not None:
                self.scattered[s] = {"trigger_N": N, "from_N": n_from,
                                     "seeds": self.scatter_seeds}
                self.n_seeds[s] = self.scatter_seeds
                self.levels[s] = [x for x in levels if x["grains"] < n_from]
                self.N_of[s] = n_from
                return True
        prev = levels[-2] if len(levels) > 1 else None
        if prev is not None and s in self.scattered \
                and prev["grains"] < self.scattered[s]["from_N"]:
            prev = None  # the rule compares two ensembles
        ok, why = A.asymptotic(prev, r, rho=RHO, g=G)
        if ok:
            self.verdict[s] = (True, "")
            return False
        if 2 * N > self.N_max:
            self.verdict[s] = (False, f"N_max = {self.N_max} reached: {why}")
            return False
        far = None if prev is None else A.out_of_reach(levels, self.N_max)
        if far is not None:  # ends here unless its next level is stored
            last = levels[-3:]
            self.far_of[s] = (
                f"N_max = {self.N_max} out of reach: 10 N_w above it at N = "
                + ", ".join(str(x["grains"]) for x in last) + " (N_w "
                + ", ".join(f"{x['grains_per_wave']:.3g}" for x in last)
                + f"), and above N = {far['N_last']} there with N_w falling at its last "
                f"doubling's rate ({far['rate']:.2f}) to {far['projected']:.3g}")
        self.N_of[s] = 2 * N
        return True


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


def _add_tally(into: dict, other: dict) -> None:
    """Add a :func:`grainpipe.executor.run_points` tally (counts, ``"files"`` and
    ``"written"``: sets,
    and ``"old"``: ``{store: {version: count}}``) into another."""
    for k, v in other.items():
        if k == "old":
            for st, versions in v.items():
                mine = into.setdefault("old", {}).setdefault(st, {})
                for ver, n in versions.items():
                    mine[ver] = mine.get(ver, 0) + n
        elif k in ("files", "written"):
            into.setdefault(k, set()).update(v)
        else:
            into[k] = into.get(k, 0) + v
