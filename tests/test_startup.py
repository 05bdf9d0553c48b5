"""Start-up stays light: `import accelcal` and `accelcal --help` load no heavy library
(the time itself is measured in benchmarks/bench_startup.py, not asserted here)."""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("scipy", "polars", "pyarrow", "matplotlib", "dask", "distributed", "actfast",
         "pygt3x", "pandas", "tqdm")

_PROBE = """
import contextlib, io, sys
{code}
print(",".join(sorted({{m.split(".")[0] for m in sys.modules}} & set({heavy!r}))))
"""


@pytest.mark.parametrize("code", [
    "import accelcal",
    "from accelcal.cli import run\nwith contextlib.redirect_stdout(io.StringIO()):\n"
    "    run(['--help'])",
    "from accelcal.cli import run\nwith contextlib.redirect_stdout(io.StringIO()):\n"
    "    run(['calibrate', '--help'])",
])
def test_nothing_heavy_is_imported_until_used(code):
    out = subprocess.run([sys.executable, "-c", _PROBE.format(code=code, heavy=HEAVY)],
                         check=True, capture_output=True, text=True).stdout.strip()
    assert out == "", f"{code!r} imported {out}"
