# %% [markdown]
# # A first simulation
#
# The paper's model: `N` point grains on a periodic pipe of length `L`, gravity `g`
# towards `x = 0`, and at each collision the relative velocity restituted by `mu` and the
# pair's centre-of-mass velocity by `nu`. Here: a spatiotemporal diagram like the paper's
# Fig. 1, and the flow rate with its error bar.

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from grainpipe import Params, Simulation
from grainpipe.experiment import run_experiment
from grainpipe.figures import plot_trajectories

QUICK = os.environ.get("GRAINPIPE_TUTORIAL_QUICK") == "1"  # the test suite's small sizes

# %% [markdown]
# ## The paper's set-up
# `N = 100` grains on `L = 1` with `g = 0.01`, initial velocities uniform on `[0, 1]`
# (the defaults), at `(mu, nu) = (0.3, 0.85)`, the paper's Fig. 1d. The TC model
# (collisions within `t_c = 1e-9` natural time units of a grain's previous one are
# elastic) is on by default: the paper's start can otherwise collapse.

# %%
p = Params(N=100, mu=0.3, nu=0.85, seed=1)
sim = Simulation(p)
sim.run(until=500.0)  # past the transient
print(p.rho, p.time_scale, sim.events, "collisions so far")

# %% [markdown]
# ## A spatiotemporal diagram
# Snapshots of all grains every 0.05 time units; the dense bands are density waves,
# travelling down more slowly than the grains, which cross them from above.

# %%
import xarray as xr

s = sim.sample(0.05, 400 if QUICK else 1600, snapshots=True)
panel = xr.Dataset({"position": (("time", "grain"), s.positions)},
                   coords={"time": s.time - s.time[0]}, attrs={"length": p.L})
ax = plot_trajectories(panel)
ax.set_title(r"$\mu = 0.3$, $\nu = 0.85$, $N = 100$")
plt.show()

# %% [markdown]
# ## The flow rate, with an honest error bar
# `run_experiment` detects the end of the transient, measures over `t_run`, tests the
# window for drift (a window that still drifts is not reported as steady) and gives the
# flow rate `-rho <v_av>` with an error that accounts for the correlation in time.

# %%
r = run_experiment(Params(N=400, mu=0.3, nu=0.85, rho=100.0, seed=1), "auto",
                   300.0 if QUICK else 2000.0)
print(f"flow rate {r.flow_rate:.3f} +- {r.flow_rate_err:.3f} grains per time unit "
      f"(steady: {r.steady}, thermalized until t = {r.t_therm:g})")
print(f"collision rate {r.collision_rate:.3f} per grain per time unit; "
      f"N_w = {r.grains_per_wave:.1f} grains per wave")

# %% [markdown]
# The error bar is the standard error of the time average; the flow rate's drift across
# the window, with its own error, is part of the result too:

# %%
print(r.flow_rate_drift, r.flow_rate_drift_err, r.drift_z)
assert r.steady and np.isfinite(r.flow_rate_err)
