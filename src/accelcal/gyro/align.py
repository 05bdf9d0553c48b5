"""A gyroscope sampled on its own clock, put on the accelerometer's sample times.

Two files with their own time columns (imu_tk's pair of text files, or two devices on one
clock) become one table: each gyro axis is interpolated linearly at the accelerometer's
times. Times must be on the same clock (both since the epoch, or both since one start).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._errors import InputError

__all__ = ["align"]


def _times(t: Any, name: str) -> np.ndarray:
    a = np.asarray(t, dtype=np.float64)
    if a.ndim != 1 or len(a) < 2:
        raise InputError(f"`{name}` must be a 1-d array of at least 2 times (s), got shape "
                         f"{a.shape}")
    if not np.all(np.isfinite(a)) or not np.all(np.diff(a) > 0):
        raise InputError(f"`{name}` must be finite and strictly increasing (s)")
    return a


def align(time: Any, gyro_time: Any, gyro: Any) -> np.ndarray:
    """The gyroscope's samples interpolated at the accelerometer's times.

    Parameters
    ----------
    time : (n,) array, s
        The accelerometer's sample times.
    gyro_time : (m,) array, s
        The gyroscope's sample times, on the same clock.
    gyro : (m, 3) array, raw units
        The gyroscope's samples.

    Returns
    -------
    (n, 3) float64 array, raw units

    Raises
    ------
    InputError
        When the two do not overlap, or the accelerometer's times reach beyond the
        gyroscope's by more than one gyro interval (the message gives the samples to keep).

    Examples
    --------
    >>> t = np.arange(5) * 0.01
    >>> align(t, t + 0.005, np.arange(15.0).reshape(5, 3))[1:3, 0]
    array([1.5, 4.5])
    """
    t = _times(time, "time")
    tg = _times(gyro_time, "gyro_time")
    g = np.asarray(gyro)
    if g.ndim != 2 or g.shape != (len(tg), 3) or g.dtype.kind not in "iuf":
        raise InputError(f"`gyro` must be an ({len(tg)}, 3) array of numbers (one row per "
                         f"gyro time), got shape {g.shape}")
    if t[-1] < tg[0] or tg[-1] < t[0]:
        raise InputError(
            f"the gyroscope ({tg[0]:.6g} to {tg[-1]:.6g} s) and the accelerometer "
            f"({t[0]:.6g} to {t[-1]:.6g} s) do not overlap: give both times on one clock")
    step = float(np.median(np.diff(tg)))
    outside = (t < tg[0] - step) | (t > tg[-1] + step)
    if np.any(outside):
        inside = np.flatnonzero(~outside)
        raise InputError(
            f"the accelerometer's times reach beyond the gyroscope's ({tg[0]:.6g} to "
            f"{tg[-1]:.6g} s): keep its samples {inside[0]} to {inside[-1]} (the common span)")
    g = g.astype(np.float64, copy=False)
    return np.column_stack([np.interp(t, tg, g[:, k]) for k in range(3)])
