"""Long soak: 1e9 collisions at N = 1000 with the invariants checked on the way (not CI).

Usage::

    python validation/soak.py [--events 1e9] [--grains 1000] [--checks 100]

Every ``events / checks`` collisions: grain order (all gaps >= d up to 1e-9 L), finite
state, the momentum identity ``P(t) - P(0) = -N g t - sum (1 - nu)(v_a + v_b)`` (relative
drift reported), the local time and position frame kept small, and time reached.
Prints a line per check and a summary with the largest drifts.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from grainpipe import Params, Simulation
from grainpipe import _kernel as K


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--events", type=float, default=1e9)
    ap.add_argument("--grains", type=int, default=1000)
    ap.add_argument("--checks", type=int, default=100)
    ap.add_argument("--mu", type=float, default=0.5)
    ap.add_argument("--nu", type=float, default=0.9)
    args = ap.parse_args()
    p = Params(N=args.grains, mu=args.mu, nu=args.nu, rho=100.0, seed=1, t_c=1e-9)
    sim = Simulation(p)
    P0 = sim.momentum
    per = int(args.events // args.checks)
    worst = {"momentum": 0.0, "gap": math.inf, "t_local": 0.0, "frame": 0.0}
    t0 = time.perf_counter()
    for k in range(1, args.checks + 1):
        sim.step(per)
        x = sim.unwrapped_positions
        v = sim.velocities
        gaps = np.append(np.diff(x), x[0] + p.L - x[-1]) - p.d
        lhs = sim.momentum - P0
        rhs = -p.N * p.g * sim.time - sim.momentum_loss
        scale = abs(P0) + p.N * p.g * sim.time + abs(sim.momentum_loss)
        drift = abs(lhs - rhs) / scale
        ok = np.all(np.isfinite(v)) and np.all(np.isfinite(x)) and gaps.min() >= -1e-9 * p.L
        worst["momentum"] = max(worst["momentum"], drift)
        worst["gap"] = min(worst["gap"], float(gaps.min()))
        worst["t_local"] = max(worst["t_local"], float(sim.fs[K.F_TNOW]))
        worst["frame"] = max(worst["frame"], float(np.abs(sim.x).max()) / p.L)
        rate = sim.events / (time.perf_counter() - t0)
        print(f"{k:4d}: events {sim.events:.3e} t {sim.time:.6e} momentum drift {drift:.2e} "
              f"min gap {gaps.min():+.2e} {'ok' if ok else 'FAIL'}  ({rate:.3e} ev/s)",
              flush=True)
        if not ok:
            raise SystemExit("invariant violated")
    print(f"done: {sim.events} collisions to t = {sim.time:.6e} in "
          f"{time.perf_counter() - t0:.0f} s; max relative momentum drift "
          f"{worst['momentum']:.2e}, min gap {worst['gap']:+.2e}, max local time "
          f"{worst['t_local']:.3g}, max |frame position| {worst['frame']:.3g} L, "
          f"elastic (TC) collisions {sim.elastic_events}")


if __name__ == "__main__":
    main()
