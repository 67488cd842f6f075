"""The point store: resumable, crash-safe, order-independent."""

import json

import pytest

from grainpipe import ParameterError
from grainpipe.executor import run_points
from grainpipe.store import load_result, point_key, point_seed

CALLS = []


def square(x: float, fail: bool = False) -> dict:
    CALLS.append(x)
    if fail:
        raise ValueError(f"bad point {x}")
    return {"y": x * x, "inf": float("inf")}


def test_results_persist_and_rerun_skips_finished_points(tmp_path):
    CALLS.clear()
    points = [{"x": float(i)} for i in range(5)]
    out = run_points(square, points, tmp_path, workers=1, progress=False)
    assert [e["result"]["y"] for e in out] == [0, 1, 4, 9, 16]
    assert out[0]["result"]["inf"] == float("inf")
    assert len(CALLS) == 5 and len(list(tmp_path.glob("*.json"))) == 5
    again = run_points(square, [*points, {"x": 7.0}], tmp_path, workers=1, progress=False)
    assert len(CALLS) == 6  # only the new point ran
    assert [e["result"]["y"] for e in again] == [0, 1, 4, 9, 16, 49]


def test_failed_points_are_recorded_and_do_not_stop(tmp_path):
    points = [{"x": 1.0}, {"x": 2.0, "fail": True}, {"x": 3.0}]
    out = run_points(square, points, tmp_path, workers=1, progress=False)
    assert [e["ok"] for e in out] == [True, False, True]
    assert "bad point 2.0" in out[1]["error"]


def test_parallel_and_serial_give_the_same_results(tmp_path):
    points = [{"x": float(i)} for i in range(6)]
    a = run_points(square, points, tmp_path / "a", workers=2, progress=False)
    b = run_points(square, points, tmp_path / "b", workers=1, progress=False)
    assert [e["result"] for e in a] == [e["result"] for e in b]


def test_damaged_entry_is_moved_aside_not_lost(tmp_path):
    p = {"x": 2.0}
    run_points(square, [p], tmp_path, workers=1, progress=False)
    path = tmp_path / f"{point_key(p)}.json"
    path.write_text("{not json")
    assert load_result(tmp_path, p) is None
    assert path.with_suffix(".damaged").read_text() == "{not json"
    out = run_points(square, [p], tmp_path, workers=1, progress=False)
    assert out[0]["result"]["y"] == 4 and json.loads(path.read_text())["ok"]


def test_keys_and_seeds_depend_only_on_the_point():
    assert point_key({"mu": 0.3, "nu": 0.5, "N": 10}) == point_key({"N": 10, "nu": 0.5,
                                                                   "mu": 0.3})
    assert point_key({"mu": 0.3, "nu": 0.5}) != point_key({"mu": 0.3, "nu": 0.6})
    assert point_seed(1, 0.3, 0.5) == point_seed(1, 0.3, 0.5) != point_seed(2, 0.3, 0.5)
    with pytest.raises(ParameterError, match="workers"):
        run_points(square, [{"x": 1.0}], "/tmp", workers=0)


def test_asymptotic_point_doubles_N_until_converged():
    from grainpipe.points import asymptotic_point

    gas = asymptotic_point(0.8, 0.3, N0=40, N_max=160, t_run=200.0, tol=0.2)
    assert gas["grains_per_wave"] == float("inf")
    assert gas["converged"] and gas["N_used"] == 80  # two N with no wave and equal flow
    assert gas["N_w_history"] == "inf,inf"
    capped = asymptotic_point(0.3, 0.85, N0=40, N_max=80, t_run=100.0, tol=1e-6)
    assert capped["N_used"] == 80 and not capped["converged"]  # budget reached first
    assert len(capped["N_w_history"].split(",")) == 2


@pytest.mark.parametrize("stored_version", ["0.0.1", None])
def test_points_of_another_version_are_recomputed_never_mixed(tmp_path, stored_version):
    from grainpipe import GrainpipeWarning, __version__

    CALLS.clear()
    points = [{"x": float(i)} for i in range(3)]
    run_points(square, points, tmp_path, workers=1, progress=False)
    path = tmp_path / f"{point_key(points[1])}.json"
    entry = json.loads(path.read_text())
    assert entry["grainpipe_version"] == __version__
    if stored_version is None:  # a store written before versions were recorded
        del entry["grainpipe_version"]
    else:
        entry["grainpipe_version"] = stored_version
    entry["result"]["y"] = -1.0  # what the old version "found"
    path.write_text(json.dumps(entry))
    CALLS.clear()
    with pytest.warns(GrainpipeWarning, match="1 stored point.*another version.*recomputing"):
        out = run_points(square, points, tmp_path, workers=1, progress=False)
    assert CALLS == [1.0] and out[1]["result"]["y"] == 1.0
    assert json.loads(path.read_text())["grainpipe_version"] == __version__
    # accepted explicitly, an old point is used as it is, and the warning says so
    path.write_text(json.dumps(entry))
    CALLS.clear()
    with pytest.warns(GrainpipeWarning, match="used as they are"):
        out = run_points(square, points, tmp_path, workers=1, progress=False,
                         accept_old=True)
    assert CALLS == [] and out[1]["result"]["y"] == -1.0
    assert out[1].get("grainpipe_version") == stored_version
