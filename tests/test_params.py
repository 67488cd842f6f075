"""Parameter validation and initial conditions."""

import math

import numpy as np
import pytest

from grainpipe import Constant, Given, Normal, ParameterError, Params, Uniform, initial_state
from grainpipe.params import parse_velocities


def test_defaults_are_the_papers():
    p = Params(N=100, mu=0.55, nu=0.65)
    assert (p.L, p.g, p.d, p.rho) == (1.0, 0.01, 0.0, 100.0)
    assert p.velocities == Uniform(0.0, 1.0)
    assert p.positions == "equidistant"


def test_density_instead_of_length():
    p = Params(N=1000, rho=100, mu=0.3, nu=0.5)
    assert p.L == pytest.approx(10.0) and p.rho == 100.0
    assert Params(N=1000, L=10.0, mu=0.3, nu=0.5) == p
    assert Params(N=1000, L=10.0, rho=100.0, mu=0.3, nu=0.5).L == 10.0
    with pytest.raises(ParameterError, match="disagree"):
        Params(N=1000, L=5.0, rho=100.0, mu=0.3, nu=0.5)


@pytest.mark.parametrize("kwargs,match", [
    ({"mu": 1.5}, "mu must be <= 1"),
    ({"mu": -0.1}, "mu must be >= 0"),
    ({"nu": 2}, "nu must be <= 1"),
    ({"mu": math.nan}, "mu must be finite"),
    ({"nu": math.inf}, "nu must be finite"),
    ({"mu": "0.5"}, "mu must be a real number"),
    ({"N": 1}, "N .* must be >= 2"),
    ({"N": 10.5}, "must be an integer"),
    ({"N": True}, "must be an integer"),
    ({"L": 0.0}, "L .* must be > 0"),
    ({"L": -1.0}, "must be > 0"),
    ({"rho": 0.0}, "rho .* must be > 0"),
    ({"g": -0.01}, "g .* must be >= 0"),
    ({"d": -0.1}, "d .* must be >= 0"),
    ({"d": 0.01}, r"N\*d = .* must be < L"),
    ({"seed": -1}, "seed must be >= 0"),
    ({"positions": "grid"}, "positions must be one of"),
    ({"velocities": "gauss:0,1"}, "unknown velocity distribution"),
    ({"velocities": "uniform:1"}, "takes 2 number"),
    ({"velocities": "uniform:1,0"}, "low <= high"),
    ({"velocities": "normal:0,-1"}, "std must be >= 0"),
    ({"velocities": [0.0] * 99}, "99 initial velocities given for N=100"),
    ({"velocities": [math.nan] * 100}, "must be finite"),
    ({"positions": list(np.linspace(0, 0.99, 99))}, r"shape \(100,\)"),
    ({"positions": list(np.linspace(0, 1.0, 100))}, r"in \[0, L"),
    ({"positions": list(np.linspace(0, 0.5, 100))[::-1]}, "must increase"),
    ({"t_c": -1e-9}, "t_c .* must be >= 0"),
    ({"mu": 0.0, "t_c": 0.0}, "mu=0 makes every contact permanent"),
    ({"tc_rule": "nu"}, "tc_rule must be one of elastic, mu"),
])
def test_bad_parameters_are_rejected_with_the_value(kwargs, match):
    args = {"N": 100, "mu": 0.5, "nu": 0.6} | kwargs
    with pytest.raises(ParameterError, match=match):
        Params(**args)


def test_mu_zero_is_allowed_with_the_tc_model():
    assert Params(N=10, mu=0.0, nu=0.5, t_c=1e-6).mu == 0.0


def test_nu_one_warns():
    with pytest.warns(UserWarning, match="no steady state"):
        Params(N=10, mu=0.5, nu=1.0)


def test_velocity_specs():
    assert parse_velocities("uniform:-1,2") == Uniform(-1.0, 2.0)
    assert parse_velocities("normal:0.5,0.1") == Normal(0.5, 0.1)
    assert parse_velocities("constant:-0.25") == Constant(-0.25)
    assert parse_velocities([1, 2, 3]) == Given((1.0, 2.0, 3.0))
    assert parse_velocities("uniform") == Uniform()


def test_initial_state_equidistant_and_seeded():
    p = Params(N=5, mu=0.5, nu=0.6, L=2.0, seed=3)
    x, v = initial_state(p)
    np.testing.assert_allclose(x, [0, 0.4, 0.8, 1.2, 1.6])
    assert np.all((v >= 0) & (v <= 1))
    x2, v2 = initial_state(p)
    np.testing.assert_array_equal(x, x2)
    np.testing.assert_array_equal(v, v2)
    assert not np.array_equal(v, initial_state(p.replace(seed=4))[1])


def test_initial_state_random_positions_respect_diameter():
    p = Params(N=50, mu=0.5, nu=0.6, L=1.0, d=0.015, seed=9, positions="random")
    x, _ = initial_state(p)
    gaps = np.append(np.diff(x), x[0] + p.L - x[-1])
    assert np.all(gaps >= p.d) and x.min() >= 0 and x.max() < p.L


@pytest.mark.parametrize("spec,check", [
    ("normal:-1,0.5", lambda v: abs(v.mean() + 1) < 0.1 and abs(v.std() - 0.5) < 0.1),
    ("constant:0.3", lambda v: np.all(v == 0.3)),
    ("uniform:2,3", lambda v: v.min() >= 2 and v.max() <= 3),
])
def test_velocity_distributions(spec, check):
    _, v = initial_state(Params(N=400, mu=0.5, nu=0.6, velocities=spec))
    assert check(v)


def test_round_trip_through_dict():
    p = Params(N=7, mu=0.5, nu=0.6, rho=3.5, d=0.01, seed=2, positions="random",
               velocities=[0.1] * 7, t_c=1e-9)
    assert Params.from_dict(p.to_dict()) == p
    with pytest.raises(ParameterError, match="unknown parameter"):
        Params.from_dict(p.to_dict() | {"gravity": 1})


def test_replace_keeps_density_when_N_changes():
    p = Params(N=100, mu=0.5, nu=0.6, rho=100)
    q = p.replace(N=400)
    assert q.rho == 100 and q.L == pytest.approx(4.0)


def test_natural_units():
    p = Params(N=100, mu=0.5, nu=0.6, L=1.0, g=0.01)
    assert p.velocity_scale == pytest.approx(0.01)
    assert p.time_scale == pytest.approx(1.0)
