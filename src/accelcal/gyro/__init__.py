"""Gyroscope calibration on top of an accelerometer calibration: one frame for the IMU.

``w = Mg @ raw_g + Bg`` (rad/s or deg/s) in the calibrated accelerometer's axes. Fitted
from still periods joined by moves (`calibrate_gyro`, Tedaldi et al. 2014) or from the
Ferraris protocol (`ferraris`, Ferraris et al. 1995); `align` puts a separately sampled
gyroscope on the accelerometer's times; `imu_session` simulates a session with known truth.
"""

from __future__ import annotations

from .fit import calibrate_gyro
from .model import GyroCalibration, GyroDiagnostics, GyroResult, GyroUncertainty
from .simulate import ImuSimulation, imu_session, random_gyro

__all__ = [
    "GyroCalibration",
    "GyroDiagnostics",
    "GyroResult",
    "GyroUncertainty",
    "ImuSimulation",
    "calibrate_gyro",
    "imu_session",
    "random_gyro",
]
