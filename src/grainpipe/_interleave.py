"""Several simulations in one event loop: interleaved events of independent systems.

One event of the kernel is a chain of dependent loads (root -> pair -> grains ->
predictions -> queue walk -> root); at small N each link waits a few cycles and the
processor has little else to do. The events of *independent* simulations do not depend on
each other, so a loop that takes one event of each of two systems in turn lets the
processor overlap their chains (``experiments/proto_replicas.py``, docs/performance.md).

The two-lane loop is generated from the source of the kernel's own event loop
(:func:`grainpipe._kernel._loop`): its set-up, body and final stores are written out once
per lane with the lane's variables renamed, and a lane that stops (its time reached, its
samples taken, a collapse) ends the call. So each lane performs exactly the floating-point
operations of a run on its own and its collisions are bitwise those of that run; there is
no second copy of the event step to keep in step with the first. The generated module is
written to a cache directory (named by a hash of the kernel's sources) so that numba
caches its machine code.

:class:`Interleaver` pairs the kernel calls of simulations that run in different Python
threads: a thread's call waits until another thread's call can go with it (or no other
thread could ever bring one), then one of them runs the two together; a lane that
finishes first returns to its thread and the other lane's call is continued, paired again
if possible. The results of a call never depend on its pairing.
"""

from __future__ import annotations

import ast
import builtins
import hashlib
import importlib.util
import inspect
import os
import sys
import tempfile
import threading
from pathlib import Path

import numba
import numpy as np

from . import _kernel as K

__all__ = ["Interleaver", "current", "pair_loop", "using"]

_SHARED = ("variant",)  # the one argument both lanes share (the physics, a literal)
_PARAMS = tuple(inspect.signature(K._loop.py_func).parameters)
_IX = {name: i for i, name in enumerate(_PARAMS)}
_SAMPLE_OUT = ("out_t", "out_p", "out_s2", "out_ev", "out_cnt", "out_cross", "snap_x",
               "snap_v", "snap_side")
_LOG = ("log_t", "log_k", "log_va", "log_vb")
# kernel functions of the sampling and the look-ahead that the pair loop calls instead of
# inlining them in numba's IR (LLVM still may): inlined twice per lane they doubled its
# compilation (27 s against 13 s) for no speed (1.19x either way at N = 1000, measured)
_OUTLINED = ("_floor_sum_near", "_guess_next")


def _lane_control(stmts: list, lane: int) -> list:
    """The loop body's ``break`` (the lane stops) and ``continue`` (its turn ends) as
    statements inside the one-pass ``for`` that holds the lane's turn; nested loops keep
    theirs."""
    out = []
    for s in stmts:
        if isinstance(s, ast.Break):
            out += [ast.parse(f"act_{lane} = False").body[0], ast.Break()]
        elif isinstance(s, ast.Continue):
            out.append(ast.Break())
        elif isinstance(s, ast.If):
            s.body = _lane_control(s.body, lane)
            s.orelse = _lane_control(s.orelse, lane)
            out.append(s)
        else:
            out.append(s)
    return out


class _Rename(ast.NodeTransformer):
    def __init__(self, names: set, lane: int):
        self.names = names
        self.lane = lane

    def visit_Name(self, node):
        if node.id in self.names:
            node.id = f"{node.id}_{self.lane}"
        return node


