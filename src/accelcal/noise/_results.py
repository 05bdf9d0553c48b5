"""The noise layer's results: the Allan-deviation curve and the readings taken from it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._errors import InputError

__all__ = ["AllanDeviation", "AxisNoise", "NoiseReport", "Reading"]


@dataclass(frozen=True, eq=False)
class AllanDeviation:
    """Overlapping Allan deviation with confidence intervals (made by `allan`).

    Attributes
    ----------
    tau : (k,) array, s
        Cluster times :math:`\\tau = m / f_s`.
    m : (k,) int array
        Cluster sizes in samples.
    adev : (k,) or (k, p) array, units of the input
        Overlapping Allan deviation; the shape follows the input ((n,) gives (k,)).
    adev_low, adev_high : arrays like `adev`
        Lower and upper bound of the `confidence` interval.
    edf : array like `adev`
        Equivalent degrees of freedom of each variance estimate.
    noise_slope : array like `adev`
        The log-log slope of the power-law noise assumed for the EDF at each point
        (-1, -1/2, 0 or +1/2).
    n_clusters : (k,) int array
        Number of overlapping second differences, :math:`n + 1 - 2m`.
    fs : float
        Sample rate, Hz.
    n_samples : int
        Samples per axis.
    confidence : float
        Probability content of the intervals (0.683 is 1 sigma).
    """

    tau: np.ndarray
    m: np.ndarray
    adev: np.ndarray
    adev_low: np.ndarray
    adev_high: np.ndarray
    edf: np.ndarray
    noise_slope: np.ndarray
    n_clusters: np.ndarray
    fs: float
    n_samples: int
    confidence: float

    @property
    def n_axes(self) -> int:
        """Number of axes (1 for a 1-D input)."""
        return 1 if self.adev.ndim == 1 else int(self.adev.shape[1])

    def axis(self, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(adev, adev_low, adev_high, edf)`` of axis `j`, each (k,)."""
        arrays = (self.adev, self.adev_low, self.adev_high, self.edf)
        if self.adev.ndim == 1:
            if j != 0:
                raise InputError(f"`j` must be 0 for a single-axis curve, got {j}")
            return arrays
        return tuple(a[:, j] for a in arrays)  # type: ignore[return-value]


@dataclass(frozen=True)
class Reading:
    """One noise reading with its uncertainty, or the reason it could not be read.

    Attributes
    ----------
    value : float or None
        The reading; None when the feature is not present in the curve.
    sigma : float or None
        Its 1-sigma uncertainty (from the Allan-deviation confidence intervals).
    low, high : float or None
        Its interval at the curve's confidence level.
    tau_min, tau_max : float or None
        The range of cluster times (s) the reading was taken from.
    reason : str or None
        Why the reading is not determined (None when it is).
    """

    value: float | None
    sigma: float | None = None
    low: float | None = None
    high: float | None = None
    tau_min: float | None = None
    tau_max: float | None = None
    reason: str | None = None

    @property
    def determined(self) -> bool:
        """True when the reading has a value."""
        return self.value is not None

    def scaled(self, factor: float) -> Reading:
        """The same reading multiplied by a positive `factor` (a change of units)."""
        if self.value is None:
            return self
        return Reading(
            self.value * factor,
            _mul(self.sigma, factor),
            _mul(self.low, factor),
            _mul(self.high, factor),
            self.tau_min,
            self.tau_max,
            None,
        )

    def to_dict(self) -> dict[str, float | str | None]:
        """JSON-ready dict of the fields."""
        return {
            "value": self.value,
            "sigma": self.sigma,
            "low": self.low,
            "high": self.high,
            "tau_min": grid_time(self.tau_min),
            "tau_max": grid_time(self.tau_max),
            "reason": self.reason,
        }


@dataclass(frozen=True)
class AxisNoise:
    """The IEEE Std 952 readings of one axis.

    Attributes
    ----------
    noise_density : Reading
        Velocity random walk :math:`N`, units/sqrt(Hz) (ADEV of the -1/2 line at 1 s).
    white_sigma : Reading
        Per-sample white-noise standard deviation at the recording's rate,
        :math:`N \\sqrt{f_s}`, units.
    bias_instability : Reading
        :math:`B` = flat minimum / 0.664, units.
    bias_instability_tau : float or None
        Cluster time of the minimum, s.
    random_walk : Reading
        Rate random walk :math:`K`, units/sqrt(s) (ADEV of the +1/2 line at 3 s).
    random_walk_bound : Reading
        The upper bound on :math:`K` that the curve's longest cluster time gives,
        :math:`\\sigma(\\tau_{max}) \\sqrt{3 / \\tau_{max}}` with :math:`\\sigma(\\tau_{max})`
        at its one-sided 95 % upper confidence limit, units/sqrt(s) (see
        `noise_readings`); it holds whether or not `random_walk` is determined, and is what
        a filter can take where it is not.
    """

    noise_density: Reading
    white_sigma: Reading
    bias_instability: Reading
    bias_instability_tau: float | None
    random_walk: Reading
    random_walk_bound: Reading = Reading(None, reason="no cluster time")


@dataclass(frozen=True, eq=False)
class NoiseReport:
    """Noise readings of every axis and the curve they were read from.

    Attributes
    ----------
    fs : float
        Sample rate, Hz.
    units : str
        Units of the samples (the readings carry units, units/sqrt(Hz), units/sqrt(s)).
    axes : dict of str to AxisNoise
        Readings per axis name.
    curve : AllanDeviation
        The Allan deviation the readings come from.
    """

    fs: float
    units: str
    axes: dict[str, AxisNoise]
    curve: AllanDeviation

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (floats, strings, lists and None only)."""
        axes: dict[str, Any] = {}
        for j, (name, ax) in enumerate(self.axes.items()):
            adev, low, high, _ = self.curve.axis(j)
            readings = {
                "noise_density": ax.noise_density,
                "white_sigma": ax.white_sigma,
                "bias_instability": ax.bias_instability,
                "random_walk": ax.random_walk,
                "random_walk_bound": ax.random_walk_bound,
            }
            entry: dict[str, Any] = {key: r.value for key, r in readings.items()}
            entry["bias_instability_tau"] = grid_time(ax.bias_instability_tau)
            entry["tau"] = [grid_time(t) for t in self.curve.tau]
            entry["adev"] = [float(v) for v in adev]
            entry["adev_low"] = [float(v) for v in low]
            entry["adev_high"] = [float(v) for v in high]
            entry["readings"] = {key: r.to_dict() for key, r in readings.items()}
            axes[name] = entry
        return {
            "fs": float(self.fs),
            "units": self.units,
            "confidence": float(self.curve.confidence),
            "n_samples": int(self.curve.n_samples),
            "axes": axes,
        }


_GRID_DIGITS = 12  # a cluster time m / fs is exact to ~1e-15; its last digits are noise


def grid_time(tau: float | None) -> float | None:
    """A cluster time of the grid ``m / fs`` as JSON holds it: rounded to 12 significant
    digits, so that the float noise of the division (and of a rate estimated from time
    stamps) does not show as 0.0039999999999995595 for 4 ms. Fitted readings are kept
    whole.

    >>> grid_time(1 / 250.00000000002754), grid_time(65.53599999999278), grid_time(None)
    (0.004, 65.536, None)
    """
    return None if tau is None else float(f"{float(tau):.{_GRID_DIGITS}g}")


def _mul(v: float | None, factor: float) -> float | None:
    """`v` times `factor`, None staying None."""
    return None if v is None else v * factor
