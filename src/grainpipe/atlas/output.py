"""The atlas's outputs: its datasets (netCDF), figures (PNG + PDF) and ATLAS.md, drawn
from the parts' data alone."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..figures import save, style
from ..files import write_text_atomic
from ..report import fmt_value as _f
from ..schema import by_key
from ..summary import encode_floats
from . import analysis as A
from .modes import RHO, VELOCITY_UNIT, G
from .outlook import fmt_duration

# what the measurement again from the late state judges against the late value, by
# :data:`grainpipe.atlas.analysis.RETRY_VALUE`
_RETRY_JUDGED = {
    "level": "the last level's value (the mean over its starts with their scatter's "
             "error; a one-start level's, that start's with its own)",
    "first start": "the last level's first start's value (with that run's own error)"}

__all__ = ["datasets", "figures", "write_atlas_json", "write_atlas_md"]


def _nan(x):
    return math.nan if x is None else float(x)


# ---------------------------------------------------------------------------- datasets
def datasets(data: dict) -> dict:
    """``xarray.Dataset`` per figure: cuts, transition, regularisation (points and map)."""
    import xarray as xr

    out = {}
    if "cuts" in data:
        rows = [(c["name"], p) for c in data["cuts"] for p in c["points"]]
        keys = ("mu", "nu", "N", "grains_per_wave", "grains_per_wave_err", "flow_rate",
                "flow_rate_err", "t_therm", "t_therm_final", "wave_velocity", "wave_size",
                "collision_rate", "fano", "cold_ratio", "free_fall_ratio")
        ds = xr.Dataset({k: ("point", [_nan(p.get(k)) for _, p in rows]) for k in keys})
        ds["converged"] = ("point", [int(bool(p["converged"])) for _, p in rows])
        ds["cut"] = ("point", [c for c, _ in rows])
        ds.attrs["description"] = ("divergence cuts: asymptotic points (grains_per_wave a "
                                   "lower bound where converged = 0)")
        out["cuts"] = ds
    if data.get("plane"):
        rows = data["plane"]
        keys = ("mu", "nu", "N", "grains_per_wave", "grains_per_wave_err", "flow_rate",
                "flow_rate_err", "t_therm", "t_therm_final", "collision_rate", "fano",
                "cold_ratio", "free_fall_ratio")
        ds = xr.Dataset({k: ("point", [_nan(p.get(k)) for p in rows]) for k in keys})
        ds["converged"] = ("point", [int(bool(p["converged"])) for p in rows])
        ds["free_fall"] = ("point", [int(bool(p.get("free_fall"))) for p in rows])
        ds["free_fall_ratio"].attrs["description"] = (
            "-<v> / sqrt(g L / 2) at the largest N: 1 for one shock per system")
        ds.attrs["description"] = ("the asymptotic plane: each site's last N "
                                   "(grains_per_wave a lower bound where converged = 0)")
        out["plane"] = ds
        levels = [(p, lv) for p in rows for lv in p.get("levels") or ()]
        if levels:
            ds = xr.Dataset({
                "mu": ("level", [p["mu"] for p, _ in levels]),
                "nu": ("level", [p["nu"] for p, _ in levels]),
                **{k: ("level", [_nan(lv.get(k)) for _, lv in levels])
                   for k in ("N", "flow_rate", "grains_per_wave", "free_fall_ratio", "t_c",
                             "t_from", "wall_s")},
                "site_converged": ("level", [int(bool(p["converged"])) for p, _ in levels]),
                "site_ended": ("level", [int(_ended(p)) for p, _ in levels])})
            ds["t_from"].attrs["description"] = ("measured from this time on (the late "
                                                 "state); NaN: from the start")
            ds.attrs["description"] = (
                "every level of every plane site's ladder (N doubling at fixed density); "
                "site_ended = 1: the site ended short of the rule, its last N_w a lower "
                "bound")
            out["ladders"] = ds
    if "transition_curves" in data:
        rows = [(c["mu"], c["N"], i) for c in data["transition_curves"]
                for i in range(len(c["nu"]))]
        cur = {(c["mu"], c["N"]): c for c in data["transition_curves"]}
        ds = xr.Dataset({k: ("point", [_nan(cur[(m, n)][k][i]) for m, n, i in rows])
                         for k in ("nu", "fano", "fano_err", "n_waves", "cold_ratio",
                                   "flow_rate", "t_therm")})
        ds["mu"] = ("point", [m for m, _, _ in rows])
        ds["N"] = ("point", [n for _, n, _ in rows])
        ds["steady"] = ("point", [int(cur[(m, n)]["steady"][i]) for m, n, i in rows])
        ds.attrs["description"] = "Fano factor of window counts (200 grains) across mu = nu"
        out["transition"] = ds
    if "regularisation" in data:
        rows = data["regularisation"]
        ds = xr.Dataset({k: ("run", [_nan(r.get(k)) for r in rows])
                         for k in ("mu", "nu", "N", "t_c", "flow_rate", "flow_rate_err",
                                   "collision_rate", "grains_per_wave", "cold_ratio",
                                   "elastic_events", "events_total")})
        ds["tc_rule"] = ("run", [r["tc_rule"] for r in rows])
        ds["mu_law"] = ("run", [r.get("mu_law", "constant") for r in rows])
        ds["drag"] = ("run", [r.get("drag", "0") for r in rows])
        ds["steady"] = ("run", [int(r["steady"]) for r in rows])
        ds["computed"] = ("run", [int(not r.get("missing")) for r in rows])
        ds.attrs["description"] = "the regularisation study: results against t_c and rule"
        out["regularisation"] = ds
    if data.get("regularisation_map"):
        rows = data["regularisation_map"]
        ds = xr.Dataset({"mu": ("point", [r["mu"] for r in rows]),
                         "nu": ("point", [r["nu"] for r in rows]),
                         "depends": ("point", [int(r["depends"]) for r in rows]),
                         "computed": ("point", [int(not r.get("missing")) for r in rows])})
        for j, t in enumerate(rows[0]["t_c"]):
            for k in ("flow_rate", "grains_per_wave", "collision_rate", "cold_ratio"):
                ds[f"{k}_tc{j}"] = ("point", [_nan(r[k][j]) for r in rows])
                ds[f"{k}_tc{j}"].attrs["t_c"] = t
        ds.attrs["description"] = "where the results depend on the regularisation"
        out["regularisation_map"] = ds
    return out


# ---------------------------------------------------------------------------- figures
def figures(data: dict, out: Path) -> list[str]:
    """Draw every figure the data allows; returns the paths written (PNG and PDF)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    with style():
        if "cuts" in data:
            fig = _figure_cuts(data["cuts"], plt)
            written += save(fig, out / "atlas_cuts")
        if data.get("transition_curves"):
            fig = _figure_transition(data, plt)
            written += save(fig, out / "atlas_transition")
        if data.get("regularisation"):
            fig = _figure_regularisation(data, plt)
            written += save(fig, out / "atlas_regularisation")
        if data.get("plane"):
            fig = _figure_plane(data["plane"], plt)
            written += save(fig, out / "atlas_plane")
            if any(_ended(p) and len(p.get("levels") or ()) > 1 for p in data["plane"]):
                fig = _figure_ladders(data["plane"], plt)
                written += save(fig, out / "atlas_ladders")
    plt.close("all")
    return written


def _figure_cuts(cuts, plt):
    fig, axes = plt.subplots(2, len(cuts), figsize=(2.6 * len(cuts), 4.6), squeeze=False)
    for j, c in enumerate(cuts):
        pts = c["points"]
        x = np.array([(1 - p["nu"]) if c["name"] == "nu_to_1" else p["mu"] for p in pts])
        nw = np.array([_nan(p["grains_per_wave"]) for p in pts])
        enw = np.array([_nan(p["grains_per_wave_err"]) for p in pts])
        q = np.array([_nan(p["flow_rate"]) for p in pts])
        eq = np.array([_nan(p["flow_rate_err"]) for p in pts])
        conv = np.array([bool(p["converged"]) for p in pts])
        dep = np.array([bool((p.get("regularisation") or {}).get("depends", False))
                        for p in pts])
        ax = axes[0, j]
        _cut_points(ax, x, nw, enw, conv, dep, "C0")
        _other_regularisations(ax, x, pts, "grains_per_wave")
        f = c.get("fit") or {}
        fit = None
        if math.isfinite(f.get("exponent", math.nan)) and f.get("holds", True):
            xs = np.geomspace(*f["range"], 20)
            (fit,) = ax.plot(xs, f["prefactor"] * xs ** (-f["exponent"]), "k--", lw=0.8,
                             label=f"$a = {f['exponent']:.2f} \\pm {f['exponent_err']:.2f}$")
        if _loggable(ax, x, nw):
            ax.set_xscale("log")
            ax.set_yscale("log")
            _plain_log_ticks(ax)
            if fit is not None:
                ax.legend(handles=[fit], fontsize=6)
        var = "1 - \\nu" if c["name"] == "nu_to_1" else "\\mu"
        fixed = f"$\\mu = {c['mu']}$" if "mu" in c else f"$\\nu = {c['nu']}$"
        ax.set_title(f"{c['name']}: {fixed}")
        ax.set_ylabel("$N_w$")
        ax = axes[1, j]
        _cut_points(ax, x, q, eq, conv, dep, "C1")
        _other_regularisations(ax, x, pts, "flow_rate")
        if _loggable(ax, x, q, log_values=False):
            ax.set_xscale("log")
            _plain_log_ticks(ax, y=False)
        ax.set_xlabel(f"${var}$")
        ax.set_ylabel("flow rate")
    keys: dict[str, object] = {}  # one legend for all panels, below them
    for ax in axes.flat:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if not label.startswith("$a ="):
                keys.setdefault(label, h)
    fig.tight_layout(rect=(0, 0.1 if keys else 0, 1, 1))
    if keys:
        fig.legend(list(keys.values()), list(keys), loc="lower center", ncol=3, fontsize=7,
                   frameon=False)
    return fig


