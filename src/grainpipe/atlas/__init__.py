"""The asymptotic atlas: where the paper stopped (``grainpipe atlas``).

Parts (each resumable, each saved as ``DIR/atlas_PART.nc`` with its figure):

* ``cuts``: N_w, flow rate, wave velocity and size and thermalization time in the
  asymptotic limit along three cuts (nu -> 1 at mu = 0.3, mu -> 0 at nu = 0.85 and at
  nu = 0.5), N doubled with warm starts until asymptotic, power-law fits;
* ``transition``: the Fano factor of the density field across mu = nu, refined around
  where it crosses 1, at several N: where the flocculent regime begins, and whether the
  change is sudden;
* ``regularisation``: how flow rate, N_w and the coldness of the flow move with the TC
  duration and rule, at a few points and on a coarse map;
* ``warm``: warm against cold starts at three points;
* ``plane`` (full mode): Fig. 3 with every point asymptotic, and the N used at each.

``DIR/atlas.json``, ``DIR/ATLAS.md`` and ``DIR/REPORT.html`` (the same, with the figures
embedded) hold every result; docs/atlas.md the definitions.

Modules, each importing only from those before it: ``modes`` (the quick and full
sizes), ``analysis`` (the judgements: asymptotic, late check, transition), ``points``
(one measurement), ``levels`` (a batch of a ladder's points), ``late`` (the late checks
and the measurements again from the late state), ``outlook`` (what is left, priced),
``ladder`` (:func:`~grainpipe.atlas.ladder.run_asymptotic`, by rounds or by site),
``run`` (the parts), ``output`` (figures, ATLAS.md), and this one (:func:`run_atlas`).
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

from ..errors import ParameterError
from ..executor import warn_old_versions
from ..files import check_writable, write_netcdf_atomic, write_text_atomic
from ..store import make_dir, stored_wall_time
from .modes import MODES, PARTS, AtlasMode, parts_with, pick_sites, point_store
from .run import estimate_cost, part_builders, plane_outlook

__all__ = ["MODES", "PARTS", "AtlasMode", "atlas_mode", "check_physics", "estimate_cost",
           "parts_with", "pick_sites", "plane_outlook", "point_store", "run_atlas"]


def atlas_mode(mode: str | AtlasMode, *, N_max: int | None = None) -> AtlasMode:
    """A mode by name (or as given), with its largest N replaced by ``N_max`` if given.

    The ladders double N from the mode's first N until asymptotic or until the next N
    would exceed ``N_max`` (or N_max is out of their reach,
    :func:`grainpipe.atlas.analysis.out_of_reach`); a larger ``N_max`` lets the sites
    that ended at or short of the mode's own N_max (their N_w a lower bound) double on
    from their stored levels (a cluster's
    run), a smaller one reports the store as it stood at that N. The stored points are
    the same either way: N_max is not part of a point's key.
    """
    m = MODES.get(mode) if isinstance(mode, str) else mode
    if m is None:
        raise ParameterError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    if N_max is None:
        return m
    if isinstance(N_max, bool) or not isinstance(N_max, int) or N_max < m.N0:
        raise ParameterError(f"N_max (--n-max) must be an integer >= {m.N0} (the {m.name} mode's "
                             f"first N), got {N_max!r}")
    return replace(m, N_max=N_max)


def check_physics(physics: dict | None) -> tuple[tuple[str, str], ...]:
    """The atlas' physics, checked, without the paper's defaults (their points keep the
    keys of earlier versions)."""
    from ..laws import law_at, parse_drag, parse_masses

    defaults = {"mu_law": "constant", "nu_law": "constant", "drag": "0", "masses": "equal"}
    out = []
    for key, value in sorted((physics or {}).items()):
        if key not in defaults:
            raise ParameterError(f"unknown atlas physics {key!r}; allowed: "
                                 + ", ".join(defaults))
        if value is None or str(value).strip().lower() == defaults[key]:
            continue
        if key in ("mu_law", "nu_law"):
            law_at(value, 0.5, key[:2])  # a template with the axis' name as its E
        elif key == "drag":
            value = parse_drag(value).spec()
        else:
            masses = parse_masses(value)
            if masses.kind == "given":
                raise ParameterError("atlas masses must be uniform:LOW,HIGH (its points "
                                     "differ in N)")
            value = masses.spec()
        if value not in ("0", "equal"):
            out.append((key, str(value)))
    return tuple(out)


def _say_in_flight(store: Path, log) -> None:
    """One line on the points an earlier run left in flight, which resume from their
    checkpoints (:func:`grainpipe.resume.in_flight`)."""
    from ..resume import in_flight

    runs = [r for r in in_flight(store) if "mu" in r["identity"]]
    if not runs:
        return

    def one(r):
        i = r["identity"]
        kind = "late check" if i.get("late") else "point"
        saved = time.strftime("%Y-%m-%d %H:%M", time.localtime(r["saved"]))
        return f"({i['mu']:g}, {i['nu']:g}) N = {i['N']} {kind} ({r['phase']}, saved {saved})"

    log(f"atlas: {len(runs)} point(s) have checkpoints and go on from them: "
        + "; ".join(one(r) for r in runs))


def run_atlas(out: str | Path, mode: str | AtlasMode = "quick", *,
              parts: tuple[str, ...] = PARTS, workers: int | None = None, client=None,
              progress: bool = False, log=print, accept_old: bool = False,
              physics: dict | None = None, compute: bool = True,
              N_max: int | None = None,
              sites: list[tuple[float, float]] | None = None) -> dict:
    """Compute (or resume) the atlas into ``out``; returns the paths written by part.

    ``sites`` (``(mu, nu)`` pairs, :func:`~grainpipe.atlas.modes.pick_sites`): only the
    ladders at these sites are computed (those of the cuts and the plane among ``parts``
    that hold one); every other point is read from the store, and the report covers
    everything stored.

    ``N_max`` replaces the mode's largest N (:func:`atlas_mode`): the sites that ended
    at the mode's own N_max, or out of its reach, double on from their stored levels.

    ``compute=False`` computes nothing: the figures, data, ``atlas.json`` and
    ``ATLAS.md`` are written from the points stored so far (a partial report of a long
    run, safe beside the run itself), and say how many points are still missing.

    ``physics`` runs every point with physics beyond the paper's model: ``mu_law`` /
    ``nu_law`` as sweep templates (``"mcnamara:mu,V0"``: the law's ``E`` is each point's
    ``mu``), ``drag`` (``"GAMMA[,U]"``), ``masses`` (``"uniform:LOW,HIGH"``); the points
    are stored under their own keys, next to the paper's.

    Every measurement is kept in ``out/points/MODE/PART/`` as it finishes, and every
    finished part as ``out/atlas_PART.json``: rerunning the same command resumes.
    """
    from . import output

    m = atlas_mode(mode, N_max=N_max)
    bad = set(parts) - set(PARTS)
    if bad:
        raise ParameterError(f"unknown atlas part(s) {', '.join(sorted(bad))}; allowed: "
                             f"{', '.join(PARTS)}")
    m = replace(m, physics=check_physics(physics))
    picked = None if sites is None else pick_sites(m, sites, tuple(parts))
    parts = parts_with(m, tuple(parts), picked)
    out = make_dir(out, "the output directory")
    check_writable(out, "the atlas")  # before anything is computed
    store = point_store(out, m)
    tally: dict = {}

    def run(here: bool) -> dict:
        return {"workers": workers, "client": client, "progress": progress and here,
                "accept_old": accept_old, "compute": here, "tally": tally}

    if compute:
        _say_in_flight(store, log)
    builders = part_builders(m, store, picked)
    at = "; only at " + ", ".join(f"({mu:g}, {nu:g})" for mu, nu in picked) if picked else ""
    data: dict = {}
    timings: dict[str, float] = {}
    # the parts asked for are computed; the others are reported from their stored points
    # (a run of one part never drops the others from atlas.json and ATLAS.md)
    for part in PARTS:
        here = compute and part in parts
        t0 = time.perf_counter()
        log(f"atlas: {part} ({m.name}{at})" if here else
            f"atlas: {part} ({m.name}, from the points stored so far)")
        data |= builders[part](run(here))
        if here:
            timings[part] = time.perf_counter() - t0
        warn_old_versions(tally.pop("old", {}), accept_old)
    data["compute"] = {part: stored_wall_time(store / part) for part in PARTS}
    if tally.get("missing") or not compute:
        # distinct files (the cuts and the plane share points, levels reread theirs):
        # those read, and those this run computed
        files = tally.get("files", set()) | tally.get("written", set())
        data["partial"] = {"stored": len(files) if files else tally.get("stored", 0),
                           "missing": tally.get("missing", 0),
                           "computed_parts": [p for p in PARTS if compute and p in parts],
                           **({"computed_sites": [list(s) for s in picked]}
                              if picked and compute else {})}
    if not compute and not tally.get("stored"):
        log(f"warning: no point of the {m.name} mode is stored under {store}/ (is this "
            "the run's --out, and its mode --quick or --full?)")
    written = {"figures": output.figures(data, out)}
    import xarray as xr  # noqa: F401  (datasets below)

    from .._version import __version__

    nc = []
    for name, ds in output.datasets(data).items():
        ds.attrs.update({"grainpipe_version": __version__, "atlas_mode": m.name})
        path = out / f"atlas_{name}.nc"
        write_netcdf_atomic(ds, path, what="atlas data",
                            safe=f"every point is kept in {store}/; free space and rerun "
                                 "the same command")
        nc.append(str(path))
    written["data"] = nc
    data["mode"] = m.name
    data["N_max"] = m.N_max
    data["physics"] = dict(m.physics)
    data["grainpipe_version"] = __version__
    data["timings_s"] = timings
    written["json"] = [str(output.write_atlas_json(data, out / "atlas.json"))]
    md = output.write_atlas_md(data, out / "ATLAS.md", m.name, timings)
    from ..report import write_html_report

    html = write_html_report(out / "REPORT.html", f"grainpipe atlas ({m.name} mode)",
                             md.read_text(), {
                                 "Divergence cuts": out / "atlas_cuts.png",
                                 "The transition at mu = nu": out / "atlas_transition.png",
                                 "Dependence on the regularisation of collapse":
                                     out / "atlas_regularisation.png",
                                 "The asymptotic plane": [out / "atlas_plane.png",
                                                          out / "atlas_ladders.png"]})
    written["report"] = [str(md), str(html)]
    if compute:
        write_text_atomic(out / "atlas_parts.json", json.dumps(sorted(parts)))
    return written
