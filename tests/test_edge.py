"""Edge parameters: each runs correctly (invariants checked) or stops with a clear error;
none hangs."""

import math

import numpy as np
import pytest

from grainpipe import CollapseError, Params, Simulation, SimulationError


def _invariants(sim, P0):
    p = sim.params
    x = sim.unwrapped_positions
    gaps = np.append(np.diff(x), x[0] + p.L - x[-1])
    assert gaps.min() >= p.d - 1e-9 * p.L
    v = sim.velocities
    assert np.all(np.isfinite(v))
    lhs = sim.momentum - P0
    rhs = -p.N * p.g * sim.time - sim.momentum_loss
    scale = abs(P0) + p.N * p.g * sim.time + abs(sim.momentum_loss) + p.N * np.abs(v).max()
    assert abs(lhs - rhs) <= 1e-9 * scale


CASES = {
    "mu=1": dict(N=50, mu=1.0, nu=0.7),
    "nu=0": dict(N=50, mu=0.5, nu=0.0),
    "g=0": dict(N=50, mu=0.5, nu=0.7, g=0.0, velocities="uniform:-1,1"),
    "N=2": dict(N=2, mu=0.5, nu=0.7),
    "tiny L": dict(N=50, mu=0.5, nu=0.7, L=1e-6, velocities="uniform:0,1e-6"),
    "huge L": dict(N=50, mu=0.5, nu=0.7, L=1e6, velocities="uniform:0,1e3"),
    "d close to L/N": dict(N=50, mu=0.5, nu=0.7, d=0.999 / 50, positions="random"),
    "equal velocities": dict(N=50, mu=0.5, nu=0.7, velocities="constant:0.3"),
    "velocities 1e6": dict(N=50, mu=0.5, nu=0.7, velocities="uniform:-1e6,1e6"),
}


@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", sorted(CASES))
def test_edge_parameters_run_with_invariants(name):
    sim = Simulation(Params(seed=3, t_c=1e-9, **CASES[name]))
    P0 = sim.momentum
    # without gravity a dissipative gas cools for ever: collisions grow ever rarer and
    # the time reaches 1e36 after 5e4 of them, beyond which t + 10 == t in doubles
    sim.step(2_000 if name == "g=0" else 50_000)
    _invariants(sim, P0)
    t = sim.time
    sim.advance(10.0 * max(sim.params.time_scale if math.isfinite(sim.params.time_scale)
                           else 1.0, 1e-12))
    assert sim.time > t
    _invariants(sim, P0)


def test_equal_velocities_never_collide():
    sim = Simulation(Params(N=20, mu=0.5, nu=0.7, velocities="constant:-0.2"))
    sim.run(1e6)
    assert sim.events == 0
    np.testing.assert_allclose(sim.velocities, -0.2 - 0.01 * 1e6)


@pytest.mark.filterwarnings("ignore:nu=1")
@pytest.mark.timeout(60)
def test_nu_one_runs_and_accelerates():
    sim = Simulation(Params(N=50, mu=0.5, nu=1.0, seed=2, t_c=1e-9))
    P0 = sim.momentum
    sim.run(500.0)
    _invariants(sim, P0)
    assert sim.momentum / 50 == pytest.approx(P0 / 50 - 0.01 * 500, rel=1e-9)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_small_mu_collapses_or_runs_and_runs_under_tc(seed):
    p = Params(N=100, mu=0.01, nu=0.9, seed=seed)
    sim = Simulation(p)
    P0 = sim.momentum
    try:
        sim.run(300.0)
    except CollapseError as exc:  # the documented outcome when collisions run away
        assert exc.grains and exc.span < 1e-6 * exc.typical_span
    else:
        _invariants(sim, P0)
    tc = Simulation(p.replace(t_c=1e-9))
    P0 = tc.momentum
    tc.run(300.0)
    _invariants(tc, P0)


@pytest.mark.timeout(60)
def test_absurd_velocities_run_or_stop_with_a_clear_error():
    sim = Simulation(Params(N=3, mu=0.9, nu=0.9, velocities=[1e300, 0.0, -1e300]))
    try:
        sim.step(10_000)
    except (SimulationError, CollapseError) as exc:
        assert str(exc)
    else:
        assert np.all(np.isfinite(sim.velocities)) and np.all(np.isfinite(sim.positions))