def _cut_points(ax, x, y, err, conv, dep, color):
    """A cut's values: filled where asymptotic and independent of the regularisation,
    open where asymptotic but depending on it, red triangles where not converged."""
    err = np.where(np.isfinite(err), err, 0)
    ax.errorbar(x[conv & ~dep], y[conv & ~dep], yerr=err[conv & ~dep], fmt="o", ms=4,
                color=color, label="asymptotic")
    if (conv & dep).any():
        ax.errorbar(x[conv & dep], y[conv & dep], yerr=err[conv & dep], fmt="o", ms=4,
                    mfc="none", color=color, label="asymptotic, depends on t_c")
    if (~conv).any():
        ax.plot(x[~conv], y[~conv], "^", ms=5, mfc="none", color="C3",
                label="not converged (N_w a lower bound; flow rate at the largest N)")


_REG_MARKERS = ("v", "s", "D", "x", "+", "*")


def _other_regularisations(ax, x, pts, key):
    """Each cut point's values under its other regularisations (small grey markers, one
    per t_c and rule, at the regularisation part's N), where measured."""
    seen: dict[str, str] = {}
    for xi, p in zip(x, pts, strict=True):
        r = p.get("regularisation") or {}
        for t_c, rule, value in zip(r.get("t_c", ()), r.get("tc_rule", ()), r.get(key, ()),
                                    strict=False):
            value = _nan(value)
            if not math.isfinite(value):
                continue
            name = f"other: t_c = {t_c:g}" + (", mu rule" if rule == "mu" else "")
            first = name not in seen  # labelled once per panel
            marker = seen.setdefault(name, _REG_MARKERS[len(seen) % len(_REG_MARKERS)])
            ax.plot([xi], [value], marker, ms=3, color="0.55", mfc="none", mew=0.6,
                    label=name if first else None, zorder=1)


def _loggable(ax, x, values, *, log_values: bool = True) -> bool:
    """Whether the points (x, values) can go on log axes (``values`` on a linear one if
    not ``log_values``); if none can (a partial report before any point is computed), the
    panel says so instead."""
    x, v = np.asarray(x, float), np.asarray(values, float)
    ok = np.isfinite(x) & np.isfinite(v) & (x > 0)
    if log_values:
        ok &= v > 0
    if not ok.any():
        ax.text(0.5, 0.5, "not computed yet", transform=ax.transAxes, ha="center",
                va="center", color="0.4")
        ax.set_xticks([])
        ax.set_yticks([])
        return False
    one = np.unique(x[ok])
    if len(one) == 1:  # one point (a run at one site): not a log range of zero width
        ax.set_xlim(one[0] / 1.5, one[0] * 1.5)
    return True


def _plain_log_ticks(ax, y: bool = True) -> None:
    """Log axes labelled at their major ticks only, in plain numbers (the minor labels of
    an axis spanning less than a decade overlap)."""
    from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter

    axes = [ax.xaxis, ax.yaxis] if y else [ax.xaxis]
    for axis in axes:
        axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        axis.set_major_formatter(ScalarFormatter())
        axis.set_minor_formatter(NullFormatter())


def _figure_transition(data, plt):
    curves = data["transition_curves"]
    mus = sorted({c["mu"] for c in curves})
    fig, axes = plt.subplots(2, len(mus), figsize=(3.2 * len(mus), 5.6), squeeze=False)
    decisions = {(t["mu"], t["N"]): t for t in data.get("transition", [])}
    for j, mu in enumerate(mus):
        _panel_above(axes[1, j], mu, [c for c in curves if c["mu"] == mu], decisions)
        ax = axes[0, j]
        for k, c in enumerate(sorted((c for c in curves if c["mu"] == mu),
                                     key=lambda c: c["N"])):
            nu, f = np.array(c["nu"]), np.array(c["fano"], float)
            st = np.array(c["steady"], bool)
            ax.plot(nu, f, "-", color=f"C{k}", lw=0.8, label=f"N = {c['N']}")
            ax.plot(nu[st], f[st], "o", ms=3, color=f"C{k}")
            ax.plot(nu[~st], f[~st], "o", ms=3, mfc="none", color=f"C{k}")
            t = decisions.get((mu, c["N"]), {})
            if math.isfinite(t.get("nu_c", math.nan)):
                ax.axvline(t["nu_c"], color=f"C{k}", lw=0.6, ls=":")
        ax.axhline(1.0, color="0.5", lw=0.6)
        ax.axvline(mu, color="k", lw=0.6, ls="--")
        ax.set_yscale("log")
        ax.set_xlabel(r"$\nu$")
        ax.set_ylabel("Fano factor $F$")
        ax.set_title(f"$\\mu = {mu}$ (dashed: $\\nu = \\mu$; open: not steady)")
        ax.legend(fontsize=6)
    fig.tight_layout()
    return fig


def _panel_above(ax, mu, curves, decisions):
    """F against nu - mu above the diagonal, log-log, with the fit of
    :func:`grainpipe.atlas.analysis.above_diagonal` where there is one."""
    for k, c in enumerate(sorted(curves, key=lambda c: c["N"])):
        d = np.array(c["nu"], float) - mu
        f = np.array(c["fano"], float)
        e = np.array([_nan(v) for v in c["fano_err"]], float)
        st = np.array(c["steady"], bool)
        up = d > 1e-9
        ax.errorbar(d[up & st], f[up & st], yerr=e[up & st], fmt="o", ms=3, color=f"C{k}",
                    label=f"N = {c['N']}")
        ax.plot(d[up & ~st], f[up & ~st], "o", ms=3, mfc="none", color=f"C{k}")
        fit = (decisions.get((mu, c["N"]), {}).get("above") or {}).get("fano_fit")
        if fit and math.isfinite(fit["exponent"]):
            x = np.geomspace(*fit["range"], 20)
            ax.plot(x, fit["prefactor"] * x ** -fit["exponent"], "-" if fit["holds"] else ":",
                    lw=0.8, color=f"C{k}",
                    label=f"$a = {fit['exponent']:.2f} \\pm {fit['exponent_err']:.2f}$"
                    + ("" if fit["holds"] else " (no power law)"))
    ax.set_xscale("log")
    ax.set_yscale("log")
    _plain_log_ticks(ax)
    ax.set_xlabel(r"$\nu - \mu$")
    ax.set_ylabel("Fano factor $F$")
    ax.set_title(f"above the diagonal, $\\mu = {mu}$: $F \\propto (\\nu - \\mu)^{{-a}}$",
                 fontsize=8)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=6)


def _tc_only(r) -> bool:
    """A row of the TC study proper (no law on mu, no drag)."""
    return r.get("mu_law", "constant") == "constant" and r.get("drag", "0") == "0"


