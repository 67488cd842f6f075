"""Text forms of results: the summary ``grainpipe run`` prints, and strict JSON.

JSON output spells infinities as the strings ``"inf"`` / ``"-inf"`` and undefined values
(NaN) as ``null``; the point store (:mod:`grainpipe.store`) reads them back.
"""

from __future__ import annotations

import json
import math
from typing import Any

from ._version import __version__

__all__ = ["decode_floats", "dumps_json", "encode_floats", "run_summary"]


def encode_floats(d: dict[str, Any]) -> dict[str, Any]:
    """``inf``, ``-inf`` as strings and NaN as ``None`` (strict JSON has neither)."""
    def one(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
        return v
    return {k: one(v) for k, v in d.items()}


def decode_floats(d: dict[str, Any]) -> dict[str, Any]:
    """The inverse of :func:`encode_floats` (``None`` becomes NaN)."""
    return {k: (math.inf if v == "inf" else -math.inf if v == "-inf" else
                math.nan if v is None else v) for k, v in d.items()}


def dumps_json(d: dict[str, Any]) -> str:
    """One line of strict JSON (:func:`encode_floats`)."""
    return json.dumps(encode_floats(d), allow_nan=False)


def run_summary(d: dict[str, Any]) -> str:
    """The human-readable summary of a :class:`~grainpipe.experiment.RunResult` dict."""
    lines = [f"grainpipe {__version__}: N={d['grains']} L={d['length']:g} "
             f"rho={d['density']:g} g={d['gravity']:g} mu={d['mu']:g} nu={d['nu']:g} "
             f"seed={d['seed']}"
             + (f" t_c={d['t_c']:g} ({d['tc_rule']})" if d["t_c"] else " t_c=0 (exact)")]

    def row(label: str, text: str) -> None:
        lines.append(f"  {label:<16} {text}")

    def pm(key: str) -> str:  # "+- err", or nothing when the run was not steady
        err = d.get(key + "_err")
        return "" if err is None or err != err else f" +- {err:.2g}"

    extra = [f"{k} {d[k]}" for k in ("mu_law", "nu_law") if d.get(k, "constant") != "constant"]
    if d.get("masses", "equal") != "equal":
        extra.append(f"masses {d['masses']}")
    if d.get("drag", "0") != "0":
        extra.append(f"drag {d['drag']} (gamma[,u] in natural units)")
    if extra:
        row("physics", "; ".join(extra))
    therm = f"{d['t_therm']:g}"
    if d["t_steady"] is not None:
        therm += f" (detected: transient over by t={d['t_steady']:g}"
        therm += (f"; {d['windows'] - 1} drifting window(s) discarded)" if d["windows"] > 1
                  else ")")
    row("thermalization", therm)
    row("measurement", f"{d['t_run']:g} time units, {d['samples']} samples")
    trends = [f"{name.replace('_', ' ')} {d[name + '_drift']:+.3g} +- "
              f"{d[name + '_drift_err']:.2g}" for name in ("flow_rate", "n_waves")
              if d.get(name + "_drift") is not None]
    if d["steady"]:
        row("steady", f"yes: no trend across the window beyond {d['drift_z']:.1f} standard "
                      f"errors ({', '.join(trends)})")
    else:
        row("steady", f"NO: {', '.join(trends)} across the window (largest trend "
                      f"{d['drift_z']:.1f} standard errors); averages may be transients, "
                      "no error bars")
    row("collisions", f"{d['events']} (measured), {d['events_total']} (total)")
    row("mean velocity", f"{d['mean_velocity']:.6g}{pm('mean_velocity')}")
    row("flow rate", f"{d['flow_rate']:.6g}{pm('flow_rate')} grains per unit time "
                     "(downward > 0)")
    row("cross-section", f"{d['cross_section_flux']:.6g}{pm('cross_section_flux')} "
                         "(counted crossings of x = 0)")
    row("collision rate", f"{d['collision_rate']:.6g}{pm('collision_rate')} per grain per "
                          "unit time")
    row("kinetic energy", f"{d['kinetic_energy']:.6g} (centre of mass "
                          f"{d['kinetic_energy_cm']:.6g}, fluctuations "
                          f"{d['kinetic_energy_fluct']:.6g})")
    if d.get("n_waves") is not None:
        nw = d["grains_per_wave"]
        row("density waves", f"{d['n_waves']:.3g}{pm('n_waves')} on average ({d['regime']}); "
            "N_w = " + ("inf (no wave)" if nw == math.inf else
                        f"{nw:.4g}{pm('grains_per_wave')} grains per wave")
            + ("" if d["wave_tracks"] == 0 else
               f"; wave velocity {d['wave_velocity']:.4g}, {d['wave_size']:.3g} grains "
               "inside a wave"))
    R = d.get("free_fall_ratio")
    if R is not None and R == R:
        from .freefall import ONE_SHOCK

        row("free fall", f"R = {R:.4g}{pm('free_fall_ratio')} (-<v> / sqrt(g L / 2))"
            + (": one shock per system, every grain falls from rest through the whole "
               "pipe; the flow rate is then sqrt(g rho N / 2) and grows with N, it is not "
               "a property of (mu, nu) (docs/atlas.md, \"The slow corner falls freely\")"
               if R >= ONE_SHOCK else ""))
    if d["steady"] and not d["errors_reliable"]:
        lines.append("  note: the run is shorter than 50 correlation times; error bars are "
                     "rough")
    if d["t_c"]:
        row("regularised (TC)", f"{d['elastic_events']} collisions")
    if d.get("record"):
        row("recording", d["record"])
    row("wall time", f"{d['wall_s']:.2f} s")
    return "\n".join(lines)
