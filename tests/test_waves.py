"""Density waves: synthetic planted clusters, gases without waves, and the paper's claims."""

import math
import pickle

import numpy as np
import pytest

from grainpipe import ParameterError, Params, Simulation
from grainpipe._wave_kernel import clusters_batch, clusters_into, workspace_size
from grainpipe.waves import WaveAnalysis, WaveTracker, find_clusters

L, N = 1.0, 300


def planted(t, rng, K=3, size=15, v_wave=-0.02, flux=4.0, spacing=1e-4):
    """A snapshot with K dense clusters moving at v_wave, grains flowing through them
    (the lowest member label advances at ``flux`` grains per unit time), uniform random
    gas in between. Returns wrapped positions by label."""
    shift = int(flux * t)  # label turnover
    x = np.empty(N)
    per = N // K
    for k in range(K):
        lo = (k * per + shift) % N  # first label of cluster k
        c = k / K * L + v_wave * t  # bottom of cluster k (unwrapped)
        members = (lo + np.arange(size)) % N
        x[members] = c + spacing * np.arange(size)
        # gas grains up to the next cluster
        nxt = c + L / K
        gas = (lo + size + np.arange(per - size)) % N
        top = c + spacing * size
        x[gas] = np.sort(rng.uniform(top + 0.02, nxt - 0.02, gas.size))
    return x % L


def _tracker(**kw):
    # the defaults of WaveAnalysis in natural time units, for snapshots 0.1 apart
    return WaveTracker(N, L, 0.0, min_lifetime=kw.pop("min_lifetime", 10.0),
                       memory=kw.pop("memory", 0.5), **kw)


def test_planted_waves_are_recovered():
    rng = np.random.default_rng(0)
    tr = _tracker()
    times = np.arange(0.0, 60.0, 0.1)
    tr.update_many(times, np.array([planted(t, rng) for t in times]))
    waves = [r for r in tr.tracks() if r["is_wave"]]
    assert len(waves) == 3
    for w in waves:
        assert w["mean_size"] == pytest.approx(15, abs=1)
        assert w["velocity"] == pytest.approx(-0.02, rel=0.02)
        assert w["lifetime"] == pytest.approx(60.0 - 0.1, abs=0.2)
        assert w["turnover"] == pytest.approx(4.0 * 59.9, abs=2)


def test_compiled_and_reference_cluster_search_agree():
    rng = np.random.default_rng(1)
    X = np.array([planted(t, rng) for t in np.arange(0, 5, 0.5)])
    X[3] = np.sort(rng.uniform(0, L, N))  # plus a uniform gas
    # and real snapshots, where neighbouring clusters compete for the grains between them
    sim = Simulation(Params(N=N, rho=N / L, mu=0.55, nu=0.65, seed=2)).run(100.0)
    X = np.concatenate((X, sim.sample(0.5, 200, snapshots=True).positions))
    thr = 0.5 * L / N
    row, start, size, centre = clusters_batch(X, L, thr, 5, 0.0, 5)
    for r in range(X.shape[0]):
        s, n, c = find_clusters(X[r], L, thr, 5, 0.0, 5)
        np.testing.assert_array_equal(start[row == r], s)
        np.testing.assert_array_equal(size[row == r], n)
        np.testing.assert_allclose(centre[row == r], c)


def test_cluster_search_in_reused_work_arrays_matches_fresh_ones():
    # the tracker keeps one workspace across chunks of different sizes: left-overs of an
    # earlier call (here garbage) must not leak into the next one
    rng = np.random.default_rng(5)
    X = np.array([planted(t, rng) for t in np.arange(0, 8, 0.5)])
    thr = 0.5 * L / N
    need = workspace_size(X.shape[0], N, 5)
    work = (rng.uniform(-1, 1, need[0]), rng.integers(-9, 9, need[1]),
            rng.integers(0, 2, need[2]).astype(bool))
    for lo, hi in ((0, 1), (1, 9), (9, 16), (3, 4)):
        got = clusters_into(X[lo:hi], L, thr, 5, 0.0, 5, *work)
        for a, b in zip(got, clusters_batch(X[lo:hi], L, thr, 5, 0.0, 5), strict=True):
            np.testing.assert_array_equal(a, b)
    assert sum(g.size for g in got) > 0
    tr = _tracker()
    times = np.arange(0.0, 8.0, 0.5)
    for lo, hi in ((0, 1), (1, 9), (9, 16)):
        tr.update_many(times[lo:hi], X[lo:hi])
    ref = _tracker()
    ref.update_many(times, X)
    assert tr.tracks() == ref.tracks()
    copy = pickle.loads(pickle.dumps(tr))  # the scratch arrays stay behind
    assert copy._work is None and copy.tracks() == tr.tracks()


