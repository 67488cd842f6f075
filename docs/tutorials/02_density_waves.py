# %% [markdown]
# # Density waves
#
# A *density wave* is a cluster of grains that lives long and that grains cross (they
# enter from above and leave below): `grainpipe.waves.WaveAnalysis` tracks them in
# snapshots of all grains (docs: waves). The paper's `N_w` is the number of grains per
# wave, `N / <number of waves>`; in the asymptotic limit it does not depend on `N`.

# %%
import os

import matplotlib.pyplot as plt

from grainpipe import Params, Simulation
from grainpipe.waves import WaveAnalysis

QUICK = os.environ.get("GRAINPIPE_TUTORIAL_QUICK") == "1"
T = 200.0 if QUICK else 1000.0

# %%
sim = Simulation(Params(N=400, mu=0.3, nu=0.85, rho=100.0, seed=2)).run(500.0)
w = WaveAnalysis().compute(sim, T)
print(f"{w.n_waves:.2f} +- {w.n_waves_err:.2f} waves on average: N_w = "
      f"{w.grains_per_wave:.1f} +- {w.grains_per_wave_err:.1f}; regime {w.regime}")
print(f"waves move at {w.wave_velocity:.4f} and hold {w.wave_size:.1f} grains")

# %% [markdown]
# ## The waves as a table
# Every wave track: when it was born and died, its mean size, how many grains crossed it
# (`turnover`) and its velocity.

# %%
w.waves.head(8)

# %%
ax = w.plot()
ax.set_title("number of waves along the measurement")
plt.show()

# %% [markdown]
# ## N_w does not depend on N
# At fixed density the number of waves grows linearly with `N`: the paper's Fig. 2.

# %%
rows = []
for N in (200, 400) if QUICK else (200, 400, 800, 1600):
    s = Simulation(Params(N=N, mu=0.3, nu=0.85, rho=100.0, seed=3)).run(500.0)
    a = WaveAnalysis().compute(s, T)
    rows.append((N, a.n_waves, a.grains_per_wave, a.grains_per_wave_err))
    print(f"N = {N:5d}: {a.n_waves:5.2f} waves, N_w = {a.grains_per_wave:5.1f} "
          f"+- {a.grains_per_wave_err:.1f}")

# %%
fig, ax = plt.subplots()
ax.errorbar([r[0] for r in rows], [r[2] for r in rows], yerr=[r[3] for r in rows],
            fmt="o-")
ax.set_xscale("log")
ax.set_xlabel("$N$")
ax.set_ylabel("$N_w$")
plt.show()
