"""Faults of the machine, not of the input: a full disk, failing writes at every writer,
an unwritable place; each a clear error that says what is safe, nothing complete lost."""

import errno
import json
import os
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from grainpipe import Params, Simulation
from grainpipe import files as F
from grainpipe.files import WriteError

RUN = [sys.executable, "-m", "grainpipe"]


def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


@pytest.fixture
def full_disk(monkeypatch):
    """Every atomic write fails as on a full disk (after its temporary file was made)."""
    monkeypatch.setattr(F.os, "fsync", _enospc)


def test_a_failed_write_leaves_the_previous_file_and_no_temporary(tmp_path, full_disk):
    target = tmp_path / "a.json"
    target.write_text("old")
    with pytest.raises(WriteError, match="no space left on the device; kept"):
        F.write_text_atomic(target, "new", safe="kept")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_point_store_dataset_and_checkpoint_writers(tmp_path, monkeypatch):
    from grainpipe.checkpoint import CheckpointWriteError
    from grainpipe.errors import CheckpointError
    from grainpipe.executor import run_points

    def square(x):
        return {"y": x * x}

    run_points(square, [{"x": 1.0}], tmp_path / "store", workers=1, progress=False)
    sim = Simulation(Params(N=10, mu=0.5, nu=0.8))
    sim.save(tmp_path / "c.gpck")
    before = (tmp_path / "c.gpck").read_bytes()
    monkeypatch.setattr(F.os, "fsync", _enospc)
    with pytest.raises(WriteError, match="points finished before are intact"):
        run_points(square, [{"x": 1.0}, {"x": 2.0}], tmp_path / "store", workers=1,
                   progress=False)
    assert json.loads(next((tmp_path / "store").glob("*.json")).read_text())["ok"]
    sim.step(100)
    with pytest.raises(CheckpointWriteError, match=r"before \(if any\) is intact") as info:
        sim.save(tmp_path / "c.gpck")
    assert isinstance(info.value, CheckpointError) and isinstance(info.value, WriteError)
    assert (tmp_path / "c.gpck").read_bytes() == before


def test_a_sweep_reproduction_and_atlas_that_cannot_write_say_so(tmp_path, full_disk,
                                                                capsys):
    from grainpipe.cli import main

    for argv in (["sweep", "--mu", "0.5", "--nu", "0.6", "--grains", "20", "--t-run", "20",
                  "--out", str(tmp_path / "s.nc"), "--quiet", "--workers", "1"],
                 ["reproduce", "--out", str(tmp_path / "r"), "--quiet", "--workers", "1"],
                 ["atlas", "--out", str(tmp_path / "a"), "--quiet", "--workers", "1"]):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 4, argv
        err = capsys.readouterr().err
        assert "Traceback" not in err and "no space left on the device" in err, err
        assert len([ln for ln in err.splitlines() if "error" in ln]) == 1


# ---------------------------------------------------------------------------- a real one
@pytest.fixture
def small_fs(tmp_path):
    """A 40 MB tmpfs, where the tests have the rights to mount one."""
    mnt = tmp_path / f"small-{uuid.uuid4().hex[:6]}"
    mnt.mkdir()
    if shutil.which("mount") is None or os.geteuid() != 0:
        pytest.skip("mounting a small filesystem needs root")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=40m", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


@pytest.mark.timeout(120)
def test_a_recording_on_a_full_disk_keeps_its_parts_and_says_how_to_recover(small_fs):
    import xarray as xr

    out = small_fs / "out.nc"
    r = subprocess.run([*RUN, "run", "--mu", "0.3", "--nu", "0.85", "--grains", "500",
                        "--density", "100", "--t-therm", "10", "--t-run", "2000", "--record",
                        str(out), "--sample-dt", "0.1", "--quiet", "--no-space-check"],
                       capture_output=True, text=True, timeout=110)
    assert r.returncode == 4, r.stderr  # not 139: no crash
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "no space left on the device" in r.stderr
    assert f"grainpipe recover {out}" in r.stderr and "snapshots up to t =" in r.stderr
    parts = sorted((small_fs / "out.nc.parts").glob("part-*.nc"))
    assert len(parts) == 2  # two parts of ~16 MB fit, the third did not
    for p in parts:  # every part written is whole
        with xr.open_dataset(p) as ds:
            assert ds.sizes["grain"] == 500
    said = float(r.stderr.split("up to t = ")[1].split(" ")[0])
    subprocess.run(["mount", "-o", "remount,size=200m", str(small_fs)], check=True)
    rec = subprocess.run([*RUN, "recover", str(out)], capture_output=True, text=True)
    assert rec.returncode == 0, rec.stderr
    with xr.open_dataset(out) as ds:
        assert float(ds["time"][-1]) == pytest.approx(said) and ds.attrs["complete"] == 0


