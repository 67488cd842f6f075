"""Command line: parse, delegate, print. Exit status 2 for bad input, 3 for inelastic collapse.

Run ``grainpipe --help`` or ``grainpipe COMMAND --help`` for the options.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import warnings
from collections.abc import Sequence
from typing import Any, NoReturn

from ._version import __version__
from .config import RUN_KEYS, SWEEP_KEYS, load_config, resolve
from .errors import CollapseError, GrainpipeError, GrainpipeWarning
from .interrupt import interruptible
from .params import DEFAULT_T_C, TC_RULES

EXIT_USAGE = 2
EXIT_COLLAPSE = 3


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _fail(message: str, status: int = EXIT_USAGE) -> NoReturn:
    sys.stderr.write(f"grainpipe: error: {message}\n")
    raise SystemExit(status)


def _add_keyed_options(p, keys, flags, choices=None) -> None:
    """One option per config key (default None, so that given options can be told from
    the config file's values and the defaults shown in the help)."""
    types = {"real": float, "int": int, "str": str, "range": str,
             "real|auto": _real_or_auto}
    for key, flag in flags.items():
        kind, default, text = keys[key]
        shown = "" if default is None else f" (default {default})"
        kwargs: dict[str, Any] = {"type": types[kind], "default": None, "dest": key,
                                  "help": text + shown}
        if choices and key in choices:
            kwargs["choices"] = choices[key]
        p.add_argument(flag, **kwargs)


def _add_run(sub) -> None:
    p = sub.add_parser(
        "run", help="thermalize, then measure flow rate and collision rate",
        description="Run one simulation of the paper's model: discard t_therm, then measure "
                    "time averages over t_run. Options override the --config file, which "
                    "overrides the defaults shown.")
    p.add_argument("--config", metavar="FILE", help="TOML file with any of the keys below "
                   "(names as the options, with _ or -); unknown keys are rejected")
    flags = {"mu": "--mu", "nu": "--nu", "grains": "--grains", "length": "--length",
             "density": "--density", "gravity": "--gravity", "diameter": "--diameter",
             "seed": "--seed", "positions": "--positions", "velocities": "--velocities",
             "tc": "--tc", "tc_rule": "--tc-rule", "t_therm": "--t-therm",
             "t_therm_max": "--t-therm-max", "t_run": "--t-run", "sample_dt": "--sample-dt",
             "record": "--record"}
    _add_keyed_options(p, RUN_KEYS, flags,
                       choices={"positions": ["equidistant", "random"],
                                "tc_rule": list(TC_RULES)})
    p.add_argument("--overwrite", action="store_true",
                   help="let --record replace an existing file")
    p.add_argument("--no-waves", action="store_true",
                   help="skip density-wave tracking (it needs snapshots of all grains)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a "
                   "summary (infinite values as the string \"inf\", undefined ones as null)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _real_or_auto(text: str):
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'auto', got {text!r}") \
            from None


def _add_recover(sub) -> None:
    p = sub.add_parser(
        "recover", help="merge the parts of a recording whose run was killed",
        description="A run killed outright (kill -9) leaves its recording as complete part "
                    "files in PATH.parts/; this merges them into PATH (attribute "
                    "complete = 0).")
    p.add_argument("path", help="the recording's path, as given to --record")


def _add_bench(sub) -> None:
    p = sub.add_parser(
        "bench", help="measure kernel speed (events per second)",
        description="Time the event loop from the paper's initial condition (equidistant "
                    "grains, velocities uniform on [0, 1]); compilation is excluded.")
    p.add_argument("--grains", type=int, default=1000, help="number of grains N (default 1000)")
    stop = p.add_mutually_exclusive_group()
    stop.add_argument("--t-end", type=float, default=None,
                      help="simulated time to run to")
    stop.add_argument("--events", type=int, default=None,
                      help="number of collisions to run (default 5000000 if no --t-end)")
    p.add_argument("--mu", type=float, default=0.5, help="default 0.5")
    p.add_argument("--nu", type=float, default=0.9, help="default 0.9")
    p.add_argument("--seed", type=int, default=1, help="default 1")
    p.add_argument("--length", type=float, default=1.0, help="pipe length L (default 1)")
    p.add_argument("--gravity", type=float, default=0.01, help="g (default 0.01)")
    p.add_argument("--tc", type=float, default=DEFAULT_T_C,
                   help="TC-model duration in natural time units 1/sqrt(rho g) (default "
                        f"{DEFAULT_T_C:g}, as everywhere; 0 = off)")
    p.add_argument("--repeat", type=int, default=3, help="runs; the median is reported "
                   "(default 3)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _add_sweep(sub) -> None:
    p = sub.add_parser(
        "sweep", help="measure over a (mu, nu) grid, locally or on a Dask cluster",
        description="Run grainpipe run's measurement at every (mu, nu[, seed]) point and "
                    "write an xarray Dataset (netCDF). Each finished point is saved at once "
                    "in OUT.points/; rerunning the same command skips finished points. "
                    "Options override the --config file (same keys).")
    p.add_argument("--config", metavar="FILE", help="TOML file with any of the keys below")
    flags = {"mu": "--mu", "nu": "--nu", "grains": "--grains", "density": "--density",
             "gravity": "--gravity", "t_run": "--t-run", "tc": "--tc",
             "tc_rule": "--tc-rule", "seeds": "--seeds",
             "seed": "--seed", "out": "--out", "workers": "--workers",
             "scheduler": "--scheduler", "dask_local": "--dask-local"}
    _add_keyed_options(p, SWEEP_KEYS, flags, choices={"tc_rule": list(TC_RULES)})
    p.add_argument("--asymptotic", action="store_true", default=None,
                   help=SWEEP_KEYS["asymptotic"][2])
    p.add_argument("--accept-old-points", action="store_true",
                   help="use stored points (and figure data) computed by another grainpipe "
                        "version as they are; by default they are recomputed, so that "
                        "results never silently mix two versions")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_reproduce(sub) -> None:
    p = sub.add_parser(
        "reproduce", help="reproduce the paper: Figs. 1-4, the conclusion, REPORT.md",
        description="Compute the data behind the paper's figures, draw them (PNG + PDF + "
                    "netCDF each) and write DIR/REPORT.md, a table of every claim with our "
                    "measurement. Resumable: rerun the same command after an interruption.")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--quick", dest="mode", action="store_const", const="quick",
                      help="coarse grid, moderate N (default; minutes)")
    mode.add_argument("--full", dest="mode", action="store_const", const="full",
                      help="the paper's resolution, asymptotic N (hours; cost printed first)")
    p.set_defaults(mode="quick")
    p.add_argument("--workers", type=int, default=None,
                   help="processes for the many-point parts (default: all cores)")
    p.add_argument("--accept-old-points", action="store_true",
                   help="use stored points (and figure data) computed by another grainpipe "
                        "version as they are; by default they are recomputed, so that "
                        "results never silently mix two versions")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _add_figure(sub) -> None:
    p = sub.add_parser("figure", help="one of the paper's figures (fig1 ... fig4)",
                       description="Compute and draw one figure (as in reproduce).")
    p.add_argument("name", choices=["fig1", "fig2", "fig3", "fig4"])
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--full", dest="mode", action="store_const", const="full",
                   default="quick", help="full mode instead of quick")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--accept-old-points", action="store_true",
                   help="use stored points (and figure data) computed by another grainpipe "
                        "version as they are; by default they are recomputed, so that "
                        "results never silently mix two versions")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _add_animate(sub) -> None:
    p = sub.add_parser("animate", help="animated GIF/MP4 of grains falling in the pipe",
                       description="Thermalize, then animate the pipe and its trajectories.")
    p.add_argument("--mu", type=float, required=True)
    p.add_argument("--nu", type=float, required=True)
    p.add_argument("--grains", type=int, default=100, help="default 100")
    p.add_argument("--length", type=float, default=1.0, help="default 1")
    p.add_argument("--gravity", type=float, default=0.01, help="default 0.01")
    p.add_argument("--seed", type=int, default=1, help="default 1")
    p.add_argument("--tc", type=float, default=DEFAULT_T_C,
                   help=f"TC-model duration in natural time units (default {DEFAULT_T_C:g})")
    p.add_argument("--duration", type=float, default=40.0,
                   help="simulated time shown (default 40)")
    p.add_argument("--frames", type=int, default=200, help="default 200")
    p.add_argument("--fps", type=int, default=20, help="default 20")
    p.add_argument("--out", required=True, metavar="FILE", help="FILE.gif or FILE.mp4")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="grainpipe",
        description="Exact event-driven simulation of gravity-driven granular flow in a narrow "
                    "pipe (1D model with grain-grain restitution mu and grain-wall "
                    "restitution nu).")
    parser.add_argument("--version", action="version", version=f"grainpipe {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    _add_run(sub)
    _add_bench(sub)
    _add_recover(sub)
    _add_sweep(sub)
    _add_reproduce(sub)
    _add_figure(sub)
    _add_animate(sub)
    return parser


def _params_from(values: dict[str, Any]):
    from .params import Params

    for key in ("mu", "nu"):
        if values[key] is None:
            _fail(f"--{key} is required (on the command line or in the config file)")
    return Params(N=values["grains"], mu=values["mu"], nu=values["nu"], L=values["length"],
                  rho=values["density"], g=values["gravity"], d=values["diameter"],
                  seed=values["seed"], positions=values["positions"],
                  velocities=values["velocities"], t_c=values["tc"],
                  tc_rule=values["tc_rule"])


def _cmd_run(args: argparse.Namespace) -> int:
    from .experiment import run_experiment

    config = load_config(args.config, RUN_KEYS) if args.config else {}
    values = resolve(RUN_KEYS, config, {k: getattr(args, k) for k in RUN_KEYS})
    params = _params_from(values)
    try:
        result = run_experiment(params, values["t_therm"], values["t_run"],
                                sample_dt=values["sample_dt"], record=values["record"],
                                t_therm_max=values["t_therm_max"],
                                overwrite=args.overwrite, waves=not args.no_waves,
                                progress=not (args.quiet or args.json))
    except KeyboardInterrupt:
        if values["record"] and os.path.exists(values["record"]):
            sys.stderr.write(f"grainpipe: interrupted; {values['record']} holds the "
                             "snapshots recorded so far (attribute complete = 0)\n")
        raise
    d = result.to_dict()
    if args.json:
        print(dumps_json(d))
        return 0
    print(f"grainpipe {__version__}: N={d['grains']} L={d['length']:g} rho={d['density']:g} "
          f"g={d['gravity']:g} mu={d['mu']:g} nu={d['nu']:g} seed={d['seed']}"
          + (f" t_c={d['t_c']:g} ({d['tc_rule']})" if d["t_c"] else " t_c=0 (exact)"))
    therm = f"{d['t_therm']:g}"
    if d["t_steady"] is not None:
        therm += f" (detected: transient over by t={d['t_steady']:g}"
        therm += f"; {d['windows'] - 1} drifting window(s) discarded)" if d["windows"] > 1 \
            else ")"
    print(f"  thermalization   {therm}")
    print(f"  measurement      {d['t_run']:g} time units, {d['samples']} samples")
    trends = [f"{name.replace('_', ' ')} {d[name + '_drift']:+.3g} +- "
              f"{d[name + '_drift_err']:.2g}" for name in ("flow_rate", "n_waves")
              if d.get(name + "_drift") is not None]
    if d["steady"]:
        print(f"  steady           yes: no trend across the window beyond "
              f"{d['drift_z']:.1f} standard errors ({', '.join(trends)})")
    else:
        print(f"  steady           NO: {', '.join(trends)} across the window (largest trend "
              f"{d['drift_z']:.1f} standard errors); averages may be transients, no error "
              "bars")
    print(f"  collisions       {d['events']} (measured), {d['events_total']} (total)")
    def pm(key):  # "+- err", or nothing when the run was not steady
        err = d[key + "_err"]
        return "" if err is None or err != err else f" +- {err:.2g}"

    print(f"  mean velocity    {d['mean_velocity']:.6g}{pm('mean_velocity')}")
    print(f"  flow rate        {d['flow_rate']:.6g}{pm('flow_rate')} grains per unit time "
          "(downward > 0)")
    print(f"  cross-section    {d['cross_section_flux']:.6g}{pm('cross_section_flux')} "
          "(counted crossings of x = 0)")
    print(f"  collision rate   {d['collision_rate']:.6g}{pm('collision_rate')} per grain per "
          "unit time")
    print(f"  kinetic energy   {d['kinetic_energy']:.6g} (centre of mass "
          f"{d['kinetic_energy_cm']:.6g}, fluctuations {d['kinetic_energy_fluct']:.6g})")
    if d["n_waves"] is not None:
        nw = d["grains_per_wave"]
        print(f"  density waves    {d['n_waves']:.3g}{pm('n_waves')} on average "
              f"({d['regime']}); N_w = "
              + ("inf (no wave)" if nw == float("inf") else
                 f"{nw:.4g}{pm('grains_per_wave')} grains per wave")
              + ("" if d["wave_tracks"] == 0 else
                 f"; wave velocity {d['wave_velocity']:.4g}, {d['wave_size']:.3g} grains "
                 "inside a wave"))
    if d["steady"] and not d["errors_reliable"]:
        print("  note: the run is shorter than 50 correlation times; error bars are rough")
    if d["t_c"]:
        print(f"  regularised (TC) {d['elastic_events']} collisions")
    if d["recording"]:
        print(f"  recording        {d['recording']}")
    print(f"  wall time        {d['wall_s']:.2f} s")
    return 0


def _cmd_recover(args: argparse.Namespace) -> int:
    from .io import recover_recording

    path = recover_recording(args.path)
    print(f"recovered {path}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import SweepSpec, parse_range, run_sweep

    config = load_config(args.config, SWEEP_KEYS) if args.config else {}
    v = resolve(SWEEP_KEYS, config, {k: getattr(args, k) for k in SWEEP_KEYS})
    for key in ("mu", "nu", "out"):
        if v[key] is None:
            _fail(f"--{key} is required (on the command line or in the config file)")
    chosen = [k for k in ("workers", "scheduler", "dask_local") if v[k] is not None]
    if len(chosen) > 1:
        _fail("give only one of --workers, --scheduler, --dask-local")
    for key in ("workers", "dask_local"):
        if v[key] is not None and v[key] < 1:
            _fail(f"--{key.replace('_', '-')} must be >= 1, got {v[key]}")
    spec = SweepSpec(mu=parse_range(v["mu"], "mu"), nu=parse_range(v["nu"], "nu"),
                     N=None if v["asymptotic"] else v["grains"], rho=v["density"],
                     g=v["gravity"], t_run=v["t_run"], t_c=v["tc"], tc_rule=v["tc_rule"],
                     seeds=v["seeds"],
                     seed=v["seed"])
    n = len(spec.mu) * len(spec.nu) * spec.seeds
    sys.stderr.write(f"grainpipe: sweep of {n} points -> {v['out']} (finished points are "
                     f"kept in {v['out']}.points/; rerun to resume)\n")
    client = cluster = None
    if v["scheduler"] or v["dask_local"]:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            _fail("--scheduler / --dask-local need dask.distributed: "
                  "pip install 'grainpipe[dask]'")
        if v["dask_local"]:
            cluster = LocalCluster(n_workers=v["dask_local"], threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            client = Client(cluster)
        else:
            try:
                client = Client(v["scheduler"], timeout="10s")
            except (OSError, TimeoutError) as exc:
                _fail(f"cannot reach the Dask scheduler {v['scheduler']!r}: {exc}")
    try:
        ds = run_sweep(spec, v["out"], workers=v["workers"], client=client,
                       progress=not args.quiet, accept_old=args.accept_old_points)
    except KeyboardInterrupt:
        sys.stderr.write(f"grainpipe: interrupted; finished points are kept in "
                         f"{v['out']}.points/, rerun the same command to resume\n")
        raise
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    print(f"wrote {v['out']}: {ds.attrs['points']} points, {ds.attrs['failed']} failed")
    return 0


def _cmd_reproduce(args: argparse.Namespace, only=None) -> int:
    from .reproduce import FIGURES, estimate_cost, reproduce

    if args.workers is not None and args.workers < 1:
        _fail(f"--workers must be >= 1, got {args.workers}")
    only = only or FIGURES
    sys.stderr.write(estimate_cost(args.mode, only, args.workers) + "\n")
    written = reproduce(args.out, args.mode, only=only, workers=args.workers,
                        progress=not args.quiet,
                        log=lambda m: sys.stderr.write(f"grainpipe: {m}\n"),
                        accept_old=args.accept_old_points)
    for name, paths in written.items():
        print(f"{name}: {', '.join(paths)}")
    return 0


def _cmd_figure(args: argparse.Namespace) -> int:
    return _cmd_reproduce(args, only=(args.name,))


def _cmd_animate(args: argparse.Namespace) -> int:
    from .animate import animate
    from .params import Params

    p = Params(N=args.grains, mu=args.mu, nu=args.nu, L=args.length, g=args.gravity,
               seed=args.seed, t_c=args.tc)
    path = animate(p, args.out, duration=args.duration, frames=args.frames, fps=args.fps)
    print(f"wrote {path}")
    return 0


def _json_value(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return v


def dumps_json(d: dict) -> str:
    """Strict JSON: infinities as the strings "inf" / "-inf", NaN as null."""
    return json.dumps({k: _json_value(v) for k, v in d.items()}, allow_nan=False)


def _cmd_bench(args: argparse.Namespace) -> int:
    from .benchmark import bench_kernel

    events = args.events if args.events is not None or args.t_end is not None else 5_000_000
    if events is not None and events < 1:
        _fail(f"--events must be >= 1, got {events}")
    if args.t_end is not None and not args.t_end > 0:
        _fail(f"--t-end must be > 0, got {args.t_end}")
    r = bench_kernel(args.grains, t_end=args.t_end, events=events, mu=args.mu, nu=args.nu,
                     seed=args.seed, L=args.length, g=args.gravity, t_c=args.tc,
                     repeat=args.repeat)
    if args.json:
        print(json.dumps(r))
    else:
        print(f"N={r['grains']}  events={r['events']}  wall={r['wall_s']:.3f} s  "
              f"events/s={r['events_per_s']:.3e}  (median of {r['repeat']}; "
              f"compile/cache load {r['compile_s']:.2f} s)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``grainpipe`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    commands = {"run": _cmd_run, "bench": _cmd_bench, "recover": _cmd_recover,
                "sweep": _cmd_sweep,
                "reproduce": _cmd_reproduce, "figure": _cmd_figure, "animate": _cmd_animate}
    with warnings.catch_warnings(), interruptible():
        warnings.simplefilter("always", GrainpipeWarning)
        warnings.showwarning = _show_warning
        try:
            return commands[args.command](args)
        except CollapseError as exc:
            _fail(str(exc), EXIT_COLLAPSE)
        except GrainpipeError as exc:
            _fail(str(exc))
        except OSError as exc:  # unwritable or vanished paths, full disks
            where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
            _fail(f"{exc.strerror or exc}{where}")
        except KeyboardInterrupt:
            sys.stderr.write("grainpipe: interrupted\n")
            return 130


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    sys.stderr.write(f"grainpipe: warning: {message}\n")


if __name__ == "__main__":
    sys.exit(main())
