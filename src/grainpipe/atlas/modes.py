"""The atlas's modes (:class:`AtlasMode`: the sizes of ``quick`` and ``full``), its parts
and the density, gravity and velocity unit of its points."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..laws import law_at
from ..schema import by_key

__all__ = ["CUT_AXES", "MODES", "PARTS", "RHO", "VELOCITY_UNIT", "AtlasMode", "G",
           "ladder_sites", "parts_with", "pick_sites", "point_store"]

#: the density and gravity of the atlas' points (the sweep's)
RHO = by_key("density").default_for("sweep")
G = by_key("gravity").default_for("sweep")
#: the natural velocity unit sqrt(g / rho) of the atlas' points
VELOCITY_UNIT = math.sqrt(G / RHO)
#: each cut's fixed coefficient and the one it varies
CUT_AXES = {"nu_to_1": ("mu", "nu"), "mu_to_0": ("nu", "mu"), "mu_to_0_slow": ("nu", "mu")}


@dataclass(frozen=True)
class AtlasMode:
    """Sizes of one atlas mode (``quick``: minutes; ``full``: hours, resumable)."""

    name: str
    #: cut name -> (the fixed coefficient's value, the values along the cut)
    cuts: dict = field(default_factory=dict)
    N0: int = 500
    N_max: int = 8000
    t_run: float = 1000.0
    t_therm_max: float = 1e5
    #: cuts whose doublings start warm (two copies of the previous steady state); the
    #: others start every N from the paper's start (in the slow corner a doubled state
    #: keeps its wave spacing for longer than any budget: docs/atlas.md)
    warm_cuts: tuple[str, ...] = ("nu_to_1",)
    target_rel_err: float | None = None
    transition_mus: tuple[float, ...] = (0.5,)
    transition_half: float = 0.15
    transition_step: float = 0.05
    transition_N: tuple[int, ...] = (1000, 10000)
    transition_refine: int = 3
    transition_t_run: float = 1000.0
    transition_t_therm_max: float = 5e4
    regularisation_points: tuple[tuple[float, float], ...] = ((0.2, 0.4), (0.3, 0.85))
    regularisation_N: int = 2000
    regularisation_t_c: tuple[float, ...] = (1e-10, 1e-8, 1e-6)
    regularisation_t_run: float = 1000.0
    map_grid: tuple[float, ...] = (0.1, 0.3, 0.5, 0.7, 0.9)
    map_N: int = 500
    map_t_c: tuple[float, ...] = (1e-10, 1e-6)
    warm_check: tuple[tuple[str, float], ...] = (("nu_to_1", 0.95), ("mu_to_0", 0.15),
                                                 ("mu_to_0_slow", 0.2))
    #: every cut point measured again with these regularisations (t_c, rule) at its last
    #: N (at most ``cut_regularisation_N``), against the default
    cut_regularisation: tuple[tuple[float, str], ...] = ((1e-10, "elastic"),
                                                         (1e-6, "elastic"), (1e-6, "mu"))
    cut_regularisation_N: int = 4000
    #: the asymptotic plane (Fig. 3 with every point asymptotic): its grid (empty: none)
    plane_grid: tuple[float, ...] = ()
    plane_N0: int = 500
    #: TC durations a cut or plane point that ends in a CollapseError is measured again
    #: with, in turn (its site keeps the one that worked for its larger N; empty: none);
    #: the regularisation part finds the slow corner's flow the same for t_c <= 1e-7
    collapse_t_c: tuple[float, ...] = ()
    #: independent starts each plane point on the diagonal mu = nu is measured from: a
    #: run there keeps a flow rate set by its start, so the asymptotic value is the mean
    #: over starts and its error their scatter (:func:`grainpipe.atlas.analysis.ensemble`)
    diagonal_seeds: int = 1
    #: starts a cold cut or plane site off the diagonal is measured from once its
    #: single-start ladder scatters between starts
    #: (:func:`grainpipe.atlas.analysis.start_scatter`; 0: never)
    scatter_seeds: int = 0
    #: longer thermalization budgets a cut or plane point not steady within
    #: ``t_therm_max`` is measured again with, in turn (the same start: the budget only
    #: bounds the search, so where the shorter one sufficed the result is the same)
    longer_t_therm: tuple[float, ...] = ()
    #: the late check of a site called asymptotic in a lattice of shocks (free-fall ratio
    #: below :data:`grainpipe.atlas.analysis.FREE_FALL`) at ``N >= from_N``,
    #: ``(t_end, window, from_N)``: its last level's first start run on to ``t_end``;
    #: a value that does not last is no asymptotic value (:func:`run_asymptotic`,
    #: ``last_late``). None: none
    last_late_check: tuple[float, float, int] | None = None
    #: a cold site whose value did not last to ``last_late_check`` is measured again at
    #: its last two levels from the late check's half-way time, and again from twice
    #: that with a late check twice as long where it still moved, up to this many
    #: stages (:func:`run_asymptotic`, ``late_retry``; True: one, False: none)
    late_retry: int = 0
    #: the late check of every cut and plane site, ``(t_end, window)``
    #: (:func:`run_asymptotic`, ``late``); None: none
    late_check: tuple[float, float] | None = None
    seed: int = 1
    #: the physics beyond the paper's model of every point, as ``(key, spelling)`` pairs
    #: (``mu_law``, ``nu_law``: sweep templates such as ``mcnamara:mu,V0``; ``drag``,
    #: ``masses``); empty: the paper's model (and the points of earlier versions)
    physics: tuple[tuple[str, str], ...] = ()
    #: the regularisation study's other physics at each of its points: McNamara's law on
    #: mu with these V0 (natural velocity units) and t_c = 0, and these drags (gamma in
    #: sqrt(rho g)) with the default TC model
    regularisation_v0: tuple[float, ...] = ()
    regularisation_drag: tuple[float, ...] = ()

    def point_physics(self, mu: float, nu: float) -> dict:
        """The physics keys of a point at ``(mu, nu)`` (a law's ``E`` is the point's)."""
        out = {}
        for key, spec in self.physics:
            if key in ("mu_law", "nu_law"):
                spec = law_at(spec, mu if key == "mu_law" else nu, key[:2])
            out[key] = spec
        return out


#: the atlas's parts, in the order they run
PARTS = ("cuts", "transition", "regularisation", "warm", "plane")

#: the atlas's modes by name
MODES = {
    "quick": AtlasMode(
        "quick",
        cuts={"nu_to_1": (0.3, (0.85, 0.9, 0.95, 0.99)),
              "mu_to_0": (0.85, (0.3, 0.15, 0.07, 0.03)),
              "mu_to_0_slow": (0.5, (0.45, 0.3, 0.2, 0.1))}),
    "full": AtlasMode(
        "full",
        cuts={"nu_to_1": (0.3, (0.85, 0.9, 0.93, 0.95, 0.97, 0.98, 0.99)),
              "mu_to_0": (0.85, (0.3, 0.2, 0.15, 0.1, 0.07, 0.05, 0.03)),
              "mu_to_0_slow": (0.5, (0.45, 0.4, 0.3, 0.25, 0.2, 0.15, 0.1, 0.05))},
        N0=1000, N_max=1 << 17, t_run=2000.0, t_therm_max=2e5, target_rel_err=0.03,
        transition_mus=(0.15, 0.3, 0.5, 0.7), transition_step=0.025,
        transition_N=(1000, 10000, 100000), transition_refine=4,
        transition_t_run=2000.0, transition_t_therm_max=1e5,
        regularisation_points=((0.2, 0.4), (0.3, 0.85), (0.1, 0.6), (0.15, 0.65),
                               (0.3, 0.5), (0.3, 0.7)),
        regularisation_N=4000, regularisation_t_c=(1e-11, 1e-10, 1e-9, 1e-8, 1e-7, 1e-6),
        regularisation_t_run=2000.0, cut_regularisation_N=16384,
        regularisation_v0=(0.01, 0.1, 1.0), regularisation_drag=(1e-4, 1e-3, 1e-2),
        map_grid=tuple(np.round(np.arange(0.1, 0.91, 0.1), 2)), map_N=1000,
        plane_grid=tuple(np.round(np.arange(0.05, 0.951, 0.05), 2)),
        collapse_t_c=(1e-8, 1e-7), diagonal_seeds=8, scatter_seeds=4,
        late_check=(1e5, 5000.0), longer_t_therm=(8e5,),
        last_late_check=(1e6, 1e4, 16000), late_retry=2),
}


def _sites(mode: AtlasMode) -> list[tuple[str, float, float]]:
    """The mode's cut sites, ``(cut, mu, nu)``, in each cut's order (a site on two cuts
    twice)."""
    out = []
    for cut, (fixed, values) in mode.cuts.items():
        fixed_name, _ = CUT_AXES[cut]
        for v in values:
            mu, nu = (fixed, v) if fixed_name == "mu" else (v, fixed)
            out.append((cut, float(mu), float(nu)))
    return out


def _diagonal_seeds(n: int, mu: float, nu: float) -> int:
    """The plane's starts per level: ``n`` on the diagonal, one elsewhere."""
    return n if mu == nu else 1


