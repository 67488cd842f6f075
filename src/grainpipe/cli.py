"""Command line: parse, delegate, print. Exit status 2 for bad input, 3 for inelastic
collapse, 4 for a file that could not be written (a full disk, an unwritable directory).

The options of ``run``, ``sweep``, ``bench`` and ``animate`` are those of
:mod:`grainpipe.schema`. Run ``grainpipe --help`` or ``grainpipe COMMAND --help``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from collections.abc import Sequence
from typing import Any, NoReturn

from ._version import __version__
from .config import keys, load_config, model_kwargs, resolve
from .errors import CollapseError, GrainpipeError, GrainpipeWarning
from .files import WriteError
from .interrupt import interruptible

EXIT_USAGE = 2
EXIT_COLLAPSE = 3
EXIT_WRITE = 4


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _fail(message: str, status: int = EXIT_USAGE) -> NoReturn:
    sys.stderr.write(f"grainpipe: error: {message}\n")
    raise SystemExit(status)


def _real_or_auto(text: str):
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'auto', got {text!r}") \
            from None


def _site(text: str) -> tuple[float, float]:
    """An atlas site ``MU,NU`` (``--site``)."""
    try:
        mu, nu = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected MU,NU (two numbers), got {text!r}") \
            from None
    return mu, nu


_TYPES = {"real": float, "int": int, "str": str, "range": str, "real|auto": _real_or_auto}


def add_schema_options(p: argparse.ArgumentParser, entry_point: str) -> None:
    """One option per parameter of ``entry_point`` (:mod:`grainpipe.schema`), default
    ``None`` so that given options can be told from the config file's values; the help
    shows the entry point's default."""
    for key, spec in keys(entry_point).items():
        default = spec.default_for(entry_point)
        shown = (" (required)" if entry_point in spec.required else
                 "" if default is None else f" (default {default})")
        flags = [spec.flag, *("--" + a.replace("_", "-") for a in spec.aliases)]
        if spec.kind == "bool":
            p.add_argument(*flags, action="store_true", default=None, dest=key,
                           help=spec.help + shown)
            continue
        kwargs: dict[str, Any] = {"type": _TYPES[spec.kind], "default": None, "dest": key,
                                  "help": spec.help + shown}
        if spec.choices:
            kwargs["choices"] = list(spec.choices)
        p.add_argument(*flags, **kwargs)


def _values(args: argparse.Namespace, entry_point: str, config_path=None) -> dict[str, Any]:
    """Defaults, overridden by the config file, overridden by the options given."""
    config = load_config(config_path, entry_point) if config_path else {}
    values = resolve(entry_point, config, {k: getattr(args, k) for k in keys(entry_point)})
    for key, spec in keys(entry_point).items():
        if entry_point in spec.required and values[key] is None:
            _fail(f"{spec.flag} is required (on the command line or in the config file)")
    return values


