"""Restitution laws of the impact speed (grainpipe.laws, the kernel's variants)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from grainpipe import Params, Simulation
from grainpipe.errors import CollapseError, ParameterError
from grainpipe.laws import RestitutionLaw, parse_law
from lockstep import lockstep


def test_spellings_round_trip_and_name_their_parameters():
    for spec in ("constant", "mcnamara:0.5,0.01", "viscoelastic:0.8,0.1"):
        assert parse_law(spec).spec() == spec
        assert parse_law(parse_law(spec).spec()) == parse_law(spec)
    assert parse_law(None) == RestitutionLaw()
    d = parse_law("viscoelastic:0.8,0.1").describe()
    assert d["law"] == "viscoelastic" and d["E1"] == 0.8 and d["V1"] == 0.1 and d["beta"] > 0


@pytest.mark.parametrize("spec,words", [
    ("mcnamara:0.5", "mcnamara:E0,V0"), ("mcnamara:0.5,0", "must be > 0"),
    ("mcnamara:0.5,-1", "must be > 0"), ("mcnamara:1.5,0.1", "[0, 1]"),
    ("viscoelastic:1,0.1", "(0, 1)"), ("viscoelastic:0.5,x", "numbers"),
    ("hertz:1,2", "unknown law"), (3.0, "must be a string")])
def test_bad_laws_are_named(spec, words):
    with pytest.raises(ParameterError, match="mu_law") as exc:
        parse_law(spec, "mu_law")
    assert words in str(exc.value)


def test_mcnamara_law():
    law = parse_law("mcnamara:0.4,0.2")
    v = np.linspace(0.0, 0.6, 601)
    e = law(v)
    assert e[0] == 1.0 and law(0.2) == 0.4 and np.all(e[v >= 0.2] == 0.4)
    assert np.all(np.diff(e) <= 0)  # monotone, continuous at v0
    np.testing.assert_allclose(law(0.1), 1 - 0.6 * 0.5 ** 0.75, rtol=1e-15)


def test_viscoelastic_pade_reproduces_the_series_of_schwager_and_poeschel():
    law = parse_law("viscoelastic:0.7,0.3")
    assert law(0.3) == pytest.approx(0.7, rel=1e-12)  # beta is fixed by E1 at V1
    sb = law.kernel_parameter
    # eps = 1 - C1 x^2 + C2 x^4 + O(x^5) in x = sqrt(beta) v^(1/10): fit at small x
    x = np.array([1e-3, 2e-3, 4e-3])
    e = law((x / sb) ** 10)
    c1 = (1 - e) / x**2
    np.testing.assert_allclose(c1, 1.15344, atol=3e-5)  # c1 = C1 - C2 x^2 + ...
    x = 0.02
    e = float(law((x / sb) ** 10))
    assert (e - 1 + 1.15344 * x**2) / x**4 == pytest.approx(0.79826, rel=0.05)
    v = np.logspace(-12, 6, 400)
    assert np.all(np.diff(law(v)) < 0) and law(0.0) == 1.0 and law(1e12) < 0.05


def test_params_a_law_replaces_the_constant():
    p = Params(N=10, mu=None, nu=0.9, mu_law="mcnamara:0.5,0.01")
    assert p.mu == 0.5 and p.mu_law.kind == "mcnamara"
    assert Params.from_dict(p.to_dict()) == p
    with pytest.raises(ParameterError, match="disagree"):
        Params(N=10, mu=0.3, nu=0.9, mu_law="mcnamara:0.5,0.01")
    old = p.to_dict()
    del old["mu_law"], old["nu_law"]  # a dict of 0.3.0
    assert Params.from_dict(old).mu_law.kind == "constant"


@pytest.mark.parametrize("mu_law,nu_law,t_c", [
    ("mcnamara:0.3,0.5", "viscoelastic:0.8,0.3", 0.0),
    ("mcnamara:0.6,0.2", "viscoelastic:0.7,0.5", 0.02)])  # (one variant: compiled once)
def test_laws_agree_with_the_reference_collision_by_collision(mu_law, nu_law, t_c):
    p = Params(N=7, mu=None, nu=None, L=2.0, g=0.05, seed=5, positions="random",
               velocities="uniform:-1,1", mu_law=mu_law, nu_law=nu_law, t_c=t_c)
    assert lockstep(p, 2000)[1] == 2000


def test_mcnamara_below_every_speed_is_bitwise_the_constant_law():
    # v0 -> 0: every approach speed is above v0, so the law returns e0 itself
    base = Params(N=200, mu=0.5, nu=0.9, rho=100.0, seed=2)
    a = Simulation(base).record_events(20000)
    b = Simulation(base.replace(mu_law="mcnamara:0.5,1e-300")).record_events(20000)
    np.testing.assert_array_equal(a.pair, b.pair)
    np.testing.assert_array_equal(a.time, b.time)
    np.testing.assert_array_equal(a.v_upper, b.v_upper)


def test_the_paper_start_no_longer_collapses_without_the_tc_model():
    # (0.5, 0.9), N = 400, rho = 100: with the constant mu and t_c = 0 some seeds
    # collapse within a few time units; with the McNamara law none of 30 does
    failed_constant = 0
    for seed in range(1, 31):
        p = Params(N=400, mu=0.5, nu=0.9, rho=100.0, seed=seed, t_c=0.0)
        try:
            Simulation(p).run(30.0)
        except CollapseError:
            failed_constant += 1
        Simulation(p.replace(mu_law="mcnamara:0.5,0.01")).run(30.0)  # must not raise
    assert failed_constant >= 5  # 11 of 30 when written


def test_a_checkpoint_keeps_the_laws_and_continues_bitwise(tmp_path):
    p = Params(N=60, mu=None, nu=None, rho=100.0, seed=3, mu_law="mcnamara:0.4,0.02",
               nu_law="viscoelastic:0.9,0.01")
    whole = Simulation(p)
    whole.step(30000)
    half = Simulation(p)
    half.step(15000)
    path = half.save(tmp_path / "law.ckpt")
    back = Simulation.load(path)
    assert back.params == p and back.params.nu_law.kind == "viscoelastic"
    back.step(15000)
    np.testing.assert_array_equal(back.velocities, whole.velocities)
    assert back.time == whole.time


def test_cli_names_the_laws_and_rejects_bad_ones(capsys):
    from grainpipe.cli import main

    args = ["run", "--grains", "50", "--density", "100", "--nu", "0.9", "--t-therm", "5",
            "--t-run", "20", "--no-waves", "--json"]
    base = [sys.executable, "-m", "grainpipe", *args]
    # in this process (the law's kernel variant is compiled here already, not again in a
    # subprocess); the bad input below goes through the console as a user's would
    assert main([*args, "--mu-law", "mcnamara:0.5,0.01"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["mu"] == 0.5 and d["mu_law"] == "mcnamara:0.5,0.01"
    assert d["laws"]["mu"] == {"law": "mcnamara", "E0": 0.5, "V0": 0.01}
    assert d["laws"]["nu"] == {"law": "constant"}
    bad = subprocess.run([*base, "--mu-law", "mcnamara:0.5,-1"], capture_output=True,
                         text=True)
    assert bad.returncode == 2 and "must be > 0" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


def test_a_sweep_takes_a_law_whose_e_is_the_axis(tmp_path):
    from grainpipe.laws import law_at
    from grainpipe.sweep import SweepSpec, run_sweep

    assert law_at("mcnamara:mu,0.01", 0.3, "mu") == "mcnamara:0.3,0.01"
    assert law_at("constant", 0.3, "mu") == "constant"
    with pytest.raises(ParameterError, match="in a sweep the law's E is the mu axis"):
        SweepSpec(mu=(0.5,), nu=(0.9,), mu_law="mcnamara:0.5,0.01")
    with pytest.raises(ParameterError, match="must be > 0"):
        SweepSpec(mu=(0.5,), nu=(0.9,), mu_law="mcnamara:mu,-1")
    spec = SweepSpec(mu=(0.4, 0.5), nu=(0.9,), N=40, t_run=30.0,
                     mu_law="mcnamara:mu,0.01")
    assert [p["mu_law"] for p in spec.points()] == ["mcnamara:0.4,0.01", "mcnamara:0.5,0.01"]
    assert all("mu_law" not in p for p in SweepSpec(mu=(0.5,), nu=(0.9,)).points())
    ds = run_sweep(spec, tmp_path / "s.nc", workers=1, progress=False)
    assert int(ds["ok"].sum()) == 2 and ds.attrs["mu_law"] == "mcnamara:mu,0.01"
