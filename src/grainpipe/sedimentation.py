"""Sedimentation in the closed pipe: what ``grainpipe run --floor E`` does.

:class:`Sedimentation` follows a :class:`~grainpipe.closed.ClosedPipe` from the initial
condition until every grain is at rest (or until ``t_max``), sampling the energies, the
number of grains at rest and the height of the highest grain.

>>> from grainpipe import Params
>>> s = Sedimentation(t_max=2000.0, sample_dt=10.0).compute(
...     Params(N=50, mu=0.5, nu=0.9, rho=100.0, floor=0.8))
>>> s.settled, s.n_rest
(True, 50)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._progress import bar as progress_bar
from ._version import __version__
from .closed import DEFAULT_REST_HEIGHT, ClosedPipe
from .errors import ParameterError
from .params import Params
from .schema import check_real

__all__ = ["Sedimentation", "sedimentation_summary"]


class Sedimentation:
    """A closed pipe run until its column is at rest.

    Parameters
    ----------
    t_max : float
        Longest simulated time (natural time units ``1 / sqrt(rho g)``).
    sample_dt : float, optional
        Time between samples (natural units); default ``t_max / 1000``. Sampling stops
        once every grain rests.
    rest_height : float
        :class:`~grainpipe.closed.ClosedPipe`'s rest height (natural length units).
    """

    def __init__(self, t_max: float = 5000.0, sample_dt: float | None = None,
                 rest_height: float = DEFAULT_REST_HEIGHT):
        self.t_max = check_real("t_run", t_max, low=0.0, low_open=True)
        self.sample_dt = (self.t_max / 1000.0 if sample_dt is None
                          else check_real("sample_dt", sample_dt, low=0.0, low_open=True))
        self.rest_height = rest_height
        self.pipe: ClosedPipe | None = None
        self.samples: dict[str, np.ndarray] = {}

    def compute(self, params: Params, progress: bool = False) -> Sedimentation:
        """Run ``params`` (which must have a floor); returns ``self``."""
        if not params.floor.closed:
            raise ParameterError("a sedimentation needs a floor (--floor E)")
        pipe = ClosedPipe(params, rest_height=self.rest_height)
        unit = params.time_unit
        dt = self.sample_dt * unit
        n = max(1, math.ceil(self.t_max / self.sample_dt - 1e-9))
        parts = []
        with progress_bar(total=n, unit="sample", desc="sedimentation",
                          progress=bool(progress), leave=False) as bar:
            for _ in range(n):
                parts.append(pipe.sample(min(dt, self.t_max * unit - pipe.time), 1))
                bar.update(1)
                if pipe.settled or pipe.time >= self.t_max * unit:
                    break
        self.samples = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        self.samples["time"] = self.samples["time"] / unit
        self.pipe = pipe
        return self

    # ------------------------------------------------------------------ results
    @property
    def settled(self) -> bool:
        """Whether every grain came to rest within ``t_max``."""
        return self.pipe.settled

    @property
    def settle_time(self) -> float | None:
        """When the last grain came to rest (natural time units), ``None`` if not."""
        t = self.pipe.settle_time
        return None if t is None else t / self.pipe.params.time_unit

    @property
    def n_rest(self) -> int:
        """Grains at rest at the end."""
        return self.pipe.n_rest

    def rest_fraction_time(self, fraction: float) -> float | None:
        """When a ``fraction`` of the grains had come to rest (natural time units; exact,
        from the rest times, not the samples), ``None`` if not within ``t_max``."""
        need = max(1, math.ceil(fraction * self.pipe.N - 1e-9))
        times = self.pipe.rest_times
        if times.size < need:
            return None
        return float(times[need - 1]) / self.pipe.params.time_unit

    def to_dict(self) -> dict[str, Any]:
        """Self-describing JSON-ready results: the parameters, the floor and the rule of
        rest, the outcome and the sampled series."""
        pipe = self.pipe
        p = pipe.params
        out: dict[str, Any] = {
            "grainpipe_version": __version__, "closed": True,
            "grains": p.N, "length": p.L, "density": p.rho, "gravity": p.g,
            "diameter": p.d, "mu": p.mu, "nu": p.nu, "seed": p.seed, "t_c": p.t_c,
            "tc_rule": p.tc_rule, "mu_law": p.mu_law.spec(), "nu_law": p.nu_law.spec(),
            "masses": p.masses.label, "drag": p.drag.spec(), "floor": p.floor.spec(),
            "laws": {"floor": p.floor.describe(), "mu": p.mu_law.describe(),
                     "nu": p.nu_law.describe(), "drag": p.drag.describe()},
            "rest_height": pipe.rest_height, "t_max": self.t_max,
            "sample_dt": self.sample_dt, "time_unit": p.time_unit,
            "settled": pipe.settled, "settle_time": self.settle_time,
            "half_rest_time": self.rest_fraction_time(0.5),
            "rest_time_90": self.rest_fraction_time(0.9),
            "time": pipe.time / p.time_unit, "n_rest": pipe.n_rest,
            "events": pipe.events, "bounces": pipe.bounces, "collisions": pipe.collisions,
            "elastic_events": pipe.elastic_events,
            "kinetic_energy": pipe.kinetic_energy, "potential_energy": pipe.potential_energy,
            "column_top": float(pipe.positions[-1]),
        }
        out["series"] = {k: v.tolist() for k, v in self.samples.items()}
        return out

    def plot(self, ax=None):
        """Kinetic energy and grains at rest against time; returns the axes."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots(figsize=(6, 3.5))
        s = self.samples
        ke = np.where(s["kinetic"] > 0, s["kinetic"], np.nan)
        ax.semilogy(s["time"], ke, color="C0")
        ax.set_xlabel("time (1/sqrt(rho g))")
        ax.set_ylabel("kinetic energy", color="C0")
        twin = ax.twinx()
        twin.plot(s["time"], s["n_rest"], color="C1")
        twin.set_ylabel("grains at rest", color="C1")
        return ax


