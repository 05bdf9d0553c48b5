"""The `accelcal` command line: parse, call the library, print. Nothing else lives here.

`main` is the console entry point; `run(argv)` runs one command in process and returns its
exit code (0 done, 2 bad usage or input, 3 data that cannot support the request, 4 a batch
with files not calibrated, 130/143 interrupted or terminated).
"""

from ._main import main, run

__all__ = ["main", "run"]
