"""`calibrate` of the same samples given as float64, float32 and int16.

Run on demand (not in CI):

    python benchmarks/bench_dtypes.py                  # the 6e7-sample week (~4 GB of RAM)
    python benchmarks/bench_dtypes.py --samples 1e7    # its first 1e7 samples

The samples are the simulated week of `bench_peers.py` (7 days of
`simulate.free_living` at 100 Hz, 6.05e7 x 3, simulated once into `--data` and reused),
held in memory as float64 (as simulated), float32 (what device readers decode to) and int16
counts at 4096 per g (the raw words of a +-8 g sensor), with ``raw_units="g"``, ``"g"`` and
``"counts"``. The still detector's kernel reads float32 and int16 samples in place, summing
in float64, so neither should cost more than float64 (the target: float32 within 1.1x of
the float64 time). Counts take longer than g whatever their type: in unknown units the
detector cannot drop the moving blocks early (it keeps every block), so int16 is compared
with its own values in float64 too ("float64 counts", the column "/ same values").

Each type is calibrated in turn, alternating, `--repeats` times after an untimed warm-up on
1e6 samples (imports, first calls); the figure is the best wall time of each, beside its
ratio to float64. Timing needs a quiet machine: the load average is printed at the start and
at the end.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from bench_peers import FS, make_week

import accelcal

COUNTS_PER_G = 4096
WEEK_DAYS = 7


def inputs(week: np.ndarray, n: int) -> dict[str, tuple[np.ndarray, str, str]]:
    """The first n samples as float64, float32 and int16 counts (and those counts as
    float64), with their raw units and the input they compare with (the same values)."""
    acc = np.array(week[:n])  # a copy in memory
    counts = np.clip(np.round(acc * COUNTS_PER_G), -32768, 32767).astype(np.int16)
    return {"float64": (acc, "g", "float64"),
            "float32": (acc.astype(np.float32), "g", "float64"),
            "float64 counts": (counts.astype(np.float64), "counts", "float64 counts"),
            "int16": (counts, "counts", "float64 counts")}


def calibrate(acc: np.ndarray, raw_units: str) -> tuple[float, accelcal.CalibrationResult]:
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        res = accelcal.calibrate(acc, fs=FS, raw_units=raw_units)
    return time.perf_counter() - t, res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=float, default=6e7, help="samples (rows) to calibrate")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--data", type=Path, default=Path("/tmp/accelcal_bench_week"))
    ap.add_argument("--seed", type=int, default=2026, help="of a week simulated afresh")
    args = ap.parse_args()
    print(f"simulating a week at {FS:.0f} Hz into {args.data} (once, ~30 s) ...",
          file=sys.stderr, flush=True)
    make_week(args.data, WEEK_DAYS, args.seed)
    week = np.load(args.data / "acc.npy", mmap_mode="r")
    n = min(int(args.samples), len(week))
    data = inputs(week, n)
    for acc, units, _ in data.values():
        calibrate(acc[:1_000_000], units)  # warm-up
    print(f"{n:.3g} samples; load average {os.getloadavg()[0]:.2f}; "
          f"ACCELCAL_THREADS={os.environ.get('ACCELCAL_THREADS', '(unset)')}")
    best = dict.fromkeys(data, np.inf)
    periods = {}
    for _ in range(args.repeats):
        for name, (acc, units, _) in data.items():
            seconds, res = calibrate(acc, units)
            best[name] = min(best[name], seconds)
            periods[name] = res.diagnostics.n_periods
    print(f"{'samples':15s} {'best s':>8s} {'/ float64':>10s} {'/ same values':>14s} "
          f"{'periods':>8s}")
    for name, (_, _, like) in data.items():
        print(f"{name:15s} {best[name]:8.3f} {best[name] / best['float64']:10.2f} "
              f"{best[name] / best[like]:14.2f} {periods[name]:8d}")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
