"""Sensitivity of N_w to the wave-detection parameters (docs/waves.md).

Usage::

    python validation/wave_plateau.py [--grains 400] [--t-run 1000]

For several (mu, nu), one recorded run (rho = 100, g = 0.01, seed 1, thermalized to
t = 2000) is analysed with each parameter of :class:`grainpipe.waves.WaveAnalysis` varied
by a factor of 3 around its default (divided and multiplied by sqrt(3)), the others at
their defaults. Prints N_w (and the fraction of time with a wave).
"""

from __future__ import annotations

import argparse
import math

from grainpipe import Params, Simulation
from grainpipe.waves import WaveAnalysis

DEFAULTS = {"gap_factor": 0.5, "min_size": 5, "window": 5, "min_lifetime": 10.0,
            "memory": 0.5, "min_turnover": 1.0}
S3 = math.sqrt(3)
VARIANTS = {
    "gap_factor": [0.5 / S3, 0.5, 0.5 * S3],
    "min_size": [3, 5, 9],
    "window": [3, 5, 9],
    "min_lifetime": [10 / S3, 10.0, 10 * S3],
    "memory": [0.5 / S3, 0.5, 0.5 * S3],
    "min_turnover": [1 / S3, 1.0, S3],
}
SYSTEMS = [(0.8, 0.3), (0.55, 0.65), (0.3, 0.85), (0.5, 0.9), (0.7, 0.95)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grains", type=int, default=400)
    ap.add_argument("--t-run", type=float, default=1000.0)
    args = ap.parse_args()
    for mu, nu in SYSTEMS:
        sim = Simulation(Params(N=args.grains, rho=100, mu=mu, nu=nu, seed=1, t_c=1e-9))
        sim.run(2000.0)
        samples = sim.sample(0.1, round(args.t_run / 0.1), snapshots=True)
        print(f"(mu, nu) = ({mu}, {nu}), N = {args.grains}")
        for name, values in VARIANTS.items():
            cells = []
            for value in values:
                kw = DEFAULTS | {name: value}
                w = WaveAnalysis(**kw)
                w.start(sim, 0.1)
                w.feed(samples)
                nw = w.grains_per_wave
                cells.append(f"{value:.3g}: {'inf' if math.isinf(nw) else f'{nw:.0f}'}"
                             f" ({w.wave_fraction:.2f})")
            print(f"  {name:>13}  " + "   ".join(cells), flush=True)


if __name__ == "__main__":
    main()