def _figure_regularisation(data, plt):
    rows = data["regularisation"]
    maps = data.get("regularisation_map") or []
    other = [r for r in rows if not _tc_only(r)]
    ncol = 1 + bool(maps) + bool(other)
    fig, axes = plt.subplots(1, ncol, figsize=(3.6 * ncol, 2.9), squeeze=False)
    ax = axes[0, 0]
    pts = sorted({(r["mu"], r["nu"]) for r in rows})
    for k, (mu, nu) in enumerate(pts):
        el = sorted((r for r in rows if (r["mu"], r["nu"]) == (mu, nu) and _tc_only(r)
                     and r["tc_rule"] == "elastic"), key=lambda r: r["t_c"])
        t = np.array([r["t_c"] for r in el])
        q = np.array([r["flow_rate"] for r in el], float)
        ax.plot(t, q, "o-", ms=3, color=f"C{k}", label=f"({mu}, {nu})")
        for r in rows:
            if (r["mu"], r["nu"]) == (mu, nu) and r["tc_rule"] == "mu" and _tc_only(r):
                ax.plot([r["t_c"]], [r["flow_rate"]], "s", mfc="none", color=f"C{k}")
    ax.set_xscale("log")
    ax.set_xlabel("$t_c$ (natural time units)")
    ax.set_ylabel("flow rate")
    ax.set_title("squares: TC rule keeping $\\nu$")
    ax.legend(fontsize=6)
    if other:
        ax = axes[0, ncol - 1]
        for k, (mu, nu) in enumerate(pts):
            drag = sorted((float(r["drag"]), r["flow_rate"]) for r in other
                          if (r["mu"], r["nu"]) == (mu, nu) and r["drag"] != "0")
            if drag:
                ax.plot(*zip(*drag, strict=True), "v-", ms=4, color=f"C{k}")
            law = sorted((float(r["mu_law"].split(",")[1]) / VELOCITY_UNIT, r["flow_rate"])
                         for r in other if (r["mu"], r["nu"]) == (mu, nu)
                         and r["mu_law"] != "constant")
            if law:
                ax.plot(*zip(*law, strict=True), "D--", ms=4, mfc="none", color=f"C{k}")
        ax.set_xscale("log")
        ax.set_xlabel(r"drag $\gamma$ ($\sqrt{\rho g}$, triangles) or $V_0$ "
                      r"($\sqrt{g/\rho}$, diamonds)", fontsize=7)
        ax.set_ylabel("flow rate")
        ax.set_title("drag (TC on); McNamara's law on $\\mu$ ($t_c$ = 0)", fontsize=8)
    if maps:
        ax = axes[0, 1]
        mu = np.array([r["mu"] for r in maps])
        nu = np.array([r["nu"] for r in maps])
        rel = np.array([abs(r["flow_rate"][-1] - r["flow_rate"][0])
                        / max(abs(r["flow_rate"][0]), 1e-300) for r in maps])
        dep = np.array([r["depends"] for r in maps])
        sc = ax.scatter(mu, nu, c=np.log10(np.maximum(rel, 1e-4)), cmap="viridis",
                        s=60, vmin=-4, vmax=0)
        ax.scatter(mu[dep], nu[dep], s=140, facecolors="none", edgecolors="r", lw=1)
        ax.plot([0, 1], [0, 1], "k--", lw=0.6)
        fig.colorbar(sc, ax=ax, label="log10 |relative change of the flow rate|")
        ts = maps[0]["t_c"]
        ax.set_title(f"$t_c$ {ts[0]:g} vs {ts[-1]:g} (red: depends)")
        ax.set_xlabel(r"$\mu$")
        ax.set_ylabel(r"$\nu$")
    fig.tight_layout()
    return fig


def _seed_ratios(points: list[dict]) -> list[float]:
    """The starts' spread over the median of their own errors, at each ensemble point
    that has both (:func:`grainpipe.atlas.analysis.ensemble`)."""
    return [p["seed_spread"] / p["run_err"] for p in points
            if p.get("run_err", 0) > 0 and math.isfinite(p.get("seed_spread", math.nan))]


def _scatter_lines(pl: list[dict]) -> list[str]:
    """ATLAS.md's sentence on the plane sites measured from several starts because their
    single-start ladder scattered (:func:`grainpipe.atlas.analysis.start_scatter`)."""
    sc = [p for p in pl if "scatter" in p]
    if not sc:
        return []
    conv = [p for p in sc if p["converged"]]
    S = sc[0]["scatter"]["seeds"]

    def row(p: dict) -> str:
        R = (p.get("levels") or [{}])[-1].get("seed_free_fall_ratios") or []
        from_N = p["scatter"]["from_N"]
        if p["converged"]:
            cells = [_f(p["flow_rate"], p["flow_rate_err"]),
                     _f(p["grains_per_wave"], p["grains_per_wave_err"])]
        elif _pending(p):
            cells = [f"not computed yet at N = {p['pending_N']}", ""]
        else:  # ended: the reason's first clause (the whole one is in atlas.json)
            cells = [f"not asymptotic: {p['reason'].split(':')[0]}", ""]
        last = p["N"]
        if last < from_N:  # no level from several starts yet
            last, R = "-", []
        return (f"| ({p['mu']}, {p['nu']}) | {from_N} | {last} | "
                + " | ".join(cells) + " | " + ", ".join(f"{r:.2f}" for r in R) + " |")

    ratio = _seed_ratios(sc)
    return [f"Measured from {S} starts once one start was not enough: {len(sc)} sites off "
            "the diagonal whose single-start ladder failed the rule twice in a row in "
            "opposite directions at sizes it accepts (the values scatter between starts "
            "instead of moving with N: docs/atlas.md, \"Near the diagonal one start is not "
            "enough\"), measured from the first N >= 10 N_w on as the mean over "
            f"{S} starts with the error of their scatter"
            + (f" (the starts differ by {min(ratio):.1f}-{max(ratio):.1f} times a run's "
               "own error)" if ratio else "")
            + f"; {len(conv)} of them asymptotic. The last column is each start's free-fall "
            "ratio R at the last N measured from several starts (R >= 0.9: it falls freely "
            "through one shock):",
            "\n".join([f"| site | {S} starts from N | last N measured | flow rate | N_w "
                       "| R of each start there |", "| --- | --- | --- | --- | --- | --- |",
                       *map(row, sc)])]


def _ended_lines(points: list[dict]) -> list[str]:
    """ATLAS.md's sentence on the plane's sites that ended short of the rule, by why:
    at N_max (N_w a lower bound; by the rule's reason there), out of reach of N_max
    (:func:`grainpipe.atlas.analysis.out_of_reach`), and otherwise (the reason's first
    clause; the whole reason is in atlas.json)."""
    ended = [p for p in points if _ended(p)]
    if not ended:
        return []
    at_max: dict[str, list[dict]] = {}
    far, other = [], []
    for p in ended:
        r = p.get("reason") or ""
        if r.startswith("N_max") and " reached: " in r.split(";")[0]:
            at_max.setdefault(r.split(" reached: ", 1)[1], []).append(p)
        elif r.startswith("N_max") and " out of reach" in r.split(":")[0]:
            far.append(p)
        else:
            other.append(p)

    def sites(ps):
        return ", ".join(f"({p['mu']}, {p['nu']})" for p in ps)

    parts = []
    n_max = sum(len(v) for v in at_max.values())
    if n_max:
        parts.append(f"{n_max} at N_max, N_w a lower bound (" + "; ".join(
            f"{why}: {sites(ps)}" for why, ps in sorted(at_max.items(),
                                                      key=lambda kv: -len(kv[1]))) + ")")
    if far:
        parts.append(_group("out of reach of N_max, N_w a lower bound", far,
                            lambda p: ": " + p["reason"].split(": ", 1)[1], "; "))
    if other:
        parts.append(_group("for other reasons", other,
                            lambda p: ": " + p["reason"].split("; ")[-1], "; "))
    return [f"Ended short of the rule, {len(ended)} sites: " + "; ".join(parts) + "."]


def _group(label: str, points: list[dict], each, sep: str = ", ") -> str:
    """``"n label ((mu, nu)each(p), ...)"``: a group of sites in an ATLAS.md sentence."""
    return (f"{len(points)} {label} ("
            + sep.join(f"({p['mu']}, {p['nu']}){each(p)}" for p in points) + ")")


def _late_lines(points: list[dict]) -> list[str]:
    """ATLAS.md's sentences on the late check of a part's sites (``late`` of each point:
    :func:`grainpipe.atlas.analysis.late_check`)."""
    checked = [p for p in points if (p.get("late") or {}).get("lasts") is not None]
    unjudged = sum(1 for p in points if "lasts" in (p.get("late") or {})
                   and p["late"]["lasts"] is None)
    if not checked:
        return []
    t_end = checked[0]["late"]["t_end"]
    moved = sorted((p for p in checked if p["late"]["lasts"] is False),
                   key=lambda p: -abs(p["late"]["rel"]))
    pending = sum(1 for p in points if (p.get("late") or {}).get("missing"))
    failed = sum(1 for p in points if (p.get("late") or {}).get("error")
                 and not p["late"].get("missing"))
    line = (f"Late check (does the first value last?): each site's first point run on from "
            f"the same start to t = {t_end:g}; the mean after t = {t_end / 2:g} against the "
            f"value the ladder measured. {len(checked)} sites checked"
            + (f", {pending} not yet" if pending else "")
            + (f", {failed} failed" if failed else "")
            + (f", {unjudged} not judged (their first window drifted)" if unjudged else "")
            + f": {len(moved)} did not last")
    if moved:
        after = [p for p in moved if "after" in p["late"]]
        agree = sum(1 for p in after if p["late"]["after"]["lasts"])
        line += (" (" + ", ".join(
            f"({p['mu']}, {p['nu']}): {_f(p['late']['early'])} -> "
            f"{_f(p['late']['late'])}, {p['late']['rel'] * 100:+.1f} %"
            for p in moved) + f"); these are measured again from t = {t_end / 2:g}"
            + (f", and {agree} of the {len(after)} remeasured first values now agree with "
               "the late ones" if after else ""))
    return [line + "."]


