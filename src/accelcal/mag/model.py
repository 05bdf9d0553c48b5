r"""The magnetometer calibration and its fit's result: parameters apart from their estimation.

.. math::

    m = M_m\, r_m + B_m \qquad (\text{rows of samples: } M = R_m M_m^\top + B_m),

with :math:`|m| = F`, the local field strength, in every orientation. :math:`B_m` is the
hard iron (in output units; the raw reading of a zero field is the centre
:math:`c = -M_m^{-1} B_m`), :math:`M_m` the soft iron and the axes' misalignment. Its frame
(`MagCalibration.frame`) says which of the equally good rotations of :math:`M_m` is written:

- ``"symmetric"``: :math:`M_m` symmetric (Magneto's and ArduPilot's form), for a
  magnetometer calibrated alone: the field's norm cannot tell its axes' rotation;
- ``"accelerometer"``: :math:`M_m = R S` with `S` symmetric and `R` the rotation into the
  calibrated accelerometer's axes, fixed by the dip over the session's still periods.

Units: the output is in `units` (uT, nT, G, mG, or "raw": the scale of the raw readings'
mean norm, when no field strength is known); the raw readings in `raw_units`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._errors import InputError
from .._format import with_sigma
from .._units import FIELD_UNITS, MAG_RAW_UNITS
from .._values import numbers, one_of

__all__ = [
    "FIELD_UNITS",
    "FRAMES",
    "MAG_RAW_UNITS",
    "MagCalibration",
    "MagCoverage",
    "MagDiagnostics",
    "MagResult",
    "MagUncertainty",
    "per_ut",
]

MAG_UNITS: tuple[str, ...] = (*FIELD_UNITS, "raw")  # output units of a calibration
FRAMES: tuple[str, ...] = ("symmetric", "accelerometer")
_UT = {"uT": 1.0, "nT": 1e-3, "G": 100.0, "mG": 0.1}  # microtesla per unit


def per_ut(units: str) -> float:
    """Units per microtesla (1 for uT, 1000 for nT, 0.01 for G, 10 for mG).

    >>> per_ut("G"), per_ut("nT")
    (0.01, 1000.0)
    """
    if units not in _UT:
        raise InputError(f"field units must be one of {', '.join(FIELD_UNITS)}, got {units!r}")
    return 1.0 / _UT[units]


def _optional_float(value: Any, name: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
        raise InputError(f"`{name}` must be a number or None, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise InputError(f"`{name}` must be finite, got {x}")
    return x


@dataclass(frozen=True, eq=False)
class MagCalibration:
    """A magnetometer calibration ``m = matrix @ raw + offset``.

    Parameters
    ----------
    matrix : (3, 3) array
        `Mm`: output units per raw unit (soft iron and axes).
    offset : (3,) array, output units
        `Bm`: the hard iron, so that ``|m| = field`` in every orientation.
    units : {"uT", "nT", "G", "mG", "raw"}
        Output units ("raw": the raw readings' scale, no field strength known).
    raw_units : {"uT", "nT", "G", "mG", "counts", "unknown"}
        What the magnetometer reports.
    field : float
        The field strength `F` the calibrated readings have, output units.
    dip_deg : float, optional
        The inclination (dip) of the field, degrees, positive downward (the Earth's
        northern hemisphere), as the session's still periods measure it (frame
        "accelerometer"), else None.
    dip_sigma_deg : float, optional
        Its 1-sigma, degrees.
    frame : {"symmetric", "accelerometer"}
        "symmetric": `matrix` is symmetric (Magneto's, ArduPilot's form); "accelerometer":
        `matrix` maps into the calibrated accelerometer's axes.

    Examples
    --------
    >>> cal = MagCalibration(np.eye(3) * 2.0, np.array([-10.0, 0.0, 0.0]), units="uT",
    ...                      raw_units="counts", field=48.0)
    >>> cal.apply(np.array([[29.0, 0.0, 0.0]]))
    array([[48.,  0.,  0.]])
    >>> cal.hard_iron + 0.0
    array([5., 0., 0.])
    >>> MagCalibration.from_dict(cal.to_dict()).field
    48.0
    >>> cal.invert(cal.apply(np.array([[1.0, 2.0, 3.0]])))
    array([[1., 2., 3.]])
    """

    matrix: np.ndarray
    offset: np.ndarray
    units: str = "raw"
    raw_units: str = "unknown"
    field: float = 1.0
    dip_deg: float | None = None
    dip_sigma_deg: float | None = None
    frame: str = "symmetric"

    def __post_init__(self) -> None:
        m = numbers(self.matrix, "matrix", (3, 3))
        s = np.linalg.svd(m, compute_uv=False)
        if not s[-1] > s[0] * 1e-12:
            raise InputError("`matrix` of the magnetometer is singular: a calibration must be "
                             "invertible")
        object.__setattr__(self, "matrix", m)
        object.__setattr__(self, "offset", numbers(self.offset, "offset", (3,)))
        one_of(self.units, "units", MAG_UNITS)
        one_of(self.raw_units, "raw_units", MAG_RAW_UNITS)
        one_of(self.frame, "frame", FRAMES)
        f = _optional_float(self.field, "field")
        if f is None or not f > 0:
            raise InputError(f"`field` must be a positive field strength, got {self.field!r}")
        object.__setattr__(self, "field", f)
        object.__setattr__(self, "dip_deg", _optional_float(self.dip_deg, "dip_deg"))
        object.__setattr__(self, "dip_sigma_deg",
                           _optional_float(self.dip_sigma_deg, "dip_sigma_deg"))

    def apply(self, raw: Any) -> np.ndarray:
        """Calibrated field ((n, 3), output units) of raw samples ((n, 3), raw units)."""
        raw = np.asarray(raw)
        if raw.ndim != 2 or raw.shape[1] != 3 or raw.dtype.kind not in "iuf":
            raise InputError(f"`raw` must be an (n, 3) array of numbers, got shape {raw.shape}")
        return raw.astype(np.float64, copy=False) @ self.matrix.T + self.offset

    def invert(self, m: Any) -> np.ndarray:
        """Raw samples ((n, 3)) that `apply` maps to the field `m` ((n, 3), output units)."""
        m = np.asarray(m, dtype=np.float64)
        return np.linalg.solve(self.matrix, (m - self.offset).T).T

    @property
    def hard_iron(self) -> np.ndarray:
        """The raw reading of a zero field, ``-Mm^-1 Bm`` ((3,), raw units): the centre of
        the raw readings' ellipsoid."""
        return -np.linalg.solve(self.matrix, self.offset)

    @property
    def soft_iron(self) -> np.ndarray:
        """The symmetric part of `matrix`: ``S`` of ``Mm = R S`` (polar decomposition),
        (3, 3), output units per raw unit; `matrix` itself in the symmetric frame."""
        _u, s, vt = np.linalg.svd(self.matrix)
        return (vt.T * s) @ vt

    @property
    def rotation(self) -> np.ndarray:
        """`R` of ``Mm = R S``: the rotation from the symmetric frame into the output axes
        (the identity in the symmetric frame)."""
        u, _, vt = np.linalg.svd(self.matrix)
        return u @ vt

    @property
    def axes(self) -> np.ndarray:
        """The soft iron's scale factors (eigenvalues of `soft_iron`, ascending), output
        units per raw unit."""
        return np.linalg.svd(self.matrix, compute_uv=False)[::-1]

    def to_dict(self) -> dict[str, Any]:
        """The ``magnetometer`` section of a calibration file (matrix, offset, units, field,
        dip, frame)."""
        return {"matrix": self.matrix.tolist(), "offset": self.offset.tolist(),
                "units": self.units, "raw_units": self.raw_units, "field": self.field,
                "dip_deg": self.dip_deg, "dip_sigma_deg": self.dip_sigma_deg,
                "frame": self.frame, "hard_iron": self.hard_iron.tolist(),
                "convention": "m = matrix @ raw + offset (output units; |m| = field; frame "
                              "'accelerometer': the calibrated accelerometer's axes)"}

    @classmethod
    def from_dict(cls, d: Any) -> MagCalibration:
        """Build from a ``magnetometer`` section (``matrix`` and ``offset`` required; other
        keys default: units "raw", field 1, frame "symmetric"; unknown keys ignored)."""
        if not isinstance(d, dict) or "matrix" not in d or "offset" not in d:
            raise InputError("a `magnetometer` section must be an object with `matrix` (3x3) "
                             f"and `offset` (3 numbers), got {str(d)[:60]}")
        return cls(d["matrix"], d["offset"], d.get("units") or "raw",
                   d.get("raw_units") or "unknown",
                   1.0 if d.get("field") is None else d["field"], d.get("dip_deg"),
                   d.get("dip_sigma_deg"), d.get("frame") or "symmetric")


