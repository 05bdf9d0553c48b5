"""Gyroscope calibration on top of an accelerometer calibration: one frame for the IMU.

``w = Mg @ raw_g + Bg`` (rad/s or deg/s) in the calibrated accelerometer's axes. Fitted
from still periods joined by moves (`calibrate_gyro`, Tedaldi et al. 2014) or from the
Ferraris protocol (`ferraris`, Ferraris et al. 1995); `align` puts a separately sampled
gyroscope on the accelerometer's times; `imu_session` simulates a session with known truth.
"""

from __future__ import annotations

from .align import align
from .ferraris import FERRARIS_SECTIONS, FerrarisResult, ferraris, sections_from_json
from .fit import GYRO_MODELS, calibrate_gyro, move_residuals
from .model import GyroCalibration, GyroDiagnostics, GyroResult, GyroUncertainty
from .simulate import ImuSimulation, ferraris_session, imu_session, random_gyro

__all__ = [
    "FERRARIS_SECTIONS",
    "GYRO_MODELS",
    "FerrarisResult",
    "GyroCalibration",
    "GyroDiagnostics",
    "GyroResult",
    "GyroUncertainty",
    "ImuSimulation",
    "align",
    "calibrate_gyro",
    "ferraris",
    "ferraris_session",
    "imu_session",
    "move_residuals",
    "random_gyro",
    "sections_from_json",
]
