"""The late checks of a ladder and its measurements again from the late state
(:func:`grainpipe.atlas.ladder.run_asymptotic`, ``last_late`` and ``late_retry``): a
level's first start run on to a late t_end; where its value did not last, the last two
levels measured again from t_end / 2, doubling on where the rule fails there, and the
next stage (t_end doubled) where the value still moves."""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from ..executor import run_points
from ..store import load_result, make_dir, point_key, point_seed
from . import analysis as A
from .levels import (
    _adopt,
    _first_start,
    _level,
    _measure,
    _next_t_c,
    _read_shared,
    _slowness,
    _starts,
)
from .modes import RHO, G
from .points import atlas_point, late_point, state_path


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


def _late_checkpoints(points: list[dict], folder: Path) -> None:
    """Give each late point the stem of its checkpoints, in ``folder/states``
    (:func:`grainpipe.atlas.points.late_point`; a location, not part of its key)."""
    for pt in points:
        pt["checkpoint"] = str(state_path(folder, point_key(pt)).with_suffix(""))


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


def _late_retry(levels: dict, verdict: dict, pending: dict, lasting: dict,
                last_late: tuple[float, float, int], ctx: _Late, warm: set,
                stages: int = 1) -> dict:
    """The sites whose last value did not last (:func:`_last_late`) measured again from
    ``t_from = t_end / 2`` (:func:`run_asymptotic`, ``late_retry``): their last two
    levels, every start, each a fresh run from its own start's state at ``t_from``; the
    rule on those, and the last level's value (:func:`_retry_value`) against the late
    check's (:func:`A.retry_lasts`). Where the rule fails, N doubles on from ``t_from``
    (every start, and the new level's own late check, against which its value is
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
            # (its last level's first start will start from the check's state at t_end / 2)
            out[s_] |= {"pending": True, "pending_late_N": pt["N"],
                        "pending_late_from": _late_from(pt),
                        "pending_runs": [{"N": r["grains"], "starts": _starts(r),
                                          **({"from_waypoint": 1} if r is levels[s_][-1]
                                             else {})} for r in levels[s_][-2:]]}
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
        late_pts = [_late_point(s_, {"grains": step[s_][-1][0], "t_c": step[s_][-1][1]},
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
            kept = levels[s_][:-2] if first else levels[s_]  # the levels this step adds to
            mine = [(i, pt, e) for (o, i), pt, e in zip(owner, points, entries, strict=True)
                    if o == s_]
            late_missing = not first and late_of[s_].get("missing")
            missing = next((pt["N"] for _, pt, e in mine if e.get("missing")), None)
            if missing is None and late_missing:
                missing = step[s_][-1][0]
            if missing is not None:
                verdict[s_] = (False, f"not computed yet at N = {missing} (measured again "
                                      f"from t = {t_from:g}: {before})")
                pending[s_] = missing
                info |= _waiting(mine, late_pts[on.index(s_)] if late_missing else None)
                continue
            bad = next(((pt["N"], e) for _, pt, e in mine if not e.get("ok")), None)
            again = _after_collapse(bad, step[s_], mine, ctx.collapse_t_c)
            if again is not None:  # the level that collapsed and those above it again
                # with a longer t_c, and the last one's own late check, as levels doubled
                # on (as a ladder's levels would be)
                i, longer = again
                levels[s_] = kept + _levels_of(mine, i)
                nxt[s_] = [(N, longer, k) for N, _, k in step[s_][i:]]
                info.setdefault("longer_t_c", []).append({"N": step[s_][i][0],
                                                          "t_c": longer})
                continue
            if bad is None and not first and not late_of[s_].get("ok"):
                bad = (step[s_][-1][0], {"error": f"its late check: "
                                                 f"{late_of[s_].get('error')}"})
            if bad is not None:
                verdict[s_] = (False, f"{before}; measured again from t = {t_from:g}, failed "
                                      f"at N = {bad[0]}: {bad[1].get('error')}")
                info["error"] = str(bad[1].get("error"))
                continue
            levels[s_] = kept + _levels_of(mine, len(step[s_]))
            prev, cur = levels[s_][-2], levels[s_][-1]
            if first:
                check = check_of[s_]
            else:
                res = late_of[s_]["result"]
                check = A.late_check(*_first_start(cur), res["t"], res["flow"], t_end)
                info.setdefault("doubled", []).append(
                    {"N": cur["grains"], **{k: v for k, v in check.items() if k != "t_min"}})
            fields, judged, still = _judge_retry(prev, cur, check, before, t_from, ctx.N_max)
            info |= fields
            if judged is None:  # the rule failed: doubling on
                nxt[s_] = [(2 * cur["grains"], cur.get("t_c"), step[s_][-1][2])]
            else:
                verdict[s_] = judged
            if still:
                moving.append(s_)
        step = nxt
        firsts = set()
    return moving


def _waiting(mine: list, late: dict | None) -> dict:
    """What a site measured again from the late state (:func:`_retry_stage`; ``mine``:
    its ``(level index, point, entry)`` triples) still waits for, for its record: the
    starts not computed yet by N, among them those that will start from their late
    check's state at t_from (``from_waypoint``: it is kept, or ``late``, the level's
    late point not computed yet, will keep it), and that late check's N and the time its
    run starts from (:func:`_late_from`)."""
    left = [pt["N"] for _, pt, e in mine if e.get("missing")]
    served = [pt["N"] for _, pt, e in mine if e.get("missing") and pt.get("waypoint")
              and (Path(pt["waypoint"]).exists()
                   or (late is not None and pt["waypoint"] == late["waypoint"]))]
    return {"pending": True,
            "pending_runs": [{"N": N, "starts": left.count(N),
                              **({"from_waypoint": served.count(N)} if N in served else {})}
                             for N in sorted(set(left))],
            "pending_late_N": None if late is None else late["N"],
            **({"pending_late_from": _late_from(late)} if late is not None else {})}


def _late_from(pt: dict) -> float:
    """The time a late point's run (:func:`_late_point`) will start from, to price it:
    half its t_end where its trajectory's end is kept (``extend``: the check before it
    ran to there), else 0."""
    from ..resume import Checkpoints

    return pt["t_end"] / 2 if Checkpoints(pt["extend"], {}).sim_path.exists() else 0.0


def _judge_retry(prev: dict, cur: dict, check: dict, before: str, t_from: float,
                 N_max: float) -> tuple[dict, tuple[bool, str] | None, bool]:
    """The judgement of a site's last two levels measured again from ``t_from``
    (:func:`_retry_stage`) against its late check: the rule on them and the last level's
    value (:func:`_retry_value`) against the late one (:func:`A.retry_lasts`). Returns the
    record's
    fields, the verdict (None where the rule failed below ``N_max``: N doubles on) and
    whether the value is still moving (the rule passed, the value not the late one)."""
    value, err = _retry_value(cur)
    ok, why = A.asymptotic(prev, cur, rho=RHO, g=G)
    c = A.retry_lasts(value, err, check)
    fields = {"rule": ok, "why": why, **c}
    N = cur["grains"]
    if ok and c["lasts"]:
        return fields, (True, ""), False
    if not ok and 2 * N <= N_max:
        return fields, None, False
    if not ok:
        return fields, (False, f"{before}; measured again from t = {t_from:g}: "
                               f"N_max = {N_max:g} reached: {why}"), False
    moved = (f"its late windows' halves {c['halves_z']:.1f} errors apart"
             if not c["halves_z"] <= A.Z_LATE else
             f"F = {c['value']:.3g} ± {c['value_err']:.2g} against the late "
             f"{c['late']:.3g} ± {c['late_err']:.2g}")
    return fields, (False, f"{before}; measured again from t = {t_from:g} at N = {N}: "
                           f"still moving ({moved})"), True


def _retry_value(level: dict) -> tuple[float, float]:
    """The value of a level measured again from the late state that is judged against
    the late one, and its error (:data:`grainpipe.atlas.analysis.RETRY_VALUE`, read
    now): its first start's, or with ``"level"`` the level's own where it has several
    starts."""
    if A.RETRY_VALUE == "level" and len(level.get("seed_flow_rates") or ()) > 1:
        return level["flow_rate"], level["flow_rate_err"]
    if A.RETRY_VALUE not in ("first start", "level"):
        raise ValueError(f"RETRY_VALUE = {A.RETRY_VALUE!r}: 'first start' or 'level'")
    return _first_start(level)


def _levels_of(mine: list, n: int) -> list[dict]:
    """The first ``n`` levels (:func:`_level`) of a site's ``(level index, point,
    entry)`` triples in a step of :func:`_retry_stage`."""
    return [_level([pt for j, pt, _ in mine if j == i], [e for j, _, e in mine if j == i])
            for i in range(n)]


def _after_collapse(bad: tuple | None, specs: list, mine: list,
                    collapse_t_c: tuple[float, ...]) -> tuple[int, float] | None:
    """Which levels of a step of a measurement from the late state to measure again,
    and with which TC duration (:func:`_retry_stage`): ``(i, t_c)``, the step's levels
    from ``i`` on with the next of ``collapse_t_c`` above level ``i``'s, where the
    lowest level with a failed start, ``i``, failed in a CollapseError (a ladder's site
    keeps a longer t_c for its larger N too; ``bad``: the first failed ``(N, entry)``;
    ``specs``: the step's levels, ``mine``: their ``(level index, point, entry)``);
    else None."""
    if bad is None:
        return None
    i = min(j for j, _, e in mine if not e.get("ok"))
    first = next(e for j, _, e in mine if j == i and not e.get("ok"))
    longer = _next_t_c(first, specs[i][1], collapse_t_c)
    return None if longer is None else (i, longer)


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


def _starting_later(physics, checks: dict):
    """``physics`` with ``t_min`` added for the sites whose early value did not last."""
    def with_t_min(mu, nu):
        t_min = checks.get((mu, nu), {}).get("t_min")
        return {**(physics(mu, nu) if physics else {}), **({"t_min": t_min} if t_min else {})}
    return with_t_min
