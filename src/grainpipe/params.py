"""Model parameters, their validation, and initial conditions.

The model is that of Ellingsen, Gjerden, Grøva & Hansen, "Model for density waves in
gravity-driven granular flow in narrow pipes" (the paper in ``shared/paper``): ``N`` point
grains (or rods of length ``d``) on a periodic line of length ``L``, gravity ``g`` pulling
towards ``x = 0``, and the collision rule of the paper's eq. (1) with the grain-grain
restitution ``mu`` and the grain-wall restitution ``nu``.

Units are arbitrary (the paper's Fig. 1 uses ``L = 1``, ``g = 0.01``, ``N = 100``). Results
depend on ``g`` and the density ``rho = N / L`` only through the velocity scale
``sqrt(g / rho)`` and the time scale ``1 / sqrt(rho g)``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import GrainpipeWarning, ParameterError
from .laws import (
    Drag,
    Floor,
    Masses,
    RestitutionLaw,
    parse_drag,
    parse_floor,
    parse_law,
    parse_masses,
)
from .schema import DEFAULT_T_C, SPECS, TC_RULES, by_attr, check_real

__all__ = [
    "DEFAULT_T_C",
    "TC_RULES",
    "Constant",
    "Drag",
    "Floor",
    "Given",
    "Masses",
    "Normal",
    "Params",
    "RestitutionLaw",
    "Uniform",
    "VelocityInit",
    "initial_state",
    "parse_velocities",
]

POSITION_SCHEMES = ("equidistant", "random")
#: fields of Params validated together with the others (L or rho; the initial condition)
_CHECKED_BELOW = ("L", "rho", "positions", "velocities", "mu", "nu", "mu_law", "nu_law",
                  "drag", "masses", "floor")


def _checked(attr: str, value: Any) -> Any:
    """A field of :class:`Params` validated by its declaration in :mod:`grainpipe.schema`."""
    return by_attr(attr).check(value)


# --------------------------------------------------------------------------------------
# initial velocity distributions
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Uniform:
    """Initial velocities uniform on ``[low, high]`` (the paper's Fig. 1: ``[0, 1]``)."""

    low: float = 0.0
    high: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "low", check_real("velocities low", self.low))
        object.__setattr__(self, "high", check_real("velocities high", self.high))
        if self.high < self.low:
            raise ParameterError(
                f"uniform velocities need low <= high, got low={self.low!r}, high={self.high!r}")

    def sample(self, rng: np.random.Generator, N: int) -> np.ndarray:
        return rng.uniform(self.low, self.high, N)

    def spec(self) -> str:
        return f"uniform:{self.low!r},{self.high!r}"


@dataclass(frozen=True)
class Normal:
    """Initial velocities drawn from a normal distribution ``N(mean, std**2)``."""

    mean: float = 0.0
    std: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "mean", check_real("velocities mean", self.mean))
        object.__setattr__(self, "std", check_real("velocities std", self.std, low=0.0))

    def sample(self, rng: np.random.Generator, N: int) -> np.ndarray:
        return rng.normal(self.mean, self.std, N)

    def spec(self) -> str:
        return f"normal:{self.mean!r},{self.std!r}"


@dataclass(frozen=True)
class Constant:
    """All grains start with the same velocity ``value`` (no collisions ever occur)."""

    value: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "value", check_real("velocities value", self.value))

    def sample(self, rng: np.random.Generator, N: int) -> np.ndarray:
        return np.full(N, self.value)

    def spec(self) -> str:
        return f"constant:{self.value!r}"


@dataclass(frozen=True)
class Given:
    """Initial velocities given explicitly, one per grain (grain 0 is the lowest)."""

    values: tuple[float, ...] = field(default=())

    def __post_init__(self) -> None:
        try:
            arr = np.asarray(self.values, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"initial velocities must be numbers: {exc}") from None
        if arr.ndim != 1:
            raise ParameterError(
                f"initial velocities must be a 1-d sequence, got shape {arr.shape}")
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise ParameterError(
                f"initial velocities must be finite; velocity of grain {bad[0]} is {arr[bad[0]]!r}")
        object.__setattr__(self, "values", tuple(float(a) for a in arr))

    def sample(self, rng: np.random.Generator, N: int) -> np.ndarray:
        if len(self.values) != N:
            raise ParameterError(
                f"{len(self.values)} initial velocities given for N={N} grains")
        return np.array(self.values, dtype=float)

    def spec(self) -> list[float]:
        return list(self.values)


VelocityInit = Uniform | Normal | Constant | Given

_SCHEMES = {"uniform": (Uniform, 2), "normal": (Normal, 2), "constant": (Constant, 1)}


