"""Resumable atlas points: a point interrupted in its run to t_from, its thermalization or
its measurement and run again gives the uninterrupted point's result (grainpipe.resume)."""

import json
import math

import numpy as np
import pytest

from grainpipe import Params, Simulation
from grainpipe import resume as R
from grainpipe.atlas.points import atlas_point
from grainpipe.stats import BlockedSeries

KW = {"mu": 0.3, "nu": 0.85, "N": 60, "seed": 3, "t_run": 100.0, "t_therm_max": 3000.0,
      "waves": True, "density": False}


class Stop(BaseException):
    """An interruption (as KeyboardInterrupt: not an error of the run)."""


def _same(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for k in a:
        if k == "wall_s":
            continue
        same = a[k] == b[k] or (isinstance(a[k], float) and math.isnan(a[k])
                                and math.isnan(b[k]))
        assert same, (k, a[k], b[k])


def _interrupted(monkeypatch, when):
    """Checkpoints saved at every offer, the run stopped right after the save ``when``
    picks (``when(k, state)``, k counting from 1)."""
    real = R.Checkpoints.save
    count = [0]

    def save(self, sim, state, arrays=None):
        real(self, sim, state, arrays)
        count[0] += 1
        if when(count[0], state):
            raise Stop

    monkeypatch.setattr(R, "INTERVAL_S", 0.0)
    monkeypatch.setattr(R.Checkpoints, "save", save)
    return count


@pytest.mark.parametrize(("extra", "stop"), [
    (extra, stop) for extra in ({}, {"t_from": 700.0}, {"t_min": 700.0})
    for stop in ("first", "third", "thermalized", "pre") if extra or stop != "pre"] + [
    # stopped in a later measurement window (an error target too strict for the first)
    ({"target_rel_err": 0.002}, "window"), ({"t_from": 700.0, "target_rel_err": 0.002},
                                            "window")])
def test_an_interrupted_point_resumes_to_the_same_result(tmp_path, monkeypatch, extra, stop):
    ref = atlas_point(**KW, **extra, save_state=str(tmp_path / "ref.npz"))
    assert not list(tmp_path.glob("ref.*.npz"))  # its checkpoints are gone
    assert stop != "window" or ref["windows"] >= 2
    when = {"first": lambda k, s: k == 1, "third": lambda k, s: k == 3,
            "thermalized": lambda k, s: s["phase"] == "thermalized",
            "pre": lambda k, s: s["phase"] == "pre",
            "window": lambda k, s: s["phase"] == "window" and s["windows"] == ref["windows"]
            }[stop]
    count = _interrupted(monkeypatch, when)
    path = str(tmp_path / "point.npz")
    with pytest.raises(Stop):
        atlas_point(**KW, **extra, save_state=path)
    saved = json.loads(str(np.load(tmp_path / "point.state.npz")["meta"]))
    assert saved["state"]["phase"] == {"first": "pre" if extra else "thermalize",
                                       "third": saved["state"]["phase"],
                                       "thermalized": "thermalized", "pre": "pre",
                                       "window": "window"}[stop]
    monkeypatch.setattr(R.Checkpoints, "save", lambda self, *a, **k: None)  # no more stops
    loads = []
    real_load = Simulation.load
    monkeypatch.setattr(Simulation, "load",
                        classmethod(lambda cls, p: loads.append(p) or real_load(p)))
    again = atlas_point(**KW, **extra, save_state=path)
    assert loads, "the second run did not resume"
    _same(ref, again)
    assert count[0] >= 1
    assert not list(tmp_path.glob("point.*.npz"))  # finished: its checkpoints are removed
    assert (tmp_path / "point.npz").exists()  # (its final state is kept)


def test_a_checkpoint_of_another_point_is_not_resumed_from(tmp_path, monkeypatch):
    _interrupted(monkeypatch, lambda k, s: k == 2)
    path = str(tmp_path / "point.npz")
    with pytest.raises(Stop):
        atlas_point(**KW, save_state=path)
    monkeypatch.undo()
    assert (tmp_path / "point.sim.npz").exists()
    other = KW | {"seed": 4}
    _same(atlas_point(**other), atlas_point(**other, save_state=path))
    # nor one whose two files are not of the same moment (a crash between the writes)
    ck = R.Checkpoints(tmp_path / "x", {"a": 1}, interval_s=0.0)
    sim = Simulation(Params(N=20, mu=0.5, nu=0.8, seed=1)).run(10.0)
    ck.save(sim, {"phase": "pre", "start": "cold"})
    assert ck.load() is not None
    sim.run(20.0).save(ck.sim_path)
    assert ck.load() is None
    assert R.Checkpoints(tmp_path / "x", {"a": 2}).load() is None  # another identity


def test_a_blocked_series_is_rebuilt_from_its_state():
    rng = np.random.default_rng(2)
    a = BlockedSeries(8)
    a.extend(rng.standard_normal(37))
    b = BlockedSeries.from_state(json.loads(json.dumps(
        {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in a.state().items()})))
    more = rng.standard_normal(101)
    a.extend(more)
    b.extend(more)
    assert a.block == b.block and a.n_raw == b.n_raw
    np.testing.assert_array_equal(a.values, b.values)


def test_sampling_goes_on_from_an_origin_at_the_same_times():
    P = Params(N=40, mu=0.4, nu=0.8, seed=5)
    whole = Simulation(P).sample(0.5, 30)
    sim = Simulation(P)
    head = next(sim.iter_samples(0.5, 30, chunk=7))  # 7 samples, then stopped
    rest = list(sim.iter_samples(0.5, 30, origin=(0.0, len(head.time))))
    np.testing.assert_array_equal(np.concatenate([head.time, *[r.time for r in rest]]),
                                  whole.time)
    np.testing.assert_array_equal(np.concatenate([head.momentum,
                                                  *[r.momentum for r in rest]]),
                                  whole.momentum)
    with pytest.raises(Exception, match="origin's sample count"):
        next(Simulation(P).iter_samples(0.5, 3, origin=(0.0, 5)))


def test_a_thermalization_resumed_inside_a_window_is_the_uninterrupted_one(tmp_path):
    from grainpipe.steady import thermalize

    P = Params(N=80, mu=0.3, nu=0.85, rho=100.0, g=0.01, seed=7)
    kw = {"t_max": 4000.0, "chunk": 37}  # windows of 125-250 samples: several calls each
    whole_sim = Simulation(P)
    whole = thermalize(whole_sim, **kw)
    for stop_at in (1, 4, 9):
        seen = [0]
        sim = Simulation(P)

        def checkpoint(make, sim=sim, seen=seen, stop_at=stop_at):
            seen[0] += 1
            if seen[0] == stop_at:
                state, arrays = make()
                assert 0 < state["window_done"]  # (inside or at the end of a window)
                sim.save(tmp_path / "sim.npz")
                (tmp_path / "state.json").write_text(json.dumps(
                    [state, {k: v.tolist() for k, v in arrays.items()}]))
                raise Stop

        with pytest.raises(Stop):
            thermalize(sim, checkpoint=checkpoint, **kw)
        state, arrays = json.loads((tmp_path / "state.json").read_text())
        again_sim = Simulation.load(tmp_path / "sim.npz")
        again = thermalize(again_sim, resume=(state, {k: np.array(v) for k, v in
                                                      arrays.items()}), **kw)
        assert again == whole, stop_at
        assert again_sim.events == whole_sim.events
        np.testing.assert_array_equal(again_sim.positions, whole_sim.positions)


def test_a_point_that_fails_leaves_no_checkpoint(tmp_path, monkeypatch):
    from grainpipe import experiment

    def collapse(*a, **k):
        raise RuntimeError("a collapse, say")

    monkeypatch.setattr(R, "INTERVAL_S", 0.0)
    monkeypatch.setattr(experiment, "measurement_drifts", collapse)  # after thermalizing
    with pytest.raises(RuntimeError):
        atlas_point(**KW, save_state=str(tmp_path / "states" / "p.npz"))
    assert (tmp_path / "states").is_dir() and not list((tmp_path / "states").iterdir())


KILLED = """
import sys
from grainpipe import resume
resume.INTERVAL_S = 0.0
from grainpipe.atlas.points import atlas_point
atlas_point(0.25, 0.4, 400, seed=3, t_run=100.0, t_therm_max=6e4, waves=True,
            density=False, save_state=sys.argv[1])
"""


def test_a_point_killed_with_sigkill_resumes_to_the_same_result(tmp_path, monkeypatch):
    import os
    import signal
    import subprocess
    import sys
    import time

    kw = {"mu": 0.25, "nu": 0.4, "N": 400, "seed": 3, "t_run": 100.0, "t_therm_max": 6e4,
          "waves": True, "density": False}
    path = tmp_path / "p.npz"
    proc = subprocess.Popen([sys.executable, "-c", KILLED, str(path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    state = tmp_path / "p.state.npz"
    deadline = time.time() + 120
    phase = None
    while time.time() < deadline and proc.poll() is None:
        try:
            phase = json.loads(str(np.load(state)["meta"]))["state"]["phase"]
        except (OSError, ValueError, KeyError):
            phase = None
        if phase == "thermalize":
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert phase == "thermalize", "the run ended before it could be killed in its search"
    ref = atlas_point(**kw)
    loads = []
    real_load = Simulation.load
    monkeypatch.setattr(Simulation, "load",
                        classmethod(lambda cls, p: loads.append(p) or real_load(p)))
    again = atlas_point(**kw, save_state=str(path))
    assert loads == [tmp_path / "p.sim.npz"]  # it went on from the killed run's checkpoint
    _same(ref, again)
    assert not list(tmp_path.glob("p.*.npz"))


def test_an_interrupted_late_run_resumes_to_the_same_windows(tmp_path, monkeypatch):
    from grainpipe.atlas.points import late_point

    kw = {"mu": 0.25, "nu": 0.4, "N": 100, "seed": 3, "t_end": 2000.0, "window": 100.0}
    ref = late_point(**kw)
    _interrupted(monkeypatch, lambda k, s: k == 7)
    stem = str(tmp_path / "late")
    with pytest.raises(Stop):
        late_point(**kw, checkpoint=stem)
    saved = json.loads(str(np.load(tmp_path / "late.state.npz")["meta"]))["state"]
    assert len(saved["flows"]) == 7
    monkeypatch.undo()
    again = late_point(**kw, checkpoint=stem)
    assert again["t"] == ref["t"] and again["flow"] == ref["flow"]
    assert again["events"] == ref["events"]
    assert not list(tmp_path.glob("late.*"))


def test_a_late_point_s_checkpoint_is_no_part_of_its_key():
    from grainpipe.store import point_key

    pt = {"mu": 0.2, "nu": 0.4, "N": 100, "seed": 1, "t_end": 1e5, "window": 5000.0}
    assert point_key(pt | {"checkpoint": "/somewhere/states/x"}) == point_key(pt)
    assert point_key(pt | {"extend": "/a/x.end", "waypoint": "/a/x.npz"}) == point_key(pt)


def test_a_longer_late_run_goes_on_from_the_end_of_a_shorter_one(tmp_path, monkeypatch):
    from grainpipe.atlas.points import late_point, load_waypoint

    kw = {"mu": 0.25, "nu": 0.4, "N": 100, "seed": 3, "window": 100.0}
    ref = late_point(**kw, t_end=2000.0)
    stem = str(tmp_path / "x.end")
    short = late_point(**kw, t_end=1000.0, extend=stem)
    assert short["flow"] == ref["flow"][:10]
    assert R.in_flight(tmp_path) == []  # a kept end is not a run in flight
    loads = []
    real_load = Simulation.load
    monkeypatch.setattr(Simulation, "load",
                        classmethod(lambda cls, p: loads.append(p) or real_load(p)))
    wp = tmp_path / "x.waypoint.npz"
    long = late_point(**kw, t_end=2000.0, extend=stem, waypoint=str(wp))
    assert loads == [tmp_path / "x.end.sim.npz"]  # it went on from the shorter one's end
    assert long["t"] == ref["t"] and long["flow"] == ref["flow"]
    assert long["events"] == ref["events"]
    # its waypoint at t_end / 2 is the shorter run's end, which it started from
    params = Params(N=100, mu=0.25, nu=0.4, rho=100.0, g=0.01, seed=3)
    x, v = load_waypoint(wp, params, 1000.0)
    x0, v0 = Simulation(params).run(1000.0).state
    assert np.array_equal(x, x0) and np.array_equal(v, v0)
    # a shorter run again neither goes on from the longer end nor cuts it short
    assert late_point(**kw, t_end=1000.0, extend=stem)["flow"] == ref["flow"][:10]
    end = R.Checkpoints(stem, {"late": True, **kw, "rho": 100.0, "g": 0.01, "t_c": 1e-9,
                               "tc_rule": "elastic", "mu_law": "constant",
                               "nu_law": "constant", "drag": "0", "masses": "equal"}).load()
    assert end is not None and len(end[1]["flows"]) == 20
    # another window is another trajectory's record: not gone on from
    loads.clear()
    late_point(**(kw | {"window": 200.0}), t_end=2000.0, extend=stem)
    assert loads == []


def test_the_checkpoints_in_flight_are_listed_and_said(tmp_path):
    from grainpipe.atlas import _say_in_flight

    sim = Simulation(Params(N=20, mu=0.5, nu=0.8, seed=1)).run(10.0)
    R.Checkpoints(tmp_path / "plane" / "states" / "a", {"mu": 0.2, "nu": 0.3, "N": 20}).save(
        sim, {"phase": "window", "windows": 2})
    R.Checkpoints(tmp_path / "plane" / "late" / "states" / "b",
                  {"late": True, "mu": 0.1, "nu": 0.6, "N": 20}).save(sim, {"phase": "late"})
    (tmp_path / "plane" / "states" / "c.state.npz").write_bytes(b"damaged")
    import os

    os.utime(tmp_path / "plane" / "states" / "a.state.npz", (1e9, 1e9))  # the older one
    runs = R.in_flight(tmp_path)
    assert [(r["identity"]["mu"], r["phase"], r["time"]) for r in runs] == [
        (0.2, "window", sim.time), (0.1, "late", sim.time)]
    assert runs[0]["path"] == tmp_path / "plane" / "states" / "a"
    said = []
    _say_in_flight(tmp_path, said.append)
    assert len(said) == 1 and said[0].startswith("atlas: 2 point(s) have checkpoints")
    assert "(0.2, 0.3) N = 20 point (window, saved " in said[0]
    assert "(0.1, 0.6) N = 20 late check (late, saved " in said[0]
    said.clear()
    _say_in_flight(tmp_path / "nothing", said.append)
    assert said == []
