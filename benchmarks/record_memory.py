"""Memory and time of a long snapshot recording (issue: flat memory for any length).

Usage::

    python benchmarks/record_memory.py [--snapshots 1000000] [--grains 100] [--out DIR]

Runs ``grainpipe run --record`` in a subprocess per size and reports the peak resident
memory (``ru_maxrss`` of the child), the wall time and the file size. Memory must not grow
with the number of snapshots.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def measure(snapshots: int, grains: int, out: Path) -> dict:
    path = out / f"rec-{snapshots}.nc"
    dt = 0.01
    cmd = [sys.executable, "-m", "grainpipe", "run", "--mu", "0.3", "--nu", "0.85",
           "--grains", str(grains), "--t-therm", "100", "--t-run", str(snapshots * dt),
           "--sample-dt", str(dt), "--record", str(path), "--quiet", "--json"]
    t0 = time.perf_counter()
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    subprocess.run(cmd, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    size = path.stat().st_size
    path.unlink()
    return {"snapshots": snapshots, "peak_rss_mb": max(peak, before) / 1024,
            "wall_s": wall, "file_mb": size / 2**20}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--snapshots", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--grains", type=int, default=100)
    ap.add_argument("--out", default=None, help="directory for the files (default: temp)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(dir=args.out) as tmp:
        print(f"{'snapshots':>10} {'peak RSS MB':>12} {'wall s':>8} {'file MB':>9}")
        for n in sorted(args.snapshots):
            r = measure(n, args.grains, Path(tmp))
            print(f"{r['snapshots']:>10} {r['peak_rss_mb']:>12.0f} {r['wall_s']:>8.1f} "
                  f"{r['file_mb']:>9.0f}", flush=True)


if __name__ == "__main__":
    main()
