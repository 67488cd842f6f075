# %% [markdown]
# # Recordings
#
# `grainpipe run --record out.nc` (or `run_experiment(..., record=...)`) streams snapshots
# of every grain into a netCDF file that plain `xarray` reads: positions, velocities, the
# side of each grain's last collision, and per-sample series, with every parameter in the
# attributes. Here we record a short run and make our own figure from the file alone.

# %%
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr

from grainpipe import Params
from grainpipe.experiment import run_experiment

QUICK = os.environ.get("GRAINPIPE_TUTORIAL_QUICK") == "1"
path = Path(tempfile.mkdtemp()) / "out.nc"
run_experiment(Params(N=200, mu=0.3, nu=0.85, rho=100.0, seed=1), 500.0,
               50.0 if QUICK else 200.0, sample_dt=0.25, record=str(path), waves=False)

# %% [markdown]
# ## Plain xarray

# %%
ds = xr.open_dataset(path)
print({k: ds.attrs[k] for k in ("grains", "mu", "nu", "density", "t_c", "complete")})
ds

# %% [markdown]
# ## A figure of our own: the local density in space and time
# Grains per cell of 0.1 length units at every snapshot, from the positions alone.

# %%
L = float(ds.attrs["length"])
edges = np.linspace(0.0, L, 21)
counts = np.stack([np.histogram(x, bins=edges)[0] for x in ds["position"].values])
fig, ax = plt.subplots(figsize=(6, 3))
im = ax.pcolormesh(ds["time"].values, 0.5 * (edges[1:] + edges[:-1]), counts.T,
                   shading="auto", cmap="magma")
fig.colorbar(im, ax=ax, label="grains per cell")
ax.set_xlabel("$t$")
ax.set_ylabel("$x$")
plt.show()

# %%
ds.close()
