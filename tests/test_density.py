"""The density-field order parameter on configurations where its value is known."""

import math

import numpy as np
import pytest

from grainpipe import ParameterError, Params, Simulation
from grainpipe.density import DensityField, fano_factor, structure_factor


def test_uniform_random_points_have_fano_one_and_flat_structure():
    rng = np.random.default_rng(1)
    N, L, M = 20_000, 200.0, 100
    X = rng.uniform(0, L, size=(400, N))
    f = fano_factor(X, L, M)
    # multinomial counts: E[var / mean] = 1 - 1/M exactly
    assert f.mean() == pytest.approx(1 - 1 / M, abs=4 * f.std() / np.sqrt(f.size))
    s = structure_factor(X[:100], L, 4)
    assert s.mean(axis=0) == pytest.approx(np.ones(4), abs=0.25)


@pytest.mark.parametrize("c,K", [(10, 8), (37, 5)])
def test_a_periodic_array_of_clusters_has_the_known_fano(c, K):
    # K point clusters of c grains, spacing s = L / K, windows of s / 2 tiling the pipe,
    # each cluster inside one window: counts alternate c, 0 -> mean c/2, var c^2/4,
    # F = c / 2; a window of the whole spacing (M = K) holds one cluster: F = 0
    L = 10.0
    s = L / K
    centres = s * (np.arange(K) + 0.25)
    x = np.repeat(centres, c) + 1e-9 * np.tile(np.arange(c), K)
    assert fano_factor(x, L, 2 * K) == pytest.approx(c / 2)
    assert fano_factor(x, L, K) == pytest.approx(0.0, abs=1e-12)
    # clusters are coherent at k = 2 pi K / L: S = N there
    S = structure_factor(x, L, K)
    assert S[K - 1] == pytest.approx(c * K, rel=1e-6)


def test_fano_factor_counts_each_row_as_a_histogram_does():
    # grains at the window edges and at x just below L (the last window) included
    rng = np.random.default_rng(3)
    L, M = 7.0, 9
    X = rng.uniform(0, L, (5, 300))
    X[:, :3] = [0.0, L / M * 4, np.nextafter(L, 0)]
    for row, f in zip(X, fano_factor(X, L, M), strict=True):
        counts = np.histogram(row, bins=M, range=(0, L))[0].astype(float)
        assert counts.sum() == row.size
        assert f == counts.var() / counts.mean()
        assert fano_factor(row, L, M) == f


def test_a_lattice_is_more_regular_than_random():
    x = (np.arange(1000) + 0.5) * 0.01
    assert fano_factor(x, 10.0, 10) == 0.0


def test_density_field_separates_a_gas_from_waves():
    gas = Simulation(Params(N=1000, mu=0.8, nu=0.3, rho=100.0)).run(500.0)
    waves = Simulation(Params(N=1000, mu=0.3, nu=0.85, rho=100.0)).run(500.0)
    fg = DensityField().compute(gas, 300.0)
    fw = DensityField().compute(waves, 300.0)
    assert fg.windows == fw.windows == 5
    # the gas is more regular than random (measured F ~ 0.13), the waves' pipe less
    # (F ~ 1.8 with windows of 200 grains, ~ 4.5 waves each)
    assert fg.fano < 0.5 < 1.2 < fw.fano
    assert fg.fano_err > 0 and fw.fano_series.size == 300
    assert fw.structure.shape == (8,) and fw.structure_low_k > fg.structure_low_k
    with pytest.raises(ParameterError, match="compute"):
        _ = DensityField().fano
    with pytest.raises(ParameterError, match="window_grains"):
        DensityField(window_grains=0)


def test_density_field_fed_in_chunks_is_the_field_fed_at_once_and_joins_only_when_read(
        monkeypatch):
    import types

    from grainpipe import density as D
    from grainpipe.simulation import Samples

    class Chunk:
        def __init__(self, x):
            self.positions = x

        def __len__(self):
            return len(self.positions)

        def snapshot_rows(self, stride, fed):  # a snapshot at every sample
            return Samples.snapshot_rows(self, stride, fed)

        snapshot_every, snapshot_offset = 1, 0

    rng = np.random.default_rng(3)
    x = rng.uniform(0, 2.0, size=(60, 500))
    sim = types.SimpleNamespace(params=types.SimpleNamespace(N=500, L=2.0))
    whole, parts = DensityField(window_grains=50), DensityField(window_grains=50)
    whole.start(sim, 1.0, stride=3)
    whole.feed(Chunk(x))
    parts.start(sim, 1.0, stride=3)
    joins = []
    real = D.np.concatenate
    monkeypatch.setattr(D.np, "concatenate", lambda *a, **k: joins.append(1) or real(*a, **k))
    for i in range(0, 60, 7):
        before = len(joins)
        parts.feed(Chunk(x[i:i + 7]))
        assert len(joins) == before  # feeding never joins the parts (it did at every chunk)
        if i == 28:  # reading between feeds, then feeding on
            assert parts.fano_series.size == len(range(0, 35, 3))
    assert np.array_equal(parts.fano_series, whole.fano_series)
    assert np.array_equal(parts.structure, whole.structure)
    assert parts.fano == whole.fano and parts.fano_err == whole.fano_err


@pytest.mark.parametrize("N,L", [(400, 4.0), (5000, 50.0)])
def test_structure_factor_by_powers_of_the_first_mode_is_the_direct_sum(N, L):
    rng = np.random.default_rng(N)
    gas = rng.uniform(0, L, (6, N))
    clusters = (np.floor(rng.uniform(0, 7, (6, N))) * L / 7 + rng.normal(0, 1e-3 * L, (6, N))) % L
    for x in (gas, clusters):
        direct = np.empty((len(x), 8))
        for n in range(1, 9):
            k = 2 * np.pi * n / L
            direct[:, n - 1] = (np.cos(k * x).sum(1) ** 2 + np.sin(k * x).sum(1) ** 2) / N
        np.testing.assert_allclose(structure_factor(x, L, 8), direct, rtol=1e-12, atol=1e-13)
        assert structure_factor(x[0], L, 8).shape == (8,)


def _sequential(X, L, modes):
    """The structure factor one grain at a time (the kernel's sums in label order)."""
    m, n_grains = X.shape
    s = np.empty((m, modes))
    k1 = 2.0 * math.pi / L
    for r in range(m):
        re = np.zeros(modes)
        im = np.zeros(modes)
        for j in range(n_grains):
            c, sn = math.cos(k1 * X[r, j]), math.sin(k1 * X[r, j])
            zr, zi = c, sn
            re[0] += zr
            im[0] += zi
            for n in range(1, modes):
                zr, zi = zr * c - zi * sn, zr * sn + zi * c
                re[n] += zr
                im[n] += zi
        for n in range(modes):
            s[r, n] = (re[n] * re[n] + im[n] * im[n]) / n_grains
    return s


def test_structure_factor_two_grains_at_a_time_is_bitwise_the_sequential_sum():
    # the kernel interleaves two grains' chains of products; every sum must still add
    # the grains one after another in label order (odd N: the last grain alone)
    from numba import njit

    sequential = njit(_sequential)
    for N in (401, 400, 1):
        x = np.random.default_rng(N).uniform(0, 3.0, (3, N))
        assert np.array_equal(structure_factor(x, 3.0, 8), sequential(x, 3.0, 8)), N
