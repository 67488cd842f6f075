"""The physics of one point of a sweep: a steady-state measurement, or the paper's
asymptotic limit in N. Module-level functions, so that process pools and Dask can run them.
"""

from __future__ import annotations

import math

from .schema import by_key
from .store import point_seed

__all__ = ["asymptotic_point", "measure_point"]


def _sweep_default(key: str):
    return by_key(key).default_for("sweep")


def measure_point(mu: float, nu: float, N: int, rho: float = _sweep_default("density"),
                  g: float = _sweep_default("gravity"), seed: int = _sweep_default("seed"),
                  t_run: float = _sweep_default("t_run"), t_c: float = _sweep_default("t_c"),
                  waves: bool = True, tc_rule: str = _sweep_default("tc_rule"),
                  t_therm_max: float | None = None, drag: str = _sweep_default("drag"),
                  masses: str = _sweep_default("masses"), mu_law: str = "constant",
                  nu_law: str = "constant") -> dict:
    """One steady-state measurement (``run_experiment`` with detected thermalization and
    the drift test); defaults are the sweep's (:mod:`grainpipe.schema`)."""
    from .experiment import run_experiment
    from .params import Params

    params = Params(N=N, mu=mu, nu=nu, rho=rho, g=g, seed=seed, t_c=t_c, tc_rule=tc_rule,
                    drag=drag, masses=masses, mu_law=mu_law, nu_law=nu_law)
    r = run_experiment(params, "auto", t_run, waves=waves, t_therm_max=t_therm_max)
    return {k: v for k, v in r.to_dict().items() if v is not None}


def asymptotic_point(mu: float, nu: float, N0: int = 500, N_max: int = 4000,
                     rho: float = _sweep_default("density"),
                     g: float = _sweep_default("gravity"), seed: int = _sweep_default("seed"),
                     t_run: float = _sweep_default("t_run"), tol: float = 0.1,
                     factor: float = 4.0, t_c: float = _sweep_default("t_c"),
                     tc_rule: str = _sweep_default("tc_rule"),
                     drag: str = _sweep_default("drag"),
                     masses: str = _sweep_default("masses"), mu_law: str = "constant",
                     nu_law: str = "constant") -> dict:
    """The paper's asymptotic limit at one (mu, nu): double N at fixed density until N_w
    and the flow rate change by less than ``tol`` (relative) and ``N >= factor N_w``,
    both measurements steady (their windows passed the drift test).

    Returns the last measurement plus ``N_used``, ``converged`` and the ``N_w`` sequence.
    """
    N = N0
    prev = None
    history = []
    while True:
        r = measure_point(mu, nu, N, rho, g, point_seed(seed, mu, nu, N), t_run, t_c,
                          tc_rule=tc_rule, drag=drag, masses=masses, mu_law=mu_law,
                          nu_law=nu_law)
        nw = r["grains_per_wave"]
        history.append(nw)
        done = False
        if prev is not None and r.get("steady") and prev.get("steady"):
            p_nw, p_q = prev["grains_per_wave"], prev["flow_rate"]
            same_q = abs(r["flow_rate"] - p_q) <= tol * abs(p_q)
            if math.isinf(nw) and math.isinf(p_nw):
                done = same_q
            elif math.isfinite(nw) and math.isfinite(p_nw):
                done = same_q and abs(nw - p_nw) <= tol * p_nw and N >= factor * nw
        if done or 2 * N > N_max:
            r.update(N_used=N, converged=done,
                     N_w_history=",".join("inf" if math.isinf(x) else f"{x:.4g}"
                                          for x in history))
            return r
        prev = r
        N *= 2
