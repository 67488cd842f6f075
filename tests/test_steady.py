"""Detection of the end of the thermalization transient."""

import pytest

from grainpipe import ParameterError, Params, Simulation
from grainpipe.steady import thermalize


@pytest.mark.parametrize("mu,nu", [(0.8, 0.3), (0.55, 0.65), (0.3, 0.85)])
def test_paper_systems_thermalize(mu, nu):
    sim = Simulation(Params(N=100, mu=mu, nu=nu, seed=2, t_c=1e-9))
    s = thermalize(sim)
    assert s.converged
    assert 0 < s.t_steady <= s.t_therm == sim.time
    # the initial velocities are ~100 times the steady scale: the transient is not zero
    assert s.t_steady > 1.0


@pytest.mark.filterwarnings("ignore:nu=1")
def test_no_steady_state_is_reported_as_such():
    # nu = 1: nothing removes momentum; v_av decreases like -g t for ever
    sim = Simulation(Params(N=50, mu=0.9, nu=1.0, seed=1, t_c=1e-9))
    s = thermalize(sim, t_min=50.0, t_max=400.0)
    assert not s.converged and s.t_therm >= 400.0


def test_bad_budgets():
    sim = Simulation(Params(N=10, mu=0.5, nu=0.6))
    with pytest.raises(ParameterError, match="t_min"):
        thermalize(sim, t_min=0.0)
    with pytest.raises(ParameterError, match="t_max"):
        thermalize(sim, t_min=10.0, t_max=5.0)
