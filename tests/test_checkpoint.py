"""Exact checkpoints, reproducibility by seed, and errors on damaged or foreign files."""

import json
import zipfile

import numpy as np
import pytest

from grainpipe import CheckpointError, Params, Simulation
from grainpipe import checkpoint as checkpoint_module

P = Params(N=60, mu=0.5, nu=0.8, seed=11, t_c=1e-9)


def _same_future(a: Simulation, b: Simulation, n: int = 50_000):
    la, lb = a.record_events(n), b.record_events(n)
    np.testing.assert_array_equal(la.time, lb.time)
    np.testing.assert_array_equal(la.pair, lb.pair)
    np.testing.assert_array_equal(la.v_upper, lb.v_upper)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)


def test_seeded_runs_are_reproducible():
    _same_future(Simulation(P), Simulation(P))
    other = Simulation(P.replace(seed=12)).record_events(10)
    assert not np.array_equal(other.time, Simulation(P).record_events(10).time)


@pytest.mark.parametrize("stop", ["event", "time"])
def test_checkpoint_resume_has_the_identical_future(tmp_path, stop):
    sim = Simulation(P)
    if stop == "event":
        sim.step(123_457)
    else:
        sim.run(777.25)  # between two collisions
    path = sim.save(tmp_path / "state.gpck")
    resumed = Simulation.load(path)
    assert resumed.time == sim.time and resumed.events == sim.events
    assert resumed.params == sim.params
    _same_future(sim, resumed)


def test_run_split_anywhere_gives_the_same_events():
    whole = Simulation(P).run(500.0)
    split = Simulation(P)
    for t in np.linspace(0.3, 500.0, 37):
        split.run(float(t))
    assert split.events == whole.events
    _same_future(whole, split, 10_000)


def test_save_is_atomic_and_leaves_no_temporary_files(tmp_path, monkeypatch):
    sim = Simulation(P).step(1000)
    path = sim.save(tmp_path / "c.gpck")
    before = path.read_bytes()
    sim.step(1000)

    def broken_savez(fh, **arrays):
        fh.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(checkpoint_module.np, "savez", broken_savez)
    with pytest.raises(CheckpointError, match="disk full"):
        sim.save(path)
    assert path.read_bytes() == before  # the old checkpoint survived
    assert [p.name for p in tmp_path.iterdir()] == ["c.gpck"]


def _corrupt(path, how):
    data = bytearray(path.read_bytes())
    if how == "truncated":
        path.write_bytes(bytes(data[: len(data) // 2]))
    elif how == "flipped":
        i = len(data) // 3
        data[i : i + 8] = bytes(255 - b for b in data[i : i + 8])
        path.write_bytes(bytes(data))
    elif how == "garbage":
        path.write_bytes(b"not a checkpoint at all\n" * 10)
    elif how == "empty":
        path.write_bytes(b"")


@pytest.mark.parametrize("how", ["truncated", "flipped", "garbage", "empty"])
def test_damaged_checkpoint_is_a_clear_error(tmp_path, how):
    path = Simulation(P).step(100).save(tmp_path / "c.gpck")
    _corrupt(path, how)
    with pytest.raises(CheckpointError, match="damaged or not a grainpipe checkpoint"):
        Simulation.load(path)


def test_foreign_and_newer_files(tmp_path):
    foreign = tmp_path / "foreign.gpck.npz"
    np.savez(foreign, a=np.arange(3))
    with pytest.raises(CheckpointError, match="no metadata"):
        Simulation.load(foreign)
    sim = Simulation(P)
    path = sim.save(tmp_path / "c.gpck")
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    arrays = {n[:-4]: np.load(path)[n[:-4]] for n in members}
    meta = json.loads(str(arrays["meta"])) | {"version": 99}
    newer = tmp_path / "newer.npz"
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(newer, **arrays)
    with pytest.raises(CheckpointError, match="format version 99"):
        Simulation.load(newer)
    other = tmp_path / "other.npz"
    arrays["meta"] = np.array(json.dumps({"format": "something-else"}))
    np.savez(other, **arrays)
    with pytest.raises(CheckpointError, match="foreign file"):
        Simulation.load(other)


def test_paths_that_are_not_files(tmp_path):
    with pytest.raises(CheckpointError, match="no checkpoint at"):
        Simulation.load(tmp_path / "missing.gpck")
    with pytest.raises(CheckpointError, match="is a directory"):
        Simulation.load(tmp_path)
    with pytest.raises(CheckpointError, match="is a directory"):
        Simulation(P).save(tmp_path)
    with pytest.raises(CheckpointError, match="does not exist"):
        Simulation(P).save(tmp_path / "no" / "such" / "dir.gpck")


def test_inconsistent_arrays_are_rejected(tmp_path):
    sim = Simulation(P)
    path = sim.save(tmp_path / "c.gpck")
    with np.load(path) as z:
        arrays = {n: z[n] for n in z.files}
    arrays["x"] = arrays["x"][:-1]
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    with pytest.raises(CheckpointError, match="array 'x'"):
        Simulation.load(bad)


def test_version_1_checkpoints_still_load():
    """A checkpoint written by grainpipe 0.1.0 (binary-tree queue, format version 1)
    resumes with the future that version computed (stored next to it)."""
    from pathlib import Path
    data = Path(__file__).with_name("data")
    sim = Simulation.load(data / "checkpoint_v1.gpck")
    log = sim.record_events(2000)
    with np.load(data / "checkpoint_v1_future.npz") as z:
        np.testing.assert_array_equal(log.time, z["time"])
        np.testing.assert_array_equal(log.pair, z["pair"])
        np.testing.assert_array_equal(log.v_upper, z["v_upper"])
        np.testing.assert_array_equal(sim.positions, z["positions"])
        np.testing.assert_array_equal(sim.velocities, z["velocities"])


def test_damaged_version_1_queue_is_a_clear_error(tmp_path):
    from pathlib import Path
    with np.load(Path(__file__).with_name("data") / "checkpoint_v1.gpck") as z:
        arrays = {n: z[n] for n in z.files}
    arrays["qt"] = arrays["qt"][:-1]
    bad = tmp_path / "bad_v1.npz"
    np.savez(bad, **arrays)
    with pytest.raises(CheckpointError, match=r"array 'qt' has shape \(63,\); expected \(64,\)"):
        Simulation.load(bad)
