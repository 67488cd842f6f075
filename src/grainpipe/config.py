"""TOML configuration files: read, check against the allowed keys, merge with defaults.

Keys are the command-line option names with ``_`` or ``-`` (``t_therm`` or ``t-therm``).
Unknown keys are rejected, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .params import DEFAULT_T_C, TC_RULES

__all__ = ["RUN_KEYS", "SWEEP_KEYS", "load_config", "resolve"]

TC_HELP = ("TC-model duration t_c in natural time units 1/sqrt(rho g): a collision within "
           "t_c of either grain's previous one is regularised (see --tc-rule); 0 = off, the "
           "strictly exact model (an inelastic collapse then stops the run, exit status 3)")
TC_RULE_HELP = (f"what the TC model does to such a collision: {' or '.join(TC_RULES)}; "
                "elastic: mu = nu = 1 (Luding & McNamara); mu: mu = 1, the wall's nu kept")

#: key -> (type description, default, help) for ``grainpipe run``
RUN_KEYS: dict[str, tuple[str, Any, str]] = {
    "mu": ("real", None, "grain-grain restitution coefficient, in [0, 1] (required)"),
    "nu": ("real", None, "grain-wall restitution coefficient, in [0, 1] (required)"),
    "grains": ("int", 100, "number of grains N"),
    "length": ("real", None, "pipe length L (default 1, or N/density)"),
    "density": ("real", None, "number density rho = N/L, instead of length"),
    "gravity": ("real", 0.01, "gravitational acceleration g"),
    "diameter": ("real", 0.0, "grain diameter d (contact at separation d)"),
    "seed": ("int", 1, "seed of the initial condition"),
    "positions": ("str", "equidistant", "initial positions: equidistant or random"),
    "velocities": ("str", "uniform:0,1",
                   "initial velocities: uniform:LOW,HIGH, normal:MEAN,STD or constant:V"),
    "tc": ("real", DEFAULT_T_C, TC_HELP),
    "tc_rule": ("str", "elastic", TC_RULE_HELP),
    "t_therm": ("real|auto", "auto", "thermalization time, discarded, or 'auto' to detect "
                "the end of the transient (MSER on v_av and collision rate)"),
    "t_therm_max": ("real", None, "budget of the automatic thermalization: no measurement "
                    "window starts later (default 1e5 natural time units 1/sqrt(rho g))"),
    "t_run": ("real", 5000.0, "measurement time (longer if windows drift, see the docs)"),
    "sample_dt": ("real", None, "sampling interval of the measurement and recording "
                  "(default 0.1/sqrt(rho g))"),
    "record": ("str", None, "stream snapshots of the measurement to this netCDF file"),
}


#: key -> (type, default, help) for ``grainpipe sweep``
SWEEP_KEYS: dict[str, tuple[str, Any, str]] = {
    "mu": ("range", None, "grain-grain restitution values: START:STOP:STEP (stop included) "
           "or a comma list (required)"),
    "nu": ("range", None, "grain-wall restitution values, as --mu (required)"),
    "grains": ("int", 400, "number of grains at every point"),
    "asymptotic": ("bool", False, "instead of --grains: double N from 500 up to 4000 at "
                   "fixed density until N_w and the flow rate converge (the paper's method)"),
    "density": ("real", 100.0, "number density rho = N/L"),
    "gravity": ("real", 0.01, "gravitational acceleration g"),
    "t_run": ("real", 2000.0, "measurement time per point (thermalization is detected)"),
    "tc": ("real", DEFAULT_T_C, TC_HELP),
    "tc_rule": ("str", "elastic", TC_RULE_HELP),
    "seeds": ("int", 1, "replicas per point (seeds derived from the point)"),
    "seed": ("int", 1, "base seed"),
    "out": ("str", None, "netCDF file of the results (required)"),
    "workers": ("int", None, "local processes (default: all cores)"),
    "scheduler": ("str", None, "address of a running Dask scheduler, e.g. tcp://host:8786"),
    "dask_local": ("int", None, "start a Dask LocalCluster with this many workers"),
}


def _check_type(key: str, value: Any, kind: str, where: str) -> Any:
    if kind == "real|auto" and value == "auto":
        return value
    if kind == "range":
        if isinstance(value, str) or (isinstance(value, list) and all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in value)):
            return value
        raise ConfigError(f"{where}: {key} must be 'START:STOP:STEP', 'a,b,c' or a list of "
                          f"numbers, got {value!r}")
    if kind == "bool":
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where}: {key} must be true or false, got {value!r}")
    if kind in ("real", "real|auto"):
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if ok and not math.isfinite(value):
            raise ConfigError(f"{where}: {key} must be finite, got {value!r}")
    elif kind == "int":
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, str)
    if not ok:
        what = {"real": "a number", "real|auto": "a number or 'auto'", "int": "an integer",
                "str": "a string"}[kind]
        raise ConfigError(f"{where}: {key} must be {what}, got {value!r}")
    return value


def load_config(path: str | Path, keys: dict[str, tuple[str, Any, str]]) -> dict[str, Any]:
    """Read a TOML file and check its keys and value types against ``keys``.

    Raises
    ------
    ConfigError
        If the file is missing, is not valid TOML, or holds an unknown key or a value of
        the wrong type.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"config file {str(path)!r} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {str(path)!r} is a directory") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read config file {str(path)!r}: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {str(path)!r} is not valid TOML: {exc}") from None
    out: dict[str, Any] = {}
    for raw_key, value in data.items():
        key = raw_key.replace("-", "_")
        if key not in keys:
            raise ConfigError(
                f"{path}: unknown key {raw_key!r}; allowed: {', '.join(sorted(keys))}")
        out[key] = _check_type(raw_key, value, keys[key][0], str(path))
    return out


def resolve(keys: dict[str, tuple[str, Any, str]], config: dict[str, Any],
            cli: dict[str, Any]) -> dict[str, Any]:
    """Defaults, overridden by the config file, overridden by options given on the CLI."""
    values = {key: spec[1] for key, spec in keys.items()}
    values.update(config)
    values.update({k: v for k, v in cli.items() if v is not None})
    return values
