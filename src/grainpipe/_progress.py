"""Progress bars that also report into a log file.

On a terminal a long loop shows a tqdm bar. When standard error is not a terminal (a job
under ``nohup``, a batch queue, a CI log) tqdm would show nothing at all; a sweep or an
atlas running for hours then says nothing until it ends. There :func:`bar` writes one
plain line at most every ``GRAINPIPE_PROGRESS_INTERVAL`` seconds (default 60), the first
only once that much time has passed (a short run stays silent, and its standard error
holds only what it has to say), each with the count, the elapsed time and the ETA.
Between two updates (one point of an atlas ladder can run for an hour) :func:`tick`,
called from a thread that wakes up now and then, refreshes the bar: the log still gets a
line every interval, with the time elapsed so far.
"""
from __future__ import annotations

import os
import sys
from typing import Any

from tqdm import tqdm

__all__ = ["bar", "log_interval", "tick"]


def log_interval() -> float:
    """Seconds between two progress lines in a log (``GRAINPIPE_PROGRESS_INTERVAL``, > 0;
    60 if unset or not a positive number)."""
    try:
        value = float(os.environ.get("GRAINPIPE_PROGRESS_INTERVAL", "60"))
    except ValueError:
        return 60.0
    return value if value > 0 else 60.0


class _Lines:
    """A text stream that turns tqdm's carriage-return refreshes into whole lines,
    dropping a line equal to the one before."""

    def __init__(self, stream) -> None:
        self.stream = stream
        self.last = None

    def write(self, text: str) -> None:
        for part in text.replace("\r", "\n").split("\n"):
            part = part.strip()
            if part and part != self.last:
                self.stream.write(part + "\n")
                self.last = part

    def flush(self) -> None:
        self.stream.flush()


class _LogBar(tqdm):
    """tqdm whose postfix waits for the next timed refresh (in a log, each forced
    refresh would be a line), without tqdm's monitor thread (a thread alive when the
    executor forks its workers; it only tunes ``miniters``)."""

    monitor_interval = 0

    def set_postfix(self, ordered_dict=None, refresh=True, **kwargs):
        super().set_postfix(ordered_dict, refresh=False, **kwargs)

    def close(self):
        if getattr(self, "last_print_n", None) == self.n:
            self.leave = False  # its last line already has the final count
        super().close()


def bar(*, total: int | None, desc: str, unit: str, progress: bool = True,
        stream=None, **kwargs: Any) -> tqdm:
    """A progress bar for a long loop: a tqdm bar on a terminal, timed lines in a log.

    Parameters
    ----------
    total, desc, unit
        As tqdm's.
    progress : bool
        False: no output at all.
    stream : text stream, optional
        Where to write (default: standard error, looked up at the call).
    **kwargs
        Passed to tqdm (``initial``, ...).
    """
    stream = sys.stderr if stream is None else stream
    if not progress:
        return tqdm(total=total, desc=desc, unit=unit, disable=True, **kwargs)
    isatty = getattr(stream, "isatty", None)
    if callable(isatty) and isatty():
        return tqdm(total=total, desc=desc, unit=unit, file=stream, dynamic_ncols=True,
                    **kwargs)
    every = log_interval()
    # position 0: in a log each bar writes whole lines, never tqdm's cursor moves to the
    # row below another bar of this process (an escape code and an empty line each)
    return _LogBar(total=total, desc=desc, unit=unit, file=_Lines(stream), ascii=True,
                   ncols=100, mininterval=every, maxinterval=max(every, 10.0), delay=every,
                   **{"position": 0, **kwargs})


def tick(b: tqdm) -> None:
    """Refresh the bar ``b`` between its updates (its elapsed time and ETA move on), for a
    thread that calls this now and then while one long item runs.

    In a log, a line at most every :func:`log_interval` seconds and none before the first
    interval (as the bar's own refreshes); on a terminal, each call."""
    if b.disable:
        return
    now = b._time()
    if isinstance(b, _LogBar) and (now - b.start_t < (b.delay or 0.0)
                                   or now - b.last_print_t < b.mininterval):
        return
    b.refresh()  # (tqdm's write lock: not within another refresh)
    b.last_print_t = now
