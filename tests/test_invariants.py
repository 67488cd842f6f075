"""Physics invariants of the kernel: momentum identity, elastic limits, hand-computed
cases, the collision rule, time order and grain order."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from grainpipe import Params, Simulation
from grainpipe import _kernel as K


def _check_order(sim, tol=1e-9):
    """Grains in cyclic order with gaps >= d (round-off tolerance relative to L)."""
    p = sim.params
    x = sim.unwrapped_positions
    gaps = np.append(np.diff(x), x[0] + p.L - x[-1])
    assert gaps.min() >= p.d - tol * p.L, f"grain order violated: min gap {gaps.min()}"


def _momentum_identity_error(sim, P0):
    """|P(t) - P(0) + N g t + loss| and the scale it should be compared with."""
    p = sim.params
    lhs = sim.momentum - P0
    rhs = -p.N * p.g * sim.time - sim.momentum_loss
    scale = abs(P0) + p.N * p.g * sim.time + abs(sim.momentum_loss) + p.N * np.abs(
        sim.velocities).max()
    return abs(lhs - rhs), scale


@pytest.mark.parametrize("mu,nu,N", [(0.55, 0.65, 100), (0.8, 0.3, 64), (0.3, 0.85, 200)])
def test_momentum_identity_long_run(mu, nu, N):
    sim = Simulation(Params(N=N, mu=mu, nu=nu, seed=3, t_c=1e-9))
    P0 = sim.momentum
    for _ in range(10):
        sim.step(100_000)
        err, scale = _momentum_identity_error(sim, P0)
        assert err <= 1e-12 * scale * math.sqrt(sim.events), (err, scale)
        _check_order(sim)
    assert sim.ic[K.I_REBASES] > 100  # the identity held across many rebases


def test_time_order_and_grain_order_over_many_events():
    sim = Simulation(Params(N=50, mu=0.5, nu=0.8, d=0.002, seed=5, positions="random",
                            t_c=1e-9))
    last = -np.inf
    for _ in range(20):
        log = sim.record_events(20_000)
        assert log.time[0] >= last
        assert np.all(np.diff(log.time) >= 0), "collision times decreased"
        last = log.time[-1]
        _check_order(sim)


def test_long_runs_keep_local_time_and_positions_small():
    sim = Simulation(Params(N=100, mu=0.55, nu=0.65, seed=1))
    sim.run(20_000.0)
    assert sim.ic[K.I_REBASES] > 10
    # local clock small compared with the absolute time; frame within a few pipe lengths
    assert 0 <= sim.fs[K.F_TNOW] < 1e-2 * sim.time
    assert np.all(np.abs(sim.x) < 5 * sim.params.L)
    assert sim.ic[K.I_SHIFTS] != 0
    # the absolute time reaches the target exactly
    assert sim.time == 20_000.0


@pytest.mark.filterwarnings("ignore:nu=1")
def test_no_precision_loss_in_long_runs():
    """Two elastic grains collide exactly at t = 0.5, 1.5, 2.5, ... for ever.

    After 2e6 collisions the absolute time is 2e6, where a double resolves only 2e-10;
    collision intervals computed in absolute time would be off by ~1e-10 relative. With
    the moving time origin they stay exact to round-off.
    """
    p = Params(N=2, mu=1.0, nu=1.0, g=0.0, L=1.0, positions=[0.0, 0.5],
               velocities=[0.0, -1.0])
    sim = Simulation(p)
    n = 2_000_000
    sim.step(n - 100)
    log = sim.record_events(100)
    np.testing.assert_allclose(np.diff(log.time), 1.0, rtol=1e-12)
    assert log.time[-1] == pytest.approx(n - 0.5, rel=1e-15)
    assert sim.ic[K.I_REBASES] > 100
    assert sim.ic[K.I_SHIFTS] > 100_000  # the centre of mass moved 1e6 pipe lengths
    assert np.all(np.abs(sim.x) < 5.0)
    assert sim.mean_position == pytest.approx(-0.5 * sim.time + 0.25, rel=1e-12)


@pytest.mark.filterwarnings("ignore:nu=1")
def test_elastic_limit_conserves_energy_and_momentum():
    sim = Simulation(Params(N=40, mu=1.0, nu=1.0, g=0.0, seed=7, velocities="normal:0,1",
                            positions="random"))
    v0 = sim.velocities
    E0, P0 = 0.5 * np.sum(v0**2), np.sum(v0)
    sim.step(200_000)
    v = sim.velocities
    assert sim.events == 200_000
    assert 0.5 * np.sum(v**2) == pytest.approx(E0, rel=1e-12)
    assert np.sum(v) == pytest.approx(P0, rel=1e-12, abs=1e-12)
    # elastic equal masses in 1D only exchange velocities: the set of velocities is kept
    np.testing.assert_allclose(np.sort(v), np.sort(v0), rtol=1e-12)
    assert sim.momentum_loss == 0.0


@pytest.mark.parametrize("g", [0.0, 0.05])
def test_two_grains_hand_computed(g):
    # grain 0 at rest at x=0, grain 1 at x=0.5 falling at 1; L=1, mu=0.5, nu=0.8
    p = Params(N=2, mu=0.5, nu=0.8, L=1.0, g=g, positions=[0.0, 0.5], velocities=[0.0, -1.0])
    log = Simulation(p).record_events(2)
    # relative motion is free of gravity, so the collision times do not depend on g
    # t1 = 0.5 (gap 0.5 closed at 1). Before: v_a = -1 - g/2, v_b = -g/2.
    # after: v_a' = 0.15 v_a + 0.65 v_b, v_b' = 0.65 v_a + 0.15 v_b: relative velocity 0.5.
    # The periodic gap L = 1 above grain 1 then closes at 0.5: t2 = 0.5 + 1/0.5 = 2.5.
    assert log.pair.tolist() == [0, 1]
    np.testing.assert_allclose(log.time, [0.5, 2.5], rtol=1e-14)
    va, vb = -1 - 0.5 * g, -0.5 * g
    assert log.v_upper[0] == pytest.approx(va, rel=1e-14)
    assert log.v_lower[0] == pytest.approx(vb, abs=1e-15)
    va1, vb1 = 0.15 * va + 0.65 * vb, 0.65 * va + 0.15 * vb
    # second collision: lower grain 1 (was upper, v = va1), upper grain 0 (v = vb1)
    assert log.v_upper[1] == pytest.approx(vb1 - 2 * g, rel=1e-13)
    assert log.v_lower[1] == pytest.approx(va1 - 2 * g, rel=1e-13)
    if g == 0:  # the numbers worked out by hand
        assert (va1, vb1) == pytest.approx((-0.15, -0.65))
        sim = Simulation(p).step(2)
        np.testing.assert_allclose(sim.velocities, [-0.195, -0.445], rtol=1e-13)


@pytest.mark.parametrize("mu,d,g", [(0.5, 0.0, 0.0), (0.8, 0.1, 0.0), (0.8, 0.1, 0.7)])
def test_two_grains_relative_velocity_decays_geometrically(mu, d, g):
    """N=2: each collision multiplies |v_a - v_b| by mu and the gap to close is L - 2d, so
    successive intervals grow by exactly 1/mu, whatever nu and g.

    (With g > 0 the velocities grow like g t while |v_a - v_b| shrinks like mu^n, so the
    relative velocity is resolved ever worse; 12 collisions keep it well resolved.)
    """
    p = Params(N=2, mu=mu, nu=0.3, g=g, L=1.0, d=d, seed=4, velocities="uniform:-1,1")
    log = Simulation(p).record_events(12 if g else 40)
    dt = np.diff(log.time)
    np.testing.assert_allclose(dt[1:] / dt[:-1], 1 / mu, rtol=1e-8)
    w = np.abs(log.v_upper - log.v_lower)
    np.testing.assert_allclose(w[1:] / w[:-1], mu, rtol=1e-8)
    np.testing.assert_allclose(dt, (1.0 - 2 * d) / w[1:], rtol=1e-8)


def test_overflow_is_a_clear_error():
    from grainpipe import SimulationError

    sim = Simulation(Params(N=3, mu=0.9, nu=0.9, velocities=[1e308, 0.0, -1e308]))
    with pytest.raises(SimulationError, match="double-precision range"):
        sim.step(100)


def test_three_grains_newtons_cradle_and_inelastic():
    # elastic, no gravity: the falling top grain's velocity is handed down the chain
    with pytest.warns(UserWarning, match="nu=1"):
        p = Params(N=3, mu=1.0, nu=1.0, L=1.0, g=0.0, positions=[0.0, 0.3, 0.6],
                   velocities=[0.0, 0.0, -1.0])
    sim = Simulation(p)
    log = sim.record_events(3)
    assert log.pair.tolist() == [1, 0, 2]
    # 0.3: grain 2 hits 1; 0.6: grain 1 hits 0; grain 0 crosses the wrap and hits grain 2,
    # which rests at 0.3, after a further 1 - 0.3 = 0.7.
    np.testing.assert_allclose(log.time, [0.3, 0.6, 1.3], rtol=1e-14)
    np.testing.assert_allclose(sim.velocities, [0.0, 0.0, -1.0], atol=1e-15)
    # inelastic grain-grain (mu=0.5), no wall loss (nu=1): after grain 2 hits grain 1,
    # v1 = 0.75 * -1 = -0.75 and v2 = -0.25; grain 1 reaches grain 0 at 0.3 + 0.3/0.75 = 0.7
    with pytest.warns(UserWarning, match="nu=1"):
        p2 = p.replace(mu=0.5)
    log = Simulation(p2).record_events(2)
    assert log.pair.tolist() == [1, 0]
    np.testing.assert_allclose(log.time, [0.3, 0.7], rtol=1e-14)
    assert log.v_upper[1] == pytest.approx(-0.75)


def test_mu_equal_nu_exchanges_scaled_velocities():
    mu = 0.55
    sim = Simulation(Params(N=30, mu=mu, nu=mu, seed=2))
    for _ in range(200):
        log = sim.record_events(1)
        j = int(log.pair[0])
        a = (j + 1) % sim.N
        v = sim.velocities  # at the collision time
        assert v[a] == pytest.approx(mu * log.v_lower[0], rel=1e-14, abs=1e-16)
        assert v[j] == pytest.approx(mu * log.v_upper[0], rel=1e-14, abs=1e-16)


velocity = st.floats(-1e3, 1e3, allow_nan=False)
coefficient = st.floats(0.0, 1.0)


@given(va=velocity, vb=velocity, mu=coefficient, nu=coefficient)
def test_collision_rule_properties(va, vb, mu, nu):
    a, b = K.collide(va, vb, mu, nu)
    scale = abs(va) + abs(vb) + 1e-300
    # the paper's eq. (1) as printed
    assert a == pytest.approx(0.5 * (nu - mu) * va + 0.5 * (nu + mu) * vb, abs=4e-16 * scale)
    assert b == pytest.approx(0.5 * (nu + mu) * va + 0.5 * (nu - mu) * vb, abs=4e-16 * scale)
    # relative velocity restituted by -mu, centre of mass by nu
    assert a - b == pytest.approx(-mu * (va - vb), abs=4e-16 * scale)
    assert 0.5 * (a + b) == pytest.approx(nu * 0.5 * (va + vb), abs=4e-16 * scale)
    if va < vb:  # approaching: separating or resting afterwards, exactly
        assert a >= b
    if mu == nu:
        assert a == pytest.approx(mu * vb, abs=4e-16 * scale)
        assert b == pytest.approx(mu * va, abs=4e-16 * scale)


@given(N=st.integers(3, 30), mu=st.floats(0.05, 1.0), nu=st.floats(0.0, 0.999),
       g=st.floats(0.0, 1.0), seed=st.integers(0, 2**31), d_frac=st.floats(0.0, 0.9),
       random_pos=st.booleans())
def test_invariants_on_random_parameters(N, mu, nu, g, seed, d_frac, random_pos):
    p = Params(N=N, mu=mu, nu=nu, g=g, L=1.0, d=d_frac / N, seed=seed, t_c=1e-12,
               positions="random" if random_pos else "equidistant",
               velocities="uniform:-1,1")
    sim = Simulation(p)
    P0 = sim.momentum
    log = sim.record_events(3000)
    assert np.all(np.diff(log.time) >= 0)
    assert np.all(np.isfinite(sim.velocities))
    _check_order(sim)
    err, scale = _momentum_identity_error(sim, P0)
    assert err <= 1e-11 * scale
    # every logged collision was between approaching grains
    assert np.all(log.v_upper <= log.v_lower)
