# %% [markdown]
# # The slow corner falls freely
#
# In this model the wall dissipates only at collisions. Where `mu` is small and `nu`
# larger (the paper's "slow corner", where Fig. 3 has its highest flow rates) the flow
# organises itself into a few *shocks*: thin zones where grains arriving from above are
# stopped by a cascade of inelastic collisions, and from which grains leave at rest to
# fall freely to the next shock below. With a single shock per system every grain falls
# from rest through the whole pipe, so the mean velocity is that of a free fall over the
# length `L`: `<v> = -sqrt(g L / 2)`, and the flow rate `sqrt(g rho N / 2)` grows as
# `N^(1/2)`, without limit (docs: the atlas, "The slow corner falls freely").
#
# `grainpipe.freefall` measures it: the free-fall ratio `R = -<v> / sqrt(g L / 2)` (1 for
# one shock, `1 / sqrt(k)` for `k` equally spaced ones, small for a gas), and
# `FreeFall`, which finds the shocks from the grains' *release points* `x + v^2 / 2g`
# (where a grain falling freely since then started at rest).

# %%
import os

import matplotlib.pyplot as plt

from grainpipe import Params, Simulation
from grainpipe.freefall import FreeFall, free_fall_ratio

QUICK = os.environ.get("GRAINPIPE_TUTORIAL_QUICK") == "1"
T = 15000.0 if QUICK else 30000.0

# %% [markdown]
# ## One shock
# (0.1, 0.5), 500 grains at density 100, from the paper's start: after its coarsening
# (a few thousand time units here) the flow falls through one shock.

# %%
p = Params(N=500, mu=0.1, nu=0.5, rho=100.0, seed=4)
sim = Simulation(p).run(T)
s = sim.sample(2.5, 400)
R = free_fall_ratio(s.momentum.mean() / p.N, p.L, p.g)
ff = FreeFall().compute(*sim.state, p.L, p.g)
print(f"R = {R:.3f} over the last 1000 time units; shocks: {ff.shocks} at x = "
      f"{ff.positions.round(2)}; predicted R from their spacing {ff.predicted_ratio:.3f}")

# %%
ax = ff.plot()
ax.set_title("every grain on the free fall from the shock (red)")
plt.show()

# %% [markdown]
# ## A gas, and a flow with many shocks
# Below the diagonal, (0.8, 0.3), the grains do not fall freely: no shock, `R` small.
# At the paper's Fig. 2 point (0.3, 0.85) the release points gather near many waves,
# but not into sharp shocks: how many `FreeFall` finds depends on its `min_gap`, and so
# does the `R` their spacing predicts (last lines). Only the one-shock state is a free
# fall without a threshold (docs/atlas.md, "Are the other waves free-fall shocks too?").

# %%
for mu, nu in ((0.8, 0.3), (0.3, 0.85)):
    q = Params(N=500, mu=mu, nu=nu, rho=100.0, seed=4)
    other = Simulation(q).run(5000.0)
    s = other.sample(2.5, 400)
    f = FreeFall().compute(*other.state, q.L, q.g)
    print(f"({mu}, {nu}): R = {free_fall_ratio(s.momentum.mean() / q.N, q.L, q.g):.3f}, "
          f"shocks {f.shocks}, release points cover {f.covered:.2f} of the pipe, "
          f"predicted R {f.predicted_ratio:.3f}")
    if mu < nu:
        for gap in (0.002, 0.01, 0.05):
            f = FreeFall(min_gap=gap).compute(*other.state, q.L, q.g)
            print(f"    min_gap {gap} L: {f.shocks} shocks, predicted R "
                  f"{f.predicted_ratio:.3f}")

# %% [markdown]
# ## At large N
# Whether one shock lasts in longer pipes depends on how its inelastic collapse is
# treated: the TC model breaks it into a lattice of shocks whose flow rate is set by
# `t_c`, while McNamara's law (`mu_law="mcnamara:mu,V0"`, `t_c=0`), where it prevents
# the collapse, keeps one shock to N = 262144 (`validation/free_fall.py`,
# docs/atlas.md, "At large N the answer is the regularisation's").
