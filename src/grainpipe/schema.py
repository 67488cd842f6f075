"""One declaration per parameter: its names, type, defaults, range, unit and help.

Every model and run parameter is declared here once, as a :class:`Spec`. The rest of the
package derives from these declarations: the validation of :class:`~grainpipe.params.Params`
(ranges, error messages), the keys of config files, the options of every command-line
parser (``run``, ``sweep``, ``bench``, ``animate``, ``atlas``), :class:`~grainpipe.sweep.SweepSpec`,
:func:`~grainpipe.benchmark.bench_kernel`, and the keys of JSON output and netCDF
attributes. A parameter has

* ``key``: the one spelling outside Python, in CLI flags (``--`` + key with ``-`` for
  ``_``), config keys (``_`` or ``-``) and output keys;
* ``attr``: its Python name in :class:`~grainpipe.params.Params` where that differs (the
  paper's symbols: ``N``, ``L``, ``rho``, ``g``, ``d``), ``None`` for run parameters;
* one default for every entry point, or per entry point where one must differ (the
  grain number of a benchmark, the measurement time of a sweep point), shown by
  ``--help``.

Adding a parameter is one :class:`Spec` here plus its use (docs/contributing.md).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Any

from .errors import ParameterError

__all__ = ["ENTRY_POINTS", "SPECS", "Spec", "by_attr", "by_key", "check_real", "entry",
           "output_attrs"]

#: the entry points that take parameters (besides ``Params`` itself)
ENTRY_POINTS = ("run", "sweep", "bench", "animate")

#: default TC-model duration in natural time units (also ``params.DEFAULT_T_C``)
DEFAULT_T_C = 1e-9
TC_RULES = ("elastic", "mu")


@dataclass(frozen=True)
class Spec:
    """The declaration of one parameter.

    Attributes
    ----------
    key : str
        The one spelling of CLI flags, config keys and output keys.
    kind : str
        ``"int"``, ``"real"``, ``"real|auto"``, ``"str"``, ``"range"`` (values of a sweep
        axis) or ``"bool"`` (a flag).
    default : object
        The default of every entry point not in ``defaults`` (``None``: no default, or one
        computed from other parameters, as described in ``help``).
    help : str
        One line for ``--help`` (the default is appended).
    entries : tuple of str
        Entry points that take it (of :data:`ENTRY_POINTS`).
    attr : str, optional
        Python name in ``Params`` (model parameters); ``None`` for run parameters.
    label : str, optional
        How error messages name it (default: ``attr`` or ``key``).
    unit : str
        Unit, for the documentation and netCDF attributes.
    low, high : float, optional
        Allowed range; ``low_open`` / ``high_open`` exclude the bound.
    choices : tuple of str, optional
        Allowed values of a ``"str"`` parameter.
    defaults : dict
        Entry point -> default, where it differs from ``default``.
    required : tuple of str
        Entry points where it must be given.
    aliases : tuple of str
        Older spellings still accepted as CLI flags and config keys.
    """

    key: str
    kind: str
    default: Any
    help: str
    entries: tuple[str, ...]
    attr: str | None = None
    label: str | None = None
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    defaults: dict[str, Any] = field(default_factory=dict)
    required: tuple[str, ...] = ()
    aliases: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        """How error messages name the parameter."""
        return self.label or self.attr or self.key

    @property
    def flag(self) -> str:
        """The command-line option."""
        return "--" + self.key.replace("_", "-")

    def default_for(self, entry_point: str) -> Any:
        """The default at ``entry_point`` (``"params"`` for the Python API)."""
        return self.defaults.get(entry_point, self.default)

    def check(self, value: Any) -> Any:
        """``value`` validated against the declaration (a ParameterError naming it)."""
        if self.kind in ("real", "real|auto"):
            if self.kind == "real|auto" and value == "auto":
                return value
            return check_real(self.name, value, low=self.low, high=self.high,
                              low_open=self.low_open, high_open=self.high_open)
        if self.kind == "int":
            return check_int(self.name, value, low=self.low)
        if self.kind == "str" and self.choices is not None and value not in self.choices:
            raise ParameterError(f"{self.name} must be one of {', '.join(self.choices)}, "
                                 f"got {value!r}")
        return value


def check_real(name: str, value: Any, *, low: float | None = None, high: float | None = None,
               low_open: bool = False, high_open: bool = False) -> float:
    """``value`` as a finite float within the bounds, or a ParameterError naming it."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParameterError(f"{name} must be a real number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ParameterError(f"{name} must be finite, got {x!r}")
    if low is not None and (x < low or (low_open and x == low)):
        raise ParameterError(f"{name} must be {'>' if low_open else '>='} {low:g}, got {x!r}")
    if high is not None and (x > high or (high_open and x == high)):
        raise ParameterError(f"{name} must be {'<' if high_open else '<='} {high:g}, got {x!r}")
    return x


