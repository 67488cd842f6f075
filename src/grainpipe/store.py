"""A resumable, crash-safe store of finished points.

Every point is a dict of plain parameters; its result is written at once, atomically, to
``STORE/<key>.json`` (``key`` derived from the parameters alone), so rerunning the same
work skips finished points and a crash loses at most the points in flight. Each stored
result carries the version of grainpipe that computed it, so that a store written by
another version is never silently mixed with new results
(:func:`grainpipe.executor.run_points` recomputes such points, or uses them only when
asked to).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import zlib
from pathlib import Path
from typing import Any

from ._version import __version__
from .summary import decode_floats, encode_floats

__all__ = ["Claims", "load_result", "make_dir", "point_key", "point_seed", "result_path",
           "save_result"]


def make_dir(path: str | os.PathLike, what: str) -> Path:
    """Create ``path`` (and parents) or raise a WriteError naming ``what`` and why."""
    from .files import WriteError, _reason

    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WriteError(f"cannot create {what} {str(path)!r}: {_reason(exc)}") from None
    return path


#: arguments of a point that say where its files are, not what it computes: left out of its
#: key and of the comparison with the stored point, so that a moved store still resumes
LOCATION_KEYS = ("warm_from", "save_state", "checkpoint", "waypoint", "extend")


def _parameters(point: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in point.items() if k not in LOCATION_KEYS}


def point_key(point: dict[str, Any]) -> str:
    """A file-name-safe key determined by the point's parameters (not its
    :data:`LOCATION_KEYS`)."""
    point = _parameters(point)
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
    from .files import write_text_atomic

    write_text_atomic(path, json.dumps(data, default=_json_default), what="point file",
                      safe=f"the points finished before are intact in "
                           f"{path.parent!s}/; free space and rerun the same command "
                           "to resume")


def _json_default(v):
    if isinstance(v, float | int):
        return v
    return str(v)


def result_path(store: str | os.PathLike, point: dict) -> Path:
    """The file holding ``point``'s result in ``store``."""
    return Path(store) / f"{point_key(point)}.json"


def load_result(store: Path, point: dict, *, accept_old: bool = True) -> dict | None:
    """The stored result of ``point``, or None; a damaged entry is moved aside, not lost.

    With ``accept_old=False`` an entry written by another grainpipe version counts as
    missing (it is recomputed and overwritten).
    """
    path = result_path(store, point)
    if not path.exists():
        return None
    try:
        entry = json.loads(path.read_text())
        stored = _parameters(entry.get("point") or {})
        if stored != json.loads(json.dumps(_parameters(point), default=float)):
            raise ValueError("stored point differs")
    except (ValueError, OSError):
        path.replace(path.with_suffix(".damaged"))
        return None
    if not accept_old and entry.get("grainpipe_version") != __version__:
        return None
    if entry.get("ok"):
        entry["result"] = decode_floats(entry["result"])
    return entry


def save_result(store: Path, point: dict, outcome: dict) -> dict:
    """Persist the outcome of ``point`` (``{"ok", "result" | "error"}``) atomically, with
    this grainpipe's version; returns the entry as :func:`load_result` would."""
    entry = {"point": point, "grainpipe_version": __version__, **outcome}
    if outcome.get("ok"):
        entry["result"] = encode_floats(outcome["result"])
    _write_json(result_path(store, point), entry)
    if outcome.get("ok"):
        entry["result"] = decode_floats(entry["result"])
    return entry


def stored_wall_time(folder: str | os.PathLike) -> dict[str, float]:
    """The computing a point store (and the stores below it) holds: ``{"points": n,
    "wall_s": s}``, the successful results computed there and the sum of their wall
    times (``result["wall_s"]``, s; one core each), leaving out those copied from
    another store (``adopted_from``) and results without a wall time."""
    n, total = 0, 0.0
    for path in Path(folder).rglob("*.json"):
        try:
            entry = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if not isinstance(entry, dict) or "point" not in entry or entry.get("adopted_from"):
            continue
        wall = (entry.get("result") or {}).get("wall_s") if entry.get("ok") else None
        if isinstance(wall, (int, float)) and math.isfinite(wall):
            n += 1
            total += float(wall)
    return {"points": n, "wall_s": total}


