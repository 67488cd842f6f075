"""netCDF files: streamed snapshot recordings, self-describing attributes, safe reading.

A recording is written as a sequence of complete part files (each through a temporary file
and a rename, so a part is either whole or absent) in ``PATH.parts/``, merged into one
netCDF file at ``PATH`` when the run ends or is interrupted (Ctrl-C, SIGTERM). A run killed
outright (``kill -9``) leaves the part files: every part written so far is intact and
readable (``xarray.open_mfdataset("PATH.parts/*.nc")``), and :func:`recover_recording`
(``grainpipe recover PATH``) merges them. HDF5 files written in place are not crash-safe,
which is why the live data never sits in a half-written HDF5 file.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ._version import __version__
from .errors import GrainpipeError
from .params import Params
from .simulation import Samples

__all__ = ["RecordingError", "SnapshotRecorder", "metadata", "open_recording",
           "recover_recording"]

ENGINE = "h5netcdf"
RECORDING_FORMAT = "grainpipe-recording"
RECORDING_VERSION = 1


class RecordingError(GrainpipeError, OSError):
    """A recording cannot be written, read or recovered."""


def metadata(params: Params, **extra: Any) -> dict[str, Any]:
    """netCDF attributes that make a file self-describing.

    Every parameter as its own attribute, spelled as the command-line options
    (:mod:`grainpipe.schema`: ``grains``, ``length``, ``density``, ``gravity``, ...;
    ``velocities`` and ``positions`` as text), the parameters as the JSON of
    ``Params.to_dict()`` (``params_json``, which rebuilds them exactly), package version,
    command line, creation time, and ``extra``. Booleans become 0/1 and ``None`` is left
    out (netCDF has neither).
    """
    from .schema import output_attrs

    attrs: dict[str, Any] = output_attrs(params)
    attrs.update({
        "params_json": json.dumps(params.to_dict()),
        "grainpipe_version": __version__,
        "command": " ".join(sys.argv),
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "model": "Ellingsen, Gjerden, Grova & Hansen: 1D granular pipe flow, "
                 "restitution mu (grain-grain) and nu (grain-wall)",
        "conventions": "x up, velocities < 0 falling, flow rate > 0 downward",
        "t_c_units": "natural time units 1/sqrt(rho g) (time units when g = 0)",
        "t_c_abs": params.t_c_abs,
    })
    for key, value in extra.items():
        if value is None:
            continue
        attrs[key] = int(value) if isinstance(value, bool) else value
    return attrs


def _write_atomic(ds, path: Path) -> None:
    # serialised in memory, written with plain I/O (grainpipe.files: a failing HDF5 write
    # on a full disk crashed the process later)
    from .files import write_netcdf_atomic

    write_netcdf_atomic(ds, path, what="recording part")


class SnapshotRecorder:
    """Stream :class:`~grainpipe.simulation.Samples` with snapshots into a netCDF file.

    Parameters
    ----------
    path : path
        Final netCDF file. Refused if it exists already (``overwrite=False``) or if a
        recovery is pending for it.
    N : int
        Grains.
    attrs : dict
        Global attributes (see :func:`metadata`).
    rows_per_part : int, optional
        Snapshots per part file; default about 16 MB of data per part.

    Notes
    -----
    Memory is bounded by one part, whatever the length of the run. Variables:
    ``position (time, grain)`` wrapped into ``[0, L)``, ``velocity (time, grain)``,
    ``last_side (time, grain)`` (-1 last collision with the grain below, +1 above, 0 none),
    and per sample ``v_av``, ``kinetic_energy``, ``window_count``, ``events``.
    """

    def __init__(self, path: str | os.PathLike, N: int, attrs: dict[str, Any], *,
                 rows_per_part: int | None = None, overwrite: bool = False):
        self.path = Path(path)
        self.parts_dir = self.path.with_name(self.path.name + ".parts")
        if self.path.is_dir():
            raise RecordingError(f"recording path {str(self.path)!r} is a directory")
        if not self.path.parent.is_dir():
            raise RecordingError(f"cannot record to {str(self.path)!r}: directory "
                                 f"{str(self.path.parent)!r} does not exist")
        if self.parts_dir.exists():
            raise RecordingError(
                f"{str(self.parts_dir)!r} holds parts of an interrupted recording; run "
                f"'grainpipe recover {self.path}' (or remove it) first")
        if self.path.exists() and not overwrite:
            raise RecordingError(f"{str(self.path)!r} exists; choose another path or "
                                 "remove it (nothing is overwritten)")
        from .files import WriteError, _reason

        if not os.access(self.path.parent, os.W_OK):
            raise WriteError(f"cannot record to {str(self.path)!r}: not allowed to write in "
                             f"{str(self.path.parent)!r}")
        self.N = N
        self.attrs = dict(attrs) | {"format": RECORDING_FORMAT,
                                    "format_version": RECORDING_VERSION}
        self.rows_per_part = rows_per_part or max(1, (16 << 20) // (17 * N + 40))
        self._buffer: list[Samples] = []
        self._buffered = 0
        self._parts = 0
        self.rows = 0
        self.t_written = math.nan
        self.failed = False
        try:
            self.parts_dir.mkdir()
            (self.parts_dir / "attrs.json").write_text(json.dumps(self.attrs))
        except OSError as exc:
            raise WriteError(f"cannot record to {str(self.path)!r}: {_reason(exc)}") \
                from None

    def append(self, samples: Samples) -> None:
        """Add a chunk; parts are written as they fill."""
        if samples.positions is None:
            raise RecordingError("samples without snapshots cannot be recorded")
        if samples.snapshot_every != 1:
            raise RecordingError("a recording needs a snapshot at every sample, got one "
                                 f"every {samples.snapshot_every}")
        self._buffer.append(samples)
        self._buffered += len(samples)
        while self._buffered >= self.rows_per_part:
            self._write_part(self.rows_per_part)

    def _write_part(self, rows: int) -> None:
        joined = Samples.concatenate(self._buffer)
        part = Samples(*(None if a is None else a[:rows] for a in
                         (getattr(joined, f) for f in Samples.SERIES)))
        rest = Samples(*(None if a is None else a[rows:] for a in
                         (getattr(joined, f) for f in Samples.SERIES)))
        self._buffer = [rest] if len(rest) else []
        self._buffered = len(rest)
        from .files import WriteError

        try:
            _write_atomic(_part_dataset(part, self.N),
                          self.parts_dir / f"part-{self._parts:06d}.nc")
        except WriteError as exc:
            self.failed = True
            raise WriteError(f"{exc}; {self._safe()}") from None
        self._parts += 1
        self.rows += len(part)
        self.t_written = float(part.time[-1])

    def _safe(self) -> str:
        """What is intact after a failed write, and how to get it."""
        if not self.rows:
            return (f"nothing was recorded yet ({str(self.parts_dir)!r} holds no complete "
                    "part); free space and run again")
        return (f"{self.rows} snapshots up to t = {self.t_written:g} are intact in "
                f"{self.parts_dir!s}/; free space and run 'grainpipe recover "
                f"{self.path}'")

    def discard(self) -> None:
        """Give up a recording in which nothing was recorded (its run failed before the
        measurement): the parts directory is removed, nothing else existed."""
        if not self.rows and not self._buffered and self.parts_dir.is_dir():
            shutil.rmtree(self.parts_dir, ignore_errors=True)

    def close(self, *, complete: bool = True, **final_attrs: Any) -> Path:
        """Write what is buffered and merge all parts into :attr:`path`.

        ``complete=False`` marks an interrupted recording (attribute ``complete = 0``).
        """
        from .files import WriteError, free_bytes

        if self.failed:  # a write failed already: leave the parts as they are
            return self.parts_dir
        if self._buffered:
            self._write_part(self._buffered)
        attrs = {k: v for k, v in final_attrs.items() if v is not None}
        attrs = {k: int(v) if isinstance(v, bool) else v for k, v in attrs.items()}
        need = sum(f.stat().st_size for f in self.parts_dir.glob("part-*.nc"))
        if need * 1.05 + (1 << 20) > free_bytes(self.path):
            self.failed = True
            raise WriteError(f"cannot merge the recording {str(self.path)!r}: it needs about "
                             f"{need / 1e6:.1f} MB and the disk has less free; "
                             f"{self._safe()}")
        try:
            return _merge(self.parts_dir, self.path, attrs | {"complete": int(complete)})
        except RecordingError as exc:
            self.failed = True
            raise WriteError(f"{exc}; {self._safe()}") from None


def _part_dataset(s: Samples, N: int):
    import xarray as xr

    return xr.Dataset(
        {"position": (("time", "grain"), s.positions),
         "velocity": (("time", "grain"), s.velocities),
         "last_side": (("time", "grain"), s.side),
         "v_av": ("time", s.momentum / N),
         "kinetic_energy": ("time", 0.5 * s.sum_v2),
         "window_count": ("time", s.window_count),
         "events": ("time", s.events)},
        coords={"time": ("time", s.time), "grain": ("grain", np.arange(N))},
    )


_VAR_ATTRS = {
    "time": {"units": "time", "long_name": "simulated time"},
    "grain": {"long_name": "grain label (0 lowest at t = 0; grains never pass)"},
    "position": {"units": "length", "long_name": "position wrapped into [0, L)"},
    "velocity": {"units": "length/time", "long_name": "velocity (< 0 falling)"},
    "last_side": {"long_name": "side of the last collision: -1 grain below, +1 above, "
                               "0 none"},
    "v_av": {"units": "length/time", "long_name": "mean velocity of the grains"},
    "kinetic_energy": {"units": "mass length^2/time^2",
                       "long_name": "sum of v^2/2 (unit masses)"},
    "window_count": {"long_name": "grains in the density window"},
    "events": {"long_name": "collisions processed so far"},
}


def _merge(parts_dir: Path, path: Path, final_attrs: dict[str, Any]) -> Path:
    """Concatenate the part files into one netCDF file, written atomically."""
    import h5netcdf
    import xarray as xr

    attrs = json.loads((parts_dir / "attrs.json").read_text())
    parts = sorted(parts_dir.glob("part-*.nc"))
    N = None
    tmp = path.with_name(f".{path.name}.merge.tmp")
    try:
        with h5netcdf.File(tmp, "w") as f:
            rows = 0
            variables = {}
            for i, part in enumerate(parts):
                with xr.open_dataset(part, engine=ENGINE) as ds:
                    ds = ds.load()
                if i == 0:
                    N = ds.sizes["grain"]
                    f.dimensions = {"time": None, "grain": N}
                    for name in ["time", *ds.data_vars]:
                        da = ds[name]
                        chunks = (min(1024, max(1, (1 << 20) // (8 * N))), N) \
                            if da.dims == ("time", "grain") else (4096,)
                        v = f.create_variable(name, da.dims, da.dtype, chunks=chunks)
                        v.attrs.update(_VAR_ATTRS.get(name, {}))
                        variables[name] = v
                    g = f.create_variable("grain", ("grain",), np.int64)
                    g[:] = np.arange(N)
                    g.attrs.update(_VAR_ATTRS["grain"])
                n = ds.sizes["time"]
                f.resize_dimension("time", rows + n)
                for name, v in variables.items():
                    v[rows:rows + n] = ds[name].values
                rows += n
            if N is None:  # nothing was recorded
                f.dimensions = {"time": None}
                f.create_variable("time", ("time",), np.float64)
            f.attrs.update(attrs | final_attrs | {"snapshots": rows})
        os.replace(tmp, path)
    except OSError as exc:
        raise RecordingError(f"cannot write recording {str(path)!r}: {exc}") from None
    finally:
        if tmp.exists():
            tmp.unlink()
    shutil.rmtree(parts_dir)
    return path


def recover_recording(path: str | os.PathLike) -> Path:
    """Merge the parts of a recording whose run was killed; marks it ``complete = 0``."""
    path = Path(path)
    parts_dir = path.with_name(path.name + ".parts")
    if not parts_dir.is_dir():
        raise RecordingError(f"nothing to recover: {str(parts_dir)!r} does not exist")
    if not (parts_dir / "attrs.json").exists():
        raise RecordingError(f"{str(parts_dir)!r} is not a grainpipe recording in progress")
    for stale in parts_dir.glob(".*.tmp"):
        stale.unlink()  # a part that was being written when the run died
    return _merge(parts_dir, path, {"complete": 0, "recovered": 1})


def open_recording(path: str | os.PathLike):
    """Open a recording as an ``xarray.Dataset``, with a clear error for bad files."""
    import xarray as xr

    path = Path(path)
    if not path.exists():
        hint = (f"; its run was interrupted: 'grainpipe recover {path}'"
                if path.with_name(path.name + ".parts").is_dir() else "")
        raise RecordingError(f"no recording at {str(path)!r}{hint}")
    try:
        ds = xr.open_dataset(path, engine=ENGINE)
    except Exception as exc:  # h5py / xarray raise many types for damaged files
        raise RecordingError(f"{str(path)!r} is damaged or not a netCDF file: {exc}") \
            from None
    if ds.attrs.get("format") != RECORDING_FORMAT:
        ds.close()
        raise RecordingError(f"{str(path)!r} is not a grainpipe recording")
    if int(ds.attrs.get("format_version", 0)) > RECORDING_VERSION:
        ds.close()
        raise RecordingError(f"{str(path)!r} has recording format version "
                             f"{ds.attrs['format_version']}; this grainpipe reads up to "
                             f"{RECORDING_VERSION}")
    return ds