def _free_fall_lines(points: list[dict]) -> list[str]:
    """ATLAS.md's sentence on the plane's sites in free fall through one shock."""
    ff = [p for p in points if p.get("free_fall")]
    if not ff:
        return []
    R = [p["free_fall_ratio"] for p in ff]
    Ns = sorted({p["N"] for p in ff})
    conv = sum(bool(p["converged"]) for p in ff)
    one = len(ff) == 1
    return [f"{len(ff)} site{'' if one else 's'} fall{'s' if one else ''} freely through one "
            f"shock per system at {'its' if one else 'their'} two "
            f"largest N (free-fall ratio R = -<v> / sqrt(g L / 2) = {min(R):.2f}-"
            f"{max(R):.2f} at N = {', '.join(map(str, Ns))}; R >= 0.9 at N and N/2): every "
            "grain falls from rest through the whole pipe, the flow rate is "
            "sqrt(g rho N / 2) and grows as N^(1/2), so these sites have no asymptotic "
            "regime up to that N (their N_w a lower bound: one shock per system"
            + (f"; {conv} of them nevertheless passed the rule" if conv else "")
            + "; docs/atlas.md, \"The slow corner falls freely\"). Their ladders end at "
            "N_max as lower bounds: a larger N_max would find only the regularisation's "
            "lattice, beyond a crossover N that grows as t_c falls, and a longer t_c would "
            "be another model (docs/atlas.md, \"Why the free-fall sites end as lower "
            "bounds\")."]


def _fell_freely_lines(points: list[dict]) -> list[str]:
    """ATLAS.md's sentence on the plane sites that ended short of the rule after falling
    freely through one shock at a smaller N (not at their two largest: those are
    :func:`_free_fall_lines`'), from their ladders."""
    fell = []
    for p in points:
        if not _ended(p) or p.get("free_fall"):
            continue
        one = [lv["N"] for lv in p["levels"] if _nan(lv.get("free_fall_ratio")) >= 0.9]
        if one:
            fell.append((p, max(one)))
    if not fell:
        return []
    ended = sum(_ended(p) for p in points)
    up = [n for _, n in fell]
    last = [_nan(p["levels"][-1].get("free_fall_ratio")) for p, _ in fell]
    return [f"Of the {ended} sites that ended short of the rule, {len(fell)} fell freely "
            f"through one shock (R >= 0.9) at N as large as {min(up)}-{max(up)}, no longer at "
            f"their last N (R = {min(last):.2f}-{max(last):.2f} there): their flow rate grew "
            "as one shock's free fall, sqrt(g rho N / 2), as far as one shock lasted, then "
            "broke into the TC model's lattice of shocks or was not steady within the "
            "budget; no N reached shows their asymptotic value (atlas_ladders.png; "
            "docs/atlas.md, \"At large N the answer is the regularisation's\")."]


def _retry_lines(failed: list[dict]) -> list[str]:
    """ATLAS.md on the sites whose value did not last, measured again from the late state
    (:func:`grainpipe.atlas.ladder.run_asymptotic`, ``late_retry``)."""
    from .analysis import Z_LATE

    tried = [p for p in failed if "late_retry" in p]
    if not tried:
        return []
    t_from = " or ".join(f"{t:g}" for t in sorted({p["late_retry"]["t_from"]
                                                   for p in tried}))
    ok = [p for p in tried if p["converged"]]
    wait = [p for p in tried if p["late_retry"].get("pending")]
    rest = [p for p in tried if p not in ok and p not in wait]
    S = [f"Measured again from the late state ({len(tried)} of them: their last two levels, "
         f"every start, each a fresh run from its own state at t = {t_from}, N doubling "
         f"on from there where the rule fails, each new level judged against its own late "
         f"check; asymptotic if they pass the rule and {_RETRY_JUDGED[A.RETRY_VALUE]} is "
         f"the late one, within {Z_LATE:g} combined errors, whose two halves agree within "
         f"as many; a value still moving measured again from the late check's end, "
         f"against one twice as long):"]
    if ok:
        S.append(_group("asymptotic", ok, lambda p: (
            f" F = {_f(p['flow_rate'], p['flow_rate_err'])}, N_w = "
            f"{_f(p['grains_per_wave'], p['grains_per_wave_err'])} at N = {p['N']}")))
    if rest:
        S.append(_group("not", rest, lambda p: ": " + p["reason"].split("; ")[-1]))
    if wait:
        S.append(_group("not computed yet", wait, lambda p: f" at N = {p['pending_N']}"))
    return ["", S[0] + " " + "; ".join(S[1:]) + "."]


#: the slow corner (docs/atlas.md): mu <= 0.25, mu < nu <= 0.7
SLOW_CORNER = (0.25, 0.7)
#: from this N on a lattice of the slow corner was seen to coarsen over 1e5-1e6 time units
PLATEAU_N = 16000


def _plateau_lines(points: list[dict]) -> list[str]:
    """ATLAS.md on the sites called asymptotic in a lattice of shocks (free-fall ratio
    below :data:`grainpipe.atlas.analysis.FREE_FALL`) at large N, where a drift test over
    a window cannot see a coarsening whose shocks merge tens of thousands of time units
    apart: which passed the late check of their last level
    (:func:`grainpipe.atlas.ladder.run_asymptotic`, ``last_late``), which did not last, and
    (in a mode without that check) which slow-corner ones were never checked."""
    from .analysis import FREE_FALL, Z_LATE

    def lattice(p):
        return (p.get("N") or 0) >= PLATEAU_N and p.get("free_fall_ratio", math.nan) < FREE_FALL

    L = []
    passed = [p for p in points if p.get("converged") and (p.get("last_late") or {}).get(
        "lasts")]
    failed = [p for p in points if (p.get("last_late") or {}).get("lasts") is False]
    if passed:
        many = len(passed) > 1
        L += ["", f"{len(passed)} site{'s' if many else ''} called asymptotic in a lattice "
              f"of shocks at N >= {PLATEAU_N} kept {'their' if many else 'its'} value"
              " to the late check (the last level's first start run on to t = "
              f"{passed[0]['last_late']['t_end']:g}, its mean after half of that within "
              f"{Z_LATE:g} combined errors): "
              + ", ".join(f"({p['mu']}, {p['nu']}) {_f(p['last_late']['early'])} -> "
                          f"{_f(p['last_late']['late'])}" for p in passed) + "."]
    if failed:
        L += ["", f"{len(failed)} site{'s' if len(failed) > 1 else ''} found asymptotic by "
              f"the rule in a lattice of shocks at N >= {PLATEAU_N} did not keep "
              f"{'their' if len(failed) > 1 else 'its'} value to the late check (a "
              "coarsening or a slow climb after the window the rule judged; not asymptotic, "
              "the late value the better estimate): "
              + ", ".join(f"({p['mu']}, {p['nu']}) at N = {p['last_late']['N']}: "
                          f"{_f(p['last_late']['early'])} -> {_f(p['last_late']['late'])}"
                          for p in failed) + "."]
        L += _retry_lines(failed)
    mu_max, nu_max = SLOW_CORNER
    named = [p for p in points if p.get("converged") and "last_late" not in p
             and p["mu"] <= mu_max and p["mu"] < p["nu"] <= nu_max and lattice(p)]
    if named:
        L += ["", f"{len(named)} site{'s' if len(named) > 1 else ''} of the slow corner "
              f"(mu <= {mu_max}, mu < nu <= {nu_max}) {'are' if len(named) > 1 else 'is'} "
              f"asymptotic by the rule in a lattice of shocks (R < {FREE_FALL}) at "
              f"N >= {PLATEAU_N}: "
              + ", ".join(f"({p['mu']}, {p['nu']}) F = {_f(p['flow_rate'])} at N = {p['N']}"
                          for p in named)
              + ". Such a value may be a plateau of a coarsening slower than the drift "
              "test's window: run on to t = 1e6, some lattices merge into one shock and "
              "others keep a fluctuating number of shocks at a higher flow rate "
              "(docs/atlas.md, \"The slow corner coarsens\"); read these values as lower "
              "bounds until a late run confirms them."]
    return L


