"""The atlas: its judgements on synthetic data, and every part run on tiny inputs (the data,
not the pixels)."""

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from grainpipe.atlas import AtlasMode, run_atlas
from grainpipe.atlas import analysis as A
from grainpipe.atlas import ladder as atlas_ladder
from grainpipe.atlas import late as atlas_late
from grainpipe.atlas import levels as atlas_levels
from grainpipe.atlas import outlook as atlas_outlook
from grainpipe.atlas import run as atlas_run
from grainpipe.errors import ParameterError
from grainpipe.store import point_seed

TINY = AtlasMode(
    "tiny", cuts={"nu_to_1": (0.3, (0.85, 0.9, 0.95)), "mu_to_0": (0.85, (0.3, 0.2)),
                  "mu_to_0_slow": (0.5, (0.3, 0.2))},
    N0=100, N_max=200, t_run=60.0, t_therm_max=600.0, transition_mus=(0.5,),
    transition_half=0.1, transition_step=0.05, transition_N=(100,), transition_refine=1,
    transition_t_run=60.0, transition_t_therm_max=500.0,
    regularisation_points=((0.3, 0.85),), regularisation_N=100,
    regularisation_t_c=(1e-10, 1e-6), regularisation_t_run=60.0, map_grid=(0.3, 0.7),
    map_N=100, map_t_c=(1e-10, 1e-6), warm_check=(("nu_to_1", 0.9),),
    plane_grid=(0.3, 0.6), plane_N0=100, diagonal_seeds=2, late_check=(400.0, 100.0))


def _patch(monkeypatch, name: str, value) -> None:
    """``name`` (``run_points``, ``atlas_point``) replaced by ``value`` in every atlas
    module that computes points with it."""
    for module in (atlas_levels, atlas_late, atlas_ladder, atlas_run):
        if hasattr(module, name):
            monkeypatch.setattr(module, name, value)


# ---------------------------------------------------------------------------- judgements
def test_same_within_errors():
    assert A.same_within_errors(10.0, 1.0, 12.0, 1.0)
    assert not A.same_within_errors(10.0, 1.0, 13.0, 1.0)
    assert A.same_within_errors(math.inf, math.nan, math.inf, math.nan)
    assert not A.same_within_errors(10.0, math.nan, 10.0, 1.0)


def _r(N, nw, q=5.0, steady=True, e=0.01):
    return {"grains": N, "grains_per_wave": nw, "grains_per_wave_err": e * nw,
            "flow_rate": q, "flow_rate_err": e * q, "steady": steady}


def _entry(p, F, nw=10.0):
    """A fake executor entry of an atlas point ``p``: steady, flow rate ``F``, N_w ``nw``."""
    return {"point": p, "ok": True, "result": {
        "grains": p["N"], "steady": True, "grains_per_wave": nw,
        "grains_per_wave_err": 0.01 * nw, "flow_rate": F, "flow_rate_err": 0.05,
        "t_c": 1e-9, "t_therm": 50.0}}


def test_the_asymptotic_rule():
    assert A.asymptotic(_r(500, 40.0), _r(1000, 40.5)) == (True, "")
    ok, why = A.asymptotic(_r(500, 40.0), _r(1000, 60.0))
    assert not ok and "N_w changed" in why
    ok, why = A.asymptotic(_r(500, 150.0), _r(1000, 150.0))
    assert not ok and "10 N_w" in why
    ok, why = A.asymptotic(_r(500, 40.0, steady=False), _r(1000, 40.0))
    assert not ok and "steady" in why
    ok, why = A.asymptotic(_r(500, 40.0, q=5.0), _r(1000, 40.0, q=6.0))
    assert not ok and "flow rate" in why
    assert A.asymptotic(None, _r(1000, 40.0))[0] is False
    # an ensemble whose starts are in two states (one in free fall) is no reference
    mixed = dict(_r(16000, 400.0, q=54.8, e=0.23), seed_flow_rates=[36.6, 39.9, 91.5, 51.1])
    lattice = dict(_r(32000, 466.0, q=39.7, e=0.03), seed_flow_rates=[40.8, 39.8, 41.7, 36.7])
    assert A.asymptotic(mixed, lattice) == (True, "")  # (its error lets the means agree)
    ok, why = A.asymptotic(mixed, lattice, rho=100.0, g=0.01)
    assert not ok and "starts at N / 2 are in different states" in why
    ok, why = A.asymptotic(lattice, mixed | {"grains": 64000,
                                             "seed_flow_rates": [50.0, 55.0, 180.0, 60.0]},
                           rho=100.0, g=0.01)
    assert not ok and "starts at N are in" in why
    falling = dict(mixed, seed_flow_rates=[91.5, 90.0, 89.9, 92.0])  # all one shock
    assert not A.mixed_states(falling, 100.0, 0.01)
    assert not A.mixed_states(_r(16000, 400.0, q=91.5), 100.0, 0.01)  # one start


def test_a_ladder_ends_where_n_max_cannot_hold_ten_waves():
    # (0.95, 0.95)'s diagonal ensembles: N_w 48784, 44660, 40248 at 4000-16000 (rate 0.90)
    ladder = [_r(4000, 48784.0), _r(8000, 44660.0), _r(16000, 40248.0)]
    far = A.out_of_reach(ladder, 131072)
    assert far["N_last"] == 128000 and far["rate"] == pytest.approx(0.9012, abs=1e-4)
    assert far["projected"] == pytest.approx(40248.0 * 0.9012 ** 3, rel=1e-3)
    assert A.out_of_reach([_r(1000, 1e6), *ladder], 131072) == far  # the last three
    # reachable: falling fast enough, N_w below N_max / 10 at one of the three (as (0.2,
    # 0.5): 594, 3.5e5 at 4000 and 8000, then 401 at 16000, asymptotic at 32000), a larger
    # N_max; not judged: fewer than three levels, N_w not finite, no doubling left
    assert A.out_of_reach([*ladder[:2], _r(16000, 1500.0)], 131072) is None
    assert A.out_of_reach([_r(2000, 1464.0), _r(4000, 594.0), _r(8000, 345946.0)],
                          131072) is None
    assert A.out_of_reach([_r(4000, 48784.0), _r(8000, 12000.0), _r(16000, 40248.0)],
                          131072) is None
    assert A.out_of_reach(ladder, 1_100_000) is None
    assert A.out_of_reach(ladder[1:], 131072) is None
    assert A.out_of_reach([_r(4000, math.inf), *ladder[1:]], 131072) is None
    assert A.out_of_reach([dict(r, grains=8 * r["grains"]) for r in ladder], 131072) is None
    # a growing N_w counts as constant: 16000 * 8 < 10 * 20000
    grows = [_r(4000, 15000.0), _r(8000, 14000.0), _r(16000, 20000.0)]
    assert A.out_of_reach(grows, 131072)["rate"] == 1.0
    # at the edge: 16000 * 8 = 128000 holds 10 N_w = 128000 exactly
    assert A.out_of_reach([_r(4000, 14000.0), _r(8000, 12800.0), _r(16000, 12800.0)],
                          131072) is None


def test_a_ladder_out_of_reach_of_n_max_ends_as_a_lower_bound(tmp_path, monkeypatch):

    Ns = []
    nw_of = {(0.95, 0.95): lambda N: 45000.0, (0.3, 0.95): lambda N: 8.0e6 / N}

    def fake_run_points(func, points, store, compute=True, **kw):
        Ns.extend((p["mu"], p["N"], compute) for p in points)
        return [{"point": p, "ok": False, "missing": True}
                if not compute and (p["mu"], p["N"]) != (0.95, 8000) else
                {"point": p, "ok": True, "result": {
            "grains": p["N"], "steady": True, "grains_per_wave": nw_of[(p["mu"], p["nu"])](
                p["N"]), "grains_per_wave_err": 10.0, "flow_rate": 9.4,
            "flow_rate_err": 0.01, "t_c": 1e-9, "t_therm": 50.0}} for p in points]

    _patch(monkeypatch, "run_points", fake_run_points)
    res = atlas_ladder.run_asymptotic(list(nw_of), tmp_path, N0=1000, N_max=16000, t_run=10.0,
                                   t_therm_max=500.0, target_rel_err=None, warm=False)
    stuck = res[(0.95, 0.95)]
    # out of reach at 4000: its next level only from the store (8000 is stored, 16000 not)
    assert [r["grains"] for r in stuck["levels"]] == [1000, 2000, 4000, 8000]
    assert [c for mu, N, c in Ns if mu == 0.95] == [True, True, True, False, False]
    assert not stuck["converged"] and stuck["pending_N"] is None
    assert stuck["reason"] == (
        "N_max = 16000 out of reach: 10 N_w above it at N = 2000, 4000, 8000 (N_w 4.5e+04, "
        "4.5e+04, 4.5e+04), and above N = 16000 there with N_w falling at its last "
        "doubling's rate (1.00) to 4.5e+04")
    # N_w falling as 1 / N (8000 at N = 1000, ... 500 at 16000, which holds 10 N_w)
    falling = res[(0.3, 0.95)]
    assert [r["grains"] for r in falling["levels"]] == [1000, 2000, 4000, 8000, 16000]


def test_power_law_fit_recovers_a_known_exponent():
    rng = np.random.default_rng(3)
    x = np.array([0.15, 0.1, 0.05, 0.03, 0.02, 0.01])
    y = 7.0 * x ** -0.7
    err = 0.02 * y
    fits = [A.fit_power_law(x, y * (1 + 0.02 * rng.standard_normal(x.size)), err)
            for _ in range(200)]
    a = np.array([f["exponent"] for f in fits])
    assert a.mean() == pytest.approx(0.7, abs=0.01)
    # the reported error is the scatter of the exponent over repetitions
    assert np.median([f["exponent_err"] for f in fits]) == pytest.approx(a.std(), rel=0.35)
    assert fits[0]["range"] == [0.01, 0.15] and fits[0]["points"] == 6
    assert fits[0]["holds"]
    assert A.fit_power_law([1, 2], [1, 2]) is None
    # a power law over part of the cut only: the widest range it describes is reported
    y_break = np.where(x < 0.025, y[2] * (x / 0.05) ** 0.5, y)  # turns over at small x
    f = A.fit_power_law(x, y_break, err)
    assert f["holds"] and f["range"] == [0.03, 0.15] and f["exponent"] == pytest.approx(0.7)
    f = A.fit_power_law(x, np.array([40, 120, 250, 110, 300, 90.0]), err)
    assert not f["holds"]  # no contiguous range of 3 follows one power law


def test_a_cut_is_fitted_over_the_points_that_do_not_depend_on_the_regularisation():
    x = [0.01, 0.02, 0.05, 0.1, 0.2]
    pts = [{"converged": True, "grains_per_wave": 3.0 * xi ** -0.6,
            "grains_per_wave_err": 0.01 * 3.0 * xi ** -0.6,
            "regularisation": {"depends": False}} for xi in x]
    pts[0] |= {"grains_per_wave": 1e4, "regularisation": {"depends": True}}  # an outlier
    pts[4] |= {"converged": False}
    fit = A.cut_fit(x, pts, "N_w ~ (1 - nu)^-a")
    assert fit["exponent"] == pytest.approx(0.6, abs=1e-9) and fit["holds"]
    assert fit["range"] == [0.02, 0.1] and fit["excluded_depending"] == 1
    for p in pts:
        p["regularisation"] = {"depends": True}
    none = A.cut_fit(x, pts, "N_w ~ mu^-a")
    assert math.isnan(none["exponent"]) and none["excluded_depending"] == 4
    assert "regularisation" in none["reason"]


def test_a_sudden_transition_and_a_continuous_one():
    nu = np.round(np.arange(0.35, 0.651, 0.025), 3)
    step = np.where(nu > 0.5, 60.0, 0.3)  # a gas below, clusters above: one jump
    t = A.transition(nu, step)
    assert t["kind"] == "sudden" and t["bracket"] == [0.5, 0.525]
    assert 0.5 < t["nu_c"] < 0.525 and t["nu_c_err"] == pytest.approx(0.0125)
    assert 0.5 < t["nu_c_F10"] < 0.525 and t["jump_decades"] > 2
    assert t["level_F"] == pytest.approx((60 * 0.3) ** 0.5)
    ramp = 0.3 * 10 ** ((nu - 0.35) / 0.3 * 2.5)  # the same rise, spread over the cut
    t = A.transition(nu, ramp)
    assert t["kind"] == "continuous" and t["jump_decades"] < 1
    assert t["nu_c"] == pytest.approx(0.5)  # half-way up the ramp, in log F
    assert abs(t["nu_c_F2"] - t["nu_c"]) > 0.04  # the location moves with a threshold here
    flat = A.transition(nu, np.full(nu.size, 0.3))
    assert flat["kind"] == "undecided" and math.isnan(flat["nu_c"])
    noisy = A.transition(nu, 0.3 + 0.2 * (np.arange(nu.size) % 2))  # a gas's scatter
    assert noisy["kind"] == "undecided"
    gap = A.transition(nu[[0, -1]], step[[0, -1]], step=0.025)  # the scan's middle missing
    assert gap["kind"] == "undecided" and "wider than the scan's step" in gap["reason"]
    assert A.transition(nu, step, step=0.025)["kind"] == "sudden"
    assert A.refine_between(nu, step) == pytest.approx(0.5125)


def test_a_jump_below_the_cut_s_half_way_level_is_still_the_transition():
    # mu = 0.15, N = 1e5 (the full atlas): the flocculent side still coarsens and its F
    # grows with nu, so the half-way level of the whole cut (F ~ 33) lies above the jump
    # from the gas (0.95 -> 25 across a step of 0.003); the jump is the transition
    nu = [0.125, 0.15, 0.153125, 0.154688, 0.15625, 0.1625, 0.175, 0.2]
    f = [2.36, 0.948, 25.2, 43.6, 58.4, 152.0, 258.0, 1148.0]
    t = A.transition(nu, f)
    assert t["kind"] == "sudden" and t["bracket"] == [0.15, 0.153125]
    assert t["jump_decades"] == pytest.approx(math.log10(25.2 / 0.948))
    assert t["level_F"] == pytest.approx((25.2 * 0.948) ** 0.5)
    assert 0.15 < t["nu_c"] < 0.153125
    assert A.refine_between(nu, f) == pytest.approx(0.151562)


def test_the_flocculent_side_s_approach_to_the_diagonal():
    mu = 0.5
    nu = np.array([0.45, 0.475, 0.5, 0.5016, 0.5125, 0.55, 0.575, 0.6, 0.625, 0.65])
    d = nu - mu
    ad = np.where(d == 0, 1.0, np.abs(d))
    f = np.where(d > 0, 3.0 * ad ** -1.5, 0.4)  # a divergence of exponent 1.5
    err = 0.02 * f
    steady = d < 0.04  # below and at the diagonal steady, ...
    steady[nu >= 0.55] = True  # ... the two nearest above not (their F a transient)
    steady[(nu > 0.5) & (nu < 0.55)] = False
    f_unsteady = f.copy()
    f_unsteady[~steady] = 1e4  # anything: they are left out
    tt = 500.0 / ad
    a = A.above_diagonal(mu, nu, f_unsteady, list(err), list(steady), list(tt))
    assert a["steady_above"] == 5 and a["unsteady_above"] == 2
    assert a["nearest_steady"] == pytest.approx(0.05)
    fit = a["fano_fit"]
    assert fit["exponent"] == pytest.approx(1.5) and fit["holds"] and fit["points"] == 5
    assert fit["range"] == pytest.approx([0.05, 0.15])
    assert a["t_therm_fit"]["exponent"] == pytest.approx(1.0)
    # a flocculent side that fades out towards the diagonal has a < 0
    fade = np.where(d > 0, 40.0 * ad ** 0.5, 0.4)
    a = A.above_diagonal(mu, nu, fade, [0.02 * v for v in fade], [True] * nu.size)
    assert a["fano_fit"]["exponent"] == pytest.approx(-0.5) and a["t_therm_fit"] is None
    # unsteady errors (None) and too few steady points: no fit
    a = A.above_diagonal(mu, nu[:5], f[:5], [None] * 5, [True] * 5)
    assert a["steady_above"] == 2 and a["fano_fit"] is None


def test_the_transition_in_plain_words():
    from grainpipe.atlas.output import _transition_words

    at = {"mu": 0.3, "N": 1000, "kind": "sudden", "bracket": [0.3, 0.3016], "nu_c": 0.301,
          "nu_c_err": 0.0008}
    off = {"mu": 0.5, "N": 1000, "kind": "sudden", "bracket": [0.55, 0.575], "nu_c": 0.56,
           "nu_c_err": 0.0125}
    ramp = {"mu": 0.7, "N": 1000, "kind": "continuous", "bracket": [0.7, 0.75]}
    text = _transition_words([at, off, ramp, {"mu": 0.15, "N": 1000, "kind": "undecided"}])
    assert "of the 4 cuts and sizes (mu, N), 2 change suddenly, 1 of them with nu = mu" in text
    assert "(at most 0.0016 wide); 1 change continuously; 1 are undecided" in text
    assert "Sudden away from nu = mu: mu = 0.5, N = 1000" in text


def test_a_cut_point_says_which_regularisation_failed_or_is_missing():
    from grainpipe.atlas.output import _regularisation_cell

    reg = {"N": 2000, "depends": True, "t_c": [1e-10, 1e-6, 1e-6],
           "tc_rule": ["elastic", "elastic", "mu"], "flow_rate": [math.nan, 8.7, math.nan],
           "grains_per_wave": [math.nan, 86.0, math.nan],
           "error": ["CollapseError: inelastic collapse at t=22914.9", None,
                     "not computed yet"]}
    assert _regularisation_cell(reg) == (
        "**depends** (N = 2000): 1e-10 elastic: failed (CollapseError); 1e-06 elastic: "
        "8.7, 86; 1e-06 mu: not computed yet")
    # a point none of whose other regularisations is measured is not called independent
    none = {**reg, "depends": False, "error": ["not computed yet"] * 3}
    assert _regularisation_cell(none).startswith("unmeasured (N = 2000): 1e-10 elastic: not")
    some = {**reg, "depends": False}
    assert _regularisation_cell(some).startswith("independent so far (N = 2000): ")
    every = {**reg, "depends": False, "error": [None] * 3, "flow_rate": [8.5, 8.7, 8.6]}
    assert _regularisation_cell(every).startswith("independent (N = 2000): 1e-10 elastic: 8.5")


