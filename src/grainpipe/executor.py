"""Many independent points, in parallel: a local process pool or a Dask cluster, each
result persisted at once in a point store (:mod:`grainpipe.store`).

Seeds are derived from the point, never from the order of execution, so the results do not
depend on how the work was scheduled or interrupted.
"""

from __future__ import annotations

import contextlib
import os
import threading
import traceback
import warnings
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from ._progress import bar as progress_bar
from ._progress import tick
from ._version import __version__
from .errors import GrainpipeError, GrainpipeWarning, ParameterError
from .interrupt import check as check_interrupt
from .interrupt import requested as interrupt_requested
from .store import Claims, load_result, make_dir, point_key, result_path, save_result

__all__ = ["batch_size", "dask_client", "run_points", "warn_old_versions"]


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


def _call_batch(func: Callable, points: list[dict]) -> list[dict]:
    """:func:`_call` of every point, their simulations' events interleaved
    (:func:`grainpipe.ensemble.interleaved`)."""
    from .ensemble import interleaved

    return interleaved([lambda p=p: _call(func, p) for p in points])


def batch_size(point: dict) -> int:
    """How many points like ``point`` a worker runs together, their events interleaved
    (:mod:`grainpipe.ensemble`): the environment variable ``GRAINPIPE_REPLICAS`` (default
    1, every point alone) for points of at most
    :data:`grainpipe.ensemble.MAX_GRAINS` grains, 1 above.

    Not by default: a sweep's measurements at N = 400 spend 70 % of their time in the
    analysis of the samples (wave tracking, statistics), and interleaving them made the
    quick Fig. 3 sweep 1.11x slower (medians of 3, docs/performance.md).
    """
    from .ensemble import MAX_GRAINS

    env = os.environ.get("GRAINPIPE_REPLICAS", "1")
    try:
        size = int(env)
    except ValueError:
        size = 0
    if size < 1:
        raise ParameterError(f"GRAINPIPE_REPLICAS must be an integer >= 1, got {env!r}")
    N = point.get("N", point.get("N_max", point.get("grains")))
    return size if isinstance(N, int | float) and N <= MAX_GRAINS else 1


def _batches(todo: list[int], points: list[dict]) -> list[list[int]]:
    """Consecutive points (in the order given) grouped into runs of their batch size."""
    out: list[list[int]] = []
    last = 0  # the batch size of out[-1]
    for i in todo:
        size = batch_size(points[i])
        if out and size == last and len(out[-1]) < size:
            out[-1].append(i)
        else:
            out.append([i])
            last = size
    return out


def warn_old_versions(old: dict[str, dict[str, int]], accept_old: bool,
                      stacklevel: int = 2) -> None:
    """One warning per store: how many of its stored points another grainpipe version
    computed (``old``: ``{store: {version: count}}``), and whether they are used."""
    for store, counts in old.items():
        versions = ", ".join(f"{n} by grainpipe {v}" for v, n in sorted(counts.items()))
        warnings.warn(
            f"{sum(counts.values())} stored point(s) in {store!r} were computed by another "
            f"version ({versions}; this is {__version__}): "
            + ("used as they are (--accept-old-points)" if accept_old else
               "recomputing them (--accept-old-points would use them as they are)"),
            GrainpipeWarning, stacklevel=stacklevel)


