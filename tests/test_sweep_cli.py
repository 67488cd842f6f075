"""grainpipe sweep: ranges, configs, the Dask executor, and surviving kill -9."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr

from grainpipe import ParameterError
from grainpipe.cli import main
from grainpipe.sweep import SweepSpec, parse_range, run_sweep

SMALL = ["--mu", "0.3,0.8", "--nu", "0.5:0.9:0.4", "--grains", "40", "--t-run", "60"]


def _deterministic(ds):
    return ds.drop_vars("wall_s")


@pytest.mark.parametrize("text,expected", [
    ("0.05:0.25:0.05", (0.05, 0.1, 0.15, 0.2, 0.25)),
    ("0.1,0.3", (0.1, 0.3)),
    ("0.5:0.5:0.1", (0.5,)),
    ([0.2, 0.4], (0.2, 0.4)),
])
def test_parse_range(text, expected):
    assert parse_range(text) == pytest.approx(expected)


@pytest.mark.parametrize("text,match", [
    ("0.9:0.1:0.1", "empty"), ("0.1:0.9:0", "STEP > 0"), ("a:b:c", "numbers"),
    ("", "empty"), ("0.1,0.1", "repeats"), ("0.1,nan", "non-finite"), ("x,y", "comma"),
])
def test_parse_range_errors(text, match):
    with pytest.raises(ParameterError, match=match):
        parse_range(text)


def test_spec_validation():
    with pytest.raises(ParameterError, match=r"mu must be <= 1, got 1.5"):
        SweepSpec(mu=(1.5,), nu=(0.5,))
    with pytest.raises(ParameterError, match="seeds"):
        SweepSpec(mu=(0.5,), nu=(0.5,), seeds=0)
    pts = SweepSpec(mu=(0.3, 0.5), nu=(0.6,), N=50, seeds=3).points()
    assert len(pts) == 6 and len({p["seed"] for p in pts}) == 6


def test_sweep_dataset_and_resume(tmp_path, capsys):
    out = tmp_path / "s.nc"
    assert main(["sweep", *SMALL, "--seeds", "2", "--out", str(out), "--workers", "1",
                 "--quiet"]) == 0
    ds = xr.open_dataset(out)
    assert dict(ds.sizes) == {"mu": 2, "nu": 2, "seed": 2}
    for var in ("flow_rate", "flow_rate_err", "mean_velocity_err", "t_therm", "N_used",
                "n_waves", "steady", "events_total", "wall_s", "ok", "error", "regime"):
        assert var in ds, var
    assert int(ds["ok"].sum()) == 8 and ds.attrs["failed"] == 0
    assert "grainpipe_version" in ds.attrs and '"grains": 40' in ds.attrs["sweep_json"]
    first = _deterministic(ds.load())
    ds.close()
    # rerun: nothing is recomputed, the dataset is the same
    t0 = time.perf_counter()
    main(["sweep", *SMALL, "--seeds", "2", "--out", str(out), "--workers", "1", "--quiet"])
    assert time.perf_counter() - t0 < 5
    with xr.open_dataset(out) as again:
        assert _deterministic(again.load()).equals(first)


def test_config_file(tmp_path):
    cfg = tmp_path / "sweep.toml"
    out = tmp_path / "c.nc"
    cfg.write_text(f'mu = "0.4"\nnu = [0.6, 0.8]\ngrains = 30\nt_run = 40.0\n'
                   f'out = "{out}"\nworkers = 1\n')
    assert main(["sweep", "--config", str(cfg), "--quiet"]) == 0
    with xr.open_dataset(out) as ds:
        assert list(ds["nu"].values) == [0.6, 0.8]
    cfg.write_text('mu = "0.4"\nnu = "0.6"\ngrain = 30\n')
    with pytest.raises(SystemExit) as info:
        main(["sweep", "--config", str(cfg)])
    assert info.value.code == 2


@pytest.mark.parametrize("argv,match", [
    (["sweep", "--nu", "0.5", "--out", "x.nc"], "--mu is required"),
    (["sweep", "--mu", "0.5", "--nu", "0.9:0.1:0.1", "--out", "x.nc"], "empty"),
    (["sweep", "--mu", "0.5", "--nu", "0.6", "--out", "x.nc", "--workers", "2",
      "--dask-local", "2"], "only one of"),
    (["sweep", "--mu", "0.5", "--nu", "0.6", "--out", "/no/dir/x.nc"], "does not exist"),
    (["sweep", "--mu", "1.2", "--nu", "0.6", "--out", "x.nc"], "mu must be <= 1, got 1.2"),
])
def test_bad_sweep_input(capsys, argv, match):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert match in err and "Traceback" not in err


@pytest.mark.timeout(240)
def test_dask_local_cluster_gives_the_same_dataset(tmp_path):
    from distributed import Client, LocalCluster

    spec = SweepSpec(mu=(0.3, 0.8), nu=(0.5, 0.9), N=40, t_run=60.0)
    local = run_sweep(spec, tmp_path / "local.nc", workers=2, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        dask = run_sweep(spec, tmp_path / "dask.nc", client=client, progress=False)
    assert _deterministic(local).equals(_deterministic(dask))


@pytest.mark.timeout(300)
def test_killed_sweep_resumes_to_the_same_dataset(tmp_path):
    argv = [sys.executable, "-m", "grainpipe", "sweep", "--mu", "0.2,0.3,0.4,0.5,0.6,0.8",
            "--nu", "0.5,0.9", "--grains", "100", "--t-run", "400", "--workers", "2",
            "--quiet"]
    ref = tmp_path / "ref.nc"
    subprocess.run([*argv, "--out", str(ref)], check=True, capture_output=True)
    out = tmp_path / "killed.nc"
    proc = subprocess.Popen([*argv, "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    store = tmp_path / "killed.nc.points"
    deadline = time.time() + 120
    while time.time() < deadline and len(list(store.glob("*.json"))) < 2:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    time.sleep(0.5)  # the pool workers die with their parent (PR_SET_PDEATHSIG)
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    assert str(out) not in ps, "orphaned sweep workers"
    done_before = len(list(store.glob("*.json")))
    assert 2 <= done_before < 12, done_before
    subprocess.run([*argv, "--out", str(out)], check=True, capture_output=True)
    with xr.open_dataset(ref) as a, xr.open_dataset(out) as b:
        assert _deterministic(a.load()).equals(_deterministic(b.load()))
        assert int(b["ok"].sum()) == 12
    assert not np.any([p.name.endswith(".tmp") for p in store.iterdir()])


#: ``python -m grainpipe`` with a race of Python 3.11's process pool made wide: at exit,
#: concurrent.futures wakes the pool's manager thread through a pipe that this thread
#: closes as it ends (between the check and the write, "Bad file descriptor": a traceback,
#: once, in a loaded run of the suite); an interrupted sweep must wait for that thread
WIDE_EXIT_RACE = """
import runpy, sys, time
from concurrent.futures import process
def late_wakeup(self):
    if not self._closed:
        if process._global_shutdown:
            time.sleep(0.5)
        self._writer.send_bytes(b"")
if hasattr(process, "_ThreadWakeup") and hasattr(process, "_global_shutdown"):
    process._ThreadWakeup.wakeup = late_wakeup
sys.argv[0] = "grainpipe"
runpy.run_module("grainpipe", run_name="__main__")
"""


@pytest.mark.timeout(120)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_sweep_stops_keeps_points_and_says_how_to_resume(tmp_path, sig):
    out = tmp_path / "i.nc"
    proc = subprocess.Popen(
        [sys.executable, "-c", WIDE_EXIT_RACE, "sweep", "--mu", "0.2,0.4,0.6,0.8",
         "--nu", "0.5,0.7,0.9", "--grains", "100", "--t-run", "400", "--workers", "2",
         "--quiet", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, start_new_session=True)
    store = tmp_path / "i.nc.points"
    deadline = time.time() + 60
    while time.time() < deadline and len(list(store.glob("*.json"))) < 1:
        time.sleep(0.05)
    os.killpg(proc.pid, sig)  # like Ctrl-C in a terminal: the whole process group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "rerun the same command to resume" in err and "Traceback" not in err
    kept = len(list(store.glob("*.json")))
    assert 1 <= kept < 12
    assert not out.exists()
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    assert str(out) not in ps, "sweep processes left behind"
