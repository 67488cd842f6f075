"""The command line: JSON output, config files, and one-line errors with exit status 2."""

import json
import subprocess
import sys

import pytest

from grainpipe.cli import main

RUN = ["run", "--mu", "0.55", "--nu", "0.65", "--grains", "100", "--length", "1",
       "--gravity", "0.01", "--seed", "1", "--t-therm", "100", "--t-run", "500"]
RUN_KEYS = {"mu", "nu", "grains", "length", "gravity", "seed", "t_therm", "t_run", "events",
            "mean_velocity", "flow_rate", "collision_rate", "wall_s", "mean_velocity_err",
            "flow_rate_err", "t_steady", "steady", "cross_section_flux"}


def _json(capsys, argv):
    assert main(argv) == 0
    out = capsys.readouterr().out
    return json.loads(out)


def test_run_json_has_the_documented_keys(capsys):
    r = _json(capsys, [*RUN, "--json"])
    assert RUN_KEYS <= r.keys()
    assert (r["mu"], r["nu"], r["grains"], r["seed"]) == (0.55, 0.65, 100, 1)
    assert r["flow_rate"] == pytest.approx(-100 * r["mean_velocity"])
    assert r["mean_velocity"] < 0 < r["events"]
    assert r["collision_rate"] == pytest.approx(2 * r["events"] / (100 * 500))


def test_run_detects_thermalization_by_default(capsys):
    r = _json(capsys, ["run", "--mu", "0.55", "--nu", "0.65", "--t-run", "500", "--json"])
    assert r["steady"] is True and 0 < r["t_steady"] <= r["t_therm"]
    r2 = _json(capsys, ["run", "--mu", "0.55", "--nu", "0.65", "--t-run", "500",
                        "--t-therm", "auto", "--json"])
    assert r2["t_therm"] == r["t_therm"] and r2["events"] == r["events"]


def test_run_records(tmp_path, capsys):
    path = tmp_path / "r.nc"
    r = _json(capsys, [*RUN, "--record", str(path), "--sample-dt", "0.5", "--json"])
    assert r["record"] == str(path) and r["sample_dt"] == 0.5
    import xarray as xr

    with xr.open_dataset(path) as ds:
        assert ds.sizes["time"] == 1000 and ds.attrs["seed"] == 1
    with pytest.raises(SystemExit) as info:
        main([*RUN, "--record", str(path), "--json"])
    assert info.value.code == 2 and "exists" in capsys.readouterr().err


def test_run_is_deterministic_and_density_option(capsys):
    a = _json(capsys, [*RUN, "--json"])
    b = _json(capsys, [*RUN, "--json"])
    assert a["events"] == b["events"] and a["mean_velocity"] == b["mean_velocity"]
    c = _json(capsys, ["run", "--mu", "0.55", "--nu", "0.65", "--grains", "200",
                       "--density", "100", "--t-therm", "10", "--t-run", "10", "--json"])
    assert c["length"] == pytest.approx(2.0)