def _longer_tc(points: list[dict]) -> list[str]:
    """ATLAS.md lines naming the points measured with a TC duration longer than the
    default after a CollapseError (:func:`grainpipe.atlas.ladder.run_asymptotic`)."""
    default = by_key("t_c").default
    named = []
    for p in points:
        longer = [lv for lv in p.get("levels", []) if (lv.get("t_c") or default) > default]
        if longer:  # a site's t_c only grows: its last level has the longest
            named.append(f"({p['mu']}, {p['nu']}) from N = {longer[0]['N']} with t_c = "
                         f"{p['levels'][-1]['t_c']:g}")
    if not named:
        return []
    return ["", f"Measured with a longer TC duration after a CollapseError at t_c = "
            f"{default:g}; in the slow corner a longer t_c can give another flow (the "
            "regularisation table above at its points; docs/atlas.md, \"At large N the "
            "answer is the regularisation's\" and \"The scatter rule\"): "
            + ", ".join(named) + "."]


def _longer_therm(points: list[dict]) -> list[str]:
    """ATLAS.md lines naming the levels measured again with a longer thermalization budget
    (:func:`grainpipe.atlas.ladder.run_asymptotic`, ``longer_t_therm``), and whether that
    made them steady."""
    named, n, steady = [], 0, 0
    for p in points:
        lv = p.get("levels", [])
        base = min((x["t_therm_max"] for x in lv if x.get("t_therm_max")), default=None)
        longer = [x for x in lv if base and (x.get("t_therm_max") or base) > base]
        if longer:
            n += len(longer)
            steady += sum(bool(x.get("steady")) for x in longer)
            named.append(f"({p['mu']}, {p['nu']}) at N = "
                         + ", ".join(f"{x['N']}{'' if x.get('steady') else ' (not steady)'}"
                                     for x in longer))
    if not named:
        return []
    return ["", f"Measured again with a longer thermalization budget, not steady within "
            f"the first ({n} levels, {steady} of them steady with it; docs/atlas.md, "
            "\"Definitions\"): " + "; ".join(named) + "."]


def _pending(p: dict) -> bool:
    """A cut or plane point whose next level is not computed yet (a partial report)."""
    return p.get("pending_N") is not None


def _figure_plane(points, plt):
    mus = sorted({p["mu"] for p in points})
    nus = sorted({p["nu"] for p in points})
    grids = {k: np.full((len(nus), len(mus)), np.nan)
             for k in ("nw", "q", "N", "R", "conv")}
    for p in points:
        i, j = nus.index(p["nu"]), mus.index(p["mu"])
        grids["nw"][i, j] = np.log10(_nan(p["grains_per_wave"])) \
            if math.isfinite(_nan(p["grains_per_wave"])) else np.nan
        grids["q"][i, j] = _nan(p["flow_rate"])
        grids["N"][i, j] = np.log2(p["N"]) if p["N"] else np.nan
        grids["R"][i, j] = _nan(p.get("free_fall_ratio", math.nan))
        grids["conv"][i, j] = np.nan if _pending(p) else float(p["converged"])
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.2))
    dm = (mus[-1] - mus[0]) / max(len(mus) - 1, 1)
    dn = (nus[-1] - nus[0]) / max(len(nus) - 1, 1)
    ext = (mus[0] - dm / 2, mus[-1] + dm / 2, nus[0] - dn / 2, nus[-1] + dn / 2)
    for ax, key, label in zip(axes, ("nw", "q", "N", "R"),
                              ("log10 N_w (x: a lower bound)", "flow rate",
                               "log2 N used", "free-fall ratio R (1: one shock)"),
                              strict=True):
        im = ax.imshow(grids[key], origin="lower", extent=ext, aspect="auto",
                       cmap="magma" if key == "R" else "viridis", interpolation="nearest",
                       **({"vmin": 0.0, "vmax": 1.2} if key == "R" else {}))
        fig.colorbar(im, ax=ax, label=label)
        ax.plot([0, 1], [0, 1], "w--", lw=0.6)
        ax.set_xlim(ext[0], ext[1])
        ax.set_ylim(ext[2], ext[3])
        ax.set_xlabel(r"$\mu$")
        ax.set_ylabel(r"$\nu$")
    bad = np.argwhere(grids["conv"] == 0)
    for i, j in bad:
        axes[0].plot(mus[j], nus[i], "x", color="r", ms=3)
    pend = [p for p in points if _pending(p)]
    if pend:  # a partial report: these points' next N is still to come
        axes[0].plot([p["mu"] for p in pend], [p["nu"] for p in pend], "o", mfc="none",
                     mec="w", ms=2.5, mew=0.6)
        axes[0].set_title("o: next N not computed yet", fontsize=8)
    fig.tight_layout()
    return fig


def _ended(p: dict) -> bool:
    """Whether a cut or plane point's ladder ended short of the rule (not computing on)."""
    return not p.get("converged") and not _pending(p)


