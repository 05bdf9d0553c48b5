"""`accelcal report` beside `accelcal calibrate` on the same file: what the report costs.

    python benchmarks/bench_report.py FILE [FILE ...] [--repeats 5]
    python benchmarks/bench_report.py ../shared/realdata/pygt3x/small.gt3x /tmp/dev/week7.cwa

Whole processes, as a user runs them (``accelcal calibrate FILE -o cal.json`` and
``accelcal report FILE -o report.html``), run in turn (alternating) after one round that
writes the bytecode caches, `--repeats` rounds; the best wall time of each is kept, with
the peak resident memory of the largest process of its tree (a report's figure workers
included). The ratio is the report's time over the calibration's.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
from bench_week import measure, waited


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+", type=Path)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    script = shutil.which("accelcal")
    cli = [script] if script else [sys.executable, "-c", "import sys; from accelcal.cli import "
                                   "main; sys.exit(main(sys.argv[1:]))"]
    out = Path(tempfile.mkdtemp(prefix="bench_report_"))
    runs = {}
    for f in args.files:
        runs[f.name, "calibrate"] = waited([*cli, "calibrate", str(f), "-o", str(out / "c.json")])
        runs[f.name, "report"] = waited([*cli, "report", str(f), "-o", str(out / "r.html")])
    for argv in runs.values():  # the bytecode caches written, the files in the page cache
        measure(argv)
    best: dict[tuple[str, str], tuple[float, float]] = {}
    for _ in range(args.repeats):
        for key, argv in runs.items():
            wall, peak = measure(argv)
            old = best.get(key, (np.inf, np.inf))
            best[key] = (min(old[0], wall), min(old[1], peak))
    print(f"best of {args.repeats}, load {os.getloadavg()[0]:.1f}")
    print("| file | calibrate s | report s | report / calibrate | report peak MB |")
    print("|---|---|---|---|---|")
    for f in args.files:
        c, r = best[f.name, "calibrate"], best[f.name, "report"]
        print(f"| {f.name} | {c[0]:.2f} | {r[0]:.2f} | {r[0] / c[0]:.2f}x | {r[1]:.0f} |")
    print(json.dumps({f"{k[0]} {k[1]}": {"s": v[0], "mb": v[1]} for k, v in best.items()}))
    shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
