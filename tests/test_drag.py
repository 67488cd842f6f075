"""Linear air drag: dv/dt = -g - gamma (v - u), exact and event-driven."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import brentq

from grainpipe import Params, Simulation
from grainpipe import _physics as P
from grainpipe.errors import ParameterError
from grainpipe.laws import Drag, parse_drag
from lockstep import lockstep


def test_spellings_and_bad_values():
    assert parse_drag("0.5").spec() == "0.5" and parse_drag("0.5,-2").spec() == "0.5,-2.0"
    assert parse_drag(None) == Drag() and parse_drag(0.25) == Drag(0.25)
    for bad, words in (("-1", ">= 0"), ("x", "numbers"), ("1,2,3", "GAMMA[,U]"),
                       ("nan", "finite")):
        with pytest.raises(ParameterError, match="drag") as exc:
            parse_drag(bad)
        assert words in str(exc.value)


def test_phi_functions_are_accurate_across_their_switch_points():
    for z in (0.0, 1e-12, 1e-6, 9.9e-6, 1e-5, 1e-3, 0.0999, 0.1, 0.5, 3.0, 50.0, 1e4):
        exact1 = 1.0 if z == 0 else float(-np.expm1(-z) / z)
        assert P.phi1(z) == pytest.approx(exact1, rel=2e-16 + 1e-15 * (z < 1e-5))
        # phi2 by the integral of phi1: (1 - phi1) / z, summed in long double where small
        if z == 0:
            exact2 = 0.5
        elif z < 0.1:
            exact2 = sum((-z) ** k / math.factorial(k + 2) for k in range(30))
        else:
            exact2 = (z - 1 + math.exp(-z)) / z**2
        assert P.phi2(z) == pytest.approx(exact2, rel=5e-15)


def test_a_lone_grain_reaches_the_terminal_velocity():
    # two grains at equal speed never collide: each falls alone
    g, gam, u = 0.01, 0.7, 0.3  # natural units at rho = 100, g = 0.01: 1/time, 0.01 v
    p = Params(N=2, mu=0.5, nu=0.9, rho=100.0, velocities="constant:0.5",
               drag=f"{gam},{u}")
    assert p.gamma_abs == pytest.approx(gam) and p.u_abs == pytest.approx(u * 0.01)
    sim = Simulation(p)
    c = p.u_abs - g / p.gamma_abs
    for t in (0.5, 3.0, 80.0):
        sim.run(t)
        want = c + (0.5 - c) * math.exp(-p.gamma_abs * t)
        np.testing.assert_allclose(sim.velocities, want, rtol=1e-13)
        x_want = c * t + (0.5 - c) * (-math.expm1(-p.gamma_abs * t)) / p.gamma_abs
        np.testing.assert_allclose(sim.unwrapped_positions - [0.0, 0.01], x_want,
                                   rtol=1e-12, atol=1e-12)
    assert sim.events == 0
    np.testing.assert_allclose(sim.velocities, c, rtol=1e-12)  # 56 decay times


def test_collision_times_agree_with_a_root_finder():
    rng = np.random.default_rng(4)
    checked = 0
    for _ in range(3000):
        gap = 10 ** rng.uniform(-8, 1)
        w = -(10 ** rng.uniform(-6, 1))
        gam = 10 ** rng.uniform(-9, 2)
        t = P.drag_meeting_time(0.0, gap, w, gam)
        if gap + w / gam >= 0:  # the gap's asymptote: never closes
            assert t == math.inf
            continue
        if gap + w / gam > -1e-9 * gap:  # a root near infinity: badly conditioned
            continue
        def f(s, gap=gap, w=w, gam=gam):
            return gap + w * (-math.expm1(-gam * s)) / gam

        hi = gap / -w
        while f(hi) > 0:
            hi *= 2
        root = brentq(f, 0.0, hi, xtol=1e-300, rtol=4 * np.finfo(float).eps, maxiter=500)
        assert t == pytest.approx(root, rel=1e-12)
        checked += 1
    assert checked > 1500


def test_gamma_to_zero_is_continuous_and_zero_is_the_paper_bitwise():
    base = Params(N=50, mu=0.6, nu=0.9, rho=100.0, seed=3)
    a = Simulation(base).record_events(3000)
    same = Simulation(base.replace(drag="0")).record_events(3000)
    np.testing.assert_array_equal(a.time, same.time)
    np.testing.assert_array_equal(a.v_upper, same.v_upper)
    tiny = Simulation(base.replace(drag="1e-10")).record_events(300)  # the drag kernel
    np.testing.assert_array_equal(a.pair[:300], tiny.pair)
    np.testing.assert_allclose(tiny.time, a.time[:300], rtol=1e-8)


@pytest.mark.parametrize("drag,mu_law", [("0.05,0.2", "constant"), ("0.1,-1", "constant")])
def test_drag_agrees_with_the_reference_collision_by_collision(drag, mu_law):
    p = Params(N=7, mu=None if mu_law != "constant" else 0.4, nu=0.8, L=2.0, g=0.05,
               seed=7, positions="random", velocities="uniform:-1,1", drag=drag,
               mu_law=mu_law)
    sim, _ = lockstep(p, 1500, time_rel=1e-11)
    assert sim.events >= 500


def test_running_momentum_sums_follow_the_drag():
    p = Params(N=300, mu=0.5, nu=0.9, rho=100.0, seed=1, drag="0.8,0.5")
    sim = Simulation(p)
    for t in (5.0, 50.0, 200.0):
        sim.run(t)
        s = sim.sample(0.1, 3)
        v = sim.velocities
        assert s.momentum[-1] == pytest.approx(v.sum(), rel=1e-9, abs=1e-9)
        assert s.sum_v2[-1] == pytest.approx((v * v).sum(), rel=1e-9)


def test_cli_names_the_drag_and_rejects_a_negative_one():
    base = [sys.executable, "-m", "grainpipe", "run", "--grains", "50", "--density", "100",
            "--mu", "0.5", "--nu", "0.9", "--t-therm", "5", "--t-run", "20", "--no-waves",
            "--json"]
    d = json.loads(subprocess.run([*base, "--drag", "0.5,0.1"], capture_output=True,
                                  text=True, check=True).stdout)
    assert d["drag"] == "0.5,0.1" and d["laws"]["drag"] == {"gamma": 0.5, "u": 0.1}
    bad = subprocess.run([*base, "--drag", "-0.5"], capture_output=True, text=True)
    assert bad.returncode == 2 and ">= 0" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


def test_a_config_file_takes_the_drag_as_a_number_or_a_string(tmp_path):
    from grainpipe.config import load_config, model_kwargs, resolve

    f = tmp_path / "run.toml"
    f.write_text('mu_law = "mcnamara:0.5,0.01"\nnu = 0.9\ndrag = 0.25\n')
    p = Params(**model_kwargs(resolve("run", load_config(f, "run"), {})))
    assert p.drag == Drag(0.25) and p.mu == 0.5 and p.mu_law.kind == "mcnamara"
    f.write_text('mu = 0.5\nnu = 0.9\ndrag = "0.25,-1"\n')
    assert Params(**model_kwargs(resolve("run", load_config(f, "run"), {}))).drag.u == -1.0


def test_a_sweep_takes_drag_and_masses_and_a_default_sweep_keeps_its_points(tmp_path):
    from grainpipe.sweep import SweepSpec, run_sweep

    assert all("drag" not in p and "masses" not in p
               for p in SweepSpec(mu=(0.5,), nu=(0.9,)).points())  # store keys as before
    spec = SweepSpec(mu=(0.5,), nu=(0.9,), N=40, t_run=30.0, drag="0.05",
                     masses="uniform:0.5,2")
    assert spec.points()[0]["drag"] == "0.05" and spec.points()[0]["masses"] == \
        "uniform:0.5,2.0"
    # each option run on its own (the kernel variant with both is compiled, bounds-checked
    # and run in tests/test_bounds.py; here it would cost 15 s of compiling for plumbing)
    for opts, other in (({"drag": "0.05"}, "masses"), ({"masses": "uniform:0.5,2"}, "drag")):
        one = SweepSpec(mu=(0.5,), nu=(0.9,), N=40, t_run=30.0, **opts)
        ds = run_sweep(one, tmp_path / f"{other}.nc", workers=1, progress=False)
        assert all(ds.attrs[k] == one.points()[0][k] for k in opts)
        assert ds.attrs[other] == getattr(SweepSpec(mu=(0.5,), nu=(0.9,)), other)
        assert int(ds["ok"].sum()) == 1
    with pytest.raises(ParameterError, match="sweep takes masses"):
        SweepSpec(mu=(0.5,), nu=(0.9,), masses=[1.0, 2.0])
