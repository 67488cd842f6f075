"""Unequal grain masses: the collision restitutes the relative velocity by mu and the
mass-weighted centre-of-mass velocity by nu."""

import json
import subprocess
import sys

import numpy as np
import pytest

from grainpipe import Params, Simulation
from grainpipe import _kernel as K
from grainpipe.errors import ParameterError
from grainpipe.laws import Masses, parse_masses
from lockstep import lockstep


def test_spellings_and_bad_values(tmp_path):
    assert parse_masses("uniform:0.5,2").spec() == "uniform:0.5,2.0"
    assert parse_masses(None) == Masses() and parse_masses("equal").equal
    f = tmp_path / "m.npy"
    np.save(f, np.array([1.0, 2.0, 3.0]))
    assert parse_masses(str(f)).values == (1.0, 2.0, 3.0)
    for bad, words in (("uniform:0,1", "0 < LOW"), ("uniform:2,1", "LOW <= HIGH"),
                       ([1.0, -1.0], "> 0"), ("lognormal:1,2", "allowed"),
                       (str(tmp_path / "none.npy"), "cannot be read")):
        with pytest.raises(ParameterError, match="mass") as exc:
            parse_masses(bad)
        assert words in str(exc.value)
    with pytest.raises(ParameterError, match="3 masses given for N=4"):
        Params(N=4, mu=0.5, nu=0.9, masses=[1.0, 2.0, 3.0])


def test_equal_masses_are_the_paper_bitwise_and_the_mass_kernel_agrees():
    base = Params(N=60, mu=0.5, nu=0.9, rho=100.0, seed=2)
    a = Simulation(base).record_events(5000)
    for same in ("equal", "uniform:2,2", [3.0] * 60):  # equal masses: the paper's kernel
        b = Simulation(base.replace(masses=same)).record_events(5000)
        np.testing.assert_array_equal(a.time, b.time)
        np.testing.assert_array_equal(a.v_upper, b.v_upper)
    # the mass kernel itself, forced with equal masses: the same events to rounding
    sim = Simulation(base)
    sim.m = np.ones(60)
    sim._physics = K.variant(masses=True)
    sim._flight = (sim._physics, 0.0, 0.0)
    c = sim.record_events(300)
    np.testing.assert_array_equal(c.pair, a.pair[:300])
    np.testing.assert_allclose(c.time, a.time[:300], rtol=1e-10)


def test_masses_agree_with_the_reference_collision_by_collision():
    p = Params(N=8, mu=0.4, nu=0.8, L=2.0, g=0.05, seed=9, positions="random",
               velocities="uniform:-1,1", masses="uniform:0.3,3")
    sim, done = lockstep(p, 1500)
    assert sim.masses.std() > 0.3
    assert done == 1500


def test_the_mass_weighted_momentum_identity():
    p = Params(N=400, mu=0.5, nu=0.9, rho=100.0, seed=4, masses="uniform:0.2,5")
    sim = Simulation(p)
    M = sim.masses.sum()
    p0 = sim.momentum
    for t in (10.0, 200.0, 1000.0):
        sim.run(t)
        lhs = sim.momentum - p0
        rhs = -M * p.g * sim.time - sim.momentum_loss
        assert lhs == pytest.approx(rhs, rel=1e-10, abs=1e-9 * M)
    assert sim.events > 10**5


def test_a_checkpoint_keeps_the_masses(tmp_path):
    p = Params(N=50, mu=0.5, nu=0.9, rho=100.0, seed=5, masses="uniform:0.5,2")
    whole = Simulation(p)
    whole.step(20000)
    half = Simulation(p)
    half.step(10000)
    back = Simulation.load(half.save(tmp_path / "m.ckpt"))
    back.step(10000)
    np.testing.assert_array_equal(back.velocities, whole.velocities)
    np.testing.assert_array_equal(back.masses, whole.masses)


def test_cli_masses_from_a_file_and_a_bad_file(tmp_path):
    f = tmp_path / "m.npy"
    np.save(f, np.linspace(0.5, 2.0, 50))
    base = [sys.executable, "-m", "grainpipe", "run", "--grains", "50", "--density", "100",
            "--mu", "0.5", "--nu", "0.9", "--t-therm", "5", "--t-run", "20", "--no-waves",
            "--json"]
    d = json.loads(subprocess.run([*base, "--masses", str(f)], capture_output=True,
                                  text=True, check=True).stdout)
    assert d["masses"] == "given"
    bad = subprocess.run([*base, "--masses", "uniform:-1,1"], capture_output=True, text=True)
    assert bad.returncode == 2 and "0 < LOW" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