@dataclass(frozen=True, eq=False)
class MagUncertainty:
    """1-sigma uncertainties of a magnetometer calibration.

    Attributes
    ----------
    matrix : (3, 3) array, output units per raw unit
    offset : (3,) array, output units
    hard_iron : (3,) array, raw units
        Of the centre ``-Mm^-1 Bm``.
    axes_pct : (3,) array
        Of the soft iron's scale factors (`MagCalibration.axes`), percent.
    field : float
        Of the field strength, output units (0 when it was given).
    dip_deg : float, optional
        Of the dip, degrees (frame "accelerometer").
    rotation_deg : (3,) array, optional
        Of the rotation into the accelerometer's axes about its x, y and z axes, degrees.
    covariance : (12, 12) array
        Of (matrix entries row by row, offset), output units.
    """

    matrix: np.ndarray
    offset: np.ndarray
    hard_iron: np.ndarray
    axes_pct: np.ndarray
    field: float
    covariance: np.ndarray
    dip_deg: float | None = None
    rotation_deg: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"matrix": self.matrix.tolist(), "offset": self.offset.tolist(),
                "hard_iron": self.hard_iron.tolist(), "axes_pct": self.axes_pct.tolist(),
                "field": self.field, "dip_deg": self.dip_deg,
                "rotation_deg": None if self.rotation_deg is None
                else self.rotation_deg.tolist()}


