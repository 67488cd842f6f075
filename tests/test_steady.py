"""Detection of the end of the thermalization transient, and the drift test of a steady
state."""

import math

import numpy as np
import pytest

from grainpipe import GrainpipeWarning, ParameterError, Params, Simulation
from grainpipe.experiment import run_experiment
from grainpipe.steady import Z_MAX, thermalize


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


# ---------------------------------------------------------------------- steady means steady
def test_drift_test_is_calibrated_and_has_power():
    from scipy.signal import lfilter

    from grainpipe.stats import drift

    rng = np.random.default_rng(7)
    zs, hits = [], 0
    for _ in range(200):
        e = rng.normal(size=20_000)
        x = lfilter([1.0], [1.0, -0.9], e)  # AR(1), tau ~ 10 samples, no trend
        zs.append(drift(x).z)
        # the same noise plus a trend of 5 standard errors of the change
        d0 = drift(x)
        hits += drift(x + np.linspace(0.0, 5 * d0.change_err, x.size)).significant(3.0)
    zs = np.array(zs)
    assert 0.8 < zs.std() < 1.25  # z is a standard normal without a trend
    assert np.mean(np.abs(zs) > Z_MAX) < 0.02
    assert hits > 0.9 * 200  # a 5-sigma trend is found
    flat = drift(np.full(100, 2.0))
    assert flat.change == 0 and flat.z == 0
    ramp = drift(np.linspace(0.0, 1.0, 100))
    assert ramp.change == pytest.approx(1.0) and math.isinf(ramp.z)


def test_a_window_inside_the_transient_is_not_steady():
    # near the transition the flow rate climbs for thousands of time units (at N = 400,
    # over 40 seeds: 4.15 in [0, 1000], 5.60 in [1000, 2000], 5.98 in [2000, 3000], then
    # about 5.45); a window starting at t = 200 lies inside that climb
    r = run_experiment(Params(N=400, mu=0.55, nu=0.65, rho=100.0, seed=3), 200.0, 1500.0,
                       waves=False)
    assert r.steady is False and r.windows == 1
    assert r.drift_z > Z_MAX
    assert math.isnan(r.flow_rate_err) and math.isnan(r.collision_rate_err)
    assert r.errors_reliable is False
    assert r.flow_rate_drift_err > 0 and math.isfinite(r.flow_rate_drift)


def test_auto_thermalization_discards_drifting_windows():
    # with thermalize's drift test switched off (z_max = inf, MSER alone) the detector
    # stops in the transient; the measurement then drifts, is discarded, and a later
    # window of twice the length is measured and passes
    import grainpipe.experiment as E

    real = E.thermalize

    def mser_only(sim, **kw):
        return real(sim, t_min=50.0, z_max=math.inf, **kw)

    E.thermalize = mser_only
    try:  # the climbing system of the test above
        r = run_experiment(Params(N=400, mu=0.55, nu=0.65, rho=100.0, seed=3), "auto",
                           1000.0, waves=False)
    finally:
        E.thermalize = real
    assert r.windows >= 2 and r.steady
    assert r.t_run == 1000.0 * 2 ** min(r.windows - 1, E.MAX_DOUBLINGS)
    assert r.t_therm > 2000.0 and math.isfinite(r.flow_rate_err)
    assert abs(r.drift_z) <= Z_MAX


def test_a_run_out_of_budget_is_reported_as_not_steady():
    # a budget of 5 time units ends the detection inside the paper's violent transient
    r = run_experiment(Params(N=400, mu=0.3, nu=0.85, rho=100.0, seed=3), "auto", 100.0,
                       waves=False, t_therm_max=5.0)
    assert r.windows == 1 and r.t_therm == pytest.approx(5.0)
    assert r.steady is False and math.isnan(r.flow_rate_err)


@pytest.mark.parametrize("velocities", ["constant:0", "constant:-0.3"])
def test_a_start_without_relative_motion_is_named_and_not_steady(velocities):
    p = Params(N=50, mu=0.5, nu=0.8, velocities=velocities)
    with pytest.warns(GrainpipeWarning, match="no pair of grains ever approaches"):
        r = run_experiment(p, "auto", 50.0)
    assert r.events_total == 0 and r.steady is False
    assert math.isnan(r.flow_rate_err) and math.isnan(r.n_waves_err)
    assert r.t_therm == 0.0  # no thermalization attempted: it could never converge


def test_a_measurement_without_collisions_is_named_and_not_steady():
    # two grains without gravity: each collision divides the relative velocity by 1/mu,
    # so collisions come ever more rarely; long after the start none falls in a window
    p = Params(N=2, mu=0.1, nu=0.5, g=0.0, L=1.0, velocities=[1.0, 0.0], t_c=0.0)
    with pytest.warns(GrainpipeWarning, match="no collision happened during the measurement"):
        r = run_experiment(p, 1e6, 10.0, waves=False)
    assert r.events == 0 and r.steady is False and math.isnan(r.flow_rate_err)
