"""Samplers: they never perturb the dynamics, and their fast counts are exact."""

import numpy as np
import pytest

from grainpipe import Params, Simulation

P = Params(N=100, mu=0.3, nu=0.85, seed=1, t_c=1e-9)


def test_sampled_and_unsampled_runs_have_identical_events():
    a, b = Simulation(P), Simulation(P)
    a.run(50.0)
    b.run(50.0)
    hist = np.zeros((3, 50), dtype=np.int64)
    s = a.sample(0.1, 5000, window=(0.3, 0.2), snapshots=True, histogram=hist,
                 histogram_range=(-0.3, 0.1))
    b.run(a.time)
    assert a.events == b.events and a.time == b.time
    la, lb = a.record_events(20_000), b.record_events(20_000)
    np.testing.assert_array_equal(la.time, lb.time)
    np.testing.assert_array_equal(la.pair, lb.pair)
    assert len(s) == 5000 and hist[0].sum() == 5000 * P.N


def test_sample_times_are_exact_and_independent_of_chunking():
    a, b = Simulation(P), Simulation(P)
    sa = a.sample(0.25, 1000)
    sb = b.sample(0.25, 1000, chunk=7)
    np.testing.assert_array_equal(sa.time, 0.25 * np.arange(1, 1001))
    np.testing.assert_array_equal(sa.momentum, sb.momentum)
    np.testing.assert_array_equal(sa.window_count, sb.window_count)


@pytest.mark.parametrize("window", [(0.0, 0.1), (0.95, 0.1), (0.5, 1.0), (0.123, 0.37)])
def test_window_counts_equal_brute_force(window):
    sim = Simulation(P).run(20.0)
    s = sim.sample(0.05, 3000, window=window, snapshots=True)
    lo, length = window
    rel = (s.positions - lo) % P.L
    brute = np.sum(rel < length, axis=1)
    np.testing.assert_array_equal(s.window_count, brute)
    assert sim.window_count(*window) == brute[-1]


def test_momentum_and_energy_series_equal_the_snapshots():
    sim = Simulation(P).run(20.0)
    s = sim.sample(0.1, 2000, snapshots=True)
    np.testing.assert_allclose(s.momentum, s.velocities.sum(axis=1), rtol=1e-10,
                               atol=1e-12)
    np.testing.assert_allclose(s.sum_v2, (s.velocities**2).sum(axis=1), rtol=1e-10)
    assert s.side.dtype == np.int8 and set(np.unique(s.side)) <= {-1, 0, 1}


def test_crossing_count_equals_brute_force_on_unwrapped_positions():
    sim = Simulation(P).run(10.0)
    for x0 in (0.0, 0.37):
        for _ in range(20):
            sim.advance(3.7)
            u = sim.unwrapped_positions
            assert sim.crossings(x0) == int(np.sum(np.floor((u - x0) / P.L)))


@pytest.mark.parametrize("window,x0", [((0.0, 0.1), 0.0), ((0.37, 0.2), 0.37),
                                       ((0.2, 0.1), 0.81), ((0.95, 0.1), 0.0)])
def test_sampled_crossings_equal_brute_force(window, x0):
    """In-loop crossings, whether the cross-section is the window's start (one shared
    search) or not."""
    sim = Simulation(P).run(10.0)
    for _ in range(5):
        s = sim.sample(0.37, 10, window=window, cross_section=x0)
        u = sim.unwrapped_positions
        assert s.crossings[-1] == int(np.sum(np.floor((u - x0) / P.L)))
        rel = (sim.positions - window[0]) % P.L
        assert s.window_count[-1] == int(np.sum(rel < window[1]))


def test_histogram_populations_add_up():
    sim = Simulation(P).run(20.0)
    hist = np.zeros((3, 40), dtype=np.int64)
    sim.sample(0.1, 1000, histogram=hist, histogram_range=(-0.2, 0.05))
    assert hist[0].sum() == 1000 * P.N
    assert hist[1].sum() + hist[2].sum() == hist[0].sum()  # every grain collided by now


def test_sampling_arguments_are_checked():
    from grainpipe import ParameterError

    sim = Simulation(P)
    with pytest.raises(ParameterError, match="dt must be > 0"):
        sim.sample(0.0, 10)
    with pytest.raises(ParameterError, match="window length"):
        sim.sample(0.1, 10, window=(0.0, 2.0))
    with pytest.raises(ParameterError, match="histogram"):
        sim.sample(0.1, 10, histogram=np.zeros(5, dtype=np.int64))


@pytest.mark.parametrize("N", [1, 2, 3, 4, 9, 40])
def test_hinted_search_equals_the_binary_search_for_every_hint(N):
    from grainpipe import _kernel as K
    rng = np.random.default_rng(N)
    x = np.sort(rng.choice([0.1, 0.2, 0.2, 0.5, 0.7, 0.9], N))  # ties: grains at one place
    v = np.zeros(N)
    tc = np.zeros(N)  # positions at t = 0 are x exactly
    zs = np.concatenate((x, x + 1e-12, [-1.0, 0.0, 0.3, 0.95, 2.0]))  # edges on grains
    hints = np.zeros(1, dtype=np.int64)
    for z in zs:
        want = K._below(z, 0.0, x, v, tc, 0.0, 0, 0.0, 0.0)
        assert want == np.sum(x < z)
        for h in range(N + 1):
            hints[0] = h
            assert K._below_near(z, 0.0, x, v, tc, 0.0, hints, 0, 0, 0.0, 0.0) == want
            assert hints[0] == want
