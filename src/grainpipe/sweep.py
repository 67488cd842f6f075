"""Many runs: a resumable, crash-safe store of finished points and a local process pool.

Every point is a dict of plain parameters; its result is written at once, atomically, to
``STORE/<key>.json`` (``key`` derived from the parameters alone), so rerunning the same
work skips finished points and a crash loses at most the points in flight. Seeds are
derived from the point, never from the order of execution, so the results do not depend
on how the work was scheduled or interrupted.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import traceback
import zlib
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from .errors import GrainpipeError, ParameterError

__all__ = ["asymptotic_point", "measure_point", "point_key", "point_seed", "run_points"]


def point_key(point: dict[str, Any]) -> str:
    """A file-name-safe key determined by the point's parameters."""
    text = json.dumps(point, sort_keys=True, default=float)
    digest = hashlib.sha1(text.encode()).hexdigest()[:16]
    head = "_".join(f"{k}{point[k]:g}" if isinstance(point[k], float) else f"{k}{point[k]}"
                    for k in ("mu", "nu", "N") if k in point)
    return f"{head}_{digest}" if head else digest


def point_seed(base: int, *values: float) -> int:
    """Seed derived deterministically from a base seed and parameter values."""
    text = ",".join(repr(float(v)) for v in values)
    return (zlib.crc32(text.encode()) ^ (base * 2654435761)) % (2**31)


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, default=_json_default))
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _json_default(v):
    if isinstance(v, float | int):
        return v
    return str(v)


def _encode(result: dict) -> dict:
    return {k: ("inf" if isinstance(v, float) and math.isinf(v) and v > 0 else
                "-inf" if isinstance(v, float) and math.isinf(v) else
                None if isinstance(v, float) and math.isnan(v) else v)
            for k, v in result.items()}


def _decode(result: dict) -> dict:
    return {k: (math.inf if v == "inf" else -math.inf if v == "-inf" else
                math.nan if v is None else v) for k, v in result.items()}


def _call(func: Callable, point: dict) -> dict:
    try:
        return {"ok": True, "result": func(**point)}
    except (GrainpipeError, ValueError, ArithmeticError) as exc:
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    except Exception as exc:  # a failed point is recorded, never stops the sweep
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc()}


def load_result(store: Path, point: dict) -> dict | None:
    """The stored result of ``point``, or None; a damaged entry is moved aside, not lost."""
    path = Path(store) / f"{point_key(point)}.json"
    if not path.exists():
        return None
    try:
        entry = json.loads(path.read_text())
        if entry.get("point") != json.loads(json.dumps(point, default=float)):
            raise ValueError("stored point differs")
    except (ValueError, OSError):
        path.replace(path.with_suffix(".damaged"))
        return None
    if entry.get("ok"):
        entry["result"] = _decode(entry["result"])
    return entry


def run_points(func: Callable[..., dict], points: Iterable[dict], store: str | os.PathLike,
               *, workers: int | None = None, cost: Callable[[dict], float] | None = None,
               progress: bool = True, desc: str = "points") -> list[dict]:
    """Evaluate ``func(**point)`` for every point, in parallel, persisting each result.

    Parameters
    ----------
    func : callable
        A module-level function (picklable) returning a dict of floats / ints / strings.
    points : iterable of dict
        Keyword arguments of ``func``; JSON-serialisable.
    store : path
        Directory of the per-point result files (created if missing).
    workers : int, optional
        Processes (default: all cores); 1 runs in this process.
    cost : callable, optional
        Estimated relative cost of a point: expensive points are started first.
    progress : bool
        Progress bar with ETA and the number of failed points (if stderr is a terminal).

    Returns
    -------
    list of dict
        One entry per point, in the order given: ``{"point", "ok", "result" | "error"}``.
    """
    points = list(points)
    store = Path(store)
    store.mkdir(parents=True, exist_ok=True)
    if workers is None:
        workers = os.cpu_count() or 1
    if not isinstance(workers, int) or workers < 1:
        raise ParameterError(f"workers must be an integer >= 1, got {workers!r}")
    entries: dict[int, dict] = {}
    todo = []
    for i, p in enumerate(points):
        stored = load_result(store, p)
        if stored is not None:
            entries[i] = stored
        else:
            todo.append(i)
    if cost is not None:
        todo.sort(key=lambda i: -cost(points[i]))
    failed = sum(1 for e in entries.values() if not e.get("ok"))
    bar = tqdm(total=len(points), initial=len(entries), desc=desc, unit="pt",
               disable=None if progress else True, dynamic_ncols=True)

    def finish(i: int, outcome: dict) -> None:
        nonlocal failed
        entry = {"point": points[i], **outcome}
        if outcome.get("ok"):
            entry["result"] = _encode(outcome["result"])
        _write_json(store / f"{point_key(points[i])}.json", entry)
        if outcome.get("ok"):
            entry["result"] = _decode(entry["result"])
        else:
            failed += 1
        entries[i] = entry
        bar.update(1)
        bar.set_postfix(failed=failed)

    try:
        if workers == 1 or len(todo) <= 1:
            for i in todo:
                finish(i, _call(func, points[i]))
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                pending = {pool.submit(_call, func, points[i]): i for i in todo}
                while pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        finish(pending.pop(fut), fut.result())
    finally:
        bar.close()
    return [entries[i] for i in range(len(points))]


def measure_point(mu: float, nu: float, N: int, rho: float = 100.0, g: float = 0.01,
                  seed: int = 1, t_run: float = 1000.0, t_c: float = 1e-9,
                  waves: bool = True) -> dict:
    """One steady-state measurement (``run_experiment`` with detected thermalization)."""
    from .experiment import run_experiment
    from .params import Params

    params = Params(N=N, mu=mu, nu=nu, rho=rho, g=g, seed=seed, t_c=t_c)
    r = run_experiment(params, "auto", t_run, waves=waves)
    return {k: v for k, v in r.to_dict().items() if v is not None}


def asymptotic_point(mu: float, nu: float, N0: int = 500, N_max: int = 4000,
                     rho: float = 100.0, g: float = 0.01, seed: int = 1,
                     t_run: float = 2000.0, tol: float = 0.1, factor: float = 4.0,
                     t_c: float = 1e-9) -> dict:
    """The paper's asymptotic limit at one (mu, nu): double N at fixed density until N_w
    and the flow rate change by less than ``tol`` (relative) and ``N >= factor N_w``.

    Returns the last measurement plus ``N_used``, ``converged`` and the ``N_w`` sequence.
    """
    N = N0
    prev = None
    history = []
    while True:
        r = measure_point(mu, nu, N, rho, g, point_seed(seed, mu, nu, N), t_run, t_c)
        nw = r["grains_per_wave"]
        history.append(nw)
        done = False
        if prev is not None:
            p_nw, p_q = prev["grains_per_wave"], prev["flow_rate"]
            same_q = abs(r["flow_rate"] - p_q) <= tol * abs(p_q)
            if math.isinf(nw) and math.isinf(p_nw):
                done = same_q
            elif math.isfinite(nw) and math.isfinite(p_nw):
                done = same_q and abs(nw - p_nw) <= tol * p_nw and N >= factor * nw
        if done or 2 * N > N_max:
            r.update(N_used=N, converged=done,
                     N_w_history=",".join("inf" if math.isinf(x) else f"{x:.4g}"
                                          for x in history))
            return r
        prev = r
        N *= 2
