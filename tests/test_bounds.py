"""The kernel never indexes out of bounds (it uses unsigned indices for speed, so a negative
index would not wrap around but read outside the array): compiled afresh with numba's
bounds checking, in a subprocess, over the paths the engine takes (prefetching and its
look-ahead included)."""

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
print("ok")
"""


def test_kernel_stays_in_bounds_with_numba_bounds_checking(tmp_path):
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().endswith("ok")
