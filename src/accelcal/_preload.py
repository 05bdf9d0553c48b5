"""The fit's libraries, imported while the still detector reads a long recording.

`accelcal.estimate.least_squares` imports scipy.optimize when a fit first runs (not at
import: `accelcal --help` stays fast), and that costs half a second or more of imports
(scipy.linalg, sparse, special, fft). `solver_soon` starts that import on a daemon thread
beside the detector's pass, whose kernels release the GIL: the fit's own import then finds
the module loaded, or waits for the thread to finish it (Python's import lock). Nothing the
fit computes changes.
"""

from __future__ import annotations

import contextlib
import sys
import threading

__all__ = ["solver_soon"]


def solver_soon() -> None:
    """Start importing scipy.optimize on a daemon thread (nothing when it is loaded). A
    failed import is left to the fit's own to report; a failed run does not wait for it."""
    if "scipy.optimize" not in sys.modules:
        threading.Thread(target=_import_solver, daemon=True,
                         name="accelcal-solver-import").start()


def _import_solver() -> None:
    with contextlib.suppress(Exception):  # the fit imports it again and says why
        import scipy.optimize  # noqa: F401
