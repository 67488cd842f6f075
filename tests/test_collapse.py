"""Inelastic collapse never hangs the program: it raises, or the TC model prevents it."""

import numpy as np
import pytest

from grainpipe import CollapseError, Params, Simulation


@pytest.mark.timeout(60)
def test_collapse_in_the_papers_set_up_is_detected_with_diagnostics():
    # a seed of the paper's Fig. 1 set-up (N=100, L=1, g=0.01, uniform [0,1]) where the
    # violent initial transient freezes a cluster of ~12 grains at t ~ 3.6: collisions
    # then come faster than a double can resolve time
    sim = Simulation(Params(N=100, mu=0.5, nu=0.9, seed=1, t_c=0.0))
    with pytest.raises(CollapseError) as info:
        sim.run(100.0)
    err = info.value
    assert 3.0 < err.time < 4.0
    assert err.span < 1e-6 * err.typical_span
    assert 2 <= len(err.grains) <= 40
    assert set(err.grains) <= set(range(100))
    assert err.suggested_t_c > 0
    assert "inelastic collapse" in str(err) and "--t-c" in str(err)
    # the state stays consistent: time and order as at the last collision
    assert sim.time == pytest.approx(err.time)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("velocities", [[1.0, 0.0, -1.0], [1.0, 0.1, -0.9]])
def test_three_grain_collapse_ends_as_one_cluster(velocities):
    # r = 0.05 < 7 - 4 sqrt(3): three grains collapse in finite time (McNamara & Young).
    # In double precision the relative velocities vanish after finitely many collisions
    # and the three grains move on together at their centre-of-mass velocity (nu = 1
    # conserves momentum): the limit of the exact infinite sequence.
    with pytest.warns(UserWarning):
        p = Params(N=3, mu=0.05, nu=1.0, g=0.0, L=10.0, positions=[0.0, 1.0, 2.0],
                   velocities=velocities)
    sim = Simulation(p).step(10**6)
    assert 10 < sim.events < 1000
    np.testing.assert_allclose(sim.velocities, np.mean(velocities), atol=1e-12)
    assert sim.record_events(1).time.size == 0  # nothing collides any more


@pytest.mark.timeout(60)
def test_tc_model_prevents_the_collapse_and_is_counted():
    sim = Simulation(Params(N=100, mu=0.5, nu=0.9, seed=1, t_c=1e-9))
    sim.run(2000.0)
    assert sim.elastic_events > 0
    assert np.all(np.isfinite(sim.velocities))


@pytest.mark.timeout(60)
def test_mu_zero_with_tc_model_runs_without_hanging():
    sim = Simulation(Params(N=20, mu=0.0, nu=0.7, seed=3, t_c=1e-6))
    sim.run(500.0)
    assert sim.events > 1000