@dataclass(frozen=True, eq=False)
class MagCoverage:
    """Which directions of the sphere the calibrated field was seen along.

    The sphere is cut into 100 sections of equal area (MotionCal's regions: a cap at each
    pole, rings of 15 and 34 sections between; Leopardi's recursive zonal equal-area
    partition), in the calibrated sensor's axes; a section is covered when at least
    `MIN_PER_SECTION` samples (interference left out) point into it.

    Attributes
    ----------
    sections : int
        Sections covered, of `total`.
    total : int
    counts : (100,) int array
        Samples per section (see `section_of` for the numbering).
    missing : tuple of str
        The sensor's axis directions ("+x", "-z", ...) that no covered section lies within
        45 degrees of: the field was never seen along them.
    spread_deg : float
        The largest angle between a sample's direction and their mean direction, degrees
        (how far the sensor turned, as the field saw it).
    """

    sections: int
    total: int
    counts: np.ndarray
    missing: tuple[str, ...]
    spread_deg: float

    @property
    def fraction(self) -> float:
        """Sections covered over all sections (0..1)."""
        return self.sections / self.total

    def to_dict(self) -> dict[str, Any]:
        return {"sections": self.sections, "total": self.total,
                "fraction": round(self.fraction, 4), "missing": list(self.missing),
                "spread_deg": self.spread_deg, "counts": np.asarray(self.counts).tolist()}


