"""Measured observables: consistency, scaling, and the paper's two velocity populations."""

import math

import numpy as np
import pytest

from grainpipe import ParameterError, Params, Simulation, Uniform
from grainpipe.experiment import run_experiment
from grainpipe.observables import Measurement


def _measure(params, t_therm=200.0, duration=4000.0, **kw):
    sim = Simulation(params).run(t_therm)
    return Measurement(**kw).compute(sim, duration)


def test_cross_section_flux_equals_displacement_flux_within_errors():
    for mu, nu in [(0.3, 0.85), (0.8, 0.3)]:
        m = _measure(Params(N=100, mu=mu, nu=nu, seed=4, t_c=1e-9))
        diff = abs(m.cross_section_flux - m.flow_rate)
        # the two differ by a boundary term of at most N / duration, plus noise
        bound = 3 * math.hypot(m.cross_section_flux_err, m.flow_rate_err) + 100 / m.duration
        assert diff <= bound, (diff, bound)
        assert m.flow_rate > 0 and m.flow_rate_err > 0


def test_energy_split_adds_up():
    m = _measure(Params(N=100, mu=0.55, nu=0.65, seed=2))
    ke, cm, fl = m.kinetic_energy, m.kinetic_energy_cm, m.kinetic_energy_fluct
    assert ke == pytest.approx(cm + fl, rel=1e-9)
    assert fl > 0 and cm > 0
    assert all(isinstance(x, float) for x in (ke, m.kinetic_energy_err, m.window_density_err))
    assert m.window_density == pytest.approx(100.0, rel=0.1)  # rho in a window L/10


def test_results_depend_on_g_and_rho_only_through_the_units():
    """Velocity unit sqrt(g/rho), time unit 1/sqrt(rho g): the same dimensionless system
    at two (g, rho) gives the same mean velocity in units of sqrt(g/rho)."""
    scaled = []
    for g, rho in [(0.01, 100.0), (0.5, 2.0)]:
        vs, ts = math.sqrt(g / rho), 1 / math.sqrt(rho * g)
        p = Params(N=100, rho=rho, g=g, mu=0.3, nu=0.85, seed=7,
                   velocities=Uniform(0.0, 100 * vs))
        m = _measure(p, t_therm=200 * ts, duration=5000 * ts, sample_dt=0.1 * ts)
        scaled.append((m.mean_velocity / vs, m.mean_velocity_err / vs))
    (a, ea), (b, eb) = scaled
    assert abs(a - b) <= 3 * math.hypot(ea, eb) + 1e-9 * abs(a)


def test_velocity_histogram_is_a_density():
    m = _measure(Params(N=100, mu=0.55, nu=0.65, seed=2), histogram_bins=60)
    h = m.velocity_histogram
    assert h.dims == ("population", "velocity")
    width = h.attrs["bin_width"]
    assert float(h.sel(population="all").sum()) * width == pytest.approx(1.0)
    parts = h.sel(population="last_below") + h.sel(population="last_above")
    np.testing.assert_allclose(parts.values, h.sel(population="all").values)


def test_series_as_xarray_with_units():
    m = _measure(Params(N=50, rho=100, mu=0.55, nu=0.65, seed=2), duration=100.0,
                 keep_series=True)
    ds = m.series
    assert ds.sizes["time"] == m.samples == 1000
    assert ds["v_av"].attrs["units"] == "length/time"
    assert float(ds["v_av"].mean()) == pytest.approx(m.mean_velocity, rel=0.05)


def test_measurement_errors():
    with pytest.raises(ParameterError, match="sample_dt"):
        Measurement(sample_dt=-1.0)
    with pytest.raises(ParameterError, match="compute"):
        _ = Measurement().flow_rate
    with pytest.raises(ParameterError, match="no histogram"):
        _ = _measure(Params(N=20, mu=0.5, nu=0.6), duration=10.0).velocity_histogram
    with pytest.raises(ParameterError, match="fewer than 2 samples"):
        Measurement(sample_dt=1.0).compute(Simulation(Params(N=20, mu=0.5, nu=0.6)), 1.0)


def test_run_experiment_auto_thermalization_and_error_keys():
    r = run_experiment(Params(N=100, mu=0.55, nu=0.65, seed=3), "auto", 2000.0)
    assert r.steady and r.t_steady <= r.t_therm
    assert r.flow_rate_err == pytest.approx(100 * r.mean_velocity_err)
    d = r.to_dict()
    assert {"mean_velocity_err", "flow_rate_err", "t_therm"} <= d.keys()
