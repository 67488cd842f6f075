"""Resumable runs: checkpoints of a run's long parts, so that an interruption loses
minutes, not the hour an atlas point at N = 64000 can spend thermalizing.

A :class:`Checkpoints` keeps, next to a point's other files, an exact checkpoint of the
simulation (:meth:`grainpipe.simulation.Simulation.save`) and the state of the code
driving it (which phase, and for the thermalization its sampled series and where in its
window it stood), saved at most every ``interval_s`` seconds of wall time. A run resumed
from them continues with bitwise the same collisions and samples, so its result is the
uninterrupted run's (but its wall time). :func:`grainpipe.atlas.points.atlas_point` uses
them for the run to ``t_from`` or ``t_min``, the thermalization and the start of each
measurement window (an interrupted window is measured again from its start: at N =
128000 one can take 15 minutes); :func:`grainpipe.atlas.points.late_point` between its
windows. :func:`in_flight` lists the checkpoints a directory holds.
"""

from __future__ import annotations

import io
import json
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ._version import __version__
from .errors import CheckpointError
from .files import write_bytes_atomic
from .simulation import Simulation

__all__ = ["INTERVAL_S", "Checkpoints", "in_flight"]

#: the least wall time between two saves of a run's checkpoint, seconds (a save at
#: N = 64000 writes about 3 MB)
INTERVAL_S = 600.0


class Checkpoints:
    """The checkpoints of one run (:mod:`grainpipe.resume`).

    Parameters
    ----------
    path : path
        Stem of the two files: ``path + ".sim.npz"`` (the simulation) and ``path +
        ".state.npz"`` (the driving code's state, naming the simulation's time and
        collisions, so that a pair left inconsistent by a crash between the two writes
        is not used).
    identity : dict
        What the run is (its parameters, JSON-serialisable): a checkpoint of another run,
        or of another grainpipe version, is not resumed from.
    interval_s : float, optional
        Least wall time between two saves offered by :meth:`offer` (default
        :data:`INTERVAL_S`).
    """

    def __init__(self, path: str | os.PathLike, identity: dict,
                 interval_s: float | None = None):
        self.path = Path(path)
        self.identity = json.loads(json.dumps(identity, sort_keys=True))
        self.interval_s = float(INTERVAL_S if interval_s is None else interval_s)
        self._last = time.monotonic()
        self.saves = 0

    @property
    def sim_path(self) -> Path:
        return self.path.with_name(self.path.name + ".sim.npz")

    @property
    def state_path(self) -> Path:
        return self.path.with_name(self.path.name + ".state.npz")

    def save(self, sim: Simulation, state: dict, arrays: dict | None = None) -> None:
        """Save ``sim`` and ``state`` (JSON-serialisable; ``arrays``: named float arrays
        beside it) now."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        sim.save(self.sim_path)
        meta = {"identity": self.identity, "grainpipe_version": __version__,
                "time": sim.time, "events": sim.events, "state": state}
        buf = io.BytesIO()
        np.savez(buf, meta=np.array(json.dumps(meta)),
                 **{f"a_{k}": np.asarray(v, dtype=float) for k, v in (arrays or {}).items()})
        write_bytes_atomic(self.state_path, buf.getvalue(), what="run checkpoint")
        self._last = time.monotonic()
        self.saves += 1

    def offer(self, sim: Simulation, make: Callable[[], tuple[dict, dict]]) -> None:
        """Save ``make()`` (``(state, arrays)``) with ``sim`` if ``interval_s`` has passed
        since the last save (or since this object was made)."""
        if time.monotonic() - self._last >= self.interval_s:
            self.save(sim, *make())

    def load(self) -> tuple[Simulation, dict, dict] | None:
        """``(sim, state, arrays)`` of this run's last save, or None where there is none
        usable (missing, damaged, another run's or version's, or the two files not of
        the same moment)."""
        if not (self.sim_path.exists() and self.state_path.exists()):
            return None
        try:
            with np.load(self.state_path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                arrays = {k[2:]: z[k] for k in z.files if k.startswith("a_")}
            if meta.get("identity") != self.identity \
                    or meta.get("grainpipe_version") != __version__:
                return None
            sim = Simulation.load(self.sim_path)
        except (OSError, ValueError, KeyError, CheckpointError):
            return None
        if sim.time != meta["time"] or sim.events != meta["events"]:
            return None
        return sim, meta["state"], arrays

    def discard(self) -> None:
        """Remove both files (the run has finished)."""
        for p in (self.sim_path, self.state_path):
            try:
                p.unlink()
            except FileNotFoundError:
                pass


def in_flight(root: str | os.PathLike) -> list[dict]:
    """The runs with a checkpoint anywhere under ``root`` (not the kept ends of finished
    late runs, :func:`grainpipe.atlas.points.late_point`): for each (oldest first) its
    ``identity``, ``phase``, simulated ``time``, ``wall_s`` of work it keeps (where its
    state records it), the ``saved`` time (seconds since the epoch) and ``path`` (the
    stem). Files that cannot be read are left out; nothing is checked against a run."""
    out = []
    for f in sorted(Path(root).rglob("*.state.npz")):
        try:
            with np.load(f, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
            state = meta["state"]
            if state.get("phase") == "late end":  # a finished run's end, kept to go on from
                continue
            out.append({"identity": meta["identity"], "phase": state.get("phase"),
                        "time": float(meta["time"]), "wall_s": state.get("wall_s"),
                        "saved": f.stat().st_mtime,
                        "path": f.with_name(f.name[:-len(".state.npz")])})
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return sorted(out, key=lambda r: r["saved"])
