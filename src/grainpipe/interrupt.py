"""Graceful interruption: SIGINT / SIGTERM set a flag that long loops check between
kernel calls, so an interrupt never lands in the middle of a write or a callback.

>>> with interruptible():          # doctest: +SKIP
...     long_running_work()        # raises KeyboardInterrupt at the next safe point
"""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["check", "interruptible", "requested"]

_flag = threading.Event()


def requested() -> bool:
    """Whether an interrupt arrived and was not yet acted on."""
    return _flag.is_set()


def check() -> None:
    """Raise ``KeyboardInterrupt`` if an interrupt arrived (a safe point)."""
    if _flag.is_set():
        _flag.clear()
        raise KeyboardInterrupt


def _handler(signum, frame) -> None:
    if _flag.is_set():  # a second Ctrl-C: the user insists
        raise KeyboardInterrupt
    _flag.set()


@contextlib.contextmanager
def interruptible():
    """Route SIGINT and SIGTERM to the flag for the duration (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _handler) for s in (signal.SIGINT, signal.SIGTERM)}
    _flag.clear()
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _flag.clear()
