"""The kernel never indexes out of bounds (it uses unsigned indices for speed, so a negative
index would not wrap around but read outside the array): compiled afresh with numba's
bounds checking, in a subprocess, over the paths the engine takes (prefetching and its
look-ahead included). The same fresh compilation shows that the paper's event loop holds
none of the physics variants' operations."""

import os
import subprocess
import sys

SCRIPT = r"""
import numpy as np
from grainpipe import Params, Simulation
from grainpipe import _kernel as K
for N, prefetch, tc in [(2, 0, 0.0), (3, 3, 1e-9), (9, 0, 1e-9), (9, 2, 1e-9), (700, 0, 1e-9),
                        (700, 3, 1e-9)]:
    sim = Simulation(Params(N=N, mu=0.5, nu=0.9, seed=2, t_c=tc), prefetch=prefetch,
                     rebase_every=500)
    sim.pi[K.Q_LOOKAHEAD] = int(prefetch > 0)  # the look-ahead too (default: large N)
    sim.step(3000)
    sim.record_events(500)
    hist = np.zeros((3, 8), dtype=np.int64)
    s = sim.sample(0.05, 300, window=(0.9, 0.3), cross_section=0.95, snapshots=True,
                   histogram=hist, histogram_range=(-2.0, 1.0))
    assert s.window_count.min() >= 0 and hist[0].sum() == 300 * N
    sim.run(sim.time + 5.0)
# the paper's event loop (the only variant compiled here) holds none of the operations of
# the restitution laws (pow) or of the air drag (expm1, log1p): they are compiled out
ir = "\n".join(K._loop.inspect_llvm(sig) for sig in K._loop.signatures)
assert "Literal[int](0)" in str(K._loop.signatures)
for op in ("@llvm.pow", "@expm1", "@log1p"):
    assert op not in ir, op
# one variant with every extension (laws, drag, masses), in bounds on the same paths
for N, prefetch in ((9, 0), (700, 3)):
    sim = Simulation(Params(N=N, mu=None, nu=None, seed=2, mu_law="mcnamara:0.5,0.1",
                            nu_law="viscoelastic:0.9,0.1", drag="0.05,0.5",
                            masses="uniform:0.5,2"), prefetch=prefetch, rebase_every=500)
    sim.step(3000)
    sim.record_events(500)
    hist = np.zeros((3, 8), dtype=np.int64)
    s = sim.sample(0.05, 300, window=(0.9, 0.3), cross_section=0.95, snapshots=True,
                   histogram=hist, histogram_range=(-2.0, 1.0))
    assert hist[0].sum() == 300 * N
# and the check above can fail: that variant's loop has all three operations
ir = "\n".join(K._loop.inspect_llvm(sig) for sig in K._loop.signatures)
assert "@llvm.pow" in ir and "@expm1" in ir and "@log1p" in ir
print("ok")
"""


def test_kernel_stays_in_bounds_with_numba_bounds_checking(tmp_path):
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().endswith("ok")
