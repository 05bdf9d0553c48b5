"""accelcal.bounds: the front door's checks (the bound itself is tested in test_model.py
against finite-difference Fisher information, and in test_fit.py against the fit)."""

from __future__ import annotations

import numpy as np
import pytest

from accelcal import InputError
from accelcal.bounds import cramer_rao_bound
from accelcal.model import Calibration

_CAL = Calibration(np.eye(3), np.zeros(3))
_DIRS = np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [-1, 1, 0], [0, -1, 1],
                  [1, 0, -1], [-1, -1, -1], [1, -1, 1], [-1, 0, 0]])


@pytest.mark.parametrize(
    ("directions", "n", "sigma", "match"),
    [
        (_DIRS[:, :2], np.full(10, 100), 0.01,
         r"^`directions` must be \(k, 3\) and `n` \(k,\), got shapes \(10, 2\) and \(10,\)$"),
        (_DIRS, np.full(9, 100), 0.01,
         r"^`directions` must be \(k, 3\) and `n` \(k,\), got shapes \(10, 3\) and \(9,\)$"),
        (_DIRS, np.full(10, 100), 0.0, r"^`sigma` must be positive, got 0\.0$"),
        (_DIRS, np.full(10, 100), float("nan"), r"^`sigma` must be positive, got nan$"),
    ],
)
def test_bad_arguments_are_named(directions, n, sigma, match):
    with pytest.raises(InputError, match=match):
        cramer_rao_bound(_CAL, directions, n, sigma)


def test_directions_need_not_be_unit_vectors():
    unit = _DIRS / np.linalg.norm(_DIRS, axis=1, keepdims=True)
    n = np.arange(100, 200, 10)
    np.testing.assert_allclose(cramer_rao_bound(_CAL, 3.0 * _DIRS, n, 0.01),
                               cramer_rao_bound(_CAL, unit, n, 0.01), rtol=1e-12)
