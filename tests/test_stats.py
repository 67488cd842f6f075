"""Error bars of correlated series and MSER truncation."""

import numpy as np
import pytest
from scipy.signal import lfilter

from grainpipe import ParameterError
from grainpipe.stats import BlockedSeries, autocorrelation, integrated_time, mean_with_error, mser


def ar1(phi, n, rng):
    """x_t = phi x_{t-1} + e_t, started in its stationary distribution."""
    e = rng.normal(size=n)
    e[0] /= np.sqrt(1 - phi**2)
    return lfilter([1.0], [1.0, -phi], e)


def true_error(phi, n):
    # Var(x) = 1/(1-phi^2); variance of the mean ~ Var(x) (1+phi)/(1-phi) / n
    return np.sqrt((1 + phi) / (1 - phi) / (1 - phi**2) / n)


@pytest.mark.parametrize("phi", [0.0, 0.5, 0.9, 0.98])
def test_error_is_calibrated_on_ar1(phi):
    rng = np.random.default_rng(42)
    n = 100_000
    errs = [mean_with_error(ar1(phi, n, rng)).err for _ in range(20)]
    assert np.median(errs) == pytest.approx(true_error(phi, n), rel=0.3)
    # and the naive error would be far off for correlated data
    if phi >= 0.9:
        assert np.std(ar1(phi, n, rng)) / np.sqrt(n) < 0.5 * true_error(phi, n)


def test_blocked_series_keeps_the_error():
    rng = np.random.default_rng(3)
    phi, n = 0.9, 200_000
    x = ar1(phi, n, rng)
    b = BlockedSeries(capacity=2048)
    for i in range(0, n, 9999):
        b.extend(x[i:i + 9999])
    assert b.block > 1 and b.values.size < 2048
    assert b.estimate().err == pytest.approx(true_error(phi, n), rel=0.3)
    k, blk = b.values.size, b.block
    np.testing.assert_allclose(b.values, x[:k * blk].reshape(k, blk).mean(axis=1))


def test_autocorrelation_of_ar1_decays_geometrically():
    rho = autocorrelation(ar1(0.8, 200_000, np.random.default_rng(1)))
    np.testing.assert_allclose(rho[:5], 0.8 ** np.arange(5), atol=0.01)
    tau, M = integrated_time(ar1(0.8, 200_000, np.random.default_rng(2)))
    assert tau == pytest.approx(0.5 * 1.8 / 0.2, rel=0.1) and M > 5


def test_reliability_flag_and_bad_input():
    short = ar1(0.99, 1000, np.random.default_rng(0))
    assert not mean_with_error(short).reliable
    assert mean_with_error(np.random.default_rng(0).normal(size=1000)).reliable
    with pytest.raises(ParameterError, match="at least 2"):
        mean_with_error([1.0])
    with pytest.raises(ParameterError, match="non-finite"):
        mean_with_error([1.0, np.nan])


def test_mser_finds_the_end_of_a_transient():
    rng = np.random.default_rng(5)
    t = np.arange(20_000)
    x = 5 * np.exp(-t / 500) + rng.normal(size=t.size)
    d = mser(x)
    assert 1000 < d < 5000  # the transient has decayed below the noise by ~2000
    stationary = rng.normal(size=20_000)
    assert mser(stationary) < 2000


def _blocked_reference(chunks, capacity):
    """BlockedSeries as it was written first (the whole buffer joined at every call)."""
    points, block, pend, pend_n = np.zeros(0), 1, 0.0, 0
    for values in chunks:
        values = np.asarray(values, dtype=float).ravel()
        head = min(block - pend_n, values.size)
        pend += float(np.sum(values[:head]))
        pend_n += head
        if pend_n < block:
            continue
        rest = values[head:]
        nb = rest.size // block
        blocks = rest[: nb * block].reshape(nb, block).mean(axis=1)
        points = np.concatenate((points, [pend / block], blocks))
        tail = rest[nb * block:]
        pend, pend_n = float(np.sum(tail)), tail.size
        while points.size >= capacity:
            m = points.size // 2 * 2
            if m < points.size:
                pend += points[-1] * block
                pend_n += block
            points = 0.5 * (points[0:m:2] + points[1:m:2])
            block *= 2
    return points, block, pend, pend_n


@pytest.mark.parametrize("capacity,sizes", [(8, (1, 2, 3)), (64, (1, 7, 50)),
                                            (1024, (1, 2, 5000))])
def test_blocked_series_is_bitwise_the_series_joined_at_every_call(capacity, sizes):
    rng = np.random.default_rng(capacity)
    # signed zeros too (a flux of no crossings is -0.0): a block's mean turns them to 0.0
    chunks = [rng.normal(size=rng.choice(sizes)) * rng.choice([1.0, 0.0, -0.0])
              for _ in range(600)]
    b = BlockedSeries(capacity=capacity)
    for i, c in enumerate(chunks):
        b.extend(c)
        if i % 23 == 0:  # reading in between changes nothing, and agrees there too
            early = _blocked_reference(chunks[:i + 1], capacity)[0]
            assert np.array_equal(b.values.view(np.int64), early.view(np.int64))
    points, block, pend, pend_n = _blocked_reference(chunks, capacity)
    assert b.block == block > 1
    assert np.array_equal(b.values.view(np.int64), points.view(np.int64))
    assert (b._pending_sum, b._pending_n) == (pend, pend_n)
    assert b.n_raw == sum(c.size for c in chunks)
