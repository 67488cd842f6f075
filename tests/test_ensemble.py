"""Ensembles: each replica's collisions, samples and state are bitwise those of its own run,
whatever it was paired with (different N, parameters, TC rule, samplers, rebases, collapse
detection, checkpoints)."""

import dataclasses
import json

import numpy as np
import pytest

from grainpipe import CollapseError, Ensemble, ParameterError, Params, Simulation
from grainpipe import _interleave as I
from grainpipe.checkpoint import STATE_ARRAYS

pytestmark = pytest.mark.timeout(240)


def _replicas():
    # different N, (mu, nu), TC model and rule, initial states; small rebase intervals
    # (many rebases) and collapse blocks in every replica
    specs = [
        (Params(N=100, mu=0.5, nu=0.9, seed=1, t_c=1e-9), {}),
        (Params(N=37, mu=0.3, nu=0.85, seed=2, t_c=1e-9, tc_rule="mu"), {"rebase_every": 500}),
        (Params(N=250, mu=0.7, nu=0.6, seed=3, t_c=1e-8), {"rebase_every": 1024}),
        (Params(N=64, mu=0.5, nu=0.9, seed=4, t_c=1e-9), {"collapse_block": 100}),
    ]
    return [Simulation(p, **o) for p, o in specs]


def _same_state(a: Simulation, b: Simulation) -> None:
    for name in (*STATE_ARRAYS, "qt", "qk"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.tobytes() == y.tobytes(), name


def _script(sim: Simulation):
    """Everything a measurement does: advance, sample with snapshots and a histogram,
    record events, step."""
    sim.run(3.0)
    hist = np.zeros((3, 16), dtype=np.int64)
    s = sim.sample(0.05, 40, snapshots=True, histogram=hist, histogram_range=(-2.0, 1.0))
    log = sim.record_events(500)
    sim.step(777)
    s2 = sim.sample(0.3, 25, window=(0.1, 0.4), cross_section=0.5)
    # snapshots at every 3rd sample only (a measurement window's): a call continued after
    # its partner stopped goes on in its rows
    s3 = sim.sample(0.05, 40, snapshots=True, snapshot_every=3, chunk=11)
    return s, hist, log, s2, s3


def test_replicas_are_bitwise_their_own_runs():
    alone = [_script(r) for r in _replicas()]
    reference = _replicas()
    for r in reference:
        _script(r)
    before = dict(I.STATS)
    ens = Ensemble(_replicas())
    together = ens.map(_script)
    assert I.STATS["paired"] > before["paired"]  # the events were interleaved
    for a, b in zip(reference, ens, strict=True):
        _same_state(a, b)
        assert a.time == b.time and a.events == b.events
    for x, y in zip(alone, together, strict=True):
        for ra, rb in ((x[0], y[0]), (x[2], y[2]), (x[3], y[3]), (x[4], y[4])):
            names = [f.name for f in dataclasses.fields(ra)]
            for name in names:
                va, vb = getattr(ra, name), getattr(rb, name)
                assert (va is None) == (vb is None), name
                if isinstance(va, np.ndarray):
                    assert va.tobytes() == vb.tobytes(), name
                else:
                    assert va == vb, name
        assert x[1].tobytes() == y[1].tobytes()
        assert x[0].positions is not None and len(x[2].time) == 500


def test_collapse_in_one_replica_leaves_the_others_exact():
    # the paper's N = 100 seed 1 without the TC model collapses at t ~ 3.6
    doomed = Params(N=100, mu=0.5, nu=0.9, seed=1, t_c=0.0)
    fine = Params(N=80, mu=0.5, nu=0.9, seed=5, t_c=1e-9)
    solo = Simulation(fine).run(20.0)
    with pytest.raises(CollapseError) as alone:
        Simulation(doomed).run(20.0)
    ens = Ensemble.from_params([doomed, fine])
    with pytest.raises(CollapseError) as together:
        ens.run(20.0)
    assert together.value.time == alone.value.time
    assert together.value.events == alone.value.events
    _same_state(solo, ens[1])


def test_checkpoints_resume_bitwise(tmp_path):
    straight = _replicas()
    for r in straight:
        r.run(4.0)
    ens = Ensemble(_replicas()).run(1.5)
    paths = ens.save([tmp_path / f"r{i}.npz" for i in range(len(ens))])
    resumed = Ensemble.load(paths).advance([2.5, 2.5, 2.5, 2.5])
    for a, b in zip(straight, resumed, strict=True):
        _same_state(a, b)
    assert list(resumed.times) == [4.0] * 4


def test_ensemble_input_errors():
    with pytest.raises(ParameterError, match="at least one"):
        Ensemble([])
    sim = Simulation(Params(N=10, mu=0.5, nu=0.9, seed=1))
    with pytest.raises(ParameterError, match="twice"):
        Ensemble([sim, sim])
    with pytest.raises(ParameterError, match="Simulation objects"):
        Ensemble([sim, "x"])
    with pytest.raises(ParameterError, match="2 values for 1"):
        Ensemble([sim]).run([1.0, 2.0])


def test_an_exception_reaches_the_caller_after_the_others_finish():
    from grainpipe.ensemble import interleaved

    sims = [Simulation(Params(N=50, mu=0.5, nu=0.9, seed=s, t_c=1e-9)) for s in (1, 2, 3)]

    def boom():
        sims[0].run(1.0)
        raise ValueError("boom")

    with pytest.raises(ValueError, match="boom"):
        interleaved([boom, lambda: sims[1].run(5.0), lambda: sims[2].run(5.0)])
    assert sims[1].time == 5.0 and sims[2].time == 5.0


def test_pairing_waits_for_a_partner_of_the_same_physics():
    il = I.Interleaver(3)
    a, b, c = I._Call((), 0), I._Call((), 8), I._Call((), 0)
    il._pending = [a, b]
    assert il._batch() is None  # a third worker may still bring a partner
    il._pending = [a, b, c]
    assert il._batch() == [a, c]
    il._pending = [b]
    il._live = 1
    assert il._batch() == [b]  # nobody else can come: alone
    # a call taking snapshots runs alone, and is nobody's partner
    snap = [None] * len(I._PARAMS)
    snap[I._IX["snap_x"]] = np.zeros((4, 10))
    snap[I._IX["hist"]] = np.zeros((3, 0), dtype=np.int64)
    heavy = I._Call(tuple(snap), 0)
    il._live = 3
    il._pending = [heavy, a]
    assert il._batch() == [heavy]
    il._pending = [a, heavy]
    assert il._batch() is None


def test_continued_calls_take_up_where_they_stopped():
    # the arguments of a stopped sampling call continue at its next sample
    out = [np.zeros(5) for _ in range(6)]
    snap = [np.zeros((0, 3))] * 3
    args = [None] * len(I._PARAMS)
    args[I._IX["n_samples"]] = np.int64(5)
    args[I._IX["k0"]] = np.int64(1)
    args[I._IX["snap_every"]], args[I._IX["snap_phase"]] = np.int64(1), np.int64(0)
    for name, arr in zip(I._SAMPLE_OUT, out + snap, strict=True):
        args[I._IX[name]] = arr
    rest = I._continued(tuple(args), 100, 2)
    assert rest[I._IX["k0"]] == 3 and rest[I._IX["n_samples"]] == 3
    assert rest[I._IX["out_t"]].base is out[0] and len(rest[I._IX["out_t"]]) == 3
    # snapshots every 3rd sample, at samples 1, 4, 7, ... (phase 1): of samples 1 ... 5,
    # stopped after 2 (1 and 2 taken), one row is filled; after 4 (1 ... 4), two
    args[I._IX["snap_every"]], args[I._IX["snap_phase"]] = np.int64(3), np.int64(1)
    for name in I._SAMPLE_OUT[6:]:
        args[I._IX[name]] = np.zeros((2, 3))
    for ks, rows in ((2, 1), (4, 2), (0, 0)):
        rest = I._continued(tuple(args), 100, ks)
        assert rest[I._IX["snap_x"]].shape[0] == 2 - rows
        assert rest[I._IX["out_t"]].shape[0] == 5 - ks


def test_batches_group_points_by_size(monkeypatch):
    from grainpipe.executor import _batches, batch_size

    pts = [{"N": 100}] * 5 + [{"N": 10**6}] * 2 + [{"N_max": 4000}] * 2 + [{"other": 1}]
    assert _batches([0, 1, 2], pts) == [[0], [1], [2]]  # by default every point alone
    monkeypatch.setenv("GRAINPIPE_REPLICAS", "4")
    assert batch_size(pts[0]) == 4 and batch_size(pts[5]) == 1 and batch_size(pts[9]) == 1
    assert _batches(list(range(10)), pts) == [[0, 1, 2, 3], [4], [5], [6], [7, 8], [9]]
    for bad in ("many", "0"):
        monkeypatch.setenv("GRAINPIPE_REPLICAS", bad)
        with pytest.raises(ParameterError, match="GRAINPIPE_REPLICAS"):
            batch_size(pts[0])


def test_a_batched_sweep_stores_what_points_run_alone_store(tmp_path, monkeypatch):
    from grainpipe.executor import run_points
    from grainpipe.points import measure_point

    pts = [{"mu": mu, "nu": 0.85, "N": 60, "rho": 100.0, "g": 0.01, "seed": 1,
            "t_run": 100.0, "t_c": 1e-9} for mu in (0.3, 0.5, 0.7)]
    monkeypatch.setenv("GRAINPIPE_REPLICAS", "3")
    before = I.STATS["paired"]
    together = run_points(measure_point, pts, tmp_path / "a", workers=1, progress=False)
    assert I.STATS["paired"] > before
    monkeypatch.setenv("GRAINPIPE_REPLICAS", "1")
    alone = run_points(measure_point, pts, tmp_path / "b", workers=1, progress=False)
    for a, b in zip(together, alone, strict=True):
        assert a["ok"] and b["ok"]
        ra = {k: v for k, v in a["result"].items() if k != "wall_s"}
        rb = {k: v for k, v in b["result"].items() if k != "wall_s"}
        assert json.dumps(ra, sort_keys=True) == json.dumps(rb, sort_keys=True)
