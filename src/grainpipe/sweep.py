"""Many runs: a resumable, crash-safe store of finished points and a local process pool.

Every point is a dict of plain parameters; its result is written at once, atomically, to
``STORE/<key>.json`` (``key`` derived from the parameters alone), so rerunning the same
work skips finished points and a crash loses at most the points in flight. Seeds are
derived from the point, never from the order of execution, so the results do not depend
on how the work was scheduled or interrupted. Each stored result carries the version of
grainpipe that computed it; a point stored by another version is recomputed (with a
warning saying how many), unless old points are accepted explicitly, so that one dataset
never silently mixes two versions' physics.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import traceback
import warnings
import zlib
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from ._version import __version__
from .errors import GrainpipeError, GrainpipeWarning, ParameterError
from .interrupt import check as check_interrupt
from .interrupt import requested as interrupt_requested
from .params import DEFAULT_T_C, TC_RULES

__all__ = ["SweepSpec", "asymptotic_point", "measure_point", "parse_range", "point_key",
           "point_seed", "run_points", "run_sweep"]


def make_dir(path: str | os.PathLike, what: str) -> Path:
    """Create ``path`` (and parents) or raise a ParameterError naming ``what`` and why."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"cannot create {what} {str(path)!r}: {exc.strerror}") from None
    return path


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


def _die_with_parent() -> None:
    """Pool initializer. Interrupts are the parent's business: a worker ignores Ctrl-C
    (the parent stops the pool) and dies quietly on SIGTERM, instead of inheriting the
    parent's handler; and, on Linux, it is killed when the sweep process dies (even by
    kill -9) instead of lingering as an orphan."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _call(func: Callable, point: dict) -> dict:
    try:
        return {"ok": True, "result": func(**point)}
    except (GrainpipeError, ValueError, ArithmeticError) as exc:
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    except Exception as exc:  # a failed point is recorded, never stops the sweep
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc()}


def load_result(store: Path, point: dict, *, accept_old: bool = True) -> dict | None:
    """The stored result of ``point``, or None; a damaged entry is moved aside, not lost.

    With ``accept_old=False`` an entry written by another grainpipe version counts as
    missing (it is recomputed and overwritten).
    """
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
    if not accept_old and entry.get("grainpipe_version") != __version__:
        return None
    if entry.get("ok"):
        entry["result"] = _decode(entry["result"])
    return entry


def run_points(func: Callable[..., dict], points: Iterable[dict], store: str | os.PathLike,
               *, workers: int | None = None, cost: Callable[[dict], float] | None = None,
               progress: bool = True, desc: str = "points", client=None,
               accept_old: bool = False) -> list[dict]:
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
    client : distributed.Client, optional
        Run the points on this Dask cluster instead of a local process pool (the results
        are still persisted here, by this process, as they arrive).
    accept_old : bool
        Use stored points of other grainpipe versions as they are (default: recompute
        them, with a warning; never a silent mix of versions).

    Returns
    -------
    list of dict
        One entry per point, in the order given: ``{"point", "ok", "result" | "error"}``.
    """
    points = list(points)
    store = make_dir(store, "the point store")
    if workers is None:
        workers = os.cpu_count() or 1
    if not isinstance(workers, int) or workers < 1:
        raise ParameterError(f"workers must be an integer >= 1, got {workers!r}")
    entries: dict[int, dict] = {}
    todo = []
    old: dict[str, int] = {}
    for i, p in enumerate(points):
        stored = load_result(store, p)
        version = None if stored is None else stored.get("grainpipe_version")
        if stored is not None and version != __version__:
            old[str(version or "before 0.3.0")] = old.get(str(version or "before 0.3.0"),
                                                         0) + 1
            if not accept_old:
                stored = None
        if stored is not None:
            entries[i] = stored
        else:
            todo.append(i)
    if old:
        versions = ", ".join(f"{n} by grainpipe {v}" for v, n in sorted(old.items()))
        warnings.warn(
            f"{sum(old.values())} stored point(s) in {str(store)!r} were computed by another "
            f"version ({versions}; this is {__version__}): "
            + ("used as they are (--accept-old-points)" if accept_old else
               "recomputing them (--accept-old-points would use them as they are)"),
            GrainpipeWarning, stacklevel=2)
    if cost is not None:
        todo.sort(key=lambda i: -cost(points[i]))
    failed = sum(1 for e in entries.values() if not e.get("ok"))
    bar = tqdm(total=len(points), initial=len(entries), desc=desc, unit="pt",
               disable=None if progress else True, dynamic_ncols=True)

    def finish(i: int, outcome: dict) -> None:
        nonlocal failed
        entry = {"point": points[i], "grainpipe_version": __version__, **outcome}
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
        if client is not None:
            _run_dask(client, func, points, todo, finish)
        elif workers == 1 or len(todo) <= 1:
            for i in todo:
                finish(i, _call(func, points[i]))
                check_interrupt()
        else:
            _run_pool(workers, func, points, todo, finish)
    finally:
        bar.close()
    return [entries[i] for i in range(len(points))]


