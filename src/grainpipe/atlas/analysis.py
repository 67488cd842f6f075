"""The atlas's judgements, as pure functions of measured points: when a point is
asymptotic, the power-law fits of the divergences, where the flocculent regime begins on
a transition cut and whether the change is sudden, and where the results depend on the
regularisation of collapse.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..freefall import ONE_SHOCK, free_fall_ratio

__all__ = ["FREE_FALL", "Z_LATE", "Z_SAME", "above_diagonal", "asymptotic",
           "depends_on_regularisation", "ensemble", "fit_power_law", "free_fall",
           "in_free_fall", "late_check", "mixed_states", "retry_lasts", "same_within_errors",
           "transition"]

#: two measurements agree "within their errors" when they differ by at most this many
#: combined standard errors
Z_SAME = 2.0
#: a site's early value "did not last" when the late one differs by more than this many
#: combined standard errors (the drift test's own level, grainpipe.steady.Z_MAX)
Z_LATE = 3.0
#: how a late check's windows give the error of their mean (:func:`late_check`):
#: ``"naive"``, their scatter over the square root of their number (the atlas's: the
#: windows, 1e4 time units each in the last check, are taken as independent), or
#: ``"correlated"``, :func:`grainpipe.stats.mean_with_error` (the statistical
#: inefficiency of the window series; replayed by ``validation/late_rule.py``)
LATE_ERROR = "naive"
#: which value of a level measured again from the late state is judged against the late
#: value (:func:`grainpipe.atlas.late._judge_retry`): ``"level"``, the level's mean over
#: its starts with the error of their scatter, which holds the flow's fluctuations
#: slower than one window (the atlas's since the thirty-second session: docs/atlas.md,
#: "The first start's error in the judgement from the late state"), or ``"first
#: start"``, the run the late check continues, with its own window's error (up to 30 times
#: too small in the slow corner; replayed by ``validation/late_rule.py``)
RETRY_VALUE = "level"
#: a level is in free fall through one shock when its free-fall ratio is at least this
#: (:data:`grainpipe.freefall.ONE_SHOCK`; where the flow rate has a limit of large N, R
#: falls as N^(-1/2))
FREE_FALL = ONE_SHOCK
#: "N at least 10 N_w"
WAVES_PER_SYSTEM = 10.0
#: the levels in a row whose N_w must lie above N_max / 10 for a ladder to be out of
#: reach of N_max (:func:`out_of_reach`)
REACH_LEVELS = 3


def free_fall(flow_rate: float | None, N: int, rho: float, g: float) -> float:
    """The free-fall ratio ``R = -<v> / sqrt(g L / 2)`` of a point of flow rate
    ``-rho <v>`` (:func:`grainpipe.freefall.free_fall_ratio`): 1 where every grain falls
    freely from rest through the whole pipe (one shock per system, the flow rate
    ``sqrt(g rho N / 2)`` growing as ``N^(1/2)``), ``1 / sqrt(k)`` for ``k`` equally
    spaced shocks. NaN for a NaN flow rate.

    >>> round(free_fall(63.2456, 8000, rho=100.0, g=0.01), 4)
    1.0
    """
    if flow_rate is None or not math.isfinite(flow_rate):
        return math.nan
    return free_fall_ratio(-flow_rate / rho, N / rho, g)


def in_free_fall(levels: Sequence[dict], rho: float, g: float) -> bool:
    """Whether a site's last two levels (N and 2N) are both in free fall through one
    shock (:data:`FREE_FALL`): its flow rate grew as ``N^(1/2)`` there, and it has no
    asymptotic regime up to its largest N."""
    if len(levels) < 2:
        return False
    return all(free_fall(r.get("flow_rate", math.nan), r["grains"], rho, g) >= FREE_FALL
               for r in levels[-2:])


def mixed_states(level: dict, rho: float, g: float) -> bool:
    """Whether a level measured from several starts (:func:`ensemble`) holds starts in
    different states: one falls freely through one shock (:func:`free_fall` at least
    :data:`FREE_FALL`), another does not. Its mean is then a mixture of two flows and its
    error their distance, not the error of one steady state. A single start never is.

    >>> mixed_states({"grains": 16000, "seed_flow_rates": [36.6, 39.9, 91.5, 51.1]},
    ...              rho=100.0, g=0.01)
    True
    >>> mixed_states({"grains": 32000, "seed_flow_rates": [40.8, 39.8, 41.7, 36.7]},
    ...              rho=100.0, g=0.01)
    False
    """
    R = [free_fall(q, level["grains"], rho, g) for q in level.get("seed_flow_rates") or []]
    return any(r >= FREE_FALL for r in R) and any(r < FREE_FALL for r in R)


def same_within_errors(a: float, ea: float, b: float, eb: float, z: float = Z_SAME) -> bool:
    """``|a - b| <= z sqrt(ea^2 + eb^2)`` (infinities agree with each other only; a NaN
    error never agrees)."""
    if math.isinf(a) or math.isinf(b):
        return a == b
    if not (math.isfinite(ea) and math.isfinite(eb)):
        return False
    return abs(a - b) <= z * math.hypot(ea, eb)


def asymptotic(prev: dict | None, cur: dict, rho: float | None = None,
               g: float | None = None) -> tuple[bool, str]:
    """Whether ``cur`` (at ``N``) is the asymptotic value, given ``prev`` (at ``N / 2``):
    both steady, ``N >= 10 N_w``, and N_w and the flow rate unchanged within their errors
    between ``N / 2`` and ``N``. With ``rho`` and ``g``, neither level may be an ensemble
    of starts in different states (:func:`mixed_states`): a mixture's wide error would
    let almost anything agree with it. Returns the verdict and, if false, why."""
    if prev is None:
        return False, "no measurement at N / 2 yet"
    if not (cur.get("steady") and prev.get("steady")):
        return False, "not steady within the budget"
    if rho is not None and g is not None:
        for name, r in (("N / 2", prev), ("N", cur)):
            if mixed_states(r, rho, g):
                return False, (f"the starts at {name} are in different states (one falls "
                               "freely through one shock, another does not)")
    nw = cur.get("grains_per_wave", math.inf)
    if math.isfinite(nw) and cur["grains"] < WAVES_PER_SYSTEM * nw:
        return False, f"N = {cur['grains']} < 10 N_w = {10 * nw:.0f}"
    if not same_within_errors(cur["grains_per_wave"], cur.get("grains_per_wave_err", math.nan),
                              prev["grains_per_wave"],
                              prev.get("grains_per_wave_err", math.nan)):
        return False, "N_w changed between N / 2 and N"
    if not same_within_errors(cur["flow_rate"], cur.get("flow_rate_err", math.nan),
                              prev["flow_rate"], prev.get("flow_rate_err", math.nan)):
        return False, "the flow rate changed between N / 2 and N"
    return True, ""


def out_of_reach(levels: Sequence[dict], N_max: float,
                 n_levels: int | None = None) -> dict | None:
    """Whether the rule's ``N >= 10 N_w`` (:func:`asymptotic`) cannot be met by
    ``N_max``: N_w above ``N_max / 10`` at each of a ladder's last ``n_levels`` levels
    (:data:`REACH_LEVELS`, 3: N / 4, N / 2, N), and still above ``N / 10`` at the last N
    the ladder may reach (``N 2^k <= N_max``) if it fell from N on at its last
    doubling's rate (``N_w(N) / N_w(N / 2)``; a growing N_w counts as constant). Three
    levels, because at one or two N_w can lie far above its later value (fewer than one
    wave in the system: (0.2, 0.5) had 594 at N = 4000, 3.5e5 at 8000, 401 at 16000;
    ``validation/reach_rule.py``). Returns ``{"N_last", "projected", "rate"}`` if out of
    reach, else None (also with fewer levels, N_w not finite at any of them, or ``2 N >
    N_max``)."""
    n = REACH_LEVELS if n_levels is None else n_levels
    if len(levels) < max(n, 2):
        return None
    nws = []
    for r in levels[-max(n, 2):]:
        try:
            nws.append(float(r.get("grains_per_wave")))
        except (TypeError, ValueError):
            return None
    if not all(math.isfinite(x) for x in nws) or not all(
            WAVES_PER_SYSTEM * x > N_max for x in nws[len(nws) - n:]):
        return None
    N = levels[-1]["grains"]
    k = 0
    while N * 2 ** (k + 1) <= N_max:
        k += 1
    if k == 0:
        return None
    rate = min(nws[-1] / nws[-2], 1.0)
    projected = nws[-1] * rate ** k
    if N * 2 ** k >= WAVES_PER_SYSTEM * projected:
        return None
    return {"N_last": int(N * 2 ** k), "projected": float(projected), "rate": float(rate)}


def start_scatter(levels: Sequence[dict], z: float = Z_SAME, rho: float | None = None,
                  g: float | None = None) -> int | None:
    """Whether a single-start ladder's values scatter between its starts instead of
    moving with N, and if so from which N to measure it from several starts.

    Every level of a ladder is another start (the seed is part of the point). The last
    three levels ``a, b, c`` (N/4, N/2, N) are judged: all steady, each at
    ``N >= 10 N_w`` (the size the rule of :func:`asymptotic` accepts), and the flow rate
    or N_w moves by more than ``z`` combined errors from ``a`` to ``b`` and again from
    ``b`` to ``c``, the other way. The rule's own test fails twice in a row in opposite
    directions at sizes it accepts: a trend with N cannot do that, a run's error bar
    that is smaller than the scatter between starts does (docs/atlas.md, "Near the
    diagonal one start is not enough"). One trend can: a free fall through one shock,
    whose flow grows as ``N^(1/2)`` until the shock breaks up at a larger N; so with
    ``rho`` and ``g`` given, a level in free fall (:func:`free_fall` at least
    :data:`FREE_FALL`) is never one of the three, and the several starts begin above
    the ladder's last such level.

    Returns
    -------
    int or None
        The smallest N of the ladder (``N0 2^k``, ``N0`` its first level) with
        ``N >= 10 max(N_w)`` over the three levels (and above any level in free fall):
        the site's levels from there on are to be measured from several starts. None if
        the ladder does not scatter so.
    """
    if len(levels) < 3:
        return None
    a, b, c = levels[-3:]
    nws = [r.get("grains_per_wave", math.nan) for r in (a, b, c)]
    if not all(r.get("steady") for r in (a, b, c)) or not all(map(math.isfinite, nws)):
        return None
    if any(r["grains"] < WAVES_PER_SYSTEM * nw for r, nw in zip((a, b, c), nws,
                                                                   strict=True)):
        return None
    falling = ([r["grains"] for r in levels
                if free_fall(r.get("flow_rate"), r["grains"], rho, g) >= FREE_FALL]
               if rho is not None and g is not None else [])
    if falling and max(falling) >= a["grains"]:
        return None

    def step(x: dict, y: dict, key: str) -> float:
        e = math.hypot(x.get(f"{key}_err", math.nan), y.get(f"{key}_err", math.nan))
        return (y[key] - x[key]) / e if e > 0 else math.nan

    for key in ("flow_rate", "grains_per_wave"):
        d1, d2 = step(a, b, key), step(b, c, key)
        if d1 * d2 < 0 and abs(d1) > z and abs(d2) > z:
            N = int(levels[0]["grains"])
            while N < WAVES_PER_SYSTEM * max(nws) or N <= max(falling, default=0):
                N *= 2
            return N
    return None


def ensemble(results: Sequence[dict]) -> dict:
    """One level of a site measured from several independent starts (seeds): the mean of
    each quantity over the runs, with the standard error of that mean from their scatter,
    ``std(ddof=1) / sqrt(S)``.

    Where a run's time average depends on its start (the diagonal mu = nu: docs/atlas.md,
    "The diagonal itself remembers its start"), a single run's error bar measures how well
    it knows its own value, not the model's; the spread over starts is the error of the
    asymptotic value. The rule of :func:`asymptotic` then applies to the means. N_w is
    infinite when every run has no waves, undefined (nan, never asymptotic) when only
    some have. Steady only if every run is; ``t_therm`` the longest, ``wall_s`` and
    ``events_total`` the sums;
    ``seeds``, ``seed_flow_rates``, ``seed_spread`` (the flow rate's standard deviation
    over starts) and ``run_err`` (the median of the runs' own errors) record the ensemble.
    """
    rs = list(results)
    if len(rs) == 1:
        return dict(rs[0])
    S = len(rs)

    def values(key):
        return np.array([float(r.get(key) if r.get(key) is not None else math.nan)
                         for r in rs])

    def mean_err(key):
        v = values(key)
        return float(np.mean(v)), float(np.std(v, ddof=1) / math.sqrt(S))

    out = dict(rs[0])
    q = values("flow_rate")
    out["flow_rate"], out["flow_rate_err"] = mean_err("flow_rate")
    nw = values("grains_per_wave")
    if np.all(np.isinf(nw)):
        out["grains_per_wave"], out["grains_per_wave_err"] = math.inf, math.nan
    elif np.all(np.isfinite(nw)):
        out["grains_per_wave"], out["grains_per_wave_err"] = mean_err("grains_per_wave")
    else:
        out["grains_per_wave"] = out["grains_per_wave_err"] = math.nan
    for key in ("collision_rate", "n_waves", "fano"):
        if key in out:
            out[key], out[f"{key}_err"] = mean_err(key)
    for key in ("wave_velocity", "wave_size", "wave_fraction", "cold_ratio",
                "neighbour_speed", "velocity_spread", "structure_low_k", "t_transient"):
        v = values(key)
        if np.any(np.isfinite(v)):
            out[key] = float(np.nanmean(v))
    out["steady"] = all(bool(r.get("steady")) for r in rs)
    out["errors_reliable"] = all(bool(r.get("errors_reliable")) for r in rs)
    out["t_therm"] = float(np.nanmax(values("t_therm")))
    out["wall_s"] = float(np.nansum(values("wall_s")))
    if all(r.get("events_total") is not None for r in rs):
        out["events_total"] = int(sum(int(r["events_total"]) for r in rs))
    else:  # not the first run's alone beside the sum of every run's wall time
        out.pop("events_total", None)
    out["seeds"] = [r.get("seed") for r in rs]
    out["seed_flow_rates"] = [float(x) for x in q]
    out["seed_flow_rate_errs"] = [float(x) for x in values("flow_rate_err")]
    out["seed_spread"] = float(np.std(q, ddof=1))
    out["run_err"] = float(np.median(values("flow_rate_err")))
    return out


def late_check(early: float, early_err: float, t: Sequence[float], flow: Sequence[float],
               t_end: float) -> dict:
    """Whether a site's early steady value lasts: the flow rate ``early`` ± ``early_err``
    measured by the ladder's first point against the same run continued to ``t_end``
    (:func:`grainpipe.atlas.points.late_point`: window means ``flow`` ending at ``t``).

    The late value is the mean of the windows after ``t_end / 2``, its error their
    scatter over the square root of their number. ``lasts`` is false when the two differ
    by more than :data:`Z_LATE` combined errors; then ``t_min = t_end / 2``, the time from
    which the ladder measures the site again (before it, the late windows were still on
    their way). An early value without an error bar (its window drifted: not claimed
    steady) is not judged: ``lasts`` None, ``t_min`` 0. ``late_halves``
    are the means of the late windows' two halves, ``halves_z`` their difference in
    combined errors (each half's windows' scatter over the square root of their number;
    nan with fewer than 2 windows in a half): whether the late value itself still moves.
    """
    t, f = np.asarray(t, float), np.asarray(flow, float)
    w = f[t > t_end / 2]
    if w.size < 2:
        raise ValueError(f"late_check needs 2 or more windows after t_end / 2, got {w.size}")
    late, late_err = float(w.mean()), _late_err(w)
    ok_err = early_err is not None and math.isfinite(early_err)
    z = abs(late - early) / math.hypot(early_err, late_err) if ok_err else math.nan
    lasts = bool(z <= Z_LATE) if ok_err else None
    h = w.size // 2
    a, b = w[:h], w[h:]
    halves_z = math.nan
    if a.size > 1 and b.size > 1:
        d = abs(a.mean() - b.mean())
        e = math.hypot(_late_err(a), _late_err(b))
        halves_z = d / e if e > 0 else (0.0 if d == 0 else math.inf)
    return {"early": float(early), "early_err": float(early_err) if ok_err else math.nan,
            "late": late, "late_err": late_err, "z": z, "rel": (late - early) / early,
            "lasts": lasts, "t_min": float(t_end / 2) if lasts is False else 0.0,
            "t_end": float(t_end), "late_halves": [float(a.mean()), float(b.mean())],
            "halves_z": float(halves_z)}


def _late_err(w: np.ndarray) -> float:
    """The error of the mean of late windows ``w`` (:data:`LATE_ERROR`, read now)."""
    if LATE_ERROR == "correlated":
        from ..stats import mean_with_error

        return float(mean_with_error(w).err)
    if LATE_ERROR != "naive":
        raise ValueError(f"LATE_ERROR = {LATE_ERROR!r}: 'naive' or 'correlated'")
    return float(w.std(ddof=1) / math.sqrt(w.size))


def retry_lasts(value: float, value_err: float, check: dict) -> dict:
    """Whether a site's value measured again from the late check's ``t_end / 2``
    (:func:`grainpipe.atlas.ladder.run_asymptotic`, ``late_retry``) is the late value that
    lasts: within :data:`Z_LATE` combined errors of the late windows' mean (``check``:
    :func:`late_check` of its first value), and the late windows' two halves within
    :data:`Z_LATE` of each other (``halves_z``: the late value no longer moves). A
    value without an error bar (not steady) does not last."""
    late, late_err = check["late"], check["late_err"]
    ok_err = value_err is not None and math.isfinite(value_err)
    z = abs(value - late) / math.hypot(value_err, late_err) if ok_err else math.nan
    hz = check.get("halves_z", math.nan)
    moves = not (math.isfinite(hz) and hz <= Z_LATE)
    return {"value": float(value), "value_err": float(value_err) if ok_err else math.nan,
            "late": float(late), "late_err": float(late_err), "z": float(z),
            "halves_z": float(hz), "lasts": bool(ok_err and z <= Z_LATE and not moves)}


def _fit(lx, ly, w, weighted):
    A_ = np.vstack([lx, np.ones_like(lx)]).T
    cov = np.linalg.inv((A_.T * w) @ A_)
    coef = cov @ (A_.T * w) @ ly
    resid = ly - A_ @ coef
    dof = max(lx.size - 2, 1)
    chi2 = float(np.sum(w * resid ** 2)) / dof
    if not weighted:  # the scatter is the error
        cov = cov * chi2
        chi2 = 1.0
    return coef, cov, chi2


def cut_fit(x: Sequence[float], points: Sequence[dict], law: str) -> dict:
    """The power law of N_w along a cut (:func:`fit_power_law`) over the points that
    measure the model itself: asymptotic (``converged``) and independent of the
    regularisation of collapse (``regularisation["depends"]`` false or unmeasured); a
    point that depends on it has no value of its own. ``excluded_depending`` counts the
    asymptotic points left out for that; without 3 usable points the exponent is nan and
    ``reason`` says why."""
    use = [bool(p["converged"]) and not (p.get("regularisation") or {}).get("depends", False)
           for p in points]
    n_dep = sum(bool(p["converged"]) and not u for p, u in zip(points, use, strict=True))
    fit = fit_power_law([xi for xi, u in zip(x, use, strict=True) if u],
                        [p["grains_per_wave"] for p, u in zip(points, use, strict=True) if u],
                        [p["grains_per_wave_err"] for p, u in zip(points, use, strict=True)
                         if u], law=law)
    if fit is None:
        fit = {"law": law, "exponent": math.nan, "exponent_err": math.nan, "range": [],
               "reason": "fewer than 3 asymptotic points that do not depend on the "
                         "regularisation"}
    fit["excluded_depending"] = n_dep
    return fit


def fit_power_law(x: Sequence[float], y: Sequence[float], yerr: Sequence[float] | None = None,
                  law: str = "x^-a", chi2_max: float = 3.0) -> dict | None:
    """Weighted least squares of ``log y = log A - a log x``, over the widest contiguous
    range of points (in ``x``) that a power law describes.

    A range is described when the fit's ``chi2 / dof <= chi2_max``; the widest such range
    of at least 3 points is reported (``holds: True``), else the fit over all points with
    ``holds: False`` (the data do not follow one power law). Returns ``{"law",
    "exponent", "exponent_err", "prefactor", "range", "points", "chi2_dof", "holds"}``
    (``exponent = a``; its error from the fit's covariance, scaled by ``sqrt(chi2 /
    dof)`` when that exceeds 1), or None with fewer than 3 usable points.
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    weighted = yerr is not None
    if weighted:
        e = np.asarray(yerr, float)
        ok &= np.isfinite(e) & (e > 0)
    if ok.sum() < 3:
        return None
    order = np.argsort(x[ok])
    xs, ys = x[ok][order], y[ok][order]
    ws = (ys / e[ok][order]) ** 2 if weighted else np.ones(xs.size)
    lx, ly = np.log(xs), np.log(ys)
    best = None
    n = xs.size
    for width in range(n, 2, -1):  # widest first
        for i in range(n - width + 1):
            sl = slice(i, i + width)
            coef, cov, chi2 = _fit(lx[sl], ly[sl], ws[sl], weighted)
            if chi2 <= chi2_max and (best is None or chi2 < best[2]):
                best = (coef, cov, chi2, sl)
        if best is not None:
            break
    holds = best is not None
    if best is None:
        coef, cov, chi2 = _fit(lx, ly, ws, weighted)
        best = (coef, cov, chi2, slice(0, n))
    coef, cov, chi2, sl = best
    return {"law": law, "exponent": float(-coef[0]),
            "exponent_err": math.sqrt(cov[0, 0] * max(chi2, 1.0)),
            "prefactor": float(math.exp(coef[1])),
            "range": [float(xs[sl][0]), float(xs[sl][-1])], "points": int(sl.stop - sl.start),
            "chi2_dof": chi2, "holds": holds}