def test_uniform_random_gas_has_no_waves():
    rng = np.random.default_rng(2)
    tr = _tracker()
    times = np.arange(0.0, 300.0, 0.1)
    # independent snapshots: chance clusters never persist (measured: the longest chain
    # of chance links lives 4.3 time units here, against 10 required)
    tr.update_many(times, np.array([np.sort(rng.uniform(0, L, N)) for _ in times]))
    assert len(tr.tracks()) > 1000
    assert not any(r["is_wave"] for r in tr.tracks())
    assert max(r["lifetime"] for r in tr.tracks()) < 7.0
    # a gas drifting rigidly: clusters persist, but no grain flows through them
    base = np.sort(rng.uniform(0, L, N))
    tr2 = _tracker()
    times = np.arange(0.0, 100.0, 0.1)
    tr2.update_many(times, np.array([np.sort((base - 0.05 * t) % L) for t in times]))
    assert any(r["lifetime"] > 50 for r in tr2.tracks())
    assert not any(r["is_wave"] for r in tr2.tracks())


def test_no_persistent_waves_in_the_gaseous_regime():
    sim = Simulation(Params(N=200, rho=100, mu=0.8, nu=0.3, seed=1)).run(300.0)
    w = WaveAnalysis().compute(sim, 1000.0)
    assert w.n_waves == 0 and w.grains_per_wave == math.inf and w.regime == "gaseous"
    assert math.isnan(w.wave_velocity)
    assert len(w.table) > 50  # chance clusters were seen, and rejected


def _fed_alike(mu, nu, *analyses):
    """The wave analyses given, fed the same 1200 snapshots (N = 400, after 1000 time
    units); returns them."""
    sim = Simulation(Params(N=400, mu=mu, nu=nu, rho=100.0, seed=2)).run(1000.0)
    for w in analyses:
        w.start(sim)
    for chunk in sim.iter_samples(analyses[0]._dt, 1200, snapshots=True):
        for w in analyses:
            w.feed(chunk)
    return analyses


def _both_definitions(mu, nu):
    """The wave analysis with and without the cold-flow condition, fed the same snapshots."""
    return _fed_alike(mu, nu, WaveAnalysis(cold_level=None), WaveAnalysis())


@pytest.mark.parametrize("mu,nu,old_waves", [(0.2, 0.15, 1.0), (0.3, 0.2, 0.5)])
def test_the_traversed_clusters_of_a_gas_below_the_diagonal_are_not_waves(mu, nu,
                                                                          old_waves):
    # the same snapshots through both definitions: without the cold-flow condition the
    # detector counts such clusters as waves, present most of the time ("flocculent")
    from grainpipe.density import COLD_FLOCCULENT

    old, new = _both_definitions(mu, nu)
    assert old.n_waves > old_waves and old.regime == "flocculent" and old.table.is_wave.any()
    assert new.n_waves == 0 and new.regime == "gaseous" and not new.table.is_wave.any()
    assert new.cold_ratio > COLD_FLOCCULENT and math.isnan(old.cold_ratio)
    assert len(new.table) == len(old.table)  # the same tracks, judged otherwise


def test_the_cold_flow_condition_warns_where_it_is_not_established():
    from grainpipe.errors import GrainpipeWarning

    sim = Simulation(Params(N=100, mu=0.01, nu=0.005, rho=100.0, seed=1))
    with pytest.warns(GrainpipeWarning, match=r"ratio < 0.038\) is established for mu >= "
                                              r"0.02 only"):
        WaveAnalysis().start(sim)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        WaveAnalysis(cold_level=None).start(sim)  # the old definition: nothing to say
        WaveAnalysis().start(Simulation(Params(N=100, mu=0.3, nu=0.85, rho=100.0)))
        WaveAnalysis().start(Simulation(Params(N=100, mu=0.05, nu=0.5, rho=100.0)))
        WaveAnalysis().start(Simulation(Params(N=100, mu=0.05, nu=0.025, rho=100.0)))


def test_the_cold_level_follows_mu_where_the_gas_is_itself_cold():
    # at (0.05, 0.025) the gas's cold ratio (~0.14) is below the plane's 0.19: a fixed
    # level calls it flocculent and counts its traversed clusters as waves; the level of
    # its mu (1.3 mu = 0.065) does not
    from grainpipe.density import COLD_FLOCCULENT, cold_level, cold_regime

    assert [cold_level(m) for m in (0.9, 0.147, 0.1, 0.05, 0.02, 0.001)] == \
        [0.19, 0.19, 0.13, 0.065, 0.038, 0.038]
    assert cold_level(None) == cold_level(math.nan) == COLD_FLOCCULENT
    assert cold_regime(0.1, mu=0.05) == "gaseous" and cold_regime(0.1) == "flocculent"
    fixed, auto = _fed_alike(0.05, 0.025, WaveAnalysis(cold_level=COLD_FLOCCULENT),
                             WaveAnalysis())
    assert auto.level == 0.065 and fixed.level == COLD_FLOCCULENT
    assert auto.cold_ratio == fixed.cold_ratio
    assert auto.level < auto.cold_ratio < fixed.level
    assert fixed.regime == "flocculent" and fixed.n_waves > 0.5
    assert auto.regime == "gaseous" and auto.n_waves == 0
    assert auto.results()["cold_level"] == 0.065


