# %% [markdown]
# # A closed pipe: sedimentation
#
# Beyond the paper: a floor at `x = 0` instead of the periodic wrap. The grains start as
# in the paper (positions spread over `[0, L)`, velocities uniform on `[0, 1]`), fall,
# bounce on the floor and on each other, and settle into a column at rest. The physics of
# the collisions is the paper's (`mu`, `nu`), the floor has its own restitution, and a
# grain comes to rest when its bounce would rise less than a tiny height or comes within
# `t_c` of its previous event (docs/physics.md, "A closed pipe").

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from grainpipe import ClosedPipe, Params
from grainpipe.sedimentation import Sedimentation

QUICK = os.environ.get("GRAINPIPE_TUTORIAL_QUICK") == "1"  # the test suite's small sizes
N = 200 if QUICK else 1000

# %% [markdown]
# ## One grain on the floor
# Dropped from rest at height 1 (with `g = 1`), it bounces at the times of the geometric
# series: each flight is `e` times the one before.

# %%
ball = Params(N=2, mu=0.5, nu=0.9, L=4000.0, g=1.0, floor=0.8, positions=[1.0, 3000.0],
              velocities="constant:0")
log = ClosedPipe(ball).record_events(10)
flights = np.diff(log.time)
print("impact times:", np.round(log.time[:5], 6))
print("flight ratios:", np.round(flights[1:] / flights[:-1], 12))

# %% [markdown]
# ## A column settles
# `Sedimentation` runs a closed pipe until every grain rests, sampling the energies and
# the grains at rest; the times by which half and 90 % of the grains rest are exact (from
# the grains' rest times).

# %%
p = Params(N=N, mu=0.5, nu=0.9, rho=100.0, floor=0.8)
s = Sedimentation(t_max=2000.0, sample_dt=2.0).compute(p)
print(f"settled: {s.settled}, half at rest by t = {s.rest_fraction_time(0.5):.1f}, "
      f"90 % by {s.rest_fraction_time(0.9):.1f}, all by {s.settle_time:.1f}")
print(f"{s.pipe.events} events: {s.pipe.collisions} collisions, {s.pipe.bounces} bounces")
ax = s.plot()
ax.set_title(f"N = {N}, (mu, nu) = (0.5, 0.9), floor 0.8")
plt.show()

# %% [markdown]
# ## In air
# Linear air drag (`drag = "GAMMA"`, in `sqrt(rho g)`) slows the falls; the impacts then
# have no closed form and are found by a safeguarded Newton iteration, to rounding.
# Restitution laws of the impact speed work the same way: here a viscoelastic floor and
# McNamara's law for `mu`.

# %%
for label, extra in (("no air", {}), ("drag 0.1", {"drag": "0.1"}),
                     ("laws", {"floor": "viscoelastic:0.8,0.01", "mu": None,
                               "mu_law": "mcnamara:0.5,0.01"})):
    q = p.replace(**extra)
    r = Sedimentation(t_max=2000.0, sample_dt=2.0).compute(q)
    print(f"{label:>15}: half at rest by t = {r.rest_fraction_time(0.5):6.1f}, "
          f"all by {r.settle_time:6.1f}, {r.pipe.events} events")
    plt.plot(r.samples["time"], r.samples["n_rest"] / N, label=label)
plt.xlabel("time (1/sqrt(rho g))")
plt.ylabel("fraction of grains at rest")
plt.legend()
plt.show()

# %% [markdown]
# The periodic pipe's observables (flow rate, density waves) need the period, so a
# closed pipe is simulated by `ClosedPipe`, not `Simulation`; on the command line,
# `grainpipe run --floor 0.8 --mu 0.5 --nu 0.9` runs this sedimentation.