def _figure_ladders(points, plt):
    """The ladders of the plane sites that ended short of the rule (coloured by their
    last free-fall ratio R) against those asymptotic at N >= 16000 (grey): the flow rate
    against N beside one shock's free fall sqrt(g rho N / 2), and N_w beside one wave per
    system (N_w = N)."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    norm = Normalize(0.0, 1.2)
    cmap = plt.get_cmap("magma")
    Ns_all = []
    for p in points:
        lv = [r for r in p.get("levels") or () if r.get("N")]
        ended = _ended(p)
        if len(lv) < 2 or not (ended or (p.get("converged") and lv[-1]["N"] >= 16000)):
            continue
        N = np.array([r["N"] for r in lv], float)
        Ns_all += list(N)
        style_ = ({"color": cmap(norm(_nan(p.get("free_fall_ratio")))), "lw": 1.0,
                   "marker": "o", "ms": 2.5, "zorder": 3} if ended else
                  {"color": "0.75", "lw": 0.7, "zorder": 1})
        axes[0].plot(N, [_nan(r.get("flow_rate")) for r in lv], **style_)
        axes[1].plot(N, [_nan(r.get("grains_per_wave")) for r in lv], **style_)
    xs = np.geomspace(min(Ns_all), max(Ns_all), 20)
    axes[0].plot(xs, [1.0 / A.free_fall(1.0, n, RHO, G) for n in xs], "k:", lw=1,
                 label="one shock: sqrt(g rho N / 2)")
    axes[1].plot(xs, xs, "k:", lw=1, label="one wave per system")
    for ax, label in zip(axes, ("flow rate", "$N_w$ (a lower bound where ended)"),
                         strict=True):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("N")
        ax.set_ylabel(label)
        ax.legend(fontsize=7, loc="upper left")
    axes[0].set_title("plane sites that ended (colour: last R), asymptotic at "
                      "N >= 16000 (grey)", fontsize=8)
    fig.colorbar(ScalarMappable(norm, cmap), ax=axes, label="free-fall ratio R at the "
                 "last N (1: one shock)")
    return fig


# ---------------------------------------------------------------------------- json, md
def write_atlas_json(data: dict, path: Path) -> Path:
    """``atlas.json``: strict JSON (inf as "inf", NaN as null) of everything computed."""
    def clean(o):
        if isinstance(o, dict):
            return {k: clean(v) for k, v in encode_floats(o).items()}
        if isinstance(o, list | tuple):
            return [clean(v) for v in o]
        if isinstance(o, float) and not math.isfinite(o):
            return encode_floats({"x": o})["x"]
        if isinstance(o, np.floating | np.integer):
            return clean(o.item())
        return o
    return write_text_atomic(path, json.dumps(clean(data), indent=1, allow_nan=False),
                             what="atlas.json")


def _lower_bound_line(data: dict, mode: str) -> str:
    """The "Still open" bullet on the lower bounds: the sites of the cuts and the plane
    that ended at N_max or out of its reach, and the command that takes them on."""
    n_max = data.get("N_max")
    ended = sorted(dict.fromkeys(
        (p["mu"], p["nu"]) for p in [*(q for c in data.get("cuts", []) for q in c["points"]),
                                    *data.get("plane", [])]
        if _ended(p) and n_max and f"N_max = {n_max} " in str(p.get("reason", ""))))
    if not ended:
        return "* Where a point is a lower bound, larger N (the full mode, or a cluster) decides."
    shown = ", ".join(f"({mu:g}, {nu:g})" for mu, nu in ended)
    mu, nu = ended[0]
    return (f"* Where a point is a lower bound, larger N decides: the {len(ended)} site"
            f"{'s' if len(ended) > 1 else ''} that ended at N_max = {n_max} or out of its "
            f"reach ({shown}). `grainpipe atlas --{mode} --out DIR --n-max {2 * n_max}` "
            "takes them on from their stored levels, with whatever else is left to compute "
            f"(`--site {mu:g},{nu:g}`, one a site, for some of them only); where a site "
            "falls freely, a larger N measures the regularisation's "
            "lattice rather than the model's answer (docs/atlas.md, \"Why the free-fall "
            "sites end as lower bounds\").")


def write_atlas_md(data: dict, path: Path, mode: str, timings: dict) -> Path:
    """``ATLAS.md``: each finding in plain words with its numbers, and what is open."""
    from .analysis import Z_LATE

    L = [f"# grainpipe atlas ({mode} mode)", "",
         "Every point: the paper's model with rho = 100, g = 0.01, the paper's uniform "
         "[0, 1] start (or a warm start from it), TC model t_c = 1e-9 natural time units "
         "unless stated, thermalization detected and every window tested for drift "
         "(docs/measurement.md). Definitions and the convergence rule: docs/atlas.md."
         + (f" The ladders double N up to N_max = {data['N_max']} (`--n-max` lets them go "
            "on from the stored points)." if data.get("N_max") else ""), ""]
    partial = data.get("partial")
    if partial and partial.get("missing"):
        done = partial.get("computed_parts") or []
        at = partial.get("computed_sites")
        where = (" at the site" + ("s " if len(at) > 1 else " ")
                 + ", ".join(f"({mu:g}, {nu:g})" for mu, nu in at) + " only (`--site`)"
                 if at else "")
        how = (f"this run computed the part{'s' if len(done) > 1 else ''} "
               f"{', '.join(done)}{where or ' (`--part`)'}, the others are" if done else
               "computing nothing (`--stored-only`), it is")
        L += [f"**Partial report**: {how} written from the points stored so far "
              f"({partial['stored']} files in all); {partial['missing']} points the run needs "
              "next are not computed yet (a refinement or a larger N may ask for more "
              "once they are). Where a point is missing the tables say \"not computed "
              "yet\" or leave it out; nothing below is final.", ""]
    if data.get("physics"):
        L += ["**Physics beyond the paper's model at every point**: "
              + "; ".join(f"{k} {v}" for k, v in sorted(data["physics"].items()))
              + " (a law's E is each point's mu or nu; docs/physics.md).", ""]
    if "cuts" in data:
        L += ["## Divergence cuts", "",
              "Asymptotic = steady, N >= 10 N_w, and N_w and the flow rate unchanged within "
              f"{A.Z_SAME:g} combined errors between N/2 and N; otherwise N_w is a lower "
              "bound.", ""]
        for c in data["cuts"]:
            fixed = f"mu = {c['mu']}" if "mu" in c else f"nu = {c['nu']}"
            L += [f"### {c['name']} ({fixed})", "",
                  "| mu | nu | N | asymptotic | N_w | flow rate | t_therm (cold, N0) | "
                  "with other regularisations (flow rate, N_w) | why not |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
            for p in c["points"]:
                if _pending(p) and not math.isfinite(_nan(p["grains_per_wave"])):
                    L.append(f"| {p['mu']} | {p['nu']} | - | not computed yet | | | | | |")
                    continue
                nw = _f(p["grains_per_wave"], p["grains_per_wave_err"])
                L.append(f"| {p['mu']} | {p['nu']} | {p['N']} | "
                         f"{'yes' if p['converged'] else 'not yet' if _pending(p) else 'no'} | "
                         f"{nw if p['converged'] else '>= ' + _f(p['grains_per_wave'])} | "
                         f"{_f(p['flow_rate'], p['flow_rate_err'])} | {_f(p['t_therm'])} | "
                         f"{_regularisation_cell(p.get('regularisation'))} | "
                         f"{p.get('reason') or ''} |")
            f = c["fit"]
            n_dep = f.get("excluded_depending", 0)
            n_conv = sum(p["converged"] for p in c["points"]) - n_dep
            what = (f"the {n_conv} asymptotic points that do not depend on the "
                    f"regularisation; {n_dep} more {'does' if n_dep == 1 else 'do'} and "
                    f"{'is' if n_dep == 1 else 'are'} left out" if n_dep else
                    f"the {n_conv} asymptotic points")
            if math.isfinite(f.get("exponent", math.nan)) and f.get("holds", True):
                L += ["", f"{f['law']}: a = {f['exponent']:.2f} ± {f['exponent_err']:.2f} "
                      f"over [{f['range'][0]:.3g}, {f['range'][1]:.3g}] ({f['points']} of "
                      f"{what}; chi2/dof {f['chi2_dof']:.2g})."]
            elif math.isfinite(f.get("exponent", math.nan)):
                L += ["", f"{f['law']}: no power law describes {what} (best over all: a = "
                      f"{f['exponent']:.2f}, chi2/dof {f['chi2_dof']:.2g}): N_w is not "
                      "monotonic along this cut."]
            else:
                L += ["", f"{f['law']}: no fit ({what}, of {len(c['points'])}; at least 3 "
                      "are needed)."]
            ft = c.get("fit_t_therm")
            if ft:
                L += [f"{ft['law']} (the end of the cold start's transient at N0, all "
                      f"points): a = {ft['exponent']:.2f} ± {ft['exponent_err']:.2f} over "
                      f"[{ft['range'][0]:.3g}, {ft['range'][1]:.3g}]"
                      + ("." if ft.get("holds", True) else
                         f", which does not describe the data (chi2/dof "
                         f"{ft['chi2_dof']:.2g}).")]
            L += _longer_tc(c["points"])
            L += _longer_therm(c["points"])
            L.append("")
        total = sum(len(c["points"]) for c in data["cuts"])
        pend = sum(_pending(p) for c in data["cuts"] for p in c["points"])
        conv = sum(p["converged"] for c in data["cuts"] for p in c["points"])
        dep = sum(p["converged"] and bool((p.get("regularisation") or {}).get("depends"))
                  for c in data["cuts"] for p in c["points"])
        unmeasured = sum(p["converged"] and not _measured(p.get("regularisation"))
                         for c in data["cuts"] for p in c["points"])
        L += [f"**The paper's conjecture** (an asymptotic regime everywhere in the open "
              f"square): reached at {conv} of {total} cut points in this mode"
              + (f" ({pend} not computed to the end yet)" if pend else "")
              + ("" if conv + pend == total else "; at the others N_w is only bounded from "
                 "below within this mode's N_max, so the conjecture is neither confirmed "
                 "nor refuted there")
              + (f". At {dep} of the {conv} the asymptotic N_w and flow rate depend on the "
                 "regularisation of collapse (t_c, the TC rule): an asymptotic regime of the "
                 "regularised model, not yet one of the model itself." if dep else ".")
              + (f" At {unmeasured} more the other regularisations are not measured yet."
                 if unmeasured else ""),
              ""]
    if "transition" in data:
        L += ["## The transition at mu = nu", "",
              "Order parameter: the Fano factor F of grain counts in windows of 200 grains "
              "tiling the pipe (1 for independent uniform grains; no wave detector), with "
              "no fixed level of F assumed. Sudden: log10 F rises by at least one decade "
              "between two neighbouring points of the scan; the bracket is the pair with "
              "the largest such rise, nu_c where log F crosses half-way across it (the "
              "level F in the table; error half the bracket), and the refinement bisects "
              "it. Continuous otherwise: nu_c where log F crosses half-way between its "
              "lowest and highest value on the cut. The crossings of "
              "F = 1, 2, 10 show how far a fixed threshold would move it. The last column "
              "is a second order parameter, from the velocities: where the cold ratio "
              "(neighbours' relative speed over the spread of all velocities) falls "
              "half-way, in log, between its extremes on the cut (docs/atlas.md).", "",
              "| mu | N | nu_c | kind | jump (decades) | level F | nu_c for F = 1, 2, 10 | "
              "steady points | nu where the flow turns cold |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for t in data["transition"]:
            L.append(f"| {t['mu']} | {t['N']} | {_f(t.get('nu_c'), t.get('nu_c_err'), 4)} | "
                     f"{t['kind']} | {_f(t.get('jump_decades'))} | "
                     f"{_f(t.get('level_F'))} | {_f(t.get('nu_c_F1'), None, 4)}, "
                     f"{_f(t.get('nu_c_F2'), None, 4)}, {_f(t.get('nu_c_F10'), None, 4)} | "
                     f"{t['steady_fraction']:.0%} | "
                     f"{_f(t.get('nu_c_cold'), t.get('nu_c_cold_err'), 4)} |")
        L += ["", _transition_words(data["transition"]), ""]
        L += _above_lines(data["transition"])
    if "regularisation" in data:
        L += ["## Dependence on the regularisation of collapse", "",
              "| mu | nu | N | t_c | rule | other physics | flow rate | N_w | "
              "collisions / grain / time | cold ratio | regularised share | steady |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r in data["regularisation"]:
            if r.get("missing"):
                L.append(f"| {r['mu']} | {r['nu']} | {r['N']} | {r['t_c']:g} | "
                         f"{r['tc_rule']} | {_physics_cell(r)} | not computed yet | | | | "
                         "| |")
                continue
            share = r["elastic_events"] / r["events_total"] if r["events_total"] else 0.0
            L.append(f"| {r['mu']} | {r['nu']} | {r['N']} | {r['t_c']:g} | {r['tc_rule']} | "
                     f"{_physics_cell(r)} | "
                     f"{_f(r['flow_rate'], r['flow_rate_err'])} | "
                     f"{_f(r['grains_per_wave'])} | {_f(r['collision_rate'])} | "
                     f"{_f(r['cold_ratio'])} | {share:.1e} | "
                     f"{'yes' if r['steady'] else 'no'} |")
        every = data.get("regularisation_map") or []
        maps = [r for r in every if not r.get("missing")]
        if every and not maps:
            L += ["", f"Map (N = {every[0]['N']}): not computed yet."]
        elif maps:
            dep = [(r["mu"], r["nu"]) for r in maps if r["depends"]]
            ts = maps[0]["t_c"]
            n_miss = len(every) - len(maps)
            L += ["", f"Map (N = {maps[0]['N']}, t_c = {ts[0]:g} against {ts[-1]:g}): the "
                  f"flow rate or N_w depends on the regularisation (by more than 10 % and 3 "
                  f"combined errors, inflated 1.5 times) at {len(dep)} of {len(maps)} points"
                  + (f" computed so far ({n_miss} not computed yet)" if n_miss else "")
                  + (": " + ", ".join(f"({m}, {n})" for m, n in dep) if dep else "") + "."]
            L += _claims_without_regularisation(maps)
        L.append("")
    if data.get("plane"):
        pl = data["plane"]
        conv = [p for p in pl if p["converged"]]
        pend = [p for p in pl if _pending(p)]
        floc = [p for p in conv if p["nu"] > p["mu"]
                and math.isfinite(_nan(p["grains_per_wave"]))]
        rest = len(pl) - len(conv) - len(pend)
        L += ["## The asymptotic plane", ""]
        P = [f"{len(conv)} of {len(pl)} grid points asymptotic"
              + (f", {len(pend)} not computed to the end yet" if pend else "")
              + (f"; {rest} with N_w only a lower bound at "
                 f"{'N_max = ' + str(data['N_max']) if data.get('N_max') else 'N_max'} "
                 "or ended short of the rule (as below), "
                 "marked in the figure; their ladders, the flow rate and N_w against N "
                 "beside one shock's free fall, in atlas_ladders.png (data: "
                 "atlas_ladders.nc)" if rest else "") + "."]
        ens = [p for p in pl if len(p.get("seeds") or ()) > 1 and "scatter" not in p]
        if ens:
            n_conv = sum(bool(p["converged"]) for p in ens)
            ratio = _seed_ratios(ens)
            P += [f"Measured from {len(ens[0]['seeds'])} starts each: {len(ens)} points "
                  "(the diagonal mu = nu, where a run keeps a flow rate set by its start, "
                  "its velocities in two lanes whose sizes the start picks: docs/atlas.md, "
                  "\"The diagonal itself remembers its start\"), each the mean over its "
                  "starts, with the error of that mean from their scatter"
                  + (f" (the starts differ by {min(ratio):.0f}-{max(ratio):.0f} times a "
                     "run's own error)" if ratio else "")
                  + f"; {n_conv} of them asymptotic by the rule applied to the means."]
        P += _ended_lines(pl)
        P += _scatter_lines(pl)
        P += _late_lines(pl)
        diag = [p for p in pl if not p["converged"] and math.isclose(p["mu"], p["nu"])
                and len(p.get("seeds") or ()) <= 1]
        if diag:
            P += [f"{len(diag)} of the points not asymptotic lie on the diagonal mu = nu "
                  "and are measured from one start, where the rule cannot pass: there a run "
                  "keeps a flow rate set by its start, different for N and N/2 by more than "
                  "their errors (docs/atlas.md, \"The diagonal itself remembers its start\")."]
        if floc:
            lo = min(floc, key=lambda p: p["grains_per_wave"])
            hi = max(floc, key=lambda p: p["grains_per_wave"])
            P += [f"N_w over the asymptotic flocculent points: from "
                  f"{_f(lo['grains_per_wave'])} at ({lo['mu']}, {lo['nu']}), N = {lo['N']}, "
                  f"to {_f(hi['grains_per_wave'])} at ({hi['mu']}, {hi['nu']}), "
                  f"N = {hi['N']}."]
        P += _free_fall_lines(pl)
        P += _fell_freely_lines(pl)
        P += _plateau_lines(pl)
        P += _longer_tc(pl)
        P += _longer_therm(pl)
        for para in filter(None, P):  # paragraphs apart, each table's rows together
            L += [para, ""]
    if "warm_starts" in data:
        L += ["## Warm starts", "",
              "The second doubling of a cut point, started from two copies of the steady "
              "state at N0, against a cold start from the paper's start at the same N.", "",
              "| cut | mu | nu | N | flow rate warm / cold | N_w warm / cold | same | "
              "t_therm warm / cold |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for w in data["warm_starts"]:
            if w.get("missing"):
                L.append(f"| {w['cut']} | {w['mu']} | {w['nu']} | {w['N']} | "
                         "not computed yet | | | |")
                continue
            a, b = w["warm"], w["cold"]
            same = w["same_flow_rate"] and w["same_grains_per_wave"]
            L.append(f"| {w['cut']} | {w['mu']} | {w['nu']} | {w['N']} | "
                     f"{_f(a['flow_rate'], a['flow_rate_err'])} / "
                     f"{_f(b['flow_rate'], b['flow_rate_err'])} | "
                     f"{_f(a['grains_per_wave'], a['grains_per_wave_err'])} / "
                     f"{_f(b['grains_per_wave'], b['grains_per_wave_err'])} | "
                     f"{'yes' if same else 'no'} | {_f(a['t_therm'])} / {_f(b['t_therm'])} |")
        L.append("")
    measured = any(r.get("drag", "0") != "0" or r.get("mu_law", "constant") != "constant"
                   for r in data.get("regularisation", []))
    L += ["## Still open", "",
          "* The response of the slow corner to a small continuous friction (linear air "
          "drag) and to a velocity law instead of the TC model: "
          + ("the rows with a drag or a mu law in the regularisation table above; "
             if measured else "measured by the full mode's regularisation part; ")
          + "validation/slow_corner.py measures it at (0.2, 0.4) over seeds "
          "(docs/atlas.md).",
          _lower_bound_line(data, mode),
          *(["* Where a site falls freely through one shock, whether it has an asymptotic "
             "regime at all depends on how the shock's inelastic collapse is treated: "
             "the TC model breaks the shock, once the pipe is long enough, into a lattice "
             "whose flow rate is set by t_c, and McNamara's law keeps the single shock to "
             "the largest N run (validation/free_fall.py; docs/atlas.md, \"At large N "
             "the answer is the regularisation's\"). This report's points are the TC "
             "model's with the t_c each names, at the N in its tables."]
            if any(p.get("free_fall") for p in data.get("plane") or []) else []),
          *(["* Whether a lattice that kept its value to the late check is a state or a "
             "slow coarsening: where the corner falls freely, lattices tiled from one "
             "shock merge into one (validation/lattice_stability.py: 48 of 48 at "
             "(0.05, 0.2), (0.1, 0.3), (0.15, 0.35) up to N = 16000), and a cold start's "
             "time to one shock grows as N^1 to N^1.3, 10-20 N (validation/"
             "coarsening_time.py), past t = 1e6 from N = 4e4-1e5 on; where shocks split as "
             "fast as they merge (from N = 16000-32000 at (0.15, 0.3), (0.15, 0.35) and "
             "(0.2, 0.45)) the spacing is selected (at (0.2, 0.45), N = 32000, lattices "
             "of 4, 8 and 32 shocks all end at R = 0.19) and moves with t_c (at N = 32000 "
             "the lattice's flow rate falls by 1.25-1.65 times per decade of t_c from "
             "1e-8 to 1e-6, at (0.15, 0.35) 62, 45, 28 and 17 for t_c = 1e-9 ... 1e-6, "
             "with no sign of a limit as t_c falls; validation/lattice_stability.py "
             "--by-t-c): a state of the regularised model. Which sites split at the "
             "largest N is measured at these five only (docs/atlas.md, \"A lattice of "
             "shocks, built and watched\")."]
            if any((p.get("last_late") or {}).get("lasts") for p in data.get("plane") or [])
            else []),
          *(["* The scatter rule (several starts where one is not enough) judges a site "
             "from its own ladder only, at the convergence rule's threshold: a site whose "
             "starts scatter but whose ladder happens to move the same way at every step "
             "is not switched and goes on doubling; validation/scatter_rule.py replays the "
             "store at other thresholds (docs/atlas.md, \"The scatter rule\")."]
            if any("scatter" in p for p in data.get("plane") or []) else []),
          *([f"* The late checks judge a value by one threshold ({Z_LATE:g} combined "
             "errors): a smaller one makes more sites wait or end, a larger one accepts "
             "more; validation/late_rule.py replays the store at other thresholds "
             "(docs/atlas.md, \"Does the result move with the late threshold?\")."]
            if any(p.get("late") for p in data.get("plane") or []) else []),
          "* The wave count's cold-flow condition (cold ratio below min(0.19, max(0.038, "
          "1.3 mu))) was fitted on runs of the corner mu = 0.01 ... 0.1 at N <= 4000; at "
          "mu = 0.01 the gas and the flocculent flow are only 1.15 apart in that ratio, so "
          "there the regime is uncertain (docs/waves.md).",
          "", "Wall time per part computed in this run (s): " + (", ".join(
              f"{k} {v:.0f}" for k, v in timings.items()) or "none"),
          *_compute_lines(data.get("compute")), ""]
    return write_text_atomic(path, "\n".join(L), what="report")


def _compute_lines(compute: dict | None) -> list[str]:
    """ATLAS.md's line on the computing behind the report: each part's stored points
    and the sum of their wall times (:func:`grainpipe.store.stored_wall_time`)."""
    if not compute:
        return []
    total = sum(c["wall_s"] for c in compute.values())
    return ["", f"Computing behind this report, in all runs: at least {fmt_duration(total)} "
                "of one core (the sum of the stored points' wall times, each on one core; "
                "copies between parts counted once; not in it: the part of a run before "
                "a resume that its result leaves out, work lost to interruptions): "
                + ", ".join(f"{part} {fmt_duration(c['wall_s'])} ({c['points']} "
                            f"point{'' if c['points'] == 1 else 's'})"
                            for part, c in compute.items()) + "."]


def _above_lines(decisions: list[dict]) -> list[str]:
    """ATLAS.md's table of how F and the thermalization time grow towards the diagonal
    from above (:func:`grainpipe.atlas.analysis.above_diagonal`)."""
    rows = [t for t in decisions if t.get("above")]
    if not rows:
        return []
    L = ["Above the diagonal: the power law F = A (nu - mu)^-a over each cut's steady "
         "points above it (weighted by their errors; the points not steady within the "
         "thermalization budget are left out, their F still growing), and that of the "
         "thermalization time. a > 0: the order parameter grows as nu -> mu+ instead of "
         "fading out, so the flocculent regime does not begin continuously.", "",
         "| mu | N | steady points above | not steady | nearest steady nu - mu | a (F) | "
         "range of nu - mu | chi2/dof | a (t_therm) |",
         "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for t in rows:
        a = t["above"]
        ff, tf = a.get("fano_fit"), a.get("t_therm_fit")
        fcell = (_f(ff["exponent"], ff["exponent_err"]) + ("" if ff["holds"] else
                                                            " (no power law)")
                 if ff else "fewer than 3 points")
        rng = (f"{ff['range'][0]:.4g} - {ff['range'][1]:.4g}" if ff else "")
        tcell = (_f(tf["exponent"], tf["exponent_err"]) if tf else "")
        L.append(f"| {t['mu']} | {t['N']} | {a['steady_above']} | {a['unsteady_above']} | "
                 f"{_f(a['nearest_steady'], None, 4)} | {fcell} | {rng} | "
                 f"{_f(ff['chi2_dof']) if ff else ''} | {tcell} |")
    return [*L, ""]


def _transition_words(decisions: list[dict]) -> str:
    """The transition table in one plain sentence: how many cuts change suddenly, and
    whether nu = mu lies in their final brackets."""
    n = len(decisions)
    sudden = [t for t in decisions if t.get("kind") == "sudden"]
    cont = [t for t in decisions if t.get("kind") == "continuous"]
    at_mu = [t for t in sudden if t.get("bracket")
             and t["bracket"][0] - 1e-9 <= t["mu"] <= t["bracket"][1] + 1e-9]
    widest = max((t["bracket"][1] - t["bracket"][0] for t in at_mu), default=math.nan)
    words = (f"In plain words: of the {n} cuts and sizes (mu, N), {len(sudden)} change "
             f"suddenly, {len(at_mu)} of them with nu = mu in the final bracket"
             + (f" (at most {widest:.2g} wide)" if at_mu else "")
             + f"; {len(cont)} change continuously; {n - len(sudden) - len(cont)} are "
             "undecided (points missing, or F varying by less than a decade).")
    away = [t for t in sudden if t not in at_mu]
    if away:
        words += " Sudden away from nu = mu: " + ", ".join(
            f"mu = {t['mu']}, N = {t['N']}: nu_c = {_f(t.get('nu_c'), t.get('nu_c_err'), 4)}"
            for t in away) + "."
    return words


def _physics_cell(r: dict) -> str:
    """The physics of a regularisation row beyond the TC model: its mu law, its drag."""
    return "; ".join(
        ([f"mu law {r['mu_law']}"] if r.get("mu_law", "constant") != "constant" else [])
        + ([f"drag {r['drag']}"] if r.get("drag", "0") != "0" else [])) or "-"


def _regularisation_cell(reg) -> str:
    """``t_c rule: flow rate, N_w`` for each other regularisation of a cut point, and
    whether the point depends on it."""
    if not reg:
        return ""
    errors = _errors(reg)
    parts = [f"{t:g} {rule}: " + (f"{_f(q)}, {_f(nw)}" if not err else
                                  "not computed yet" if err == "not computed yet" else
                                  "failed (" + err.split(":")[0] + ")")
             for t, rule, q, nw, err in zip(reg["t_c"], reg["tc_rule"], reg["flow_rate"],
                                            reg["grains_per_wave"], errors, strict=True)]
    n_ok = _measured(reg)
    verdict = ("**depends**" if reg["depends"] else "unmeasured" if n_ok == 0
               else "independent so far" if n_ok < len(parts) else "independent")
    return f"{verdict} (N = {reg['N']}): " + "; ".join(parts)


def _errors(reg) -> list:
    """Each other regularisation's error of a cut point, None where it was measured."""
    return reg.get("error") or [None] * len(reg["t_c"])


