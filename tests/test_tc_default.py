"""The TC model is on by default, everywhere, with t_c in natural time units."""

import json
import math

import pytest

from grainpipe import CollapseError, Params, Simulation
from grainpipe import _kernel as K
from grainpipe.benchmark import bench_kernel
from grainpipe.cli import build_parser, main
from grainpipe.config import keys, resolve
from grainpipe.params import DEFAULT_T_C
from grainpipe.points import asymptotic_point, measure_point
from grainpipe.sweep import SweepSpec


def _default(func, name):
    import inspect

    return inspect.signature(func).parameters[name].default


def test_one_default_for_every_entry_point():
    assert Params(N=10, mu=0.5, nu=0.9).t_c == DEFAULT_T_C == 1e-9
    assert keys("run")["t_c"].default == keys("sweep")["t_c"].default == DEFAULT_T_C
    assert SweepSpec(mu=(0.5,), nu=(0.9,)).t_c == DEFAULT_T_C
    for func in (measure_point, asymptotic_point, bench_kernel):
        assert _default(func, "t_c") == DEFAULT_T_C, func.__name__
    for entry_point in ("run", "sweep", "bench", "animate"):
        assert resolve(entry_point, {}, {})["t_c"] == DEFAULT_T_C, entry_point
    parser = build_parser()
    args = parser.parse_args(["bench", "--tc", "3e-9"])  # the older spelling still works
    assert args.t_c == 3e-9


@pytest.mark.parametrize("rho,g,unit", [(100.0, 0.01, 1.0), (4.0, 0.01, 5.0),
                                        (1.0, 4.0, 0.5), (100.0, 0.0, 1.0)])
def test_t_c_is_in_natural_time_units(rho, g, unit):
    p = Params(N=100, mu=0.5, nu=0.9, rho=rho, g=g, t_c=2e-9)
    assert p.time_unit == pytest.approx(unit)
    assert p.t_c_abs == pytest.approx(2e-9 * unit)
    assert Simulation(p).pf[K.P_TC] == p.t_c_abs


def test_run_json_and_recording_name_the_regularisation(tmp_path, capsys):
    import xarray as xr

    rec = tmp_path / "r.nc"
    main(["run", "--mu", "0.5", "--nu", "0.9", "--grains", "100", "--t-therm", "20",
          "--t-run", "20", "--seed", "1", "--json", "--record", str(rec), "--no-waves"])
    r = json.loads(capsys.readouterr().out)
    assert r["t_c"] == DEFAULT_T_C and r["tc_rule"] == "elastic"
    assert r["elastic_events"] > 0  # seed 1 collapses without it (tests/test_collapse.py)
    with xr.open_dataset(rec) as ds:
        assert ds.attrs["t_c"] == DEFAULT_T_C and ds.attrs["tc_rule"] == "elastic"
        assert ds.attrs["t_c_abs"] == pytest.approx(DEFAULT_T_C)
        assert ds.attrs["elastic_events"] == r["elastic_events"]


def test_tc_zero_keeps_the_exact_model_and_its_collapse_error():
    with pytest.raises(CollapseError) as info:
        Simulation(Params(N=100, mu=0.5, nu=0.9, seed=1, t_c=0.0)).run(100.0)
    assert info.value.suggested_t_c >= DEFAULT_T_C


@pytest.mark.parametrize("t_c,typical", [(1e-9, 1.0), (1e-9, 1e-12), (3e-7, 50.0),
                                         (0.0, 1e-10), (0.0, 1e6)])
def test_a_collapse_never_suggests_a_t_c_at_or_below_the_one_in_use(t_c, typical):
    err = CollapseError(1.0, 10**6, (1, 2), 1e-20, typical, 10_000, t_c, 1.0)
    assert err.suggested_t_c > t_c and err.suggested_t_c >= DEFAULT_T_C
    assert f"--t-c {err.suggested_t_c:g}" in str(err)
    assert ("with the TC model on" in str(err)) == (t_c > 0)
    # one significant digit, rounded up from the estimate
    mantissa = err.suggested_t_c / 10 ** math.floor(math.log10(err.suggested_t_c))
    assert mantissa == pytest.approx(round(mantissa))


def test_mu_rule_keeps_the_walls_dissipation():
    # a large t_c regularises most collisions; with rule "mu" momentum is still lost to
    # the wall in them, with "elastic" it is not
    base = dict(N=50, mu=0.4, nu=0.7, seed=2, t_c=5.0)
    loss = {}
    for rule in ("elastic", "mu"):
        sim = Simulation(Params(**base, tc_rule=rule))
        P0 = sim.momentum
        sim.run(200.0)
        assert sim.elastic_events > 0.5 * sim.events
        p = sim.params
        lhs = sim.momentum - P0
        rhs = -p.N * p.g * sim.time - sim.momentum_loss
        assert lhs == pytest.approx(rhs, rel=1e-9, abs=1e-9)  # the momentum identity
        loss[rule] = sim.momentum_loss
    assert abs(loss["mu"]) > 10 * abs(loss["elastic"])
