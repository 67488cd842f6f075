"""The velocity tokens of validation/diagonal_memory.py: each token's path is a grain
trajectory relabelled at collisions, so its displacement must bring it from its first
grain's position to its current grain's, and at mu = nu it loses exactly a factor nu
at each collision whatever the other grain's velocity."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from grainpipe import Params, Simulation

_spec = importlib.util.spec_from_file_location(
    "diagonal_memory",
    Path(__file__).resolve().parents[1] / "validation" / "diagonal_memory.py")
DM = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(DM)


@pytest.mark.parametrize("nu", [0.3, 0.25])
def test_a_token_moves_from_its_first_grain_to_its_current_one(nu):
    p = Params(N=20, mu=0.3, nu=nu, rho=100.0, seed=3)
    sim = Simulation(p).run(50.0)
    t0, x0 = sim.time, sim.unwrapped_positions.copy()
    log = sim.record_events(20000)
    assert sim.time == log.time[-1]
    x1, v1 = sim.unwrapped_positions, sim.velocities
    tok, t_last, disp = np.arange(p.N), np.full(p.N, t0), np.zeros(p.N)
    out = np.zeros((1, p.N))
    DM._token_tracker()(log.time, log.pair, log.v_upper, log.v_lower, p.g, tok, t_last,
                        disp, np.array([np.inf]), out, 0)
    # the rest of each token's flight, from its last collision to now, on its grain
    on = np.empty(p.N, dtype=int)
    on[tok] = np.arange(p.N)  # token -> the grain it is on
    dt = sim.time - t_last
    disp = disp + v1[on] * dt + 0.5 * p.g * dt * dt
    assert disp.sum() == pytest.approx((x1 - x0).sum(), rel=1e-9, abs=1e-9)
    gap = (x0 + disp - x1[on] + 0.5 * p.L) % p.L - 0.5 * p.L  # wrapped: equal positions
    assert np.abs(gap).max() < 1e-9 * p.L


def test_on_the_diagonal_a_token_loses_exactly_nu_at_each_collision():
    nu = 0.3
    p = Params(N=20, mu=nu, nu=nu, rho=100.0, seed=3, t_c=0.0)
    sim = Simulation(p).run(50.0)
    log = sim.record_events(5000)
    # after a collision on pair j the upper grain carries nu times the lower one's velocity
    # (and the other way round) whatever the two were: a token's next recorded velocity
    # is nu times its last one, minus g times the flight between
    tok = np.arange(p.N)
    last_v, last_t = np.full(p.N, np.nan), np.full(p.N, np.nan)
    checked = 0
    for t, j, vu, vl in zip(log.time, log.pair, log.v_upper, log.v_lower, strict=True):
        k = (j + 1) % p.N
        a, b = tok[k], tok[j]
        for token, v in ((a, vu), (b, vl)):
            if np.isfinite(last_v[token]):
                assert v == pytest.approx(nu * last_v[token] - p.g * (t - last_t[token]),
                                          abs=1e-9)
                checked += 1
            last_v[token], last_t[token] = v, t
        tok[k], tok[j] = b, a
    assert checked > 5000
