"""Statistical checks against the paper."""

import pytest

from grainpipe import Params
from grainpipe.experiment import run_experiment


@pytest.mark.slow
def test_conclusion_rough_pipe_flows_two_to_three_times_faster():
    """Paper, conclusion: mu = 0.3, nu = 0.5 flows 2-3 times faster than nu = 0.7.

    rho = 100, g = 0.01, N = 1000 (measured in this session: ratios 2.3-2.6 over seeds
    1-3 and run lengths 5000-20000).
    """
    rates = {}
    for nu in (0.5, 0.7):
        r = run_experiment(Params(N=1000, rho=100, g=0.01, mu=0.3, nu=nu, seed=1),
                           t_therm=2000, t_run=10_000, waves=False)
        assert r.flow_rate > 0
        rates[nu] = r.flow_rate
    assert 2.0 <= rates[0.5] / rates[0.7] <= 3.0


def test_flow_rate_is_the_displacement_flux():
    p = Params(N=100, mu=0.55, nu=0.65, seed=2)
    r = run_experiment(p, t_therm=100, t_run=400)
    assert r.flow_rate == pytest.approx(-p.rho * r.mean_velocity)
    assert r.events_total > r.events > 0
    assert 0 < r.collision_rate