def parse_velocities(spec: Any) -> VelocityInit:
    """Turn a velocity specification into a :data:`VelocityInit`.

    Parameters
    ----------
    spec : str, VelocityInit or sequence of float
        ``"uniform:LOW,HIGH"``, ``"normal:MEAN,STD"``, ``"constant:VALUE"``, one of the
        distribution objects, or one velocity per grain.
    """
    if isinstance(spec, Uniform | Normal | Constant | Given):
        return spec
    if isinstance(spec, str):
        name, _, args = spec.partition(":")
        name = name.strip().lower()
        if name not in _SCHEMES:
            raise ParameterError(
                f"unknown velocity distribution {spec!r}; allowed: "
                "'uniform:LOW,HIGH', 'normal:MEAN,STD', 'constant:VALUE'")
        cls, nargs = _SCHEMES[name]
        parts = [p for p in args.split(",") if p.strip()] if args else []
        if parts and len(parts) != nargs:
            raise ParameterError(
                f"velocity distribution {spec!r} takes {nargs} number(s) after ':'")
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise ParameterError(f"velocity distribution {spec!r}: arguments must be numbers") \
                from None
        return cls(*values)
    if isinstance(spec, np.ndarray | list | tuple):
        return Given(spec)
    raise ParameterError(
        f"initial velocities must be a distribution name or an array, got {spec!r}")


def _check_positions(positions: Any, N: int, L: float, d: float) -> str | tuple[float, ...]:
    """Validate a position scheme name or an explicit array of initial positions."""
    if isinstance(positions, str):
        if positions not in POSITION_SCHEMES:
            raise ParameterError(
                f"positions must be one of {', '.join(POSITION_SCHEMES)} or an array; "
                f"got {positions!r}")
        return positions
    try:
        x = np.asarray(positions, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"positions must be a scheme name or numbers, got {positions!r}") \
            from None
    if x.shape != (N,):
        raise ParameterError(f"positions must have shape ({N},), got {x.shape}")
    if not np.all(np.isfinite(x)) or x.min() < 0 or x.max() >= L:
        raise ParameterError(f"positions must be finite and in [0, L={L!r})")
    gaps = np.append(np.diff(x), x[0] + L - x[-1])
    if np.any(gaps < d) or np.any(gaps[:-1] <= 0):
        i = int(np.argmin(gaps))
        raise ParameterError(
            f"positions must increase with gaps >= d={d!r} (periodic); the gap above grain "
            f"{i} is {gaps[i]!r}")
    return tuple(float(a) for a in x)


