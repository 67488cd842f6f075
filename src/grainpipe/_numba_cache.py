"""Keep numba's on-disk cache of the kernel consistent across the kernel's modules.

numba keys a cached function by its own source file and bytecode only: a change to a
kernel module whose functions it inlines (the physics seam ``_physics``, the queue
``_queue``, the layout ``_layout``) would leave stale machine code in the cache. At import
:func:`refresh` compares a digest of all kernel modules' sources with the one stamped in
the cache directory and, if they differ, empties the cache index of every cached kernel
function (numba then recompiles them) and stamps the new digest.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path
from types import ModuleType

__all__ = ["STAMP", "refresh"]

STAMP = "grainpipe-kernel.sha256"


def _digest(modules: list[ModuleType]) -> str:
    h = hashlib.sha256()
    for m in sorted(modules, key=lambda m: m.__name__):
        h.update(m.__name__.encode())
        h.update(Path(m.__file__).read_bytes())
    return h.hexdigest()


def _cached_functions(modules: list[ModuleType]) -> list:
    out = []
    for m in modules:
        for obj in vars(m).values():
            cache = getattr(obj, "_cache", None)
            if getattr(obj, "py_func", None) is not None and hasattr(cache, "flush") \
                    and getattr(obj.py_func, "__module__", None) == m.__name__:
                out.append(obj)
    return out


def refresh(modules: list[ModuleType]) -> bool:
    """Empty the cache of the kernel functions of ``modules`` if any module changed since
    the cache was stamped; returns whether it did. Never raises: a cache that cannot be
    read or written only costs a compilation."""
    functions = _cached_functions(modules)
    if not functions:
        return False
    try:
        digest = _digest(modules)
        directory = Path(functions[0]._cache._cache_path)
        stamp = directory / STAMP
        if stamp.exists() and stamp.read_text().strip() == digest:
            return False
        for f in functions:
            f._cache.flush()
        directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{STAMP}.")
        with os.fdopen(fd, "w") as fh:
            fh.write(digest + "\n")
        os.replace(tmp, stamp)
        return True
    except (OSError, AttributeError):
        return False
