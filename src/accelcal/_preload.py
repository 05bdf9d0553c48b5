"""The fit's libraries, loaded while the still detector reads a recording.

`accelcal.estimate.least_squares` imports scipy.optimize when a fit first runs (not at
import: `accelcal --help` stays fast), and that costs half a second or more of imports
(scipy.linalg, sparse, special, fft). `solver_soon` starts that import on a daemon thread
beside the detector's pass, whose kernels release the GIL: the fit's own import then finds
the module loaded, or waits for the thread to finish it (Python's import lock). Nothing the
fit computes changes. (The report's figures load matplotlib in worker processes of their
own: `accelcal.report.figure_workers`.)
"""

from __future__ import annotations

import contextlib
import sys
import threading

__all__ = ["settle", "solver_soon"]


# An import holds the GIL nearly throughout, and a thread that wants it back waits the
# switch interval (5 ms by default) each time: the detector's pass wants it every few
# milliseconds (its numpy calls and kernels release it), and beside the import ran several
# times slower (0.6 s alone, 3.9 s beside a thread that holds the GIL, 0.9 s at 0.2 ms).
_SWITCH_INTERVAL = 0.0002  # s, while the import runs


def solver_soon() -> None:
    """Start importing scipy.optimize on a daemon thread (nothing when it is loaded), with
    a short switch interval until it is done (restored then, unless changed meanwhile). A
    failed import is left to the fit's own to report; a failed run does not wait for it."""
    if "scipy.optimize" not in sys.modules:
        before = sys.getswitchinterval()
        sys.setswitchinterval(min(before, _SWITCH_INTERVAL))
        thread = threading.Thread(target=_import_solver,
                                  args=(before, sys.getswitchinterval()), daemon=True,
                                  name="accelcal-solver-import")
        _started.append(thread)
        thread.start()


_started: list[threading.Thread] = []  # every loading thread, for `settle`


def settle(timeout: float = 10.0) -> None:
    """Wait (up to `timeout` s in all) for the loading threads to finish: called before
    the process exits, so that the interpreter never finalizes while one of them is
    inside an import (an early error or Ctrl-C would then abort the process instead of
    exiting with its code)."""
    import time

    end = time.monotonic() + timeout
    for thread in _started:
        thread.join(max(0.0, end - time.monotonic()))


def _import_solver(before: float, ours: float) -> None:
    try:
        with contextlib.suppress(Exception):  # the fit imports it again and says why
            import scipy.optimize  # noqa: F401
    finally:
        if sys.getswitchinterval() == ours:
            sys.setswitchinterval(before)
