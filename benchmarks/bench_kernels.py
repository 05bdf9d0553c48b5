"""The numpy kernels beside the compiled ones: `accelcal calibrate week.npy` on either path.

    python benchmarks/bench_kernels.py --dir /tmp/week            # a week at 100 Hz
    python benchmarks/bench_kernels.py --dir /tmp/week --days 1 --repeats 2

The file is `bench_week.py`'s (one simulated week of wrist data at 100 Hz, 6.05e7 samples,
float32 `.npy`, made once in `--dir`). Whole processes of ``accelcal calibrate week.npy
--fs 100 -o cal.json``, with ``ACCELCAL_KERNELS=compiled`` and ``=numpy`` in turn,
`--repeats` rounds: the best wall time and peak resident memory of each, their ratio, and
a check that both wrote the same calibration to the bit (the still periods are the same).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from bench_week import FS, make_week, measure, waited


def run(argv: list[str], kernels: str) -> tuple[float, float]:
    """Wall seconds and peak resident MB of one `accelcal calibrate` on `kernels`."""
    return measure(waited(argv), {**os.environ, "ACCELCAL_KERNELS": kernels})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", type=Path, required=True)
    ap.add_argument("--days", type=int, default=7)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    path = make_week(args.dir, args.days)
    best: dict[str, tuple[float, float]] = {}
    cals = {}
    for _ in range(args.repeats):
        for kernels in ("compiled", "numpy"):
            out = args.dir / f"cal-{kernels}.json"
            argv = [sys.executable, "-c", "import sys; from accelcal.cli import main; "
                    "main(sys.argv[1:])", "calibrate", str(path), "--fs", str(FS), "-o",
                    str(out)]
            wall, peak = run(argv, kernels)
            old = best.get(kernels, (float("inf"), float("inf")))
            best[kernels] = (min(old[0], wall), min(old[1], peak))
            doc = json.loads(out.read_text())
            cals[kernels] = (doc["matrix"], doc["offset"])
    print(f"{args.days * 86400 * FS:.3g} samples, {path.stat().st_size / 1e6:.0f} MB float32 "
          f".npy, best of {args.repeats}, load {os.getloadavg()[0]:.1f}")
    print("| kernels | seconds | peak RSS (MB) |\n|---|---|---|")
    for name, (wall, peak) in best.items():
        print(f"| {name} | {wall:.2f} | {peak:.0f} |")
    c, n = best["compiled"], best["numpy"]
    print(f"numpy / compiled time: {n[0] / c[0]:.2f}x; the same calibration: "
          f"{cals['numpy'] == cals['compiled']}")


if __name__ == "__main__":
    main()