def sedimentation_summary(d: dict[str, Any]) -> str:
    """The human-readable summary of :meth:`Sedimentation.to_dict`."""
    lines = [f"grainpipe {d['grainpipe_version']}: closed pipe, floor {d['floor']}; "
             f"N={d['grains']} L={d['length']:g} rho={d['density']:g} g={d['gravity']:g} "
             f"mu={d['mu']:g} nu={d['nu']:g} seed={d['seed']}"
             + (f" t_c={d['t_c']:g} ({d['tc_rule']})" if d["t_c"] else " t_c=0 (exact)")]
    extra = [f"{k} {d[k]}" for k in ("mu_law", "nu_law") if d[k] != "constant"]
    if d["masses"] != "equal":
        extra.append(f"masses {d['masses']}")
    if d["drag"] != "0":
        extra.append(f"drag {d['drag']} (gamma[,u] in natural units)")
    if extra:
        lines.append(f"  {'physics':<16} {'; '.join(extra)}")
    if d["settled"]:
        state = (f"yes, every grain at rest by t={d['settle_time']:.6g} (half by "
                 f"{d['half_rest_time']:.6g}, 90 % by {d['rest_time_90']:.6g})")
    else:
        state = (f"NO: {d['n_rest']} of {d['grains']} grains at rest at t={d['time']:g} "
                 f"(t_max); kinetic energy {d['kinetic_energy']:.3g}")
    lines.append(f"  {'settled':<16} {state}")
    lines.append(f"  {'events':<16} {d['events']} ({d['collisions']} collisions, "
                 f"{d['bounces']} bounces, {d['elastic_events']} made elastic by the TC "
                 "model)")
    lines.append(f"  {'rest rule':<16} a bounce rising less than {d['rest_height']:g} / rho, "
                 "or within t_c of the grain's previous event")
    return "\n".join(lines)
