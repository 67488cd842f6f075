"""Snapshot recordings: self-describing, readable with plain xarray, safe when interrupted."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr

from grainpipe import Params, Simulation
from grainpipe.experiment import run_experiment
from grainpipe.io import (
    RecordingError,
    SnapshotRecorder,
    metadata,
    open_recording,
    recover_recording,
)

P = Params(N=40, mu=0.55, nu=0.65, seed=3)


def test_recording_is_plain_netcdf_and_self_describing(tmp_path):
    path = tmp_path / "rec.nc"
    r = run_experiment(P, 100.0, 300.0, sample_dt=0.25, record=str(path))
    assert r.record == str(path)
    ds = xr.open_dataset(path)  # plain xarray, default engine choice
    assert ds.sizes == {"time": 1200, "grain": 40}
    assert ds.attrs["complete"] == 1 and ds.attrs["snapshots"] == 1200
    for key in ("mu", "nu", "grains", "length", "density", "gravity", "seed",
                "grainpipe_version", "command", "params_json", "sample_dt", "t_therm"):
        assert key in ds.attrs, key
    assert json.loads(ds.attrs["params_json"])["mu"] == 0.55
    assert ds["position"].attrs["units"] == "length"
    x = ds["position"].values
    assert x.min() >= 0 and x.max() < P.L
    np.testing.assert_allclose(ds["v_av"].values, ds["velocity"].values.mean(axis=1),
                               rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(np.diff(ds["time"].values), 0.25, rtol=1e-9)
    # the recorded run is the unrecorded run: same mean velocity to round-off
    plain = run_experiment(P, 100.0, 300.0, sample_dt=0.25)
    assert plain.mean_velocity == r.mean_velocity
    ds.close()


def test_parts_are_bounded_and_merged_in_order(tmp_path):
    path = tmp_path / "rec.nc"
    sim = Simulation(P).run(10.0)
    rec = SnapshotRecorder(path, P.N, metadata(P), rows_per_part=100)
    for chunk in sim.iter_samples(0.1, 1050, snapshots=True, chunk=64):
        rec.append(chunk)
        assert rec._buffered < 100  # memory: at most one part in memory
    assert len(list(rec.parts_dir.glob("part-*.nc"))) == 10
    rec.close()
    assert not rec.parts_dir.exists()
    ds = open_recording(path)
    np.testing.assert_allclose(ds["time"].values, 10.0 + 0.1 * np.arange(1, 1051))
    # samples with a snapshot at every 2nd sample only cannot be a recording's rows
    from grainpipe.io import RecordingError

    other = SnapshotRecorder(tmp_path / "strided.nc", P.N, metadata(P))
    strided = next(sim.iter_samples(0.1, 10, snapshots=True, snapshot_every=2))
    with pytest.raises(RecordingError, match="every sample, got one every 2"):
        other.append(strided)
    other.discard()


def test_refuses_to_overwrite_and_reports_bad_paths(tmp_path):
    path = tmp_path / "rec.nc"
    path.write_text("precious")
    with pytest.raises(RecordingError, match="exists"):
        SnapshotRecorder(path, 10, {})
    assert path.read_text() == "precious"
    with pytest.raises(RecordingError, match="is a directory"):
        SnapshotRecorder(tmp_path, 10, {})
    with pytest.raises(RecordingError, match="does not exist"):
        SnapshotRecorder(tmp_path / "no" / "x.nc", 10, {})


def test_open_recording_errors(tmp_path):
    with pytest.raises(RecordingError, match="no recording"):
        open_recording(tmp_path / "missing.nc")
    bad = tmp_path / "bad.nc"
    bad.write_bytes(b"\x89HDF\r\n\x1a\n" + b"garbage" * 100)
    with pytest.raises(RecordingError, match="damaged or not a netCDF"):
        open_recording(bad)
    other = tmp_path / "other.nc"
    xr.Dataset({"a": ("t", [1.0])}).to_netcdf(other, engine="h5netcdf")
    with pytest.raises(RecordingError, match="not a grainpipe recording"):
        open_recording(other)


def _start_recording(tmp_path, name):
    path = tmp_path / name
    proc = subprocess.Popen(
        [sys.executable, "-m", "grainpipe", "run", "--mu", "0.55", "--nu", "0.65",
         "--grains", "100", "--t-therm", "10", "--t-run", "1e7", "--sample-dt", "0.01",
         "--no-space-check", "--record", str(path), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    parts = tmp_path / (name + ".parts")
    deadline = time.time() + 60
    while time.time() < deadline and len(list(parts.glob("part-*.nc"))) < 2:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    return proc, path


@pytest.mark.timeout(120)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_run_leaves_a_valid_recording(tmp_path, sig):
    proc, path = _start_recording(tmp_path, "int.nc")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert "holds the snapshots recorded so far" in err and "Traceback" not in err
    ds = xr.open_dataset(path)
    assert ds.attrs["complete"] == 0 and ds.sizes["time"] > 0
    assert np.all(np.diff(ds["time"].values) > 0)
    ds.close()


@pytest.mark.timeout(120)
def test_killed_run_keeps_its_parts_and_recovers(tmp_path):
    proc, path = _start_recording(tmp_path, "kill.nc")
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    parts = sorted((tmp_path / "kill.nc.parts").glob("part-*.nc"))
    assert len(parts) >= 2
    for part in parts:  # every part written is whole
        xr.open_dataset(part).close()
    from grainpipe.cli import main

    assert main(["recover", str(path)]) == 0
    ds = open_recording(path)
    assert ds.attrs["complete"] == 0 and ds.attrs["recovered"] == 1
    assert ds.sizes["time"] >= 2 * 1
    with pytest.raises(RecordingError, match="nothing to recover"):
        recover_recording(path)


def test_truncated_and_newer_recordings(tmp_path):
    path = tmp_path / "rec.nc"
    run_experiment(P, 10.0, 50.0, sample_dt=0.25, record=str(path), waves=False)
    data = path.read_bytes()
    cut = tmp_path / "cut.nc"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match="damaged or not a netCDF"):
        open_recording(cut)
    import h5py

    newer = tmp_path / "newer.nc"
    newer.write_bytes(data)
    with h5py.File(newer, "r+") as f:
        f.attrs["format_version"] = 99
    with pytest.raises(RecordingError, match="format version 99"):
        open_recording(newer)
    assert open_recording(path).attrs["complete"] == 1