def _crossing(x: np.ndarray, y: np.ndarray, i: int, level: float) -> float:
    """Where ``y`` crosses ``level`` between the points ``i - 1`` and ``i``, interpolated
    linearly in ``x``."""
    return float(x[i - 1] + (x[i] - x[i - 1]) * (level - y[i - 1]) / (y[i] - y[i - 1]))


def transition(nu: Sequence[float], fano: Sequence[float],
               thresholds: Sequence[float] = (1.0, 2.0, 10.0),
               step: float | None = None) -> dict:
    """Where the flocculent regime begins on a cut of fixed ``mu``, from the Fano factor,
    with no threshold on it.

    A jump first: if ``log10 F`` rises by at least one decade between two neighbouring
    points of the scan, the change is ``"sudden"`` and its bracket is the neighbouring
    pair with the largest such rise; ``nu_c`` is where ``log F`` crosses half-way between
    the pair's two values (interpolated linearly in ``nu``). Otherwise the change is
    ``"continuous"`` and ``nu_c`` is where ``log F`` crosses half-way between its lowest
    and highest value on the cut, the bracket the neighbouring pair across that level
    (``level_F`` is the level used in either case). ``nu_c_err`` is half the bracket,
    ``jump_decades`` the rise across it, ``rise_decades`` the whole rise along the cut.
    The levels are set by the cut itself because no fixed value of ``F`` separates the
    regimes at every ``N``: the gas of this model is more regular than independent grains
    at N = 1e3-1e4 (``F`` ~ 0.2-0.7) but has ``F`` = 1.4-2.4 at N = 1e5, mu = 0.15, while
    the flocculent regime has ``F`` of the order of the grains per cluster (10-1000), and
    there ``F`` still grows with nu and with time (coarsening), so that the half-way level
    of the whole cut can lie above the jump (at mu = 0.15, N = 1e5: F = 0.95 at nu = mu,
    25 at mu + 0.003, 258 at mu + 0.025). The crossings of the fixed ``thresholds``
    (``nu_c_F1``, ...) show how far a fixed threshold would move the location. A cut
    along which ``F`` varies by less than a decade is ``"undecided"`` (no flocculent
    regime on it, or not resolved), and so is one whose bracket is wider than the scan's
    ``step`` (if given: points of the scan are missing, so the rise may be spread).
    """
    order = np.argsort(nu)
    x = np.asarray(nu, float)[order]
    f = np.asarray(fano, float)[order]
    lf = np.log10(np.maximum(f, 1e-12))
    out = {"order_parameter": "fano", "points": int(x.size)}
    rise = float(lf.max() - lf.min()) if x.size else 0.0
    out["rise_decades"] = rise
    if x.size < 2 or rise < 1.0:
        out.update(nu_c=math.nan, nu_c_err=math.nan, kind="undecided",
                   reason="F varies by less than a decade along the cut")
        return out
    rises = np.diff(lf)
    k = int(np.argmax(rises))
    if rises[k] >= 1.0:  # a jump: the largest rise between neighbours
        i = k + 1
        level = 0.5 * (lf[k] + lf[i])
        kind = "sudden"
    else:
        level = 0.5 * (lf.max() + lf.min())
        i = int(np.flatnonzero(lf >= level)[0])
        kind = "continuous"
    out["level_F"] = float(10 ** level)
    if i == 0:
        out.update(nu_c=math.nan, nu_c_err=math.nan, kind="undecided",
                   reason="F is highest at the cut's lower end")
        return out
    lo, hi = x[i - 1], x[i]
    out["nu_c"] = _crossing(x, lf, i, level)
    out["nu_c_err"] = float(0.5 * (hi - lo))
    out["bracket"] = [float(lo), float(hi)]
    out["jump_decades"] = float(lf[i] - lf[i - 1])
    out["kind"] = kind
    if step is not None and hi - lo > step * (1 + 1e-9):
        out["kind"] = "undecided"
        out["reason"] = f"the bracket {hi - lo:.4g} is wider than the scan's step {step:g}"
    for t in thresholds:
        j = np.flatnonzero(f >= t)
        if j.size and j[0] > 0:
            out[f"nu_c_F{t:g}"] = _crossing(x, lf, int(j[0]), math.log10(t))
        else:
            out[f"nu_c_F{t:g}"] = math.nan
    return out