def _generate() -> str:
    """The source of the module holding ``pair_loop``: :func:`grainpipe._kernel._loop`
    with two lanes."""
    fn = ast.parse(inspect.getsource(K._loop.py_func)).body[0]
    body = [s for s in fn.body
            if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant))]
    loops = [i for i, s in enumerate(body) if isinstance(s, ast.While)]
    if len(loops) != 1 or not isinstance(body[-1], ast.Return):
        raise RuntimeError("the kernel's event loop is not 'set-up, while, store, return'")
    w = loops[0]
    stores = {n.id for n in ast.walk(fn) if isinstance(n, ast.Name)
              and isinstance(n.ctx, ast.Store)}
    local = (set(_PARAMS) | stores) - set(_SHARED)
    loads = {n.id for n in ast.walk(fn) if isinstance(n, ast.Name)} - local - set(_SHARED)
    imports = sorted(n for n in loads if not hasattr(builtins, n))
    missing = [n for n in imports if not hasattr(K, n)]
    if missing:
        raise RuntimeError(f"names of the event loop not found in the kernel: {missing}")

    def lane(stmts, i):
        copy = ast.parse(ast.unparse(ast.Module(body=stmts, type_ignores=[]))).body
        return [_Rename(local, i).visit(s) for s in copy]

    setup, turn, store, ret = [], [], [], []
    for i in range(2):
        setup += [*lane(body[:w], i), ast.parse(f"act_{i} = True").body[0]]
        once = ast.parse(f"for once_{i} in range(1):\n    pass").body[0]
        once.body = _lane_control(lane(body[w].body, i), i)
        turn += [once, ast.parse(f"if not act_{i}:\n    break").body[0]]
        store += lane(body[w + 1:-1], i)
        ret += [*lane([body[-1]], i)[0].value.elts, ast.Name(f"act_{i}", ast.Load())]
    loop = ast.While(test=ast.Constant(True), body=turn, orelse=[])
    args = [f"{p}_{i}" for i in range(2) for p in _PARAMS if p not in _SHARED]
    head = ast.parse(f"def pair_loop({', '.join(args + list(_SHARED))}):\n    pass").body[0]
    head.body = [*setup, loop, *store, ast.Return(ast.Tuple(ret, ast.Load()))]
    head.decorator_list = [ast.parse("njit(cache=True)").body[0].value]
    module = ast.Module(body=[head], type_ignores=[])
    ast.fix_missing_locations(module)
    outlined = [n for n in _OUTLINED if n in imports]
    return ("# generated by grainpipe._interleave from grainpipe._kernel._loop: do not edit\n"
            "from numba import njit\n"
            "from grainpipe import _kernel\n"
            f"from grainpipe._kernel import {', '.join(imports)}  # noqa\n"
            + "".join(f"{n} = njit(_kernel.{n}.py_func)\n" for n in outlined)
            + "\n\n" + ast.unparse(module) + "\n")


def _kernel_hash(source: str) -> str:
    h = hashlib.sha256(source.encode())
    h.update(numba.__version__.encode())
    for mod in ("_kernel", "_physics", "_queue", "_layout"):
        h.update(Path(K.__file__).with_name(mod + ".py").read_bytes())
    return h.hexdigest()[:16]


def _cache_dirs():
    if numba.config.CACHE_DIR:
        yield Path(numba.config.CACHE_DIR) / "grainpipe"
    yield Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "grainpipe"
    yield Path(tempfile.gettempdir()) / f"grainpipe-{os.getuid() if hasattr(os, 'getuid') else 0}"


_PAIR = None
_PAIR_PATH: Path | None = None  # the generated module's file (None: compiled from memory)


def pair_loop():
    """The two-lane event loop (generated, imported and compiled on first use)."""
    global _PAIR, _PAIR_PATH
    if _PAIR is not None:
        return _PAIR
    source = _generate()
    name = f"_grainpipe_pair_{_kernel_hash(source)}"
    for d in _cache_dirs():
        path = d / f"{name}.py"
        try:
            d.mkdir(parents=True, exist_ok=True)
            if not path.exists() or path.read_text() != source:
                tmp = path.with_suffix(f".{os.getpid()}.tmp")
                tmp.write_text(source)
                os.replace(tmp, path)
        except OSError:
            continue
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        _PAIR, _PAIR_PATH = module.pair_loop, path
        return _PAIR
    namespace: dict = {}  # no writable directory: compiled in every process
    exec(compile(source.replace("cache=True", "cache=False"), name, "exec"), namespace)
    _PAIR = namespace["pair_loop"]
    return _PAIR


def run_pair(args0: tuple, args1: tuple, code: int):
    """Run two event-loop calls (argument tuples of :func:`grainpipe._kernel._loop`
    without the physics) together until one of them stops; returns ``(status0, n0, ks0,
    go0, status1, n1, ks1, go1)``, ``go`` true for a call that has not finished. The
    first call compiles in one process at a time (the others then load the cache)."""
    return K.call_literal(pair_loop(), (*args0, *args1), code,
                          compiling=lambda: _compile_lock(_PAIR_PATH))


class _compile_lock:
    """An advisory lock on ``path`` + ``.lock`` (none where ``fcntl`` is missing)."""

    def __init__(self, path: Path | None):
        self.path = None if path is None else path.with_suffix(".lock")
        self.fh = None

    def __enter__(self):
        if self.path is None:
            return self
        try:
            import fcntl

            self.fh = open(self.path, "a")
            fcntl.flock(self.fh, fcntl.LOCK_EX)
        except (ImportError, OSError):
            self.fh = None
        return self

    def __exit__(self, *exc):
        if self.fh is not None:
            self.fh.close()


