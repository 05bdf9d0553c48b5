"""`accelcal apply` on a week of Parquet beside pyarrow reading and writing the same file,
and `calibrate` of the demo's lab session beside importing numpy and scipy's optimizer.

    python benchmarks/bench_apply.py --dir /tmp/week            # a week at 100 Hz
    python benchmarks/bench_apply.py --dir /tmp/week --hours 24 --repeats 2

Files (made once in `--dir`): the week as Parquet (time float64, x, y, z float32; the
writer of `bench_memory.py`), a calibration of it, and the demo's 24-pose lab session as
CSV (`accelcal simulate lab`). Whole processes, run in turn, `--repeats` rounds, the best
wall time of each:

- `accelcal apply cal.json week.parquet -o out.parquet`, beside a pyarrow process that
  reads the same file by row groups and writes the same columns (time, x, y, z as float64)
  to a new Parquet file with the same writer settings (no dictionary pages): the floor
  of any apply;
- `accelcal calibrate lab.csv -o cal.json`, beside `python -c "import numpy,
  scipy.optimize"`: the start-up any fit pays.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_memory import write_parquet

PYARROW_COPY = """
import sys, pyarrow as pa, pyarrow.parquet as pq
src = pq.ParquetFile(sys.argv[1])
writer = None
for batch in src.iter_batches(batch_size=1 << 18):
    t = pa.Table.from_batches([batch])
    t = pa.table({n: t[n].cast(pa.float64()) for n in ("time", "x", "y", "z")})
    if writer is None:
        writer = pq.ParquetWriter(sys.argv[2], t.schema, use_dictionary=False)  # as accelcal
    writer.write_table(t)
writer.close()
"""
ACCELCAL = "import sys; from accelcal.cli import main; main(sys.argv[1:])"


def timed(argv: list[str]) -> float:
    t = time.perf_counter()
    res = subprocess.run(argv, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"{argv[:4]} failed: {res.stderr.strip()[-400:]}")
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", type=Path, required=True)
    ap.add_argument("--hours", type=float, default=168.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    d = args.dir
    d.mkdir(parents=True, exist_ok=True)
    week = d / f"week{args.hours:g}h.parquet"
    if not week.exists():
        write_parquet(week, args.hours, 100.0)
    cal, lab = d / "week_cal.json", d / "lab.csv"
    py = sys.executable
    if not cal.exists():
        subprocess.run([py, "-c", ACCELCAL, "calibrate", str(week), "-o", str(cal)], check=True,
                       capture_output=True)
    if not lab.exists():
        subprocess.run([py, "-c", ACCELCAL, "simulate", "lab", "-o", str(lab), "--seed",
                        "2020"], check=True, capture_output=True)
    runs = {
        "accelcal apply week.parquet": [py, "-c", ACCELCAL, "apply", str(cal), str(week), "-o",
                                        str(d / "out_accelcal.parquet")],
        "pyarrow read + write": [py, "-c", PYARROW_COPY, str(week), str(d / "out_pa.parquet")],
        "accelcal calibrate lab.csv": [py, "-c", ACCELCAL, "calibrate", str(lab), "-o",
                                       str(d / "lab_cal.json")],
        "import numpy, scipy.optimize": [py, "-c", "import numpy, scipy.optimize"],
    }
    best = {k: float("inf") for k in runs}
    for _ in range(args.repeats):
        for name, argv in runs.items():
            best[name] = min(best[name], timed(argv))
    print("| process | best (s) |\n|---|---|")
    for name, s in best.items():
        print(f"| {name} | {s:.2f} |")
    apply = best["accelcal apply week.parquet"] / best["pyarrow read + write"]
    lab = best["accelcal calibrate lab.csv"] / best["import numpy, scipy.optimize"]
    print(f"apply / pyarrow: {apply:.2f}x; lab calibrate / imports: {lab:.2f}x")


if __name__ == "__main__":
    main()
