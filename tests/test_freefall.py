"""Free fall between shocks (grainpipe.freefall): the ratio's algebra on synthetic states
whose answer is known, and the slow corner's simulated state against a gas."""

import math

import numpy as np
import pytest

from grainpipe import ParameterError, Params, Simulation
from grainpipe.freefall import FreeFall, free_fall_ratio, release_points

G, L = 0.01, 10.0


def falling(shocks, n=20000, seed=0):
    """Grains cycling through shocks at ``shocks`` (sorted), each released at rest and
    falling freely to the next one below, sampled uniformly in time over a lap."""
    c = np.asarray(shocks, dtype=float)
    fall = np.diff(np.concatenate([[c[-1] - L], c]))  # fall[i]: from shock i down
    times = np.sqrt(2 * fall / G)
    phase = np.random.default_rng(seed).uniform(0, times.sum(), n)
    i = np.searchsorted(np.cumsum(times), phase, side="right")
    t = phase - np.concatenate([[0.0], np.cumsum(times)[:-1]])[i]
    return (c[i] - G * t * t / 2) % L, -G * t, fall


def test_one_shock_falls_at_the_free_fall_speed_of_the_whole_pipe():
    x, v, _ = falling([4.0])
    ff = FreeFall().compute(x, v, L, G)
    assert ff.shocks == 1 and ff.covered < 1e-3
    assert ff.positions[0] == pytest.approx(4.0, abs=1e-9)
    assert ff.fall_lengths == pytest.approx([L])
    assert ff.predicted_ratio == pytest.approx(1.0)
    assert ff.ratio == pytest.approx(1.0, abs=0.01)  # sampling error ~ 1 / sqrt(n)
    assert release_points(x, v, L, G) == pytest.approx(np.full(x.size, 4.0), abs=1e-9)
    unwrapped = FreeFall().compute(x + 3 * L, v, L, G)  # as Simulation.state gives them
    assert unwrapped.shocks == 1 and unwrapped.positions == pytest.approx(ff.positions)


@pytest.mark.parametrize("shocks", [[1.0, 6.0], [0.5, 2.0, 7.5], [1.0, 3.5, 6.0, 8.5]])
def test_the_ratio_of_k_shocks_is_one_over_the_sum_of_root_fall_lengths(shocks):
    x, v, fall = falling(shocks)
    ff = FreeFall().compute(x, v, L, G)
    assert ff.shocks == len(shocks)
    assert ff.positions == pytest.approx(shocks, abs=1e-9)
    assert ff.fall_lengths == pytest.approx(fall)
    expected = 1.0 / np.sqrt(fall / L).sum()
    assert ff.predicted_ratio == pytest.approx(expected)
    assert ff.ratio == pytest.approx(expected, rel=0.01)
    if len(shocks) == 4:  # equally spaced: 1 / sqrt(k)
        assert expected == pytest.approx(0.5)


def test_a_gas_has_no_shocks():
    rng = np.random.default_rng(3)
    x, v = np.sort(rng.uniform(0, L, 2000)), rng.normal(-0.05, 0.05, 2000)
    ff = FreeFall().compute(x, v, L, G)
    assert ff.shocks == 0 and ff.covered > 0.9
    assert math.isnan(ff.predicted_ratio) and ff.fall_lengths.size == 0


def test_bad_parameters_are_refused():
    for bad in (0.0, 0.5, -1.0):
        with pytest.raises(ParameterError, match="min_gap"):
            FreeFall(min_gap=bad)
    with pytest.raises(ParameterError, match="L and g"):
        free_fall_ratio(-1.0, L=0.0, g=G)
    with pytest.raises(RuntimeError, match="compute"):
        _ = FreeFall().shocks


def test_the_slow_corner_falls_freely_through_one_shock_and_a_gas_does_not():
    """(0.1, 0.5) from the paper's start: after its coarsening one shock, R = 1 within a
    few per cent, and the run's summary says so; (0.8, 0.3), below the diagonal: a gas,
    no shock, R far below 1."""
    from grainpipe.experiment import run_experiment
    from grainpipe.summary import run_summary

    out = {}
    for mu, nu in ((0.1, 0.5), (0.8, 0.3)):
        p = Params(N=500, mu=mu, nu=nu, rho=100.0, g=G, seed=4)
        sim = Simulation(p)
        r = run_experiment(p, 15000.0, 1000.0, waves=False, sim=sim).to_dict()
        assert r["free_fall_ratio"] == pytest.approx(
            -r["mean_velocity"] / math.sqrt(G * p.L / 2), rel=1e-12)
        out[(mu, nu)] = (r, FreeFall().compute(*sim.state, p.L, p.g))
    r, ff = out[(0.1, 0.5)]
    assert 0.95 < r["free_fall_ratio"] < 1.15 and ff.shocks == 1 and ff.covered < 0.1
    assert "one shock per system" in run_summary(r)
    r, ff = out[(0.8, 0.3)]
    assert r["free_fall_ratio"] < 0.3 and ff.shocks == 0
    assert "free fall" in run_summary(r) and "one shock per system" not in run_summary(r)