def check_int(name: str, value: Any, *, low: float | None = None) -> int:
    """``value`` as an int (a float with an integer value is accepted), at least ``low``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ParameterError(f"{name} must be an integer, got {value!r}")
    n = int(value)
    if low is not None and n < low:
        raise ParameterError(f"{name} must be >= {low:g}, got {n}")
    return n


_ALL = ("run", "sweep", "bench", "animate")

_MODEL_AND_RUN: tuple[Spec, ...] = (
    # ------------------------------------------------------------------ model
    Spec("mu", "real", None, "grain-grain restitution coefficient mu, in [0, 1] (or "
         "--mu-law)", _ALL,
         attr="mu", low=0.0, high=1.0, defaults={"bench": 0.5},
         required=("run", "sweep", "animate")),
    Spec("nu", "real", None, "grain-wall restitution coefficient nu, in [0, 1] (or "
         "--nu-law)", _ALL,
         attr="nu", low=0.0, high=1.0, defaults={"bench": 0.9},
         required=("run", "sweep", "animate")),
    Spec("grains", "int", 100, "number of grains N", _ALL, attr="N",
         label="N (number of grains)", low=2,
         # Params(N, mu, nu) takes it first and always explicitly
         defaults={"params": None, "sweep": 400, "bench": 1000}),
    Spec("length", "real", None, "pipe length L (default 1, or N / density)",
         ("run", "bench", "animate"), attr="L", label="L (pipe length)", unit="length",
         low=0.0, low_open=True, defaults={"bench": 1.0, "animate": 1.0}),
    Spec("density", "real", None, "number density rho = N / L, instead of the length",
         ("run", "sweep"), attr="rho", label="rho (density)", unit="1/length", low=0.0,
         low_open=True, defaults={"sweep": 100.0}),
    Spec("mu_law", "str", "constant",
         "mu as a law of the impact speed, instead of the constant: mcnamara:E0,V0 "
         "(McNamara & Falcon 2005) or viscoelastic:E1,V1 (Schwager & Poeschel 2008); "
         "--mu is then E0 / E1; in a sweep E is the axis: mcnamara:mu,V0 (docs/physics.md)",
         ("run", "sweep", "bench", "animate"), attr="mu_law"),
    Spec("nu_law", "str", "constant",
         "nu as a law of the pair's centre-of-mass speed, spelled as --mu-law (in a sweep "
         "mcnamara:nu,V0)", ("run", "sweep", "bench", "animate"), attr="nu_law"),
    Spec("drag", "str", "0",
         "linear air drag GAMMA[,U]: dv/dt = -g - GAMMA (v - U) for every grain, GAMMA >= 0 "
         "in sqrt(rho g), U the air velocity in sqrt(g/rho) (> 0: air pushed up the pipe)",
         ("run", "sweep", "bench", "animate"), attr="drag"),
    Spec("masses", "str", "equal",
         "grain masses: equal, uniform:LOW,HIGH (drawn with the seed) or FILE.npy (one per "
         "grain); the collision restitutes the relative velocity by mu and the mass-weighted "
         "centre-of-mass velocity by nu", ("run", "sweep", "bench", "animate"),
         attr="masses"),
    Spec("floor", "str", "none",
         "a closed pipe: a floor at x = 0 with restitution E (a number in [0, 1]) or a law "
         "mcnamara:E0,V0 / viscoelastic:E1,V1, instead of the periodic wrap; run then "
         "follows the sedimentation until the column is at rest (docs/physics.md)",
         ("run",), attr="floor"),
    Spec("gravity", "real", 0.01, "gravitational acceleration g, towards x = 0", _ALL,
         attr="g", label="g (gravity)", unit="length/time^2", low=0.0),
    Spec("diameter", "real", 0.0, "grain diameter d (neighbours touch at separation d)",
         ("run",), attr="d", label="d (grain diameter)", unit="length", low=0.0),
    Spec("seed", "int", 1, "seed of the random initial condition", _ALL, attr="seed",
         low=0),
    Spec("positions", "str", "equidistant", "initial positions: equidistant or random",
         ("run",), attr="positions", choices=("equidistant", "random")),
    Spec("velocities", "str", "uniform:0,1",
         "initial velocities: uniform:LOW,HIGH, normal:MEAN,STD or constant:V", ("run",),
         attr="velocities", unit="length/time"),
    Spec("t_c", "real", DEFAULT_T_C,
         "TC-model duration t_c in natural time units 1/sqrt(rho g): a collision within "
         "t_c of either grain's previous one is regularised (see --tc-rule); 0 = off, the "
         "strictly exact model (an inelastic collapse then stops the run, exit status 3)",
         _ALL, attr="t_c", label="t_c (TC model duration)", unit="1/sqrt(rho g)", low=0.0,
         aliases=("tc",)),
    Spec("tc_rule", "str", "elastic",
         "what the TC model does to such a collision: elastic (mu = nu = 1, Luding & "
         "McNamara) or mu (mu = 1, the wall's nu kept)", ("run", "sweep"), attr="tc_rule",
         choices=TC_RULES),
    # ------------------------------------------------------------------ a measurement run
    Spec("t_therm", "real|auto", "auto",
         "thermalization time, discarded, or 'auto' to detect the end of the transient "
         "(MSER with a drift test, then every window tested for drift)", ("run",),
         unit="time", low=0.0),
    Spec("t_therm_max", "real", None,
         "budget of the automatic thermalization: no measurement window starts later "
         "(default 1e5 natural time units 1/sqrt(rho g))", ("run", "sweep"), unit="time",
         low=0.0, low_open=True),
    Spec("t_run", "real", 5000.0,
         "measurement time (longer if windows drift: docs/measurement.md)", ("run", "sweep"),
         unit="time", low=0.0, low_open=True, defaults={"sweep": 2000.0}),
    Spec("sample_dt", "real", None,
         "sampling interval of the measurement and recording (default 0.1/sqrt(rho g))",
         ("run",), unit="time", low=0.0, low_open=True),
    Spec("record", "str", None, "stream snapshots of the measurement to this netCDF file",
         ("run",)),
    Spec("rest_height", "real", None,
         "closed pipe (--floor): a bounce rising less than this, in natural lengths 1/rho, "
         "is a rest (default 1e-6)", ("run",), unit="1/rho", low=0.0),
)

#: the axes of a sweep: the restitution coefficients, as ranges of values
_SWEEP_AXES = (
    Spec("mu", "range", None, "grain-grain restitution values: START:STOP:STEP (stop "
         "included) or a comma list", ("sweep",), required=("sweep",)),
    Spec("nu", "range", None, "grain-wall restitution values, as --mu", ("sweep",),
         required=("sweep",)),
)

_SWEEP = (
    Spec("asymptotic", "bool", False, "instead of --grains: double N from 500 up to 4000 at "
         "fixed density until N_w and the flow rate converge (the paper's method)",
         ("sweep",)),
    Spec("seeds", "int", 1, "replicas per point (seeds derived from the point)", ("sweep",),
         low=1),
    Spec("out", "str", None, "netCDF file of the results", ("sweep",), required=("sweep",)),
    Spec("workers", "int", None, "local processes (default: all cores)", ("sweep",), low=1),
    Spec("scheduler", "str", None, "address of a running Dask scheduler, e.g. "
         "tcp://host:8786", ("sweep",)),
    Spec("dask_local", "int", None, "start a Dask LocalCluster with this many workers",
         ("sweep",), low=1),
)

#: every parameter, in declaration order (the sweep axes are in :func:`entry` only)
SPECS: tuple[Spec, ...] = _MODEL_AND_RUN + _SWEEP

_BY_KEY = {s.key: s for s in SPECS}
_BY_ATTR = {s.attr: s for s in SPECS if s.attr}


def by_key(key: str) -> Spec:
    """The declaration of the parameter spelled ``key``."""
    return _BY_KEY[key]


def by_attr(attr: str) -> Spec:
    """The declaration of the ``Params`` field ``attr``."""
    return _BY_ATTR[attr]


def entry(entry_point: str) -> dict[str, Spec]:
    """The parameters of an entry point, by key, in declaration order. For ``sweep`` the
    restitution coefficients are ranges of values."""
    out = {}
    for s in SPECS:
        if entry_point in s.entries:
            out[s.key] = s
    if entry_point == "sweep":
        for axis in _SWEEP_AXES:
            out[axis.key] = axis
    return out


def output_attrs(params) -> dict[str, Any]:
    """The model parameters of a :class:`~grainpipe.params.Params` by their keys (the
    spelling of JSON outputs and netCDF attributes): numbers and strings as they are,
    positions and velocities as text."""
    import json

    d = params.to_dict()
    out = {}
    for s in SPECS:
        if s.attr is None:
            continue
        v = d[s.attr]
        out[s.key] = v if isinstance(v, int | float | str) else json.dumps(v)
    return out