def _continued(args: tuple, n: int, ks: int) -> tuple:
    """The arguments that continue an event-loop call that was stopped (not finished)
    after ``n`` collisions and ``ks`` samples."""
    a = list(args)
    if a[_IX["n_samples"]] > 0:
        k0, every, phase = (int(a[_IX[k]]) for k in ("k0", "snap_every", "snap_phase"))
        rows = K.snapshot_rows_before.py_func(k0, ks, every, phase)  # the rows filled
        a[_IX["k0"]] = np.int64(k0 + ks)
        a[_IX["n_samples"]] = np.int64(a[_IX["n_samples"]] - ks)
        for name in _SAMPLE_OUT:
            a[_IX[name]] = a[_IX[name]][rows if name.startswith("snap") else ks:]
    else:
        a[_IX["max_events"]] = np.int64(a[_IX["max_events"]] - n)
        for name in _LOG:
            if a[_IX[name]].shape[0]:
                a[_IX[name]] = a[_IX[name]][n:]
    return tuple(a)


STATS = {"paired": 0, "alone": 0}  # collisions run by interleavers, paired / alone


class _Call:
    __slots__ = ("alone", "args", "code", "done", "error", "ks", "n", "result")

    def __init__(self, args, code):
        self.args = args
        self.code = code
        # snapshots and histograms cost O(N) per sample, which does not overlap: paired,
        # such calls took 1.24x the time of the same calls alone (measured), so they run
        # alone
        self.alone = bool(args) and (args[_IX["snap_x"]].shape[0] > 0
                                     or args[_IX["hist"]].shape[1] > 0)
        self.n = 0
        self.ks = 0
        self.result = None
        self.error = None
        self.done = False


class Interleaver:
    """Pairs the event-loop calls of simulations running in ``workers`` threads.

    Each worker thread runs with this interleaver installed (:func:`using`); its
    simulations' kernel calls go through :meth:`run`. A worker that finishes calls
    :meth:`leave`.
    """

    def __init__(self, workers: int):
        self._cv = threading.Condition()
        self._pending: list[_Call] = []
        self._live = workers
        self._busy = False
        self.aborted = False

    def leave(self) -> None:
        with self._cv:
            self._live -= 1
            self._cv.notify_all()

    def abort(self) -> None:
        with self._cv:
            self.aborted = True
            self._cv.notify_all()

    def _batch(self):
        """Two calls of the same physics, or one when no partner can come (or it runs
        alone anyway)."""
        if not self._pending:
            return None
        first = self._pending[0]
        if first.alone:
            return [first]
        for c in self._pending[1:]:
            if c.code == first.code and not c.alone:
                return [first, c]
        if len(self._pending) >= self._live:  # everyone is waiting: nobody else will come
            return [first]
        return None

    def run(self, args: tuple, code: int):
        """The event loop ``K._loop(*args, code)``, possibly together with another
        thread's call; returns what that call returns."""
        call = _Call(args, code)
        with self._cv:
            if self.aborted:
                raise KeyboardInterrupt
            self._pending.append(call)
            self._cv.notify_all()
            while not call.done:
                batch = None if self._busy else self._batch()
                if batch is None:
                    self._cv.wait()
                    if self.aborted:
                        raise KeyboardInterrupt
                    continue
                for c in batch:
                    self._pending.remove(c)
                self._busy = True
                self._cv.release()
                try:
                    self._execute(batch)
                finally:
                    self._cv.acquire()
                    self._busy = False
                    for c in batch:
                        if not c.done:
                            self._pending.insert(0, c)
                    self._cv.notify_all()
        if call.error is not None:
            raise call.error
        return call.result

    def _execute(self, batch: list) -> None:
        try:
            if len(batch) == 1:
                c = batch[0]
                status, n, ks = K._run_loop(c.args, c.code)
                c.n += n
                c.ks += ks
                STATS["alone"] += n
                c.result = (status, c.n, c.ks)
                c.done = True
                return
            a, b = batch
            s0, n0, k0, go0, s1, n1, k1, go1 = run_pair(a.args, b.args, a.code)
            STATS["paired"] += n0 + n1
            for c, s, n, ks, go in ((a, s0, n0, k0, go0), (b, s1, n1, k1, go1)):
                c.n += n
                c.ks += ks
                if go:
                    c.args = _continued(c.args, n, ks)
                else:
                    c.result = (s, c.n, c.ks)
                    c.done = True
        except BaseException as exc:  # handed to the calls' threads
            for c in batch:
                c.error = exc
                c.done = True


_local = threading.local()


def current():
    """The runner of this thread's event-loop calls: an :class:`Interleaver`'s ``run``,
    or ``None`` (calls run on their own)."""
    return getattr(_local, "runner", None)


def using(interleaver: Interleaver | None) -> None:
    """Route this thread's event-loop calls through ``interleaver`` (``None``: alone)."""
    _local.runner = None if interleaver is None else interleaver.run
