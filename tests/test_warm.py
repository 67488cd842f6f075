"""Warm starts: a simulation from a given state, the doubled system, a moved one."""

import numpy as np
import pytest

from grainpipe import ParameterError, Params, Simulation
from grainpipe.experiment import run_experiment
from grainpipe.warm import doubled, moved, tiled


def test_from_state_continues_like_the_state_it_was_given():
    # the same state up to the rounding of evaluating every grain's clock at one time:
    # the same collisions at times that agree to rounding, until chaos amplifies it
    p = Params(N=60, mu=0.4, nu=0.8, rho=100.0, seed=5)
    a = Simulation(p).run(200.0)
    x, v = a.state
    b = Simulation.from_state(p, x, v)
    la, lb = a.record_events(300), b.record_events(300)
    np.testing.assert_array_equal(la.pair, lb.pair)
    np.testing.assert_allclose(la.time - 200.0, lb.time, rtol=1e-9)


def test_doubled_is_two_copies_end_to_end_slightly_perturbed():
    s = Simulation(Params(N=200, mu=0.3, nu=0.85, rho=100.0, seed=2)).run(300.0)
    d = doubled(s, perturbation=1e-6)
    _, v = s.state
    x2, v2 = d.state
    assert d.params.N == 400 and d.params.L == 2 * s.params.L
    assert d.params.rho == s.params.rho and d.params.mu == 0.3
    np.testing.assert_allclose(x2[200:] - x2[:200], s.params.L, rtol=0, atol=1e-12)
    np.testing.assert_allclose(v2, np.concatenate((v, v)), rtol=1e-5)
    assert not np.array_equal(v2[:200], v2[200:])  # the symmetry is broken
    d.run(d.time + 200.0)
    assert np.all(np.diff(d.state[0]) >= 0)


def test_doubled_is_bitwise_the_two_copies_it_always_was():
    # doubled() is tiled(sim, 2): the same state to the last bit as its own formula
    s = Simulation(Params(N=150, mu=0.2, nu=0.5, rho=100.0, seed=4)).run(200.0)
    x, v = s.state
    rng = np.random.default_rng(s.params.seed)
    v_old = np.concatenate((v, v)) * (1.0 + 1e-6 * rng.standard_normal(300))
    d = doubled(s)
    np.testing.assert_array_equal(d.state[0], np.concatenate((x, x + s.params.L)))
    np.testing.assert_array_equal(d.state[1], v_old)


def test_tiled_is_a_lattice_of_copies_masses_and_all():
    p = Params(N=120, mu=0.3, nu=0.85, rho=100.0, seed=3, masses="uniform:0.5,2")
    s = Simulation(p).run(100.0)
    t = tiled(s, 4, perturbation=1e-4, seed=9)
    x, v = s.state
    x4, v4 = t.state
    assert t.params.N == 480 and t.params.L == pytest.approx(4 * p.L)
    for i in range(4):
        np.testing.assert_allclose(x4[i * 120:(i + 1) * 120] - x, i * p.L, atol=1e-9)
    np.testing.assert_allclose(v4, np.tile(v, 4), rtol=1e-3)
    np.testing.assert_array_equal(t.masses, np.tile(s.masses, 4))  # not drawn again
    assert np.all(np.diff(t.run(50.0).state[0]) >= 0)
    with pytest.raises(ParameterError, match="copies must be an integer >= 1, got 0"):
        tiled(s, 0)
    with pytest.raises(ParameterError, match="copies must be an integer"):
        tiled(s, 2.5)


def test_moved_keeps_the_state_and_changes_the_parameters():
    s = Simulation(Params(N=100, mu=0.3, nu=0.85, rho=100.0)).run(100.0)
    m = moved(s, nu=0.9, t_c=1e-8)
    assert m.params.nu == 0.9 and m.params.t_c == 1e-8
    np.testing.assert_array_equal(m.state[0], s.state[0])
    with pytest.raises(ParameterError, match="keeps N"):
        moved(s, N=200)


def test_a_bad_state_is_refused():
    p = Params(N=3, mu=0.5, nu=0.8, L=1.0)
    with pytest.raises(ParameterError, match="shape"):
        Simulation.from_state(p, [0.1, 0.2], [0, 0, 0])
    with pytest.raises(ParameterError, match="increase"):
        Simulation.from_state(p, [0.3, 0.2, 0.4], [0, 0, 0])
    with pytest.raises(ParameterError, match="one pipe length"):
        Simulation.from_state(p, [0.0, 0.5, 1.5], [0, 0, 0])


def test_run_experiment_continues_a_warm_start_and_says_so():
    s = Simulation(Params(N=200, mu=0.3, nu=0.85, rho=100.0)).run(500.0)
    d = doubled(s)
    r = run_experiment(d.params, "auto", 200.0, sim=d, start="doubled from N=200",
                       density=True, waves=False)
    assert r.start == "doubled from N=200" and r.grains == 400
    assert r.fano > 0 and 0 < r.cold_ratio < 2 and r.windows_fano == 2
    with pytest.raises(ParameterError, match=r"sim\.params"):
        run_experiment(s.params, "auto", 100.0, sim=d)


def test_early_stopping_by_the_error_bar_measures_until_the_target():
    p = Params(N=200, mu=0.8, nu=0.3, rho=100.0, seed=3)
    coarse = run_experiment(p, "auto", 50.0, waves=False)
    fine = run_experiment(p, "auto", 50.0, waves=False, target_rel_err=0.0015)
    assert fine.t_run > coarse.t_run
    assert fine.flow_rate_err / fine.flow_rate <= max(
        0.0015 * 1.3, coarse.flow_rate_err / coarse.flow_rate / 2.5)