def _add_run(sub) -> None:
    p = sub.add_parser(
        "run", help="thermalize, then measure flow rate and collision rate",
        description="Run one simulation of the paper's model: discard t_therm, then measure "
                    "time averages over t_run, tested for drift. With --floor, a closed "
                    "pipe instead: its sedimentation from the start until every grain rests "
                    "(at most t_run). Options override the --config file, which overrides "
                    "the defaults shown.")
    p.add_argument("--config", metavar="FILE", help="TOML file with any of the keys below "
                   "(names as the options, with _ or -); unknown keys are rejected")
    add_schema_options(p, "run")
    p.add_argument("--overwrite", action="store_true",
                   help="let --record replace an existing file")
    p.add_argument("--no-space-check", action="store_true",
                   help="record even where the estimated size exceeds the free space")
    p.add_argument("--no-waves", action="store_true",
                   help="skip density-wave tracking (it needs snapshots of all grains)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a "
                   "summary (infinite values as the string \"inf\", undefined ones as null)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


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
    add_schema_options(p, "bench")
    stop = p.add_mutually_exclusive_group()
    stop.add_argument("--t-end", type=float, default=None,
                      help="simulated time to run to")
    stop.add_argument("--events", type=int, default=None,
                      help="number of collisions to run (default 5000000 if no --t-end)")
    p.add_argument("--repeat", type=int, default=3, help="runs; the median is reported "
                   "(default 3)")
    p.add_argument("--replicas", type=int, default=1,
                   help="run R systems together (seeds SEED ... SEED+R-1, their events "
                        "interleaved: grainpipe.Ensemble) and report their events/s "
                        "together and the speed-up over one system timed in the same run "
                        "(default 1)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


_OLD_POINTS = ("use stored points (and figure data) computed by another grainpipe version "
               "as they are; by default they are recomputed, so that results never silently "
               "mix two versions")


def _add_sweep(sub) -> None:
    p = sub.add_parser(
        "sweep", help="measure over a (mu, nu) grid, locally or on a Dask cluster",
        description="Run grainpipe run's measurement at every (mu, nu[, seed]) point and "
                    "write an xarray Dataset (netCDF). Each finished point is saved at once "
                    "in OUT.points/; rerunning the same command skips finished points. "
                    "Options override the --config file (same keys).")
    p.add_argument("--config", metavar="FILE", help="TOML file with any of the keys below")
    add_schema_options(p, "sweep")
    p.add_argument("--accept-old-points", action="store_true", help=_OLD_POINTS)
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_mode(p: argparse.ArgumentParser, quick: str, full: str) -> None:
    """``--quick`` (the default) or ``--full``, as ``mode``, with their help texts."""
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--quick", dest="mode", action="store_const", const="quick",
                      help=quick)
    mode.add_argument("--full", dest="mode", action="store_const", const="full", help=full)
    p.set_defaults(mode="quick")


def _add_reproduce(sub) -> None:
    p = sub.add_parser(
        "reproduce", help="reproduce the paper: Figs. 1-4, the conclusion, REPORT.md/.html",
        description="Compute the data behind the paper's figures, draw them (PNG + PDF + "
                    "netCDF each) and write DIR/REPORT.md, a table of every claim with our "
                    "measurement, and DIR/REPORT.html, the same with each figure beside its "
                    "claims. Resumable: rerun the same command after an interruption.")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    _add_mode(p, "coarse grid, moderate N (default; minutes)",
              "the paper's resolution, asymptotic N (hours; cost printed first)")
    p.add_argument("--workers", type=int, default=None,
                   help="processes for the many-point parts (default: all cores)")
    p.add_argument("--accept-old-points", action="store_true", help=_OLD_POINTS)
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _add_figure(sub) -> None:
    p = sub.add_parser("figure", help="one of the paper's figures (fig1 ... fig4)",
                       description="Compute and draw one figure (as in reproduce).")
    p.add_argument("name", choices=["fig1", "fig2", "fig3", "fig4"])
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--full", dest="mode", action="store_const", const="full",
                   default="quick", help="full mode instead of quick")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--accept-old-points", action="store_true", help=_OLD_POINTS)
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _add_atlas(sub) -> None:
    p = sub.add_parser(
        "atlas", help="beyond the paper: divergence cuts, the mu = nu transition, the "
                      "regularisation study (ATLAS.md)",
        description="Compute the asymptotic atlas: N_w, flow rate and thermalization along "
                    "three cuts towards the edges of the plane (N doubled with warm starts "
                    "until asymptotic), the Fano factor of the density field across "
                    "mu = nu at several N, and how the results move with the "
                    "regularisation of collapse. Writes figures (PNG, PDF, netCDF), "
                    "DIR/atlas.json, DIR/ATLAS.md and DIR/REPORT.html; prints its estimated "
                    "cost first (resuming: from the stored points, the parts complete there "
                    "costing nothing, the cuts' and the plane's next level from their "
                    "own wall times, their late checks from the stored ones'). "
                    "Resumable: rerun the same command after an interruption (finished "
                    "points are kept; a point in flight goes on from its last checkpoint, "
                    "saved every 10 minutes while it thermalizes, once it has, and at the "
                    "start of a measurement window 10 minutes after the last save).")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    _add_mode(p, "reduced cuts, one transition cut at N = 1e3 and 1e4, the regularisation "
                 "study at a few points (default; <= 20 minutes on 2 cores)",
              "every cut point to N = 131072, four transition cuts at N up to 1e5, the "
              "regularisation study at six points, the 19 x 19 asymptotic plane (hours; "
              "resumable)")
    p.add_argument("--part", action="append", dest="parts", metavar="PART",
                   choices=["cuts", "transition", "regularisation", "warm", "plane"],
                   help="compute only these parts (repeatable; default all): "
                        "cuts, transition, regularisation, warm, plane; the report "
                        "covers every part, the others from their stored points")
    ex = p.add_mutually_exclusive_group()
    ex.add_argument("--workers", type=int, default=None,
                    help="local processes (default: all cores)")
    ex.add_argument("--dask-local", type=int, default=None, metavar="K",
                    help="start a Dask LocalCluster with K workers")
    ex.add_argument("--scheduler", default=None, metavar="ADDR",
                    help="address of a running Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--accept-old-points", action="store_true", help=_OLD_POINTS)
    p.add_argument("--stored-only", action="store_true",
                   help="compute nothing: write the figures, atlas.json and ATLAS.md from "
                        "the points stored so far (a partial report of a long run, safe "
                        "beside it; ATLAS.md says how many points are missing), and say "
                        "what the cuts and the plane still cost")
    p.add_argument("--n-max", type=int, default=None, metavar="N",
                   help="the largest N a ladder doubles to (default: the mode's, 8000 "
                        "quick, 131072 full): the sites that ended at a smaller one, or "
                        "out of reach of it, their N_w a lower bound, double on from their "
                        "stored levels (for a cluster); the stored points serve any N_max")
    p.add_argument("--site", action="append", dest="sites", type=_site, metavar="MU,NU",
                   help="compute only the ladders at these sites (repeatable): those of "
                        "the cuts and the plane (of --part) that hold one, e.g. to take "
                        "the sites that ended at N_max on with --n-max; every other point "
                        "is read from the store, and the report covers all")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    phys = p.add_argument_group("physics beyond the paper's model, at every point "
                                "(docs/physics.md; default: the paper's)")
    phys.add_argument("--mu-law", default=None, metavar="LAW",
                      help="mu as a law of the impact speed, its E each point's mu: "
                           "mcnamara:mu,V0 or viscoelastic:mu,V1")
    phys.add_argument("--nu-law", default=None, metavar="LAW",
                      help="nu likewise: mcnamara:nu,V0 or viscoelastic:nu,V1")
    phys.add_argument("--drag", default=None, metavar="GAMMA[,U]",
                      help="linear air drag (gamma in sqrt(rho g), u in sqrt(g/rho))")
    phys.add_argument("--masses", default=None, metavar="uniform:LOW,HIGH",
                      help="unequal masses, drawn with each point's seed")


