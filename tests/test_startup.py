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


_SOON = """
import sys, threading
from accelcal._preload import solver_soon
assert "scipy.optimize" not in sys.modules
solver_soon()
short = sys.getswitchinterval()  # while the import runs (the GIL changes hands sooner)
for t in threading.enumerate():
    if t.name == "accelcal-solver-import":
        t.join()
solver_soon()  # loaded: no second thread
print("scipy.optimize" in sys.modules,
      any(t.name == "accelcal-solver-import" for t in threading.enumerate()),
      short < 0.001, sys.getswitchinterval() == 0.005)
"""


def test_the_solver_is_loaded_soon_on_a_thread_of_its_own():
    out = subprocess.run([sys.executable, "-c", _SOON], check=True, capture_output=True,
                         text=True).stdout.split()
    assert out == ["True", "False", "True", "True"]  # the switch interval restored
