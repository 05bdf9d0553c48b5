"""accelcal: calibrate MEMS accelerometers, and the IMU around them, from still periods.

The front doors: `read` (or `scan`, chunk by chunk) a recording, `find_still` its still
periods, `calibrate` it (``f = M @ raw + B``), `Calibration.apply` the result, `allan` for
noise, `calibrate_imu` for the gyroscope on top (`ImuCalibration` holds both sensors), `plan`
for the next poses of a session. Submodules: `model`, `still`, `fit`, `noise`, `gyro`, `imu`,
`imu_calibration`, `guide` (plan), `live`, `ggir`, `simulate`, `io`, `export`, `report`,
`batch`; `options` holds the option specs.
"""

from __future__ import annotations

from typing import Any

from ._errors import (
    AccelcalError,
    AccelcalWarning,
    ConvergenceError,
    InputError,
    InsufficientDataError,
    Notice,
)
from ._version import __version__
from .fit import CalibrationResult, Status
from .imu_calibration import ImuCalibration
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
    "ImuCalibration",
    "InputError",
    "InsufficientDataError",
    "Notice",
    "Recording",
    "RecordingStream",
    "Status",
    "StillPeriods",
    "TemperatureTerms",
    "__version__",
    "allan",
    "calibrate",
    "calibrate_imu",
    "find_still",
    "plan",
    "read",
    "scan",
]


def read(path: Any, **kwargs: Any) -> Recording:
    """Read a whole recording (any supported format); see `accelcal.io.read`."""
    from .io import read as _read

    return _read(path, **kwargs)


def allan(x: Any, fs: float, **kwargs: Any) -> Any:
    """Overlapping Allan deviation; see `accelcal.noise.allan`."""
    from .noise import allan as _allan

    return _allan(x, fs, **kwargs)


def scan(path: Any, **kwargs: Any) -> RecordingStream:
    """A recording read chunk by chunk, in bounded memory; see `accelcal.io.scan`."""
    from .io import scan as _scan

    return _scan(path, **kwargs)


def calibrate_imu(recording: Recording, **kwargs: Any) -> Any:
    """The accelerometer, then the gyroscope on top; see `accelcal.imu.calibrate_imu`."""
    from .imu import calibrate_imu as _calibrate_imu

    return _calibrate_imu(recording, **kwargs)


def plan(periods: StillPeriods, **kwargs: Any) -> Any:
    """The next poses of a calibration session; see `accelcal.guide.plan`."""
    from .guide import plan as _plan

    return _plan(periods, **kwargs)
