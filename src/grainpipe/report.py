"""The verdicts on the paper's claims and the report that shows them (REPORT.md,
report.json).

Each claim is a row ``(claim, what the paper says, what we measured, holds)``; ``holds``
is "yes", "no", "partly", or "undecided" (in the quick mode "undecided (quick)", with the
reason) where the interval of the measured statistic straddles the claim's threshold.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

__all__ = ["claims", "correlation_interval", "figure_of", "fmt_value", "markdown_html",
           "verdict",
           "write_html_report", "write_report", "write_report_html"]


def fmt_value(x, err=None, digits=3) -> str:
    """``x`` to ``digits`` significant digits, ``± err`` where finite; "n/a" for None or
    NaN, "inf" for infinity (the reports' number format)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    s = f"{x:.{digits}g}"
    return s if err is None or not math.isfinite(err) else f"{s} ± {err:.2g}"


_fmt = fmt_value


def correlation_interval(x, y, level: float = 0.95) -> tuple[float, float, float, int]:
    """Pearson correlation of ``x`` and ``y`` with its confidence interval (Fisher's z:
    ``atanh r`` is normal with standard error ``1 / sqrt(n - 3)``).

    Returns ``(r, low, high, n)``.
    """
    from scipy.stats import norm

    x, y = np.asarray(x, float), np.asarray(y, float)
    n = x.size
    r = float(np.corrcoef(x, y)[0, 1])
    if n <= 3 or not math.isfinite(r):
        return r, -1.0, 1.0, n
    half = norm.ppf(0.5 + level / 2) / math.sqrt(n - 3)
    z = math.atanh(min(max(r, -0.999999), 0.999999))
    return r, math.tanh(z - half), math.tanh(z + half), n


def verdict(low: float, high: float, threshold: float, mode: str, reason: str) -> str:
    """Three-way verdict on "the quantity exceeds ``threshold``" from its interval
    ``[low, high]``: "yes", "no", or, when the interval straddles the threshold,
    "undecided" ("undecided (quick)" in the quick mode) with ``reason``."""
    if low > threshold:
        return "yes"
    if high < threshold:
        return "no"
    return f"undecided{' (quick)' if mode == 'quick' else ''}: {reason}"


def claims(fig1, fig2, fig3, fig4, concl, mode: str = "quick") -> list[tuple[str, str, str,
                                                                            str]]:
    """(claim, what the paper says, what we measured, holds?) for the report.

    Fig. 3's claims use only the points whose measurement passed the drift test
    (``steady``); a claim whose interval straddles its threshold is "undecided", in the
    quick mode "undecided (quick)" with the reason (the full mode's resolution decides).
    """
    rows = []
    n = {p: float(fig1["n_waves"].sel(panel=p)) for p in "abcdef"}
    ov = {p: float(fig1["population_overlap"].sel(panel=p)) for p in "abcdef"}
    rows.append(("Gaseous regime (Fig. 1a)", "nu < mu: no steady density waves",
                 f"(0.8, 0.3), N = 100: {_fmt(n['a'])} waves on average",
                 "yes" if n["a"] == 0 else "no"))
    flocc = [n["c"], n["d"], n["e"], n["f"]]
    rows.append(("Flocculent regime (Fig. 1c-f)", "nu > mu: density waves",
                 "waves on average: " + ", ".join(f"{p}: {_fmt(n[p])}" for p in "cdef"),
                 "yes" if min(flocc) > 0 else "partly"))
    rows.append(("Split velocities at mu = nu (Fig. 1b)",
                 "velocities organised about two values, by the side of the last collision",
                 f"overlap of the two populations {ov['b']:.2f} at (0.55, 0.55) vs "
                 f"{ov['a']:.2f} at (0.8, 0.3) (0 = disjoint)",
                 "yes" if ov["b"] < 0.2 <= ov["a"] else "no"))
    rows.append(("Collapse to one wave in small systems (Fig. 1e, f)",
                 "N = 100: one or a few stable waves",
                 f"(0.7, 0.95): {_fmt(n['e'])} waves, (0.15, 0.85): {_fmt(n['f'])}",
                 "yes" if 0.5 <= n["f"] <= 1.5 and n["e"] <= 3 else "partly"))
    # Fig. 2: N_w constant at large N
    parts, ok = [], True
    for pair in fig2["pair"].values:
        nw = fig2["grains_per_wave"].sel(pair=pair).values
        err = fig2["grains_per_wave_err"].sel(pair=pair).values
        Ns = fig2["N"].values
        big = Ns >= 4 * np.nanmin(np.where(np.isfinite(nw), nw, np.nan))
        if big.sum() >= 2:
            a, b = nw[big][0], nw[big][-1]
            ea, eb = err[big][0], err[big][-1]
            same = abs(a - b) <= 3 * math.hypot(ea, eb) + 0.1 * b
            ok &= bool(same)
            parts.append(f"{pair}: N_w = {_fmt(a, ea)} (N = {Ns[big][0]}) vs {_fmt(b, eb)} "
                         f"(N = {Ns[big][-1]})")
        else:
            parts.append(f"{pair}: too few N above 4 N_w")
            ok = False
    rows.append(("N_w independent of N at large N (Fig. 2a)",
                 "number of waves grows linearly with N, N_w constant", "; ".join(parts),
                 "yes" if ok else "partly"))
    vparts = []
    for pair in fig2["pair"].values:
        v = fig2["mean_velocity"].sel(pair=pair).values
        vparts.append(f"{pair}: {_fmt(v[-2])} (N = {fig2['N'].values[-2]}), {_fmt(v[-1])} "
                      f"(N = {fig2['N'].values[-1]})")
    rows.append(("Average velocity independent of N (Fig. 2b)", "constant at large N",
                 "; ".join(vparts), "see Fig. 2b"))
    # Fig. 3
    mu, nu = np.meshgrid(fig3["mu"].values, fig3["nu"].values, indexing="ij")
    nw3 = fig3["grains_per_wave"].values
    steady = (fig3["steady"].values == 1) if "steady" in fig3 else np.ones(nw3.shape, bool)
    reg = fig3["regime"].values
    # a point that failed (e.g. a CollapseError at some N) has no regime and no flow rate
    ok = (reg != "") & np.isfinite(fig3["flow_rate"].values)
    unsteady = int((~steady & ok).sum())
    failed = [f"({a:g}, {b:g})" for a, b in zip(mu[~ok], nu[~ok], strict=True)]
    caveat = ((f"; {unsteady} of {int(ok.sum())} points not steady (still drifting within the "
               "budget) are left out" if unsteady else "; every point passed the drift test")
              + (f"; {len(failed)} failed" if failed else ""))
    gas = (nu < mu - 1e-9) & ok
    floc = (nu > mu + 1e-9) & ok
    gas_waves = int(np.sum(reg[gas] == "flocculent"))
    floc_waves = float(np.mean(reg[floc] == "flocculent")) if floc.any() else math.nan
    rare = int(np.sum(np.isfinite(nw3[gas]) & (reg[gas] != "flocculent")))
    rows.append(("Regimes split at mu = nu (Fig. 3)",
                 "waves whenever nu > mu, none for nu < mu; sudden transition",
                 f"points with waves most of the time: {gas_waves} of {gas.sum()} below the "
                 f"diagonal, {floc_waves:.0%} of the {floc.sum()} above it ({rare} points "
                 "below it show a wave less than half of the time)"
                 + (f"; {len(failed)} points failed and are left out: {', '.join(failed)}"
                    if failed else ""),
                 "yes" if gas_waves == 0 and floc_waves > 0.8 else "partly"))
    finite = np.isfinite(nw3) & floc & (reg == "flocculent") & steady
    if finite.sum() >= 3:
        rng = np.nanmax(nw3[finite]) / np.nanmin(nw3[finite])
        n_cap = int(np.nanmax(fig3["N_used"].values))
        if rng >= 100:
            holds = "yes"
        elif mode == "quick":
            holds = (f"undecided (quick): N = {n_cap} caps N_w, which the paper finds "
                     "diverging; the full mode decides")
        else:
            holds = "partly"
        rows.append(("N_w spans orders of magnitude (Fig. 3a)",
                     "non-monotonous, several orders of magnitude, large for small mu or "
                     "nu -> 1",
                     f"flocculent grid points: N_w from {_fmt(np.nanmin(nw3[finite]))} to "
                     f"{_fmt(np.nanmax(nw3[finite]))} (ratio {rng:.3g}); limited by N = "
                     f"{n_cap} in this mode{caveat}", holds))
        q = fig3["flow_rate"].values
        lw = np.log10(nw3[finite])
        r, lo, hi, npts = correlation_interval(lw, q[finite])
        rows.append(("Flow rate highest where waves are large (Fig. 3b)",
                     "flow rate follows N_w in the flocculent regime",
                     f"correlation of log10 N_w and flow rate over {npts} flocculent points: "
                     f"{r:.2f} (95 % interval {lo:.2f} to {hi:.2f}; the claim needs a strong "
                     f"correlation, > 0.5){caveat}",
                     verdict(lo, hi, 0.5, mode, f"the interval of r straddles 0.5 at "
                             f"N = {n_cap} on this grid; the full mode decides")))
    wv = fig3["wave_velocity"].values
    mv = fig3["mean_velocity"].values
    both = np.isfinite(wv) & np.isfinite(mv)
    if both.any():
        faster = both & (np.abs(wv) >= np.abs(mv))
        slower = 1.0 - float(faster.sum() / both.sum())
        text = (f"abs(wave velocity) < abs(mean grain velocity) at {slower:.0%} of the "
                f"{int(both.sum())} points with waves")
        holds = "yes" if slower == 1 else "partly"
        conv = (both & (fig3["converged"].values == 1) if "converged" in fig3
                else np.zeros(both.shape, bool))
        if faster.any() and conv.any():
            n_fast = int((faster & conv).sum())
            text += (f"; none of the {int(conv.sum())} asymptotic ones is an exception (the "
                     f"{int(faster.sum())} exceptions are all points left at the N cap)"
                     if n_fast == 0
                     else f"; {n_fast} of the {int(faster.sum())} exceptions are among the "
                     f"{int(conv.sum())} asymptotic points")
            if n_fast == 0 and conv.sum() >= 10:
                holds = "yes (where asymptotic)"
        rows.append(("Waves slower than the grains", "wave velocity always lower than the "
                     "flow (grains cross the waves from above)", text, holds))
    # Fig. 4
    rows.append(("Spectrum peaked at a few frequencies (Fig. 4)",
                 "a number of preferred wave-front velocities",
                 "peaks at f = " + ", ".join(f"{f:.3g}" for f in
                                             np.atleast_1d(fig4.attrs["peaks"])),
                 "yes" if np.atleast_1d(fig4.attrs["peaks"]).size >= 1 else "no"))
    a, da = float(fig4.attrs["exponent"]), float(fig4.attrs["exponent_err"])
    rows.append(("High-frequency power law (Fig. 4)", "exponent -2 (Brownian wave fronts)",
                 f"fitted exponent {a:.3f} ± {da:.3f} over f in "
                 f"[{fig4.attrs['fit_f_min']}, {fig4.attrs['fit_f_max']}]",
                 "yes" if abs(a + 2) <= max(3 * da, 0.15) else "no"))
    q = concl["flow_rate"].values
    ratio = np.nanmean(q[0]) / np.nanmean(q[1])
    sd = [np.nanstd(q[i], ddof=1) / math.sqrt(q.shape[1]) if q.shape[1] > 1 else 0
          for i in (0, 1)]
    dr = ratio * math.hypot(sd[0] / np.nanmean(q[0]), sd[1] / np.nanmean(q[1]))
    rows.append(("Rough pipe flows faster (Conclusion)",
                 "mu = 0.3: flow rate at nu = 0.5 is 2-3 times that at nu = 0.7",
                 f"ratio {ratio:.3f} ± {dr:.2g} (N = {concl.attrs['grains']}, rho = 100, "
                 f"{q.shape[1]} seeds; flow rates {np.nanmean(q[0]):.4g} and "
                 f"{np.nanmean(q[1]):.4g})", "yes" if 2 <= ratio <= 3 else "no"))
    return rows


def write_report(out: Path, rows, mode: str, timings: dict, t_c: float) -> list[Path]:
    """Write ``out/REPORT.md`` (the mode, how every run was made, the claim table and the
    wall time of each part) and ``out/report.json`` (the rows); returns both paths."""
    lines = [
        "# grainpipe: reproduction of the paper",
        "",
        f"Mode: **{mode}**. Each figure is in this directory as PNG, PDF and the "
        f"netCDF of its data. All runs: TC model with t_c = {t_c:g} natural time units "
        "(elastic rule), thermalization detected (MSER with a drift test), every "
        "measurement window tested for drift (docs/measurement.md: a point whose window "
        "still drifts is reported as not steady, without error bars), density waves as "
        "defined in docs/waves.md.",
        "",
        "| claim | the paper | measured here | holds |",
        "| --- | --- | --- | --- |",
    ]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    lines += ["", "Wall time per part (s, when it was computed): " + ", ".join(
        f"{k} {v:.0f}" if math.isfinite(v) else f"{k} not recorded"
        for k, v in timings.items()), ""]
    from .files import write_text_atomic

    path = write_text_atomic(out / "REPORT.md", "\n".join(lines), what="report")
    rows_json = write_text_atomic(out / "report.json", json.dumps(
        [dict(zip(("claim", "paper", "measured", "holds"), r, strict=True)) for r in rows],
        indent=1), what="report")
    return [path, rows_json]


def figure_of(claim: str) -> str:
    """The figure a claim is about (``fig1`` ... ``fig4``, or ``conclusion``)."""
    import re

    m = re.search(r"Fig\. (\d)", claim)
    if m:
        return f"fig{m.group(1)}"
    return "fig3" if "slower" in claim else "conclusion"


def _verdict_class(holds: str) -> str:
    if holds.startswith("yes"):
        return "yes"
    return "no" if holds == "no" else "undecided" if holds.startswith("undecided") \
        else "partly"


def write_report_html(out: Path, rows, mode: str, t_c: float, title: str = "reproduction "
                      "of the paper", intro: str | None = None) -> Path:
    """Write ``out/REPORT.html``: one self-contained page (figures embedded, no network)
    with the claims grouped by figure, each figure beside its claims and linked to its
    netCDF data (and PDF) in ``out``."""
    import base64
    import html

    groups: dict[str, list] = {}
    for row in rows:
        groups.setdefault(figure_of(row[0]), []).append(row)
    css = (
        "body{font-family:Georgia,serif;max-width:1100px;margin:2em auto;padding:0 1em;"
        "color:#222}h1{font-size:1.5em}h2{font-size:1.15em;margin-top:2em;border-bottom:"
        "1px solid #ccc}.fig{display:flex;gap:1.5em;align-items:flex-start}.claims{flex:1}"
        ".claim{margin:0 0 1em 0}.claim b{display:block}.paper{color:#555}"
        ".v{display:inline-block;padding:0 .4em;border-radius:3px;font-weight:bold}"
        ".yes{background:#d7f0d7}.no{background:#f6d0d0}.partly{background:#f6ecc8}"
        ".undecided{background:#dde4f2}figure{margin:0;flex:0 0 440px}"
        "figure img{width:440px;border:1px solid #ddd}figcaption{font-size:.85em}")
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             f"<title>grainpipe: {html.escape(title)}</title><style>{css}</style></head>"
             f"<body><h1>grainpipe: {html.escape(title)} ({html.escape(mode)} mode)</h1>",
             f"<p>{html.escape(intro or '')} All runs: TC model with t_c = {t_c:g} natural "
             "time units, thermalization detected, every measurement window tested for "
             "drift (a point still drifting is reported as not steady, without error "
             "bars).</p>"]
    names = {"fig1": "Fig. 1: trajectories", "fig2": "Fig. 2: N_w and velocity against N",
             "fig3": "Fig. 3: the (mu, nu) plane", "fig4": "Fig. 4: the power spectrum",
             "conclusion": "The conclusion"}
    for fig in ("fig1", "fig2", "fig3", "fig4", "conclusion"):
        if fig not in groups:
            continue
        parts.append(f"<h2 id='{fig}'>{html.escape(names[fig])}</h2><div class='fig'>"
                     "<div class='claims'>")
        for claim, paper, measured, holds in groups[fig]:
            parts.append(
                f"<div class='claim'><b>{html.escape(claim)}</b>"
                f"<span class='paper'>The paper: {html.escape(paper)}</span><br>"
                f"Measured: {html.escape(measured)}<br>"
                f"<span class='v {_verdict_class(holds)}'>{html.escape(holds)}</span></div>")
        parts.append("</div>")
        png, nc, pdf = out / f"{fig}.png", out / f"{fig}.nc", out / f"{fig}.pdf"
        links = [f"<a href='{p.name}'>{label}</a>" for p, label in
                 ((nc, "data (netCDF)"), (pdf, "PDF")) if p.exists()]
        if png.exists():
            data = base64.b64encode(png.read_bytes()).decode()
            parts.append(f"<figure><img alt='{fig}' src='data:image/png;base64,{data}'>"
                         f"<figcaption>{' · '.join(links)}</figcaption></figure>")
        elif links:
            parts.append(f"<figure><figcaption>{' · '.join(links)}</figcaption></figure>")
        parts.append("</div>")
    parts.append(_IMAGE_CHECK + "</body></html>")
    from .files import write_text_atomic

    return write_text_atomic(out / "REPORT.html", "\n".join(parts), what="report")


