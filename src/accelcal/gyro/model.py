r"""The gyroscope calibration and its fit's result: parameters apart from their estimation.

.. math::

    \omega = M_g\, r_g + B_g \qquad (\text{rows of samples: } W = R_g M_g^\top + B_g)

`r_g` is what the gyroscope reports (counts, deg/s or rad/s), :math:`\omega` the body rate
in rad/s (or deg/s) expressed in the *calibrated accelerometer frame*, so that the IMU has
one frame. Column `j` of :math:`M_g` is gyro axis `j`'s direction in that frame times its
sensitivity: its length is the gain (output units per raw unit), its tilt toward accelerometer
axis `i` the misalignment :math:`\arctan(M_{g,ij} / M_{g,jj})`.

With g-sensitivity terms (``model='full+g'``) the bias also follows the specific force
`f` (calibrated accelerometer, in g): :math:`\omega = M_g r_g + B_g + G f`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._errors import InputError
from .._format import with_sigma
from .._values import numbers, one_of
from ..estimate import Identifiability

__all__ = [
    "GYRO_RAW_UNITS",
    "GYRO_UNITS",
    "GyroCalibration",
    "GyroDiagnostics",
    "GyroResult",
    "GyroUncertainty",
]

GYRO_UNITS: tuple[str, ...] = ("rad/s", "deg/s")
GYRO_RAW_UNITS: tuple[str, ...] = ("counts", "rad/s", "deg/s", "unknown")
_PER_RAD = {"rad/s": 1.0, "deg/s": 180.0 / math.pi}


def to_output(units: str) -> float:
    """Output units per rad/s (1 for rad/s, 57.29... for deg/s)."""
    return _PER_RAD[one_of(units, "units", GYRO_UNITS)]


@dataclass(frozen=True, eq=False)
class GyroCalibration:
    """A gyroscope calibration ``w = matrix @ raw + offset``.

    Parameters
    ----------
    matrix : (3, 3) array
        `Mg`: output units per raw unit, into the calibrated accelerometer frame.
    offset : (3,) array, output units
        `Bg`: minus the bias, so that a still gyroscope reads zero.
    units : {"rad/s", "deg/s"}
        Output units.
    raw_units : {"counts", "rad/s", "deg/s", "unknown"}
        What the gyroscope reports.
    g_sensitivity : (3, 3) array, output units per g, optional
        `G`: the rate error per unit of specific force (calibrated accelerometer axes).

    Examples
    --------
    >>> cal = GyroCalibration(np.eye(3) * 0.01, np.array([-0.1, 0.0, 0.0]))
    >>> cal.apply(np.array([[10.0, 0.0, 5.0]]))
    array([[0.  , 0.  , 0.05]])
    >>> GyroCalibration.from_dict(cal.to_dict()).offset
    array([-0.1,  0. ,  0. ])
    """

    matrix: np.ndarray
    offset: np.ndarray
    units: str = "rad/s"
    raw_units: str = "unknown"
    g_sensitivity: np.ndarray | None = None

    def __post_init__(self) -> None:
        m = numbers(self.matrix, "matrix", (3, 3))
        s = np.linalg.svd(m, compute_uv=False)
        if not s[-1] > s[0] * 1e-12:
            raise InputError("`matrix` of the gyroscope is singular: a calibration must be "
                             "invertible")
        object.__setattr__(self, "matrix", m)
        object.__setattr__(self, "offset", numbers(self.offset, "offset", (3,)))
        one_of(self.units, "units", GYRO_UNITS)
        one_of(self.raw_units, "raw_units", GYRO_RAW_UNITS)
        if self.g_sensitivity is not None:
            object.__setattr__(self, "g_sensitivity",
                               numbers(self.g_sensitivity, "g_sensitivity", (3, 3)))

    def _g_term(self, accel: Any, n: int) -> np.ndarray | float:
        """G f for the samples, or 0 without g-sensitivity terms."""
        if self.g_sensitivity is None:
            return 0.0
        if accel is None:
            raise InputError("this gyroscope calibration has g-sensitivity terms: pass "
                             "`accel`, the calibrated specific force of every sample in g")
        f = np.asarray(accel, dtype=np.float64)
        if f.shape != (n, 3):
            raise InputError(f"`accel` must be an ({n}, 3) array (specific force in g, one "
                             f"row per sample), got shape {f.shape}")
        return f @ self.g_sensitivity.T

    def apply(self, raw: Any, accel: Any = None) -> np.ndarray:
        """Calibrated rates ((n, 3), output units) of raw samples ((n, 3), raw units);
        `accel` ((n, 3), calibrated specific force in g) when the calibration has
        g-sensitivity terms."""
        raw = np.asarray(raw)
        if raw.ndim != 2 or raw.shape[1] != 3 or raw.dtype.kind not in "iuf":
            raise InputError(f"`raw` must be an (n, 3) array of numbers, got shape {raw.shape}")
        return (raw.astype(np.float64, copy=False) @ self.matrix.T + self.offset
                + self._g_term(accel, raw.shape[0]))

    def invert(self, w: Any, accel: Any = None) -> np.ndarray:
        """Raw samples ((n, 3)) that `apply` maps to the rates `w` ((n, 3), output units)."""
        w = np.asarray(w, dtype=np.float64)
        return np.linalg.solve(self.matrix, (w - self.offset - self._g_term(accel, len(w))).T).T

    def to_units(self, units: str) -> GyroCalibration:
        """The same calibration with output in `units` ("rad/s" or "deg/s")."""
        k = to_output(units) / to_output(self.units)
        g = None if self.g_sensitivity is None else self.g_sensitivity * k
        return GyroCalibration(self.matrix * k, self.offset * k, units, self.raw_units, g)

    @property
    def bias(self) -> np.ndarray:
        """Raw reading at zero rate, ``-Mg^-1 Bg`` ((3,), raw units)."""
        return -np.linalg.solve(self.matrix, self.offset)

    @property
    def gains(self) -> np.ndarray:
        """Sensitivity of each gyro axis (column norms of `matrix`), output units per raw unit."""
        return np.linalg.norm(self.matrix, axis=0)

    @property
    def misalignment_deg(self) -> np.ndarray:
        """(3, 3): entry (i, j) is gyro axis j's tilt toward accelerometer axis i, degrees
        (``atan2(M[i, j], M[j, j])``; zero on the diagonal)."""
        d = np.diag(self.matrix)
        out = np.degrees(np.arctan2(self.matrix, d[None, :]))
        np.fill_diagonal(out, 0.0)
        return out

    def to_dict(self) -> dict[str, Any]:
        """The ``gyroscope`` section of a calibration file (matrix, offset, units)."""
        return {"matrix": self.matrix.tolist(), "offset": self.offset.tolist(),
                "units": self.units, "raw_units": self.raw_units,
                "g_sensitivity": None if self.g_sensitivity is None
                else self.g_sensitivity.tolist(),
                "convention": "w = matrix @ raw + offset [+ g_sensitivity @ f, f the "
                              "calibrated specific force in g] (output units, axes of the "
                              "calibrated accelerometer)"}

    @classmethod
    def from_dict(cls, d: Any) -> GyroCalibration:
        """Build from a ``gyroscope`` section (``matrix`` and ``offset`` are required;
        ``units`` defaults to rad/s; other keys, such as ``uncertainty``, are ignored)."""
        if not isinstance(d, dict) or "matrix" not in d or "offset" not in d:
            raise InputError("a `gyroscope` section must be an object with `matrix` (3x3) and "
                             f"`offset` (3 numbers), got {str(d)[:60]}")
        return cls(d["matrix"], d["offset"], d.get("units") or "rad/s",
                   d.get("raw_units") or "unknown", d.get("g_sensitivity"))


@dataclass(frozen=True, eq=False)
class GyroUncertainty:
    """1-sigma uncertainties of a gyroscope calibration.

    Attributes
    ----------
    matrix : (3, 3) array, output units per raw unit
    offset : (3,) array, output units
    gain_pct : (3,) array
        Of each axis' gain, percent of the gain.
    misalignment_deg : (3, 3) array
        Of each tilt of `GyroCalibration.misalignment_deg` (zero on the diagonal).
    bias_dps : (3,) array, deg/s
        Of the bias: of the rate a still gyroscope reads after calibration (the error of
        the zero-rate reading, as a rate).
    covariance : (12, 12) array
        Of (matrix entries row by row, offset), output units.
    g_sensitivity : (3, 3) array, output units per g, optional
        Of the g-sensitivity terms, when fitted.
    """

    matrix: np.ndarray
    offset: np.ndarray
    gain_pct: np.ndarray
    misalignment_deg: np.ndarray
    bias_dps: np.ndarray
    covariance: np.ndarray
    g_sensitivity: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"matrix": self.matrix.tolist(), "offset": self.offset.tolist(),
                "gain_pct": self.gain_pct.tolist(),
                "misalignment_deg": self.misalignment_deg.tolist(),
                "bias_dps": self.bias_dps.tolist(),
                "g_sensitivity": None if self.g_sensitivity is None
                else self.g_sensitivity.tolist()}


@dataclass(frozen=True, eq=False)
class GyroDiagnostics:
    """How the gyroscope fit went.

    Attributes
    ----------
    method : str
        "moves" (rotations between still periods) or "ferraris" (labelled faces and turns).
    model : str
        "full" (12 parameters) or "bias" (the bias only, nominal gains).
    n_still : int
        Still periods whose gyro means gave the bias.
    moves : (m, 2) int array
        Sample ranges ``[start, stop)`` of the moves (or turns) used.
    residual_deg : (m,) array
        Per move, the angle between the gravity direction the gyroscope carries over and
        the one the accelerometer sees after it, degrees (for turns: the angle error).
    rms_deg : float
        RMS of `residual_deg`.
    scatter_deg : float
        Per-move scatter beyond the sensors' noise, degrees (0 when the noise explains all).
    turned_deg : (3,) array
        Coverage of the turn axes: the angle turned about each calibrated axis over all
        moves (integral of the absolute rate), degrees.
    dop : dict of str to float
        Dilution of precision of each matrix term (relative), from the moves alone.
    condition : float
        Condition number of the moves' normal matrix (dimensionless parameters).
    iterations : int
    converged : bool
    skipped : int
        Moves left out (a gap in the time stamps).
    identifiability : Identifiability or None
        The moves' verdict on the matrix terms (`dop` and `condition` as a record, with the
        turns that would firm up the weak ones).
    """

    method: str
    model: str
    n_still: int
    moves: np.ndarray
    residual_deg: np.ndarray
    rms_deg: float
    scatter_deg: float = 0.0
    turned_deg: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dop: dict[str, float] = field(default_factory=dict)
    condition: float = float("nan")
    iterations: int = 0
    converged: bool = True
    skipped: int = 0
    identifiability: Identifiability | None = None

    def to_dict(self) -> dict[str, Any]:
        num = (lambda x: float(x) if np.isfinite(x) else None)  # noqa: E731
        return {"method": self.method, "model": self.model, "n_still": self.n_still,
                "n_moves": len(self.moves), "moves": np.asarray(self.moves).tolist(),
                "residual_deg": np.asarray(self.residual_deg).tolist(),
                "rms_deg": num(self.rms_deg), "scatter_deg": num(self.scatter_deg),
                "turned_deg": np.asarray(self.turned_deg).tolist(),
                "dop": {k: num(v) for k, v in self.dop.items()},
                "condition": num(self.condition), "iterations": self.iterations,
                "converged": self.converged, "skipped": self.skipped}


@dataclass(frozen=True, eq=False)
class GyroResult:
    """A gyroscope calibration with its 1-sigma uncertainty and the fit's diagnostics."""

    calibration: GyroCalibration
    uncertainty: GyroUncertainty
    diagnostics: GyroDiagnostics
    warnings: tuple[str, ...] = ()

    def apply(self, raw: Any, accel: Any = None) -> np.ndarray:
        """`GyroCalibration.apply`."""
        return self.calibration.apply(raw, accel)

    def to_dict(self) -> dict[str, Any]:
        """The ``gyroscope`` section of the calibration file: matrix, offset, units,
        uncertainty and diagnostics (JSON-ready)."""
        out = self.calibration.to_dict()
        out["uncertainty"] = self.uncertainty.to_dict()
        out["diagnostics"] = self.diagnostics.to_dict()
        out["warnings"] = list(self.warnings)
        return out

    @classmethod
    def from_dict(cls, d: Any) -> GyroResult:
        """Read a ``gyroscope`` section back (what `to_dict` wrote)."""
        cal = GyroCalibration.from_dict(d)
        u, g = d.get("uncertainty"), d.get("diagnostics")
        if not isinstance(u, dict) or not isinstance(g, dict):
            raise InputError("a `gyroscope` section needs `uncertainty` and `diagnostics` "
                             "objects to be read as a fit's result; use "
                             "GyroCalibration.from_dict for the calibration alone")
        unc = GyroUncertainty(
            matrix=numbers(u["matrix"], "uncertainty.matrix", (3, 3)),
            offset=numbers(u["offset"], "uncertainty.offset", (3,)),
            gain_pct=numbers(u["gain_pct"], "uncertainty.gain_pct", (3,)),
            misalignment_deg=numbers(u["misalignment_deg"], "uncertainty.misalignment_deg",
                                      (3, 3)),
            bias_dps=numbers(u["bias_dps"], "uncertainty.bias_dps", (3,)),
            covariance=np.full((12, 12), np.nan),
            g_sensitivity=None if u.get("g_sensitivity") is None else numbers(
                u["g_sensitivity"], "uncertainty.g_sensitivity", (3, 3)))
        nan = (lambda x: float("nan") if x is None else float(x))  # noqa: E731
        diag = GyroDiagnostics(
            method=str(g["method"]), model=str(g["model"]), n_still=int(g["n_still"]),
            moves=np.asarray(g["moves"], dtype=np.int64).reshape(-1, 2),
            residual_deg=np.asarray(g["residual_deg"], dtype=float),
            rms_deg=nan(g["rms_deg"]), scatter_deg=nan(g["scatter_deg"]),
            turned_deg=np.asarray(g["turned_deg"], dtype=float),
            dop={k: nan(v) for k, v in g["dop"].items()}, condition=nan(g["condition"]),
            iterations=int(g["iterations"]), converged=bool(g["converged"]),
            skipped=int(g["skipped"]))
        return cls(cal, unc, diag, tuple(d.get("warnings", ())))

    def __str__(self) -> str:
        """Bias (deg/s; for raw units in deg/s or rad/s), the zero-rate reading in raw units,
        gains and misalignments with their 1-sigma (each value to its sigma's digits), and
        the move residuals."""
        cal, unc, dg = self.calibration, self.uncertainty, self.diagnostics
        k = to_output("deg/s") / to_output(cal.units)
        bias = cal.matrix @ cal.bias * k  # the rate a still gyroscope reads, deg/s
        gains = cal.gains
        mis = cal.misalignment_deg
        physical = cal.raw_units in _PER_RAD  # counts (or unknown units): no natural zero
        raw = cal.raw_units if cal.raw_units != "unknown" else "raw units"
        # the zero-rate reading's 1-sigma in raw units: the rate's, through each axis' gain
        sigma_raw = unc.bias_dps / (k * gains)
        lines = [
            f"gyroscope ({dg.method}, model {dg.model}): {len(dg.moves)} moves, "
            f"residual RMS {dg.rms_deg:.3f} deg, {dg.n_still} still periods",
            f"zero-rate reading ({raw}): " + "  ".join(
                f"{a} {with_sigma(c, s)}" for a, c, s in zip("xyz", cal.bias, sigma_raw,
                                                              strict=True)),
            f"gains ({cal.units} per raw unit): " + "  ".join(
                f"{a} {g:.6g} +- {p:.3f} %" for a, g, p in zip("xyz", gains, unc.gain_pct,
                                                              strict=True)),
            "misalignment (deg, gyro axis toward accelerometer axis):",
        ]
        for j, a in enumerate("xyz"):
            parts = [f"{a}->{'xyz'[i]} {mis[i, j]:+.3f} +- {unc.misalignment_deg[i, j]:.3f}"
                     for i in range(3) if i != j]
            lines.append("   " + "   ".join(parts))
        if physical:  # a rate of its own: raw 0 is no rate for counts (no natural zero)
            lines.insert(1, "bias (deg/s): " + "  ".join(
                f"{a} {with_sigma(b, s, sign=True)}"
                for a, b, s in zip("xyz", bias, unc.bias_dps, strict=True)))
        if cal.g_sensitivity is not None and unc.g_sensitivity is not None:
            lines.append("g-sensitivity (deg/s per g; row: gyro axis, column: force axis):")
            for i, a in enumerate("xyz"):
                lines.append(f"   {a}: " + "  ".join(
                    f"{cal.g_sensitivity[i, j] * k:+.4f} +- {unc.g_sensitivity[i, j] * k:.4f}"
                    for j in range(3)))
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)
