"""Batch throughput: files per second through `accelcal.batch` with 1 and 2 local workers.

Run on demand (not in CI):  python benchmarks/bench_batch.py [--files 8] [--hours 2]
                                                       [--format {cwa,gt3x,parquet}]

Writes `--files` simulated free-living recordings (50 Hz, `--hours` long) into a temporary
folder, as device files (default: Axivity `.cwa` by `accelcal.simulate.write_cwa`; `gt3x`:
ActiGraph `.gt3x` by `accelcal.simulate.write_gt3x`) or as Parquet tables, and calibrates
them with `batch(..., workers=n)` on a fresh local cluster of n single-threaded worker
processes. Reported per n: the wall time of the whole call (cluster start-up included), the
time from submitting the tasks to the last result, and the throughput over the latter; then
a rerun of the same folder, which skips every file.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from accelcal import simulate
from accelcal.batch import BatchProgress, batch
from accelcal.io import write_table

FS = 50.0
WRITERS = {
    "cwa": lambda p, rec: simulate.write_cwa(p, rec),
    "gt3x": lambda p, rec: simulate.write_gt3x(p, rec),
    "parquet": write_table,
}


def make_files(folder: Path, n: int, hours: float, fmt: str = "cwa") -> list[Path]:
    paths = []
    for i in range(n):
        p = folder / f"rec{i:02d}.{fmt}"
        WRITERS[fmt](p, simulate.free_living(hours=hours, fs=FS, rng=i).recording)
        paths.append(p)
    return paths


def run(paths: list[Path], out: Path, workers: int) -> dict[str, float]:
    last: list[BatchProgress] = []
    t0 = time.perf_counter()
    df = batch(paths, out, workers=workers, progress=last.append)
    wall = time.perf_counter() - t0
    bad = df.filter(~df["verdict"].is_in(["ok", "poor"]))
    if len(bad):
        raise SystemExit(f"some files were not calibrated:\n{bad}")
    t1 = time.perf_counter()
    batch(paths, out, workers=workers)
    rerun = time.perf_counter() - t1
    tasks = last[-1].elapsed
    return {"wall": wall, "tasks": tasks, "rate": len(paths) / tasks, "rerun": rerun}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", type=int, default=8)
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--format", choices=sorted(WRITERS), default="cwa")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        paths = make_files(folder, args.files, args.hours, args.format)
        samples = int(args.hours * 3600 * FS)
        print(f"{args.files} files x {samples:,} samples ({args.hours:g} h at {FS:g} Hz, "
              f".{args.format}), {os.cpu_count()} cores, load average "
              f"{os.getloadavg()[0]:.1f} before the run\n")
        print("| workers | wall (s, incl. start-up) | tasks (s) | files/s "
              "| rerun, all skipped (s) |")
        print("|---:|---:|---:|---:|---:|")
        for n in (1, 2):
            r = run(paths, folder / f"out{n}", n)
            print(f"| {n} | {r['wall']:.1f} | {r['tasks']:.1f} | {r['rate']:.2f} | "
                  f"{r['rerun']:.2f} |")


if __name__ == "__main__":
    main()
