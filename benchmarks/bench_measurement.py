"""Same-run comparison of two source trees of grainpipe: the wall time of one atlas
measurement window (waves and the density field tracked), alternating processes.

Usage::

    git worktree add /tmp/base <commit>
    python benchmarks/bench_measurement.py --base /tmp/base/src --new src \\
        [--sizes 1000,4000,16000] [--t-run 300] [--repeat 5]
    python benchmarks/bench_measurement.py --base /tmp/base/src --new src \\
        --state data/atlas-full/points/full/plane/states/KEY.npz --site 0.15,0.2

``--state`` times the window from an atlas point's stored final state instead (its N
from the file, rho 100, g 0.01, the default TC; ``--site MU,NU`` its parameters), as
the plane's large points measure it: a lattice of shocks at N = 128000, say, where a
window's cost is nearly all observation.

Each run is a fresh process (``PYTHONPATH`` set to the tree's ``src``) that runs a
flocculent state of the slow corner (mu 0.25, nu 0.4, rho 100, seed 1, t_c 1e-8) to t =
5000 (not timed), then times one measurement window of ``--t-run`` as
``run_experiment(..., waves=True, density=True)`` measures it: what an atlas point pays
for every window it measures (samples every 0.1 time units, the waves every 0.25, the
density field and the cold flow every 1). The table gives the medians, their ratio and
whether the results of both trees agree (bitwise; the structure factor to rounding).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys

from ab_versions import alternate, check_trees, tree_parser

CHILD = """
import json, sys, time
from grainpipe import Params, Simulation
from grainpipe.experiment import _measure_window
N, W = int(sys.argv[1]), float(sys.argv[2])
class Bar:  # the progress bar _measure_window expects, silent
    def __enter__(self):
        return self
    def __exit__(self, *exc):
        return False
    def update(self, dt):
        pass
small = Simulation(Params(N=50, mu=0.25, nu=0.4, rho=100.0, seed=1))
_measure_window(small, 20.0, None, True, None, Bar(), True)  # compile before timing
if len(sys.argv) > 3:  # an atlas point's final state
    import numpy as np
    with np.load(sys.argv[3]) as z:
        x, v = z["x"], z["v"]
    p = Params(N=x.size, mu=float(sys.argv[4]), nu=float(sys.argv[5]), rho=100.0, seed=1)
    sim = Simulation.from_state(p, x, v)
else:
    sim = Simulation(Params(N=N, mu=0.25, nu=0.4, rho=100.0, seed=1, t_c=1e-8)).run(5000.0)
t0 = time.perf_counter()
m, waves, extras = _measure_window(sim, W, None, True, None, Bar(), True)
wall = time.perf_counter() - t0
d = m.results() | waves.results()
for a in extras:
    d |= a.results()
print(json.dumps({"wall": wall, **{k: d[k] for k in ("flow_rate", "grains_per_wave", "fano",
                                                    "structure_low_k", "cold_ratio")}}))
"""


def run(src: str, N: int, t_run: float, state: tuple = ()) -> dict:
    env = dict(os.environ, PYTHONPATH=os.path.abspath(src))
    out = subprocess.run([sys.executable, "-c", CHILD, str(N), str(t_run), *map(str, state)],
                         env=env, capture_output=True, text=True)
    if out.returncode:
        sys.exit(f"bench_measurement: the run in {src} failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = tree_parser(__doc__.split("\n\n")[0], "1000,4000,16000")
    ap.add_argument("--t-run", type=float, default=300.0)
    ap.add_argument("--state", help="an atlas point's final state (.npz with x, v)")
    ap.add_argument("--site", default="0.25,0.4", help="MU,NU of --state's point")
    a = ap.parse_args()
    check_trees(ap, a)
    state = ()
    if a.state is not None:
        try:
            import numpy as np

            with np.load(a.state) as z:
                n_state = int(z["x"].size)
            mu, nu = (float(x) for x in a.site.split(","))
        except (OSError, KeyError, ValueError) as e:
            ap.error(f"--state {a.state} --site {a.site}: {e}")
        state, a.sizes = (a.state, mu, nu), str(n_state)
    print(f"{'N':>7} {'base s':>8} {'new s':>8} {'new/base':>9}  results agree")
    for N in (int(s) for s in a.sizes.split(",")):
        base, new = alternate(a, run, N, a.t_run, state)
        tb = statistics.median(r["wall"] for r in base)
        tn = statistics.median(r["wall"] for r in new)
        same = all(b[k] == n[k] for b, n in zip(base, new, strict=True)
                   for k in ("flow_rate", "grains_per_wave", "fano", "cold_ratio"))
        rel = max(abs(b["structure_low_k"] / n["structure_low_k"] - 1)
                  for b, n in zip(base, new, strict=True))
        print(f"{N:>7} {tb:>8.2f} {tn:>8.2f} {tn / tb:>9.2f}  "
              f"{'bitwise' if same else 'NO'} (S(k1) to {rel:.0e})", flush=True)


if __name__ == "__main__":
    main()