def test_the_transition_needs_no_fixed_level_of_f():
    # the two cuts measured at N = 1e5 (docs/atlas.md): the gas has F above 1 at mu =
    # 0.15 and crosses 1 well below the diagonal at mu = 0.3; the jump is at nu = mu
    nu = np.round(np.arange(0.0, 0.301, 0.025), 3)
    f15 = [1.97, 2.05, 2.14, 2.25, 2.39, 2.57, 0.95, 580, 1148, 600, 254, 700, 900]
    t = A.transition(nu, f15)
    assert t["kind"] == "sudden" and t["bracket"] == [0.15, 0.175]
    assert math.isnan(t["nu_c_F1"])  # a threshold at F = 1 would find no crossing
    assert A.refine_between(nu, f15) == pytest.approx(0.1625)
    nu = np.round(np.arange(0.15, 0.351, 0.025), 3)
    f30 = [0.678, 0.711, 0.784, 1.01, 1.06, 1.47, 0.645, 737, 322]
    t = A.transition(nu, f30)
    assert t["kind"] == "sudden" and t["bracket"] == [0.3, 0.325]
    assert t["nu_c_F1"] < 0.225  # ... and F = 1 would put it far below the jump
    assert 0.3 < t["nu_c_F10"] < 0.325


def test_where_the_flow_turns_cold():
    from grainpipe.density import COLD_FLOCCULENT, cold_regime

    nu = np.round(np.arange(0.35, 0.651, 0.025), 3)
    cold = np.where(nu > 0.5, 0.001, 0.6)  # hot gas below, a cold flow above
    c = A.cold_crossing(nu, cold)
    assert 0.5 < c["nu_c_cold"] < 0.525 and c["nu_c_cold_err"] == pytest.approx(0.0125)
    assert c["level_cold"] == pytest.approx((0.6 * 0.001) ** 0.5)
    assert c["cold_jump_decades"] == pytest.approx(np.log10(600))
    geo = A.cold_crossing([0.0, 1.0], [COLD_FLOCCULENT * 4, COLD_FLOCCULENT / 4],
                          level=COLD_FLOCCULENT)
    assert geo["nu_c_cold"] == pytest.approx(0.5)  # a fixed level, interpolated in log
    assert math.isnan(A.cold_crossing(nu, np.full(nu.size, 0.6))["nu_c_cold"])  # never
    assert math.isnan(A.cold_crossing(nu, 0.6 - 0.3 * (nu > 0.5))["nu_c_cold"])  # < decade
    starts_cold = A.cold_crossing(nu, np.where(nu > 0.5, 0.6, 0.001))
    assert math.isnan(starts_cold["nu_c_cold"])
    assert cold_regime(0.151) == "flocculent" and cold_regime(0.241) == "gaseous"
    assert cold_regime(math.nan) == "unknown"


def test_dependence_on_the_regularisation():
    assert A.depends_on_regularisation([(50.0, 0.5), (40.0, 0.5)])
    assert not A.depends_on_regularisation([(50.0, 0.5), (50.5, 0.5)])
    assert not A.depends_on_regularisation([(50.0, 5.0), (40.0, 5.0)])  # within errors


