# %% [markdown]
# # The atlas from Python: a ladder, its judgement, a report
#
# `grainpipe atlas` asks, point by point, for the *asymptotic* value of the flow rate `F`
# and of the grains per wave `N_w`: the value that no longer moves when the system grows.
# At each site `(mu, nu)` it runs a *ladder*: `N` doubles at fixed density from a first
# `N0`, every level steady by the drift test (docs: measurement), until two successive
# levels agree within their errors and `N >= 10 N_w`, or until the next `N` would exceed
# `N_max` (then `N_w` is a lower bound, never a value). Each level is a resumable point
# in a store on disk, so a rerun of the same call computes nothing again.
#
# This tutorial runs a small atlas mode of its own: two sites on the cut `nu -> 1` at
# `mu = 0.3`, then reads the report. The project's full atlas is the same call with
# `MODES["full"]` (hours; `grainpipe atlas --full`, docs: the atlas).

# %%
import json
import os
import tempfile
from itertools import pairwise
from pathlib import Path

import matplotlib.pyplot as plt

from grainpipe.atlas import AtlasMode, run_atlas
from grainpipe.atlas import analysis as A
from grainpipe.atlas.ladder import run_asymptotic
from grainpipe.atlas.modes import RHO, G

QUICK = os.environ.get("GRAINPIPE_TUTORIAL_QUICK") == "1"
N_MAX = 1000 if QUICK else 4000

# %% [markdown]
# ## One ladder
# `run_asymptotic` is the ladder itself: the sites, a store, the first `N` and `N_max`,
# and each level's measurement (a window of `t_run` time units, at most `t_therm_max`
# spent finding the steady state). `warm=True` starts each doubling from two copies of the
# previous level's steady state, end to end, instead of the paper's start.

# %%
store = Path(tempfile.mkdtemp())  # a folder of your own for a run you keep
ladder = run_asymptotic([(0.3, 0.9)], store / "one", N0=250, N_max=N_MAX, t_run=500.0,
                        t_therm_max=2e4, target_rel_err=None, warm=True, workers=1)
site = ladder[(0.3, 0.9)]
for r in site["levels"]:
    print(f"N = {r['grains']:5d}: F = {r['flow_rate']:.3f} ± {r['flow_rate_err']:.3f}, "
          f"N_w = {r['grains_per_wave']:.1f} ± {r['grains_per_wave_err']:.1f}, "
          f"steady {r['steady']}")
print("asymptotic" if site["converged"] else f"not asymptotic: {site['reason']}")

# %% [markdown]
# The rule the ladder applies between two successive levels, `A.asymptotic(previous,
# last)`, says why it went on at each doubling and why it stopped where it did (a small
# system first fails `N >= 10 N_w`; then the levels' values must agree):

# %%
levels = site["levels"]
for prev, cur in pairwise(levels):
    ok, why = A.asymptotic(prev, cur, rho=RHO, g=G)
    print(f"{prev['grains']} -> {cur['grains']}: {'passes' if ok else 'fails: ' + why}")

# %%
fig, axes = plt.subplots(1, 2, figsize=(7, 2.6))
Ns = [r["grains"] for r in levels]
axes[0].errorbar(Ns, [r["flow_rate"] for r in levels],
                 [r["flow_rate_err"] for r in levels], marker="o", capsize=2)
axes[1].errorbar(Ns, [r["grains_per_wave"] for r in levels],
                 [r["grains_per_wave_err"] for r in levels], marker="o", capsize=2)
for ax, label in zip(axes, ("flow rate F", "grains per wave N_w"), strict=True):
    ax.set_xscale("log")
    ax.set_xticks(Ns, [str(n) for n in Ns])
    ax.minorticks_off()
    ax.set_xlabel("N")
    ax.set_ylabel(label)
fig.suptitle("(0.3, 0.9): the ladder")
fig.tight_layout()
plt.show()

# %% [markdown]
# ## A mode, and its report
# `AtlasMode` holds every size of an atlas run; `MODES["quick"]` and `MODES["full"]` are
# the command line's. This one has a single cut of two sites and none of the other
# parts' points (no transition cut, no regularisation study, no warm check), so that it
# runs in a minute. `run_atlas` computes the parts asked for, reports the others from
# what is stored, and writes the figures, `atlas.json` and `ATLAS.md`.

# %%
mode = AtlasMode("tutorial", cuts={"nu_to_1": (0.3, (0.85, 0.9))}, N0=250, N_max=N_MAX,
                 t_run=500.0, t_therm_max=2e4, cut_regularisation=(), transition_mus=(),
                 regularisation_points=(), map_grid=(), warm_check=())
written = run_atlas(store / "report", mode, parts=("cuts",), workers=1, log=print)
print(written["json"], written["report"])

# %% [markdown]
# `atlas.json` has each cut point as the schema fixes it (`N`, `converged`,
# `grains_per_wave` and its error, a lower bound where not converged, `flow_rate`,
# `t_therm`), with every level of its ladder under `levels`:

# %%
data = json.loads((store / "report" / "atlas.json").read_text())
for p in data["cuts"][0]["points"]:
    bound = "" if p["converged"] else ">= "
    print(f"({p['mu']}, {p['nu']}): N = {p['N']}, N_w {bound}{p['grains_per_wave']:.1f}, "
          f"F = {p['flow_rate']:.3f}, levels at N = {[lv['N'] for lv in p['levels']]}")

# %% [markdown]
# Run again, the same call reads every point from the store and computes nothing (a
# long run interrupted resumes the same way; a point in flight from its checkpoint):

# %%
tally = {}
again = run_asymptotic([(0.3, 0.9)], store / "one", N0=250, N_max=N_MAX, t_run=500.0,
                       t_therm_max=2e4, target_rel_err=None, warm=True, workers=1,
                       tally=tally)
print(tally.get("computed", 0), "computed,", tally.get("stored", 0), "read from the store")
print(again[(0.3, 0.9)]["levels"][-1]["flow_rate"] == levels[-1]["flow_rate"])

# %% [markdown]
# The report's first lines (`ATLAS.md`; `REPORT.html` is the same with the figures):

# %%
print("\n".join((store / "report" / "ATLAS.md").read_text().splitlines()[:14]))