def test_run_human_summary(capsys):
    assert main([*RUN, "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "flow rate" in out and "collision rate" in out


def test_config_file_and_override(tmp_path, capsys):
    cfg = tmp_path / "run.toml"
    cfg.write_text('mu = 0.55\nnu = 0.65\ngrains = 50\nt-therm = 10.0\nt_run = 20\n')
    r = _json(capsys, ["run", "--config", str(cfg), "--json"])
    assert (r["grains"], r["t_therm"], r["t_run"]) == (50, 10.0, 20.0)
    r = _json(capsys, ["run", "--config", str(cfg), "--grains", "30", "--json"])
    assert r["grains"] == 30


@pytest.mark.parametrize("text,match", [
    ("mu = 0.5\nnu = 0.6\ngrain = 10\n", "unknown key 'grain'"),
    ("mu = 'fast'\nnu = 0.6\n", "mu must be a number"),
    ("mu = 0.5\nnu = 0.6\ngrains = 1.5\n", "grains must be an integer"),
    ("mu = 0.5\nnu = \n", "not valid TOML"),
    ("mu = 0.5\nnu = nan\n", "nu must be finite"),
    ("mu = 0.5\nnu = 0.6\nt_therm = 'later'\n", "t_therm must be a number or 'auto'"),
])
def test_bad_config_files(tmp_path, capsys, text, match):
    cfg = tmp_path / "run.toml"
    cfg.write_text(text)
    with pytest.raises(SystemExit) as info:
        main(["run", "--config", str(cfg), "--json"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.parametrize("argv,match", [
    (["run", "--mu", "1.5", "--nu", "0.5"], "mu must be <= 1"),
    (["run", "--mu", "nan", "--nu", "0.5"], "mu must be finite"),
    (["run", "--mu", "abc", "--nu", "0.5"], "invalid float value: 'abc'"),
    (["run", "--nu", "0.5"], "--mu is required"),
    (["run", "--mu", "0.5", "--nu", "0.6", "--grains", "1"], "must be >= 2"),
    (["run", "--mu", "0.5", "--nu", "0.6", "--diameter", "0.5"], "grains do not fit"),
    (["run", "--mu", "0.5", "--nu", "0.6", "--t-run", "0"], "t_run must be"),
    (["run", "--mu", "0.5", "--nu", "0.6", "--t-therm", "-1"], "t_therm must be"),
    (["run", "--mu", "0.5", "--nu", "0.6", "--t-therm", "soon"], "a number or 'auto'"),
    (["run", "--mu", "0.5", "--nu", "0.6", "--sample-dt", "0"], "sample_dt must be"),
    (["run", "--mu", "0.5", "--nu", "0.6", "--record", "/no/dir/x.nc"], "does not exist"),
    (["recover", "/no/such.nc"], "nothing to recover"),
    (["run", "--mu", "0", "--nu", "0.6", "--tc", "0"], "mu=0 makes every contact permanent"),
    (["run", "--mu", "0.5", "--nu", "0.6", "--velocities", "gauss"], "unknown velocity"),
    (["run", "--mu", "0.5", "--nu", "0.6", "--positions", "grid"], "invalid choice"),
    (["run", "--mu", "0.5", "--nu", "0.6", "--config", "/no/such.toml"], "does not exist"),
    (["run", "--mu", "0.5", "--nu", "0.6", "--length", "1", "--density", "50"], "disagree"),
    (["bench", "--events", "0"], "--events must be >= 1"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, argv, match):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert match in err, err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_collapse_exits_3_with_one_line(capsys):
    with pytest.raises(SystemExit) as info:
        main(["run", "--mu", "0.5", "--nu", "0.9", "--seed", "1", "--tc", "0", "--quiet"])
    assert info.value.code == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("grainpipe: error: inelastic collapse")


def test_bench_json(capsys):
    r = _json(capsys, ["bench", "--grains", "100", "--events", "20000", "--repeat", "2",
                       "--json"])
    assert {"events", "wall_s", "events_per_s"} <= r.keys()
    assert r["events"] == 20000 and r["events_per_s"] > 0
    assert r["prefetch_levels"] == 0 and r["lookahead"] is False  # small N: neither


def test_console_script_help_and_version():
    out = subprocess.run([sys.executable, "-m", "grainpipe", "run", "--help"],
                         capture_output=True, text=True, check=True).stdout
    for flag in ("--mu", "--nu", "--grains", "--density", "--t-therm", "--json", "--config",
                 "--tc"):
        assert flag in out
    out = subprocess.run([sys.executable, "-m", "grainpipe", "--version"],
                         capture_output=True, text=True, check=True).stdout
    assert out.startswith("grainpipe ")


@pytest.mark.parametrize("argv,match", [
    (["run", "--mu", "0.5", "--nu", "0.6", "--t-run", "10", "--record", "/proc/x.nc",
      "--quiet"], "cannot record"),
    (["sweep", "--mu", "0.5", "--nu", "0.6", "--grains", "10", "--t-run", "10",
      "--out", "/proc/x.nc", "--quiet"], "cannot write the sweep dataset"),
    (["atlas", "--out", "/proc/at", "--quiet"], "cannot create the output directory"),
    (["reproduce", "--out", "/proc/res", "--quiet"], "cannot create the output directory"),
    (["animate", "--mu", "0.3", "--nu", "0.8", "--frames", "2", "--duration", "1",
      "--out", "/proc/a.gif"], "grainpipe: error:"),
])
def test_unwritable_paths_are_one_line_errors(capsys, argv, match):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 4  # a file could not be written
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err
    assert len([ln for ln in err.splitlines() if "error" in ln]) == 1