# --------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Params:
    """Parameters of one simulation of the paper's model.

    Give the pipe length ``L`` or the density ``rho = N / L`` (or neither: ``L = 1``, the
    paper's value); both are then available, consistent with each other.

    Parameters
    ----------
    N : int
        Number of grains, ``>= 2``.
    mu : float
        Grain-grain coefficient of restitution of the relative velocity, in ``[0, 1]``.
        ``mu = 0`` makes contacts permanent and needs the TC model (``t_c > 0``).
    nu : float
        Grain-wall coefficient of restitution of the pair's centre-of-mass velocity, in
        ``[0, 1]``. ``nu = 1`` is allowed with a warning: nothing then removes the momentum
        gravity supplies, so there is no steady state.
    L : float, optional
        Pipe length (> 0), periodic. Default 1, or ``N / rho`` if ``rho`` is given.
    rho : float, optional
        Number density ``N / L`` (> 0), instead of ``L``.
    g : float
        Gravitational acceleration (>= 0), pulling towards ``x = 0``. Default 0.01 (paper).
    d : float
        Grain diameter (>= 0, ``N d < L``); neighbours touch at separation ``d``. The paper
        uses ``d = 0``.
    seed : int
        Seed of the random initial condition (``numpy.random.default_rng``); default 1,
        as for every entry point.
    positions : {"equidistant", "random"} or sequence of float
        Initial positions: equally spaced ``x_i = i L / N`` (paper), uniformly random
        without overlap, or given (``N`` increasing values in ``[0, L)``, neighbours at
        least ``d`` apart, also across the periodic wrap).
    velocities : str, VelocityInit or array
        Initial velocities; default ``Uniform(0, 1)`` as in the paper's Fig. 1.
        See :func:`parse_velocities`.
    t_c : float
        Duration of the TC model (Luding & McNamara 1998), >= 0, in natural time units
        ``1 / sqrt(rho g)`` (in time units when ``g = 0``), so that it means the same at
        every density and gravity; :attr:`t_c_abs` is the duration in time units. A
        collision within that time of either grain's previous collision is regularised by
        ``tc_rule``. Default :data:`DEFAULT_T_C` (1e-9); 0 switches the TC model off (the
        strictly exact model, in which an inelastic collapse raises
        :class:`~grainpipe.errors.CollapseError`).
    tc_rule : {"elastic", "mu"}
        ``"elastic"`` (default): such a collision is elastic, ``mu = nu = 1``. ``"mu"``: only
        the grain-grain restitution becomes 1; the wall keeps dissipating with ``nu``.
    mu_law, nu_law : str or RestitutionLaw
        ``"constant"`` (default, the paper's model) or a law of the impact speed that
        replaces the constant: ``"mcnamara:E0,V0"`` or ``"viscoelastic:E1,V1"``
        (:mod:`grainpipe.laws`). ``mu`` / ``nu`` is then the law's ``E0`` / ``E1``
        (``None`` takes it from the law; another value is an error).
    drag : str, float or Drag
        Linear air drag ``"GAMMA[,U]"`` (:class:`~grainpipe.laws.Drag`): every grain feels
        ``dv/dt = -g - gamma (v - u)``, ``gamma`` in natural units ``sqrt(rho g)``, ``u`` in
        ``sqrt(g / rho)``. Default none (``"0"``, the paper's model).
    masses : str, sequence or Masses
        ``"equal"`` (default, the paper's model), ``"uniform:LOW,HIGH"`` (drawn with
        ``seed``, a stream of their own), a ``.npy`` file or one mass per grain
        (:class:`~grainpipe.laws.Masses`). The collision then restitutes the relative
        velocity by ``mu`` and the mass-weighted centre-of-mass velocity by ``nu``.
    floor : str, float or Floor
        ``"none"`` (default, the paper's periodic pipe) or a closed pipe: a floor at
        ``x = 0`` with restitution ``E`` (a number) or a law ``"mcnamara:E0,V0"`` /
        ``"viscoelastic:E1,V1"`` (:class:`~grainpipe.laws.Floor`), simulated by
        :class:`~grainpipe.closed.ClosedPipe`.

    Examples
    --------
    >>> p = Params(N=400, mu=0.3, nu=0.85, rho=100.0)
    >>> p.L, p.time_scale, p.t_c, p.t_c_abs
    (4.0, 1.0, 1e-09, 1e-09)
    >>> p.replace(N=800).L    # the density is kept
    8.0
    """

    N: int
    mu: float
    nu: float
    L: float | None = None
    rho: float | None = None
    g: float = by_attr("g").default
    d: float = by_attr("d").default
    seed: int = by_attr("seed").default
    positions: Any = by_attr("positions").default
    velocities: Any = field(default_factory=Uniform)
    t_c: float = by_attr("t_c").default
    tc_rule: str = by_attr("tc_rule").default
    mu_law: Any = by_attr("mu_law").default
    nu_law: Any = by_attr("nu_law").default
    drag: Any = by_attr("drag").default
    masses: Any = by_attr("masses").default
    floor: Any = by_attr("floor").default

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "drag", parse_drag(self.drag))
        set_(self, "masses", parse_masses(self.masses))
        set_(self, "floor", parse_floor(self.floor))
        for name in ("mu", "nu"):
            law = parse_law(getattr(self, name + "_law"), name + "_law")
            set_(self, name + "_law", law)
            value = getattr(self, name)
            if law.kind != "constant":
                if value is None:
                    value = law.e
                elif value != law.e:
                    raise ParameterError(
                        f"{name}={value!r} and {name}_law={law.spec()!r} disagree: a law "
                        f"replaces the constant ({name} is its E = {law.e!r}); give one")
            set_(self, name, _checked(name, value))
        for spec in SPECS:  # every field the schema can check on its own
            if spec.attr and spec.attr not in _CHECKED_BELOW:
                set_(self, spec.attr, spec.check(getattr(self, spec.attr)))
        N = self.N
        if self.L is None and self.rho is None:
            L = 1.0
        elif self.rho is None:
            L = _checked("L", self.L)
        else:
            rho = _checked("rho", self.rho)
            L = N / rho
            if self.L is not None:
                L_given = _checked("L", self.L)
                if not math.isclose(L_given, L, rel_tol=1e-12):
                    raise ParameterError(
                        f"L={L_given!r} and rho={rho!r} disagree for N={N} (N/rho={L!r}); "
                        "give only one of them")
                L = L_given
            if not math.isfinite(L) or L <= 0:
                raise ParameterError(f"rho={rho!r} gives an unusable pipe length L={L!r}")
        set_(self, "L", L)
        set_(self, "rho", N / L)
        if not N * self.d < L:
            raise ParameterError(
                f"grains do not fit: N*d = {N}*{self.d!r} = {N * self.d!r} must be < L={L!r}")
        set_(self, "positions", _check_positions(self.positions, N, L, self.d))
        vel = parse_velocities(self.velocities)
        if isinstance(vel, Given) and len(vel.values) != N:
            raise ParameterError(f"{len(vel.values)} initial velocities given for N={N} grains")
        set_(self, "velocities", vel)
        if self.masses.kind == "given" and len(self.masses.values) != N:
            raise ParameterError(f"{len(self.masses.values)} masses given for N={N} grains")
        if self.mu == 0.0 and self.t_c == 0.0:
            raise ParameterError(
                "mu=0 makes every contact permanent: a grain hitting a resting cluster starts "
                "an infinite cascade of collisions in zero time. Use mu > 0, or enable the TC "
                "model with t_c > 0")
        if self.nu == 1.0:
            warnings.warn(
                "nu=1: collisions remove no momentum, so the mean velocity grows without "
                "bound and no steady state exists", GrainpipeWarning, stacklevel=3)

    # derived quantities ---------------------------------------------------------------
    @property
    def velocity_scale(self) -> float:
        """Natural velocity unit ``sqrt(g / rho)`` (nan for ``g = 0``)."""
        return math.sqrt(self.g / self.rho) if self.g > 0 else math.nan

    @property
    def time_scale(self) -> float:
        """Natural time unit ``1 / sqrt(rho g)`` (nan for ``g = 0``)."""
        return 1.0 / math.sqrt(self.rho * self.g) if self.g > 0 else math.nan

    @property
    def time_unit(self) -> float:
        """The natural time unit :attr:`time_scale`, or 1 when ``g = 0`` (no natural
        unit): the unit of ``t_c`` and of the analysis defaults."""
        ts = self.time_scale
        return ts if math.isfinite(ts) else 1.0

    @property
    def gamma_abs(self) -> float:
        """The drag rate in 1/time units (what the kernel uses)."""
        return self.drag.gamma / self.time_unit

    @property
    def u_abs(self) -> float:
        """The air velocity in length/time units: ``u`` times ``sqrt(g / rho)`` (times 1
        when ``g = 0``)."""
        vs = self.velocity_scale
        return self.drag.u * (vs if math.isfinite(vs) else 1.0)

    @property
    def t_c_abs(self) -> float:
        """TC-model duration in time units: ``t_c * time_unit`` (what the kernel uses)."""
        return self.t_c * self.time_unit

    def replace(self, **changes: Any) -> Params:
        """Return a copy with some fields changed (``L``/``rho`` re-resolved)."""
        data = self.to_dict()
        if "rho" in changes and "L" not in changes:
            data.pop("L")
        if "L" in changes and "rho" not in changes:
            data.pop("rho")
        if "N" in changes and not {"L", "rho"} & changes.keys():
            data.pop("L")  # keep the density fixed when only N changes
        data.update(changes)
        return Params(**data)

    # serialisation --------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain-Python (JSON/TOML-serialisable) form; inverse of ``Params(**d)``."""
        return {
            "N": self.N, "mu": self.mu, "nu": self.nu, "L": self.L, "rho": self.rho,
            "g": self.g, "d": self.d, "seed": self.seed,
            "positions": self.positions if isinstance(self.positions, str)
            else list(self.positions),
            "velocities": self.velocities.spec(), "t_c": self.t_c,
            "tc_rule": self.tc_rule, "mu_law": self.mu_law.spec(),
            "nu_law": self.nu_law.spec(), "drag": self.drag.spec(),
            "masses": self.masses.spec(), "floor": self.floor.spec(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Params:
        """Build from :meth:`to_dict` output, rejecting unknown keys."""
        known = set(cls.__dataclass_fields__)
        unknown = set(data) - known
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {', '.join(sorted(unknown))}; "
                f"allowed: {', '.join(sorted(known))}")
        return cls(**data)


def initial_state(params: Params) -> tuple[np.ndarray, np.ndarray]:
    """Initial positions and velocities of the grains.

    Returns
    -------
    x : ndarray, shape (N,)
        Positions in ``[0, L)``, increasing with the grain index, gaps ``>= d``.
    v : ndarray, shape (N,)
        Velocities (positive upwards).

    Notes
    -----
    The generator ``numpy.random.default_rng(seed)`` draws the positions first (for
    ``positions="random"``), then the velocities, so a seed fixes the whole initial state.
    """
    N, L, d = params.N, params.L, params.d
    rng = np.random.default_rng(params.seed)
    if not isinstance(params.positions, str):
        x = np.array(params.positions, dtype=float)
    elif params.positions == "equidistant":
        x = np.arange(N) * (L / N)
    else:
        free = L - N * d
        x = np.sort(rng.uniform(0.0, free, N)) + np.arange(N) * d
    v = params.velocities.sample(rng, N).astype(float)
    return x, v
