"""Peak memory of `accelcal calibrate` and `accelcal apply` on a long recording, per format.

Run on demand:

    python benchmarks/bench_memory.py [--hours 168] [--csv-hours 24] [--fs 100]
                                      [--formats npy,parquet,csv] [--dir DIR] [--reuse]

Writes a simulated free-living recording (a week at 100 Hz by default: 6.05e7 samples) one
day at a time as ``DIR/week.npy`` (an (n, 3) float32 array), ``DIR/week.parquet`` (columns
time float64 s, x, y, z float32) and, shorter (a day by default, `--csv-hours`), as
``DIR/day.csv`` (time, x, y, z). ``--formats cwa`` adds an Axivity ``week.cwa``. Each
command runs in a fresh process; its peak resident memory is the process's VmHWM (not
ru_maxrss, which keeps the forking parent's size across exec). Beside the commands:

- ``baseline``: an interpreter with the libraries loaded (``import accelcal, numpy,
  pyarrow, pyarrow.parquet, scipy.optimize``); the commands' memory *above* it is what the
  data cost;
- ``load whole + sum``: a process that reads the whole file into memory (``np.load``,
  ``pq.read_table``, ``pyarrow.csv.read_csv``) and sums it: what a reader that does not
  stream would need at least;
- ``accelcal.read``: the whole recording as one `Recording` (the samples keep the file's
  type: float32 stays float32).

The target is a peak at most 200 MB above the baseline for ``calibrate`` and ``apply`` on
every format, whatever the file's length.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

_HWM = """
hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1]
print(hwm, file=sys.stderr)
"""

_CLI = """
import sys
from accelcal.cli import run
code = run(sys.argv[1:])
""" + _HWM + "sys.exit(code)\n"

_BASELINE = "import sys, accelcal, numpy, pyarrow, pyarrow.parquet, scipy.optimize\n" + _HWM

_LOAD_SUM = """
import sys
import numpy as np
import pyarrow.compute as pc
p = sys.argv[1]
if p.endswith('.npy'):
    total = float(np.load(p).sum())
else:
    if p.endswith('.parquet'):
        import pyarrow.parquet as pq
        tbl = pq.read_table(p)
    else:
        import pyarrow.csv as pacsv
        tbl = pacsv.read_csv(p)
    total = sum(pc.sum(c).as_py() for c in tbl.columns)
""" + _HWM

_READ = """
import sys
import accelcal
rec = accelcal.read(sys.argv[1], fs=100.0)
print(rec.acc.dtype, rec.acc.shape)
""" + _HWM


def _days(hours: float, fs: float, seed: int = 7) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(time (k,) s, acc (k, 3) float32 g) of a simulated free-living recording, a day at
    a time."""
    from accelcal import simulate

    n_day = int(24 * 3600 * fs)
    n = int(hours * 3600 * fs)
    sensor = simulate.random_sensor("g", rng=seed)
    rng = np.random.default_rng(seed)
    pos = 0
    while pos < n:
        k = min(n_day, n - pos)
        sim = simulate.free_living(sensor, hours=k / fs / 3600, fs=fs, rng=rng)
        yield (pos + np.arange(k)) / fs, sim.recording.acc[:k].astype(np.float32)
        pos += k
        del sim


def write_npy(path: Path, hours: float, fs: float) -> int:
    n = int(hours * 3600 * fs)
    out = np.lib.format.open_memmap(path, mode="w+", dtype=np.float32, shape=(n, 3))
    pos = 0
    for _, acc in _days(hours, fs):
        out[pos : pos + len(acc)] = acc
        pos += len(acc)
    out.flush()
    del out
    return n


def _arrow_days(hours: float, fs: float) -> Iterator[object]:
    import pyarrow as pa

    for t, acc in _days(hours, fs):
        yield pa.table({"time": t, "x": acc[:, 0], "y": acc[:, 1], "z": acc[:, 2]})


def write_parquet(path: Path, hours: float, fs: float) -> int:
    import pyarrow.parquet as pq

    n = 0
    writer = None
    for tbl in _arrow_days(hours, fs):
        if writer is None:
            writer = pq.ParquetWriter(str(path), tbl.schema, use_dictionary=False)
        writer.write_table(tbl, row_group_size=1 << 20)
        n += tbl.num_rows
    assert writer is not None
    writer.close()
    return n