def test_the_cold_flow_condition_keeps_the_waves_of_the_flocculent_regime():
    old, new = _both_definitions(0.3, 0.85)
    a, b = old.results(), new.results()
    assert b.pop("cold_ratio") < 0.15 and math.isnan(a.pop("cold_ratio"))
    assert b.pop("cold_level") == 0.19 and a.pop("cold_level") is None and a == b
    with pytest.raises(ParameterError, match="cold_level"):
        WaveAnalysis(cold_level=0)


def test_waves_in_the_flocculent_regime_and_their_table():
    sim = Simulation(Params(N=200, rho=100, mu=0.3, nu=0.85, seed=1)).run(300.0)
    w = WaveAnalysis().compute(sim, 1000.0)
    assert w.regime == "flocculent" and w.n_waves > 2
    assert 20 < w.grains_per_wave < 100
    assert w.grains_per_wave_err > 0
    # waves move down, slower than the grains (paper: each grain crosses the waves)
    v_av = sim.momentum / sim.N
    assert v_av < w.wave_velocity < 0
    waves = w.waves
    assert set(waves.columns) >= {"birth", "death", "mean_size", "velocity", "lifetime"}
    assert (waves["lifetime"] >= 10.0 - 1e-9).all()
    assert w.wave_count.shape == w.times.shape


def test_bad_parameters():
    with pytest.raises(ParameterError, match="gap_factor"):
        WaveTracker(10, 1.0, 0.0, min_lifetime=1.0, gap_factor=1.5)
    with pytest.raises(ParameterError, match="window"):
        WaveTracker(10, 1.0, 0.0, min_lifetime=1.0, window=4)
    with pytest.raises(ParameterError, match="compute"):
        _ = WaveAnalysis().n_waves


def _assert_linking_matches_the_reference(N, L, times, X, chunk, min_lifetime, memory,
                                          at_least):
    """The compiled linking, fed ``X`` in chunks of ``chunk``, against the Python
    reference fed one snapshot at a time: the same tracks."""
    from wave_reference import ReferenceLinker

    fast = WaveTracker(N, L, 0.0, min_lifetime=min_lifetime, memory=memory)
    for a in range(0, len(times), chunk):
        fast.update_many(times[a:a + chunk], X[a:a + chunk])
    ref = ReferenceLinker(N, L, memory)
    for t, x in zip(times, X, strict=True):
        ref.update(float(t), *find_clusters(x, L, fast.threshold, 5, 0.0, 5))
    got, want = fast.tracks(), ref.tracks()
    assert len(got) == len(want) > at_least
    for g, w in zip(got, want, strict=True):
        assert (g["birth"], g["death"], g["turnover"]) == (w.birth, w.last, w.turnover)
        assert g["mean_size"] == pytest.approx(w.size_sum / w.samples)
        life = w.last - w.birth
        if life > 0:
            assert g["velocity"] == pytest.approx(w.displacement / life)


@pytest.mark.parametrize("mu,nu", [(0.3, 0.85), (0.55, 0.65), (0.8, 0.3)])
def test_compiled_linking_equals_the_python_reference(mu, nu):
    sim = Simulation(Params(N=200, rho=100, mu=mu, nu=nu, seed=5, t_c=1e-9)).run(200.0)
    s = sim.sample(0.25, 2000, snapshots=True)
    _assert_linking_matches_the_reference(200, sim.params.L, s.time, s.positions, 333,
                                          10.0, 0.5, 50)  # chunks of odd size


@pytest.mark.parametrize("mu,nu,N", [(0.3, 0.85, 2000), (0.8, 0.3, 2000)])
def test_compiled_linking_equals_the_reference_with_many_clusters(mu, nu, N):
    """Hundreds of clusters and tracks a snapshot (the linking tries only the tracks
    whose range can reach a cluster), tracks that skip snapshots, chunks of odd size."""
    sim = Simulation(Params(N=N, rho=100, mu=mu, nu=nu, seed=2, t_c=1e-9)).run(100.0)
    s = sim.sample(0.25, 160, snapshots=True)
    keep = np.ones(160, dtype=bool)
    keep[50:53] = keep[120] = False  # gaps: tracks then predicted forward by their rate
    _assert_linking_matches_the_reference(N, sim.params.L, s.time[keep], s.positions[keep],
                                          37, 5.0, 1.0, 100)
