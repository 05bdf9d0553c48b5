"""Recordings that several test modules share."""

from __future__ import annotations

import numpy as np

import accelcal
from accelcal import simulate


def hand_held(units: str) -> accelcal.Recording:
    """A quiet sensor rests on the table (its noise sets the floor), then is held by hand in
    20 poses whose tremor is several times that noise."""
    rng = np.random.default_rng(1)
    sensor = simulate.random_sensor(units, rng=rng, noise_mg=1.0)
    rest = simulate.lab_session(sensor, directions=[[0, 0, 1.0]], pose_seconds=(60, 60),
                                rng=rng)
    poses = simulate.lab_session(sensor, n_poses=20, tremor_mg=8.0, rng=rng)
    return accelcal.Recording(np.vstack([rest.recording.acc, poses.recording.acc]), 100.0,
                              units)
