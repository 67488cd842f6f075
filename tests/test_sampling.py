"""Samplers: they never perturb the dynamics, and their fast counts are exact."""

import numpy as np
import pytest

from grainpipe import ParameterError, Params, Simulation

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


@pytest.mark.parametrize("every", [1, 2, 3, 10])
def test_snapshots_every_kth_sample_are_those_rows_of_every_sample(every):
    # a measurement window takes snapshots only at the samples its analyses use: the
    # rows must be exactly those of a sampling with every snapshot, the dynamics and the
    # other observations untouched, for any chunking and from a resumed origin
    ref = Simulation(P).run(20.0)
    full = ref.sample(0.1, 47, snapshots=True, chunk=5)
    for chunk in (None, 1, 4, 7, 47):
        sim = Simulation(P).run(20.0)
        t0 = sim.time
        parts = list(sim.iter_samples(0.1, 47, snapshots=True, snapshot_every=every,
                                      chunk=chunk))
        assert sim.events == ref.events
        s = type(full).concatenate(parts)
        np.testing.assert_array_equal(s.time, full.time)
        np.testing.assert_array_equal(s.events, full.events)
        for name in ("positions", "velocities", "side"):
            np.testing.assert_array_equal(getattr(s, name), getattr(full, name)[::every])
        # each chunk's rows, picked by a consumer of every 2 * every samples
        fed, picked_t, picked_x = 0, [], []
        for part in parts:
            samples, rows = part.snapshot_rows(2 * every, fed)
            fed += len(part)
            assert part.time[samples].size == part.positions[rows].shape[0]
            picked_t.append(part.time[samples])
            picked_x.append(part.positions[rows])
        np.testing.assert_array_equal(np.concatenate(picked_t), full.time[::2 * every])
        np.testing.assert_array_equal(np.concatenate(picked_x),
                                      full.positions[::2 * every])
        # going on from an origin inside the sampling: the same rows
        again = Simulation(P).run(20.0)
        head = next(again.iter_samples(0.1, 47, snapshots=True, snapshot_every=every,
                                       chunk=13))
        rest = list(again.iter_samples(0.1, 47, snapshots=True, snapshot_every=every,
                                       origin=(t0, 13)))
        np.testing.assert_array_equal(
            type(full).concatenate([head, *rest]).positions, full.positions[::every])
    odd = type(full)(*[getattr(full, f) for f in full.SERIES], snapshot_every=2)
    with pytest.raises(ParameterError, match="stride of 3 samples"):
        odd.snapshot_rows(3, 0)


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


def test_a_window_with_snapshots_at_its_analyses_samples_only_is_bitwise_the_full_one():
    from grainpipe.experiment import _measure_window

    class Bar:
        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def update(self, dt):
            pass

    class Sink:  # a recording's place: it forces a snapshot at every sample
        def __init__(self):
            self.every = set()

        def append(self, chunk):
            self.every.add(chunk.snapshot_every)

    p = Params(N=300, mu=0.3, nu=0.85, rho=100.0, seed=2)
    results = []
    for sink in (None, Sink()):
        sim = Simulation(p).run(300.0)
        m, w, extras = _measure_window(sim, 150.0, None, True, sink, Bar(), density=True)
        d = m.results() | w.results()
        for a in extras:
            d |= a.results()
        results.append((d, sim.events))
    assert sink.every == {1}
    (a, ea), (b, eb) = results
    assert ea == eb and a.keys() == b.keys()
    for k in a:
        assert a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]), k
    assert a["n_waves"] > 0 and a["fano"] > 0
