"""Figures of the paper, from the datasets of :mod:`grainpipe.reproduce`.

Every ``plot_*`` function takes ``ax=None`` (a new figure is made) and returns the axes, so
panels compose into one's own figures; the ``figureN`` functions assemble the paper's
figures. No simulation happens here.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["figure1", "figure2", "figure3", "figure4", "plot_map", "plot_nw_vs_n",
           "plot_spectrum", "plot_trajectories", "plot_velocity_vs_n", "style"]

STYLE = {
    "font.size": 9, "axes.labelsize": 9, "axes.titlesize": 9, "legend.fontsize": 8,
    "xtick.labelsize": 8, "ytick.labelsize": 8, "figure.dpi": 100, "savefig.dpi": 200,
    "font.family": "serif", "mathtext.fontset": "dejavuserif", "axes.linewidth": 0.8,
    "lines.linewidth": 1.0, "savefig.bbox": "tight",
}

LETTERS = "abcdef"


def style():
    """Context manager with the package's figure style."""
    import matplotlib as mpl

    return mpl.rc_context(STYLE)


def _axes(ax):
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(3.4, 2.6))
    return ax


def plot_trajectories(panel, ax=None, *, max_grains: int | None = None, color="k"):
    """Grain trajectories ``x_i(t)``, lines broken at the periodic wrap (Fig. 1).

    ``panel``: Dataset with ``position (time, grain)`` and attributes ``mu, nu, L``.
    """
    ax = _axes(ax)
    t = panel["time"].values
    x = panel["position"].values
    L = float(panel.attrs.get("length", 1.0))
    step = 1 if max_grains is None else max(1, x.shape[1] // max_grains)
    lines = []
    for i in range(0, x.shape[1], step):
        xi = x[:, i].astype(float).copy()
        jump = np.abs(np.diff(xi)) > 0.5 * L
        xi[1:][jump] = np.nan
        lines.append(xi)
    ax.plot(t, np.array(lines).T, color=color, lw=0.35)
    ax.set_xlim(t[0], t[-1])
    ax.set_ylim(0, L)
    ax.set_xlabel(r"$t$")
    ax.set_ylabel(r"$x$")
    return ax


def _errorbars_by_pair(ax, ds, var: str) -> None:
    """``var`` and ``var_err`` against N, one series per parameter pair (finite values)."""
    N = ds["N"].values
    for k, pair in enumerate(ds["pair"].values):
        y = ds[var].sel(pair=pair).values
        err = ds[f"{var}_err"].sel(pair=pair).values
        ok = np.isfinite(y)
        ax.errorbar(N[ok], y[ok], yerr=np.where(np.isfinite(err[ok]), err[ok], 0),
                    marker="os^"[k % 3], ms=3.5, capsize=2, label=str(pair))


def plot_nw_vs_n(ds, ax=None):
    """N_w against N with error bars and the single-wave line N_w = N (Fig. 2a)."""
    ax = _axes(ax)
    N = ds["N"].values
    _errorbars_by_pair(ax, ds, "grains_per_wave")
    ax.plot(N, N, "k--", lw=0.8, label=r"$N_w = N$ (one wave)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    _n_ticks(ax, N)
    from matplotlib.ticker import NullFormatter

    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel(r"$N$")
    ax.set_ylabel(r"$N_w$")
    ax.legend(title=r"$(\mu, \nu)$", frameon=False)
    return ax


def plot_velocity_vs_n(ds, ax=None):
    """Average grain velocity against N with error bars (Fig. 2b)."""
    ax = _axes(ax)
    N = ds["N"].values
    _errorbars_by_pair(ax, ds, "mean_velocity")
    ax.set_xscale("log")
    _n_ticks(ax, N)
    ax.set_xlabel(r"$N$")
    ax.set_ylabel(r"$\langle v_{\mathrm{av}} \rangle$")
    return ax


def _n_ticks(ax, N) -> None:
    """Ticks at the simulated N, plain numbers, no minor labels."""
    from matplotlib.ticker import FixedFormatter, FixedLocator, NullFormatter, NullLocator

    ax.xaxis.set_major_locator(FixedLocator(list(N)))
    ax.xaxis.set_major_formatter(FixedFormatter([f"{int(n)}" for n in N]))
    ax.xaxis.set_minor_locator(NullLocator())
    ax.xaxis.set_minor_formatter(NullFormatter())


def plot_map(ds, var: str, ax=None, *, log: bool = False, label: str | None = None,
             marks=None, mask=None):
    """A quantity over the (mu, nu) plane with the line mu = nu (Fig. 3).

    ``marks``: list of (letter, mu, nu) drawn as encircled letters. ``mask``: boolean
    array (mu, nu) of points to leave blank (grey).
    """
    import matplotlib.pyplot as plt

    ax = _axes(ax)
    mu, nu = ds["mu"].values, ds["nu"].values
    z = ds[var].values.astype(float)
    if mask is not None:
        z = np.where(mask, np.nan, z)
    z = z.T  # rows: nu
    if log:
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.log10(z)
    z = np.ma.masked_invalid(z)
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.85")
    dmu = mu[1] - mu[0] if mu.size > 1 else 0.1
    dnu = nu[1] - nu[0] if nu.size > 1 else 0.1
    extent = (mu[0] - dmu / 2, mu[-1] + dmu / 2, nu[0] - dnu / 2, nu[-1] + dnu / 2)
    im = ax.imshow(z, origin="lower", extent=extent, aspect="auto", cmap=cmap,
                   interpolation="nearest")
    cb = ax.figure.colorbar(im, ax=ax)
    cb.set_label(label or var)
    ax.plot([0, 1], [0, 1], "w--", lw=0.8)
    for letter, m, n in marks or []:
        ax.annotate(letter, (m, n), ha="center", va="center", fontsize=7, color="k",
                    bbox={"boxstyle": "circle,pad=0.15", "fc": "w", "ec": "k", "lw": 0.6})
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_xlabel(r"$\mu$")
    ax.set_ylabel(r"$\nu$")
    return ax


def plot_spectrum(ds, ax=None):
    """Density power spectrum, log-log, peaks marked, -2 guide and the fitted exponent."""
    ax = _axes(ax)
    f, p = ds["frequency"].values, ds["power"].values
    ax.loglog(f, p, color="k", lw=0.7, label="simulation")
    peaks = np.atleast_1d(ds.attrs.get("peaks", []))
    for fp in peaks:
        i = int(np.argmin(np.abs(f - fp)))
        ax.plot(f[i], p[i] * 1.8, "v", color="C3", ms=4)
    a, da = float(ds.attrs["exponent"]), float(ds.attrs["exponent_err"])
    f_lo, f_hi = float(ds.attrs["fit_f_min"]), float(ds.attrs["fit_f_max"])
    sel = (f >= f_lo) & (f <= f_hi)
    if sel.any():
        ref = p[sel][0] * (f[sel] / f[sel][0]) ** -2.0
        ax.loglog(f[sel], ref * 3, "C0--", lw=1.0, label=r"$\propto f^{-2}$")
        nd = max(2, -math.floor(math.log10(da))) if da > 0 and math.isfinite(da) else 2
        ax.text(0.97, 0.95, rf"fit: $P \propto f^{{{a:.{nd}f} \pm {da:.{nd}f}}}$",
                transform=ax.transAxes, ha="right", va="top", fontsize=8)
    ax.set_xlabel(r"frequency $f$")
    ax.set_ylabel(r"power $P(f)$")
    ax.legend(frameon=False, loc="lower left")
    return ax


def figure1(ds):
    """Fig. 1: six spatiotemporal panels (dims panel, time, grain)."""
    import matplotlib.pyplot as plt

    with style():
        fig, axes = plt.subplots(2, 3, figsize=(7.0, 4.4), sharey=True,
                                 constrained_layout=True)
        for k, ax in enumerate(axes.flat):
            panel = ds.isel(panel=k)
            panel.attrs["length"] = ds.attrs.get("length", 1.0)
            plot_trajectories(panel, ax)
            ax.set_xlabel(r"$t - t_0$")
            mu, nu = float(panel["mu"]), float(panel["nu"])
            ax.set_title(f"({LETTERS[k]})  $\\mu={mu:g}$, $\\nu={nu:g}$", loc="left")
            if k % 3:
                ax.set_ylabel("")
    return fig


def figure2(ds):
    """Fig. 2: (a) N_w and (b) average grain velocity against N."""
    import matplotlib.pyplot as plt

    with style():
        fig, (a, b) = plt.subplots(2, 1, figsize=(3.4, 5.0), sharex=True,
                                   constrained_layout=True)
        plot_nw_vs_n(ds, a)
        plot_velocity_vs_n(ds, b)
        a.set_xlabel("")
        a.set_title("(a)", loc="left")
        b.set_title("(b)", loc="left")
    return fig


def figure3(ds, marks=None):
    """Fig. 3: (a) log10 N_w (grey: gaseous, no waves most of the time) and (b) flow rate
    over the (mu, nu) plane."""
    import matplotlib.pyplot as plt

    with style():
        fig, (a, b) = plt.subplots(2, 1, figsize=(3.6, 5.6), constrained_layout=True)
        gaseous = ds["regime"].values != "flocculent"
        plot_map(ds, "grains_per_wave", a, log=True, label=r"$\log_{10} N_w$", marks=marks,
                 mask=gaseous)
        plot_map(ds, "flow_rate", b, label=r"flow rate $-\rho\langle v_{\mathrm{av}}\rangle$",
                 marks=marks)
        a.set_title("(a)", loc="left")
        b.set_title("(b)", loc="left")
    return fig


def figure4(ds):
    """Fig. 4: power spectrum of the window density."""
    import matplotlib.pyplot as plt

    with style():
        fig, ax = plt.subplots(figsize=(3.4, 2.8), constrained_layout=True)
        plot_spectrum(ds, ax)
    return fig


def save(fig, stem) -> list[str]:
    """Write ``stem.png`` and ``stem.pdf``; returns the paths."""
    import matplotlib.pyplot as plt

    from .files import save_figure

    paths = [f"{stem}.png", f"{stem}.pdf"]
    try:
        for p in paths:
            save_figure(fig, p)
    finally:
        plt.close(fig)
    return paths


def _finite(x) -> bool:
    return isinstance(x, float) and math.isfinite(x)
