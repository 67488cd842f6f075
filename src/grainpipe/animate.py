"""Animated view of grains falling in the pipe (``grainpipe animate``)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from .errors import ParameterError
from .params import Params
from .simulation import Simulation
from .steady import thermalize

__all__ = ["animate"]


def animate(params: Params, out: str | Path, *, duration: float = 40.0, fps: int = 20,
            frames: int = 200, trail: float = 20.0, thermalize_first: bool = True) -> Path:
    """Write a GIF (or MP4, with ffmpeg installed) of the pipe and its trajectories.

    Left: the pipe, grains as dots coloured by velocity. Right: the spatiotemporal diagram
    of the last ``trail`` time units. ``frames`` frames span ``duration`` time units after
    the (detected) thermalization.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ParameterError(f"animation file must end in .gif or .mp4, got {out.name!r}")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise ParameterError("writing .mp4 needs ffmpeg on the PATH; write a .gif instead")
    if not out.parent.is_dir():
        raise ParameterError(f"directory {str(out.parent)!r} does not exist")
    for name, v in (("duration", duration), ("trail", trail)):
        if not (isinstance(v, int | float) and v > 0):
            raise ParameterError(f"{name} must be > 0, got {v!r}")
    if not (isinstance(frames, int) and frames >= 2 and isinstance(fps, int) and fps >= 1):
        raise ParameterError("frames must be an integer >= 2 and fps an integer >= 1")
    sim = Simulation(params)
    if thermalize_first:
        thermalize(sim)
    dt = duration / frames
    sub = 4  # trajectory samples per frame
    s = sim.sample(dt / sub, frames * sub, snapshots=True)
    t = s.time - s.time[0]
    x, v = s.positions, s.velocities
    L = params.L
    vmax = float(np.quantile(np.abs(v), 0.99)) or 1.0
    fig, (ap, at) = plt.subplots(1, 2, figsize=(6.0, 4.0),
                                 gridspec_kw={"width_ratios": [1, 4]})
    fig.suptitle(f"N={params.N}, $\\mu$={params.mu:g}, $\\nu$={params.nu:g}", fontsize=9)
    dots = ap.scatter(np.zeros(params.N), x[0], c=v[0], cmap="coolwarm", vmin=-vmax,
                      vmax=vmax, s=8)
    ap.set_xlim(-1, 1)
    ap.set_ylim(0, L)
    ap.set_xticks([])
    ap.set_ylabel(r"$x$")
    ap.set_title("pipe\n(colour: v)", fontsize=8)
    at.set_xlim(0, trail)
    at.set_ylim(0, L)
    at.set_xlabel(r"$t$ (since start)")
    at.set_yticks([])
    keep = max(1, params.N // 200)  # at most ~200 trajectories drawn
    lines = [at.plot([], [], "k", lw=0.4)[0] for _ in range(0, params.N, keep)]

    def frame(k):
        i = (k + 1) * sub - 1
        dots.set_offsets(np.column_stack((np.zeros(params.N), x[i])))
        dots.set_array(v[i])
        lo = max(0, i - int(trail / (dt / sub)))
        tt = t[lo:i + 1]
        for line, g in zip(lines, range(0, params.N, keep), strict=False):
            xi = x[lo:i + 1, g].copy()
            xi[1:][np.abs(np.diff(xi)) > 0.5 * L] = np.nan
            line.set_data(tt, xi)
        at.set_xlim(max(0.0, tt[-1] - trail), max(trail, tt[-1]))
        return [dots, *lines]

    anim = FuncAnimation(fig, frame, frames=frames, blit=False)
    writer = PillowWriter(fps=fps) if suffix == ".gif" else FFMpegWriter(fps=fps)
    tmp = out.with_name(f".{out.stem}.tmp{suffix}")
    try:
        anim.save(tmp, writer=writer)
        tmp.replace(out)
    except OSError as exc:
        from .files import WriteError, _reason

        raise WriteError(f"cannot write the animation {str(out)!r}: {_reason(exc)}") \
            from None
    finally:
        plt.close(fig)
        if tmp.exists():
            tmp.unlink()
    return out
