"""Writing files safely when the machine fails: atomically (a temporary file in the same
directory, fsynced and renamed over the target), with one clear error naming the file
when the write fails (a full disk, an unwritable directory), and checks before a long
computation that its outputs can be written at all.

netCDF data is serialised in memory first and written with plain file I/O: an HDF5 file
whose writes fail on a full disk can leave the HDF5 library in a state that crashes the
process later (a segmentation fault at exit, seen with grainpipe 0.2), so no HDF5 file is
ever open for writing on disk while data is written, except in the merge of a recording
(:mod:`grainpipe.io`), which checks the free space first.
"""

from __future__ import annotations

import errno
import io
import os
import shutil
import tempfile
from pathlib import Path

from .errors import GrainpipeError

__all__ = ["WriteError", "available_memory", "check_space", "check_writable", "free_bytes",
           "netcdf_bytes", "save_figure", "write_bytes_atomic", "write_netcdf_atomic",
           "write_text_atomic"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _umask()


class WriteError(GrainpipeError, OSError):
    """A file could not be written (full disk, unwritable or vanished directory); the
    message names the file and what is safe. Exit status 4 on the command line."""


def _reason(exc: OSError) -> str:
    if getattr(exc, "errno", None) == errno.ENOSPC or "No space left" in str(exc):
        return "no space left on the device"
    if getattr(exc, "errno", None) in (errno.EACCES, errno.EPERM, errno.EROFS):
        return "not allowed to write there"
    return exc.strerror or str(exc).splitlines()[0]


def write_bytes_atomic(path: str | os.PathLike, data: bytes, *, what: str = "file",
                       safe: str = "") -> Path:
    """Write ``data`` to ``path`` atomically; a failure leaves the previous file (if any)
    untouched and raises :class:`WriteError` (``safe``: what the message says is safe)."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes files private; a result is not
        os.replace(tmp, path)
        tmp = None
    except OSError as exc:
        raise WriteError(f"cannot write the {what} {str(path)!r}: {_reason(exc)}"
                         + (f"; {safe}" if safe else "")) from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
    return path


def write_text_atomic(path: str | os.PathLike, text: str, **kw) -> Path:
    """:func:`write_bytes_atomic` of UTF-8 text."""
    return write_bytes_atomic(path, text.encode("utf-8"), **kw)


def netcdf_bytes(ds) -> bytes:
    """An ``xarray.Dataset`` as the bytes of a netCDF-4 (HDF5) file, made in memory."""
    import contextlib

    buf = io.BytesIO()
    try:  # with a Dask client in the process xarray would ask it for a lock on the buffer
        import dask

        ctx = dask.config.set(scheduler="synchronous")
    except ImportError:
        ctx = contextlib.nullcontext()
    with ctx:
        ds.to_netcdf(buf, engine="h5netcdf")
    return buf.getvalue()


def write_netcdf_atomic(ds, path: str | os.PathLike, *, what: str = "netCDF file",
                        safe: str = "") -> Path:
    """Write ``ds`` to ``path`` (serialised in memory, then :func:`write_bytes_atomic`)."""
    return write_bytes_atomic(path, netcdf_bytes(ds), what=what, safe=safe)


def save_figure(fig, path: str | os.PathLike, **kw) -> Path:
    """``fig.savefig`` into memory, then :func:`write_bytes_atomic` (the format from the
    suffix)."""
    path = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip("."), **kw)
    return write_bytes_atomic(path, buf.getvalue(), what="figure")


def check_writable(directory: str | os.PathLike, what: str) -> Path:
    """Create ``directory`` if needed and check, by writing and removing a small file,
    that files can be written in it; raises :class:`WriteError` naming it."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".grainpipe-write-test.", dir=directory)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise WriteError(f"cannot write {what} in {str(directory)!r}: {_reason(exc)}") \
            from None
    return directory


def free_bytes(path: str | os.PathLike) -> int:
    """Free space (bytes) of the filesystem holding ``path`` (or its nearest existing
    parent)."""
    p = Path(path).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return shutil.disk_usage(p).free


def check_space(path: str | os.PathLike, needed: float, what: str) -> None:
    """Raise :class:`WriteError` when ``needed`` bytes clearly exceed the free space at
    ``path`` (more than the free space itself; estimates are rough)."""
    free = free_bytes(path)
    if needed > free:
        raise WriteError(
            f"{what} needs about {_size(needed)} but {str(Path(path).parent)!r} has "
            f"{_size(free)} free; free space, choose another place, or pass "
            "--no-space-check to try anyway")


def available_memory() -> int | None:
    """Memory available to a new process (``MemAvailable`` of /proc/meminfo), bytes;
    None where unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} TB"