def write_csv(path: Path, hours: float, fs: float) -> int:
    import pyarrow.csv as pacsv

    n = 0
    writer = None
    for tbl in _arrow_days(hours, fs):
        if writer is None:
            writer = pacsv.CSVWriter(str(path), tbl.schema)
        writer.write_table(tbl)
        n += tbl.num_rows
    assert writer is not None
    writer.close()
    return n


def write_cwa(path: Path, hours: float, fs: float) -> int:
    from dataclasses import replace

    from accelcal import Recording, simulate

    def recs() -> Iterator[Recording]:
        for t, acc in _days(hours, fs):
            yield replace(Recording(acc=acc.astype(np.float64), fs=fs, units="g"), time=t)

    simulate.write_cwa(path, recs())
    from accelcal.io import scan

    return int(scan(path).n_samples or 0)


_WRITERS = {"npy": write_npy, "parquet": write_parquet, "csv": write_csv, "cwa": write_cwa}


def measure(code: str, *args: str) -> tuple[float, float, str]:
    """Wall seconds, peak RSS (MB) and "" (or the failure) of ``python -c CODE ARGS`` in a
    fresh process."""
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code, *args],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t
    lines = out.stderr.strip().splitlines()
    failed = "" if out.returncode == 0 else f" (exit {out.returncode}: {lines[-2:-1]})"
    return wall, int(lines[-1]) / 1024.0, failed


def _row(what: str, wall: float, peak: float, failed: str, base: float) -> None:
    print(f"| {what}{failed} | {wall:.1f} | {peak:.0f} | {peak - base:+.0f} |", flush=True)


def bench_format(fmt: str, path: Path, base: float, out_dir: Path) -> None:
    size = path.stat().st_size / 1e6
    print(f"| **{path.name}** ({size:.0f} MB on disk) | | | |", flush=True)
    if fmt != "cwa":
        _row("load whole + sum", *measure(_LOAD_SUM, str(path)), base)
        _row("`accelcal.read`", *measure(_READ, str(path)), base)
    cal = out_dir / f"cal_{fmt}.json"
    rate = [] if fmt == "cwa" else ["--fs", "100"]
    _row("`accelcal calibrate`", *measure(_CLI, "calibrate", str(path), *rate, "-o", str(cal)),
         base)
    target = out_dir / f"calibrated_{fmt}.{'parquet' if fmt == 'cwa' else fmt}"
    _row(f"`accelcal apply` -> {target.suffix}",
         *measure(_CLI, "apply", str(cal), str(path), *rate, "-o", str(target)), base)
    target.unlink(missing_ok=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=168.0, help="length of npy/parquet/cwa")
    ap.add_argument("--csv-hours", type=float, default=24.0, help="length of the CSV file")
    ap.add_argument("--fs", type=float, default=100.0)
    ap.add_argument("--formats", default="npy,parquet,csv")
    ap.add_argument("--dir", default="benchmarks/out")
    ap.add_argument("--reuse", action="store_true", help="reuse the files already in DIR")
    args = ap.parse_args()
    d = Path(args.dir)
    d.mkdir(parents=True, exist_ok=True)
    base_wall, base, _ = measure(_BASELINE)
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}")
    print("| what | seconds | peak RSS (MB) | above baseline (MB) |")
    print("|---|---|---|---|")
    _row("baseline: interpreter and libraries", base_wall, base, "", base)
    for fmt in args.formats.split(","):
        hours = args.csv_hours if fmt == "csv" else args.hours
        path = d / f"{'day' if fmt == 'csv' else 'week'}.{fmt}"
        if not (args.reuse and path.exists()):
            t = time.perf_counter()
            n = _WRITERS[fmt](path, hours, args.fs)
            print(f"(wrote {path}: {n:.3g} samples, {hours:g} h, "
                  f"{time.perf_counter() - t:.0f} s)", flush=True)
        bench_format(fmt, path, base, d)


if __name__ == "__main__":
    main()