class Claims:
    """Claims on the points of a store, so that processes working on the same store (two
    sweeps started on one output, a common mistake on clusters with a shared filesystem)
    compute each point once.

    A claim is a file ``STORE/<key>.lock``, created exclusively (``O_EXCL``), holding the
    claiming process's host, pid and time, and touched every :data:`HEARTBEAT` seconds
    while it is held (:meth:`heartbeat`). A claim is stale, and may be taken over, when its
    process is gone (same host: the pid no longer exists) or its file has not been touched
    for :data:`STALE` seconds (another host): a killed run never blocks the next one.
    Every point computed here is also noted in ``STORE/journal.txt``.
    """

    HEARTBEAT = 30.0
    STALE = 300.0

    def __init__(self, store: str | os.PathLike):
        import socket

        self.store = Path(store)
        self.host = socket.gethostname()
        self.pid = os.getpid()
        self.held: dict[str, Path] = {}

    def _path(self, point: dict) -> Path:
        return self._lock(point_key(point))

    def _lock(self, key: str) -> Path:
        return self.store / f"{key}.lock"

    def take(self, point: dict) -> bool:
        """Claim ``point``; False if another live process holds it."""
        import time

        path = self._path(point)
        for _ in range(2):
            try:
                fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                if not self.stale(point):
                    return False
                path.unlink(missing_ok=True)  # a dead run's claim: take it over
                continue
            with os.fdopen(fd, "w") as fh:
                json.dump({"host": self.host, "pid": self.pid, "time": time.time()}, fh)
            self.held[point_key(point)] = path
            self._clear_debris(point_key(point))
            return True
        return False

    def _clear_debris(self, key: str) -> None:
        """Remove half-written result files of ``key``: a result is written only under
        its claim, so once we hold the claim they are a dead holder's."""
        for tmp in self.store.glob(f".{key}.json.*.tmp"):
            tmp.unlink(missing_ok=True)

    def clear_debris(self) -> int:
        """Remove every half-written result file whose point nobody alive has claimed
        (left by a run killed while writing); returns how many were removed."""
        removed = 0
        for tmp in self.store.glob(".*.json.*.tmp"):
            key = tmp.name[1:].split(".json.", 1)[0]
            if self._stale_key(key):
                tmp.unlink(missing_ok=True)
                removed += 1
        return removed

    def stale(self, point: dict) -> bool:
        """Whether the claim on ``point`` (if any) belongs to nobody alive."""
        return self._stale_key(point_key(point))

    def _stale_key(self, key: str) -> bool:
        import time

        path = self._lock(key)
        try:
            age = time.time() - path.stat().st_mtime
            holder = json.loads(path.read_text() or "{}")
        except FileNotFoundError:
            return True
        except (OSError, ValueError):
            holder = {}
        if holder.get("host") == self.host and isinstance(holder.get("pid"), int):
            try:
                os.kill(holder["pid"], 0)
            except ProcessLookupError:
                return True
            except PermissionError:  # alive, another user's
                return False
            return False
        return age > self.STALE

    def release(self, point: dict) -> None:
        path = self.held.pop(point_key(point), None)
        if path is not None:
            path.unlink(missing_ok=True)

    def release_all(self) -> None:
        for path in self.held.values():
            path.unlink(missing_ok=True)
        self.held.clear()

    def heartbeat(self) -> None:
        """Touch every held claim (called from a background thread)."""
        for path in list(self.held.values()):
            try:
                os.utime(path)
            except OSError:
                pass

    def note(self, point: dict) -> None:
        """Append ``key host pid`` to the journal of points computed here."""
        import time

        line = f"{point_key(point)} {self.host} {self.pid} {time.time():.0f}\n"
        try:
            with open(self.store / "journal.txt", "a") as fh:
                fh.write(line)
        except OSError:
            pass
