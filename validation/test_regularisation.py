"""Regularisation of inelastic collapse and the steady state, on the model's physics
(validation suite)."""

import math

import pytest

from grainpipe import CollapseError, Params, Simulation
from grainpipe.experiment import run_experiment


@pytest.mark.timeout(120)
@pytest.mark.parametrize("mu,nu", [(0.5, 0.9), (0.3, 0.85)])
def test_thirty_seeds_of_the_papers_start_all_finish_by_default(mu, nu):
    # the failing case: N = 400, rho = 100, uniform [0, 1] start; without the TC
    # model a good share of these seeds collapse in the first time units
    collapsed = 0
    for seed in range(1, 31):
        try:
            Simulation(Params(N=400, mu=mu, nu=nu, rho=100.0, seed=seed, t_c=0.0)).run(20.0)
        except CollapseError:
            collapsed += 1
        sim = Simulation(Params(N=400, mu=mu, nu=nu, rho=100.0, seed=seed))
        sim.run(300.0)
        assert sim.time == 300.0 and sim.events > 10_000
    assert collapsed >= 3  # the default is what makes them finish


@pytest.mark.timeout(120)
def test_the_slow_corner_is_measured_after_its_climb_not_during_it():
    """(0.2, 0.4), N = 4000, seed 1: the flow rate climbs from 6 to 51 over ~21000 time
    units and then stays at 51.0 (5000-unit windows to t = 1e5). grainpipe 0.2 reported the
    transient 23.0 +- 0.3 at t_therm = 6400 as steady."""
    r = run_experiment(Params(N=4000, mu=0.2, nu=0.4, rho=100.0, seed=1), "auto", 2000.0)
    assert r.steady
    assert r.t_therm > 21_000
    assert 49.0 < r.flow_rate < 53.0
    assert r.flow_rate_err < 2.0 and math.isfinite(r.flow_rate_drift_err)


@pytest.mark.timeout(120)
def test_a_fixed_thermalization_inside_the_climb_reports_its_drift():
    # (0.55, 0.65), N = 400: the average over 40 seeds climbs from 4.15 in [0, 1000] to
    # 5.98 in [2000, 3000] and settles near 5.45 from t ~ 5000; a window from t = 200
    # lies inside that climb
    r = run_experiment(Params(N=400, mu=0.55, nu=0.65, rho=100.0, seed=3), 200.0, 1500.0)
    assert not r.steady and r.flow_rate_drift > 5 * r.flow_rate_drift_err
    auto = run_experiment(Params(N=400, mu=0.55, nu=0.65, rho=100.0, seed=3), "auto",
                          1500.0)
    assert auto.steady and auto.t_therm > 2000.0