def _add_animate(sub) -> None:
    p = sub.add_parser("animate", help="animated GIF/MP4 of grains falling in the pipe",
                       description="Thermalize, then animate the pipe and its trajectories.")
    add_schema_options(p, "animate")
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
    _add_atlas(sub)
    _add_animate(sub)
    return parser


def _cmd_run(args: argparse.Namespace) -> int:
    from .experiment import run_experiment
    from .params import Params
    from .summary import dumps_json, run_summary

    values = _values(args, "run", args.config)
    params = Params(**model_kwargs(values))
    if params.floor.closed:
        return _run_closed(args, values, params)
    if values["rest_height"] is not None:
        _fail(f"--rest-height {values['rest_height']:g} applies to the closed pipe only "
              "(--floor E)")
    try:
        result = run_experiment(params, values["t_therm"], values["t_run"],
                                sample_dt=values["sample_dt"], record=values["record"],
                                t_therm_max=values["t_therm_max"],
                                overwrite=args.overwrite, waves=not args.no_waves,
                                space_check=not args.no_space_check,
                                progress=not (args.quiet or args.json))
    except KeyboardInterrupt:
        if values["record"] and os.path.exists(values["record"]):
            sys.stderr.write(f"grainpipe: interrupted; {values['record']} holds the "
                             "snapshots recorded so far (attribute complete = 0)\n")
        raise
    d = result.to_dict()
    print(dumps_json(d) if args.json else run_summary(d))
    return 0