def run_points(func: Callable[..., dict], points: Iterable[dict], store: str | os.PathLike,
               *, workers: int | None = None, cost: Callable[[dict], float] | None = None,
               progress: bool = True, desc: str = "points", client=None,
               accept_old: bool = False, compute: bool = True,
               tally: dict | None = None) -> list[dict]:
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
    compute : bool
        False: compute nothing, only read the store; a point not stored yet gets the
        entry ``{"point", "ok": False, "missing": True, "error": "not computed yet"}``
        (not saved). Safe beside another process working on the same store.
    tally : dict, optional
        Incremented in place: ``"stored"`` (points read from the store; ``"files"``, a
        set, their files, so that a point read by several callers is counted once),
        ``"computed"`` (``"written"``: the set of their files)
        and ``"missing"`` (points left uncomputed because ``compute`` is False), and
        ``"old"`` (``{store: {version: count}}``, points stored by another version): with
        a tally the caller says that once (:func:`warn_old_versions`), without one each
        call warns.

    Notes
    -----
    With ``GRAINPIPE_REPLICAS`` set, small systems run in batches (:func:`batch_size`):
    the points of a batch run in one worker together, their events interleaved in one
    compiled loop, each point's result exactly that of a run on its own
    (:mod:`grainpipe.ensemble`).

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
    if old and tally is not None:
        seen = tally.setdefault("old", {}).setdefault(str(store), {})
        for v, n in old.items():
            seen[v] = seen.get(v, 0) + n
    elif old:
        warn_old_versions({str(store): old}, accept_old, stacklevel=3)
    if tally is not None:
        helped = {i for i in entries if _by_helper(points[i], store)}  # (offer)
        read = [i for i in entries if i not in helped]
        tally["stored"] = tally.get("stored", 0) + len(read)
        tally.setdefault("files", set()).update(
            str(result_path(store, points[i])) for i in read)
        key = "computed" if compute else "missing"
        tally[key] = tally.get(key, 0) + len(todo)
        if helped:
            tally["computed"] = tally.get("computed", 0) + len(helped)
        if compute:
            tally.setdefault("written", set()).update(
                str(result_path(store, points[i])) for i in [*todo, *helped])
    if not compute:
        for i in todo:
            entries[i] = {"point": points[i], "ok": False, "missing": True,
                          "error": "not computed yet"}
        return [entries[i] for i in range(len(points))]
    if cost is not None:
        todo.sort(key=lambda i: -cost(points[i]))
    failed = sum(1 for e in entries.values() if not e.get("ok"))
    bar = progress_bar(total=len(points), initial=len(entries), desc=desc, unit="pt",
                       progress=progress)
    claims = Claims(store)
    claims.clear_debris()
    theirs: list[int] = []  # claimed by another live process: wait for their results

    def finish(i: int, outcome: dict) -> None:
        nonlocal failed
        entry = save_result(store, points[i], outcome)
        claims.note(points[i])
        claims.release(points[i])
        if not outcome.get("ok"):
            failed += 1
        entries[i] = entry
        bar.update(1)
        bar.set_postfix(failed=failed)

    def claimed(i: int) -> bool:
        """Claim point i before computing it; else leave it to its holder. A point that
        another process finished since the store was read is taken from the store."""
        if not claims.take(points[i]):
            theirs.append(i)
            return False
        stored = load_result(store, points[i], accept_old=accept_old)
        if stored is not None:
            claims.release(points[i])
            entries[i] = stored
            bar.update(1)
            return False
        return True

    stop = threading.Event()

    # the claims' heartbeat, and the bar's while a long point runs (a tick holds tqdm's
    # lock for a moment: the pool forks all its workers at its first submit, within
    # the first heartbeat, so no child inherits it held)
    def beat():
        while not stop.wait(Claims.HEARTBEAT):
            claims.heartbeat()
            tick(bar)

    threading.Thread(target=beat, daemon=True).start()
    try:
        if client is not None:
            _run_dask(client, func, points, todo, finish, claimed)
        elif workers == 1 or len(todo) <= 1:
            with offer(func, store, [points[i] for i in todo] if len(todo) > 1 else [],
                       accept_old):
                for batch in _batches(todo, points):
                    mine = [i for i in batch if claimed(i)]
                    outcomes = _call_batch(func, [points[i] for i in mine])
                    for i, outcome in zip(mine, outcomes, strict=True):
                        finish(i, outcome)
                    check_interrupt()
        else:
            _run_pool(workers, func, points, todo, finish, claimed)
        _wait_for_others(func, points, theirs, store, claims, entries, finish, bar,
                         accept_old)
    finally:
        stop.set()
        claims.release_all()
        bar.close()
    return [entries[i] for i in range(len(points))]


#: where this process offers the points of a run in it (:func:`offering`), or None
_OFFERS: list = [None]