def _measured(reg) -> int:
    """How many of a cut point's other regularisations were measured (0 for none)."""
    return sum(not e for e in _errors(reg)) if reg else 0


def _claims_without_regularisation(maps) -> list[str]:
    """The paper's claims evaluated on the map's points that do not depend on the
    regularisation, at the smallest t_c."""
    from ..report import correlation_interval

    lines = []
    keep = [r for r in maps if not r["depends"] and r["nu"] > r["mu"]
            and math.isfinite(r["grains_per_wave"][0]) and r["steady"][0]]
    if len(keep) >= 4:
        lw = [math.log10(r["grains_per_wave"][0]) for r in keep]
        q = [r["flow_rate"][0] for r in keep]
        rr, lo, hi, n = correlation_interval(lw, q)
        lines.append(f"\"Flow rate highest where waves are large\", on the {n} flocculent "
                     f"points that do not depend on the regularisation: correlation of "
                     f"log10 N_w and the flow rate {rr:.2f} (95 % interval {lo:.2f} to "
                     f"{hi:.2f}).")
    by = {(r["mu"], r["nu"]): r for r in maps}
    if (0.3, 0.5) in by and (0.3, 0.7) in by:
        a, b = by[(0.3, 0.5)], by[(0.3, 0.7)]
        ratios = [qa / qb for qa, qb in zip(a["flow_rate"], b["flow_rate"], strict=True)]
        dep = [f"({r['mu']}, {r['nu']})" for r in (a, b) if r["depends"]]
        flag = ("neither point depends" if not dep else
                "both points depend" if len(dep) == 2 else f"{dep[0]} depends")
        lines.append(f"The conclusion's ratio (flow at (0.3, 0.5) over (0.3, 0.7)) at "
                     f"N = {a['N']}: " + ", ".join(
                         f"{r:.2f} (t_c {t:g})" for r, t in zip(ratios, a["t_c"],
                                                                  strict=True))
                     + f"; {flag} on the regularisation.")
    return lines