#: marks on the body how many images decoded (``data-images="4/4"``), for a browser test
_IMAGE_CHECK = ("<script>window.addEventListener('load',function(){var i=document.images,"
                "n=0;for(var k=0;k<i.length;k++){if(i[k].complete&&i[k].naturalWidth>0)"
                "n++;}document.body.setAttribute('data-images',n+'/'+i.length);});"
                "</script>")


def _inline(text: str) -> str:
    import html
    import re

    t = html.escape(text)
    t = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", t)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", t)


def markdown_html(text: str) -> str:
    """The markdown this package writes (headings, paragraphs, bullets, tables) as HTML."""
    out, table, items = [], [], []

    def flush():
        if table:
            rows = [r for r in table if not set(r.replace("|", "").strip()) <= {"-", " "}]
            cells = [[c.strip() for c in r.strip().strip("|").split("|")] for r in rows]
            out.append("<table><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in cells[0])
                       + "</tr>" + "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>"
                                                            for c in r) + "</tr>"
                                           for r in cells[1:]) + "</table>")
            table.clear()
        if items:
            out.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in items) + "</ul>")
            items.clear()

    for line in text.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        if line.startswith("* "):
            items.append(line[2:])
            continue
        flush()
        if line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            out.append(f"<h{level}>{_inline(line.lstrip('#').strip())}</h{level}>")
        elif line.strip():
            out.append(f"<p>{_inline(line)}</p>")
    flush()
    return "\n".join(out)