def cold_crossing(nu: Sequence[float], cold: Sequence[float],
                  level: float | None = None) -> dict:
    """Where the flow turns cold on a cut: a second order parameter beside the Fano
    factor, from the velocities instead of the positions.

    The first ``nu`` (scanning upwards) whose ``cold_ratio`` is at or below ``level``,
    ``log cold_ratio`` interpolated across the bracketing pair (``nu_c_cold``;
    ``nu_c_cold_err`` half that bracket). By default the level is set by the cut itself,
    as for :func:`transition`: half-way in ``log cold_ratio`` between its highest and
    lowest value on the cut (``level_cold``); ``cold_jump_decades`` is the fall across
    the bracket. NaN where the ratio varies by less than a decade along the cut, or the
    cut starts cold.
    """
    order = np.argsort(nu)
    x = np.asarray(nu, float)[order]
    c = np.asarray(cold, float)[order]
    ok = np.isfinite(c) & (c > 0)
    x, lc = x[ok], np.log10(c[ok]) if ok.any() else np.zeros(0)
    out = {"nu_c_cold": math.nan, "nu_c_cold_err": math.nan, "cold_jump_decades": math.nan}
    if x.size < 2 or (level is None and lc.max() - lc.min() < 1.0):
        return out
    ll = 0.5 * (lc.max() + lc.min()) if level is None else math.log10(level)
    out["level_cold"] = float(10 ** ll)
    below = np.flatnonzero(lc <= ll)
    if below.size == 0 or below[0] == 0:
        return out
    i = int(below[0])
    out["nu_c_cold"] = _crossing(x, -lc, i, -ll)  # a fall of lc: a rise of -lc
    out["nu_c_cold_err"] = float(0.5 * (x[i] - x[i - 1]))
    out["cold_jump_decades"] = float(lc[i - 1] - lc[i])
    return out