def test_a_recording_that_cannot_fit_is_refused_before_anything_is_computed(small_fs):
    # the case: 20000 snapshots of 500 grains (~170 MB) onto a 40 MB disk
    out = small_fs / "out.nc"
    r = subprocess.run([*RUN, "run", "--mu", "0.3", "--nu", "0.85", "--grains", "500",
                        "--density", "100", "--t-therm", "1e6", "--t-run", "2000", "--record",
                        str(out), "--sample-dt", "0.1", "--quiet"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 4 and r.stderr.count("\n") == 1
    assert "needs about 170.8 MB" in r.stderr and "--no-space-check" in r.stderr
    assert list(small_fs.iterdir()) == []  # refused at once: no recording, no parts
    # (t_therm = 1e6 would take minutes: the refusal came first)


def test_an_unwritable_place_is_refused_before_anything_is_computed(tmp_path, capsys):
    from grainpipe.cli import main

    blocker = tmp_path / "file"
    blocker.write_text("x")  # a file where a directory is needed
    with pytest.raises(SystemExit) as info:
        main(["atlas", "--out", str(blocker / "atlas"), "--quiet"])
    assert info.value.code == 4
    assert not (tmp_path / "points").exists()
    assert "cannot create the output directory" in capsys.readouterr().err




# ---------------------------------------------------------------------------- two runs
@pytest.mark.timeout(240)
def test_two_sweeps_on_one_output_compute_each_point_once(tmp_path):
    import xarray as xr

    out = tmp_path / "s.nc"
    argv = [*RUN, "sweep", "--mu", "0.3,0.5,0.7", "--nu", "0.4,0.6,0.8", "--grains", "100",
            "--t-run", "150", "--out", str(out), "--workers", "1", "--quiet"]
    procs = [subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    results = [p.communicate(timeout=220) for p in procs]
    for p, (_, stderr) in zip(procs, results, strict=True):
        assert p.returncode == 0, stderr
        assert "Traceback" not in stderr
    journal = (tmp_path / "s.nc.points" / "journal.txt").read_text().split("\n")
    keys = [line.split()[0] for line in journal if line]
    assert len(keys) == 9 and len(set(keys)) == 9  # every point computed once
    pids = {line.split()[2] for line in journal if line}
    assert len(pids) == 2  # by both processes: they shared the work
    assert not list((tmp_path / "s.nc.points").glob("*.lock"))
    alone = tmp_path / "alone.nc"
    subprocess.run([*argv[:-5], "--out", str(alone), "--workers", "1", "--quiet"],
                   check=True, capture_output=True, timeout=220)
    with xr.open_dataset(out) as a, xr.open_dataset(alone) as b:
        keep = [v for v in a.data_vars if v not in ("wall_s",)]
        xr.testing.assert_identical(a[keep].drop_attrs(), b[keep].drop_attrs())


def test_a_claim_left_by_a_killed_run_does_not_block(tmp_path):
    from grainpipe.executor import run_points
    from grainpipe.store import Claims, point_key

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    store = tmp_path / "store"
    store.mkdir()
    point = {"x": 3.0}
    (store / f"{point_key(point)}.lock").write_text(json.dumps(
        {"host": Claims(store).host, "pid": int(dead), "time": 0}))
    out = run_points(_square, [point], store, workers=1, progress=False)
    assert out[0]["result"]["y"] == 9.0
    other = {"x": 4.0}  # another host's claim, not touched for longer than STALE
    lock = store / f"{point_key(other)}.lock"
    lock.write_text(json.dumps({"host": "elsewhere", "pid": 1, "time": 0}))
    os.utime(lock, (1.0, 1.0))
    assert run_points(_square, [other], store, workers=1, progress=False)[0]["ok"]
    fresh = {"x": 5.0}  # a live claim is respected (here: this process's own pid)
    c = Claims(store)
    assert c.take(fresh) and not Claims(store).take(fresh)
    c.release(fresh)
    assert Claims(store).take(fresh)


def test_a_result_half_written_by_a_killed_run_is_cleared(tmp_path):
    from grainpipe.executor import run_points
    from grainpipe.store import Claims, point_key

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    store = tmp_path / "store"
    store.mkdir()
    done, killed, held = {"x": 2.0}, {"x": 3.0}, {"x": 6.0}
    run_points(_square, [done], store, workers=1, progress=False)
    debris = {k: store / f".{point_key(p)}.json.ab12cd.tmp" for k, p in
              (("done", done), ("killed", killed), ("held", held))}
    for path in debris.values():
        path.write_text('{"point": ')
    (store / f"{point_key(killed)}.lock").write_text(json.dumps(
        {"host": Claims(store).host, "pid": int(dead), "time": 0}))
    live = Claims(store)  # a live writer's file is left alone
    assert live.take(held)
    debris["held"].write_text('{"point": ')
    out = run_points(_square, [done, killed], store, workers=1, progress=False)
    assert [e["result"]["y"] for e in out] == [4.0, 9.0]
    assert not debris["done"].exists() and not debris["killed"].exists()
    assert debris["held"].exists()
    live.release(held)
    assert run_points(_square, [held], store, workers=1, progress=False)[0]["ok"]
    assert not list(store.glob(".*.tmp"))


def _square(x):
    return {"y": x * x}


def _offered(i, folder):
    Path(folder, f"{i}.started").touch()
    if i == 0:  # ends only once the last point has started: only a helper can start it
        for _ in range(600):
            if Path(folder, "3.started").exists():
                break
            time.sleep(0.05)
    return {"i": i, "pid": os.getpid()}


def test_a_helper_takes_the_last_offered_points_and_the_run_reads_them(tmp_path):
    import multiprocessing

    from grainpipe.executor import help_with_offers, offering, run_points

    offers, store, marks = (tmp_path / d for d in ("offers", "store", "marks"))
    offers.mkdir()
    marks.mkdir()
    helper = multiprocessing.get_context("fork").Process(target=help_with_offers,
                                                         args=(offers, 0.05))
    helper.start()
    points = [{"i": i, "folder": str(marks)} for i in range(4)]
    tally: dict = {}
    try:
        with offering(offers):
            entries = run_points(_offered, points, store, workers=1, progress=False,
                                 tally=tally)
    finally:
        (offers / "done").touch()
        helper.join(timeout=30)
    assert helper.exitcode == 0
    assert [e["result"]["i"] for e in entries] == [0, 1, 2, 3]
    pids = [e["result"]["pid"] for e in entries]
    assert pids[0] == os.getpid() and pids[3] == helper.pid  # it took the last one
    assert tally["computed"] == 4 and tally["stored"] == 0  # as without a helper
    journal = (store / "journal.txt").read_text()
    assert f" {helper.pid} " in journal and f" {os.getpid()} " in journal
    assert not list(offers.glob("*.offer")) and not list(store.glob("*.lock"))
    # without an offers folder nothing is offered: the run computes every point itself
    again = run_points(_offered, [dict(p, folder=str(tmp_path)) for p in points[1:]],
                       tmp_path / "alone", workers=1, progress=False)
    assert {e["result"]["pid"] for e in again} == {os.getpid()}


def _pid_of(i):
    return {"i": i, "pid": os.getpid()}


def test_points_offered_ahead_count_as_computed_by_the_run_that_asks_for_them(tmp_path,
                                                                              monkeypatch):
    import multiprocessing

    from grainpipe.executor import help_with_offers, offer, offering, run_points
    from grainpipe.store import load_result

    offers, store = tmp_path / "offers", tmp_path / "store"
    offers.mkdir()
    points = [{"i": i} for i in range(3)]
    helper = multiprocessing.get_context("fork").Process(target=help_with_offers,
                                                         args=(offers, 0.05))
    helper.start()
    tally: dict = {}
    try:
        with offering(offers):
            with offer(_pid_of, store, points):  # while this process does something else
                for _ in range(600):
                    if all(load_result(store, p) for p in points):
                        break
                    time.sleep(0.05)
            monkeypatch.chdir(tmp_path)  # (the same store, named otherwise)
            entries = run_points(_pid_of, points, "store", workers=1, progress=False,
                                 tally=tally)
    finally:
        (offers / "done").touch()
        helper.join(timeout=30)
    assert helper.exitcode == 0
    assert [e["result"]["pid"] for e in entries] == [helper.pid] * 3
    # computed in this run (by its helper), not read from an earlier one
    assert tally["computed"] == 3 and tally["stored"] == 0 and not tally["files"]
    later: dict = {}  # a later run (not offering) reads them
    run_points(_pid_of, points, store, workers=1, progress=False, tally=later)
    assert later["stored"] == 3 and later["computed"] == 0


# ---------------------------------------------------------------------------- memory
def test_a_system_that_cannot_fit_is_refused_with_its_estimate(capsys):
    from grainpipe import ParameterError
    from grainpipe.cli import main

    with pytest.raises(ParameterError, match=r"N = 1000000000 grains needs about 64\.2 GB"):
        Simulation(Params(N=10**9, mu=0.3, nu=0.85))
    with pytest.raises(SystemExit) as info:
        main(["run", "--mu", "0.3", "--nu", "0.85", "--grains", "1000000000", "--quiet"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "of memory; this machine has" in err
    sim = Simulation(Params(N=1000, mu=0.3, nu=0.85))
    with pytest.raises(ParameterError, match="snapshots of 1000 grains in memory"):
        sim.sample(0.1, 10**9, snapshots=True)
    assert sim.events == 0  # refused before running


def _point_whose_worker_dies(i):
    if i == 3:
        os._exit(9)  # like a worker killed by the kernel's out-of-memory killer
    return {"i": i}


def test_a_worker_that_dies_stops_the_pool_with_one_line_and_keeps_the_finished_points(
        tmp_path):
    from grainpipe.errors import GrainpipeError
    from grainpipe.executor import run_points

    store = tmp_path / "points"
    with pytest.raises(GrainpipeError, match=r"a worker process died .* rerun the same "
                                              r"command to resume"):
        run_points(_point_whose_worker_dies, [{"i": i} for i in range(8)], store,
                   workers=2, progress=False)
    kept = [json.loads(p.read_text())["result"]["i"] for p in store.glob("*.json")]
    assert kept and 3 not in kept and len(kept) < 8