def ladder_sites(mode: AtlasMode, part: str) -> list[tuple[float, float]]:
    """The ``(mu, nu)`` sites of a ladder part (``cuts``: each once; ``plane``: the 19 x
    19 grid of the full mode), in their order; none for the other parts."""
    if part == "cuts":
        return list(dict.fromkeys((mu, nu) for _, mu, nu in _sites(mode)))
    if part == "plane":
        return [(float(mu), float(nu)) for mu in mode.plane_grid for nu in mode.plane_grid]
    return []


def pick_sites(mode: AtlasMode, given: list[tuple[float, float]],
               parts: tuple[str, ...]) -> tuple[tuple[float, float], ...]:
    """The sites ``given`` (``(mu, nu)`` pairs, as typed: ``--site``) as the mode's own
    sites of the ladder parts among ``parts``, each within 1e-9 of one.

    Raises
    ------
    ParameterError
        A site that no ladder part among ``parts`` holds (naming the sites allowed), or
        no ladder part among ``parts`` at all.
    """
    from ..errors import ParameterError

    ladders = [p for p in parts if ladder_sites(mode, p)]
    if not ladders:
        raise ParameterError(f"--site picks sites of the ladder parts (cuts, plane) of the "
                             f"{mode.name} mode; the parts asked for ({', '.join(parts)}) "
                             "have none")
    known = list(dict.fromkeys(s for p in ladders for s in ladder_sites(mode, p)))
    out = []
    for mu, nu in given:
        hit = next((s for s in known if abs(s[0] - mu) < 1e-9 and abs(s[1] - nu) < 1e-9),
                   None)
        if hit is None:
            g = sorted(mode.plane_grid)
            grid = (f"the plane's grid: mu and nu in {g[0]:g}, {g[1]:g}, ..., {g[-1]:g}"
                    if "plane" in ladders and len(g) > 1 else "")
            cuts = ("the cuts': " + ", ".join(f"({a:g}, {b:g})" for a, b
                                              in ladder_sites(mode, "cuts"))
                    if "cuts" in ladders else "")
            raise ParameterError(
                f"site ({mu:g}, {nu:g}) is not a site of the {mode.name} mode's "
                f"{' or '.join(ladders)}; allowed: {'; '.join(filter(None, [grid, cuts]))}")
        out.append(hit)
    return tuple(dict.fromkeys(out))


def parts_with(mode: AtlasMode, parts: tuple[str, ...],
               sites: tuple[tuple[float, float], ...] | None) -> tuple[str, ...]:
    """The parts among ``parts`` a run computes: all of them, or with ``sites`` picked
    (:func:`pick_sites`) the ladder parts that hold one of them (the others are reported
    from their stored points)."""
    if sites is None:
        return tuple(parts)
    return tuple(p for p in parts if set(sites) & set(ladder_sites(mode, p)))


def point_store(out: str | Path, mode: AtlasMode) -> Path:
    """Where :func:`grainpipe.atlas.run_atlas` keeps a mode's points under ``out`` (one
    folder per part)."""
    return Path(out) / "points" / mode.name