@dataclass(frozen=True, eq=False)
class MagDiagnostics:
    """How the magnetometer fit went.

    Attributes
    ----------
    n_samples : int
        Samples fitted (every sample is a point on the sphere, moves included).
    noise : float
        The readings' noise, the robust standard deviation of the |m| residual, output
        units (estimated from the residuals).
    residual_rms : float
        RMS of ``|m| - field`` over the samples not counted as interference, output units.
    residual_pct : float
        The same in percent of the field.
    residual_before_pct : float
        The spread (RMS) of the raw readings' norm about their mean, percent of the mean:
        what an uncalibrated sensor shows.
    interference : int
        Samples further than `INTERFERENCE_SIGMA` noise standard deviations off the
        field (a motor, a steel table): down-weighted by the robust loss, counted here.
    coverage : MagCoverage
    dop : dict of str to float
        Dilution of precision of the parameters (relative: per unit of noise over the
        field, times the square root of the samples), unit-free.
    condition : float
        Condition number of the fit's normal matrix (normalised parameters).
    n_still : int
        Still periods whose dip fixed the rotation to the accelerometer (0 alone).
    dip_rms_deg : float
        RMS of the still periods' dip about the fitted one, degrees (NaN alone).
    dip_scatter_deg : float
        Scatter of the dip beyond the sensors' noise, degrees.
    field_source : str
        "given", "wmm" (the World Magnetic Model) or "mean norm" (the raw readings').
    field_variation_pct : float
        How much the field strength changes over the session: the range of the |m|
        medians over time windows, percent of the field.
    iterations : int
    converged : bool
    """

    n_samples: int
    noise: float
    residual_rms: float
    residual_pct: float
    residual_before_pct: float
    interference: int
    coverage: MagCoverage
    dop: dict[str, float] = field(default_factory=dict)
    condition: float = float("nan")
    n_still: int = 0
    dip_rms_deg: float = float("nan")
    dip_scatter_deg: float = 0.0
    field_source: str = "given"
    field_variation_pct: float = 0.0
    iterations: int = 0
    converged: bool = True

    def to_dict(self) -> dict[str, Any]:
        num = (lambda x: float(x) if np.isfinite(x) else None)  # noqa: E731
        return {"n_samples": self.n_samples, "noise": num(self.noise),
                "residual_rms": num(self.residual_rms), "residual_pct": num(self.residual_pct),
                "residual_before_pct": num(self.residual_before_pct),
                "interference": self.interference, "dop": {k: num(v) for k, v in
                                                           self.dop.items()},
                "condition": num(self.condition), "n_still": self.n_still,
                "dip_rms_deg": num(self.dip_rms_deg),
                "dip_scatter_deg": num(self.dip_scatter_deg),
                "field_source": self.field_source,
                "field_variation_pct": num(self.field_variation_pct),
                "iterations": self.iterations, "converged": self.converged}


