"""The checkpoint format: every state array of a simulation and a JSON header in an
uncompressed ``.npz``, written atomically.

Format (``version`` 3): arrays ``x, v, tc, tlast, side, fs, ic, recent`` (the grains'
states and the kernel's scalars), ``qleaf`` (the event queue's leaves; the levels above
are a function of them and are rebuilt), and ``meta``, the JSON of ``format``
(``"grainpipe-checkpoint"``), ``version``, ``grainpipe_version``, ``params``
(``Params.to_dict()``) and the engine options. Older versions still load: version 1
(grainpipe 0.1) stored the binary tree of 0.1's queue, whose leaves are taken; versions 1
and 2 stored ``t_c`` in time units, converted to natural time units.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from . import _kernel as K
from ._version import __version__
from .errors import CheckpointError
from .files import WriteError, _reason
from .params import Params

__all__ = ["CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "STATE_ARRAYS", "read_checkpoint",
           "write_checkpoint"]

class CheckpointWriteError(WriteError, CheckpointError):
    """A checkpoint could not be written (a full disk, an unwritable directory)."""


CHECKPOINT_FORMAT = "grainpipe-checkpoint"
#: 3: t_c in natural time units and tc_rule; 2: the queue is stored as its leaves (1: the
#: binary tree)
CHECKPOINT_VERSION = 3
#: the state arrays a checkpoint holds besides the queue's leaves
STATE_ARRAYS = ("x", "v", "tc", "tlast", "side", "fs", "ic", "recent")


def write_checkpoint(path: str | os.PathLike, params: Params, engine: dict[str, Any],
                     arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` (:data:`STATE_ARRAYS` and ``qleaf``) with the header of
    ``params`` and ``engine`` to ``path``, through a temporary file in the same directory
    that is fsynced and renamed over the target: a crash leaves the old checkpoint or the
    new one, never a mixture."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"checkpoint path {str(path)!r} is a directory")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise CheckpointError(f"cannot write checkpoint {str(path)!r}: "
                              f"directory {str(parent)!r} does not exist")
    meta = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION,
            "grainpipe_version": __version__, "params": params.to_dict(), **engine}
    data = dict(arrays)
    data["meta"] = np.array(json.dumps(meta))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise CheckpointError(f"cannot write checkpoint {str(path)!r}: {exc.strerror}") \
            from None
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise CheckpointWriteError(f"cannot write checkpoint {str(path)!r}: {_reason(exc)}; "
                                   "the checkpoint there before (if any) is intact") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def read_checkpoint(path: str | os.PathLike) -> tuple[Params, dict[str, Any],
                                                      dict[str, np.ndarray]]:
    """The parameters, engine options and state arrays of a checkpoint, migrated to the
    current format and checked (shapes, dtypes).

    Raises
    ------
    CheckpointError
        If the file is missing, damaged, not a grainpipe checkpoint, or of a newer format.
    """
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"no checkpoint at {str(path)!r}")
    if path.is_dir():
        raise CheckpointError(f"checkpoint path {str(path)!r} is a directory")
    what = f"{str(path)!r} is damaged or not a grainpipe checkpoint"
    try:
        with np.load(path, allow_pickle=False) as z:
            if "meta" not in z.files:
                raise CheckpointError(f"{what} (no metadata)")
            meta = json.loads(str(z["meta"]))
            if not isinstance(meta, dict) or meta.get("format") != CHECKPOINT_FORMAT:
                raise CheckpointError(f"{what} (foreign file)")
            version = meta.get("version")
            if not isinstance(version, int) or version > CHECKPOINT_VERSION:
                raise CheckpointError(
                    f"{str(path)!r} has checkpoint format version {version!r}; this "
                    f"grainpipe ({__version__}) reads versions up to {CHECKPOINT_VERSION}")
            arrays = {name: z[name] for name in STATE_ARRAYS}
            arrays["qleaf"] = z["qleaf"] if version >= 2 else z["qt"]
            if "cl" in z.files:  # the closed pipe's scalars (grainpipe.closed)
                arrays["cl"] = np.ascontiguousarray(z["cl"], dtype=np.int64)
    except CheckpointError:
        raise
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile,
            json.JSONDecodeError) as exc:
        raise CheckpointError(f"{what}: {exc}") from None
    try:
        stored = dict(meta["params"])
        if version < 3:  # t_c was in time units: the same duration in natural units
            stored["t_c"] = stored["t_c"] / Params.from_dict(stored).time_unit
        params = Params.from_dict(stored)
        engine = {"rebase_every": int(meta["rebase_every"]),
                  "collapse_block": int(meta["collapse_block"]),
                  "collapse_ratio": float(meta["collapse_ratio"])}
        if "rest_height" in meta:  # a closed pipe's (grainpipe.closed)
            engine["rest_height"] = float(meta["rest_height"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{what} (bad metadata: {exc})") from None
    N = params.N
    if version < 2:  # the leaves of version 1's binary tree: qt[P:P + N], P = 2**k >= N
        P = 1 << (N - 1).bit_length()
        q = arrays["qleaf"]
        if q.shape != (2 * P,):
            raise CheckpointError(f"{what} (array 'qt' has shape {q.shape}; expected "
                                  f"({2 * P},) in a version-1 checkpoint)")
        arrays["qleaf"] = q[P:P + N]
    expected = {"x": (N, "f8"), "v": (N, "f8"), "tc": (N, "f8"), "tlast": (N, "f8"),
                "side": (N, "i1"), "qleaf": (N, "f8"),
                "fs": (K.NF, "f8"), "ic": (K.NI, "i8"), "recent": (K.RECENT, "i8")}
    for name, (size, dtype) in expected.items():
        a = arrays[name]
        if a.shape != (size,) or a.dtype != np.dtype(dtype):
            raise CheckpointError(f"{what} (array {name!r} has shape {a.shape}, "
                                  f"dtype {a.dtype}; expected ({size},) of {dtype})")
        arrays[name] = np.ascontiguousarray(a)
    return params, engine, arrays
