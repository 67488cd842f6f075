"""TOML configuration files: read, check against the allowed keys, merge with defaults.

The keys of an entry point (``run``, ``sweep``, ...) are those of :mod:`grainpipe.schema`:
the command-line option names with ``_`` or ``-`` (``t_therm`` or ``t-therm``), plus the
older spellings the schema still accepts (``tc`` for ``t_c``). Unknown keys are rejected,
so a typo never silently falls back to a default.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .schema import Spec, entry

__all__ = ["keys", "load_config", "model_kwargs", "resolve"]


def keys(entry_point: str) -> dict[str, Spec]:
    """The parameters of ``entry_point`` by key (:func:`grainpipe.schema.entry`)."""
    return entry(entry_point)


def _check_type(key: str, value: Any, kind: str, where: str) -> Any:
    if kind == "real|auto" and value == "auto":
        return value
    if kind == "range":
        if isinstance(value, str) or (isinstance(value, list) and all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in value)):
            return value
        raise ConfigError(f"{where}: {key} must be 'START:STOP:STEP', 'a,b,c' or a list of "
                          f"numbers, got {value!r}")
    if key in ("drag", "floor") and isinstance(value, int | float) \
            and not isinstance(value, bool):
        return repr(float(value))  # drag = 0.5 is GAMMA alone; floor = 0.8 its E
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


def load_config(path: str | Path, entry_point: str) -> dict[str, Any]:
    """Read a TOML file and check its keys and value types against ``entry_point``'s.

    Raises
    ------
    ConfigError
        If the file is missing, is not valid TOML, or holds an unknown key or a value of
        the wrong type.
    """
    specs = keys(entry_point)
    aliases = {a: s.key for s in specs.values() for a in s.aliases}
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
        key = aliases.get(key, key)
        if key not in specs:
            raise ConfigError(
                f"{path}: unknown key {raw_key!r}; allowed: {', '.join(sorted(specs))}")
        out[key] = _check_type(raw_key, value, specs[key].kind, str(path))
    return out


def resolve(entry_point: str, config: dict[str, Any], cli: dict[str, Any]) -> dict[str, Any]:
    """Defaults of ``entry_point``, overridden by the config file, overridden by options
    given on the command line (``None``: not given)."""
    values = {key: spec.default_for(entry_point) for key, spec in keys(entry_point).items()}
    values.update(config)
    values.update({k: v for k, v in cli.items() if v is not None})
    for name in ("mu", "nu"):  # a restitution law replaces the constant: its E is mu / nu
        law = values.get(name + "_law")
        if entry_point != "sweep" and name in values and values[name] is None \
                and law not in (None, "constant"):
            from .laws import parse_law

            values[name] = parse_law(law, name + "_law").e
    return values


def model_kwargs(values: dict[str, Any]) -> dict[str, Any]:
    """The ``Params`` keyword arguments among resolved ``values`` (keys to Python names)."""
    from .schema import SPECS

    return {s.attr: values[s.key] for s in SPECS if s.attr and s.key in values
            and s.kind != "range"}