def write_html_report(path: Path, title: str, markdown: str,
                      figures: dict[str, Path | list[Path]]) -> Path:
    """A self-contained HTML page of ``markdown`` with each figure of ``figures``
    (section heading -> PNG path, or a list of them, each with its ``.nc`` and ``.pdf``
    beside it) embedded after the heading of the section it belongs to (at the end where
    there is none); a PNG that does not exist is left out."""
    import base64
    import html

    css = ("body{font-family:Georgia,serif;max-width:1100px;margin:2em auto;padding:0 1em;"
           "color:#222}table{border-collapse:collapse;font-size:.85em;margin:.5em 0}"
           "td,th{border:1px solid #ccc;padding:2px 6px}img{max-width:100%;border:1px solid "
           "#ddd}figcaption{font-size:.85em}")
    body = markdown_html(markdown)
    for heading, pngs in figures.items():
        fig = ""
        for png in [pngs] if isinstance(pngs, Path) else pngs:
            if not png.exists():
                continue
            data = base64.b64encode(png.read_bytes()).decode()
            links = " · ".join(f"<a href='{p.name}'>{label}</a>" for p, label in
                               ((png.with_suffix(".nc"), "data (netCDF)"),
                                (png.with_suffix(".pdf"), "PDF")) if p.exists())
            fig += (f"<figure><img alt='{png.stem}' src='data:image/png;base64,{data}'>"
                    f"<figcaption>{links}</figcaption></figure>")
        if not fig:
            continue
        marker = f"<h2>{_inline(heading)}</h2>"
        body = body.replace(marker, marker + fig, 1) if marker in body else body + fig
    from .files import write_text_atomic

    return write_text_atomic(
        path, f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>"
        f"{html.escape(title)}</title><style>{css}</style></head><body>{body}"
        f"{_IMAGE_CHECK}</body></html>", what="report")
