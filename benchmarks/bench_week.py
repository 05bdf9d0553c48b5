"""A week from the command line: `accelcal calibrate week.npy` beside actipy and the floor.

    pip install -e '.[bench]'
    python benchmarks/bench_week.py --dir /tmp/week            # a week at 100 Hz
    python benchmarks/bench_week.py --dir /tmp/week --days 1 --repeats 2

The file: one simulated week of wrist data at 100 Hz (`accelcal.simulate.free_living`, one
sensor, a fresh random stream per day), 6.05e7 samples as an (n, 3) float32 `.npy` (726
MB), made once in `--dir`. Whole processes, each run in turn, `--repeats` rounds, the best
wall time and the peak resident memory (the child's ``ru_maxrss``) of each kept:

- floor: a process that `np.load`s the file and sums it (what any tool must at least do);
- accelcal: ``accelcal calibrate week.npy --fs 100 -o cal.json``;
- actipy: a process that loads the file, builds actipy's input (a DataFrame with a
  DatetimeIndex) and runs ``actipy.processing.calibrate_gravity`` with its defaults.

The ratios are actipy's time over accelcal's, and accelcal's peak over the floor's. The
children run with their modules' bytecode cached (`user_env`), as an installed package
runs; a first round that writes the caches is not counted (`--repeats` rounds follow it).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

FS = 100.0
DAY = int(86400 * FS)
T0 = 1.7e9

FLOOR = """
import sys, numpy as np
a = np.load(sys.argv[1])
print(float(a.sum(dtype=np.float64)))
"""
ACTIPY = """
import sys, numpy as np, pandas as pd
from actipy import processing
a = np.load(sys.argv[1])
t = np.datetime64(int(1.7e9 * 1e9), "ns") + (np.arange(len(a)) * 10_000_000).astype("m8[ns]")
df = pd.DataFrame({"x": a[:, 0], "y": a[:, 1], "z": a[:, 2]}, index=pd.DatetimeIndex(t))
del a
_, info = processing.calibrate_gravity(df)
print(info.get("CalibOK"), info.get("CalibErrorAfter(mg)"))
"""


def make_week(folder: Path, days: int) -> Path:
    """folder/week.npy: `days` simulated days, float32 (made once)."""
    from accelcal import simulate

    path = folder / f"week{days}.npy"
    if path.exists():
        return path
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(7)
    sensor = simulate.random_sensor("g", rng=rng)
    tmp = folder / f".week{days}.npy.tmp"
    out = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float32, shape=(days * DAY, 3))
    for d in range(days):
        sim = simulate.free_living(sensor, hours=24.0, fs=FS, rng=rng, t0=T0 + d * 86400)
        out[d * DAY:(d + 1) * DAY] = sim.recording.acc
        print(f"  simulated day {d + 1}/{days}", file=sys.stderr, flush=True)
    out.flush()
    del out
    tmp.replace(path)
    return path


def user_env() -> dict[str, str]:
    """The environment a user's process has: this one, with the modules' bytecode cached
    (PYTHONDONTWRITEBYTECODE unset), as an installed package has it; an editable install
    would otherwise compile accelcal's modules afresh in every process."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def measure(argv: list[str], env: dict[str, str] | None = None) -> tuple[float, float]:
    """Wall seconds and peak resident MB of one child process run by `waited` (in
    `user_env` unless `env` is given)."""
    t = time.perf_counter()
    res = subprocess.run(argv, capture_output=True, text=True,
                         env=user_env() if env is None else env)
    wall = time.perf_counter() - t
    if res.returncode != 0:
        raise SystemExit(f"{argv[3:6]} failed: {res.stderr.strip()[-400:]}")
    # ru_maxrss of RUSAGE_CHILDREN is the largest child so far: run each in its own waiter
    return wall, float(res.stdout.strip().splitlines()[-1]) / 1024.0


def waited(cmd: list[str]) -> list[str]:
    """`cmd` run by a small waiter that prints the child's peak RSS (KB) last."""
    code = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:]); "
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); "
            "sys.exit(r.returncode)")
    return [sys.executable, "-c", code, *cmd]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", type=Path, required=True)
    ap.add_argument("--days", type=int, default=7)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    path = make_week(args.dir, args.days)
    accelcal = [sys.executable, "-c", "import sys; from accelcal.cli import main; "
                "main(sys.argv[1:])", "calibrate", str(path), "--fs", str(FS), "-o",
                str(args.dir / "cal.json")]
    runs = {"floor (np.load + sum)": waited([sys.executable, "-c", FLOOR, str(path)]),
            "accelcal calibrate": waited(accelcal),
            "actipy calibrate_gravity": waited([sys.executable, "-c", ACTIPY, str(path)])}
    best: dict[str, tuple[float, float]] = {}
    measure(runs["accelcal calibrate"])  # writes the bytecode caches: not counted
    for _ in range(args.repeats):
        for name, argv in runs.items():
            wall, peak = measure(argv)
            old = best.get(name, (np.inf, np.inf))
            best[name] = (min(old[0], wall), min(old[1], peak))
    n = args.days * DAY
    print(f"{n:.3g} samples, {path.stat().st_size / 1e6:.0f} MB float32 .npy, best of "
          f"{args.repeats}, load {os.getloadavg()[0]:.1f}")
    print("| process | seconds | peak RSS (MB) |\n|---|---|---|")
    for name, (wall, peak) in best.items():
        print(f"| {name} | {wall:.2f} | {peak:.0f} |")
    a, p, f = best["accelcal calibrate"], best["actipy calibrate_gravity"], best[
        "floor (np.load + sum)"]
    print(f"actipy / accelcal time: {p[0] / a[0]:.1f}x; accelcal peak - floor peak: "
          f"{a[1] - f[1]:+.0f} MB")
    print(json.dumps({k: {"s": v[0], "mb": v[1]} for k, v in best.items()}))


if __name__ == "__main__":
    main()
