"""The physics beyond the paper's two constants: restitution laws of the impact speed
(:class:`RestitutionLaw`), linear air drag (:class:`Drag`), unequal masses
(:class:`Masses`) and a closed pipe (:class:`Floor`).

Restitution laws: ``mu`` and ``nu`` as functions of the impact speed.

The paper's model has two constants. Real grains restitute more at low impact speed,
which is also the physical cure for the inelastic collapse (instead of the TC model's
cut-off). A law replaces a constant: ``mu`` sees the pair's approach speed
``|v_a - v_b|``, ``nu`` the pair's centre-of-mass speed ``|v_a + v_b| / 2``. The kernel
evaluates the law at every collision (:func:`grainpipe._physics.restitution`), compiled
for the chosen law only.

Spellings (CLI ``--mu-law`` / ``--nu-law``, config keys ``mu_law`` / ``nu_law``,
``Params(mu_law=...)``):

``constant``
    The paper's constant coefficient (default).
``mcnamara:E0,V0``
    McNamara & Falcon, PRE 71, 031302 (2005): ``e(v) = 1 - (1 - E0) (v / V0)**(3/4)``
    for ``v < V0``, ``E0`` above. ``E0`` in ``[0, 1]``, ``V0 > 0`` (length/time).
``viscoelastic:E1,V1``
    Viscoelastic spheres, Schwager & Pöschel, PRE 78, 051304 (2008): the series
    ``eps = 1 - C1 x**2 + C2 x**4 - ...`` in ``x = sqrt(beta) v**(1/10)`` (``C1 =
    1.15344``, ``C2 = 0.79826``), summed by its Padé approximant
    ``(1 + A1 x) / (1 + A1 x + B2 x**2 + B3 x**3 + B4 x**4)``; monotone, 1 at ``v = 0``,
    0 as ``v -> inf``. The material constant ``beta`` is fixed by the coefficient ``E1``
    in ``(0, 1)`` at the impact speed ``V1 > 0``.

With a law, the constant (``mu`` / ``nu``) is the law's ``E0`` or ``E1``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _layout
from ._physics import VE_A1, VE_B2, VE_B3, VE_B4
from .errors import ParameterError

__all__ = ["LAW_NAMES", "Drag", "Floor", "Masses", "RestitutionLaw", "law_at", "parse_drag",
           "parse_floor", "parse_law", "parse_masses"]

#: the laws' names, in the order of their kernel codes
LAW_NAMES = _layout.LAWS

_ARGS = {"constant": 0, "mcnamara": 2, "viscoelastic": 2}
_SPELLING = {"constant": "constant", "mcnamara": "mcnamara:E0,V0",
             "viscoelastic": "viscoelastic:E1,V1"}


def _pade(x: np.ndarray | float) -> np.ndarray | float:
    num = 1.0 + VE_A1 * x
    return num / (num + x * x * (VE_B2 + x * VE_B3 + x * x * VE_B4))


def _pade_inverse(e: float) -> float:
    """The ``x > 0`` at which the Padé approximant equals ``e`` in (0, 1) (bisection: it
    is monotone)."""
    lo, hi = 0.0, 1.0
    while _pade(hi) > e:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _pade(mid) > e:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-16 * hi:
            break
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class RestitutionLaw:
    """A restitution coefficient as a function of the impact speed.

    Parameters
    ----------
    kind : {"constant", "mcnamara", "viscoelastic"}
        The law (see the module's docstring).
    e : float
        ``E0`` (McNamara: the value above ``V0``) or ``E1`` (viscoelastic: the value at
        ``V1``); for ``constant`` it is unset (the constant is ``mu`` / ``nu``).
    v : float
        ``V0`` or ``V1`` (length/time).

    Examples
    --------
    >>> law = parse_law("mcnamara:0.5,0.1")
    >>> law.spec(), float(law(0.1)), float(law(0.0))
    ('mcnamara:0.5,0.1', 0.5, 1.0)
    """

    kind: str = "constant"
    e: float = math.nan
    v: float = math.nan

    def __post_init__(self) -> None:
        if self.kind not in LAW_NAMES:
            raise ParameterError(f"unknown restitution law {self.kind!r}; allowed: "
                                 + ", ".join(_SPELLING.values()))
        if self.kind == "constant":
            return
        if not (math.isfinite(self.v) and self.v > 0):
            raise ParameterError(f"the speed of a {self.kind} law must be > 0 "
                                 f"(length/time), got {self.v!r}")
        if self.kind == "mcnamara" and not 0.0 <= self.e <= 1.0:
            raise ParameterError(f"E0 of a mcnamara law must be in [0, 1], got {self.e!r}")
        if self.kind == "viscoelastic" and not 0.0 < self.e < 1.0:
            raise ParameterError(f"E1 of a viscoelastic law must be in (0, 1), got "
                                 f"{self.e!r}")

    @property
    def code(self) -> int:
        """The kernel's code of the law (``grainpipe._layout.LAW_*``)."""
        return LAW_NAMES.index(self.kind)

    @property
    def kernel_parameter(self) -> float:
        """The law's parameter in the kernel: ``V0`` (McNamara), ``sqrt(beta)``
        (viscoelastic, in (time/length)**(1/10)), 0 (constant)."""
        if self.kind == "mcnamara":
            return float(self.v)
        if self.kind == "viscoelastic":
            return _pade_inverse(self.e) / self.v ** 0.1
        return 0.0

    @property
    def beta(self) -> float:
        """The viscoelastic material constant ``beta`` ((time/length)**(1/5)); nan for
        the other laws."""
        return self.kernel_parameter ** 2 if self.kind == "viscoelastic" else math.nan

    def __call__(self, speed, constant: float | None = None):
        """The coefficient at impact speed(s) ``speed`` (``constant``: the value of the
        constant law)."""
        s = np.abs(np.asarray(speed, dtype=float))
        if self.kind == "mcnamara":
            return np.where(s >= self.v, self.e, 1.0 - (1.0 - self.e)
                            * (np.minimum(s, self.v) / self.v) ** 0.75)
        if self.kind == "viscoelastic":
            return _pade(self.kernel_parameter * s ** 0.1)
        return np.full_like(s, math.nan if constant is None else constant)

    def spec(self) -> str:
        """The law's spelling (what :func:`parse_law` reads)."""
        if self.kind == "constant":
            return "constant"
        return f"{self.kind}:{self.e!r},{self.v!r}"

    def describe(self) -> dict:
        """The law and its parameters, for JSON outputs."""
        out = {"law": self.kind}
        if self.kind == "mcnamara":
            out.update(E0=self.e, V0=self.v)
        elif self.kind == "viscoelastic":
            out.update(E1=self.e, V1=self.v, beta=self.beta)
        return out


def parse_law(spec, name: str = "restitution law") -> RestitutionLaw:
    """A :class:`RestitutionLaw` from its spelling (``None`` or ``"constant"``: the
    constant); ``name`` (``mu_law``) names it in error messages."""
    if spec is None:
        return RestitutionLaw()
    if isinstance(spec, RestitutionLaw):
        return spec
    if not isinstance(spec, str):
        raise ParameterError(f"{name} must be a string such as 'mcnamara:0.5,0.1', got "
                             f"{spec!r}")
    kind, _, args = spec.strip().partition(":")
    kind = kind.strip().lower()
    if kind not in _ARGS:
        raise ParameterError(f"{name} {spec!r}: unknown law; allowed: "
                             + ", ".join(_SPELLING.values()))
    parts = [a for a in args.split(",") if a.strip()] if args else []
    if len(parts) != _ARGS[kind]:
        raise ParameterError(f"{name} {spec!r}: write it {_SPELLING[kind]}")
    try:
        values = [float(a) for a in parts]
    except ValueError:
        raise ParameterError(f"{name} {spec!r}: its parameters must be numbers "
                             f"({_SPELLING[kind]})") from None
    try:
        return RestitutionLaw(kind, *values)
    except ParameterError as exc:
        raise ParameterError(f"{name} {spec!r}: {exc}") from None


def law_at(template, value: float, name: str) -> str:
    """A sweep's law at one value of its axis: the template spells the law with the axis'
    name in place of its ``E`` (``"mcnamara:mu,0.01"`` at ``mu = 0.3`` is
    ``"mcnamara:0.3,0.01"``); ``"constant"`` stays the constant.

    Examples
    --------
    >>> law_at("viscoelastic:nu,0.1", 0.8, "nu")
    'viscoelastic:0.8,0.1'
    """
    if template is None or str(template).strip().lower() == "constant":
        return "constant"
    if not isinstance(template, str):
        raise ParameterError(f"{name}_law must be a string such as 'mcnamara:{name},0.01', got "
                             f"{template!r}")
    kind, _, args = template.strip().partition(":")
    parts = [a.strip() for a in args.split(",")] if args else []
    if not parts or parts[0] != name:
        raise ParameterError(
            f"{name}_law {template!r}: in a sweep the law's E is the {name} axis; write it "
            f"{kind.strip().lower()}:{name},{'V0' if 'mcn' in kind.lower() else 'V1'}")
    spec = f"{kind.strip().lower()}:{float(value)!r}," + ",".join(parts[1:])
    parse_law(spec, f"{name}_law")
    return spec


@dataclass(frozen=True)
class Drag:
    """Linear air drag: every grain feels ``dv/dt = -g - gamma (v - u)``.

    Parameters
    ----------
    gamma : float
        Drag rate, ``>= 0``, in natural units ``sqrt(rho g)`` (0: no air, the paper's
        model, bitwise).
    u : float
        Air velocity in natural velocity units ``sqrt(g / rho)`` (0: still air; > 0: air
        pushed up the pipe). A grain alone falls at the terminal velocity
        ``u - g / gamma``.

    Notes
    -----
    With ``g = 0`` the natural units are undefined and ``gamma``, ``u`` are in time and
    length units (as ``t_c``).

    Examples
    --------
    >>> parse_drag("0.5,0.2").spec(), parse_drag(None).spec()
    ('0.5,0.2', '0')
    """

    gamma: float = 0.0
    u: float = 0.0

    def __post_init__(self) -> None:
        for name in ("gamma", "u"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) \
                    or not math.isfinite(value):
                raise ParameterError(f"drag {name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.gamma < 0:
            raise ParameterError(f"drag gamma must be >= 0 (in sqrt(rho g)), got "
                                 f"{self.gamma!r}")

    def spec(self) -> str:
        """The spelling ``GAMMA[,U]`` (what :func:`parse_drag` reads)."""
        if self.u == 0.0:
            return "0" if self.gamma == 0.0 else f"{self.gamma!r}"
        return f"{self.gamma!r},{self.u!r}"

    def describe(self) -> dict:
        """The drag's parameters by name (natural units), for JSON outputs."""
        return {"gamma": self.gamma, "u": self.u}


def parse_drag(spec) -> Drag:
    """A :class:`Drag` from ``"GAMMA[,U]"``, a number (``gamma``), a pair, or ``None``
    (no drag)."""
    if spec is None:
        return Drag()
    if isinstance(spec, Drag):
        return spec
    if isinstance(spec, int | float) and not isinstance(spec, bool):
        return Drag(float(spec))
    if isinstance(spec, list | tuple) and 1 <= len(spec) <= 2:
        return Drag(*spec)
    if not isinstance(spec, str):
        raise ParameterError(f"drag must be GAMMA[,U], got {spec!r}")
    parts = [a.strip() for a in spec.split(",")]
    if not 1 <= len(parts) <= 2:
        raise ParameterError(f"drag {spec!r}: write it GAMMA[,U]")
    try:
        values = [float(a) for a in parts]
    except ValueError:
        raise ParameterError(f"drag {spec!r}: GAMMA and U must be numbers") from None
    return Drag(*values)


#: seed stream of the masses, apart from the positions' and velocities' (so that a run
#: with drawn masses starts from the same positions and velocities as one without)
MASS_STREAM = 0x6D617373


@dataclass(frozen=True)
class Masses:
    """The grains' masses: equal (the paper's model), drawn from a distribution, or given.

    Parameters
    ----------
    kind : {"equal", "uniform", "given"}
        ``uniform``: independent draws from ``[low, high]`` with the run's seed (a stream of
        its own: the positions and velocities are those of the equal-mass run).
    low, high : float
        The uniform distribution's bounds, ``0 < low <= high``.
    values : tuple of float
        One mass per grain (``given``), all ``> 0``, grain 0 the lowest.

    Notes
    -----
    Only ratios of masses matter for the dynamics (gravity and drag act alike on all);
    the momentum identity is mass-weighted.

    Examples
    --------
    >>> parse_masses("uniform:0.5,2").spec(), parse_masses(None).spec()
    ('uniform:0.5,2.0', 'equal')
    """

    kind: str = "equal"
    low: float = 1.0
    high: float = 1.0
    values: tuple = ()

    def __post_init__(self) -> None:
        if self.kind not in ("equal", "uniform", "given"):
            raise ParameterError(f"unknown masses {self.kind!r}; allowed: equal, "
                                 "uniform:LOW,HIGH, FILE.npy or one mass per grain")
        if self.kind == "uniform" and not (
                math.isfinite(self.low) and math.isfinite(self.high)
                and 0.0 < self.low <= self.high):
            raise ParameterError(f"masses uniform:LOW,HIGH need 0 < LOW <= HIGH, got "
                                 f"{self.low!r}, {self.high!r}")
        if self.kind == "given":
            arr = np.asarray(self.values, dtype=float)
            if arr.ndim != 1 or arr.size < 2:
                raise ParameterError(f"masses must be one number per grain, got shape "
                                     f"{arr.shape}")
            bad = np.flatnonzero(~(np.isfinite(arr) & (arr > 0)))
            if bad.size:
                raise ParameterError(f"masses must be finite and > 0; the mass of grain "
                                     f"{bad[0]} is {arr[bad[0]]!r}")
            object.__setattr__(self, "values", tuple(float(a) for a in arr))

    @property
    def equal(self) -> bool:
        """Whether all grains have the same mass (the paper's model)."""
        return self.kind == "equal" or (self.kind == "uniform" and self.low == self.high) \
            or (self.kind == "given" and len(set(self.values)) == 1)

    def sample(self, seed: int, N: int) -> np.ndarray | None:
        """The ``N`` masses (``None`` when they are equal)."""
        if self.equal:
            return None
        if self.kind == "given":
            if len(self.values) != N:
                raise ParameterError(f"{len(self.values)} masses given for N={N} grains")
            return np.array(self.values)
        rng = np.random.default_rng([int(seed), MASS_STREAM])
        return rng.uniform(self.low, self.high, N)

    @property
    def label(self) -> str:
        """The spelling, or ``"given"`` for given masses (what outputs name)."""
        spec = self.spec()
        return spec if isinstance(spec, str) else "given"

    def spec(self):
        """The spelling (what :func:`parse_masses` reads; a list for given masses)."""
        if self.kind == "equal":
            return "equal"
        if self.kind == "uniform":
            return f"uniform:{self.low!r},{self.high!r}"
        return list(self.values)


def parse_masses(spec) -> Masses:
    """:class:`Masses` from ``"equal"`` (or ``None``), ``"uniform:LOW,HIGH"``, the path of
    a ``.npy`` file of one mass per grain, or a sequence of masses."""
    if spec is None:
        return Masses()
    if isinstance(spec, Masses):
        return spec
    if isinstance(spec, np.ndarray | list | tuple):
        return Masses("given", values=tuple(np.asarray(spec, dtype=float).ravel()))
    if not isinstance(spec, str):
        raise ParameterError(f"masses must be equal, uniform:LOW,HIGH or FILE.npy, got "
                             f"{spec!r}")
    text = spec.strip()
    if text.lower() == "equal":
        return Masses()
    if text.lower().endswith(".npy"):
        try:
            arr = np.load(text, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise ParameterError(f"masses file {text!r} cannot be read: "
                                 f"{str(exc).splitlines()[0]}") from None
        return Masses("given", values=tuple(np.asarray(arr, dtype=float).ravel()))
    kind, _, args = text.partition(":")
    if kind.lower() != "uniform":
        raise ParameterError(f"masses {spec!r}: allowed are equal, uniform:LOW,HIGH and "
                             "FILE.npy")
    try:
        low, high = (float(a) for a in args.split(","))
    except ValueError:
        raise ParameterError(f"masses {spec!r}: write it uniform:LOW,HIGH") from None
    return Masses("uniform", low, high)


@dataclass(frozen=True)
class Floor:
    """A closed pipe: a floor at ``x = 0`` instead of the periodic wrap.

    Parameters
    ----------
    kind : {"none", "constant", "mcnamara", "viscoelastic"}
        ``none``: no floor (the paper's periodic pipe). Otherwise the floor's restitution:
        a constant ``e`` or a law of the impact speed (:class:`RestitutionLaw`).
    e : float
        The constant coefficient, or the law's ``E0`` / ``E1``, in ``[0, 1]``.
    v : float
        The law's ``V0`` / ``V1`` (length/time); unused by the constant.

    Notes
    -----
    A grain hitting the floor at speed ``|v|`` leaves at ``e(|v|) |v|``. Grains at rest
    on the floor or on the resting column below them are part of it: a grain landing on
    the column's top grain bounces with the grain-grain restitution ``mu`` (or its law),
    and comes to rest there when its next flight would last less than the TC duration
    ``t_c`` (docs/physics.md, "A closed pipe").

    Examples
    --------
    >>> parse_floor("0.8").spec(), parse_floor("mcnamara:0.8,0.05").spec()
    ('0.8', 'mcnamara:0.8,0.05')
    >>> parse_floor(None).closed
    False
    """

    kind: str = "none"
    e: float = math.nan
    v: float = math.nan

    def __post_init__(self) -> None:
        if self.kind == "none":
            return
        if self.kind == "constant":
            if isinstance(self.e, bool) or not (isinstance(self.e, int | float)
                                                and 0.0 <= self.e <= 1.0):
                raise ParameterError(f"the floor's restitution E must be in [0, 1], got "
                                     f"{self.e!r}")
            object.__setattr__(self, "e", float(self.e))
            return
        self.law  # noqa: B018  (validates the law's parameters)

    @property
    def closed(self) -> bool:
        """Whether there is a floor (a closed pipe)."""
        return self.kind != "none"

    @property
    def law(self) -> RestitutionLaw:
        """The floor's restitution as a :class:`RestitutionLaw` (constant: ``e``)."""
        if self.kind in ("none", "constant"):
            return RestitutionLaw()
        return RestitutionLaw(self.kind, self.e, self.v)

    def spec(self) -> str:
        """The spelling (what :func:`parse_floor` reads)."""
        if self.kind == "none":
            return "none"
        if self.kind == "constant":
            return f"{self.e!r}"
        return self.law.spec()

    def describe(self) -> dict:
        """The floor and its restitution, for JSON outputs."""
        if self.kind == "none":
            return {"law": "none"}
        if self.kind == "constant":
            return {"law": "constant", "e": self.e}
        return self.law.describe()


def parse_floor(spec) -> Floor:
    """A :class:`Floor` from ``"none"`` (or ``None``), a number ``E`` (a constant
    restitution) or a law ``"mcnamara:E0,V0"`` / ``"viscoelastic:E1,V1"``."""
    if spec is None:
        return Floor()
    if isinstance(spec, Floor):
        return spec
    if isinstance(spec, int | float) and not isinstance(spec, bool):
        return Floor("constant", float(spec))
    if not isinstance(spec, str):
        raise ParameterError(f"floor must be none, a restitution E in [0, 1] or a law such "
                             f"as mcnamara:E0,V0, got {spec!r}")
    text = spec.strip()
    if text.lower() in ("none", ""):
        return Floor()
    try:
        e = float(text)
    except ValueError:
        e = None
    if e is not None:
        return Floor("constant", e)
    law = parse_law(text, "floor")
    if law.kind == "constant":
        raise ParameterError(f"floor {spec!r}: give the floor's restitution as a number E")
    return Floor(law.kind, law.e, law.v)
