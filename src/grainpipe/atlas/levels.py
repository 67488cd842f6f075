"""Measuring a batch of ladder points (:func:`grainpipe.atlas.ladder.run_asymptotic`):
each point through :func:`grainpipe.executor.run_points`, copied from another part's store
where it holds it, measured again with a longer thermalization budget where it was not
steady, and a level's starts combined into one result."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

from ..executor import run_points
from ..schema import by_key
from ..store import load_result, point_key, result_path, save_result
from . import analysis as A
from .points import atlas_point, state_path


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


def _slowness(mu: float, nu: float) -> float:
    """The expected relative cost of a point at ``(mu, nu)`` (slow at small mu and large
    nu, where waves are large and thermalization long), to start the costly ones first."""
    return nu / max(mu, 0.05)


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


def _first_start(r: dict) -> tuple[float, float]:
    """The flow rate and error of a level's first start (the level itself for one)."""
    if r.get("seed_flow_rates"):
        return r["seed_flow_rates"][0], r["seed_flow_rate_errs"][0]
    err = r.get("flow_rate_err")
    return r["flow_rate"], math.nan if err is None else err


def _starts(level: dict) -> int:
    """How many starts a level (:func:`_level`) was measured from."""
    return len(level.get("seed_flow_rates") or [None])


def _next_t_c(entry: dict, tc: float | None,
              collapse_t_c: tuple[float, ...]) -> float | None:
    """The TC duration a point that failed (``entry``) with ``tc`` (None: the default)
    is measured again with: where it ended in a CollapseError, the first of
    ``collapse_t_c`` above ``tc``; else None."""
    if not str(entry.get("error", "")).startswith("CollapseError"):
        return None
    tc = by_key("t_c").default if tc is None else tc
    return next((t for t in collapse_t_c if t > tc), None)
