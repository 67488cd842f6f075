# %% [markdown]
# # A sweep over the (mu, nu) plane
#
# `grainpipe.sweep.run_sweep` measures every point of a grid (in parallel, resumable:
# every finished point is stored at once) and returns an `xarray.Dataset` with dimensions
# `(mu, nu, seed)`, every observable with its error bar. The same as
# `grainpipe sweep --mu ... --nu ... --out sweep.nc` on the command line.

# %%
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from grainpipe.sweep import SweepSpec, run_sweep

QUICK = os.environ.get("GRAINPIPE_TUTORIAL_QUICK") == "1"
grid = (0.2, 0.5, 0.8) if QUICK else (0.2, 0.35, 0.5, 0.65, 0.8)
spec = SweepSpec(mu=grid, nu=grid, N=200, t_run=200.0 if QUICK else 500.0)
out = Path(tempfile.mkdtemp()) / "sweep.nc"
ds = run_sweep(spec, out, workers=2, progress=False)
ds

# %% [markdown]
# ## Reading it with xarray
# One seed per point here; select it away and look at the flow rate and `N_w`.

# %%
q = ds["flow_rate"].isel(seed=0)
print(q.to_pandas().round(2))
print("steady everywhere:", bool(ds["steady"].all()))

# %% [markdown]
# ## A map like the paper's Fig. 3
# Waves form above the diagonal `nu > mu` (the flocculent regime), none below.

# %%
from grainpipe.figures import plot_map

fig, axes = plt.subplots(1, 2, figsize=(8, 3.2))
plot_map(ds.isel(seed=0), "flow_rate", ax=axes[0], label="flow rate")
nw = ds["grains_per_wave"].isel(seed=0)
plot_map(ds.isel(seed=0).assign(log_nw=np.log10(nw.where(np.isfinite(nw)))), "log_nw",
         ax=axes[1], label="log10 N_w")
plt.show()
