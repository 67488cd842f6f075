"""The benchmark and experiment scripts run (tiny sizes) and print their tables: they must
not rot."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
EXPERIMENTS = ROOT / "experiments"


@pytest.mark.parametrize("script,args,expect", [
    ("bench_kernel.py", ["--sizes", "50,200", "--events", "20000", "--repeat", "1",
                         "--python-budget", "0.05"], ["python ev/s", "\n      200 "]),
    ("bench_prefetch.py", ["--sizes", "300", "--levels", "0,2", "--events", "20000",
                           "--repeat", "1"], ["pf=0", "pf=2", "\n      300 "]),
    ("bench_sampling.py", ["--t-run", "200", "--repeat", "1"],
     ["window:", "measurement:", "snapshots:"]),
    ("ab_versions.py", ["--base", str(BENCH.parent / "src"), "--new", str(BENCH.parent / "src"),
                        "--sizes", "200", "--events", "20000", "--repeat", "1"],
     ["ratio", "\n      200 "]),
    ("bench_measurement.py", ["--base", str(BENCH.parent / "src"),
                              "--new", str(BENCH.parent / "src"), "--sizes", "200",
                              "--t-run", "20", "--repeat", "1"],
     ["new/base", "\n    200 ", "bitwise (S(k1) to 0e+00)"]),
    ("bench_laws.py", ["--grains", "100", "--events", "20000", "--repeat", "1",
                       "--variants", "closed"], ["ratio", "     paper ", "    closed "]),
    ("bench_pair.py", ["--grains", "200", "--events", "20000", "--repeat", "3"],
     ["bitwise the single calls': True", "N = 200: median ratio", "fastest third"]),
    ("proto_calendar.py", ["--grains", "2000", "--events", "7000", "--repeat", "1"],
     ["same event sequence as the package over 7000 collisions: True", "calendar"]),
    ("proto_replicas.py", ["--grains", "300", "--replicas", "2", "--events", "20000",
                           "--repeat", "1"],
     ["first 1199 collisions as the package's: True", "R=2", "\n      300 "]),
    ("proto_parallel.py", ["--grains", "1000", "--time", "2", "--warm", "20000",
                           "--repeat", "1"], ["bitwise the serial state: True", "rounds="]),
])
def test_benchmark_script_prints_its_table(script, args, expect):
    folder = EXPERIMENTS if script.startswith("proto_") else BENCH
    r = subprocess.run([sys.executable, str(folder / script), *args], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    for text in expect:
        assert text in r.stdout, r.stdout


def test_the_window_benchmark_runs_from_a_stored_state(tmp_path):
    import numpy as np

    from grainpipe import Params, Simulation

    x, v = Simulation(Params(N=150, mu=0.3, nu=0.85, rho=100.0, seed=2)).run(200.0).state
    np.savez(tmp_path / "state.npz", x=x, v=v, N=150, L=1.5)
    src = str(BENCH.parent / "src")
    r = subprocess.run([sys.executable, str(BENCH / "bench_measurement.py"), "--base", src,
                        "--new", src, "--state", str(tmp_path / "state.npz"),
                        "--site", "0.3,0.85", "--t-run", "20", "--repeat", "1"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "\n    150 " in r.stdout and "bitwise" in r.stdout, r.stdout