def above_diagonal(mu: float, nu: Sequence[float], fano: Sequence[float],
                   fano_err: Sequence[float | None], steady: Sequence[bool],
                   t_therm: Sequence[float] | None = None) -> dict:
    """How the flocculent side of a transition cut approaches the diagonal: the power law
    ``F = A (nu - mu)^-a`` of the Fano factor over the cut's steady points above it
    (:func:`fit_power_law`, weighted by their errors), and that of the thermalization
    time (unweighted: it is found on a grid of times, not with an error).

    ``a > 0`` means that the order parameter grows, not falls, as ``nu -> mu+``: the
    flocculent regime does not fade out continuously at the diagonal. Points above it
    that are not steady within the mode's thermalization budget are left out of both
    fits (their ``F`` is a transient, still growing) and counted in ``unsteady_above``;
    ``nearest_steady`` is the smallest ``nu - mu`` of a steady point.
    Returns ``{"fano_fit": {...} | None, "t_therm_fit": {...} | None, "steady_above",
    "unsteady_above", "nearest_steady"}`` (a fit is None with fewer than 3 points).
    """
    d = np.asarray(nu, float) - mu
    above = d > 1e-9
    st = np.asarray(steady, bool)
    use = above & st
    f = np.asarray(fano, float)
    e = np.array([math.nan if v is None else v for v in fano_err], float)
    out: dict = {"steady_above": int(use.sum()), "unsteady_above": int((above & ~st).sum()),
                 "nearest_steady": float(d[use].min()) if use.any() else math.nan}
    out["fano_fit"] = fit_power_law(d[use], f[use], e[use], law="(nu - mu)^-a")
    out["t_therm_fit"] = None
    if t_therm is not None:
        t = np.asarray(t_therm, float)
        out["t_therm_fit"] = fit_power_law(d[use], t[use], None, law="(nu - mu)^-a")
    return out


