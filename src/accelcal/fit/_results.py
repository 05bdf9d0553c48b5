"""The typed results of a fit: its verdict, uncertainty, coverage and diagnostics."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._format import details, short
from ..estimate import Identifiability
from ..model import Calibration
from ..still import StillPeriods

__all__ = ["CalibrationResult", "Coverage", "Diagnostics", "Status", "TemperatureChoice",
           "Uncertainty"]


class Status(enum.Enum):
    """Verdict of a fit."""

    OK = "ok"
    POOR = "poor"  # a calibration was found, but see the warnings


@dataclass(frozen=True)
class Uncertainty:
    """1-sigma uncertainties of a calibration.

    Attributes
    ----------
    matrix : (3, 3) array
        Standard error of every matrix entry (0 for entries the model fixes).
    offset : (3,) array, output units
    offset_tc, gain_tc : (3,) arrays or None
        Of the temperature terms, when fitted.
    covariance : (p, p) array
        Of the model parameters `names`, in the fit's normalised coordinates.
    names : tuple of str
    """

    matrix: np.ndarray
    offset: np.ndarray
    covariance: np.ndarray
    names: tuple[str, ...]
    offset_tc: np.ndarray | None = None
    gain_tc: np.ndarray | None = None


@dataclass(frozen=True)
class Coverage:
    """How well the still periods cover the sphere of orientations.

    Attributes
    ----------
    reach : (3, 2) array
        Per axis, the largest component of the gravity direction along +axis and -axis
        (1 means a period had that axis straight up / down).
    octants : (8,) int array
        Periods per octant of the sphere.
    distinct : int
        Number of distinct orientations (directions more than 10 degrees apart).
    """

    reach: np.ndarray
    octants: np.ndarray
    distinct: int

    def missing(self, level: float = 0.7) -> list[str]:
        """Axis directions no period points within ~45 degrees of (e.g. ["+x", "-y"])."""
        out = []
        for k, ax in enumerate("xyz"):
            if self.reach[k, 0] < level:
                out.append(f"+{ax}")
            if self.reach[k, 1] < level:
                out.append(f"-{ax}")
        return out


@dataclass(frozen=True)
class Diagnostics:
    """How the fit went.

    Attributes
    ----------
    n_periods, n_samples : int
        Still periods and samples used.
    residuals_mg : (k,) array
        |f| - g of every period after calibration, mg (vector norm of the error for `full`).
    residuals_before_mg : (k,) array or None
        The same before calibration, when the raw units are g or m/s^2 (None for counts).
    rms_before_mg, rms_after_mg : float
        Weighted RMS of the above (before is NaN for counts).
    scatter_mg : float
        Extra per-period scatter tau beyond the sample noise, mg.
    inliers : (k,) bool array
        Periods within 3 sigma after the fit.
    dop : dict of str to float
        Geometric dilution of precision per parameter (1-3 is good, > 30 unobservable).
    condition : float
        Condition number of the normal matrix (normalised coordinates).
    iterations : int
    converged : bool
    coverage : Coverage
    mean_abs_before_mg, mean_abs_after_mg : float
        GGIR's figure: mean of | |f| - g | over the still periods, mg.
    held_out_mg : float
        RMS norm error on still periods left out of the fit (5-fold cross-validation,
        periods interleaved in time), mg: what the calibration does on data it has not seen.
    hours_still : float
        Total length of the still periods used, hours.
    identifiability : Identifiability or None
        The geometry's verdict on every parameter (`dop` and `condition` as a record, with
        the poses that would firm up the weak ones).
    """

    n_periods: int
    n_samples: int
    residuals_mg: np.ndarray
    residuals_before_mg: np.ndarray | None
    rms_before_mg: float
    rms_after_mg: float
    scatter_mg: float
    inliers: np.ndarray
    dop: dict[str, float]
    condition: float
    iterations: int
    converged: bool
    coverage: Coverage
    solver: str
    loss: str
    mean_abs_before_mg: float = float("nan")
    mean_abs_after_mg: float = float("nan")
    held_out_mg: float = float("nan")
    hours_still: float = float("nan")
    identifiability: Identifiability | None = None


@dataclass(frozen=True)
class TemperatureChoice:
    """Whether temperature terms were fitted, and why.

    Attributes
    ----------
    fitted : bool
    reason : str
        Why, in words: "as asked", what the still periods lack ("the still periods have
        no temperature reading"), or the held-out errors with and without the terms.
    """

    fitted: bool
    reason: str

    def __str__(self) -> str:
        head = "temperature terms fitted" if self.fitted else "no temperature terms"
        return f"{head} ({self.reason})"


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """A calibration with its uncertainty, diagnostics and provenance.

    `warnings` holds the fit's warnings as `accelcal.Notice` records: each is its text (a
    ``str``) with a machine-readable ``kind`` ("coverage", "weak", "redundancy",
    "outliers") and the ``fix`` it suggests. `temperature_choice` records whether
    temperature terms were fitted and why (`accelcal.fit.fit` sets it; None where no choice
    was recorded, as for GGIR's method).
    """

    calibration: Calibration
    uncertainty: Uncertainty
    diagnostics: Diagnostics
    status: Status
    message: str
    warnings: tuple[str, ...]
    still: StillPeriods
    provenance: dict[str, Any] = field(default_factory=dict)
    temperature_choice: TemperatureChoice | None = None

    def __str__(self) -> str:
        """A short summary: the verdict, the error after, M and B (`details` has the rest)."""
        return short(self)

    def details(self) -> str:
        """Every figure of the fit as aligned lines, 1-sigma beside each parameter (what
        `accelcal calibrate` prints after which model and why, `accelcal.summary.format_result`)."""
        return details(self)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the calibration file's contents plus the fit's facts)."""
        d = self.diagnostics
        u = self.uncertainty
        out = self.calibration.to_dict()
        out["uncertainty"] = {"matrix": u.matrix.tolist(), "offset": u.offset.tolist()}
        if u.offset_tc is not None:
            out["uncertainty"]["offset_tc"] = u.offset_tc.tolist()
            out["uncertainty"]["gain_tc"] = u.gain_tc.tolist() if u.gain_tc is not None else None
        out["fit"] = {
            "status": self.status.value,
            "message": self.message,
            "warnings": [str(w) for w in self.warnings],
            "solver": d.solver,
            "loss": d.loss,
            "n_periods": d.n_periods,
            "n_samples": d.n_samples,
            "rms_before_mg": _num(d.rms_before_mg),
            "rms_after_mg": _num(d.rms_after_mg),
            "scatter_mg": _num(d.scatter_mg),
            "mean_abs_before_mg": _num(d.mean_abs_before_mg),
            "mean_abs_after_mg": _num(d.mean_abs_after_mg),
            "held_out_mg": _num(d.held_out_mg),
            "temperature_choice": None if self.temperature_choice is None else {
                "fitted": self.temperature_choice.fitted,
                "reason": self.temperature_choice.reason},
            "hours_still": _num(d.hours_still),
            "iterations": d.iterations,
            "converged": d.converged,
            "condition": _num(d.condition),
            "dop": {k: _num(v) for k, v in d.dop.items()},
            "coverage": {"reach": d.coverage.reach.tolist(),
                         "octants": d.coverage.octants.tolist(),
                         "distinct": d.coverage.distinct},
        }
        out["still"] = {"units": self.still.units, "n": self.still.n.tolist(),
                        "mean": self.still.mean.tolist(),
                        "temperature": [_num(t) for t in self.still.temperature]}
        out["provenance"] = dict(self.provenance)
        return out


def _num(x: float) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)
