"""Sweeps over (mu, nu[, seed]): the specification, its points, and the dataset.

The points run through :func:`grainpipe.executor.run_points` (resumable, crash-safe, on a
local pool or a Dask cluster) and are assembled into one ``xarray.Dataset``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ._version import __version__
from .errors import ParameterError
from .executor import run_points
from .laws import law_at, parse_drag, parse_masses
from .points import asymptotic_point, measure_point
from .schema import by_key
from .store import point_seed

__all__ = ["SweepSpec", "parse_range", "run_sweep"]


def parse_range(text: str | Iterable[float], name: str = "range") -> tuple[float, ...]:
    """``"start:stop:step"`` (stop included) or ``"a,b,c"`` (or a sequence) as floats."""
    if not isinstance(text, str):
        try:
            values = tuple(float(v) for v in text)
        except (TypeError, ValueError):
            raise ParameterError(f"{name} must be numbers, got {text!r}") from None
    elif ":" in text:
        parts = text.split(":")
        try:
            start, stop, step = (float(p) for p in parts)
        except ValueError:
            raise ParameterError(f"{name} {text!r} must be START:STOP:STEP with numbers") \
                from None
        if not all(math.isfinite(v) for v in (start, stop, step)) or step <= 0:
            raise ParameterError(f"{name} {text!r}: need finite values and STEP > 0")
        if stop < start:
            raise ParameterError(f"{name} {text!r} is empty: STOP < START")
        n = math.floor((stop - start) / step + 1e-9)
        if n > 100_000:
            raise ParameterError(f"{name} {text!r} has more than 100000 values")
        values = tuple(round(start + k * step, 12) for k in range(n + 1))
    else:
        try:
            values = tuple(float(v) for v in text.split(",") if v.strip())
        except ValueError:
            raise ParameterError(f"{name} {text!r} must be START:STOP:STEP or a comma list "
                                 "of numbers") from None
    if not values:
        raise ParameterError(f"{name} {text!r} is empty")
    if not all(math.isfinite(v) for v in values):
        raise ParameterError(f"{name} {text!r} has non-finite values")
    if len(set(values)) != len(values):
        raise ParameterError(f"{name} {text!r} repeats values")
    return values


def _default(key: str):
    return by_key(key).default_for("sweep")


#: field of SweepSpec -> the schema key that declares (and validates) it
_SPEC_KEYS = {"N": "grains", "rho": "density", "g": "gravity", "t_run": "t_run", "t_c": "t_c",
              "tc_rule": "tc_rule", "seeds": "seeds", "seed": "seed",
              "t_therm_max": "t_therm_max", "drag": "drag", "masses": "masses",
              "mu_law": "mu_law", "nu_law": "nu_law"}


@dataclass(frozen=True)
class SweepSpec:
    """A sweep over (mu, nu[, seed]): what is measured at every point.

    ``N`` is the grain number, or ``None`` for the asymptotic mode (N doubled from ``N0``
    up to ``N_max`` at fixed density until N_w and the flow rate converge, as the paper
    did). ``seeds`` replicas per point get seeds derived from (base seed, mu, nu, N,
    replica), independent of the order of execution.
    """

    mu: tuple[float, ...]
    nu: tuple[float, ...]
    N: int | None = _default("grains")
    rho: float = _default("density")
    g: float = _default("gravity")
    t_run: float = _default("t_run")
    t_c: float = _default("t_c")
    tc_rule: str = _default("tc_rule")
    seeds: int = _default("seeds")
    seed: int = _default("seed")
    N0: int = 500
    N_max: int = 4000
    t_therm_max: float | None = _default("t_therm_max")
    drag: str = _default("drag")
    masses: str = _default("masses")
    mu_law: str = "constant"
    nu_law: str = "constant"

    def __post_init__(self):
        for name in ("mu", "nu"):
            vals = getattr(self, name)
            if not vals:
                raise ParameterError(f"{name} values: none given")
            object.__setattr__(self, name, tuple(by_key(name).check(v) for v in vals))
        for name, key in _SPEC_KEYS.items():
            value = getattr(self, name)
            if value is not None or name not in ("N", "t_therm_max"):
                object.__setattr__(self, name, by_key(key).check(value))
        if 0 in self.mu and self.t_c == 0:
            raise ParameterError("mu = 0 needs the TC model (t_c > 0)")
        object.__setattr__(self, "drag", parse_drag(self.drag).spec())
        masses = parse_masses(self.masses)
        if masses.kind == "given":
            raise ParameterError("a sweep takes masses as equal or uniform:LOW,HIGH (one "
                                 "list of masses cannot fit every N)")
        object.__setattr__(self, "masses", masses.spec())
        for name in ("mu", "nu"):  # a law template, checked at every value of its axis
            template = getattr(self, name + "_law")
            for value in getattr(self, name):
                law_at(template, value, name)
            if law_at(template, 1.0, name) == "constant":
                object.__setattr__(self, name + "_law", "constant")

    def points(self) -> list[dict]:
        # the rule and the budget are named only where they are not the default, so that
        # the points (and their store keys) of a default sweep stay those of earlier
        # versions
        rule = {} if self.tc_rule == "elastic" else {"tc_rule": self.tc_rule}
        if self.drag != "0":
            rule["drag"] = self.drag
        if self.masses != "equal":
            rule["masses"] = self.masses
        if self.t_therm_max is not None and self.N is not None:
            rule["t_therm_max"] = self.t_therm_max
        out = []
        for mu in self.mu:
            for nu in self.nu:
                laws = {f"{n}_law": law_at(getattr(self, n + "_law"), value, n)
                        for n, value in (("mu", mu), ("nu", nu))
                        if getattr(self, n + "_law") != "constant"}
                for k in range(self.seeds):
                    if self.N is None:
                        out.append({"mu": mu, "nu": nu, "N0": self.N0, "N_max": self.N_max,
                                    "rho": self.rho, "g": self.g,
                                    "seed": point_seed(self.seed + 1000 * k, mu, nu),
                                    "t_run": self.t_run, "t_c": self.t_c, **rule, **laws})
                    else:
                        out.append({"mu": mu, "nu": nu, "N": self.N, "rho": self.rho,
                                    "g": self.g, "t_run": self.t_run, "t_c": self.t_c,
                                    "seed": point_seed(self.seed + 1000 * k, mu, nu,
                                                       self.N), **rule, **laws})
        return out

    def to_dict(self) -> dict:
        """The specification with the parameters spelled as everywhere outside Python
        (:mod:`grainpipe.schema`: ``grains``, ``density``, ``gravity``)."""
        d = asdict(self)
        return {_SPEC_KEYS.get(k, k): v for k, v in d.items()}


def _cost(point: dict) -> float:
    # collisions per grain grow as mu falls and nu rises; N sets the size
    return point.get("N", point.get("N_max", 1000)) * (1 + point["nu"]) / max(point["mu"],
                                                                              0.05)


def run_sweep(spec: SweepSpec, out: str | os.PathLike, *, workers: int | None = None,
              client=None, progress: bool = True, accept_old: bool = False):
    """Run (or resume) a sweep and write its ``xarray.Dataset`` to ``out`` (netCDF).

    Finished points are stored in ``OUT.points/`` as they finish (and kept afterwards, so
    a larger grid reuses them): a sweep killed at any moment resumes with the same command
    and loses at most the points in flight.

    Returns
    -------
    xarray.Dataset
        Dims ``(mu, nu, seed)``: every numeric observable of ``grainpipe run --json`` with
        its error bar, ``t_therm``, ``N_used``, flags ``steady`` / ``converged`` /
        ``ok``, ``events_total`` and ``wall_s``, plus ``error`` (text) for failed points.
        ``wall_s`` is the only field that depends on the machine and the executor.
    """
    import xarray as xr

    out = Path(out)
    if out.is_dir():
        raise ParameterError(f"--out {str(out)!r} is a directory; give a file name")
    if not out.parent.is_dir():
        raise ParameterError(f"directory {str(out.parent)!r} does not exist")
    store = out.with_name(out.name + ".points")
    from .files import check_writable

    check_writable(out.parent, "the sweep dataset")  # before anything is computed
    check_writable(store, "the sweep's point store")
    func = asymptotic_point if spec.N is None else measure_point
    entries = run_points(func, spec.points(), store, workers=workers, cost=_cost,
                         progress=progress, desc="sweep", client=client,
                         accept_old=accept_old)
    shape = (len(spec.mu), len(spec.nu), spec.seeds)
    numeric: dict[str, np.ndarray] = {}
    text = np.full(shape, "", dtype=object)
    regime = np.full(shape, "", dtype=object)
    ok = np.zeros(shape, dtype=np.int8)
    versions = np.full(shape, "", dtype=object)
    skip = {"mu", "nu", "record", "regime", "N_w_history", "seed", "grains", "positions",
            "velocities"}
    for idx, e in enumerate(entries):
        i, rest = divmod(idx, len(spec.nu) * spec.seeds)
        j, k = divmod(rest, spec.seeds)
        versions[i, j, k] = e.get("grainpipe_version") or "before 0.3.0"
        if not e.get("ok"):
            text[i, j, k] = e.get("error", "unknown error")
            continue
        ok[i, j, k] = 1
        r = dict(e["result"])
        r.setdefault("N_used", r.get("grains"))
        regime[i, j, k] = r.get("regime", "")
        for key, v in r.items():
            if key in skip or isinstance(v, str | dict) or v is None:
                continue
            arr = numeric.setdefault(key, np.full(shape, np.nan))
            arr[i, j, k] = float(v)
    ds = xr.Dataset(coords={"mu": list(spec.mu), "nu": list(spec.nu),
                            "seed": np.arange(spec.seeds)})
    for key in sorted(numeric):
        ds[key] = (("mu", "nu", "seed"), numeric[key])
    ds["ok"] = (("mu", "nu", "seed"), ok)
    ds["regime"] = (("mu", "nu", "seed"), regime.astype(str))
    ds["error"] = (("mu", "nu", "seed"), text.astype(str))
    ds["computed_by"] = (("mu", "nu", "seed"), versions.astype(str),
                         {"long_name": "grainpipe version that computed the point"})
    import datetime as _dt
    import sys

    ds.attrs.update({"sweep_json": json.dumps(spec.to_dict()),
                     "grainpipe_version": __version__, "command": " ".join(sys.argv),
                     "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                     "points": len(entries),
                     "failed": int((ok == 0).sum()),
                     "asymptotic": int(spec.N is None), "drag": spec.drag,
                     "masses": spec.masses, "mu_law": spec.mu_law,
                     "nu_law": spec.nu_law})
    from .files import write_netcdf_atomic

    write_netcdf_atomic(ds, out, what="sweep dataset",
                        safe=f"every point is kept in {store!s}/; free space and rerun "
                             "the same command to write it")
    return ds
