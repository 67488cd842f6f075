"""What the atlas still costs, from its stored points: the wall time of each site's next
level and of its late work (a late check, or the measurements from the late state), in
the report's words (:func:`grainpipe.atlas.run.plane_outlook`)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .modes import AtlasMode

__all__ = ["LateRates", "fmt_duration"]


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
    its levels to run to ``t_from`` but a first start that starts from its late check's
    state there, and a late check's run to ``2 t_from`` from where it starts,
    ``pending_late_from``: 0, or ``t_from`` where it goes on from the end of the check
    before it); None for any other site."""
    if (p.get("last_late") or {}).get("pending") and last_late:
        return float(p["last_late"].get("N") or p["pending_N"]) * last_late[0]
    lr = p.get("late_retry") or {}
    if not lr.get("pending"):
        return None
    return (sum(r["N"] * (r["starts"] - r.get("from_waypoint", 0)) * lr["t_from"]
                for r in lr.get("pending_runs") or ())
            + (lr.get("pending_late_N") or 0)
            * (2 * lr["t_from"] - lr.get("pending_late_from", lr["t_from"])))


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


def _outlook(points: list[dict], seeds, mode: AtlasMode, workers: int,
             what: str, late_rate=None) -> str:
    """The sites still doubling among ``points`` (atlas.json points), their next level's
    N and its wall time (:func:`plane_outlook`); ``seeds(mu, nu)``: a level's starts
    where the scatter rule did not switch the site; ``late_rate``: the wall time per
    grain and time unit of a late check (:func:`_late_rate`'s, by site, or one number),
    which prices the sites waiting for theirs or for their measurement from the late
    state (None: they are counted, not priced). The three dearest next
    levels are named with their cost on one worker (where a site's ladder runs in one
    worker, no number of workers finishes sooner), and so are the three dearest sites
    waiting for their late work."""
    done = sum(bool(p.get("converged")) for p in points)
    pending, nexts, cost, cost_hi, unknown, late, late_s = 0, [], 0.0, 0.0, 0, 0, 0.0
    retry, retry_s, retry_from = 0, 0.0, set()
    rate = (late_rate if callable(late_rate) or late_rate is None
            else lambda site: late_rate)
    dearest: list[tuple[float, str]] = []
    dearest_late: list[tuple[float, str]] = []  # (its late work's wall time, the site)
    for p in points:
        N = p.get("pending_N")
        if p.get("converged") or not N:
            continue
        pending += 1
        work = _late_work(p, mode.last_late_check)
        site_rate = rate((p["mu"], p["nu"])) if rate else None
        if (p.get("last_late") or {}).get("pending"):
            late += 1  # a run to t_end from one start, not a level
            s = (work or 0.0) * (site_rate or 0.0)
            late_s += s
            dearest_late.append((s, f"({p['mu']:g}, {p['nu']:g}) its late check"))
            continue
        if work is not None:
            retry += 1
            s = work * (site_rate or 0.0)
            retry_s += s
            retry_from.add(p["late_retry"]["t_from"])
            dearest_late.append((s, f"({p['mu']:g}, {p['nu']:g}) from t = "
                                    f"{p['late_retry']['t_from']:g}"))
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
    if rate and len(dearest_late) > 1:
        waits += ("; the dearest of those (on one worker each): "
                  + ", ".join(f"{name} ({fmt_duration(s)})"
                              for s, name in sorted(dearest_late, reverse=True)[:3]))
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