@dataclass(frozen=True, eq=False)
class MagResult:
    """A magnetometer calibration with its 1-sigma uncertainty and the fit's diagnostics."""

    calibration: MagCalibration
    uncertainty: MagUncertainty
    diagnostics: MagDiagnostics
    warnings: tuple[str, ...] = ()

    def apply(self, raw: Any) -> np.ndarray:
        """`MagCalibration.apply`."""
        return self.calibration.apply(raw)

    def to_dict(self) -> dict[str, Any]:
        """The ``magnetometer`` section of a calibration file: matrix, offset, units, field,
        dip, uncertainty, coverage and diagnostics (JSON-ready)."""
        out = self.calibration.to_dict()
        out["uncertainty"] = self.uncertainty.to_dict()
        out["coverage"] = self.diagnostics.coverage.to_dict()
        out["diagnostics"] = self.diagnostics.to_dict()
        out["warnings"] = list(self.warnings)
        return out

    @classmethod
    def from_dict(cls, d: Any) -> MagResult:
        """Read a ``magnetometer`` section back (what `to_dict` wrote)."""
        cal = MagCalibration.from_dict(d)
        u, g, c = d.get("uncertainty"), d.get("diagnostics"), d.get("coverage")
        if not all(isinstance(x, dict) for x in (u, g, c)):
            raise InputError("a `magnetometer` section needs `uncertainty`, `coverage` and "
                             "`diagnostics` objects to be read as a fit's result; use "
                             "MagCalibration.from_dict for the calibration alone")
        nan = (lambda x: float("nan") if x is None else float(x))  # noqa: E731
        unc = MagUncertainty(
            matrix=numbers(u["matrix"], "uncertainty.matrix", (3, 3)),
            offset=numbers(u["offset"], "uncertainty.offset", (3,)),
            hard_iron=numbers(u["hard_iron"], "uncertainty.hard_iron", (3,)),
            axes_pct=numbers(u["axes_pct"], "uncertainty.axes_pct", (3,)),
            field=nan(u["field"]), covariance=np.full((12, 12), np.nan),
            dip_deg=_optional_float(u.get("dip_deg"), "uncertainty.dip_deg"),
            rotation_deg=None if u.get("rotation_deg") is None else numbers(
                u["rotation_deg"], "uncertainty.rotation_deg", (3,)))
        cov = MagCoverage(int(c["sections"]), int(c["total"]),
                          np.asarray(c["counts"], dtype=np.int64),
                          tuple(map(str, c["missing"])), nan(c["spread_deg"]))
        diag = MagDiagnostics(
            n_samples=int(g["n_samples"]), noise=nan(g["noise"]),
            residual_rms=nan(g["residual_rms"]), residual_pct=nan(g["residual_pct"]),
            residual_before_pct=nan(g["residual_before_pct"]),
            interference=int(g["interference"]), coverage=cov,
            dop={k: nan(v) for k, v in g["dop"].items()}, condition=nan(g["condition"]),
            n_still=int(g["n_still"]), dip_rms_deg=nan(g["dip_rms_deg"]),
            dip_scatter_deg=nan(g["dip_scatter_deg"]), field_source=str(g["field_source"]),
            field_variation_pct=nan(g["field_variation_pct"]),
            iterations=int(g["iterations"]), converged=bool(g["converged"]))
        return cls(cal, unc, diag, tuple(d.get("warnings", ())))

    def __str__(self) -> str:
        """Field, dip, hard iron (raw units), soft-iron axes, residual and coverage, each
        value with its 1-sigma."""
        cal, unc, dg = self.calibration, self.uncertainty, self.diagnostics
        units = cal.units if cal.units != "raw" else "raw-norm units"
        raw = cal.raw_units if cal.raw_units != "unknown" else "raw units"
        frame = ("in the accelerometer's axes" if cal.frame == "accelerometer"
                 else "symmetric matrix (no accelerometer: its axes' rotation is not seen)")
        source = {"given": "given", "wmm": "World Magnetic Model",
                  "mean norm": "the raw readings' mean norm"}.get(dg.field_source,
                                                                  dg.field_source)
        lines = [
            f"magnetometer ({frame}): {dg.n_samples} samples, residual |m| RMS "
            f"{dg.residual_rms:.3g} {units} ({dg.residual_pct:.2f} %; "
            f"{dg.residual_before_pct:.1f} % before)",
            f"field: {with_sigma(cal.field, unc.field)} {units} ({source})",
        ]
        if cal.dip_deg is not None:
            lines.append(f"dip: {with_sigma(cal.dip_deg, unc.dip_deg or 0.0)} deg over "
                         f"{dg.n_still} still periods (scatter {dg.dip_scatter_deg:.2f} deg)")
        lines.append(f"hard iron ({raw}): " + "  ".join(
            f"{a} {with_sigma(c, s)}" for a, c, s in zip("xyz", cal.hard_iron, unc.hard_iron,
                                                          strict=True)))
        lines.append(f"soft-iron axes ({units} per {raw}): " + "  ".join(
            f"{g:.5g} +- {p:.2f} %" for g, p in zip(cal.axes, unc.axes_pct, strict=True)))
        cov = dg.coverage
        lines.append(f"coverage: {cov.sections} of {cov.total} sections of the sphere; "
                     f"interference: {dg.interference} samples")
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)
