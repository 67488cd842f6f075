"""Speed of the kernel's physics variants next to the paper's model, in one run.

Each variant (the constant laws, McNamara's law on mu, the viscoelastic law on mu, both
laws on mu and nu, linear drag, the closed pipe) runs in its own fresh process,
alternating, ``--repeat`` times, from the paper's start (N grains at rho = 100, (mu, nu) =
(0.5, 0.9), TC 1e-9); the table gives the medians of events/s and their ratio to the
constant laws measured in the same run. The closed pipe (floor 0.8) runs its
sedimentation until every grain rests (its events: collisions and bounces; about 2.3e5
at N = 1000, whatever ``--events``).

Usage::

    python benchmarks/bench_laws.py [--grains 1000] [--events 3000000] [--repeat 5]
        [--variants paper,mcnamara,viscoelastic,mcnamara-both,drag,closed]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys

VARIANTS = {  # name: (mu law, nu law, drag, floor)
    "paper": ("constant", "constant", "0", "none"),
    "mcnamara": ("mcnamara:0.5,0.01", "constant", "0", "none"),
    "viscoelastic": ("viscoelastic:0.5,0.01", "constant", "0", "none"),
    "mcnamara-both": ("mcnamara:0.5,0.01", "mcnamara:0.9,0.01", "0", "none"),
    "drag": ("constant", "constant", "0.01", "none"),
    "closed": ("constant", "constant", "0", "0.8"),
}

CHILD = """
import sys, time
from grainpipe import ClosedPipe, Params, Simulation
N, E, mu_law, nu_law, drag, floor = int(sys.argv[1]), int(sys.argv[2]), *sys.argv[3:7]
p = Params(N=N, mu=0.5 if mu_law == "constant" else None,
           nu=0.9 if nu_law == "constant" else None, rho=100.0, seed=1, mu_law=mu_law,
           nu_law=nu_law, drag=drag, floor=floor)
if floor == "none":
    Simulation(p).step(1000)  # compile or load the variant
    sim = Simulation(p)
    t0 = time.perf_counter()
    sim.step(E)
    print(E / (time.perf_counter() - t0))
else:  # the closed pipe: its sedimentation until every grain rests
    ClosedPipe(p).record_events(1000)
    pipe = ClosedPipe(p)
    t0 = time.perf_counter()
    pipe.settle(1e7, chunk=E)
    print(pipe.events / (time.perf_counter() - t0))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grains", type=int, default=1000)
    ap.add_argument("--events", type=int, default=3_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--variants", default=",".join(VARIANTS),
                    help="comma list of " + ", ".join(VARIANTS) + " (paper is always run)")
    a = ap.parse_args()
    names = ["paper", *(v for v in a.variants.split(",") if v != "paper")]
    unknown = [v for v in names if v not in VARIANTS]
    if unknown:
        ap.error(f"unknown variant(s) {', '.join(unknown)}; allowed: {', '.join(VARIANTS)}")
    rates: dict[str, list[float]] = {k: [] for k in names}
    for _ in range(a.repeat):
        for name in names:
            out = subprocess.run([sys.executable, "-c", CHILD, str(a.grains), str(a.events),
                                  *VARIANTS[name]], capture_output=True, text=True,
                                 check=True)
            rates[name].append(float(out.stdout.split()[-1]))
    base = statistics.median(rates["paper"])
    print(f"N = {a.grains}, {a.events} collisions, medians of {a.repeat}")
    print(f"{'variant':>14} {'events/s':>10} {'ratio':>6}")
    for name, r in rates.items():
        m = statistics.median(r)
        print(f"{name:>14} {m:10.3e} {m / base:6.2f}")


if __name__ == "__main__":
    main()
