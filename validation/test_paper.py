"""The paper's claims, checked on the package's physics (validation suite: longer runs than
the unit tests in ``tests/``; run with ``python -m pytest validation``, and by the
README's test command)."""

import math

import pytest

from grainpipe import Params, Simulation
from grainpipe.experiment import run_experiment
from grainpipe.observables import Measurement
from grainpipe.waves import WaveAnalysis


def _measure(params, t_therm=200.0, duration=4000.0, **kw):
    sim = Simulation(params).run(t_therm)
    return Measurement(**kw).compute(sim, duration)


def test_conclusion_rough_pipe_flows_two_to_three_times_faster():
    """Paper, conclusion: mu = 0.3, nu = 0.5 flows 2-3 times faster than nu = 0.7.

    rho = 100, g = 0.01, N = 1000 (measured: ratios 2.3-2.6 over seeds 1-3 and run lengths
    5000-20000).
    """
    rates = {}
    for nu in (0.5, 0.7):
        r = run_experiment(Params(N=1000, rho=100, g=0.01, mu=0.3, nu=nu, seed=1),
                           t_therm=2000, t_run=10_000, waves=False)
        assert r.flow_rate > 0
        rates[nu] = r.flow_rate
    assert 2.0 <= rates[0.5] / rates[0.7] <= 3.0


def test_two_velocity_populations_at_mu_equal_nu():
    """Paper, Sec. III: at mu = nu the velocities are organised about two values, by the
    side of the last collision; the gaseous regime (0.8, 0.3) shows no such split."""
    split = _measure(Params(N=100, mu=0.55, nu=0.55, seed=1), t_therm=1000,
                     duration=10_000, histogram_bins=80).two_populations
    gas = _measure(Params(N=100, mu=0.8, nu=0.3, seed=1), t_therm=1000, duration=10_000,
                   histogram_bins=80).two_populations
    assert split["bimodal"] and not gas["bimodal"]
    assert split["overlap"] < 0.15 < 0.25 < gas["overlap"]
    # grains that last hit the grain below them are the slow population
    assert split["mean_below"] > 0.5 * split["mean_above"]
    assert abs(split["mean_below"]) < 0.5 * abs(split["mean_above"])



def test_small_system_collapses_to_one_wave():
    """Paper Fig. 1f: (0.15, 0.85), N = 100, L = 1, g = 0.01 gathers in a single wave."""
    sim = Simulation(Params(N=100, mu=0.15, nu=0.85, seed=2, t_c=1e-9)).run(500.0)
    w = WaveAnalysis().compute(sim, 1000.0)
    assert w.n_waves == pytest.approx(1.0, abs=0.15)
    assert w.grains_per_wave == pytest.approx(100, rel=0.15)


def test_grains_per_wave_does_not_depend_on_N():
    """At fixed density the number of waves grows linearly with N (paper, Fig. 2)."""
    nw = {}
    for N in (200, 800):
        sim = Simulation(Params(N=N, rho=100, mu=0.3, nu=0.85, seed=3)).run(500.0)
        w = WaveAnalysis().compute(sim, 1000.0)
        nw[N] = (w.grains_per_wave, w.grains_per_wave_err)
    (a, ea), (b, eb) = nw[200], nw[800]
    assert abs(a - b) < 3 * math.hypot(ea, eb) + 0.1 * b
