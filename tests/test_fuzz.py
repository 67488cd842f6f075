"""Property-based fuzzing of the command line and the config parser: any input ends in
success or a one-line error with exit status 2 (3 for a collapse), never a traceback."""

import contextlib
import io
import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from grainpipe import GrainpipeError, Params
from grainpipe.cli import main
from grainpipe.config import keys, load_config, model_kwargs, resolve

RUN_KEYS = keys("run")

NUMBERS = ["0", "1", "-1", "0.5", "1.5", "nan", "inf", "-inf", "1e308", "x", "", "0.3",
           "0.85", "2", "1e-9"]
OPTIONS = {
    "--mu": NUMBERS, "--nu": NUMBERS, "--grains": ["2", "10", "1", "0", "-5", "3.5", "x"],
    "--length": NUMBERS, "--density": NUMBERS, "--gravity": NUMBERS,
    "--diameter": NUMBERS, "--seed": ["0", "1", "-1", "x"],
    "--velocities": ["uniform:0,1", "normal:0,1", "constant:1", "gauss", "uniform:1",
                     "uniform:a,b", "normal:0,-1"],
    "--positions": ["equidistant", "random", "grid"], "--tc": NUMBERS,
    "--t-therm": ["0", "1", "auto", "-1", "nan", "x"], "--t-run": ["1", "0", "-1", "nan", "x"],
    "--sample-dt": ["0.1", "0", "-1", "nan", "x"],
}

option_lists = st.lists(st.sampled_from(sorted(OPTIONS)), max_size=6, unique=True).flatmap(
    lambda flags: st.tuples(*(st.sampled_from(OPTIONS[f]) for f in flags)).map(
        lambda values, flags=flags: [x for pair in zip(flags, values, strict=True)
                                     for x in pair]))


@settings(max_examples=120, deadline=None)
@given(argv=option_lists)
def test_cli_run_never_tracebacks(argv):
    # keep every valid run small and short
    base = ["run", "--grains", "10", "--t-therm", "1", "--t-run", "2", "--sample-dt", "0.5",
            "--no-waves", "--quiet", "--json"]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(base + argv)
        except SystemExit as exc:
            code = exc.code
    err = err.getvalue()
    assert code in (0, 2, 3), (argv, code, err)
    if code:
        lines = [ln for ln in err.splitlines() if not ln.startswith("grainpipe: warning")]
        assert len(lines) == 1 and "Traceback" not in err, err
        assert lines[0].startswith(("grainpipe: error", "grainpipe run: error"))
    else:
        json.loads(out.getvalue())


toml_values = st.one_of(st.integers(-10, 10**6), st.floats(allow_nan=True),
                        st.text(max_size=8), st.booleans(),
                        st.lists(st.integers(), max_size=3))
toml_keys = st.sampled_from([*sorted(RUN_KEYS), "t-run", "grain", "Mu", "speed"])


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else
                                            "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return '"' + v.replace("\\\\", "\\\\\\\\").replace('"', '\\\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(str(x) for x in v) + "]"
    return str(v)


@settings(max_examples=200, deadline=None)
@given(entries=st.dictionaries(toml_keys, toml_values, max_size=6))
def test_config_parser_only_raises_grainpipe_errors(tmp_path_factory, entries):
    path = tmp_path_factory.mktemp("cfg") / "run.toml"
    path.write_text("".join(f"{k} = {_toml_value(v)}\n" for k, v in entries.items()))
    try:
        cfg = load_config(path, "run")
        values = resolve("run", cfg, {})
        if values["mu"] is None or values["nu"] is None:
            return
        Params(**model_kwargs(values))
    except GrainpipeError as exc:
        assert str(exc) and "\n" not in str(exc)


@pytest.mark.parametrize("text", ["\x00\x01", "mu = [1, 2\n", "= 3\n", "[table]\nmu=1\n"])
def test_garbage_config_files(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(GrainpipeError):
        load_config(path, "run")