def refine_between(nu: Sequence[float], fano: Sequence[float]) -> float | None:
    """The next ``nu`` to measure to narrow the bracket of :func:`transition`: the
    midpoint of the bracketing pair (None if there is none)."""
    t = transition(nu, fano)
    if not math.isfinite(t.get("nu_c", math.nan)):
        return None
    lo, hi = t["bracket"]
    return round(0.5 * (lo + hi), 6)


def depends_on_regularisation(values: Sequence[tuple[float, float]], rel: float = 0.10,
                              z: float = 3.0, inflation: float = 1.5) -> bool:
    """Whether measurements ``(value, err)`` at different regularisations differ: some
    pair by more than ``rel`` relative and by more than ``z`` combined errors, each error
    inflated by ``inflation``.

    Another ``t_c`` gives another trajectory, so two runs differ as two seeds do; the
    reported errors are up to 1.4 times smaller than the scatter over seeds
    (docs/measurement.md), hence the inflation, and a change of a few per cent is within
    that scatter at this resolution, hence ``rel``.
    """
    vals = [(v, e) for v, e in values if math.isfinite(v)]
    for i, (a, ea) in enumerate(vals):
        for b, eb in vals[i + 1:]:
            err = inflation * math.hypot(ea, eb) if math.isfinite(ea) and math.isfinite(eb) \
                else 0.0
            if abs(a - b) > z * err and abs(a - b) > rel * max(abs(a), abs(b)):
                return True
    return False
