"""Every parameter is declared once (grainpipe.schema) and appears, with the same name and
default, in Params, the config keys, each command-line parser and the outputs."""

import dataclasses
import inspect

import pytest

from grainpipe import Params, schema
from grainpipe.benchmark import bench_kernel
from grainpipe.cli import build_parser
from grainpipe.config import keys, load_config, resolve
from grainpipe.experiment import RunResult
from grainpipe.io import metadata
from grainpipe.params import parse_velocities
from grainpipe.points import measure_point
from grainpipe.sweep import SweepSpec

PARAMS_FIELDS = {f.name: f for f in dataclasses.fields(Params)}
RESULT_FIELDS = {f.name for f in dataclasses.fields(RunResult)}
SWEEP_FIELDS = {f.name: f for f in dataclasses.fields(SweepSpec)}
REQUIRED_ARGS = {"run": ["--mu", "0.3", "--nu", "0.8"],
                 "sweep": ["--mu", "0.3", "--nu", "0.8", "--out", "x.nc"],
                 "bench": [], "animate": ["--mu", "0.3", "--nu", "0.8", "--out", "a.gif"]}


def _subparser(name):
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return action.choices[name]


def _field_default(f):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


@pytest.mark.parametrize("spec", schema.SPECS, ids=lambda s: s.key)
def test_every_model_parameter_is_a_params_field_with_the_same_default(spec):
    if spec.attr is None:
        return
    assert spec.attr in PARAMS_FIELDS, spec.attr
    default = _field_default(PARAMS_FIELDS[spec.attr])
    expected = spec.default_for("params")
    if spec.key == "velocities":
        assert default == parse_velocities(expected)
    else:
        assert default == expected, spec.key


@pytest.mark.parametrize("entry_point", schema.ENTRY_POINTS)
def test_every_parameter_of_an_entry_point_is_an_option_and_a_config_key(entry_point,
                                                                       tmp_path):
    specs = keys(entry_point)
    assert specs, entry_point
    sub = _subparser(entry_point)
    options = {s: a for a in sub._actions for s in a.option_strings}
    defaults = resolve(entry_point, {}, {})
    parsed = vars(build_parser().parse_args([entry_point, *REQUIRED_ARGS[entry_point]]))
    for key, spec in specs.items():
        assert spec.flag in options, (entry_point, spec.flag)
        action = options[spec.flag]
        assert action.dest == key
        default = spec.default_for(entry_point)
        assert defaults[key] == default, (entry_point, key)
        if entry_point in spec.required:
            assert "(required)" in action.help
        elif default is not None:
            assert f"(default {default})" in action.help, (entry_point, key)
        assert key in parsed  # the option lands where the commands read it
        if entry_point in ("run", "sweep"):  # the entry points with config files
            cfg = tmp_path / f"{entry_point}-{key}.toml"
            value = {"real": "1.0", "int": "2", "str": '"elastic"', "range": '"0.1,0.2"',
                     "bool": "true", "real|auto": '"auto"'}[spec.kind]
            cfg.write_text(f"{key} = {value}\n")
            assert key in load_config(cfg, entry_point)
            for alias in spec.aliases:
                cfg.write_text(f"{alias} = {value}\n")
                assert key in load_config(cfg, entry_point)


def test_outputs_spell_the_parameters_as_the_schema(tmp_path):
    run_keys = set(keys("run"))
    assert run_keys <= RESULT_FIELDS, run_keys - RESULT_FIELDS
    attrs = metadata(Params(N=10, mu=0.5, nu=0.8))
    model = {s.key for s in schema.SPECS if s.attr}
    assert model <= set(attrs), model - set(attrs)
    r = bench_kernel(20, events=100)
    assert set(keys("bench")) <= set(r), set(keys("bench")) - set(r)
    spec = SweepSpec(mu=(0.3,), nu=(0.8,))
    spelled = set(spec.to_dict())
    sweep_model = {k for k, s in keys("sweep").items() if s.kind != "range" and k not in
                   ("asymptotic", "out", "workers", "scheduler", "dask_local")}
    assert sweep_model <= spelled, sweep_model - spelled


def test_sweep_spec_and_the_point_function_share_the_sweep_defaults():
    specs = keys("sweep")
    pairs = {"N": "grains", "rho": "density", "g": "gravity", "t_run": "t_run", "t_c": "t_c",
             "tc_rule": "tc_rule", "seeds": "seeds", "seed": "seed",
             "t_therm_max": "t_therm_max"}
    for field, key in pairs.items():
        assert _field_default(SWEEP_FIELDS[field]) == specs[key].default_for("sweep"), key
    sig = inspect.signature(measure_point).parameters
    for arg, key in (("rho", "density"), ("g", "gravity"), ("t_run", "t_run"),
                     ("t_c", "t_c"), ("tc_rule", "tc_rule"), ("seed", "seed")):
        assert sig[arg].default == specs[key].default_for("sweep"), arg


def test_one_declaration_validates_params_the_sweep_and_the_cli(capsys):
    from grainpipe import ParameterError
    from grainpipe.cli import main

    with pytest.raises(ParameterError, match=r"t_c \(TC model duration\) must be >= 0"):
        Params(N=10, mu=0.5, nu=0.8, t_c=-1.0)
    with pytest.raises(ParameterError, match=r"t_c \(TC model duration\) must be >= 0"):
        SweepSpec(mu=(0.3,), nu=(0.8,), t_c=-1.0)
    with pytest.raises(SystemExit):
        main(["run", "--mu", "0.5", "--nu", "0.8", "--t-c", "-1"])
    assert "t_c (TC model duration) must be >= 0" in capsys.readouterr().err
