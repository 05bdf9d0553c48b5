"""Clean exits: run one `accelcal` command many times, each in a fresh process, and count
the runs that did not end with exit code 0, by code (134: the process aborted).

Run on demand (not in CI):

    python benchmarks/bench_exit.py [--runs 300] [--jobs 1] [-- info FILE]

The default command is `accelcal info` on imu_tk's whitespace-separated Xsens recording
(``../shared/realdata/imu_tk/xsens_acc.mat``; a simulated whitespace-separated file of the
same shape when that folder is absent). pyarrow's streaming CSV reader over a Python file
object once let an Arrow thread release the file while the interpreter exited, and the
process aborted ("terminate called without an active exception", exit 134) about once in
a few hundred runs; `accelcal.io._text` now hands Arrow only Arrow's own buffers. The
stderr of the first failing run is printed.
"""

from __future__ import annotations

import argparse
import collections
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

_ACCELCAL = shutil.which("accelcal") or sys.exit("the accelcal command is not installed")
_REAL = Path(__file__).resolve().parents[2] / "shared" / "realdata" / "imu_tk" / "xsens_acc.mat"


def whitespace_recording(folder: Path, rows: int = 51_175) -> Path:
    """A whitespace-separated ``t x y z`` text of `rows` samples at 100 Hz (imu_tk's
    layout, counts around 33000), written into `folder`."""
    import numpy as np

    rng = np.random.default_rng(0)
    t = 0.03 + np.arange(rows) / 100.0
    acc = 33_000 + 300 * rng.standard_normal((rows, 3))
    path = folder / "xsens_like.mat"
    np.savetxt(path, np.column_stack([t, acc]), fmt="%15.7e", delimiter="")
    return path


def run_many(argv: list[str], runs: int, jobs: int) -> tuple[collections.Counter[int], str]:
    """(Exit codes and their counts, the stderr of the first run that failed)."""
    def once(_: int) -> tuple[int, str]:
        done = subprocess.run(argv, capture_output=True, text=True)
        return done.returncode, done.stderr

    codes: collections.Counter[int] = collections.Counter()
    first = ""
    with ThreadPoolExecutor(jobs) as pool:
        for code, err in pool.map(once, range(runs)):
            codes[code] += 1
            if code and not first:
                first = err
    return codes, first


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=300)
    ap.add_argument("--jobs", type=int, default=1, help="processes at a time")
    ap.add_argument("command", nargs="*", help="accelcal's arguments (default: info FILE)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        command = args.command or ["info", str(_REAL if _REAL.exists()
                                               else whitespace_recording(Path(tmp)))]
        argv = [_ACCELCAL, *command]
        t0 = time.perf_counter()
        codes, first = run_many(argv, args.runs, args.jobs)
        seconds = time.perf_counter() - t0
    failed = sum(n for code, n in codes.items() if code)
    print(f"accelcal {' '.join(command)}: {args.runs} runs in {seconds:.0f} s, "
          f"{failed} not exit 0")
    for code, n in sorted(codes.items()):
        print(f"  exit {code}: {n}")
    if first:
        print("stderr of the first failing run:\n" + first.rstrip())


if __name__ == "__main__":
    main()
