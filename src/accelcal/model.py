r"""The calibration value object: parameters apart from their estimation.

A calibration maps what the sensor reports to specific force,

.. math::

    f = M \, r + B, \qquad F = R M^\top + B \ \text{(rows of samples)},

with `M` (3x3) holding gains and axis non-orthogonality and `B` (3) the offsets in the
output units. With temperature terms (fitted by ``temperature=True``),

.. math::

    f = \operatorname{diag}(1 + k_t \Delta T)\, M r + B + B_t \Delta T,
    \qquad \Delta T = T - T_0 .

Still data see only :math:`|f|`, so `(M, B)` and `(Q M, Q B)` fit equally well for every
rotation `Q` (the gauge). `canonical` removes it: :math:`M = Q R` (QR decomposition, positive
diagonal) gives the upper-triangular form :math:`(R, Q^\top B)`. `centre` and `metric` are
gauge-free summaries for comparing calibrations.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ._errors import InputError

__all__ = ["FORMAT_VERSION", "MODELS", "STANDARD_GRAVITY", "Calibration", "gravity_for_units"]

FORMAT_VERSION = 1
STANDARD_GRAVITY = 9.80665  # m/s^2, by definition
MODELS: tuple[str, ...] = ("sphere", "gain", "triangular", "full", "custom")
OUTPUT_UNITS: tuple[str, ...] = ("g", "m/s^2")
_APPLY_CHUNK = 1 << 20


def gravity_for_units(units: str) -> float:
    """Standard gravity in `units` ("g" gives 1, "m/s^2" gives 9.80665)."""
    if units == "g":
        return 1.0
    if units == "m/s^2":
        return STANDARD_GRAVITY
    raise InputError(f"`units` must be 'g' or 'm/s^2', got {units!r}")


def _as_matrix(value: Any, name: str) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"`{name}` must be a 3x3 array of numbers: {exc}") from None
    if a.shape != (3, 3):
        raise InputError(f"`{name}` must be 3x3 (three rows of three), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"`{name}` holds a NaN or infinite value")
    return a


def _as_vector(value: Any, name: str) -> np.ndarray:
    try:
        v = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"`{name}` must be three numbers: {exc}") from None
    if v.shape != (3,):
        raise InputError(f"`{name}` must hold three numbers, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise InputError(f"`{name}` holds a NaN or infinite value")
    return v


@dataclass(frozen=True)
class TemperatureTerms:
    """Linear temperature drift of a calibration.

    Attributes
    ----------
    t0 : float
        Reference temperature, degC (the mean temperature of the still periods).
    offset_tc : (3,) array, output units per degC
        Drift of the offset `B` with temperature.
    gain_tc : (3,) array, 1/degC
        Relative drift of the gain of each output axis.
    """

    t0: float
    offset_tc: np.ndarray
    gain_tc: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def to_dict(self) -> dict[str, Any]:
        return {
            "t0": float(self.t0),
            "offset_tc": self.offset_tc.tolist(),
            "gain_tc": self.gain_tc.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TemperatureTerms:
        try:
            t0 = float(d["t0"])
        except (KeyError, TypeError, ValueError):
            raise InputError("`temperature.t0` must be a number (degC)") from None
        return cls(
            t0=t0,
            offset_tc=_as_vector(d.get("offset_tc", [0, 0, 0]), "temperature.offset_tc"),
            gain_tc=_as_vector(d.get("gain_tc", [0, 0, 0]), "temperature.gain_tc"),
        )


@dataclass(frozen=True, eq=False)
class Calibration:
    """A calibration ``f = matrix @ raw + offset`` (optionally with temperature terms).

    Parameters
    ----------
    matrix : (3, 3) array
        `M`: output units per raw unit.
    offset : (3,) array, output units
        `B`.
    model : str
        The model that produced it: "sphere", "gain", "triangular", "full" or "custom".
    units : {"g", "m/s^2"} or "unknown"
        Output units.
    gravity : float, optional
        Local gravity in output units that the fit aimed at.
    raw_units : str
        Units of the raw input ("counts", "g", "m/s^2", "unknown").
    temperature : TemperatureTerms, optional
        Linear temperature drift.

    Examples
    --------
    >>> import numpy as np
    >>> cal = Calibration(np.diag([2.0, 2.0, 2.0]), np.array([0.0, 0.0, -1.0]))
    >>> cal.apply(np.array([[0.0, 0.0, 1.0]]))
    array([[0., 0., 1.]])
    >>> cal.invert(cal.apply(np.array([[0.1, 0.2, 0.3]])))
    array([[0.1, 0.2, 0.3]])
    """

    matrix: np.ndarray
    offset: np.ndarray
    model: str = "custom"
    units: str = "unknown"
    gravity: float | None = None
    raw_units: str = "unknown"
    temperature: TemperatureTerms | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "matrix", _as_matrix(self.matrix, "matrix"))
        object.__setattr__(self, "offset", _as_vector(self.offset, "offset"))
        if not np.linalg.cond(self.matrix) < 1e12:
            raise InputError("`matrix` is singular (or nearly); a calibration must be invertible")

    # -- applying -------------------------------------------------------------------------
    def apply(
        self,
        raw: np.ndarray,
        temperature: np.ndarray | None = None,
        *,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Calibrate samples.

        Parameters
        ----------
        raw : (n, 3) array, raw units
        temperature : (n,) array, degC, optional
            Needed when the calibration has temperature terms; ignored otherwise.
        out : (n, 3) float64 array, optional
            Where to write the result (may be `raw` itself to calibrate in place).

        Returns
        -------
        (n, 3) float64 array, output units
        """
        raw = np.asarray(raw)
        if raw.ndim != 2 or raw.shape[1] != 3:
            raise InputError(f"`raw` must be an (n, 3) array, got shape {raw.shape}")
        if self.temperature is not None and temperature is None:
            raise InputError(
                "this calibration has temperature terms: pass the temperature of every sample"
            )
        if temperature is not None and self.temperature is not None:
            temperature = np.asarray(temperature)
            if temperature.shape != (raw.shape[0],):
                raise InputError(f"`temperature` must have one value per sample ({raw.shape[0]}),"
                                 f" got shape {temperature.shape}")
            bad = ~np.isfinite(temperature)
            if bad.any():
                raise InputError(
                    f"{int(bad.sum())} temperatures are missing or not finite (first at sample "
                    f"{int(np.argmax(bad))}): this calibration has temperature terms and needs "
                    "every sample's temperature")
        if out is None:  # in the layout of the samples (a column-ordered input stays so)
            fortran = raw.flags.f_contiguous and not raw.flags.c_contiguous
            out = np.empty(raw.shape, dtype=np.float64, order="F" if fortran else "C")
        elif out.shape != raw.shape:
            raise InputError(f"`out` must have shape {raw.shape}, got {out.shape}")
        mt = self.matrix.T
        # into the output itself where it is float64 (numpy buffers an overlap with raw),
        # else in float64 and then cast once
        direct = out.dtype == np.float64
        for start in range(0, raw.shape[0], _APPLY_CHUNK):
            sl = slice(start, start + _APPLY_CHUNK)
            block = np.matmul(raw[sl], mt, out=out[sl] if direct else None, dtype=np.float64)
            if self.temperature is not None:
                assert temperature is not None
                dt = np.asarray(temperature[sl], dtype=np.float64)[:, None] - self.temperature.t0
                block *= 1.0 + dt * self.temperature.gain_tc
                block += dt * self.temperature.offset_tc
            block += self.offset
            if not direct:
                out[sl] = block
        return out

    def invert(self, f: np.ndarray, temperature: np.ndarray | None = None) -> np.ndarray:
        """Raw values that `apply` maps to `f` ((n, 3), output units -> raw units)."""
        f = np.asarray(f, dtype=np.float64)
        if f.ndim != 2 or f.shape[1] != 3:
            raise InputError(f"`f` must be an (n, 3) array, got shape {f.shape}")
        g = f - self.offset
        if self.temperature is not None:
            if temperature is None:
                raise InputError(
                    "this calibration has temperature terms: pass the temperature of every sample"
                )
            dt = np.asarray(temperature, dtype=np.float64)[:, None] - self.temperature.t0
            g = (g - dt * self.temperature.offset_tc) / (1.0 + dt * self.temperature.gain_tc)
        return np.linalg.solve(self.matrix, g.T).T

    # -- gauge ----------------------------------------------------------------------------
    def canonical(self) -> Calibration:
        """The same calibration in the triangular gauge: `(R, Q^T B)` with `M = Q R`.

        `R` is upper-triangular with a positive diagonal. Still data cannot tell a
        calibration from its canonical form; two calibrations of the same sensor compare
        equal here even when one of them is rotated.
        """
        q, r = np.linalg.qr(self.matrix)
        d = np.sign(np.diag(r))
        d[d == 0] = 1.0
        q, r = q * d, d[:, None] * r
        temp = self.temperature
        if temp is not None:
            if np.any(temp.gain_tc != 0) and not np.allclose(q, np.eye(3), atol=1e-9):
                raise InputError(
                    "cannot rotate per-axis gain drift into the triangular gauge; "
                    "refit with the triangular model"
                )
            temp = replace(temp, offset_tc=q.T @ temp.offset_tc)
        return replace(self, matrix=r, offset=q.T @ self.offset, temperature=temp)

    @property
    def centre(self) -> np.ndarray:
        """Raw reading at zero specific force, ``-M^-1 B`` ((3,), raw units; gauge-free)."""
        return -np.linalg.solve(self.matrix, self.offset)

    @property
    def metric(self) -> np.ndarray:
        """``M^T M`` ((3, 3), gauge-free): |f|^2 = (r - c)^T M^T M (r - c)."""
        return self.matrix.T @ self.matrix

    def rotation_to(self, other: Calibration) -> np.ndarray:
        """The rotation `Q` with ``other.matrix ~= Q @ self.matrix`` (least squares)."""
        u, _, vt = np.linalg.svd(other.matrix @ np.linalg.inv(self.matrix))
        d = np.sign(np.linalg.det(u @ vt))
        return u @ np.diag([1.0, 1.0, d]) @ vt

    # -- serialisation --------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The versioned file contents as a JSON-ready dictionary."""
        return {
            "format": "accelcal-calibration",
            "version": FORMAT_VERSION,
            "model": self.model,
            "matrix": self.matrix.tolist(),
            "offset": self.offset.tolist(),
            "units": self.units,
            "gravity": self.gravity,
            "raw_units": self.raw_units,
            "temperature": None if self.temperature is None else self.temperature.to_dict(),
            "convention": "f = matrix @ raw + offset (offset in output units)",
        }

    @classmethod
    def from_dict(cls, d: Any) -> Calibration:
        """Build from a dictionary; only ``matrix`` and ``offset`` are required."""
        if not isinstance(d, dict):
            raise InputError("a calibration must be a JSON object with `matrix` and `offset`")
        version = d.get("version", FORMAT_VERSION)
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            raise InputError(f"calibration `version` must be a whole number >= 1, got {version!r}")
        if version > FORMAT_VERSION:
            raise InputError(
                f"calibration format version {version!r} is newer than this accelcal reads "
                f"({FORMAT_VERSION}); upgrade accelcal"
            )
        missing = [k for k in ("matrix", "offset") if k not in d]
        if missing:
            raise InputError(f"calibration lacks {' and '.join(missing)}: both are required")
        units = d.get("units", "unknown") or "unknown"
        gravity = d.get("gravity")
        if gravity is None and units in OUTPUT_UNITS:
            gravity = gravity_for_units(units)
        temp = d.get("temperature")
        if gravity is not None:
            try:
                gravity = float(gravity)
            except (TypeError, ValueError):
                raise InputError(f"`gravity` must be a number, got {gravity!r}") from None
        return cls(
            matrix=_as_matrix(d["matrix"], "matrix"),
            offset=_as_vector(d["offset"], "offset"),
            model=str(d.get("model", "custom")),
            units=str(units),
            gravity=None if gravity is None else float(gravity),
            raw_units=str(d.get("raw_units", "unknown")),
            temperature=None if temp is None else TemperatureTerms.from_dict(temp),
        )

    def to_json(self) -> str:
        """The calibration file's text."""
        return json.dumps(self.to_dict(), indent=2) + "\n"

    @classmethod
    def from_json(cls, text: str) -> Calibration:
        """Parse a calibration file's text."""
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"calibration is not valid JSON: {exc}") from None
        return cls.from_dict(d)

    def save(self, path: Any) -> None:
        """Write the calibration to `path` as JSON (atomically)."""
        from .io.files import atomic_write_text

        atomic_write_text(path, self.to_json())

    @classmethod
    def load(cls, path: Any) -> Calibration:
        """Read a calibration JSON file."""
        from .io.files import read_text

        return cls.from_json(read_text(path))

    def allclose(self, other: Calibration, *, rtol: float = 1e-9, atol: float = 1e-12) -> bool:
        """True when matrix and offset agree (no gauge removal)."""
        return bool(
            np.allclose(self.matrix, other.matrix, rtol=rtol, atol=atol)
            and np.allclose(self.offset, other.offset, rtol=rtol, atol=atol)
        )
