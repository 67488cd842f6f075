"""validation/lattice_stability.py: the time to one shock of a snapshot series, and a
tiled lattice that starts as k equal shocks."""

import importlib.util
import math
import sys
from pathlib import Path

import pytest

_dir = Path(__file__).resolve().parents[1] / "validation"
sys.path.insert(0, str(_dir))
_spec = importlib.util.spec_from_file_location("lattice_stability",
                                               _dir / "lattice_stability.py")
LS = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(LS)


def _snaps(counts):
    return [{"t": 10.0 * i, "shocks": [c, c, c]} for i, c in enumerate(counts)]


def test_t_merge_is_the_first_snapshot_after_the_last_with_several_shocks():
    assert LS.t_merge(_snaps([4, 3, 2, 1, 1]), 1) == 30.0
    assert LS.t_merge(_snaps([4, 2, 1, 2, 1]), 1) == 40.0  # a split and a merge again
    assert LS.t_merge(_snaps([4, 1, 1]), 1) == 10.0  # merged before the first snapshot
    assert math.isinf(LS.t_merge(_snaps([4, 3, 2, 2]), 1))  # censored
    assert LS.t_merge(_snaps([1, 1]), 1) == 0.0
    assert math.isinf(LS.t_merge(_snaps([4, 30, 0]), 1))  # no shock found is not one
    assert LS.t_merge(_snaps([4, 0, 2, 1]), 1) == 30.0


def test_a_tiled_one_shock_state_starts_as_k_equal_shocks(tmp_path):
    job = {"mu": 0.1, "nu": 0.3, "n": 300, "copies": 3, "eps": 1e-3, "noise": 0,
           "t_end": 2000.0, "window": 500.0, "snap_every": 500.0, "t_prep": 50.0 * 300,
           "path": str(tmp_path / "lattice.json")}
    r = LS.one(job)
    assert r["prep_counts"][-3:] == [1, 1, 1]  # the state tiled is one shock
    assert r["N"] == 900 and r["snapshots"][0]["shocks"] == [3, 3, 3]
    assert r["R"][0] == pytest.approx(1 / math.sqrt(3), rel=0.1)
    assert len(r["R"]) == 4 and r["t"][-1] == 2000.0
    assert LS.one(job) == r  # kept: read back, not run again
    (row,) = LS.analyse([r])
    assert row["lattice_R"] == pytest.approx(1 / math.sqrt(3))
    assert row["shocks_start"] == [3, 3, 3]


def test_watch_records_every_window_and_keeps_what_it_measured_before_a_collapse():
    from _study import watch

    from grainpipe import CollapseError, Params, Simulation

    sim = Simulation(Params(N=200, mu=0.3, nu=0.85, rho=100, g=0.01, seed=3))
    rec = watch(sim, 1000.0, 250.0, 500.0, lambda s: {"events": int(s.events)})
    assert rec["t"] == [250.0, 500.0, 750.0, 1000.0] and len(rec["R"]) == 4
    assert [s["t"] for s in rec["snapshots"]] == [500.0, 1000.0]
    assert rec["snapshots"][0]["events"] < rec["snapshots"][1]["events"]
    assert all(0 < r < 1 for r in rec["R"])  # a gas of waves falls slower than one shock

    calls = []

    def snapshot(s):
        calls.append(s.time)
        if len(calls) == 2:
            raise CollapseError(time=s.time, events=int(s.events), grains=(0, 1), span=1e-7,
                                typical_span=1.0, block=10000)  # stands in for a collapse
        return {}

    record = {"t": [], "R": [], "snapshots": []}
    with pytest.raises(CollapseError):
        watch(Simulation(Params(N=200, mu=0.3, nu=0.85, rho=100, g=0.01, seed=3)),
              1000.0, 250.0, 250.0, snapshot, record)
    assert record["t"] == [250.0, 500.0] and len(record["snapshots"]) == 1


def _kept(tmp_path, name, N, t_c, R, shocks, collapses=()):
    import json

    t = [1000.0 * (i + 1) for i in range(len(R))]
    r = {"mu": 0.2, "nu": 0.45, "n": N // 4, "copies": 4, "eps": 1e-3, "noise": 0,
         "t_end": t[-1], "N": N, "t_c": t_c, "collapses": list(collapses), "t": t, "R": R,
         "snapshots": [{"t": 0.0, "shocks": [4, 4, 4]},
                       {"t": t[-1], "shocks": [shocks] * 3}]}
    (tmp_path / "runs").mkdir(exist_ok=True)
    (tmp_path / "runs" / name).write_text(json.dumps(r))


def test_by_t_c_reads_the_settled_flow_rate_of_every_kept_lattice(tmp_path):
    import argparse

    N = 400  # t > N / 4 = 100: every window of these runs counts
    R = [0.2, 0.3] * 20  # 40 windows of 1000 > 20 N = 8000
    _kept(tmp_path, "lattice_mu_a.json", N, 1e-8, R, 5)
    # the same run asked for at 1e-9, collapsed, gone on at 1e-8: counted once
    _kept(tmp_path, "lattice_mu_b.json", N, 1e-8, R, 5, [{"t": 10.0, "t_c": 1e-9}])
    _kept(tmp_path, "lattice_mu_c.json", N, 1e-7, [1.0] * 40, 1)  # merged into one shock
    _kept(tmp_path, "lattice_mu_d.json", 2 * N, 1e-7, R[:10], 3)  # to 12.5 N < 20 N: no mean
    args = argparse.Namespace(sites=[(0.2, 0.45)], min_total=N, out=str(tmp_path / "o"))
    d = LS.by_t_c(args)
    assert len(d["runs"]) == 3
    one = math.sqrt(0.01 * 100 * N / 2)
    a = next(r for r in d["runs"] if r["t_c"] == 1e-8)
    assert a["F"] == pytest.approx(0.25 * one) and a["F_halves"] == pytest.approx([0.25 * one] * 2)
    assert a["F_err"] == pytest.approx(0.0, abs=1e-12) and not a["merged"]
    c = next(r for r in d["runs"] if r["t_c"] == 1e-7 and r["N"] == N)
    assert c["merged"] and c["F"] == pytest.approx(one)
    assert [(g["N"], g["t_c"], g["lattices"]) for g in d["lattices"]] == [(N, 1e-8, 1)]
    assert d["fits"] == []  # one t_c: nothing to fit
    assert LS.by_t_c(argparse.Namespace(sites=[(0.2, 0.45)], min_total=N + 1,
                                        out=str(tmp_path / "o")))["lattices"] == []


def test_by_t_c_fits_the_power_law_of_lattices_at_three_t_c(tmp_path):
    import argparse

    N = 400
    for i, t_c in enumerate((1e-8, 1e-7, 1e-6)):
        base = 0.3 * (t_c / 1e-8) ** -0.2
        _kept(tmp_path, f"lattice_mu_{i}.json", N, t_c,
              [base * (1 + 0.01 * math.sin(w)) for w in range(40)], 6)
    d = LS.by_t_c(argparse.Namespace(sites=[(0.2, 0.45)], min_total=N,
                                     out=str(tmp_path / "o")))
    (fit,) = d["fits"]
    assert fit["N"] == N and fit["range"] == [1e-8, 1e-6]
    assert fit["exponent"] == pytest.approx(0.2, abs=0.005)
    assert [g["grains_per_shock"] for g in d["lattices"]] == pytest.approx(
        [2 * g["F_mean"] ** 2 for g in d["lattices"]])  # g rho = 1 here