def _run_pool(workers, func, points, todo, finish) -> None:
    """Local processes; on an interrupt the running points are abandoned (they were not
    finished, so nothing is lost) and the workers stopped."""
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_die_with_parent)
    pending = {pool.submit(_call, func, points[i]): i for i in todo}
    try:
        while pending:
            done, _ = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            for fut in done:
                try:
                    result = fut.result()
                except BrokenProcessPool:
                    if interrupt_requested():  # SIGTERM to the group reached the workers
                        raise KeyboardInterrupt from None
                    raise GrainpipeError(
                        "a worker process died (killed, or out of memory?); the finished "
                        "points are kept, rerun the same command to resume") from None
                finish(pending.pop(fut), result)
            check_interrupt()
    except BaseException:
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


def _run_dask(client, func, points, todo, finish) -> None:
    """A Dask cluster; points are submitted expensive first (priority) and collected as
    they finish."""
    from distributed import wait as dask_wait

    pending = {client.submit(_call, func, points[i], pure=False, priority=-rank): i
               for rank, i in enumerate(todo)}
    try:
        while pending:
            try:
                done, _ = dask_wait(list(pending), timeout=0.5,
                                    return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = []
            for fut in done:
                finish(pending.pop(fut), fut.result())
            check_interrupt()
    except BaseException:
        client.cancel(list(pending))
        raise


def measure_point(mu: float, nu: float, N: int, rho: float = 100.0, g: float = 0.01,
                  seed: int = 1, t_run: float = 1000.0, t_c: float = DEFAULT_T_C,
                  waves: bool = True, tc_rule: str = "elastic") -> dict:
    """One steady-state measurement (``run_experiment`` with detected thermalization)."""
    from .experiment import run_experiment
    from .params import Params

    params = Params(N=N, mu=mu, nu=nu, rho=rho, g=g, seed=seed, t_c=t_c, tc_rule=tc_rule)
    r = run_experiment(params, "auto", t_run, waves=waves)
    return {k: v for k, v in r.to_dict().items() if v is not None}


def asymptotic_point(mu: float, nu: float, N0: int = 500, N_max: int = 4000,
                     rho: float = 100.0, g: float = 0.01, seed: int = 1,
                     t_run: float = 2000.0, tol: float = 0.1, factor: float = 4.0,
                     t_c: float = DEFAULT_T_C, tc_rule: str = "elastic") -> dict:
    """The paper's asymptotic limit at one (mu, nu): double N at fixed density until N_w
    and the flow rate change by less than ``tol`` (relative) and ``N >= factor N_w``,
    both measurements steady (their windows passed the drift test).

    Returns the last measurement plus ``N_used``, ``converged`` and the ``N_w`` sequence.
    """
    N = N0
    prev = None
    history = []
    while True:
        r = measure_point(mu, nu, N, rho, g, point_seed(seed, mu, nu, N), t_run, t_c,
                          tc_rule=tc_rule)
        nw = r["grains_per_wave"]
        history.append(nw)
        done = False
        if prev is not None and r.get("steady") and prev.get("steady"):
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


# ------------------------------------------------------------------------------ sweeps
def parse_range(text: str | Iterable[float], name: str = "range") -> tuple[float, ...]:
    """``"start:stop:step"`` (stop included) or ``"a,b,c"`` (or a sequence) as floats."""
    if not isinstance(text, str):
        try:
            values = tuple(float(v) for v in text)
        except (TypeError, ValueError):
            raise ParameterError(f"{name} must be numbers, got {text!r}") from None
    elif ":" in text:
        parts = text.split(":")
        try:
            start, stop, step = (float(p) for p in parts)
        except ValueError:
            raise ParameterError(f"{name} {text!r} must be START:STOP:STEP with numbers") \
                from None
        if not all(math.isfinite(v) for v in (start, stop, step)) or step <= 0:
            raise ParameterError(f"{name} {text!r}: need finite values and STEP > 0")
        if stop < start:
            raise ParameterError(f"{name} {text!r} is empty: STOP < START")
        n = math.floor((stop - start) / step + 1e-9)
        if n > 100_000:
            raise ParameterError(f"{name} {text!r} has more than 100000 values")
        values = tuple(round(start + k * step, 12) for k in range(n + 1))
    else:
        try:
            values = tuple(float(v) for v in text.split(",") if v.strip())
        except ValueError:
            raise ParameterError(f"{name} {text!r} must be START:STOP:STEP or a comma list "
                                 "of numbers") from None
    if not values:
        raise ParameterError(f"{name} {text!r} is empty")
    if not all(math.isfinite(v) for v in values):
        raise ParameterError(f"{name} {text!r} has non-finite values")
    if len(set(values)) != len(values):
        raise ParameterError(f"{name} {text!r} repeats values")
    return values


@dataclass(frozen=True)
class SweepSpec:
    """A sweep over (mu, nu[, seed]): what is measured at every point.

    ``N`` is the grain number, or ``None`` for the asymptotic mode (N doubled from ``N0``
    up to ``N_max`` at fixed density until N_w and the flow rate converge, as the paper
    did). ``seeds`` replicas per point get seeds derived from (base seed, mu, nu, N,
    replica), independent of the order of execution.
    """

    mu: tuple[float, ...]
    nu: tuple[float, ...]
    N: int | None = 400
    rho: float = 100.0
    g: float = 0.01
    t_run: float = 2000.0
    t_c: float = DEFAULT_T_C
    tc_rule: str = "elastic"
    seeds: int = 1
    seed: int = 1
    N0: int = 500
    N_max: int = 4000

    def __post_init__(self):
        for name in ("mu", "nu"):
            vals = getattr(self, name)
            if not vals or any(not 0 <= v <= 1 for v in vals):
                raise ParameterError(f"{name} values must lie in [0, 1], got {vals!r}")
        if self.N is not None and (not isinstance(self.N, int) or self.N < 2):
            raise ParameterError(f"grains must be an integer >= 2, got {self.N!r}")
        if not isinstance(self.seeds, int) or self.seeds < 1:
            raise ParameterError(f"seeds must be an integer >= 1, got {self.seeds!r}")
        for name in ("rho", "t_run"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ParameterError(f"{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.g, int | float) and math.isfinite(self.g) and self.g >= 0):
            raise ParameterError(f"gravity must be a finite number >= 0, got {self.g!r}")
        if 0 in self.mu and self.t_c == 0:
            raise ParameterError("mu = 0 needs the TC model (t_c > 0)")
        if self.tc_rule not in TC_RULES:
            raise ParameterError(f"tc_rule must be one of {', '.join(TC_RULES)}, got "
                                 f"{self.tc_rule!r}")

    def points(self) -> list[dict]:
        # the rule is named only where it is not the default, so that the points (and
        # their store keys) of a default sweep stay those of earlier versions
        rule = {} if self.tc_rule == "elastic" else {"tc_rule": self.tc_rule}
        out = []
        for mu in self.mu:
            for nu in self.nu:
                for k in range(self.seeds):
                    if self.N is None:
                        out.append({"mu": mu, "nu": nu, "N0": self.N0, "N_max": self.N_max,
                                    "rho": self.rho, "g": self.g,
                                    "seed": point_seed(self.seed + 1000 * k, mu, nu),
                                    "t_run": self.t_run, "t_c": self.t_c, **rule})
                    else:
                        out.append({"mu": mu, "nu": nu, "N": self.N, "rho": self.rho,
                                    "g": self.g, "t_run": self.t_run, "t_c": self.t_c,
                                    "seed": point_seed(self.seed + 1000 * k, mu, nu,
                                                       self.N), **rule})
        return out

    def to_dict(self) -> dict:
        return asdict(self)


def _cost(point: dict) -> float:
    # collisions per grain grow as mu falls and nu rises; N sets the size
    return point.get("N", point.get("N_max", 1000)) * (1 + point["nu"]) / max(point["mu"],
                                                                              0.05)


def run_sweep(spec: SweepSpec, out: str | os.PathLike, *, workers: int | None = None,
              client=None, progress: bool = True, accept_old: bool = False):
    """Run (or resume) a sweep and write its ``xarray.Dataset`` to ``out`` (netCDF).

    Finished points are stored in ``OUT.points/`` as they finish (and kept afterwards, so
    a larger grid reuses them): a sweep killed at any moment resumes with the same command
    and loses at most the points in flight.

    Returns
    -------
    xarray.Dataset
        Dims ``(mu, nu, seed)``: every numeric observable of ``grainpipe run --json`` with
        its error bar, ``t_therm``, ``N_used``, flags ``steady`` / ``converged`` /
        ``ok``, ``events_total`` and ``wall_s``, plus ``error`` (text) for failed points.
        ``wall_s`` is the only field that depends on the machine and the executor.
    """
    import xarray as xr

    out = Path(out)
    if out.is_dir():
        raise ParameterError(f"--out {str(out)!r} is a directory; give a file name")
    if not out.parent.is_dir():
        raise ParameterError(f"directory {str(out.parent)!r} does not exist")
    store = out.with_name(out.name + ".points")
    func = asymptotic_point if spec.N is None else measure_point
    entries = run_points(func, spec.points(), store, workers=workers, cost=_cost,
                         progress=progress, desc="sweep", client=client,
                         accept_old=accept_old)
    shape = (len(spec.mu), len(spec.nu), spec.seeds)
    numeric: dict[str, np.ndarray] = {}
    text = np.full(shape, "", dtype=object)
    regime = np.full(shape, "", dtype=object)
    ok = np.zeros(shape, dtype=np.int8)
    versions = np.full(shape, "", dtype=object)
    skip = {"mu", "nu", "recording", "regime", "N_w_history", "seed", "grains"}
    for idx, e in enumerate(entries):
        i, rest = divmod(idx, len(spec.nu) * spec.seeds)
        j, k = divmod(rest, spec.seeds)
        versions[i, j, k] = e.get("grainpipe_version") or "before 0.3.0"
        if not e.get("ok"):
            text[i, j, k] = e.get("error", "unknown error")
            continue
        ok[i, j, k] = 1
        r = dict(e["result"])
        r.setdefault("N_used", r.get("grains"))
        regime[i, j, k] = r.get("regime", "")
        for key, v in r.items():
            if key in skip or isinstance(v, str) or v is None:
                continue
            arr = numeric.setdefault(key, np.full(shape, np.nan))
            arr[i, j, k] = float(v)
    ds = xr.Dataset(coords={"mu": list(spec.mu), "nu": list(spec.nu),
                            "seed": np.arange(spec.seeds)})
    for key in sorted(numeric):
        ds[key] = (("mu", "nu", "seed"), numeric[key])
    ds["ok"] = (("mu", "nu", "seed"), ok)
    ds["regime"] = (("mu", "nu", "seed"), regime.astype(str))
    ds["error"] = (("mu", "nu", "seed"), text.astype(str))
    ds["computed_by"] = (("mu", "nu", "seed"), versions.astype(str),
                         {"long_name": "grainpipe version that computed the point"})
    import datetime as _dt
    import sys

    ds.attrs.update({"sweep_json": json.dumps(spec.to_dict()),
                     "grainpipe_version": __version__, "command": " ".join(sys.argv),
                     "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                     "points": len(entries),
                     "failed": int((ok == 0).sum()),
                     "asymptotic": int(spec.N is None)})
    tmp = out.with_name(f".{out.name}.tmp")
    ds.to_netcdf(tmp, engine="h5netcdf")
    os.replace(tmp, out)
    return ds
