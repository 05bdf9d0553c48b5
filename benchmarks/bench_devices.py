"""A week on a device file: `accelcal calibrate week.cwa` beside actipy and the floor.

    pip install -e '.[bench]'      # actfast; actipy (it needs Java) for its row
    python benchmarks/bench_devices.py --dir /tmp/devices            # a week at 100 Hz
    python benchmarks/bench_devices.py --dir /tmp/devices --days 1 --repeats 1 --formats bin
    python benchmarks/bench_devices.py --dir /tmp/devices --formats gt3x

The files: one simulated week of wrist wear at 100 Hz (`accelcal.simulate.free_living`, one
sensor, a fresh random stream per day), written day by day as an Axivity `.cwa` by
`accelcal.simulate.write_cwa` (16-bit samples, 1/256 g, 80 per 512-byte block; 6.05e7
samples, 387 MB) and as a GENEActiv `.bin` by `write_bin` below (12-bit counts of about
1/250 g through a calibration of the header, 300 samples per page of hex text; 760 MB)
and as an ActiGraph wGT3X-BT `.gt3x` by `accelcal.simulate.write_gt3x` (a zip of log.bin,
one ACTIVITY record a second of 12-bit samples at 1/256 g, stored; 278 MB), made once in
`--dir`. Whole processes, run in turn (alternating), `--repeats` rounds after one that
writes the bytecode caches (the children run as an installed package does, with its
modules' bytecode cached: `bench_week.user_env`), the best wall time and the least peak
resident memory (the child's ``ru_maxrss``) of each kept:

- baseline: an interpreter with numpy, scipy's optimizer and accelcal's command line
  loaded, doing nothing (what the memory figures are measured above);
- floor: a process that reads the file with actfast's reader (the Rust one a user could
  call; it reads the .gt3x's ACTIVITY records too) and makes one numpy pass over the samples
  (their sum);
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
import sys
import time
from pathlib import Path

import numpy as np
from bench_week import measure, waited

FS = 100.0
T0 = 1_700_000_000

BASELINE = "import numpy, scipy.optimize, accelcal.cli"
FLOOR = """
import sys, numpy as np, actfast
d = actfast.read(sys.argv[1])  # .cwa/.bin: "high_frequency"; .gt3x: "acceleration"
acc = next(s["acceleration"] for s in d["timeseries"].values() if "acceleration" in s)
print(float(np.asarray(acc).sum(dtype=np.float64)))
"""
ACTIPY = """
import sys, actipy
_, info = actipy.read_device(sys.argv[1], lowpass_hz=None, calibrate_gravity=True,
                             detect_nonwear=False, resample_hz=None, verbose=False)
print(info.get("CalibOK"), info.get("CalibErrorAfter(mg)"))
"""


def make_week(folder: Path, days: int, fmt: str = "cwa") -> Path:
    """folder/week{days}.{fmt}: `days` simulated days at 100 Hz (made once)."""
    from accelcal import simulate

    path = folder / f"week{days}.{fmt}"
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

    if fmt == "bin":
        return write_bin(path, days_of(), days=days)
    if fmt == "gt3x":  # a wGT3X-BT's ACTIVITY records: what actfast (the floor) reads
        return simulate.write_gt3x(path, days_of(), t0=T0, record="activity")
    return simulate.write_cwa(path, days_of(), t0=T0)


BIN_HEADER = """Device Identity
Device Unique Serial Code:123456
Device Type:GENEActiv
Device Model:1.2
Device Firmware Version:Ver06.17 15June23
Calibration Date:2023-01-01 00:00:00:000

Device Capabilities
Accelerometer Range:-8 to 8
Accelerometer Resolution:0.0039
Accelerometer Units:g
Light Meter Range:0 to 20000
Light Meter Resolution:3 to 48
Light Meter Units:lux
Temperature Sensor Range:0 to 70
Temperature Sensor Resolution:0.1
Temperature Sensor Units:deg. C

Configuration Info
Measurement Frequency:{fs:g} Hz
Measurement Period:{hours} Hours
Start Time:{start}
Time Zone:GMT +00:00

Trial Info
Study Centre:
Study Code:
Investigator ID:
Exercise Type:
Config Operator ID:
Config Time:{start}
Config Notes:
Extract Operator ID:
Extract Time:{start}
Extract Notes:

Subject Info
Device Location Code:left wrist
Subject Code:
Date of Birth:1900-01-01
Sex:
Height:
Weight:
Handedness Code:
Subject Notes:

Calibration Data
x gain:25000
x offset:0
y gain:25000
y offset:0
z gain:25000
z offset:0
Volts:300
Lux:800

Memory Status
Number of Pages:{pages}