def _run_closed(args: argparse.Namespace, values: dict, params) -> int:
    from .closed import DEFAULT_REST_HEIGHT
    from .sedimentation import Sedimentation, sedimentation_summary
    from .summary import dumps_json

    for key in ("record", "t_therm_max"):
        if values[key] is not None:
            _fail(f"--{key.replace('_', '-')} has no meaning for the closed pipe (--floor "
                  f"{params.floor.spec()}): it follows the sedimentation from the start")
    if values["t_therm"] != "auto":
        _fail(f"--t-therm {values['t_therm']} has no meaning for the closed pipe (--floor "
              f"{params.floor.spec()}): it follows the sedimentation from the start, for at "
              "most --t-run")
    rest = DEFAULT_REST_HEIGHT if values["rest_height"] is None else values["rest_height"]
    s = Sedimentation(t_max=values["t_run"], sample_dt=values["sample_dt"],
                      rest_height=rest).compute(params, progress=not (args.quiet or args.json))
    d = s.to_dict()
    if args.json:
        print(dumps_json(d))
    else:
        print(sedimentation_summary(d))
    return 0


def _cmd_recover(args: argparse.Namespace) -> int:
    from .io import recover_recording

    path = recover_recording(args.path)
    print(f"recovered {path}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .executor import dask_client
    from .sweep import SweepSpec, parse_range, run_sweep

    v = _values(args, "sweep", args.config)
    chosen = [k for k in ("workers", "scheduler", "dask_local") if v[k] is not None]
    if len(chosen) > 1:
        _fail("give only one of --workers, --scheduler, --dask-local")
    for key in ("workers", "dask_local"):
        if v[key] is not None:
            keys("sweep")[key].check(v[key])
    spec = SweepSpec(mu=parse_range(v["mu"], "mu"), nu=parse_range(v["nu"], "nu"),
                     N=None if v["asymptotic"] else v["grains"], rho=v["density"],
                     g=v["gravity"], t_run=v["t_run"], t_c=v["t_c"], tc_rule=v["tc_rule"],
                     seeds=v["seeds"], seed=v["seed"], t_therm_max=v["t_therm_max"],
                     drag=v["drag"], masses=v["masses"], mu_law=v["mu_law"],
                     nu_law=v["nu_law"])
    n = len(spec.mu) * len(spec.nu) * spec.seeds
    sys.stderr.write(f"grainpipe: sweep of {n} points -> {v['out']} (finished points are "
                     f"kept in {v['out']}.points/; rerun to resume)\n")
    try:
        with dask_client(v["scheduler"], v["dask_local"]) as client:
            ds = run_sweep(spec, v["out"], workers=v["workers"], client=client,
                           progress=not args.quiet, accept_old=args.accept_old_points)
    except KeyboardInterrupt:
        sys.stderr.write(f"grainpipe: interrupted; finished points are kept in "
                         f"{v['out']}.points/, rerun the same command to resume\n")
        raise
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


def _cmd_atlas(args: argparse.Namespace) -> int:
    from .atlas import (
        PARTS,
        atlas_mode,
        check_physics,
        estimate_cost,
        parts_with,
        pick_sites,
        point_store,
        run_atlas,
    )
    from .executor import dask_client

    for name in ("workers", "dask_local"):
        value = getattr(args, name)
        if value is not None and value < 1:
            _fail(f"--{name.replace('_', '-')} must be >= 1, got {value}")
    workers = args.workers or args.dask_local or os.cpu_count() or 1
    physics = {k: getattr(args, k) for k in ("mu_law", "nu_law", "drag", "masses")}
    check_physics(physics)  # (bad input before the estimate)
    mode = atlas_mode(args.mode, N_max=args.n_max)
    parts = tuple(args.parts or PARTS)
    sites = pick_sites(mode, args.sites, parts) if args.sites else None
    parts = parts_with(mode, parts, sites)
    if args.stored_only:
        from .atlas.run import left_outlook

        left = left_outlook(mode, point_store(args.out, mode), workers, parts, sites)
        sys.stderr.write("grainpipe: atlas: the report from the points stored so far "
                         "(computing nothing)" + (f"; what is left, {left}" if left else "")
                         + "\n")
    else:
        sys.stderr.write(estimate_cost(mode, workers, parts, store=point_store(args.out, mode),
                                       only=sites) + "\n")
    try:
        with dask_client(args.scheduler, args.dask_local) as client:
            written = run_atlas(args.out, mode, parts=parts, sites=sites,
                                workers=args.workers, client=client,
                                progress=not args.quiet,
                                log=lambda m: sys.stderr.write(f"grainpipe: {m}\n"),
                                accept_old=args.accept_old_points,
                                physics=physics, compute=not args.stored_only)
    except KeyboardInterrupt:
        sys.stderr.write(f"grainpipe: interrupted; finished points are kept in "
                         f"{args.out}/points/, rerun the same command to resume\n")
        raise
    for name, paths in written.items():
        print(f"{name}: {', '.join(paths) or '(none: no point to show yet)'}")
    return 0


def _cmd_figure(args: argparse.Namespace) -> int:
    return _cmd_reproduce(args, only=(args.name,))


def _cmd_animate(args: argparse.Namespace) -> int:
    from .animate import animate
    from .params import Params

    p = Params(**model_kwargs(_values(args, "animate")))
    path = animate(p, args.out, duration=args.duration, frames=args.frames, fps=args.fps)
    print(f"wrote {path}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from .benchmark import bench_kernel

    v = _values(args, "bench")
    events = args.events if args.events is not None or args.t_end is not None else 5_000_000
    if events is not None and events < 1:
        _fail(f"--events must be >= 1, got {events}")
    if args.t_end is not None and not args.t_end > 0:
        _fail(f"--t-end must be > 0, got {args.t_end}")
    if args.replicas < 1:
        _fail(f"--replicas must be >= 1, got {args.replicas}")
    r = bench_kernel(v["grains"], t_end=args.t_end, events=events, mu=v["mu"], nu=v["nu"],
                     seed=v["seed"], L=v["length"], g=v["gravity"], t_c=v["t_c"],
                     repeat=args.repeat, mu_law=v["mu_law"], nu_law=v["nu_law"],
                     drag=v["drag"], masses=v["masses"], replicas=args.replicas)
    if args.json:
        print(json.dumps(r))
    else:
        together = (f"  {r['replicas']} systems together: {r['speedup']:.2f}x one system "
                    f"({r['single_events_per_s']:.3e})" if r["replicas"] > 1 else "")
        print(f"N={r['grains']}  events={r['events']}  wall={r['wall_s']:.3f} s  "
              f"events/s={r['events_per_s']:.3e}{together}  (median of {r['repeat']}; "
              f"compile/cache load {r['compile_s']:.2f} s)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``grainpipe`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    commands = {"run": _cmd_run, "bench": _cmd_bench, "recover": _cmd_recover,
                "sweep": _cmd_sweep,
                "reproduce": _cmd_reproduce, "figure": _cmd_figure, "animate": _cmd_animate,
                "atlas": _cmd_atlas}
    with warnings.catch_warnings(), interruptible():
        warnings.simplefilter("always", GrainpipeWarning)
        warnings.showwarning = _show_warning
        try:
            return commands[args.command](args)
        except CollapseError as exc:
            _fail(str(exc), EXIT_COLLAPSE)
        except WriteError as exc:
            _fail(str(exc), EXIT_WRITE)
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
