r"""Temperature drift of still readings, for recordings in one orientation.

A full temperature calibration (``fit(..., temperature=True)``) needs still periods in many
orientations *and* over a temperature range. A sensor left still in a climate chamber gives
only one orientation; what it does determine is how its reading drifts with temperature:

.. math::

    m_i = m_0 + s\,(T_i - T_0) + e_i ,

fitted per axis by weighted least squares (weights n_i / s_i^2, the period means'
precision, scaled by the residual scatter), and the same for the norm :math:`|m_i|`. The
slope `s` mixes offset and gain drift of that axis as the axis is oriented; the norm slope
in g per degC is the error a calibration without temperature terms leaves per degree.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ._errors import InputError, InsufficientDataError
from .still import StillPeriods

__all__ = ["TemperatureDrift", "temperature_drift"]

_MIN_RANGE = 3.0  # degC


@dataclass(frozen=True)
class TemperatureDrift:
    """Linear drift of still readings with temperature.

    Attributes
    ----------
    t0 : float
        Reference temperature, degC (weighted mean of the periods').
    offset : (3,) array, raw units
        Mean reading at `t0`.
    slope, slope_sigma : (3,) arrays, raw units per degC
        Drift of each axis' reading and its 1-sigma uncertainty.
    norm_slope, norm_slope_sigma : float, raw units per degC
        Drift of the norm of the reading.
    t_min, t_max : float
        Temperature span of the periods, degC.
    n_periods : int
    units : str
    """

    t0: float
    offset: np.ndarray
    slope: np.ndarray
    slope_sigma: np.ndarray
    norm_slope: float
    norm_slope_sigma: float
    t_min: float
    t_max: float
    n_periods: int
    units: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                for k, v in self.__dict__.items()}


def temperature_drift(periods: StillPeriods) -> TemperatureDrift:
    """Fit the linear drift of the still means (and their norm) with temperature.

    Parameters
    ----------
    periods : StillPeriods
        Still periods with temperatures (NaN rows are left out), any orientation(s).

    Returns
    -------
    TemperatureDrift

    Raises
    ------
    InputError
        When `periods` is not a `StillPeriods` table.
    InsufficientDataError
        When fewer than 3 periods have a temperature or they span less than 3 degC.
    """
    if not isinstance(periods, StillPeriods):
        raise InputError(f"`periods` must be StillPeriods (from accelcal.find_still), got "
                         f"{type(periods).__name__}")
    ok = np.isfinite(periods.temperature) & np.all(np.isfinite(periods.mean), axis=1)
    p = periods.select(ok)
    span = float(np.ptp(p.temperature)) if len(p) else 0.0
    if len(p) < 3 or span < _MIN_RANGE:
        raise InsufficientDataError(
            f"{len(p)} still periods with a temperature spanning {span:.1f} degC: need at least "
            f"3 periods over {_MIN_RANGE:.0f} degC or more to measure drift")
    var = np.where(np.isfinite(p.std), p.std, 0.0) ** 2 / p.n[:, None]
    var = np.maximum(var, 1e-12 * np.max(var) + 1e-300)
    w = 1.0 / var.mean(axis=1)
    t0 = float(np.sum(w * p.temperature) / np.sum(w))
    x = p.temperature - t0
    cols = [p.mean[:, k] for k in range(3)] + [np.linalg.norm(p.mean, axis=1)]
    fits = [_line(x, y, w) for y in cols]
    return TemperatureDrift(
        t0=t0, offset=np.array([f[0] for f in fits[:3]]),
        slope=np.array([f[1] for f in fits[:3]]),
        slope_sigma=np.array([f[2] for f in fits[:3]]),
        norm_slope=fits[3][1], norm_slope_sigma=fits[3][2],
        t_min=float(p.temperature.min()), t_max=float(p.temperature.max()),
        n_periods=len(p), units=p.units,
    )


def _line(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[float, float, float]:
    """Weighted straight line: intercept, slope, slope's sigma (scaled by the scatter)."""
    a = np.column_stack([np.ones_like(x), x]) * np.sqrt(w)[:, None]
    b = y * np.sqrt(w)
    coef, *_ = np.linalg.lstsq(a, b, rcond=None)
    r = b - a @ coef
    dof = max(len(y) - 2, 1)
    s2 = max(float(r @ r) / dof, 1.0) if len(y) > 2 else 1.0
    cov = np.linalg.inv(a.T @ a) * s2
    return float(coef[0]), float(coef[1]), float(np.sqrt(cov[1, 1]))
