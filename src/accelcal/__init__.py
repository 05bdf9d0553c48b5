"""accelcal: calibrate MEMS accelerometers from still periods.

The front doors: `read` a recording, `find_still` its still periods, `calibrate` it
(``f = M @ raw + B``), `Calibration.apply` the result, `allan` for noise. Submodules:
`model`, `still`, `fit`, `noise`, `simulate`, `io`, `export`, `report`.
"""

from __future__ import annotations

from typing import Any

from ._errors import (
    AccelcalError,
    AccelcalWarning,
    ConvergenceError,
    InputError,
    InsufficientDataError,
)
from ._version import __version__
from .fit import CalibrationResult, Status
from .model import Calibration, TemperatureTerms
from .pipeline import calibrate
from .recording import Recording, RecordingStream
from .still import StillPeriods, find_still

__all__ = [
    "AccelcalError",
    "AccelcalWarning",
    "Calibration",
    "CalibrationResult",
    "ConvergenceError",
    "InputError",
    "InsufficientDataError",
    "Recording",
    "RecordingStream",
    "Status",
    "StillPeriods",
    "TemperatureTerms",
    "__version__",
    "allan",
    "calibrate",
    "find_still",
    "read",
]


def read(path: Any, **kwargs: Any) -> Recording:
    """Read a whole recording (any supported format); see `accelcal.io.read`."""
    from .io import read as _read

    return _read(path, **kwargs)


def allan(x: Any, fs: float, **kwargs: Any) -> Any:
    """Overlapping Allan deviation; see `accelcal.noise.allan`."""
    from .noise import allan as _allan

    return _allan(x, fs, **kwargs)
