"""Kernel throughput measurement (what ``grainpipe bench`` prints)."""

from __future__ import annotations

import time
from typing import Any

from . import __version__
from ._kernel import Q_LOOKAHEAD, Q_PREFETCH
from .ensemble import Ensemble
from .errors import ParameterError
from .params import Params
from .schema import by_key
from .simulation import Simulation

__all__ = ["bench_kernel", "warm_up"]


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernel; return the seconds it took."""
    t0 = time.perf_counter()
    Simulation(Params(N=3, mu=0.5, nu=0.9, seed=0)).step(10)
    return time.perf_counter() - t0


def _bench_default(key: str):
    return by_key(key).default_for("bench")


def bench_kernel(N: int = _bench_default("grains"), *, t_end: float | None = None,
                 events: int | None = None, mu: float = _bench_default("mu"),
                 nu: float = _bench_default("nu"), seed: int = _bench_default("seed"),
                 L: float = _bench_default("length"), g: float = _bench_default("gravity"),
                 t_c: float = _bench_default("t_c"), repeat: int = 1,
                 mu_law: str = "constant", nu_law: str = "constant",
                 drag: str = "0", masses: str = "equal", replicas: int = 1) -> dict[str, Any]:
    """Time the event loop of one simulation from the paper's initial condition.

    Equidistant positions, velocities uniform on ``[0, 1]``; the simulation runs to time
    ``t_end`` or for ``events`` collisions (exactly one of them). Compilation and set-up
    are excluded from the timing.

    With ``replicas = R > 1`` an :class:`~grainpipe.Ensemble` of ``R`` systems (seeds
    ``seed ... seed + R - 1``) runs, each as far as the one system would; ``events`` and
    ``events_per_s`` are then those of all of them together, and every repeat also times
    the one system alone (``single_events_per_s``), alternating with the ensemble so
    that both see the same machine load; ``speedup`` is the ratio of the two medians.

    Returns
    -------
    dict
        The parameters by their keys (:mod:`grainpipe.schema`: ``grains, mu, nu, seed,
        length, gravity, t_c, mu_law, nu_law, drag, masses``), ``events, wall_s, events_per_s``
        (medians over ``repeat`` runs), ``compile_s`` (first call of the kernel in this process),
        ``prefetch_levels`` (the kernel's prefetching for this N, 0 = off), ``lookahead``
        (whether it also prefetches a guess of the event two ahead) and the package
        ``version``.
    """
    if (t_end is None) == (events is None):
        raise ParameterError("give exactly one of t_end and events")
    if repeat < 1:
        raise ParameterError(f"repeat must be >= 1, got {repeat}")
    if not isinstance(replicas, int) or replicas < 1:
        raise ParameterError(f"replicas must be an integer >= 1, got {replicas!r}")
    compile_s = warm_up()
    params = Params(N=N, mu=mu, nu=nu, seed=seed, L=L, g=g, t_c=t_c, mu_law=mu_law,
                    nu_law=nu_law, drag=drag, masses=masses)
    Simulation(params).step(10)  # compiles the event loop of these laws (once per machine)
    ensemble = [params.replace(seed=seed + i) for i in range(replicas)]
    if replicas > 1:
        Ensemble.from_params(ensemble).step(10)  # and the interleaved loop

    def timed(sims):
        t0 = time.perf_counter()
        if t_end is not None:
            Ensemble(sims).run(t_end)
        else:
            Ensemble(sims).step(events)
        return time.perf_counter() - t0, sum(s.events for s in sims)

    walls, counts, single = [], [], []
    for _ in range(repeat):
        sims = [Simulation(p) for p in ensemble]
        wall, count = timed(sims)
        walls.append(wall)
        counts.append(count)
        sim = sims[0]
        if replicas > 1:
            w1, c1 = timed([Simulation(params)])
            single.append(c1 / w1 if w1 > 0 else float("inf"))
    order = sorted(range(repeat), key=lambda i: walls[i])
    med = order[(repeat - 1) // 2]
    wall = walls[med]
    extra = {}
    if replicas > 1:
        rates = sorted(c / w if w > 0 else float("inf") for c, w in zip(counts, walls,
                                                                          strict=True))
        one = sorted(single)[(repeat - 1) // 2]
        extra = {"single_events_per_s": one,
                 "speedup": rates[(repeat - 1) // 2] / one if one > 0 else float("nan")}
    return {
        "grains": N, "mu": params.mu, "nu": params.nu, "seed": seed, "length": L,
        "gravity": g, "t_c": t_c, "mu_law": params.mu_law.spec(),
        "nu_law": params.nu_law.spec(), "drag": params.drag.spec(),
        "masses": params.masses.label,
        "events": counts[med], "wall_s": wall,
        "events_per_s": counts[med] / wall if wall > 0 else float("inf"),
        "replicas": replicas, **extra,
        "repeat": repeat, "compile_s": compile_s,
        # the settings the simulations ran with (Simulation chooses them from N)
        "prefetch_levels": int(sim.pi[Q_PREFETCH]),
        "lookahead": bool(sim.pi[Q_LOOKAHEAD]),
        "version": __version__,
    }
