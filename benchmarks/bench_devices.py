"""A week on a device file: `accelcal calibrate week.cwa` beside actipy and the floor.

    pip install -e '.[bench]'      # actfast; actipy (it needs Java) for its row
    python benchmarks/bench_devices.py --dir /tmp/devices            # a week at 100 Hz
    python benchmarks/bench_devices.py --dir /tmp/devices --days 1 --repeats 1

The file: one simulated week of wrist wear at 100 Hz (`accelcal.simulate.free_living`, one
sensor, a fresh random stream per day), written day by day as an Axivity `.cwa` by
`accelcal.simulate.write_cwa` (16-bit samples, 1/256 g, 80 per 512-byte block; 6.05e7
samples, 387 MB), made once in `--dir`. Whole processes, run in turn (alternating),
`--repeats` rounds, the best wall time and the least peak resident memory (the child's
``ru_maxrss``) of each kept:

- baseline: an interpreter with numpy, scipy's optimizer and accelcal's command line
  loaded, doing nothing (what the memory figures are measured above);
- floor: a process that reads the file with actfast's reader (the Rust one a user could
  call) and makes one numpy pass over the samples (their sum);
- accelcal: ``accelcal calibrate week.cwa -o cal.json``, as a user runs it;
- actipy: ``actipy.read_device(week.cwa, calibrate_gravity=True)`` with its other steps
  (low-pass filter, non-wear detection, resampling) turned off, so that it reads and
  calibrates as accelcal does.

Rows whose tool is not installed are left out. The ratios are each tool's time over
accelcal's, and accelcal's peak above the baseline.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

FS = 100.0
T0 = 1_700_000_000

BASELINE = "import numpy, scipy.optimize, accelcal.cli"
FLOOR = """
import sys, numpy as np, actfast
d = actfast.read(sys.argv[1])
print(float(np.asarray(d["timeseries"]["high_frequency"]["acceleration"]).sum(dtype=np.float64)))
"""
ACTIPY = """
import sys, actipy
_, info = actipy.read_device(sys.argv[1], lowpass_hz=None, calibrate_gravity=True,
                             detect_nonwear=False, resample_hz=None, verbose=False)
print(info.get("CalibOK"), info.get("CalibErrorAfter(mg)"))
"""


def make_week(folder: Path, days: int) -> Path:
    """folder/week{days}.cwa: `days` simulated days at 100 Hz (made once)."""
    from accelcal import simulate

    path = folder / f"week{days}.cwa"
    if path.exists():
        return path
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(7)
    sensor = simulate.random_sensor("g", rng=rng)

    def days_of():
        for d in range(days):
            sim = simulate.free_living(sensor, hours=24.0, fs=FS, rng=rng, t0=T0 + d * 86400)
            print(f"  simulated day {d + 1}/{days}", file=sys.stderr, flush=True)
            yield sim.recording

    return simulate.write_cwa(path, days_of(), t0=T0)


def waited(cmd: list[str]) -> list[str]:
    """`cmd` run by a small waiter that prints the child's peak RSS (KB) last."""
    code = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:]); "
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); "
            "sys.exit(r.returncode)")
    return [sys.executable, "-c", code, *cmd]


def measure(argv: list[str]) -> tuple[float, float]:
    """Wall seconds and peak resident MB of one child process."""
    t = time.perf_counter()
    res = subprocess.run(argv, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if res.returncode != 0:
        raise SystemExit(f"{argv[3:6]} failed: {res.stderr.strip()[-400:]}")
    return wall, float(res.stdout.strip().splitlines()[-1]) / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", type=Path, required=True)
    ap.add_argument("--days", type=int, default=7)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    path = make_week(args.dir, args.days)
    py = sys.executable
    # the console script a user runs (or what it runs, where it is not on PATH)
    script = shutil.which("accelcal")
    cli = [script] if script else [py, "-c", "import sys; from accelcal.cli import main; "
                                   "sys.exit(main(sys.argv[1:]))"]
    runs = {"baseline (interpreter, libraries loaded)": waited([py, "-c", BASELINE]),
            "accelcal calibrate": waited([*cli, "calibrate", str(path), "-o",
                                          str(args.dir / "cal.json")])}
    if importlib.util.find_spec("actfast") is not None:
        runs["floor (actfast read + one numpy pass)"] = waited([py, "-c", FLOOR, str(path)])
    if importlib.util.find_spec("actipy") is not None:
        runs["actipy read_device, calibrate_gravity"] = waited([py, "-c", ACTIPY, str(path)])
    best: dict[str, tuple[float, float]] = {}
    for _ in range(args.repeats):
        for name, argv in runs.items():
            wall, peak = measure(argv)
            old = best.get(name, (np.inf, np.inf))
            best[name] = (min(old[0], wall), min(old[1], peak))
    ours = best["accelcal calibrate"]
    base = best["baseline (interpreter, libraries loaded)"][1]
    print(f"{args.days * 86400 * FS:.3g} samples, {path.stat().st_size / 1e6:.0f} MB .cwa, "
          f"best of {args.repeats}, load {os.getloadavg()[0]:.1f}")
    print("| process (whole) | seconds | peak RSS, MB (above the baseline) | time / accelcal's |")
    print("|---|---|---|---|")
    for name, (wall, peak) in best.items():
        print(f"| {name} | {wall:.2f} | {peak:.0f} ({peak - base:+.0f}) | "
              f"{wall / ours[0]:.2f}x |")
    print(json.dumps({k: {"s": v[0], "mb": v[1]} for k, v in best.items()}))


if __name__ == "__main__":
    main()
