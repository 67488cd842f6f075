"""The kernel against the independent pure-Python reference in ``reference.py``.

Two comparisons:

* free running, 10^4 collisions, on systems whose dynamics does not amplify round-off
  (elastic gas; the flocculent regime nu > mu): same pairs, times within 1e-9 relative;
* lock-step, 5000 collisions, on random systems in every regime: before each collision
  the reference is loaded with the kernel's state and must predict the same next pair, at
  the same time, with the same outcome. This is needed because in the gaseous regime
  (mu > nu) the dynamics is chaotic: two correct implementations that round differently
  drift apart exponentially (measured: 1e-16 to 1e-4 relative in 450 collisions at N=11,
  mu=0.49, nu=0.33), so free-running agreement over 10^4 collisions cannot exist there.
"""

import numpy as np
import pytest

from grainpipe import Params, Simulation, initial_state
from grainpipe import _kernel as K
from grainpipe.reference import ReferenceSimulation


def _random_params(rng, regime, t_c=0.0, tc_rule="elastic"):
    N = int(rng.integers(2, 13))
    if regime == "elastic":
        mu = nu = 1.0
        g = 0.0
    elif regime == "flocculent":
        mu = rng.uniform(0.3, 0.6)
        nu = rng.uniform(mu + 0.25, 0.97)
        g = rng.uniform(0.001, 0.1)
    else:
        mu = rng.uniform(0.2, 1.0)
        nu = rng.uniform(0.2, 1.0)
        g = rng.uniform(0.0, 0.1)
    L = rng.uniform(0.5, 3.0)
    d = rng.uniform(0.0, 0.5 * L / N) if rng.random() < 0.5 else 0.0
    velocities = ["uniform:0,1", "normal:0,1", "uniform:-1,1"][int(rng.integers(3))]
    return Params(N=N, mu=mu, nu=nu, L=L, g=g, d=d, seed=int(rng.integers(10**6)),
                  positions="random", velocities=velocities, t_c=t_c, tc_rule=tc_rule)


@pytest.mark.filterwarnings("ignore:nu=1")
@pytest.mark.parametrize("regime,seed", [("elastic", s) for s in range(3)]
                         + [("flocculent", s) for s in range(6)])
def test_free_running_event_sequence(regime, seed):
    p = _random_params(np.random.default_rng(1000 + seed), regime)
    x, v = initial_state(p)
    ref = ReferenceSimulation(x, v, p.L, p.g, p.mu, p.nu, p.d, t_c=p.t_c_abs)
    n = 10_000
    expected = ref.run_events(n)
    log = Simulation(p).record_events(n)
    assert len(log) == len(expected) == n
    np.testing.assert_array_equal(log.pair, [e[1] for e in expected])
    np.testing.assert_allclose(log.time, [e[0] for e in expected], rtol=1e-9, atol=0)
    np.testing.assert_allclose(log.v_upper, [e[2] for e in expected], rtol=1e-7, atol=1e-12)


def _near(got: float, want: float, rel: float, abs_: float) -> bool:
    """``got == pytest.approx(want, rel=rel, abs=abs_)``, without its cost per call (half
    of a lock-step test's time went to the comparisons)."""
    return abs(got - want) <= max(rel * abs(want), abs_)


@pytest.mark.parametrize("seed,t_c,rule", [(s, 0.0, "elastic") for s in range(8)]
                         + [(s, 0.05, r) for s in (8, 10, 12) for r in ("elastic", "mu")])
def test_lockstep_event_sequence(seed, t_c, rule):
    # t_c = 0.05 natural time units regularises a large share of the collisions (counted
    # below), so both TC rules are checked collision by collision
    p = _random_params(np.random.default_rng(seed), "any", t_c, rule)
    sim = Simulation(p, collapse_block=10**9)
    n = 5_000 if p.N > 3 and t_c == 0 else 3_000
    elastic = 0
    for i in range(n):
        x = sim.unwrapped_positions
        v = sim.velocities
        epoch = float(sim.fs[K.F_EPOCH_HI] + sim.fs[K.F_EPOCH_LO])
        ref = ReferenceSimulation(x, v, p.L, p.g, p.mu, p.nu, p.d, t=sim.time,
                                  t_c=p.t_c_abs, tc_rule=p.tc_rule, tlast=sim.tlast + epoch)
        expected = ref.next_event()
        got = sim.record_events(1)
        if expected is None:  # nothing will ever collide again (e.g. g=0, all separating)
            assert len(got) == 0
            break
        t, j, va, vb = expected
        assert got.pair[0] == j, f"collision {i}: pair {got.pair[0]} != reference {j}"
        assert _near(got.time[0], t, 1e-9, 1e-300), (i, got.time[0], t)
        assert _near(got.v_upper[0], va, 1e-9, 1e-12), (i, got.v_upper[0], va)
        assert _near(got.v_lower[0], vb, 1e-9, 1e-12), (i, got.v_lower[0], vb)
        a = (j + 1) % p.N
        v_now = sim.velocities
        for k in (a, j):  # (numpy's assert_allclose rule)
            assert abs(v_now[k] - ref.v[k]) <= 1e-12 + 1e-9 * abs(ref.v[k]), (i, k)
        elastic += ref.elastic
    assert sim.elastic_events == elastic
    if t_c > 0:
        assert elastic > 0.01 * sim.events  # the TC branch was exercised
