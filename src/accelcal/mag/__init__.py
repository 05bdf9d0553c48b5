"""Magnetometer calibration: hard and soft iron, and the axes of the accelerometer.

``m = Mm @ raw + Bm`` with ``|m| = F`` (the local field strength) in every orientation.
`calibrate_mag` fits it from every sample (Magneto's and ArduPilot's symmetric form alone;
with an accelerometer's calibration and still periods, in the calibrated accelerometer's
axes, the rotation fixed by the dip); `accelcal.mag.checks` holds the coverage and
plausibility rules; `plan_mag` names the orientations a session still needs;
`mag_session` and `imu_mag_session` simulate sessions with known truth.
"""

from __future__ import annotations

from .checks import COVERAGE_MIN, INTERFERENCE_SIGMA, coverage_of, section_of
from .field import WmmField, field_at
from .fit import DOP_MAX, calibrate_mag, dip_residuals, norm_residuals, parse_field
from .model import (
    FIELD_UNITS,
    MAG_RAW_UNITS,
    MagCalibration,
    MagCoverage,
    MagDiagnostics,
    MagResult,
    MagUncertainty,
)
from .plan import MAG_TARGET_SECTIONS, MagPlan, MagSuggestion, plan_mag
from .simulate import MagSimulation, imu_mag_session, mag_session, random_mag

__all__ = [
    "COVERAGE_MIN",
    "DOP_MAX",
    "FIELD_UNITS",
    "INTERFERENCE_SIGMA",
    "MAG_RAW_UNITS",
    "MAG_TARGET_SECTIONS",
    "MagCalibration",
    "MagCoverage",
    "MagDiagnostics",
    "MagPlan",
    "MagResult",
    "MagSimulation",
    "MagSuggestion",
    "MagUncertainty",
    "WmmField",
    "calibrate_mag",
    "coverage_of",
    "dip_residuals",
    "field_at",
    "imu_mag_session",
    "mag_session",
    "norm_residuals",
    "parse_field",
    "plan_mag",
    "random_mag",
    "section_of",
]