@contextlib.contextmanager
def offering(folder: str | os.PathLike | None):
    """While in the block, a :func:`run_points` computing in this process (one worker)
    offers the points it has still to compute in ``folder``, to helpers in other
    processes (:func:`help_with_offers`): they take the last ones, the run the first
    ones, the store's claims splitting them (the run waits for the points a helper took
    and reads them from the store). The results are the same; so is the run's tally
    (points computed counts them all)."""
    before, _OFFERS[0] = _OFFERS[0], None if folder is None else os.fspath(folder)
    try:
        yield
    finally:
        _OFFERS[0] = before


@contextlib.contextmanager
def offer(func: Callable, store: str | os.PathLike, points: list[dict],
          accept_old: bool = False):
    """Offer ``points`` (of ``func``, to be stored in ``store``) to the helpers of
    :func:`offering` while the block runs, if this process is offering.
    :func:`run_points` offers the points it computes (two or more); a caller may also
    offer those it will ask for next while it computes something else: a
    :func:`run_points` then counts those a helper computed meanwhile as computed, not
    read, so that its tally does not depend on who computed them."""
    import pickle
    from pathlib import Path

    if _OFFERS[0] is None or not points:
        yield
        return
    from .files import write_bytes_atomic

    path = Path(_OFFERS[0]) / f"{os.getpid()}-{id(points)}.offer"
    write_bytes_atomic(path, pickle.dumps({"func": func, "store": os.fspath(store),
                                           "points": points, "accept_old": accept_old,
                                           "pid": os.getpid()}), what="an offer of points")
    try:
        yield
    finally:
        path.unlink(missing_ok=True)


def help_with_offers(folder: str | os.PathLike, poll: float = 0.5) -> int:
    """Compute points offered in ``folder`` (:func:`offering`) until the file
    ``folder/done`` exists: each time the last one of an offer that nobody has claimed
    or stored yet, saved to its store as its run would. Returns how many were computed
    here."""
    import pickle
    import time
    from pathlib import Path

    folder = Path(folder)
    done = 0
    while not (folder / "done").exists():
        took = False
        for path in sorted(folder.glob("*.offer")):
            try:
                offer = pickle.loads(path.read_bytes())
                os.kill(offer["pid"], 0)
            except (OSError, EOFError, pickle.UnpicklingError):
                continue  # gone meanwhile, or its run's process is
            if _help_one(offer, folder):
                took = True
                done += 1
                break
        check_interrupt()
        if not took:
            time.sleep(poll)
    return done


def _helped(point: dict, folder: str | os.PathLike | None = None):
    """The file that marks ``point`` as computed by a helper of this offers folder (its
    text: the store)."""
    from pathlib import Path

    return Path(folder or _OFFERS[0]) / "helped" / point_key(point)


def _by_helper(point: dict, store) -> bool:
    """Whether a helper of this process's offers folder computed ``point`` into
    ``store``."""
    if _OFFERS[0] is None:
        return False
    from pathlib import Path

    try:
        return _helped(point).read_text() == os.fspath(Path(store).resolve())
    except OSError:
        return False


def _help_one(offer: dict, folder) -> bool:
    """Compute the last point of ``offer`` not claimed or stored yet (marked as a
    helper's in the offers ``folder``); False if none."""
    from pathlib import Path

    store, accept_old = Path(offer["store"]), offer["accept_old"]
    store.mkdir(parents=True, exist_ok=True)
    claims = Claims(store)

    def free(point: dict) -> bool:  # claimed here, and not stored meanwhile
        if load_result(store, point, accept_old=accept_old) is not None \
                or not claims.take(point):
            return False
        if load_result(store, point, accept_old=accept_old) is not None:
            claims.release(point)
            return False
        return True

    point = next((q for q in reversed(offer["points"]) if free(q)), None)
    if point is None:
        return False
    stop = threading.Event()

    def beat():
        while not stop.wait(Claims.HEARTBEAT):
            claims.heartbeat()

    threading.Thread(target=beat, daemon=True).start()
    try:
        mark = _helped(point, folder)  # before its result: a run reading it sees both
        mark.parent.mkdir(exist_ok=True)
        mark.write_text(os.fspath(store.resolve()))
        save_result(store, point, _call(offer["func"], point))
        claims.note(point)
    finally:
        stop.set()
        claims.release_all()
    return True


