"""Peak memory of `accelcal calibrate` and `accelcal apply` on a long recording.

Run on demand:  python benchmarks/bench_memory.py [--days 7] [--fs 100] [--dir DIR]
                                                  [--format parquet|cwa] [--reuse]

Writes a simulated free-living recording of DAYS days at FS Hz to DIR/week.parquet (or an
Axivity DIR/week.cwa) one day at a time, then runs the two commands in fresh processes and
reports wall time and peak resident memory (VmHWM of the process), beside the size the
samples would take in memory as one float64 (n, 3) array.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from accelcal import simulate


def _days(days: float, fs: float, seed: int = 7):
    """A simulated free-living recording in g, one day (a `Recording`) at a time."""
    n_day = int(24 * 3600 * fs)
    n = int(days * n_day)
    sensor = simulate.random_sensor("g", rng=seed)
    rng = np.random.default_rng(seed)
    pos = 0
    while pos < n:
        k = min(n_day, n - pos)
        sim = simulate.free_living(sensor, hours=k / fs / 3600, fs=fs, rng=rng)
        rec = sim.recording
        yield replace(rec, acc=rec.acc[:k], time=(pos + np.arange(k)) / fs, temperature=None)
        pos += k
        del sim, rec


def write_week(path: Path, days: float, fs: float) -> int:
    """Write the simulated recording to `path` (.parquet or .cwa); return its samples."""
    from accelcal.io.writers import TableWriter

    if path.suffix == ".cwa":
        simulate.write_cwa(path, _days(days, fs))
        return _samples(path)
    n = 0
    with TableWriter.open(path) as w:
        for day in _days(days, fs):
            w.write(day)
            n += len(day)
    return n


# VmHWM, not ru_maxrss: the latter keeps the forking parent's size across exec
_CHILD = """
import sys
from accelcal.cli import run
code = run(sys.argv[1:])
hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1]
print(hwm, file=sys.stderr)
sys.exit(code)
"""


def run(args: list[str]) -> tuple[float, float]:
    """Wall seconds and peak RSS (MB) of `accelcal ARGS` in a fresh process."""
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", _CHILD, *args], check=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t
    return wall, int(out.stderr.strip().splitlines()[-1]) / 1024.0


def _samples(path: Path) -> int:
    from accelcal.io import scan

    return scan(path).n_samples


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--days", type=float, default=7.0)
    ap.add_argument("--fs", type=float, default=100.0)
    ap.add_argument("--dir", default="benchmarks/out")
    ap.add_argument("--format", choices=["parquet", "cwa"], default="parquet",
                    help="the recording's file format (cwa: Axivity AX3, 1/256 g)")
    ap.add_argument("--reuse", action="store_true", help="reuse DIR/week.FORMAT")
    args = ap.parse_args()
    d = Path(args.dir)
    d.mkdir(parents=True, exist_ok=True)
    week = d / f"week.{args.format}"
    n = write_week(week, args.days, args.fs) if not args.reuse else _samples(week)
    print(f"{n:.2e} samples ({args.days:g} days at {args.fs:g} Hz); as one float64 (n, 3) "
          f"array: {n * 24 / 1e6:.0f} MB")
    print("| command | seconds | peak RSS (MB) |")
    print("|---|---|---|")
    wall, peak = run(["calibrate", str(week), "-o", str(d / "cal.json")])
    print(f"| calibrate | {wall:.1f} | {peak:.0f} |")
    wall, peak = run(["apply", str(d / "cal.json"), str(week), "-o",
                            str(d / "week_cal.parquet")])
    print(f"| apply -> parquet | {wall:.1f} | {peak:.0f} |")


if __name__ == "__main__":
    main()
