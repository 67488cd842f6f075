"""The kernel never indexes out of bounds, and the paper's event loop holds none of the
physics variants' operations.

Bounds: the kernel uses unsigned indices for speed, so a negative index would not wrap
around but read outside the array. The event loop is compiled afresh with numba's bounds
checking, in a subprocess, and run over the paths the engine takes (prefetching and its
look-ahead, the exact model, two and three grains). It is compiled once, for the variant
with every extension (restitution laws, air drag, masses): each variant is the same source
with the branches of the others pruned, and the branches only the paper's model keeps (its
collision rule with constant coefficients, the free-fall rebase) index the same arrays at
the same indices as the general ones (``_rebase`` is ``_rebase_impl`` with variant 0), so
this compile holds every array access of the paper's loop and more. (Compiling the paper's
loop a second time with bounds checking cost 20 s of the suite's time on 2 cores.)

Operations: read from the optimised LLVM IR of the compiled variants (from numba's cache
where they were compiled before, otherwise from this process's compile)."""

import os
import subprocess
import sys

SCRIPT = r"""
import numpy as np
from grainpipe import Params, Simulation
from grainpipe import _kernel as K
EVERY_EXTENSION = dict(mu=None, nu=None, mu_law="mcnamara:0.5,0.1",
                       nu_law="viscoelastic:0.9,0.1", drag="0.05,0.5",
                       masses="uniform:0.5,2")
events = []
for N, prefetch, tc in [(2, 0, 0.0), (3, 3, 1e-9), (9, 0, 1e-9), (9, 2, 1e-9), (700, 0, 1e-9),
                        (700, 3, 1e-9)]:
    sim = Simulation(Params(N=N, seed=2, t_c=tc, **EVERY_EXTENSION), prefetch=prefetch,
                     rebase_every=500)
    sim.pi[K.Q_LOOKAHEAD] = int(prefetch > 0)  # the look-ahead too (default: large N)
    sim.step(3000)
    sim.record_events(500)
    hist = np.zeros((3, 8), dtype=np.int64)
    s = sim.sample(0.05, 300, window=(0.9, 0.3), cross_section=0.95, snapshots=True,
                   histogram=hist, histogram_range=(-2.0, 1.0))
    assert s.window_count.min() >= 0 and hist[0].sum() == 300 * N
    sim.run(sim.time + 5.0)
    events.append(sim.events)
# one compile of the event loop, and the bounds checking is on (a read past the end raises)
assert len(K._loop.signatures) == 1
import numba

@numba.njit
def _read(a, i):
    return a[i]

try:
    _read(np.zeros(3), 3)
except IndexError:
    print("checked", events)
"""


def test_kernel_stays_in_bounds_with_numba_bounds_checking(tmp_path):
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().startswith("checked"), r.stdout
    # every configuration had events to take (two grains of the exact model merge soon)
    events = [int(e) for e in r.stdout.strip()[len("checked ["):-1].split(",")]
    assert events[0] >= 4 and min(events[1:]) >= 3500, events


def _optimised_ir(dispatcher, sig) -> str:
    lib = dispatcher.overloads[sig].library
    if getattr(lib, "_disable_inspection", False):  # loaded from numba's cache
        return str(lib._shared_module)
    return lib.get_llvm_str()


def test_the_papers_event_loop_holds_none_of_the_variants_operations():
    from numba.core import types

    from grainpipe import Params, Simulation
    from grainpipe import _kernel as K

    specs = {"paper": {},
             "laws": {"mu": None, "nu": None, "mu_law": "mcnamara:0.5,0.1",
                      "nu_law": "viscoelastic:0.9,0.1"},
             "drag": {"drag": "0.05"}}
    ir = {}
    for name, spec in specs.items():  # the variants the suite's warm-up compiles
        sim = Simulation(Params(**{"N": 9, "mu": 0.5, "nu": 0.9, "seed": 1, "t_c": 1e-9,
                                   **spec}))
        sim.step(50)
        sigs = [s for s in K._loop.signatures if s[-1] == types.literal(sim._physics)]
        assert len(sigs) == 1, (name, sigs)
        ir[name] = _optimised_ir(K._loop, sigs[0])
    assert "_loop" in ir["paper"] and len(ir["paper"]) > 10_000
    # compiled out of the paper's loop: the laws' pow, the drag's expm1 and log1p
    for op in ("@llvm.pow", "@expm1", "@log1p"):
        assert op not in ir["paper"], op
    # and the check can fail: the variants that need them have them
    assert "@llvm.pow" in ir["laws"]
    assert "@expm1" in ir["drag"] and "@log1p" in ir["drag"]