# ---------------------------------------------------------------------------- the parts
@pytest.fixture(scope="module")
def atlas(tmp_path_factory, worker_id):
    """The tiny atlas, computed once per test session (the xdist workers share it under a
    lock) and copied for each module that uses it, since tests rewrite its outputs."""
    import fcntl
    import shutil

    base = tmp_path_factory.getbasetemp()
    shared = (base.parent if worker_id != "master" else base) / "atlas_tiny"
    with open(shared.with_name("atlas_tiny.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (shared / "written.json").exists():
            work = shared.with_name("atlas_tiny.work")
            shutil.rmtree(work, ignore_errors=True)
            written = run_atlas(work, TINY, workers=1, log=lambda m: None)
            rel = {k: [str(Path(p).relative_to(work)) for p in v] for k, v in written.items()}
            (work / "written.json").write_text(json.dumps(rel))
            work.rename(shared)
    out = tmp_path_factory.mktemp("atlas")
    shutil.copytree(shared, out, dirs_exist_ok=True)
    rel = json.loads((out / "written.json").read_text())
    (out / "written.json").unlink()
    return out, {k: [str(out / p) for p in v] for k, v in rel.items()}


def test_atlas_json_has_the_fixed_schema(atlas):
    out, _ = atlas
    d = json.loads((out / "atlas.json").read_text())
    assert [c["name"] for c in d["cuts"]] == ["nu_to_1", "mu_to_0", "mu_to_0_slow"]
    assert d["cuts"][0]["mu"] == 0.3 and d["cuts"][1]["nu"] == 0.85
    assert d["cuts"][2]["nu"] == 0.5
    warm_sites = {(p["mu"], p["nu"]) for c in d["cuts"] if c["name"] in TINY.warm_cuts
                  for p in c["points"]}  # a point shared with a warm cut is warm
    for c in d["cuts"]:
        assert {"law", "exponent", "exponent_err", "range"} <= set(c["fit"])
        for p in c["points"]:
            assert {"mu", "nu", "N", "converged", "grains_per_wave",
                    "grains_per_wave_err", "flow_rate", "flow_rate_err",
                    "t_therm"} <= set(p)
            assert p["N"] in (100, 200) and isinstance(p["converged"], bool)
            reg = p["regularisation"]  # every cut point with the other regularisations
            assert reg["t_c"] == [1e-10, 1e-06, 1e-06] and reg["tc_rule"][-1] == "mu"
            assert isinstance(reg["depends"], bool) and len(reg["flow_rate"]) == 3
            assert p["levels"][0]["start"] == "cold"
            if len(p["levels"]) > 1:  # doublings start warm on the cuts that ask for it
                warm = p["levels"][1]["start"].startswith("warm")
                assert warm == ((p["mu"], p["nu"]) in warm_sites), (c["name"], p["levels"])
    for t in d["transition"]:
        assert {"mu", "nu_c", "nu_c_err", "kind", "order_parameter", "N"} <= set(t)
        assert t["kind"] in ("sudden", "continuous", "undecided")
        assert t["order_parameter"] == "fano"
        curve = next(c for c in d["transition_curves"] if (c["mu"], c["N"]) == (t["mu"],
                                                                               t["N"]))
        above = [s for v, s in zip(curve["nu"], curve["steady"], strict=True) if v > t["mu"]]
        assert t["above"]["steady_above"] == sum(above)
        assert t["above"]["unsteady_above"] == len(above) - sum(above)
    assert len(d["regularisation"]) == 3
    for r in d["regularisation"]:
        assert {"mu", "nu", "N", "t_c", "tc_rule", "flow_rate", "flow_rate_err",
                "collision_rate", "mu_law", "drag"} <= set(r)
        assert r["error"] is None and math.isfinite(r["flow_rate"])
    assert {r["tc_rule"] for r in d["regularisation"]} == {"elastic", "mu"}
    assert {r["mu_law"] for r in d["regularisation"]} == {"constant"}
    assert d["physics"] == {}
    assert len(d["regularisation_map"]) == 4
    (w,) = d["warm_starts"]
    assert w["warm"]["start"].startswith("warm") and w["cold"]["start"] == "cold"
    assert {(p["mu"], p["nu"]) for p in d["plane"]} == {(0.3, 0.3), (0.3, 0.6), (0.6, 0.3),
                                                         (0.6, 0.6)}
    for p in d["plane"]:  # cold starts at every N of the plane
        assert {"N", "converged", "grains_per_wave"} <= set(p)
        assert all(lv["start"] == "cold" for lv in p["levels"])
        # the diagonal's points from two starts each, the others from one
        assert len(p.get("seeds", [0])) == (2 if p["mu"] == p["nu"] else 1)
        # the free-fall ratio -<v> / sqrt(g L / 2) of each level, from its flow rate -rho<v>
        for lv in p["levels"]:
            R = lv["flow_rate"] / 100.0 / math.sqrt(0.01 * lv["N"] / 100.0 / 2)
            assert lv["free_fall_ratio"] == pytest.approx(R, rel=1e-12)
        assert p["free_fall_ratio"] == p["levels"][-1]["free_fall_ratio"]
        assert p["free_fall"] is (len(p["levels"]) >= 2 and all(
            lv["free_fall_ratio"] >= 0.9 for lv in p["levels"][-2:]))
    diag = next(p for p in d["plane"] if p["mu"] == p["nu"] == 0.3)
    assert len(set(diag["seeds"])) == 2 and diag["seed_spread"] >= 0
    for p in [q for c in d["cuts"] for q in c["points"]]:  # the cuts are checked too
        assert p["late"]["t_end"] == 400.0
    for p in d["plane"]:  # every site's first value checked against its run's late part
        late = p["late"]
        assert late["t_end"] == 400.0 and math.isfinite(late["late"])
        assert late["t_min"] == (200.0 if late["lasts"] is False else 0.0)
        if late["lasts"] is False:
            assert all(lv["t_therm"] >= 200.0 for lv in p["levels"])


def test_atlas_writes_its_figures_data_and_report(atlas):
    out, written = atlas
    assert set(written) == {"figures", "data", "json", "report"}
    for name in ("atlas_cuts", "atlas_transition", "atlas_regularisation", "atlas_plane"):
        assert (out / f"{name}.png").stat().st_size > 1000
        assert (out / f"{name}.pdf").exists()
    import xarray as xr

    with xr.open_dataset(out / "atlas_cuts.nc") as ds:
        assert ds.sizes["point"] == 7 and set(ds["cut"].values) == {
            "nu_to_1", "mu_to_0", "mu_to_0_slow"}
    with xr.open_dataset(out / "atlas_plane.nc") as ds:
        assert ds.sizes["point"] == 4 and "free_fall_ratio" in ds
    # every level of every plane site, and the figure of those that ended
    plane = json.loads((out / "atlas.json").read_text())["plane"]
    ended = [p for p in plane if not p["converged"] and p["pending_N"] is None]
    assert ended and any(len(p["levels"]) > 1 for p in ended)  # the tiny N_max stops some
    with xr.open_dataset(out / "atlas_ladders.nc") as ds:
        assert ds.sizes["level"] == sum(len(p["levels"]) for p in plane)
        assert list(ds["N"].values) == [lv["N"] for p in plane for lv in p["levels"]]
        assert list(ds["site_ended"].values) == [int(p in ended) for p in plane
                                                 for _ in p["levels"]]
    assert (out / "atlas_ladders.png").stat().st_size > 1000
    from test_reproduce import _check_html_offline

    page, n = _check_html_offline(out / "REPORT.html")
    assert n == 5 and "Divergence cuts" in page and "href='atlas_cuts.nc'" in page
    # the ladders' figure in the plane's section, after the plane's own
    section = page[page.index("<h2>The asymptotic plane</h2>"):]
    assert section.index("alt='atlas_plane'") < section.index("alt='atlas_ladders'") < \
        section.index("<h2>", 4) and "href='atlas_ladders.nc'" in section
    text = (out / "ATLAS.md").read_text()
    for head in ("## Divergence cuts", "## The transition at mu = nu",
                 "## Dependence on the regularisation", "## Warm starts", "## Still open"):
        assert head in text
    plane = json.loads((out / "atlas.json").read_text())["plane"]
    late = any(p.get("late") for p in plane)
    assert ("validation/late_rule.py" in text) == late, late


def _no_figures(monkeypatch):
    """Reports without their figures, for tests that look at the reports only."""
    import grainpipe.atlas.output as O

    monkeypatch.setattr(O, "figures", lambda data, out: [])


def test_atlas_resumes_without_recomputing(atlas, monkeypatch):

    out, _ = atlas
    calls = []
    real = atlas_run.run_points

    def counting(func, points, store, **kw):
        entries = real(func, points, store, **kw)
        calls.append(sum(1 for _ in points))
        return entries

    def fail(**kw):  # nothing may be computed again
        raise AssertionError("a finished point was recomputed")

    _patch(monkeypatch, "run_points", counting)
    _patch(monkeypatch, "atlas_point", fail)
    _no_figures(monkeypatch)  # (the points, not the figures)
    run_atlas(out, TINY, workers=1, log=lambda m: None)
    assert sum(calls) > 0


def test_a_partial_report_computes_nothing_and_says_what_is_missing(atlas, tmp_path,
                                                                     monkeypatch):

    def fail(**kw):
        raise AssertionError("--stored-only computed a point")

    _patch(monkeypatch, "atlas_point", fail)
    empty = tmp_path / "empty"
    said = []
    run_atlas(empty, TINY, workers=1, log=said.append, compute=False)
    assert any("no point of the tiny mode is stored" in m for m in said)
    data = json.loads((empty / "atlas.json").read_text())
    assert data["partial"]["stored"] == 0 and data["partial"]["missing"] > 0
    assert ("**Partial report**: computing nothing (`--stored-only`), it is written from "
            "the points stored so far (0 files in all)") in (empty / "ATLAS.md").read_text()
    assert not list((empty / "points").rglob("*.json"))  # nothing computed, nothing stored
    assert not (empty / "atlas_parts.json").exists()
    assert {p["converged"] for c in data["cuts"] for p in c["points"]} == {False}
    assert {p["pending_N"] for c in data["cuts"] for p in c["points"]} == {TINY.N0}
    assert {t["kind"] for t in data["transition"]} <= {"undecided"}
    # a point not computed is said to be so, not reported as a result (no "0 of 4 depend",
    # no "steady: no", no lower bound, no "same: no")
    assert data["regularisation"] and all(r["missing"] for r in data["regularisation"])
    assert all(r["missing"] and not r["depends"] for r in data["regularisation_map"])
    assert all(w["missing"] for w in data["warm_starts"])
    md = (empty / "ATLAS.md").read_text()
    reg = md.split("## Dependence on the regularisation")[1].split("\n## ")[0]
    rows = [r for r in reg.splitlines() if r.startswith("| 0.")]
    assert rows and all("not computed yet" in r for r in rows)
    assert "Map (N = " in reg and "not computed yet." in reg and "points computed" not in reg
    assert " at 0 of " not in reg
    warm = md.split("## Warm starts")[1].split("\n## ")[0]
    assert "| no |" not in warm and "not computed yet" in warm
    if "## The asymptotic plane" in md:
        plane = md.split("## The asymptotic plane")[1].split("\n## ")[0]
        assert "lower bound" not in plane and "not computed to the end yet" in plane
    out, _ = atlas  # a finished run: the same report, nothing missing
    done = json.loads((out / "atlas.json").read_text())
    # from here on only the reports are compared: their figures (those of the finished
    # store, drawn by the fixture and tested on it) are not drawn again (4 s a report)
    _no_figures(monkeypatch)
    import shutil

    shutil.copytree(out / "points", tmp_path / "copy" / "points")
    run_atlas(tmp_path / "copy", TINY, parts=("cuts", "transition"), workers=1,
              log=lambda m: None, compute=False)
    again = json.loads((tmp_path / "copy" / "atlas.json").read_text())
    assert again["partial"] == {"stored": again["partial"]["stored"], "missing": 0,
                                "computed_parts": []}
    # each stored file counted once, however many parts and levels read it
    files = {f for f in (tmp_path / "copy" / "points").rglob("*.json")}
    assert again["partial"]["stored"] == len(files), (again["partial"], len(files))
    assert again["transition"] == done["transition"]
    assert [c["points"] for c in again["cuts"]] == [c["points"] for c in done["cuts"]]
    assert {p["pending_N"] for c in again["cuts"] for p in c["points"]} == {None}
    assert "Partial report" not in (tmp_path / "copy" / "ATLAS.md").read_text()
    # a run of one part keeps the others in the report (from their stored points)
    said = []
    run_atlas(tmp_path / "copy", TINY, parts=("warm",), workers=1, log=said.append)
    one = json.loads((tmp_path / "copy" / "atlas.json").read_text())
    for key in ("cuts", "transition", "regularisation", "regularisation_map", "warm_starts",
                "plane"):
        assert one[key] == done[key], key
    assert "partial" not in one and list(one["timings_s"]) == ["warm"]
    assert "atlas: cuts (tiny, from the points stored so far)" in said
    # and a part not computed yet makes it a partial report that says which part ran
    import shutil as sh

    sh.rmtree(tmp_path / "copy" / "points" / "tiny" / "regularisation")
    run_atlas(tmp_path / "copy", TINY, parts=("warm",), workers=1, log=lambda m: None)
    md = (tmp_path / "copy" / "ATLAS.md").read_text()
    assert "**Partial report**: this run computed the part warm (`--part`)" in md


def test_atlas_physics_reaches_every_point_under_its_own_key(tmp_path, monkeypatch):
    from dataclasses import replace

    from grainpipe.atlas import check_physics
    from grainpipe.atlas.points import atlas_point
    from grainpipe.store import point_key

    seen = []

    def fake_run_points(func, points, store, **kw):  # the points, not their physics
        points = list(points)
        if kw.get("compute") is False:  # the parts not asked for: read from the store
            return [{"point": p, "ok": False, "missing": True, "error": "not computed yet"}
                    for p in points]
        seen.extend(points)
        return [{"ok": True, "result": {"flow_rate": 1.0, "flow_rate_err": 0.1,
                                        "grains_per_wave": 10.0, "steady": True}}
                for _ in points]

    _patch(monkeypatch, "run_points", fake_run_points)
    mode = replace(TINY, map_grid=(), regularisation_t_c=(1e-10,), regularisation_v0=(0.1,),
                   regularisation_drag=(1e-3,))
    run_atlas(tmp_path, mode, parts=("regularisation",), workers=1, log=lambda m: None,
              physics={"masses": "uniform:0.5,2", "nu_law": "constant"})
    d = json.loads((tmp_path / "atlas.json").read_text())
    assert d["physics"] == {"masses": "uniform:0.5,2.0"}  # (the default nu law left out)
    assert all(p["masses"] == "uniform:0.5,2.0" for p in seen)
    law, drag = d["regularisation"][2:]  # McNamara's law instead of the TC model; a drag
    assert law["t_c"] == 0 and law["mu_law"] == f"mcnamara:0.3,{0.1 * 0.01!r}"
    assert drag["drag"] == "0.001" and drag["t_c"] == 1e-9 and drag["mu_law"] == "constant"
    assert seen[2]["mu_law"] == law["mu_law"] and seen[3]["drag"] == "0.001"
    assert "masses uniform:0.5,2.0" in (tmp_path / "ATLAS.md").read_text()
    # a law's template takes each point's mu as its E
    with_law = replace(mode, physics=check_physics({"mu_law": "mcnamara:mu,0.001"}))
    assert with_law.point_physics(0.3, 0.85) == {"mu_law": "mcnamara:0.3,0.001"}
    # the paper's points keep their keys: no physics keys unless given
    assert point_key({"mu": 0.3, "nu": 0.85, "N": 100, **TINY.point_physics(0.3, 0.85)}) \
        == point_key({"mu": 0.3, "nu": 0.85, "N": 100})
    # and the point function hands the physics to the model (masses of one value: the
    # paper's kernel, already compiled, under the label given)
    r = atlas_point(0.3, 0.85, 60, t_run=20.0, t_therm_max=100.0, masses="uniform:2,2",
                    waves=False, density=False)
    assert r["masses"] == "uniform:2.0,2.0" and math.isfinite(r["flow_rate"])


def test_a_point_from_t_from_is_a_fresh_run_from_the_state_there(tmp_path):
    from grainpipe import Params, Simulation
    from grainpipe.atlas.points import atlas_point
    from grainpipe.experiment import run_experiment

    kw = {"t_run": 200.0, "t_therm_max": 2000.0, "waves": False, "density": False}
    r = atlas_point(0.3, 0.85, 60, seed=3, t_from=3000.0, **kw)
    # by hand: the paper's start run to t = 3000, then a new run from the state there
    params = Params(N=60, mu=0.3, nu=0.85, rho=100.0, g=0.01, seed=3)
    sim = Simulation(params).run(3000.0)
    sim = Simulation.from_state(params, *sim.state)
    ref = run_experiment(params, "auto", 200.0, sim=sim, t_therm_max=2000.0, waves=False,
                         density=False, start="cold").to_dict()
    assert ref["steady"]
    assert r["t_from"] == 3000.0 and "t_from" not in atlas_point(0.3, 0.85, 60, seed=3, **kw)
    for k in ("flow_rate", "flow_rate_err", "events", "events_total", "t_therm", "steady"):
        assert r[k] == ref[k], k
    # its clock starts at t_from, so its budget (2000) counts from there
    assert r["t_therm"] <= 2000.0
    with pytest.raises(ParameterError, match="t_from is for cold starts"):
        atlas_point(0.3, 0.85, 60, seed=3, t_from=3000.0, warm=True,
                    warm_from=str(tmp_path / "none.npz"), **kw)


def test_a_late_check_keeps_its_state_at_t_from_for_the_measurement_from_there(tmp_path):
    from grainpipe import Params, Simulation
    from grainpipe.atlas.points import atlas_point, late_point, load_waypoint

    kw = {"t_run": 200.0, "t_therm_max": 2000.0, "waves": False, "density": False}
    ref = atlas_point(0.3, 0.85, 60, seed=3, t_from=3000.0, **kw)
    assert "from_waypoint" not in ref
    wp = tmp_path / "late.waypoint.npz"
    late = late_point(0.3, 0.85, 60, seed=3, t_end=6000.0, window=100.0, waypoint=str(wp))
    assert late == {**late_point(0.3, 0.85, 60, seed=3, t_end=6000.0, window=100.0),
                    "wall_s": late["wall_s"]}  # keeping it changes nothing
    # the late run's state at t_end / 2 is the state the run to t_from reaches, bitwise
    params = Params(N=60, mu=0.3, nu=0.85, rho=100.0, g=0.01, seed=3)
    x, v = load_waypoint(wp, params, 3000.0)
    x0, v0 = Simulation(params).run(3000.0).state
    assert np.array_equal(x, x0) and np.array_equal(v, v0)
    assert load_waypoint(wp, params, 2000.0) is None  # another time
    assert load_waypoint(wp, params.replace(seed=4), 3000.0) is None  # another run
    r = atlas_point(0.3, 0.85, 60, seed=3, t_from=3000.0, waypoint=str(wp), **kw)
    assert r.pop("from_waypoint") is True
    for k in ("flow_rate", "flow_rate_err", "events", "events_total", "t_therm", "steady",
              "grains_per_wave"):
        assert r.get(k) == ref.get(k), k
    # another run's waypoint is not used; a measurement from t_from keeps its own there
    other = tmp_path / "other.waypoint.npz"
    late_point(0.3, 0.85, 60, seed=4, t_end=6000.0, window=100.0, waypoint=str(other))
    r = atlas_point(0.3, 0.85, 60, seed=3, t_from=3000.0, waypoint=str(other), **kw)
    assert "from_waypoint" not in r and r["flow_rate"] == ref["flow_rate"]
    assert load_waypoint(other, params, 3000.0) is not None
    again = atlas_point(0.3, 0.85, 60, seed=3, t_from=3000.0, waypoint=str(other), **kw)
    assert again["from_waypoint"] and again["flow_rate"] == ref["flow_rate"]


def test_n_max_lets_the_ladders_go_on_from_the_stored_points(atlas, tmp_path, monkeypatch):
    import shutil


    def fail(**kw):
        raise AssertionError("a report from the stored points computed a point")

    out, _ = atlas
    _patch(monkeypatch, "atlas_point", fail)
    _no_figures(monkeypatch)
    before = json.loads((out / "atlas.json").read_text())
    capped = [p for c in before["cuts"] for p in c["points"]
              if p["reason"].startswith(f"N_max = {TINY.N_max} reached")]
    assert before["N_max"] == TINY.N_max and capped  # (the tiny ladders end at its N_max)
    here = tmp_path / "again"
    shutil.copytree(out / "points", here / "points")
    for n_max, expect in ((2 * TINY.N_max, "on"), (TINY.N0, "back")):
        run_atlas(here, TINY, workers=1, log=lambda m: None, compute=False, N_max=n_max)
        data = json.loads((here / "atlas.json").read_text())
        assert data["N_max"] == n_max
        assert f"up to N_max = {n_max} (`--n-max`" in (here / "ATLAS.md").read_text()
        points = {(p["mu"], p["nu"]): p for c in data["cuts"] for p in c["points"]}
        if expect == "on":  # the sites that ended at the old N_max now wait for 2 N_max
            for p in capped:
                q = points[(p["mu"], p["nu"])]
                assert q["pending_N"] == n_max and not q["converged"], q
                assert q["N"] == p["N"] and q["grains_per_wave"] == p["grains_per_wave"]
        else:  # only the first level is read, and the ladders end there
            assert {p["N"] for p in points.values()} == {TINY.N0}
            assert {p["pending_N"] for p in points.values()} == {None}
            assert all(p["converged"] or p["reason"].startswith(f"N_max = {n_max} reached")
                       or "not steady" in p["reason"] for p in points.values()), points
    assert not (here / "atlas_parts.json").exists()
    with pytest.raises(ParameterError, match=r"N_max \(--n-max\) must be an integer >= 100 "
                       r"\(the tiny mode's first N\), got 99"):
        run_atlas(here, TINY, workers=1, log=lambda m: None, compute=False, N_max=99)


def test_cli_atlas_bad_input(capsys):
    from grainpipe.cli import main

    for argv in (["atlas", "--out", "x", "--workers", "0"],
                 ["atlas", "--out", "x", "--part", "nothing"],
                 ["atlas", "--out", "x", "--drag", "-1"],
                 ["atlas", "--out", "x", "--mu-law", "mcnamara:0.3,0.1"],
                 ["atlas", "--out", "x", "--n-max", "499"],
                 ["atlas", "--out", "x", "--full", "--n-max", "0"]):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "N_max (--n-max) must be an integer >= 500 (the quick mode's first N), got 499" in err
    assert "N_max (--n-max) must be an integer >= 1000 (the full mode's first N), got 0" in err


def test_atlas_md_says_how_to_take_the_lower_bounds_on(atlas):
    out, _ = atlas
    data = json.loads((out / "atlas.json").read_text())
    capped = sorted({(p["mu"], p["nu"])
                     for p in [*(q for c in data["cuts"] for q in c["points"]), *data["plane"]]
                     if p["reason"].startswith(f"N_max = {TINY.N_max} reached")})
    assert capped  # the tiny mode's N_max stops some
    md = (out / "ATLAS.md").read_text()
    line = next(ln for ln in md.splitlines() if ln.startswith("* Where a point is a lower"))
    assert f"the {len(capped)} site" in line
    assert ", ".join(f"({mu:g}, {nu:g})" for mu, nu in capped) in line
    mu, nu = capped[0]
    assert (f"`grainpipe atlas --tiny --out DIR --n-max {2 * TINY.N_max}` takes them on "
            "from their stored levels, with whatever else is left to compute (`--site "
            f"{mu:g},{nu:g}`, one a site, for some of them only)" in line)


def test_cli_atlas_stored_only_says_what_is_left(capsys, tmp_path, monkeypatch):
    from grainpipe.cli import main

    asked = []

    def told(name):
        def outlook(mode, store, workers, only=None):
            asked.append((name, mode.name, Path(store).name, only))
            return f"{name} left"
        return outlook
    monkeypatch.setattr(atlas_run, "cuts_outlook", told("cuts"))
    monkeypatch.setattr(atlas_run, "plane_outlook", told("plane"))
    monkeypatch.setattr(atlas_run, "compute_plane", lambda *a, **k: {})  # (the report)
    main(["atlas", "--full", "--out", str(tmp_path / "a"), "--stored-only", "--quiet",
          "--site", "0.3,0.5", "--workers", "1"])
    err = capsys.readouterr().err.splitlines()[0]
    assert err == ("grainpipe: atlas: the report from the points stored so far (computing "
                   "nothing); what is left, the cuts: cuts left; the asymptotic plane: "
                   "plane left")
    assert asked == [("cuts", "full", "full", ((0.3, 0.5),)),
                     ("plane", "full", "full", ((0.3, 0.5),))]


def test_cli_atlas_site_input(capsys, tmp_path):
    from grainpipe.cli import main

    out = tmp_path / "nothing"
    for argv in (["--site", "0.1"], ["--site", "0.1,x"], ["--full", "--site", "0.12,0.6"],
                 ["--site", "0.1,0.6"], ["--full", "--site", "0.1,0.6", "--part", "warm"]):
        with pytest.raises(SystemExit) as info:
            main(["atlas", "--out", str(out), "--quiet", *argv])
        assert info.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 5 and not any("Traceback" in e for e in err)
    assert "argument --site: expected MU,NU (two numbers), got '0.1'" in err[0]
    assert "got '0.1,x'" in err[1]
    assert ("site (0.12, 0.6) is not a site of the full mode's cuts or plane; allowed: the "
            "plane's grid: mu and nu in 0.05, 0.1, ..., 0.95; the cuts': (0.3, 0.85)") in err[2]
    assert "site (0.1, 0.6) is not a site of the quick mode's cuts; allowed: the cuts': " \
        "(0.3, 0.85), (0.3, 0.9)" in err[3]
    assert "the parts asked for (warm) have none" in err[4]
    assert not out.exists()  # nothing written before the input is checked


def test_sites_are_picked_on_the_mode_s_ladders():
    from grainpipe.atlas import MODES, parts_with, pick_sites

    full = MODES["full"]
    # as typed (0.1 + 0.2 is not 0.3), each once, in the order given
    assert pick_sites(full, [(0.1 + 0.2, 0.5), (0.05, 0.95), (0.3, 0.5)], PARTS_ALL) == (
        (0.3, 0.5), (0.05, 0.95))
    assert pick_sites(full, [(0.3, 0.99)], ("cuts",)) == ((0.3, 0.99),)
    with pytest.raises(ParameterError, match=r"site \(0.3, 0.99\) is not a site of the "
                                             r"full mode's plane; allowed: the plane's grid"):
        pick_sites(full, [(0.3, 0.99)], ("plane",))
    # the parts computed: the ladder parts that hold a site picked
    assert parts_with(full, PARTS_ALL, ((0.05, 0.95),)) == ("plane",)
    assert parts_with(full, PARTS_ALL, ((0.3, 0.5),)) == ("cuts", "plane")
    assert parts_with(full, ("plane", "transition"), ((0.3, 0.5),)) == ("plane",)
    assert parts_with(full, PARTS_ALL, None) == PARTS_ALL


def test_a_run_at_one_site_computes_its_ladder_only(tmp_path, monkeypatch):
    from dataclasses import replace

    import grainpipe.atlas.output as O
    from grainpipe.store import stored_wall_time

    out = tmp_path / "one"
    said = []
    mode = replace(TINY, late_check=None)  # (the sites' ladders, not their late checks)
    drawn = []
    real = O.figures
    monkeypatch.setattr(O, "figures", lambda data, at: drawn.append(1) or (
        real({"cuts": data["cuts"]}, at) if len(drawn) > 1 else []))  # (the cut figure)
    run_atlas(out, mode, workers=1, log=said.append, parts=("plane", "transition"),
              sites=[(0.3, 0.6)])
    assert "atlas: plane (tiny; only at (0.3, 0.6))" in said
    assert "atlas: transition (tiny, from the points stored so far)" in said
    stored = {(d["point"]["mu"], d["point"]["nu"])
              for f in (out / "points" / "tiny" / "plane").glob("*.json")
              for d in [json.loads(f.read_text())]}
    assert stored == {(0.3, 0.6)}
    assert not any((out / "points" / "tiny").glob("transition/*.json"))
    assert stored_wall_time(out / "points" / "tiny" / "plane")["points"] > 0
    data = json.loads((out / "atlas.json").read_text())
    by_site = {(p["mu"], p["nu"]): p for p in data["plane"]}
    assert by_site[(0.3, 0.6)]["levels"] and by_site[(0.3, 0.6)]["N"] >= TINY.plane_N0
    assert all(not p["levels"] and p["reason"].startswith("not computed yet")
               for s, p in by_site.items() if s != (0.3, 0.6))
    assert data["partial"]["computed_sites"] == [[0.3, 0.6]]
    # the points stored so far count the ones this run computed (here: all of them)
    assert data["partial"]["stored"] == len(list((out / "points").rglob("*.json"))) > 0
    assert json.loads((out / "atlas_parts.json").read_text()) == ["plane"]
    assert ("this run computed the part plane at the site (0.3, 0.6) only (`--site`)"
            in (out / "ATLAS.md").read_text())
    # a cut site: its ladder and its other regularisations, nothing of the other sites
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run_atlas(out, mode, workers=1, log=said.append, parts=("cuts",),
                  sites=[(0.3, 0.9)])
    assert (out / "atlas_cuts.png").exists() and drawn == [1, 1]
    # a cut of one point computed keeps a log x range of nonzero width
    assert not [w for w in caught if "identical low and high xlims" in str(w.message)]
    cuts = [json.loads(f.read_text())["point"]
            for f in (out / "points" / "tiny" / "cuts").glob("*.json")]
    assert {(q["mu"], q["nu"]) for q in cuts} == {(0.3, 0.9)}
    assert {q.get("tc_rule") for q in cuts} >= {None, "mu"}  # the ladder's, the study's
    data = json.loads((out / "atlas.json").read_text())
    row = next(q for q in data["cuts"][0]["points"] if q["nu"] == 0.9)
    assert row["levels"] and all(e is None for e in row["regularisation"]["error"])


PARTS_ALL = ("cuts", "transition", "regularisation", "warm", "plane")


def test_the_estimate_covers_the_parts_asked_for():
    from grainpipe.atlas import MODES, estimate_cost

    whole = estimate_cost(MODES["quick"], 2)
    one = estimate_cost(MODES["quick"], 2, ("transition",))
    assert "(transition)" in one and "(transition)" not in whole

    def minutes(line):
        return float(line.split("expected ")[1].split()[0 if "about" not in line else 1])
    assert minutes(one) < minutes(whole)
    assert "plane (many hours; its cost is not estimated" in estimate_cost(MODES["full"], 2)
    only = estimate_cost(MODES["full"], 2, ("plane",))
    assert "expected many hours (the asymptotic plane's cost is not estimated" in only
    assert "plane" not in estimate_cost(MODES["full"], 2, ("cuts",))
    # the warm check is three points at N0 and 2 N0, not the cuts up to N_max
    warm = estimate_cost(MODES["full"], 1, ("warm",))
    cuts = estimate_cost(MODES["full"], 1, ("cuts",))
    assert "hours" in cuts and "hours" not in warm, (warm, cuts)


def test_a_collapsed_point_is_measured_again_with_a_longer_tc(tmp_path, monkeypatch):
    from grainpipe.atlas import output
    from grainpipe.store import point_key

    calls = []

    def fake_run_points(func, points, store, **kw):  # (0.2, 0.65) collapses at t_c < 1e-8
        out = []
        for p in points:
            calls.append(p)
            tc = p.get("t_c", 1e-9)
            if (p["mu"], p["nu"]) == (0.2, 0.65) and p["N"] >= 200 and tc < 1e-8:
                out.append({"point": p, "ok": False,
                            "error": "CollapseError: inelastic collapse at t=12.0"})
            elif (p["mu"], p["nu"]) == (0.1, 0.6) and p["N"] >= 200:  # at every t_c
                out.append({"point": p, "ok": False, "error": "CollapseError: collapse"})
            else:
                out.append({"point": p, "ok": True, "result": {
                    "grains": p["N"], "t_c": tc, "steady": True, "grains_per_wave": 10.0,
                    "grains_per_wave_err": 1.0, "flow_rate": 5.0 + p["N"] / 100,
                    "flow_rate_err": 0.1}})
        return out

    _patch(monkeypatch, "run_points", fake_run_points)
    sites = [(0.2, 0.65), (0.1, 0.6), (0.3, 0.85)]
    res = atlas_ladder.run_asymptotic(sites, tmp_path, N0=100, N_max=800, t_run=10.0,
                                   t_therm_max=None, target_rel_err=None, warm=True,
                                   collapse_t_c=(1e-8, 1e-7))
    slow, lost, fast = (res[s] for s in sites)
    # measured again at N = 200 with 1e-8, which it keeps (and its warm start follows it)
    assert [(r["grains"], r["t_c"]) for r in slow["levels"]] == [(100, 1e-9), (200, 1e-8),
                                                                (400, 1e-8), (800, 1e-8)]
    at400 = next(p for p in calls if p["mu"] == 0.2 and p["N"] == 400)
    assert at400["warm_from"].endswith(point_key({k: v for k, v in at400.items()
                                                  if k not in ("warm_from", "save_state")}
                                                 | {"N": 200}) + ".npz")
    # the ladder ends: the reason names the last t_c tried
    assert [p.get("t_c") for p in calls if p["mu"] == 0.1 and p["N"] == 200] \
        == [None, 1e-8, 1e-7]
    assert not lost["converged"] and lost["reason"].startswith(
        "failed at N = 200 (t_c = 1e-07): CollapseError")
    # a point that never collapses keeps the default t_c out of its keys
    assert all("t_c" not in p for p in calls if p["mu"] == 0.3)
    assert [r["t_c"] for r in fast["levels"]] == [1e-9] * 4
    # and ATLAS.md names the points measured with a longer t_c
    pts = [atlas_run._json_point(mu, nu, res[(mu, nu)]) for mu, nu in sites]
    assert pts[0]["t_c"] == 1e-8 and pts[2]["t_c"] == 1e-9
    line = " ".join(output._longer_tc(pts))
    assert "(0.2, 0.65) from N = 200 with t_c = 1e-08" in line
    assert "(0.3, 0.85)" not in line and "(0.1, 0.6)" not in line
    # without a ladder a CollapseError ends the site at once
    res = atlas_ladder.run_asymptotic([(0.1, 0.6)], tmp_path, N0=100, N_max=800, t_run=10.0,
                                   t_therm_max=None, target_rel_err=None)
    assert res[(0.1, 0.6)]["reason"] == "failed at N = 200: CollapseError: collapse"


def test_a_point_not_steady_within_its_budget_is_measured_again_with_a_longer_one(
        tmp_path, monkeypatch):

    calls, missing = [], set()

    def fake_run_points(func, points, store, compute=True, **kw):
        out = []
        for p in points:
            calls.append(p)
            key = (p["mu"], p["N"], p["t_therm_max"])
            if not compute and key in missing:
                out.append({"point": p, "ok": False, "missing": True})
                continue
            # (0.2, 0.3) settles at N = 200 only within 1000; (0.1, 0.6) never does
            steady = p["N"] != 200 or (p["mu"] == 0.2 and p["t_therm_max"] >= 1000)
            out.append({"point": p, "ok": True, "result": {
                "grains": p["N"], "steady": steady, "grains_per_wave": 10.0,
                "grains_per_wave_err": 1.0, "flow_rate": 6.0 if p["N"] == 100 else 5.0,
                "flow_rate_err": 0.1}})
        return out

    _patch(monkeypatch, "run_points", fake_run_points)
    sites = [(0.2, 0.3), (0.1, 0.6)]
    kw = {"N0": 100, "N_max": 800, "t_run": 10.0, "t_therm_max": 500.0,
          "target_rel_err": None, "warm": False}
    res = atlas_ladder.run_asymptotic(sites, tmp_path, longer_t_therm=(2000.0, 1000.0), **kw)
    settles, never = res[(0.2, 0.3)], res[(0.1, 0.6)]
    # the shorter of the longer budgets first; the site's next N begins at 500 again
    assert [(p["N"], p["t_therm_max"]) for p in calls if p["mu"] == 0.2] == [
        (100, 500.0), (200, 500.0), (200, 1000.0), (400, 500.0)]
    assert [r["t_therm_max"] for r in settles["levels"]] == [500.0, 1000.0, 500.0]
    assert settles["converged"]  # 200 (steady with 1000) against 400
    assert [(p["N"], p["t_therm_max"]) for p in calls if p["mu"] == 0.1][:4] == [
        (100, 500.0), (200, 500.0), (200, 1000.0), (200, 2000.0)]
    assert never["levels"][1]["t_therm_max"] == 2000.0 and not never["levels"][1]["steady"]
    assert never["converged"]  # (400 against 800: both steady)
    assert atlas_run._json_point(0.2, 0.3, settles)["levels"][1]["t_therm_max"] == 1000.0
    from grainpipe.atlas import output

    line = " ".join(output._longer_therm([atlas_run._json_point(*s_, res[s_])
                                          for s_ in sites]))
    assert "(2 levels, 1 of them steady with it" in line
    assert "(0.2, 0.3) at N = 200; (0.1, 0.6) at N = 200 (not steady)." in line
    # without longer budgets the unsteady level stands and the ladder doubles on
    calls.clear()
    atlas_ladder.run_asymptotic(sites, tmp_path, **kw)
    assert {p["t_therm_max"] for p in calls} == {500.0}
    # a longer budget's point not computed yet leaves its site pending at that N
    missing.add((0.2, 200, 1000.0))
    res = atlas_ladder.run_asymptotic(sites, tmp_path, longer_t_therm=(1000.0,),
                                   compute=False, **kw)
    assert res[(0.2, 0.3)]["pending_N"] == 200 and not res[(0.2, 0.3)]["converged"]


def test_a_lattice_called_asymptotic_at_large_n_must_last_to_the_late_check(
        tmp_path, monkeypatch):

    calls, missing = [], set()

    def fake_run_points(func, points, store, compute=True, **kw):
        out = []
        for p in points:
            calls.append(p)
            if "t_end" in p:  # a late run: (0.2, 0.3)'s flow climbs later, (0.1, 0.6) lasts
                if not compute and (p["mu"], p["nu"]) in missing:
                    out.append({"point": p, "ok": False, "missing": True})
                    continue
                late = 7.0 if p["mu"] == 0.2 else 5.0
                t = [100.0 * (k + 1) for k in range(10)]
                out.append({"point": p, "ok": True, "result": {
                    "t": t, "flow": [5.0] * 5 + [late + 0.01 * (-1) ** k for k in range(5)]}})
                continue
            # R = F / sqrt(N / 2): 5 at N = 400 is a lattice (0.35); (0.3, 0.6) one shock
            F = math.sqrt(p["N"] / 2) if p["mu"] == 0.3 else 5.0
            out.append({"point": p, "ok": True, "result": {
                "grains": p["N"], "steady": True, "grains_per_wave": 10.0,
                "grains_per_wave_err": 0.1, "flow_rate": F * (1.2 if p["N"] == 100 else 1),
                "flow_rate_err": 0.05 * F}})
        return out

    _patch(monkeypatch, "run_points", fake_run_points)
    sites = [(0.2, 0.3), (0.1, 0.6), (0.3, 0.6)]
    kw = {"N0": 100, "N_max": 800, "t_run": 10.0, "t_therm_max": 500.0,
          "target_rel_err": None, "warm": False, "last_late": (1000.0, 100.0, 400)}
    res = atlas_ladder.run_asymptotic(sites, tmp_path, **kw)
    climbs, lasts = res[(0.2, 0.3)], res[(0.1, 0.6)]
    # both asymptotic by the rule at N = 400 (200 against 400), then the late check
    late = [p for p in calls if "t_end" in p]
    assert [(p["mu"], p["N"], p["t_end"], p["window"]) for p in late] == [
        (0.2, 400, 1000.0, 100.0), (0.1, 400, 1000.0, 100.0)]  # not the free fall
    assert not climbs["converged"] and climbs["reason"].startswith(
        "did not last: F = 5 at N = 400, 7 ± 0.0")
    assert climbs["last_late"]["lasts"] is False and climbs["last_late"]["N"] == 400
    assert lasts["converged"] and lasts["last_late"]["lasts"] is True
    assert "last_late" not in res[(0.3, 0.6)]
    point = atlas_run._json_point(0.1, 0.6, lasts)
    assert point["last_late"]["late"] == pytest.approx(5.0, abs=0.01)
    from grainpipe.atlas import output
    open_ = "* Whether a lattice that kept its value to the late check is a state or a slow"
    for pts, said in (([point], True), ([atlas_run._json_point(0.2, 0.3, climbs)], False)):
        md = output.write_atlas_md({"cuts": [], "transition": [], "plane": pts},
                                   tmp_path / "ATLAS.md", "tiny", {}).read_text()
        assert (open_ in md.split("## Still open")[1]) is said
    # below from_N no check; without last_late none
    calls.clear()
    atlas_ladder.run_asymptotic(sites, tmp_path, **(kw | {"last_late": (1000.0, 100.0, 800)}))
    assert not [p for p in calls if "t_end" in p]
    # a late check not computed yet leaves its site pending at its N
    missing.add((0.1, 0.6))
    res = atlas_ladder.run_asymptotic(sites, tmp_path, compute=False, **kw)
    assert res[(0.1, 0.6)]["pending_N"] == 400 and not res[(0.1, 0.6)]["converged"]
    assert "its late check to t = 1000" in res[(0.1, 0.6)]["reason"]
    assert res[(0.1, 0.6)]["last_late"] == {"N": 400, "pending": True}
    # ... unless a store it shares sites with holds it: a report reads it there, as the
    # run would adopt it (computing nothing and copying nothing)
    from grainpipe import __version__
    from grainpipe.store import point_key, save_result
    other = tmp_path / "cuts"
    pt = next(p for p in calls if "t_end" in p and p["mu"] == 0.1)
    t = [100.0 * (k + 1) for k in range(10)]
    (other / "late").mkdir(parents=True)
    save_result(other / "late", pt, {"ok": True, "result": {"t": t, "flow": [5.0] * 10}})
    assert __version__ in (other / "late" / f"{point_key(pt)}.json").read_text()
    before = sorted(tmp_path.rglob("*"))
    res = atlas_ladder.run_asymptotic(sites, tmp_path, compute=False, shared=(other,), **kw)
    assert res[(0.1, 0.6)]["converged"] and res[(0.1, 0.6)]["last_late"]["lasts"] is True
    assert sorted(tmp_path.rglob("*")) == before


def test_a_last_late_check_that_collapses_is_run_again_with_a_longer_t_c(tmp_path,
                                                                         monkeypatch):

    late = []

    def fake_run_points(func, points, store, compute=True, **kw):
        out = []
        for p in points:
            if "t_end" in p:  # the default t_c collapses, 1e-8 does at (0.2, 0.3) too
                late.append((p["mu"], p.get("t_c")))
                if p.get("t_c") is None or (p["mu"] == 0.2 and p["t_c"] < 1e-7):
                    out.append({"point": p, "ok": False,
                                "error": "CollapseError: inelastic collapse at t=700"})
                    continue
                t = [100.0 * (k + 1) for k in range(10)]
                out.append({"point": p, "ok": True, "result": {"t": t, "flow": [5.0] * 10}})
                continue
            out.append({"point": p, "ok": True, "result": {
                "grains": p["N"], "steady": True, "grains_per_wave": 10.0,
                "grains_per_wave_err": 0.1, "flow_rate": 5.0 * (1.2 if p["N"] == 100 else 1),
                "flow_rate_err": 0.25}})
        return out

    _patch(monkeypatch, "run_points", fake_run_points)
    kw = {"N0": 100, "N_max": 800, "t_run": 10.0, "t_therm_max": 500.0,
          "target_rel_err": None, "warm": False, "last_late": (1000.0, 100.0, 400)}
    sites = [(0.2, 0.3), (0.1, 0.6)]
    res = atlas_ladder.run_asymptotic(sites, tmp_path, collapse_t_c=(1e-8, 1e-7), **kw)
    assert late == [(0.2, None), (0.1, None), (0.2, 1e-8), (0.1, 1e-8), (0.2, 1e-7)]
    for s_, tc in (((0.1, 0.6), 1e-8), ((0.2, 0.3), 1e-7)):
        assert res[s_]["converged"] and res[s_]["last_late"]["lasts"] is True
        assert res[s_]["last_late"]["t_c"] == tc  # the check's, not the level's
    # without longer durations the collapse ends the site, as before
    late.clear()
    res = atlas_ladder.run_asymptotic(sites, tmp_path, **kw)
    assert late == [(0.2, None), (0.1, None)]
    assert res[(0.1, 0.6)]["reason"].startswith("the late check at N = 400 failed: "
                                                "CollapseError")


def test_a_value_that_did_not_last_is_measured_again_from_the_late_state(tmp_path,
                                                                          monkeypatch):
    from grainpipe.store import point_seed

    calls, missing = [], set()
    # each site's flow: 5 early, then its late value (a lattice: R = F / sqrt(N / 2) < 0.9)
    late_of = {(0.2, 0.3): 7.0, (0.25, 0.3): 7.0, (0.15, 0.3): 7.0, (0.05, 0.3): 7.0,
               (0.1, 0.3): 5.0}

    def fake_run_points(func, points, store, compute=True, **kw):
        out = []
        for p in points:
            calls.append(p)
            site = (p["mu"], p["nu"])
            if not compute and ((site in missing and "t_from" in p) or (
                    (site, p["N"]) in missing and ("t_from" in p or "t_end" in p))):
                out.append({"point": p, "ok": False, "missing": True})
                continue
            late = late_of[site]
            if "t_end" in p:  # the late run; (0.25, 0.3)'s late windows still climb
                t = [100.0 * (k + 1) for k in range(10)]
                tail = ([late - 1.0, late - 0.5, late, late + 0.5, late + 1.0]
                        if site == (0.25, 0.3) else
                        [late + 0.01 * (-1) ** k for k in range(5)])
                out.append({"point": p, "ok": True,
                            "result": {"t": t, "flow": [5.0] * 5 + tail}})
                continue
            F = 5.0 * (1.2 if p["N"] == 100 else 1)
            if "t_from" in p:  # from the late state: (0.15, 0.3) moves from 200 to 400
                # and then no more, (0.05, 0.3) from 200 to 400 and back at 800
                F = late + 0.5 * ((site, p["N"]) in (((0.15, 0.3), 200), ((0.05, 0.3), 400)))
                F += 0.02 * (p["seed"] == point_seed(2, *site))  # the second start
            out.append(_entry(p, F))
        return out

    _patch(monkeypatch, "run_points", fake_run_points)
    sites = list(late_of)
    kw = {"N0": 100, "N_max": 800, "t_run": 10.0, "t_therm_max": 500.0,
          "target_rel_err": None, "warm": False, "last_late": (1000.0, 100.0, 400),
          "seeds": lambda mu, nu: 2 if mu == 0.2 else 1}
    before = atlas_ladder.run_asymptotic(sites, tmp_path, **kw)
    assert not [p for p in calls if "t_from" in p]  # no retry unless asked for
    assert before[(0.2, 0.3)]["reason"].startswith("did not last")
    calls.clear()
    res = atlas_ladder.run_asymptotic(sites, tmp_path, late_retry=True, **kw)
    again = [p for p in calls if "t_from" in p]
    # the last two levels of each site that did not last, every start, from t_end / 2,
    # with the level's t_c and the ladder's own settings; not (0.1, 0.3), which lasted
    # where the rule fails there, N doubles on from t_end / 2 to N_max, each new level with
    # its own late check
    assert sorted((p["mu"], p["N"]) for p in again) == [
        (0.05, 200), (0.05, 400), (0.05, 800), (0.15, 200), (0.15, 400), (0.15, 800),
        (0.2, 200), (0.2, 200), (0.2, 400), (0.2, 400), (0.25, 200), (0.25, 400)]
    assert sorted((p["mu"], p["N"]) for p in calls if "t_end" in p and p["N"] == 800) == [
        (0.05, 800), (0.15, 800)]
    # each first start starts from its late check's state at t_from (a location, not a
    # parameter), and a new level's late check runs before the level
    late_wp = {(p["mu"], p["N"]): p["waypoint"] for p in calls if "t_end" in p}
    firsts = [p for p in again if p["seed"] == point_seed(1, p["mu"], p["nu"])]
    assert all("waypoint" in p for p in firsts)
    assert {(p["mu"], p["N"]) for p in firsts} & late_wp.keys() == {
        (0.2, 400), (0.25, 400), (0.15, 400), (0.05, 400), (0.15, 800), (0.05, 800)}
    assert all(late_wp[(p["mu"], p["N"])] == p["waypoint"] for p in firsts
               if (p["mu"], p["N"]) in late_wp)
    assert not [p for p in again if "waypoint" in p and p["seed"] != point_seed(1, p["mu"],
                                                                               p["nu"])]
    assert all(p["waypoint"].endswith(".waypoint.npz") for p in again if "waypoint" in p)
    order = [(p["mu"], p["N"], "t_end" in p) for p in calls if p["N"] == 800]
    assert order.index((0.15, 800, True)) < order.index((0.15, 800, False))
    assert {p["t_from"] for p in again} == {500.0} and {p["t_c"] for p in again} == {1e-9}
    assert {p["seed"] for p in again if p["mu"] == 0.2} == {
        point_seed(1, 0.2, 0.3), point_seed(2, 0.2, 0.3)}
    assert {p["t_therm_max"] for p in again} == {500.0}
    ok = res[(0.2, 0.3)]
    assert ok["converged"] and ok["reason"] == ""
    assert [r["grains"] for r in ok["levels"]] == [100, 200, 400]
    assert ok["levels"][-1]["flow_rate"] == pytest.approx(7.01)
    r = ok["late_retry"]
    assert r["lasts"] and r["rule"] and r["t_from"] == 500.0
    assert r["before"].startswith("did not last: F = 5 at N = 400")
    assert [b["flow_rate"] for b in r["before_levels"]] == [5.0, 5.0]
    moving = res[(0.25, 0.3)]
    assert not moving["converged"] and moving["late_retry"]["rule"]
    assert "; measured again from t = 500 at N = 400: still moving (its late windows' " \
           "halves" in moving["reason"]
    assert moving["levels"][-1]["flow_rate"] == 7.0  # the better estimate, not a value
    doubled = res[(0.15, 0.3)]
    assert doubled["converged"] and doubled["late_retry"]["rule"]
    assert [r["grains"] for r in doubled["levels"]] == [100, 200, 400, 800]
    assert [r["flow_rate"] for r in doubled["levels"][1:]] == [7.5, 7.0, 7.0]
    d = doubled["late_retry"]["doubled"]
    assert [x["N"] for x in d] == [800] and d[0]["late"] == pytest.approx(7.002)
    with_n = res[(0.05, 0.3)]
    assert not with_n["converged"] and not with_n["late_retry"]["rule"]
    assert with_n["reason"].endswith("; measured again from t = 500: N_max = 800 reached: "
                                     "the flow rate changed between N / 2 and N")
    assert [x["N"] for x in with_n["late_retry"]["doubled"]] == [800]
    assert res[(0.1, 0.3)]["converged"] and "late_retry" not in res[(0.1, 0.3)]
    point = atlas_run._json_point(0.2, 0.3, ok)
    assert point["late_retry"]["lasts"] and point["flow_rate"] == pytest.approx(7.01)
    from grainpipe.atlas import output
    md = output.write_atlas_md(
        {"cuts": [], "transition": [],
         "plane": [atlas_run._json_point(*s_, res[s_]) for s_ in sites]},
        tmp_path / "ATLAS.md", "tiny", {}).read_text()
    assert "Measured again from the late state (4 of them: their last two levels, every " \
           "start, each a fresh run from its own state at t = 500, N doubling on from " \
           "there where the rule fails, each new level judged against its own late " \
           "check;" in md
    # the report names the value judged by the rule in force (RETRY_VALUE)
    assert "asymptotic if they pass the rule and the last level's value (the mean over " \
           "its starts with their scatter's error;" in md
    assert "2 asymptotic ((0.2, 0.3) F = 7.01 ± 0.01, N_w = 10 ± 0" in md
    assert "(0.15, 0.3) F = 7 ± 0.05, N_w = 10 ± 0.1 at N = 800)" in md
    assert "2 not ((0.25, 0.3): measured again from t = 500 at N = 400: still moving" in md
    assert "(0.05, 0.3): measured again from t = 500: N_max = 800 reached: the flow " in md
    # a report before the retry is computed: the site waits for it, and the outlook says so
    missing |= {(0.2, 0.3), ((0.15, 0.3), 800)}
    # (0.2, 0.3)'s late check at 400 kept its state at t_from: its first start there
    # starts from it
    Path(late_wp[(0.2, 400)]).parent.mkdir(parents=True, exist_ok=True)
    Path(late_wp[(0.2, 400)]).touch()
    res = atlas_ladder.run_asymptotic(sites, tmp_path, late_retry=True, compute=False, **kw)
    wait = res[(0.2, 0.3)]
    assert wait["pending_N"] == 200 and not wait["converged"]
    assert wait["late_retry"]["pending_runs"] == [
        {"N": 200, "starts": 2}, {"N": 400, "starts": 2, "from_waypoint": 1}]
    assert wait["reason"].startswith("not computed yet at N = 200 (measured again from "
                                     "t = 500: did not last")
    assert [r["flow_rate"] for r in wait["levels"]] == [6.0, 5.0, 5.0]  # as before
    wait = res[(0.15, 0.3)]  # its level 800 and that level's late check
    assert wait["pending_N"] == 800 and not wait["converged"]
    assert wait["reason"].startswith("not computed yet at N = 800 (measured again from "
                                     "t = 500: did not last")
    assert [r["grains"] for r in wait["levels"]] == [100, 200, 400]
    # its one start at 800 will start from the state its late check (from t = 0: no
    # earlier run of that start at 800) keeps at t_from
    assert wait["late_retry"]["pending_runs"] == [{"N": 800, "starts": 1,
                                                   "from_waypoint": 1}]
    assert wait["late_retry"]["pending_late_N"] == 800
    assert wait["late_retry"]["pending_late_from"] == 0.0
    mode = AtlasMode("tiny", last_late_check=(1000.0, 100.0, 400), late_retry=True)
    text = atlas_outlook._outlook([atlas_run._json_point(*s_, res[s_]) for s_ in sites],
                              lambda mu, nu: 1, mode, 2, "sites", late_rate=1e-3)
    # at 1 ms per grain and time unit, on 2 workers: (0.2, 0.3)'s 2 levels of 2 starts, 200
    # and 400 grains, each run to t = 500 but the first at 400 (400 s), and (0.15, 0.3)'s
    # late check of 800 grains to t = 1000, whose state at 500 serves its one start
    # (800 s): 600 s
    assert ("2 to be measured again from the late state (the last two levels, or the next "
            "one and its late check where the rule failed there, or still moving, every "
            "start from t = 500; the runs there about 10 minutes on 2 worker(s)") in text
    # the dearest on one worker each: (0.15, 0.3) 800 s, (0.2, 0.3) 400 s
    assert text.endswith("; the dearest of those (on one worker each): (0.15, 0.3) from "
                         "t = 500 (13 minutes), (0.2, 0.3) from t = 500 (7 minutes)"), text


def test_a_retry_doubling_on_starts_its_first_start_from_its_late_check_s_state(tmp_path):
    # real points, too short to pass the rule: the retry doubles to 400, whose late check
    # runs first and keeps its state at t_from
    import json


    site = (0.3, 0.85)
    levels = {site: [{"grains": N, "flow_rate": 6.0, "flow_rate_err": 0.1,
                      "grains_per_wave": 44.0, "grains_per_wave_err": 1.0, "steady": True}
                     for N in (100, 200)]}
    verdict, pending = {site: (False, "did not last: (made up)")}, {}
    lasting = {site: {"lasts": False, "late": 6.0, "late_err": 0.1, "halves_z": 0.0}}
    run = {"workers": 1, "client": None, "progress": False, "accept_old": False,
           "compute": True, "tally": None}
    common = {"t_run": 40.0, "t_therm_max": 200.0, "target_rel_err": None}
    ctx = atlas_late._Late(tmp_path, None, 1, "test", run, common=common, N_max=400)
    out = atlas_late._late_retry(levels, verdict, pending, lasting, (400.0, 50.0, 100), ctx,
                                set())
    assert [r["grains"] for r in levels[site]] == [100, 200, 400]
    assert [d["N"] for d in out[site]["doubled"]] == [400]
    assert "; measured again from t = 200: N_max = 400 reached: " in verdict[site][1]
    firsts = {json.loads(f.read_text())["point"]["N"]: json.loads(f.read_text())["result"]
              for f in tmp_path.glob("mu0.3_nu0.85_N*.json")
              if json.loads(f.read_text())["point"].get("waypoint")}
    # the first start at 400 started from its late check's state at 200; the ones at 100
    # and 200 (no late check of theirs ran here) ran there themselves and kept it
    assert firsts[400].get("from_waypoint") is True
    assert "from_waypoint" not in firsts[100] and "from_waypoint" not in firsts[200]
    assert len(list((tmp_path / "late" / "states").glob("*.waypoint.npz"))) == 3
    # and the late check kept its end, for a longer one to go on from
    assert len(list((tmp_path / "late" / "states").glob("*.end.sim.npz"))) == 1


def test_a_helper_measures_a_doubled_level_s_other_starts_while_its_late_check_runs(
        tmp_path, monkeypatch):
    # as above, two starts a level, once alone and once with a helper process: while the
    # late check of the level doubled to 400 runs, its second start is offered ahead, and
    # the helper measures it; the same levels, the same tally
    import multiprocessing
    import time

    from grainpipe.executor import help_with_offers, offering
    from grainpipe.store import load_result

    site = (0.3, 0.85)
    common = {"t_run": 40.0, "t_therm_max": 200.0, "target_rel_err": None}

    def retry(store, helper=None):
        levels = {site: [{"grains": N, "flow_rate": 6.0, "flow_rate_err": 0.1,
                          "seed_flow_rates": [6.0, 6.0], "seed_flow_rate_errs": [0.1, 0.1],
                          "grains_per_wave": 44.0, "grains_per_wave_err": 1.0,
                          "steady": True} for N in (100, 200)]}
        verdict = {site: (False, "did not last: (made up)")}
        lasting = {site: {"lasts": False, "late": 6.0, "late_err": 0.1, "halves_z": 0.0}}
        tally: dict = {}
        run = {"workers": 1, "client": None, "progress": False, "accept_old": False,
               "compute": True, "tally": tally}
        ctx = atlas_late._Late(store, None, 1, "test", run, common=common, N_max=400)
        with offering(helper):
            out = atlas_late._late_retry(levels, verdict, {}, lasting, (400.0, 50.0, 100),
                                        ctx, set())
        return levels, verdict, out, tally

    alone = retry(tmp_path / "alone")
    assert [r["grains"] for r in alone[0][site]] == [100, 200, 400]
    offers = tmp_path / "offers"
    offers.mkdir()
    store = tmp_path / "helped"
    second = {}  # the doubled level's second start (the last of the level's points)

    def slow_late_point(**pt):  # ends only once the helper has stored that start
        out = late_point(**pt)
        if pt["N"] == 400:
            for _ in range(600):
                if second and load_result(store, second["pt"]) is not None:
                    break
                time.sleep(0.05)
        return out

    late_point = atlas_late.late_point
    points = atlas_late._retry_points

    def keep(step, last_late, ctx):
        pts, owner = points(step, last_late, ctx)
        if any(p["N"] == 400 for p in pts):
            second["pt"] = pts[-1]
        return pts, owner
    monkeypatch.setattr(atlas_late, "late_point", slow_late_point)
    monkeypatch.setattr(atlas_late, "_retry_points", keep)
    helper = multiprocessing.get_context("fork").Process(target=help_with_offers,
                                                         args=(offers, 0.05))
    helper.start()
    try:
        helped = retry(store, offers)
    finally:
        (offers / "done").touch()
        helper.join(timeout=30)
    assert helper.exitcode == 0
    assert _without_wall([x[site] for x in helped[:3]]) == _without_wall(
        [x[site] for x in alone[:3]])
    t_alone, t_helped = alone[3], helped[3]
    assert t_helped["computed"] == t_alone["computed"] > 0
    assert t_helped.get("stored", 0) == t_alone.get("stored", 0)
    journal = [line.split() for line in (store / "journal.txt").read_text().splitlines()]
    by = {key: pid for key, _, pid, _ in journal}
    from grainpipe.store import point_key
    assert by[point_key(second["pt"])] == str(helper.pid)


def _collapsing(calls: list, collapse_N: int):
    """A fake ``run_points`` for a site measured again from the late state whose level
    ``collapse_N`` collapses with the default t_c: the late runs 5 early, 7 after
    t = 500; the points 7 from t_from, else 6 at N = 100 and 5 above; ``calls`` gets
    every point."""
    def fake_run_points(func, points, store, compute=True, **kw):
        out = []
        for p in points:
            calls.append(p)
            if "t_end" in p:
                t = [100.0 * (k + 1) for k in range(10)]
                out.append({"point": p, "ok": True, "result": {
                    "t": t, "flow": [5.0] * 5 + [7.0 + 0.01 * (-1) ** k for k in range(5)]}})
                continue
            if "t_from" in p and p["N"] == collapse_N and p.get("t_c", 1e-9) == 1e-9:
                out.append({"point": p, "ok": False, "error":
                            f"CollapseError: inelastic collapse at t={collapse_N + 300}"})
                continue
            e = _entry(p, 7.0 if "t_from" in p else 6.0 if p["N"] == 100 else 5.0)
            e["result"]["t_c"] = p.get("t_c", 1e-9)
            out.append(e)
        return out
    return fake_run_points


def _with_longer_t_c(tmp_path, monkeypatch, collapse_N: int):
    """The site (0.15, 0.3) measured again from the late state, its level
    ``collapse_N`` collapsing with the default t_c (:func:`_collapsing`), with 1e-8 to
    go on with: asymptotic, that level and those above it at 1e-8, the last one's own
    late check run at it. Returns the result, the points run and the ladder's
    arguments."""
    calls: list = []
    _patch(monkeypatch, "run_points", _collapsing(calls, collapse_N))
    kw = {"N0": 100, "N_max": 800, "t_run": 10.0, "t_therm_max": 500.0,
          "target_rel_err": None, "warm": False, "last_late": (1000.0, 100.0, 400),
          "late_retry": True}
    site = (0.15, 0.3)
    res = atlas_ladder.run_asymptotic([site], tmp_path, collapse_t_c=(1e-8,), **kw)[site]
    assert res["converged"], res["reason"]
    assert [(p["N"], p.get("t_c")) for p in calls if "t_end" in p] == [
        (400, 1e-9), (400, 1e-8)]  # the last late check, then the last level's own
    r = res["late_retry"]
    assert r["longer_t_c"] == [{"N": collapse_N, "t_c": 1e-8}] and r["rule"] and r["lasts"]
    assert [d["N"] for d in r["doubled"]] == [400]
    return res, calls, kw


def test_a_collapse_measured_again_from_the_late_state_goes_on_with_a_longer_t_c(
        tmp_path, monkeypatch):
    # (0.1, 0.6) in the full plane: its level measured again from t = 5e5 collapsed; as a
    # ladder's level would, it is measured again with the next TC duration, with its
    # own late check at that t_c, as a level doubled on

    res, calls, kw = _with_longer_t_c(tmp_path, monkeypatch, 400)
    site = (0.15, 0.3)
    assert [(r["grains"], r["t_c"]) for r in res["levels"]] == [
        (100, 1e-9), (200, 1e-9), (400, 1e-8)]
    assert sorted((p["N"], p["t_c"]) for p in calls if "t_from" in p) == [
        (200, 1e-9), (400, 1e-9), (400, 1e-8)]
    # without a longer TC duration the collapse ends the site, as before
    calls.clear()
    res = atlas_ladder.run_asymptotic([site], tmp_path, **kw)[site]
    assert not res["converged"]
    assert res["reason"].endswith("measured again from t = 500, failed at N = 400: "
                                  "CollapseError: inelastic collapse at t=700")


def test_a_lower_level_that_collapses_from_the_late_state_takes_both_to_a_longer_t_c(
        tmp_path, monkeypatch):
    # (0.05, 0.65) in the full plane: the lower of its two levels measured again from
    # t = 5e5 collapsed; both go on with the next TC duration (a ladder's site keeps a
    # longer t_c for its larger N), the last with its own late check at it
    res, calls, kw = _with_longer_t_c(tmp_path, monkeypatch, 200)
    site = (0.15, 0.3)
    fake_run_points = _collapsing([], 200)
    assert [(r["grains"], r["t_c"]) for r in res["levels"]] == [
        (100, 1e-9), (200, 1e-8), (400, 1e-8)]
    assert sorted((p["N"], p["t_c"]) for p in calls if "t_from" in p) == [
        (200, 1e-9), (200, 1e-8), (400, 1e-9), (400, 1e-8)]
    # before they are computed the site waits for both, and for the last one's check
    missing = {(200, 1e-8)}

    def reading(func, points, store, compute=True, **kw):
        got = fake_run_points(func, points, store, compute, **kw)
        return [{"point": p, "ok": False, "missing": True}
                if (p["N"], p.get("t_c")) in missing and "t_from" in p else e
                for p, e in zip(points, got, strict=True)]
    _patch(monkeypatch, "run_points", reading)
    wait = atlas_ladder.run_asymptotic([site], tmp_path, collapse_t_c=(1e-8,),
                                       compute=False, **kw)[site]
    assert wait["pending_N"] == 200 and not wait["converged"]
    assert wait["late_retry"]["pending_runs"] == [{"N": 200, "starts": 1}]


def test_a_value_still_moving_is_measured_again_later_against_a_longer_late_check(
        tmp_path, monkeypatch):

    calls, missing = [], set()
    site = (0.25, 0.3)

    def fake_run_points(func, points, store, compute=True, **kw):
        out = []
        for p in points:
            calls.append(p)
            if not compute and p.get("t_end") in missing:
                out.append({"point": p, "ok": False, "missing": True})
                continue
            if "t_end" in p:  # the late runs: climbing to t = 1000, flat at 8 after
                t = [100.0 * (k + 1) for k in range(round(p["t_end"] / 100))]
                f = [5.0 if x <= 500 else 5.0 + (x - 500) / 100 if x <= 1000 else
                     8.0 + 0.01 * (-1) ** (x // 100) for x in t]
                out.append({"point": p, "ok": True, "result": {"t": t, "flow": f}})
                continue
            F = {0.0: 5.0, 500.0: 7.0, 1000.0: 8.0}[p.get("t_from", 0.0)]
            out.append(_entry(p, F))
        return out

    _patch(monkeypatch, "run_points", fake_run_points)
    kw = {"N0": 200, "N_max": 800, "t_run": 10.0, "t_therm_max": 500.0,
          "target_rel_err": None, "warm": False, "last_late": (1000.0, 100.0, 400)}
    one = atlas_ladder.run_asymptotic([site], tmp_path, late_retry=True, **kw)[site]
    assert not one["converged"] and "still moving (its late windows' halves" in one["reason"]
    calls.clear()
    two = atlas_ladder.run_asymptotic([site], tmp_path, late_retry=2, **kw)[site]
    assert two["converged"], two["reason"]
    # the second stage: the last level's late check to 2000, then both levels from 1000
    assert [(p["N"], p.get("t_end")) for p in calls if "t_end" in p] == [
        (400, 1000.0), (400, 2000.0)]
    assert sorted((p["N"], p["t_from"]) for p in calls if "t_from" in p) == [
        (200, 500.0), (200, 1000.0), (400, 500.0), (400, 1000.0)]
    r = two["late_retry"]
    assert r["t_from"] == 1000.0 and r["lasts"] and r["late"] == pytest.approx(8.0, abs=0.01)
    assert r["check"]["t_end"] == 2000.0
    assert [e["t_from"] for e in r["earlier"]] == [500.0] and not r["earlier"][0]["lasts"]
    assert r["before"].startswith("did not last: F = 5 at N = 400") and \
        "measured again from t = 500 at N = 400: still moving" in r["before"]
    assert [lv["flow_rate"] for lv in two["levels"]] == [8.0, 8.0]
    # before its longer late check is computed the site waits for it
    missing.add(2000.0)
    wait = atlas_ladder.run_asymptotic([site], tmp_path, late_retry=2, compute=False,
                                    **kw)[site]
    assert wait["pending_N"] == 400 and not wait["converged"]
    assert wait["reason"].startswith("not computed yet at N = 400 (its late check to "
                                     "t = 2000; did not last")
    lr = wait["late_retry"]
    assert lr["pending_late_N"] == 400 and lr["t_from"] == 1000.0
    # the last level's first start will start from the longer check's state at 1000
    assert lr["pending_runs"] == [{"N": 200, "starts": 1},
                                  {"N": 400, "starts": 1, "from_waypoint": 1}]
    assert lr["pending_late_from"] == 0.0  # (no end of the check to 1000 kept here)
    ends = {p["extend"] for p in calls if p.get("t_end") == 1000.0}
    end = Path(f"{ends.pop()}.sim.npz")
    end.parent.mkdir(parents=True, exist_ok=True)
    end.touch()  # now it is: the longer check goes on from it
    wait = atlas_ladder.run_asymptotic([site], tmp_path, late_retry=2, compute=False,
                                       **kw)[site]
    assert wait["late_retry"]["pending_late_from"] == 1000.0
    mode = AtlasMode("tiny", last_late_check=(1000.0, 100.0, 400), late_retry=2)
    # 400 grains from 1000 to 2000 and the start at 200 to 1000, at 1 ms: 600 s
    assert atlas_outlook._late_work(atlas_run._json_point(*site, wait),
                                    mode.last_late_check) == 400 * 1000 + 200 * 1000


def test_atlas_md_says_which_ended_sites_fell_freely_before():
    from grainpipe.atlas.output import _fell_freely_lines

    def site(Rs, **kw):
        return {"mu": 0.1, "nu": 0.3, "converged": False, "pending_N": None,
                "free_fall": False, "levels": [{"N": 1000 * 2 ** i, "free_fall_ratio": R}
                                               for i, R in enumerate(Rs)], **kw}
    points = [site([0.95, 0.97, 0.4]), site([0.92, 0.5, 0.3, 0.2]),
              site([0.5, 0.4]),  # ended, never one shock
              site([0.95, 0.96], converged=True),  # asymptotic
              site([0.95, 0.5], pending_N=4000),  # still computing
              site([0.5, 0.95, 0.96], free_fall=True)]  # one shock at its last two N
    (line,) = _fell_freely_lines(points)
    assert line.startswith("Of the 4 sites that ended short of the rule, 2 fell freely "
                           "through one shock (R >= 0.9) at N as large as 1000-2000, no "
                           "longer at their last N (R = 0.20-0.40 there)")
    assert _fell_freely_lines(points[2:]) == []


def test_a_retried_level_s_value_is_its_first_start_s_or_its_mean(monkeypatch):
    from grainpipe.atlas.late import _retry_value

    four = {"flow_rate": 26.35, "flow_rate_err": 0.69, "seed_flow_rates": [24.8, 27, 26, 27.6],
            "seed_flow_rate_errs": [0.14, 0.2, 0.2, 0.2]}
    one = {"flow_rate": 23.1, "flow_rate_err": 0.4}
    assert _retry_value(four) == (26.35, 0.69) and _retry_value(one) == (23.1, 0.4)
    monkeypatch.setattr(A, "RETRY_VALUE", "first start")  # (validation/late_rule.py's)
    assert _retry_value(four) == (24.8, 0.14) and _retry_value(one) == (23.1, 0.4)
    monkeypatch.setattr(A, "RETRY_VALUE", "median")
    with pytest.raises(ValueError, match="RETRY_VALUE = 'median'"):
        _retry_value(four)


def test_atlas_md_names_the_ended_sites_by_why():
    from grainpipe.atlas.output import _ended_lines

    def p(mu, nu, reason, converged=False, pending=None):
        return {"mu": mu, "nu": nu, "reason": reason, "converged": converged,
                "pending_N": pending}

    pts = [p(0.05, 0.1, "N_max = 131072 reached: not steady within the budget"),
           p(0.05, 0.2, "N_max = 131072 reached: not steady within the budget"),
           p(0.1, 0.4, "N_max = 131072 reached: N_w changed between N / 2 and N"),
           p(0.95, 0.95, "N_max = 131072 out of reach: 10 N_w above it at N = 4000"),
           p(0.3, 0.35, "did not last: F = 15.4; measured again from t = 500000 at N = "
                        "16000: still moving (F = 16.3)"),
           p(0.3, 0.4, "", converged=True),
           p(0.2, 0.3, "not computed yet at N = 64000", pending=64000)]
    line, = _ended_lines(pts)
    assert line == (
        "Ended short of the rule, 5 sites: 3 at N_max, N_w a lower bound (not steady "
        "within the budget: (0.05, 0.1), (0.05, 0.2); N_w changed between N / 2 and N: "
        "(0.1, 0.4)); 1 out of reach of N_max, N_w a lower bound ((0.95, 0.95): 10 N_w "
        "above it at N = 4000); 1 for other reasons ((0.3, 0.35): measured again from "
        "t = 500000 at N = 16000: still moving (F = 16.3)).")
    assert _ended_lines(pts[5:]) == []


def test_slow_corner_lattices_at_large_n_are_flagged_as_possible_plateaus():
    from grainpipe.atlas.output import _plateau_lines

    def point(mu, nu, N, F, converged=True):
        return {"mu": mu, "nu": nu, "N": N, "converged": converged, "flow_rate": F,
                "free_fall_ratio": F / math.sqrt(N / 2)}  # (rho g = 1)

    flagged = point(0.05, 0.5, 64000, 45.2)  # R = 0.25: a lattice
    others = [point(0.15, 0.35, 64000, 182.0),  # one shock: R = 1.02
              point(0.05, 0.5, 8000, 20.0),  # below PLATEAU_N
              point(0.3, 0.5, 64000, 20.0),  # mu outside the corner
              point(0.05, 0.8, 64000, 20.0),  # nu outside the corner
              point(0.1, 0.05, 64000, 20.0),  # below the diagonal
              point(0.1, 0.5, 64000, 20.0, converged=False)]  # not claimed asymptotic
    assert _plateau_lines(others) == []
    blank, text = _plateau_lines([flagged, *others])
    assert blank == ""
    assert text.startswith("1 site of the slow corner (mu <= 0.25, mu < nu <= 0.7) is "
                           "asymptotic by the rule in a lattice of shocks (R < 0.9) at "
                           "N >= 16000: (0.05, 0.5) F = 45.2 at N = 64000.")
    assert "lower bounds until a late run confirms them" in text
    # a mode with the late check of the last level says what it found instead
    check = {"t_end": 1e6, "early": 45.2, "late": 50.6, "N": 64000}
    kept = flagged | {"last_late": check | {"lasts": True, "late": 45.4}}
    lost = flagged | {"converged": False, "last_late": check | {"lasts": False}}
    said = _plateau_lines([kept, lost])
    assert said[1].startswith("1 site called asymptotic in a lattice of shocks at N >= "
                              "16000 kept its value to the late check (the last level's "
                              "first start run on to t = 1e+06") and "45.2 -> 45.4" in said[1]
    assert said[3].startswith("1 site found asymptotic by the rule in a lattice of shocks at "
                              "N >= 16000 did not keep its value") and "45.2 -> 50.6" in said[3]
    assert len(said) == 4  # (and no caveat: both were checked)


def test_the_plane_says_which_unconverged_points_are_on_the_diagonal(tmp_path):
    from grainpipe.atlas.output import write_atlas_md

    def point(mu, nu, converged):
        return {"mu": mu, "nu": nu, "N": 4000, "converged": converged,
                "grains_per_wave": math.inf if nu <= mu else 100.0,
                "grains_per_wave_err": 1.0, "flow_rate": 2.6, "flow_rate_err": 1e-3,
                "t_therm": 500.0, "levels": [], "steady": True,
                "reason": "" if converged else "not computed yet at N = 8000",
                "pending_N": None if converged else 8000}

    def plane(points):
        md = write_atlas_md({"cuts": [], "transition": [], "plane": points},
                            tmp_path / "ATLAS.md", "tiny", {}).read_text()
        return md.split("## The asymptotic plane")[1].split("\n## ")[0]

    text = plane([point(0.3, 0.3, False), point(0.3, 0.6, False), point(0.6, 0.6, True)])
    assert "1 of the points not asymptotic lie on the diagonal mu = nu" in text
    assert "lie on the diagonal" not in plane([point(0.3, 0.3, True), point(0.3, 0.6, False)])


def test_a_site_falling_freely_at_its_two_largest_n_is_said_to_have_no_limit(tmp_path):
    """R = F / sqrt(g rho N / 2) >= 0.9 at N and N/2: no asymptotic regime up to N."""
    from grainpipe.atlas.analysis import free_fall, in_free_fall
    from grainpipe.atlas.output import write_atlas_md

    def lv(N, F):
        return {"grains": N, "flow_rate": F}

    free = [lv(2000, 31.9), lv(4000, 44.9), lv(8000, 63.6)]  # sqrt(N / 2) at rho g = 1
    assert free_fall(63.6, 8000, 100.0, 0.01) == pytest.approx(1.0056, abs=1e-4)
    assert in_free_fall(free, 100.0, 0.01)
    assert not in_free_fall(free[-1:], 100.0, 0.01)  # one level says nothing of N^(1/2)
    split = [lv(2000, 31.9), lv(4000, 44.9), lv(8000, 32.0)]  # two shocks at 8000
    assert not in_free_fall(split, 100.0, 0.01)
    gas = [lv(4000, 6.2), lv(8000, 6.2)]
    assert not in_free_fall(gas, 100.0, 0.01)
    assert math.isnan(free_fall(None, 8000, 100.0, 0.01))

    def point(mu, nu, levels):
        R = free_fall(levels[-1]["flow_rate"], levels[-1]["grains"], 100.0, 0.01)
        return {"mu": mu, "nu": nu, "N": levels[-1]["grains"], "converged": False,
                "grains_per_wave": 900.0, "grains_per_wave_err": 1.0,
                "flow_rate": levels[-1]["flow_rate"], "flow_rate_err": 1.0,
                "t_therm": 500.0, "levels": [], "steady": True, "free_fall_ratio": R,
                "free_fall": in_free_fall(levels, 100.0, 0.01),
                "reason": "not computed yet at N = 16000", "pending_N": 16000}

    md = write_atlas_md({"cuts": [], "transition": [],
                         "plane": [point(0.1, 0.5, free), point(0.3, 0.85, gas)]},
                        tmp_path / "ATLAS.md", "tiny", {}).read_text()
    assert "1 site falls freely through one shock per system at its two" in md
    assert "R = -<v> / sqrt(g L / 2) = 1.01-1.01 at N = 8000" in md
    assert "Their ladders end at N_max as lower bounds" in md
    assert "whether it has an asymptotic regime at all" in md.split("## Still open")[1]
    md = write_atlas_md({"cuts": [], "transition": [], "plane": [point(0.3, 0.85, gas)]},
                        tmp_path / "ATLAS.md", "tiny", {}).read_text()
    assert "fall freely" not in md and "whether it has an asymptotic regime" not in md


def test_an_ensemble_level_is_the_mean_over_starts_with_the_error_of_the_mean():
    rs = [{"grains": 1000, "seed": s, "flow_rate": q, "flow_rate_err": 1e-4,
           "grains_per_wave": math.inf, "steady": True, "errors_reliable": True,
           "t_therm": t, "wall_s": 2.0, "fano": f, "fano_err": 0.01}
          for s, q, t, f in [(1, 2.6, 500.0, 0.5), (2, 2.7, 1000.0, 0.6),
                             (3, 2.5, 500.0, 0.7), (4, 2.6, 500.0, 0.6)]]
    e = A.ensemble(rs)
    assert e["flow_rate"] == pytest.approx(2.6)
    assert e["flow_rate_err"] == pytest.approx(np.std([2.6, 2.7, 2.5, 2.6], ddof=1) / 2)
    assert e["seed_spread"] == pytest.approx(np.std([2.6, 2.7, 2.5, 2.6], ddof=1))
    assert e["run_err"] == 1e-4 and e["seeds"] == [1, 2, 3, 4]
    assert e["grains_per_wave"] == math.inf and e["steady"] and e["t_therm"] == 1000.0
    assert e["fano"] == pytest.approx(0.6) and e["wall_s"] == 8.0
    assert "events_total" not in e  # not every run says
    counted = A.ensemble([dict(r, events_total=10 ** k) for k, r in enumerate(rs)])
    assert counted["events_total"] == 1111
    some = A.ensemble([dict(rs[0], events_total=5), *rs[1:]])
    assert "events_total" not in some  # the first run's count is not the level's
    assert A.ensemble(rs[:1]) == rs[0]
    # one run unsteady: the level is not; some runs with waves, some without: no N_w
    mixed = [dict(rs[0], grains_per_wave=40.0, steady=False), *rs[1:]]
    e = A.ensemble(mixed)
    assert not e["steady"] and math.isnan(e["grains_per_wave"])
    assert not A.asymptotic(dict(e, steady=True), dict(e, steady=True))[0]


def test_a_site_whose_runs_remember_their_start_converges_over_starts(tmp_path,
                                                                        monkeypatch):
    """A run's value set by its start (seed and N) with a tiny error of its own: from one
    start the rule never passes; from 8 starts their means agree within the scatter."""
    from grainpipe.atlas import output
    from grainpipe.store import point_key, point_seed

    calls = []

    def fake_run_points(func, points, store, **kw):
        out = []
        for p in points:
            calls.append(p)
            rng = np.random.default_rng([p["seed"], p["N"]])
            out.append({"point": p, "ok": True, "result": {
                "grains": p["N"], "seed": p["seed"], "steady": True, "t_therm": 500.0,
                "grains_per_wave": math.inf, "flow_rate": 2.6 + 0.05 * rng.standard_normal(),
                "flow_rate_err": 1e-4}})
        return out

    _patch(monkeypatch, "run_points", fake_run_points)
    sites = [(0.3, 0.3), (0.4, 0.4)]
    res = atlas_ladder.run_asymptotic(sites, tmp_path, N0=100, N_max=1600, t_run=10.0,
                                   t_therm_max=None, target_rel_err=None, warm=True,
                                   seeds=lambda mu, nu: 8 if mu == 0.3 else 1)
    many, one = res[(0.3, 0.3)], res[(0.4, 0.4)]
    assert not one["converged"] and one["reason"].startswith("N_max = 1600 reached: the flow")
    assert many["converged"]
    at100 = [p for p in calls if p["mu"] == 0.3 and p["N"] == 100]
    assert [p["seed"] for p in at100] == [point_seed(1 + k, 0.3, 0.3) for k in range(8)]
    assert all("warm" not in p for p in at100 + [p for p in calls if p["mu"] == 0.3])
    # the first start is the single-start point itself (its stored runs are reused)
    single = {k: v for k, v in at100[0].items() if k != "save_state"}
    assert at100[0]["save_state"].endswith(point_key(single) + ".npz")
    last = many["levels"][-1]
    assert len(last["seed_flow_rates"]) == 8
    assert last["flow_rate_err"] == pytest.approx(np.std(last["seed_flow_rates"], ddof=1)
                                                  / math.sqrt(8))
    pts = [atlas_run._json_point(mu, nu, res[(mu, nu)]) for mu, nu in sites]
    assert pts[0]["seeds"] == [point_seed(1 + k, 0.3, 0.3) for k in range(8)]
    # each level says each start's flow rate and free-fall ratio: its state, start by start
    lvj = pts[0]["levels"][-1]
    assert lvj["seed_flow_rates"] == last["seed_flow_rates"]
    assert lvj["seed_free_fall_ratios"] == pytest.approx(
        [q / 100.0 / math.sqrt(0.01 * lvj["N"] / 100.0 / 2) for q in last["seed_flow_rates"]])
    assert "seed_flow_rates" not in pts[1]["levels"][-1]  # one start: the level's own values
    md = output.write_atlas_md({"cuts": [], "transition": [], "plane": pts},
                               tmp_path / "ATLAS.md", "tiny", {}).read_text()
    plane = md.split("## The asymptotic plane")[1].split("\n## ")[0]
    assert "Measured from 8 starts each: 1 points (the diagonal" in plane
    assert "1 of them asymptotic" in plane
    assert "1 of the points not asymptotic lie on the diagonal mu = nu and are measured " \
           "from one start" in plane


def _lv(N, q, nw=20.0, e=1e-3, steady=True):
    return {"grains": N, "flow_rate": q, "flow_rate_err": e, "grains_per_wave": nw,
            "grains_per_wave_err": 0.5, "steady": steady}


def test_a_ladder_that_scatters_between_starts_is_told_from_one_that_moves_with_N():
    zig = [_lv(500, 5.0), _lv(1000, 5.1), _lv(2000, 5.0)]
    assert A.start_scatter(zig) == 500          # 10 N_w = 200: from the first level
    assert A.start_scatter([_lv(500, 9.0), *zig]) == 500  # only the last three count
    big = [_lv(500, 5.0, nw=60.0), _lv(1000, 5.1, nw=45.0), _lv(2000, 5.0, nw=120.0)]
    assert A.start_scatter(big) is None         # 500 < 10 N_w: the rule's size not met
    big[0]["grains"], big[1]["grains"], big[2]["grains"] = 2000, 4000, 8000
    assert A.start_scatter(big) == 2000         # from 10 max(N_w) = 1200 up: N0 2^k
    assert A.start_scatter(zig[:2]) is None
    assert A.start_scatter([_lv(500, 5.0), _lv(1000, 5.1), _lv(2000, 5.2)]) is None  # a trend
    assert A.start_scatter([_lv(500, 5.0), _lv(1000, 5.002), _lv(2000, 5.0)]) is None
    assert A.start_scatter([_lv(500, 5.0), _lv(1000, 5.1), _lv(2000, 5.099)]) is None
    assert A.start_scatter([*zig[:2], _lv(2000, 5.0, steady=False)]) is None
    nw_zig = [_lv(500, 5.0, nw=20.0), _lv(1000, 5.0, nw=24.0), _lv(2000, 5.0, nw=20.0)]
    assert A.start_scatter(nw_zig) == 500      # N_w's scatter counts as the flow rate's
    assert A.start_scatter(zig, z=100.0) is None
    # a free fall (F = sqrt(g rho N / 2), growing as N^(1/2)) that breaks up at 4N
    ff = [_lv(N, math.sqrt(0.01 * 100.0 * N / 2), nw=N / 20) for N in (500, 1000, 2000)]
    fall = [*ff, _lv(4000, 20.0, nw=150.0)]
    assert A.start_scatter([*fall[1:], _lv(8000, 30.0, nw=150.0)]) == 2000  # blind
    assert A.start_scatter([*fall[1:], _lv(8000, 30.0, nw=150.0)], rho=100.0,
                           g=0.01) is None
    after = [*fall, _lv(8000, 21.0, nw=150.0), _lv(16000, 20.0, nw=150.0)]
    assert A.start_scatter(after) == 2000
    assert A.start_scatter(after, rho=100.0, g=0.01) == 4000  # above the free fall


def test_a_site_whose_starts_scatter_is_measured_from_several_from_then_on(tmp_path,
                                                                           monkeypatch):
    """The first start alternates by 0.05 between levels with an error of 1e-4: the rule
    never passes on one start; the scatter rule switches the site to 4 starts from its
    first level, whose means agree (their errors from the scatter)."""
    from grainpipe.atlas import output
    from grainpipe.store import point_seed

    k_of = {point_seed(1 + k, 0.5, 0.6): k for k in range(4)}
    calls = []
    nw0 = [5.0]

    def fake_run_points(func, points, store, **kw):
        out = []
        for p in points:
            calls.append(p)
            k, level = k_of[p["seed"]], round(math.log2(p["N"] / 100))
            sign = (-1) ** (k + level)
            out.append({"point": p, "ok": True, "result": {
                "grains": p["N"], "seed": p["seed"], "steady": True, "t_therm": 500.0,
                "grains_per_wave": nw0[0] + 0.1 * sign, "grains_per_wave_err": 0.01,
                "flow_rate": 2.6 + 0.05 * sign, "flow_rate_err": 1e-4}})
        return out

    _patch(monkeypatch, "run_points", fake_run_points)
    kw = dict(N0=100, N_max=1600, t_run=10.0, t_therm_max=None, target_rel_err=None,
              warm=False)
    one = atlas_ladder.run_asymptotic([(0.5, 0.6)], tmp_path / "a", **kw)[(0.5, 0.6)]
    assert not one["converged"] and "scatter" not in one
    assert [r["grains"] for r in one["levels"]] == [100, 200, 400, 800, 1600]
    warm = atlas_ladder.run_asymptotic([(0.5, 0.6)], tmp_path / "w", scatter_seeds=4,
                                    **dict(kw, warm=True))[(0.5, 0.6)]
    assert "scatter" not in warm  # a warm level continues the last: not another start
    calls.clear()
    res = atlas_ladder.run_asymptotic([(0.5, 0.6)], tmp_path / "b", scatter_seeds=4,
                                   **kw)[(0.5, 0.6)]
    assert res["scatter"] == {"trigger_N": 400, "from_N": 100, "seeds": 4}
    assert res["converged"] and [r["grains"] for r in res["levels"]] == [100, 200]
    assert [(p["N"], k_of[p["seed"]]) for p in calls] == \
        [(100, 0), (200, 0), (400, 0)] + [(N, k) for N in (100, 200) for k in range(4)]
    last = res["levels"][-1]
    assert last["flow_rate"] == pytest.approx(2.6)
    assert last["flow_rate_err"] == pytest.approx(np.std([2.65, 2.55] * 2, ddof=1) / 2)
    pt = atlas_run._json_point(0.5, 0.6, res)
    assert pt["scatter"]["from_N"] == 100 and len(pt["seeds"]) == 4
    md = output.write_atlas_md({"cuts": [], "transition": [], "plane": [pt]},
                               tmp_path / "ATLAS.md", "tiny", {}).read_text()
    plane = md.split("## The asymptotic plane")[1].split("\n## ")[0]
    assert "Measured from 4 starts once one start was not enough: 1 sites" in plane
    R = [q / 100.0 / math.sqrt(0.01 * 200 / 100.0 / 2)
         for q in pt["levels"][-1]["seed_flow_rates"]]
    assert len(R) == 4
    assert ("\n| (0.5, 0.6) | 100 | 200 | 2.6 ± 0.029 | " in plane
            and plane.split("| (0.5, 0.6) | 100 | 200 |")[1].split("\n")[0].endswith(
                " | " + ", ".join(f"{r:.2f}" for r in R) + " |")), plane
    assert "the diagonal mu = nu, where" not in plane
    assert "* The scatter rule (several starts where one is not enough)" in md
    # N_w = 15: the first level is too small to judge, the ensembles begin at N = 200,
    # and the first of them is not compared with the single start below it
    nw0[0] = 15.0
    res = atlas_ladder.run_asymptotic([(0.5, 0.6)], tmp_path / "c", scatter_seeds=4,
                                   **kw)[(0.5, 0.6)]
    assert res["scatter"] == {"trigger_N": 800, "from_N": 200, "seeds": 4}
    assert res["converged"] and [r["grains"] for r in res["levels"]] == [100, 200, 400]
    assert "seeds" not in res["levels"][0] and len(res["levels"][1]["seeds"]) == 4


def test_the_scatter_table_tells_a_pending_site_from_an_ended_one():
    from grainpipe.atlas.output import _scatter_lines

    def site(mu, N, converged, reason="", pending_N=None, R=(0.2, 0.3)):
        return {"mu": mu, "nu": 0.5, "N": N, "converged": converged, "reason": reason,
                "pending_N": pending_N, "flow_rate": 20.0, "flow_rate_err": 0.5,
                "grains_per_wave": 300.0, "grains_per_wave_err": 9.0,
                "scatter": {"trigger_N": 16000, "from_N": 16000, "seeds": 4},
                "levels": [{"seed_free_fall_ratios": list(R)}]}

    rows = _scatter_lines([
        site(0.1, 32000, True),
        site(0.2, 8000, False, "not computed yet at N = 16000", 16000, R=()),
        site(0.3, 32000, False, "did not last: F = 20 at N = 32000, 22 ± 0.1 after ..."),
        site(0.4, 16000, False, "N_max = 16384 reached: N_w changed between N / 2 and N")])
    table = rows[1].splitlines()[2:]
    assert table[0] == "| (0.1, 0.5) | 16000 | 32000 | 20 ± 0.5 | 300 ± 9 | 0.20, 0.30 |"
    # a site whose several starts are not computed yet: no last N from several starts
    assert table[1] == "| (0.2, 0.5) | 16000 | - | not computed yet at N = 16000 |  |  |"
    assert table[2] == "| (0.3, 0.5) | 16000 | 32000 | not asymptotic: did not last |  | " \
        "0.20, 0.30 |"
    assert table[3].startswith("| (0.4, 0.5) | 16000 | 16000 | not asymptotic: N_max = "
                               "16384 reached |")
    assert "; 1 of them asymptotic." in rows[0]


def test_the_late_check_tells_a_lasting_value_from_a_slow_climb():
    t = [5000.0 * (k + 1) for k in range(20)]
    rng = np.random.default_rng(1)
    flat = list(8.87 + 0.002 * rng.standard_normal(20))
    c = A.late_check(8.87, 0.001, t, flat, 1e5)
    assert c["lasts"] and c["t_min"] == 0.0 and c["z"] < 3
    assert c["late"] == pytest.approx(np.mean(flat[10:]))
    assert c["late_err"] == pytest.approx(np.std(flat[10:], ddof=1) / math.sqrt(10))
    # a climb that starts slowly and settles (as at (0.95, 0.95)): the early value is a
    # transient, and the ladder measures again from t_end / 2
    climb = [8.87 + 0.6 / (1 + math.exp(-(x - 5e4) / 8e3)) for x in t]
    c = A.late_check(8.87, 0.001, t, climb, 1e5)
    assert not c["lasts"] and c["t_min"] == 5e4 and c["rel"] > 0.05
    # an early value without an error bar (its window drifted: not claimed steady) is
    # not judged, and the ladder's own rule decides
    c = A.late_check(8.87, math.nan, t, flat, 1e5)
    assert c["lasts"] is None and c["t_min"] == 0.0
    with pytest.raises(ValueError, match="2 or more windows"):
        A.late_check(8.87, 0.001, t[:2], flat[:2], 1e4)
    # whether the late value itself still moves: its windows' two halves
    a, b = np.array(flat[10:15]), np.array(flat[15:])
    c = A.late_check(8.87, 0.001, t, flat, 1e5)
    assert c["halves_z"] == pytest.approx(abs(a.mean() - b.mean()) / math.hypot(
        a.std(ddof=1) / math.sqrt(5), b.std(ddof=1) / math.sqrt(5)))
    still = flat[:10] + [8.87 + 0.01 * k for k in range(10)]
    assert A.late_check(8.87, 0.001, t, still, 1e5)["halves_z"] > 3
    assert math.isnan(A.late_check(8.87, 0.001, t[:13], flat[:13], 1e5)["halves_z"])
    # a value measured again from there lasts if it is the late one and that one is still
    late = A.late_check(8.0, 0.001, t, flat, 1e5)
    assert A.retry_lasts(8.871, 0.002, late)["lasts"]
    assert not A.retry_lasts(8.9, 0.002, late)["lasts"]  # another value
    assert not A.retry_lasts(8.871, math.nan, late)["lasts"]  # not steady
    assert not A.retry_lasts(8.92, 0.01, A.late_check(8.0, 0.001, t, still, 1e5))["lasts"]


def test_the_late_checks_read_their_threshold_when_called(monkeypatch):
    # validation/late_rule.py replays the store with other thresholds by setting Z_LATE:
    # a check that bound it at definition would replay the atlas's own silently
    t = [5000.0 * (k + 1) for k in range(20)]
    flat = list(8.87 + 0.002 * np.random.default_rng(1).standard_normal(20))
    late = A.late_check(8.87, 0.001, t, flat, 1e5)
    early = late["late"] + 2.7 * math.hypot(0.001, late["late_err"])  # z = 2.7
    assert A.late_check(early, 0.001, t, flat, 1e5)["lasts"]
    assert A.retry_lasts(early, 0.001, late)["lasts"]
    monkeypatch.setattr(A, "Z_LATE", 2.5)
    assert not A.late_check(early, 0.001, t, flat, 1e5)["lasts"]
    assert not A.retry_lasts(early, 0.001, late)["lasts"]
    # and their error estimate (LATE_ERROR): windows correlated over several give a
    # larger error with "correlated" (grainpipe.stats.mean_with_error)
    t = [5000.0 * (k + 1) for k in range(400)]  # 200 late windows, an AR(1) of 0.8: the
    x, e = np.zeros(400), np.random.default_rng(2).standard_normal(400)  # error of their
    for k in range(1, 400):  # mean sqrt((1 + 0.8) / (1 - 0.8)) = 3 times the naive one
        x[k] = 0.8 * x[k - 1] + e[k]
    slow = list(8.87 + 0.001 * x)
    naive = A.late_check(8.87, 0.001, t, slow, 2e6)
    monkeypatch.setattr(A, "LATE_ERROR", "correlated")
    corr = A.late_check(8.87, 0.001, t, slow, 2e6)
    assert corr["late"] == naive["late"] and corr["late_err"] > 2 * naive["late_err"]
    assert corr["halves_z"] < naive["halves_z"]
    monkeypatch.setattr(A, "LATE_ERROR", "blocked")
    with pytest.raises(ValueError, match="'naive' or 'correlated'"):
        A.late_check(8.87, 0.001, t, slow, 2e6)


def test_a_site_whose_first_value_does_not_last_is_measured_from_later(tmp_path, monkeypatch):
    from grainpipe.atlas import output

    calls = []

    def fake_run_points(func, points, store, **kw):
        out = []
        for p in points:
            calls.append((func.__name__, dict(p)))
            slow = (p["mu"], p["nu"]) == (0.95, 0.95)
            if func.__name__ == "late_point":  # (0.95, 0.95) climbs to 9.45 late
                t = [100.0 * (k + 1) for k in range(10)]
                f = [9.45 if slow and x > 300 else 8.87 if slow else 5.0 for x in t]
                out.append({"point": p, "ok": True, "result": {"t": t, "flow": f}})
                continue
            late_start = p.get("t_min", 0.0) > 0
            q = 9.45 if slow and late_start else 8.87 if slow else 5.0
            out.append({"point": p, "ok": True, "result": {
                "grains": p["N"], "steady": True, "grains_per_wave": math.inf,
                "flow_rate": q, "flow_rate_err": 0.01, "t_therm": 600.0 if late_start
                else 100.0, "t_c": 1e-9}})
        return out

    _patch(monkeypatch, "run_points", fake_run_points)
    sites = [(0.95, 0.95), (0.3, 0.6)]
    res = atlas_ladder.run_asymptotic(sites, tmp_path, N0=100, N_max=400, t_run=10.0,
                                   t_therm_max=None, target_rel_err=None, warm=False,
                                   late=(1000.0, 100.0))
    slow, fast = res[(0.95, 0.95)], res[(0.3, 0.6)]
    assert not slow["late"]["lasts"] and slow["late"]["t_min"] == 500.0
    assert slow["late"]["after"]["lasts"]  # measured from t_min it agrees with the late one
    assert fast["late"]["lasts"] and "after" not in fast["late"]
    assert [lv["flow_rate"] for lv in slow["levels"]] == [9.45, 9.45]
    ladder = [p for f, p in calls if f == "atlas_point" and p["mu"] == 0.95]
    # the first point once without t_min (the check), then every level from t_min
    assert [p.get("t_min") for p in ladder] == [None, 500.0, 500.0]
    assert all("t_min" not in p for f, p in calls if f == "atlas_point" and p["mu"] == 0.3)
    lp = [p for f, p in calls if f == "late_point"]
    assert {(p["mu"], p["nu"], p["N"], p["t_end"], p["window"]) for p in lp} == {
        (0.95, 0.95, 100, 1000.0, 100.0), (0.3, 0.6, 100, 1000.0, 100.0)}
    pts = [atlas_run._json_point(mu, nu, res[(mu, nu)]) for mu, nu in sites]
    line = " ".join(output._late_lines(pts))
    assert "2 sites checked: 1 did not last ((0.95, 0.95): 8.87 -> 9.45, +6.5 %)" in line
    assert "1 of the 1 remeasured first values now agree" in line


def test_a_point_another_part_computed_is_copied_not_computed_again(tmp_path, monkeypatch):
    """The cuts and the plane share cold starts (the same key is the same computation):
    ``shared`` copies them, with their states; a warm site's level only with its state,
    and never an entry of another version or a failure."""
    from grainpipe.atlas.points import state_path
    from grainpipe.store import load_result, point_key, save_result

    computed = []

    def fake_run_points(func, points, store, compute=True, tally=None, **kw):
        out = []  # the executor's reading of a store
        for p in points:
            e = load_result(store, p)
            if tally is not None:
                key = "stored" if e is not None else "computed" if compute else "missing"
                tally[key] = tally.get(key, 0) + 1
            if e is None and not compute:
                out.append({"point": p, "ok": False, "missing": True})
                continue
            if e is None:
                computed.append((Path(store).name, p["mu"], p["N"]))
                state_path(store, point_key(p)).parent.mkdir(parents=True, exist_ok=True)
                state_path(store, point_key(p)).write_bytes(b"state")
                e = save_result(store, p, {"ok": True, "result": {
                    "grains": p["N"], "t_c": 1e-9, "steady": True, "grains_per_wave": 10.0,
                    "grains_per_wave_err": 1.0, "flow_rate": 5.0 + p["mu"] + p["N"] / 1e4,
                    "flow_rate_err": 0.1}})
            out.append(e)
        return out

    _patch(monkeypatch, "run_points", fake_run_points)
    plane, cuts = tmp_path / "plane", tmp_path / "cuts"
    ladder = {"N0": 100, "N_max": 200, "t_run": 10.0, "t_therm_max": None,
              "target_rel_err": None}
    a, b, c = (0.1, 0.5), (0.2, 0.5), (0.3, 0.9)
    first = atlas_ladder.run_asymptotic([a, b, c], plane, warm=False, **ladder)
    assert len(computed) == 6
    # b's states are gone (as in a repository's copy of the store), c's entry is old
    for N in (100, 200):
        pt = {"mu": 0.2, "nu": 0.5, "N": N, "seed": point_seed(1, 0.2, 0.5),
              "t_run": 10.0, "t_therm_max": None, "target_rel_err": None}
        state_path(plane, point_key(pt)).unlink()
    old = next(plane.glob("mu0.3_nu0.9_N100_*.json"))
    old.write_text(old.read_text().replace('"grainpipe_version": "',
                                           '"grainpipe_version": "0.0.1+'))
    computed.clear()
    # computing nothing, a report reads there what the run would adopt, and copies nothing
    tally: dict = {}
    seen = atlas_ladder.run_asymptotic([a, b, c], cuts, warm={b}, shared=(plane,),
                                    compute=False, tally=tally, **ladder)
    assert seen[a]["levels"] == first[a]["levels"] and seen[a]["pending_N"] is None
    assert seen[b]["pending_N"] == 100 and seen[c]["pending_N"] == 100
    files = tally.pop("files")
    assert tally == {"missing": 2, "stored": 2} and not computed
    # the adopted entries (a at both N) are counted by their files in the store holding them
    assert len(files) == 2 and all(str(plane) in f for f in files)
    assert not list(cuts.rglob("*"))
    res = atlas_ladder.run_asymptotic([a, b, c], cuts, warm={b}, shared=(plane,), **ladder)
    # a: both levels copied (with their states); b, warm: not without its state; c: old
    assert sorted(computed) == [("cuts", 0.2, 100), ("cuts", 0.2, 200), ("cuts", 0.3, 100)]
    assert res[a]["levels"] == first[a]["levels"]
    entry = json.loads(next(cuts.glob("mu0.1_nu0.5_N200_*.json")).read_text())
    assert entry["adopted_from"] == str(plane) and entry["point"]["save_state"].startswith(
        str(cuts))
    assert len(list((cuts / "states").glob("mu0.1_nu0.5_*.npz"))) == 2
    # without shared stores nothing is copied
    computed.clear()
    atlas_ladder.run_asymptotic([a], tmp_path / "alone", warm=False, **ladder)
    assert len(computed) == 2


def test_the_cuts_figure_marks_unconverged_points_and_other_regularisations_in_both_rows():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from grainpipe.atlas import output as O

    def point(mu, conv, q, reg=None):
        return {"mu": mu, "nu": 0.5, "N": 4000, "converged": conv, "grains_per_wave": 100 * q,
                "grains_per_wave_err": 1.0, "flow_rate": q, "flow_rate_err": 0.1,
                "t_therm": 10.0, "regularisation": reg}

    reg = {"t_c": [1e-10, 1e-6], "tc_rule": ["elastic", "mu"], "flow_rate": [7.0, 3.0],
           "grains_per_wave": [700.0, None], "depends": True}
    cut = {"name": "mu_to_0_slow", "nu": 0.5, "fit": {"exponent": math.nan},
           "points": [point(0.1, False, 50.0), point(0.2, True, 5.0, reg),
                      point(0.3, True, 4.0)]}
    fig = O._figure_cuts([cut], plt)
    for row, key in ((0, "grains_per_wave"), (1, "flow_rate")):
        lines = {ln.get_label(): ln for ln in fig.axes[row].get_lines()}
        red = next(ln for label, ln in lines.items() if label.startswith("not converged"))
        assert list(red.get_ydata()) == [cut["points"][0][key]]
        grey = sorted(float(ln.get_ydata()[0]) for ln in fig.axes[row].get_lines()
                      if ln.get_color() == "0.55")
        assert grey == sorted(v for v in reg[key] if v is not None)
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "other: t_c = 1e-06, mu rule" in legend and "asymptotic, depends on t_c" in legend
    plt.close(fig)


def test_the_plane_outlook_is_read_from_the_store(tmp_path, monkeypatch):
    from grainpipe.atlas import MODES, estimate_cost, plane_outlook, point_store

    mode = MODES["full"]
    store = point_store(tmp_path / "out", mode)
    assert plane_outlook(mode, store, 2) is None  # nothing stored: nothing said, nothing made
    assert not (tmp_path / "out").exists()
    assert "not estimated in advance" in estimate_cost(mode, 2, ("plane",), store=store)
    (store / "plane").mkdir(parents=True)
    (store / "plane" / "x.json").write_text("{}")

    def lv(N, wall):
        return {"N": N, "wall_s": wall}
    points = [
        {"mu": 0.5, "nu": 0.7, "converged": True, "reason": "", "levels": [lv(1000, 1.0)]},
        # one costly level among cheap ones: the median, 1e-3 s a grain, not the mean
        {"mu": 0.1, "nu": 0.5, "converged": False, "reason": "not computed yet at N = 8000",
         "pending_N": 8000,
         "levels": [lv(1000, 1.0), lv(2000, 2.0), lv(4000, 4000.0)]},
        # switched to 4 starts from 4000: its 4-start level cost 4 times one start's
        {"mu": 0.8, "nu": 0.85, "converged": False, "reason": "not computed yet at N = 8000",
         "pending_N": 8000,
         "scatter": {"trigger_N": 4000, "from_N": 4000, "seeds": 4},
         "levels": [lv(2000, 2.0), lv(4000, 16.0)]},
        {"mu": 0.3, "nu": 0.3, "converged": False, "reason": "not computed yet at N = 2000",
         "pending_N": 2000,
         "levels": [lv(1000, 8 * 2.0)]},
        {"mu": 0.2, "nu": 0.65, "converged": False, "reason": "failed at N = 2000: boom",
         "levels": [lv(1000, 1.0)]},
        # waiting for the late check of its last level: not a level, not in the estimate
        {"mu": 0.05, "nu": 0.5, "converged": False, "pending_N": 64000,
         "reason": "not computed yet at N = 64000 (its late check to t = 1e+06)",
         "last_late": {"N": 64000, "pending": True}, "levels": [lv(64000, 600.0)]},
    ]
    monkeypatch.setattr(atlas_run, "compute_plane",
                        lambda m, s, **kw: {"plane": points} if not kw.get("compute", True)
                        else pytest.fail("the outlook computed"))
    line = plane_outlook(mode, store, 2)
    # 1e-3 * 8000 + (mean of 1e-3, 1e-3) * 8000 * 4 + 2e-3 * 2000 * 8 = 8 + 32 + 32 s on 2;
    # at the last level's rate where higher: 1 * 8000 + 32 + 32 s, on 2 workers 1.1 hours
    assert line.startswith("1 of 6 plane sites asymptotic, 1 ended short of it, 3 still "
                           "doubling: their next level (N = 2000-8000) about 1 minute to "
                           "1.1 hours on 2 worker(s) (each site's median wall time per "
                           "grain and start over its levels, or its last level's where "
                           "higher, from its collisions at the site's median wall time "
                           "per collision where they are stored, times"), line
    assert line.endswith("; the dearest next levels (on one worker each): (0.1, 0.5) at "
                         "N = 8000 (2.2 hours), (0.8, 0.85) at N = 8000 from 4 starts "
                         "(1 minute), (0.3, 0.3) at N = 2000 from 8 starts (1 minute); "
                         "1 waits for the late check of its last level (a run to "
                         "t = 1e+06 each, not in this estimate)"), line
    assert "under a minute to 34 minutes" in plane_outlook(mode, store, 4)  # 18 s, 2016 s
    points[1]["levels"][-1]["wall_s"] = 4.0  # the last level no dearer: one value
    assert "about 1 minute on 2 worker(s)" in plane_outlook(mode, store, 2)
    points[1]["levels"][-1]["wall_s"] = 4000.0
    assert line in estimate_cost(mode, 2, ("plane",), store=store)
    assert f"plus the asymptotic plane ({line})" in estimate_cost(mode, 2, store=store)
    for p in points[1:4]:
        p["converged"] = True
    assert plane_outlook(mode, store, 2).endswith(
        "1 ended short of it, 1 waits for the late check of its last level (a run to "
        "t = 1e+06 each, not in this estimate)")
    # a stored late check to t_end prices the wait: 32000 grains to 1e6 took 640 s, 2e-8 s
    # a grain and time unit, so the 64000-grain one costs 1280 s, on 2 workers 11 minutes
    import json
    (store / "plane" / "late").mkdir()
    late = {"ok": True, "point": {"N": 32000, "t_end": 1e6}, "result": {"wall_s": 640.0}}
    (store / "plane" / "late" / "a.json").write_text(json.dumps(late))
    late["point"]["t_end"] = 1e5  # a shorter run's rate is not a late check's
    (store / "plane" / "late" / "b.json").write_text(json.dumps(late))
    (store / "plane" / "late" / "c.json.tmp").write_text("{")  # unfinished: not read
    assert plane_outlook(mode, store, 2).endswith(
        "1 waits for the late check of its last level (a run to t = 1e+06 each, about "
        "11 minutes on 2 worker(s), at each site's own late checks' wall time per grain "
        "and time unit, or the median of all stored where it has none)")
    # the waiting site's own late check at a smaller N, three times dearer a grain and
    # time unit (6e-8 s): its rate prices it, 3840 s, on 2 workers 32 minutes
    own = {"ok": True, "point": {"mu": 0.05, "nu": 0.5, "N": 16000, "t_end": 1e6},
           "result": {"wall_s": 960.0}}
    (store / "plane" / "late" / "d.json").write_text(json.dumps(own))
    assert "(a run to t = 1e+06 each, about 32 minutes on 2 worker(s)" in plane_outlook(
        mode, store, 2)
    points[5]["converged"] = True
    assert plane_outlook(mode, store, 2).endswith("none left to compute")


def test_a_resumed_estimate_counts_only_what_is_left(atlas, tmp_path, monkeypatch):
    import shutil

    from grainpipe.atlas import PARTS, estimate_cost, point_store

    out, _ = atlas
    shutil.copytree(out / "points", tmp_path / "points")
    store = point_store(tmp_path, TINY)
    files = sorted(store.rglob("*"))
    assert atlas_run.stored_parts(TINY, store, PARTS) == [
        "cuts", "transition", "regularisation", "warm"]
    assert estimate_cost(TINY, 2, ("transition", "warm"), store=store).endswith(
        "(transition, warm) (transition, warm: every point stored): nothing left to "
        "compute (the report is written again from the stored points)")
    next((store / "transition").glob("*.json")).unlink()
    assert atlas_run.stored_parts(TINY, store, PARTS) == ["cuts", "regularisation", "warm"]
    line = estimate_cost(TINY, 2, ("transition", "warm"), store=store)
    assert "(warm: every point stored): expected" in line
    assert sorted(store.rglob("*")) == [f for f in files if f.exists()]  # nothing made

    # the cuts' cost from their own ladders: a site on two cuts counted once
    def lv(N, wall):
        return {"N": N, "wall_s": wall}
    points = [{"mu": 0.3, "nu": 0.85, "converged": True, "pending_N": None,
               "levels": [lv(1000, 1.0)]},
              {"mu": 0.1, "nu": 0.5, "converged": False, "pending_N": 8000,
               "levels": [lv(2000, 120.0), lv(4000, 240.0)]}]
    monkeypatch.setattr(atlas_run, "compute_cuts",
                        lambda m, s, **kw: {"cuts": [{"points": points},
                                                     {"points": points[:1]}]}
                        if not kw.get("compute", True) else pytest.fail("computed"))
    told = atlas_run.cuts_outlook(TINY, store, 2)
    assert told.startswith("1 of 2 cut sites asymptotic, 1 still doubling: their next "
                           "level (N = 8000) about 4 minutes on 2 worker(s)"), told
    line = estimate_cost(TINY, 2, ("cuts",), store=store)
    assert f"(cuts): the cuts: {told} (a rough estimate" in line and "expected" not in line
    assert f"plus the cuts ({told})" in estimate_cost(TINY, 2, ("cuts", "transition"),
                                                       store=store)


def _without_wall(x):  # (as JSON: nan == nan there)
    def drop(x):
        if isinstance(x, dict):
            return {k: drop(v) for k, v in x.items() if k != "wall_s"}
        return [drop(v) for v in x] if isinstance(x, list) else x
    return json.dumps(drop(x), sort_keys=True)


@pytest.mark.slow
def test_ladders_by_site_on_a_pool_are_the_ladders_of_rounds(tmp_path):
    from dataclasses import replace

    from grainpipe.atlas.run import compute_plane

    mode = replace(TINY, late_check=None)
    t1, t2 = {}, {}
    rounds = compute_plane(mode, tmp_path / "rounds", workers=1, tally=t1)["plane"]
    by_site = compute_plane(mode, tmp_path / "sites", workers=2, tally=t2)["plane"]
    assert len(rounds) == 4 and any(p["levels"] for p in rounds)
    assert _without_wall(by_site) == _without_wall(rounds)
    # the files each wrote: the same points, in its own store
    w1, w2 = t1.pop("written"), t2.pop("written")
    assert {Path(f).name for f in w2} == {Path(f).name for f in w1}
    assert len(w1) == t1["computed"] and all(Path(f).exists() for f in w1 | w2)
    assert t2 == t1 and t1["computed"] > 0
    # and the store it filled is complete: read back, nothing is missing
    t3 = {}
    again = compute_plane(mode, tmp_path / "sites", compute=False, tally=t3)["plane"]
    assert _without_wall(again) == _without_wall(rounds) and not t3.get("missing")


def test_ladders_by_site_start_with_the_dearest_by_their_stored_wall_times(tmp_path,
                                                                           monkeypatch):

    # a: two stored levels, next 8000 (rate 1e-3 s per grain and start, the last 2e-3);
    # b: ended; c: nothing stored, slow by the model; d: scatter-switched to 4 starts
    stored = {
        (0.3, 0.5): {"levels": [{"grains": 1000, "wall_s": 1.0},
                                {"grains": 2000, "wall_s": 4.0}],
                     "pending_N": 8000, "converged": False},
        (0.1, 0.9): {"levels": [{"N": 1000, "wall_s": 50.0}], "pending_N": None,
                     "converged": True},
        (0.05, 0.9): {"levels": [], "pending_N": 1000, "converged": False},
        (0.5, 0.6): {"levels": [{"N": 1000, "wall_s": 1.0}], "pending_N": 2000,
                     "converged": False, "scatter": {"seeds": 4, "from_N": 2000}},
    }
    read = []

    def fake(sites, store, **kw):
        read.append(kw["compute"])
        return {s: stored[s] for s in sites}
    monkeypatch.setattr(atlas_ladder, "run_asymptotic", fake)
    ladder = {"seeds": lambda mu, nu: 1, "desc": "plane", "N0": 1000}
    cost = atlas_ladder._ladder_costs(list(stored), tmp_path, ladder)
    assert read == [False]  # it reads the store, computes nothing
    assert cost[(0.3, 0.5)] == pytest.approx(2e-3 * 8000)
    assert cost[(0.1, 0.9)] == 0.0
    assert cost[(0.5, 0.6)] == pytest.approx(1e-3 * 2000 * 4)
    # the unknown site in seconds by the median ratio of cost to the model over the others
    ratio = np.median([16.0 / atlas_levels._slowness(0.3, 0.5),
                       8.0 / atlas_levels._slowness(0.5, 0.6)])
    assert cost[(0.05, 0.9)] == pytest.approx(atlas_levels._slowness(0.05, 0.9) * ratio)
    # a site waiting for its late check, and one for its measurement from the late state,
    # priced by their runs at the stored late checks' rate (a check of 100 grains to
    # t = 1000 took 2 s: 2e-5 s a grain and time unit)
    import json
    (tmp_path / "late").mkdir()
    (tmp_path / "late" / "a.json").write_text(json.dumps(
        {"ok": True, "point": {"N": 100, "t_end": 1000.0}, "result": {"wall_s": 2.0}}))
    stored[(0.2, 0.3)] = {"levels": [{"grains": 400, "wall_s": 1.0}], "pending_N": 400,
                          "converged": False, "last_late": {"N": 400, "pending": True}}
    stored[(0.1, 0.6)] = {"levels": [{"grains": 400, "wall_s": 1.0}], "pending_N": 800,
                          "converged": False, "late_retry": {
                              "pending": True, "t_from": 500.0, "pending_late_N": 800,
                              "pending_runs": [{"N": 800, "starts": 2}]}}
    late = dict(ladder, last_late=(1000.0, 100.0, 400))
    cost = atlas_ladder._ladder_costs(list(stored), tmp_path, late)
    assert cost[(0.2, 0.3)] == pytest.approx(400 * 1000.0 * 2e-5)
    assert cost[(0.1, 0.6)] == pytest.approx((800 * 2 * 500.0 + 800 * 500.0) * 2e-5)
    stored[(0.1, 0.6)]["late_retry"]["pending_runs"][0]["from_waypoint"] = 1
    cost = atlas_ladder._ladder_costs(list(stored), tmp_path, late)  # one start from there
    assert cost[(0.1, 0.6)] == pytest.approx((800 * 1 * 500.0 + 800 * 500.0) * 2e-5)
    assert cost[(0.3, 0.5)] == pytest.approx(2e-3 * 8000)  # the others as before
    del stored[(0.2, 0.3)], stored[(0.1, 0.6)]
    # where nothing is stored, the model's order (its starts times its slowness)
    for s in stored:
        stored[s] = {"levels": [], "pending_N": 1000, "converged": False}
    many = {"seeds": lambda mu, nu: 4 if mu == 0.5 else 1, "desc": "plane"}
    cost = atlas_ladder._ladder_costs(list(stored), tmp_path, many)
    assert cost == {s: (4 if s[0] == 0.5 else 1) * atlas_levels._slowness(*s) for s in stored}


def test_the_next_level_is_priced_by_its_collisions_not_a_paused_wall_time():

    one = lambda mu, nu: 1  # noqa: E731
    # the last level's wall time is 50 times its collisions at the site's rate per
    # collision (a pause): its collisions price it, at the site's median 1e-6 s each
    levels = [{"N": 1000, "wall_s": 1.0, "events": 10 ** 6},
              {"N": 2000, "wall_s": 2.0, "events": 2 * 10 ** 6},
              {"N": 4000, "wall_s": 400.0, "events": 8 * 10 ** 6}]
    p = {"mu": 0.25, "nu": 0.4, "levels": levels, "pending_N": 8000}
    median, last = atlas_outlook._next_level_cost(p, one)
    assert median == pytest.approx(1e-3 * 8000)  # the median of 1e-3, 1e-3, 0.1 s/grain
    assert last == pytest.approx(8e6 * 1e-6 / 4000 * 8000)  # 2e-3 s a grain: longer runs
    # without collisions stored, the wall time as before
    bare = [{k: v for k, v in lv.items() if k != "events"} for lv in levels]
    assert atlas_outlook._next_level_cost(dict(p, levels=bare), one)[1] == pytest.approx(
        0.1 * 8000)
    # from several starts: per start, and the next level's starts
    four = {"mu": 0.25, "nu": 0.4, "levels": levels, "pending_N": 8000,
            "scatter": {"seeds": 4, "from_N": 4000}}
    median4, last4 = atlas_outlook._next_level_cost(four, one)
    # 4 starts measured N = 4000: 5e-4 s a grain and start, below the median 1e-3
    assert median4 == last4 == pytest.approx(1e-3 * 8000 * 4)


def test_ladders_by_site_fall_back_to_rounds_for_arguments_a_worker_cannot_get(
        tmp_path, monkeypatch):

    monkeypatch.setattr(atlas_ladder, "_by_site", lambda *a, **k: pytest.fail("by site"))
    seen = []

    def fake_run_points(func, points, store, **kw):
        seen.extend(points)
        return [{"point": p, "ok": False, "error": "boom"} for p in points]
    _patch(monkeypatch, "run_points", fake_run_points)
    res = atlas_ladder.run_asymptotic([(0.1, 0.5), (0.2, 0.5)], tmp_path, N0=100, N_max=200,
                                   t_run=10.0, t_therm_max=None, target_rel_err=None,
                                   workers=2, seeds=lambda mu, nu: 1, by_site=True)
    assert len(seen) == 2 and all("boom" in r["reason"] for r in res.values())


def test_one_site_on_two_workers_runs_by_site_with_a_helper(tmp_path, monkeypatch):
    # (by rounds, a late check of one site ran alone on one of two cores, the points
    # offered meanwhile taken by no one)
    calls = []
    monkeypatch.setattr(atlas_ladder, "_by_site", lambda sites, store, workers, *a:
                        calls.append((sites, workers)) or {s: {} for s in sites})
    kw = dict(N0=100, N_max=200, t_run=10.0, t_therm_max=None, target_rel_err=None,
              by_site=True)  # (no lambda among them: a worker must get them)
    atlas_ladder.run_asymptotic([(0.1, 0.5)], tmp_path, workers=2, **kw)
    assert calls == [([(0.1, 0.5)], 2)]
    seen = []
    _patch(monkeypatch, "run_points", lambda func, points, store, **k: seen.extend(points)
           or [{"point": p, "ok": False, "error": "boom"} for p in points])
    atlas_ladder.run_asymptotic([(0.1, 0.5)], tmp_path, workers=1, **kw)  # one worker
    assert len(calls) == 1 and len(seen) == 1


def test_the_report_says_how_much_computing_its_stored_points_took(tmp_path):
    from grainpipe.atlas import output
    from grainpipe.store import save_result, stored_wall_time

    cuts, plane = tmp_path / "cuts", tmp_path / "plane"
    for d in (cuts, plane / "late"):
        d.mkdir(parents=True)
    save_result(cuts, {"mu": 0.3, "nu": 0.9, "N": 100}, {"ok": True,
                                                          "result": {"wall_s": 3600.0}})
    save_result(plane, {"mu": 0.3, "nu": 0.9, "N": 100},  # a copy of the cuts' point
                {"ok": True, "result": {"wall_s": 3600.0}, "adopted_from": str(cuts)})
    save_result(plane / "late", {"mu": 0.2, "nu": 0.3, "N": 400, "t_end": 1e6},
                {"ok": True, "result": {"wall_s": 1800.0}})
    save_result(plane, {"mu": 0.1, "nu": 0.3, "N": 100}, {"ok": False, "error": "x"})
    compute = {"cuts": stored_wall_time(cuts), "plane": stored_wall_time(plane)}
    assert compute == {"cuts": {"points": 1, "wall_s": 3600.0},
                       "plane": {"points": 1, "wall_s": 1800.0}}
    md = output.write_atlas_md({"cuts": [], "transition": [], "plane": [],
                                "compute": compute}, tmp_path / "ATLAS.md", "tiny",
                               {}).read_text()
    assert "Computing behind this report, in all runs: at least 1.5 hours of one core" in md
    assert "cuts 1.0 hours (1 point), plane 30 minutes (1 point)." in md


def test_ladders_by_site_clear_the_offers_folders_of_runs_that_are_gone(tmp_path,
                                                                        monkeypatch):
    import subprocess
    import sys
    import tempfile


    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    gone = tmp_path / f"grainpipe-offers-{dead}-abc"
    alive = tmp_path / f"grainpipe-offers-{os.getpid()}-abc"
    other = tmp_path / "grainpipe-offers-x-abc"
    for d in (gone, alive, other):
        d.mkdir()
    (gone / "1-2.offer").write_bytes(b"")
    atlas_ladder._clear_old_offers()
    assert not gone.exists() and alive.exists() and other.exists()