def _wait_for_others(func, points, theirs, store, claims, entries, finish, bar,
                     accept_old) -> None:
    """Points another process claimed: wait for its results; compute one here if its
    holder died (its claim went stale)."""
    import time

    if theirs:
        bar.set_postfix(waiting=len(theirs))
    while theirs:
        for i in list(theirs):
            stored = load_result(store, points[i], accept_old=accept_old)
            if stored is not None:
                entries[i] = stored
                theirs.remove(i)
                bar.update(1)
            elif claims.stale(points[i]) and claims.take(points[i]):
                theirs.remove(i)
                finish(i, _call(func, points[i]))
        check_interrupt()
        if theirs:
            time.sleep(0.5)


def _run_pool(workers, func, points, todo, finish, claimed) -> None:
    """Local processes, at most two batches per worker in flight (their points claimed
    when they are submitted); on an interrupt the running points are abandoned (they were
    not finished, so nothing is lost) and the workers stopped."""
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_die_with_parent)
    queue = _batches(list(todo), points)
    pending: dict = {}
    try:
        try:
            while queue or pending:
                while queue and len(pending) < 2 * workers:
                    mine = [i for i in queue.pop(0) if claimed(i)]
                    if mine:
                        fut = pool.submit(_call_batch, func, [points[i] for i in mine])
                        pending[fut] = mine
                if not pending:
                    break
                done, _ = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                for fut in done:
                    result = fut.result()
                    for i, outcome in zip(pending.pop(fut), result, strict=True):
                        finish(i, outcome)
                check_interrupt()
        except BrokenProcessPool:  # from a result, or from a submit after a worker died
            if interrupt_requested():  # SIGTERM to the group reached the workers
                raise KeyboardInterrupt from None
            raise GrainpipeError(
                "a worker process died (killed, or out of memory?); the finished "
                "points are kept, rerun the same command to resume") from None
    except BaseException:
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
        # the pool's manager thread closes its pipes as it ends: waiting for it here keeps
        # the interpreter's exit (concurrent.futures' atexit hook writes to one of those
        # pipes) from racing it into a traceback (Python 3.11, seen under load)
        manager = getattr(pool, "_executor_manager_thread", None)
        pool.shutdown(wait=False, cancel_futures=True)
        if manager is not None:
            manager.join(timeout=10)
        raise
    pool.shutdown()


def _run_dask(client, func, points, todo, finish, claimed) -> None:
    """A Dask cluster; batches of points are submitted expensive first (priority), at
    most two per worker thread in flight (their points claimed when they are submitted),
    and collected as they finish."""
    from distributed import wait as dask_wait

    limit = max(4, 2 * sum(client.nthreads().values()))
    queue = list(enumerate(_batches(list(todo), points)))
    pending: dict = {}
    try:
        while queue or pending:
            while queue and len(pending) < limit:
                rank, batch = queue.pop(0)
                mine = [i for i in batch if claimed(i)]
                if mine:
                    fut = client.submit(_call_batch, func, [points[i] for i in mine],
                                        pure=False, priority=-rank)
                    pending[fut] = mine
            if not pending:
                break
            try:
                done, _ = dask_wait(list(pending), timeout=0.5,
                                    return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = []
            for fut in done:
                for i, outcome in zip(pending.pop(fut), fut.result(), strict=True):
                    finish(i, outcome)
            check_interrupt()
    except BaseException:
        client.cancel(list(pending))
        raise


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, local_workers: int | None = None):
    """A ``distributed.Client`` for a running scheduler, or for a LocalCluster of
    ``local_workers`` single-threaded worker processes started (and closed) here; ``None``
    when neither is given (then :func:`run_points` uses a local process pool)."""
    if not scheduler and not local_workers:
        yield None
        return
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ParameterError("--scheduler / --dask-local need dask.distributed: "
                             "pip install 'grainpipe[dask]'") from None
    cluster = None
    if local_workers:
        cluster = LocalCluster(n_workers=local_workers, threads_per_worker=1,
                               processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise ParameterError(f"cannot reach the Dask scheduler {scheduler!r}: {exc}") \
                from None
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
