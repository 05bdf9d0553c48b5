"""A gyroscope on its own clock, interpolated onto the accelerometer's times."""

from __future__ import annotations

import numpy as np
import pytest

import accelcal
from accelcal.gyro import align


def test_linear_signals_are_interpolated_exactly():
    t = np.arange(200) * 0.01
    tg = 0.003 + np.arange(205) * 0.0099  # another rate and phase
    g = np.column_stack([tg * 3.0, -tg + 1.0, np.full_like(tg, 7.0)])
    out = align(t[1:], tg, g)
    assert np.allclose(out, np.column_stack([t[1:] * 3.0, -t[1:] + 1.0, np.full(199, 7.0)]))


def test_times_that_do_not_overlap_are_refused():
    t = np.arange(100) * 0.01
    with pytest.raises(accelcal.InputError, match="do not overlap: give both times on one clock"):
        align(t, t + 1e9, np.zeros((100, 3)))


def test_a_partial_overlap_names_the_samples_to_keep():
    t = np.arange(100) * 0.01
    with pytest.raises(accelcal.InputError, match="keep its samples 0 to 50"):
        align(t, np.arange(50) * 0.01, np.zeros((50, 3)))
    with pytest.raises(accelcal.InputError, match=r"\(50, 3\) array"):
        align(t, np.arange(50) * 0.01, np.zeros((49, 3)))
    with pytest.raises(accelcal.InputError, match="strictly increasing"):
        align(t[::-1], t, np.zeros((100, 3)))