"""


def _stamp(t: float) -> str:
    ms = round((t % 1) * 1000)
    return time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(int(t))) + f":{ms:03d}"


def write_bin(path: Path, recordings, *, days: int, t0: int = T0) -> Path:
    """Samples in g (at 100 Hz) as a GENEActiv .bin: counts ``round(g * 25000 / 100)``
    (gain 25000, offset 0) clipped to 12 bits, 300 samples a page; the last samples that
    do not fill a page are left out."""
    hexdigits = np.frombuffer(b"0123456789ABCDEF", np.uint8)
    shifts = np.arange(44, -1, -4, dtype=np.uint64)
    pages = days * int(86400 * FS) // 300
    tmp = path.with_suffix(".tmp")
    page = 0
    with tmp.open("wb") as f:
        f.write(BIN_HEADER.format(fs=FS, hours=24 * days, start=_stamp(t0),
                                  pages=pages).encode())
        for rec in recordings:
            m = len(rec) // 300 * 300
            raw = np.clip(np.round(rec.acc[:m] * 250.0), -2048, 2047).astype(np.int64) & 0xFFF
            word = (raw[:, 0] << 36 | raw[:, 1] << 24 | raw[:, 2] << 12).astype(np.uint64)
            text = hexdigits[(word[:, None] >> shifts) & np.uint64(0xF)].reshape(-1, 3600)
            temp = np.full(m // 300, 25.0) if rec.temperature is None else \
                rec.temperature[:m].reshape(-1, 300).mean(axis=1)
            for i in range(len(text)):
                t = t0 + page * 300 / FS
                f.write(f"Recorded Data\nDevice Unique Serial Code:123456\nSequence Number:"
                        f"{page}\nPage Time:{_stamp(t)}\nUnassigned:\nTemperature:"
                        f"{temp[i]:.1f}\nBattery voltage:4.0000\nDevice Status:Recording\n"
                        f"Measurement Frequency:{FS:.1f}\n".encode())
                f.write(text[i].tobytes() + b"\n")
                page += 1
    tmp.replace(path)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", type=Path, required=True)
    ap.add_argument("--days", type=int, default=7)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--formats", default="cwa,bin", help="comma-separated: cwa, bin, gt3x")
    args = ap.parse_args()
    formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    py = sys.executable
    # the console script a user runs (or what it runs, where it is not on PATH)
    script = shutil.which("accelcal")
    cli = [script] if script else [py, "-c", "import sys; from accelcal.cli import main; "
                                   "sys.exit(main(sys.argv[1:]))"]
    runs = {("", "baseline (interpreter, libraries loaded)"): waited([py, "-c", BASELINE])}
    paths = {}
    for fmt in formats:
        path = paths[fmt] = make_week(args.dir, args.days, fmt)
        runs[fmt, "accelcal calibrate"] = waited(
            [*cli, "calibrate", str(path), "-o", str(args.dir / f"cal_{fmt}.json")])
        if importlib.util.find_spec("actfast") is not None:
            runs[fmt, "floor (actfast read + one numpy pass)"] = waited(
                [py, "-c", FLOOR, str(path)])
        if importlib.util.find_spec("actipy") is not None:
            runs[fmt, "actipy read_device, calibrate_gravity"] = waited(
                [py, "-c", ACTIPY, str(path)])
    best: dict[tuple[str, str], tuple[float, float]] = {}
    measure(runs[formats[0], "accelcal calibrate"])  # writes the bytecode caches: not counted
    for _ in range(args.repeats):
        for key, argv in runs.items():
            wall, peak = measure(argv)
            old = best.get(key, (np.inf, np.inf))
            best[key] = (min(old[0], wall), min(old[1], peak))
    base_s, base = best["", "baseline (interpreter, libraries loaded)"]
    print(f"{args.days * 86400 * FS:.3g} samples, best of {args.repeats}, "
          f"load {os.getloadavg()[0]:.1f}; baseline {base_s:.2f} s, {base:.0f} MB")
    for fmt in formats:
        ours = best[fmt, "accelcal calibrate"]
        print(f"\n{paths[fmt].name}: {paths[fmt].stat().st_size / 1e6:.0f} MB")
        print("| process (whole) | seconds | peak RSS, MB (above the baseline) | "
              "time / accelcal's |")
        print("|---|---|---|---|")
        for (f, name), (wall, peak) in best.items():
            if f == fmt:
                print(f"| {name} | {wall:.2f} | {peak:.0f} ({peak - base:+.0f}) | "
                      f"{wall / ours[0]:.2f}x |")
    print(json.dumps({f"{f} {k}".strip(): {"s": v[0], "mb": v[1]}
                      for (f, k), v in best.items()}))


if __name__ == "__main__":
    main()
