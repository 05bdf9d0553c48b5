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
from typing import Any, overload

import numpy as np

from ._errors import InputError
from ._hints import message_of
from ._units import STANDARD_GRAVITY, gravity_for_units
from ._values import as_array, as_float
from .recording import RAW_UNITS  # a calibration's raw units are a recording's units

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "MODELS",
    "RAW_UNITS",
    "STANDARD_GRAVITY",
    "UNITS",
    "Calibration",
    "TemperatureTerms",
    "calibration_document",
    "gravity_for_units",
]

FORMAT_NAME = "accelcal-calibration"  # the file's `format` field
FORMAT_VERSION = 1
MODELS: tuple[str, ...] = ("sphere", "gain", "triangular", "full", "custom")
OUTPUT_UNITS: tuple[str, ...] = ("g", "m/s^2")
UNITS: tuple[str, ...] = (*OUTPUT_UNITS, "unknown")  # output units of a calibration
_APPLY_CHUNK = 1 << 20
_MAX_CONDITION = 1e12  # largest over smallest singular value of an invertible calibration
_GAIN_RANGE = (1e-12, 1e12)  # singular values, output units per raw unit, of any sensor
_NEEDS_TEMPERATURE = ("the calibration has temperature terms: the data need a temperature for "
                      "every sample (a temperature column, or the `temperature` argument in "
                      "Python)")  # read by the command line's users as well



def _as_matrix(value: Any, name: str) -> np.ndarray:
    return as_array(value, name, (3, 3))


def _as_vector(value: Any, name: str) -> np.ndarray:
    return as_array(value, name, (3,))


def _check_invertible(m: np.ndarray) -> None:
    """Refuse a matrix whose inverse is lost to rounding (condition number) or to the
    float range (a gain of 1e-320 per raw unit has a perfect condition number)."""
    try:
        s = np.linalg.svd(m, compute_uv=False)
    except np.linalg.LinAlgError:
        raise InputError("`matrix` is singular (its SVD fails); a calibration must be "
                         "invertible") from None
    if not s[0] / _MAX_CONDITION < s[-1]:
        raise InputError(
            f"`matrix` is singular (or nearly): condition number above {_MAX_CONDITION:.0e}; "
            "a calibration must be invertible")
    lo, hi = _GAIN_RANGE
    if not (lo <= s[-1] and s[0] <= hi):
        raise InputError(
            f"`matrix` gains {s[-1]:.3g}..{s[0]:.3g} (output units per raw unit) lie outside "
            f"{lo:.0e}..{hi:.0e}: no sensor's calibration; check the file's numbers")


def _check_name(value: Any, name: str, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise InputError(
            f"`{name}` must be one of {', '.join(repr(a) for a in allowed)}, got {value!r}")
    return value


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

    def __post_init__(self) -> None:
        object.__setattr__(self, "t0", as_float(self.t0, "temperature.t0",
                                                 "a finite number (degC)"))
        object.__setattr__(self, "offset_tc", _as_vector(self.offset_tc, "temperature.offset_tc"))
        object.__setattr__(self, "gain_tc", _as_vector(self.gain_tc, "temperature.gain_tc"))

    def to_dict(self) -> dict[str, Any]:
        return {
            "t0": float(self.t0),
            "offset_tc": self.offset_tc.tolist(),
            "gain_tc": self.gain_tc.tolist(),
        }

    @classmethod
    def from_dict(cls, d: Any) -> TemperatureTerms:
        if not isinstance(d, dict):
            raise InputError("`temperature` must be null or an object with t0 (degC), "
                             f"offset_tc and gain_tc, got {d!r:.40}")
        if "t0" not in d:
            raise InputError("`temperature.t0` is missing: it must be a number (degC)")
        return cls(t0=d["t0"], offset_tc=d.get("offset_tc", [0, 0, 0]),
                   gain_tc=d.get("gain_tc", [0, 0, 0]))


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
        _check_invertible(self.matrix)
        _check_name(self.model, "model", MODELS)
        _check_name(self.units, "units", UNITS)
        _check_name(self.raw_units, "raw_units", RAW_UNITS)
        if self.gravity is not None:
            g = as_float(self.gravity, "gravity", "a positive number (output units)")
            if not g > 0:
                raise InputError(f"`gravity` must be a positive number (output units), got {g}")
            object.__setattr__(self, "gravity", g)
        if self.temperature is not None and not isinstance(self.temperature, TemperatureTerms):
            raise InputError("`temperature` must be a TemperatureTerms or None, got "
                             f"{type(self.temperature).__name__}")

    # -- applying -------------------------------------------------------------------------
    @overload
    def apply(self, raw: np.ndarray, temperature: np.ndarray | None = None, *,
              out: np.ndarray | None = None, columns: Any = None) -> np.ndarray: ...

    @overload
    def apply(self, raw: Any, temperature: Any = None, *, out: np.ndarray | None = None,
              columns: Any = None) -> Any: ...

    def apply(
        self,
        raw: Any,
        temperature: Any = None,
        *,
        out: np.ndarray | None = None,
        columns: Any = None,
    ) -> Any:
        """Calibrate samples: an array, or the axis columns of a data frame.

        Parameters
        ----------
        raw : (n, 3) array, raw units, or a data frame
            A pandas DataFrame, a polars DataFrame or a polars LazyFrame: the x, y, z
            columns are found by name as in files (``x``, ``ax``, ``acc_x``, ``x (g)``, ...;
            `accelcal.io.tables`), and the temperature column (``temperature``, ``temp``,
            ...) when the calibration has temperature terms.
        temperature : (n,) array, degC, optional
            For an array: needed when the calibration has temperature terms; ignored
            otherwise. A frame's temperature is its column.
        out : (n, 3) float64 array, optional
            For an array: where to write the result (may be `raw` itself to calibrate in
            place).
        columns : sequence of 3 str, "x,y,z" or mapping, optional
            For a frame: the columns by name, as `accelcal.io.read_table` takes them
            (``{"x": .., "y": .., "z": .., "temperature": ..}``).

        Returns
        -------
        (n, 3) float64 array, output units; or a frame of the type given
            A frame keeps its index (pandas), its column order and its other columns (time,
            temperature, ...); the axis columns keep their names and hold float64 in output
            units. A LazyFrame stays lazy (the calibration is expressions, computed when it
            is collected); there, rows without a finite temperature calibrate to null, where
            arrays and eager frames refuse them.

        Examples
        --------
        >>> import polars as pl
        >>> cal = Calibration(np.diag([2.0, 2.0, 2.0]), np.array([0.0, 0.0, -1.0]))
        >>> frame = pl.DataFrame({"time": [0.0, 0.02], "ax": [0, 1], "ay": [0, 0], "az": [1, 0]})
        >>> cal.apply(frame).rows()
        [(0.0, 0.0, 0.0, 1.0), (0.02, 2.0, 0.0, -1.0)]
        """
        kind = _frame_kind(raw)
        if kind is not None:
            return _apply_frame(self, raw, kind, temperature, out, columns)
        if columns is not None:
            raise InputError("`columns` names the columns of a data frame; an array's columns "
                             "are x, y, z")
        return self._apply_array(raw, temperature, out)

    def _apply_array(
        self, raw: Any, temperature: Any, out: np.ndarray | None
    ) -> np.ndarray:
        """`apply` on an (n, 3) array, in chunks of 2^20 rows (bounded memory)."""
        raw = np.asarray(raw)
        if raw.ndim != 2 or raw.shape[1] != 3:
            raise InputError(f"`raw` must be an (n, 3) array, got shape {raw.shape}")
        if self.temperature is not None:
            temperature = self._check_temperature(temperature, raw.shape[0])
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
            # float32/int samples to float64 first: matmul's own casting loop is ~10x slower
            rows = raw[sl] if raw.dtype == np.float64 else raw[sl].astype(np.float64)
            block = np.matmul(rows, mt, out=out[sl] if direct else None, dtype=np.float64)
            if self.temperature is not None:
                assert temperature is not None
                dt = np.asarray(temperature[sl], dtype=np.float64)[:, None] - self.temperature.t0
                block *= 1.0 + dt * self.temperature.gain_tc
                block += dt * self.temperature.offset_tc
            block += self.offset
            if not direct:
                out[sl] = block
        return out

    def _check_temperature(self, temperature: Any, n: int) -> np.ndarray:
        """The temperatures (n,), degC, that a calibration with temperature terms needs."""
        if temperature is None:
            raise InputError(_NEEDS_TEMPERATURE)
        temperature = np.asarray(temperature)
        if temperature.shape != (n,):
            raise InputError(f"`temperature` must have one value per sample ({n}),"
                             f" got shape {temperature.shape}")
        if temperature.dtype.kind not in "iuf":
            raise InputError(f"`temperature` must hold numbers (degC), got {temperature.dtype}")
        bad = ~np.isfinite(temperature)
        if bad.any():
            raise InputError(
                f"{int(bad.sum())} temperatures are missing or not finite (first at sample "
                f"{int(np.argmax(bad))}): this calibration has temperature terms and needs "
                "every sample's temperature")
        return temperature

    def invert(self, f: np.ndarray, temperature: np.ndarray | None = None) -> np.ndarray:
        """Raw values that `apply` maps to `f` ((n, 3), output units -> raw units)."""
        f = np.asarray(f, dtype=np.float64)
        if f.ndim != 2 or f.shape[1] != 3:
            raise InputError(f"`f` must be an (n, 3) array, got shape {f.shape}")
        g = f - self.offset
        if self.temperature is not None:
            if temperature is None:
                raise InputError(_NEEDS_TEMPERATURE)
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
            "format": FORMAT_NAME,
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
        """Build from a calibration file's JSON object.

        Only ``matrix`` and ``offset`` are required (a calibration brought from firmware);
        a ``format`` field, when present, must be ``"accelcal-calibration"``, and
        ``version`` one this accelcal reads. Every field present is checked: numbers are
        numbers (not strings or booleans) and finite, names are among the known ones.
        """
        _check_document(d)
        units = _field(d, "units", "unknown")
        gravity = d.get("gravity")
        if gravity is None and units in OUTPUT_UNITS:
            gravity = gravity_for_units(units)
        temp = d.get("temperature")
        return cls(
            matrix=_as_matrix(d["matrix"], "matrix"),
            offset=_as_vector(d["offset"], "offset"),
            model=_field(d, "model", "custom"),
            units=units,
            gravity=gravity,
            raw_units=_field(d, "raw_units", "unknown"),
            temperature=None if temp is None else TemperatureTerms.from_dict(temp),
        )

    def to_json(self) -> str:
        """The calibration file's text (never NaN or infinity: every value is checked)."""
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"

    @classmethod
    def from_json(cls, text: str) -> Calibration:
        """Parse a calibration file's text (see `calibration_document` and `from_dict`)."""
        return cls.from_dict(calibration_document(text))

    @classmethod
    def from_ggir(cls, row: Any) -> Calibration:
        """The calibration of one row of GGIR's coefficient table (a mapping of its column
        names, e.g. a row of `accelcal.ggir.parse_csv`), raw g to g.

        GGIR's ``f = (x + offset) * scale + (T - mean.temp) * temperature.offset`` is
        ``M = diag(scale)``, ``B = scale * offset`` and offset drift ``temperature.offset``
        about ``mean.temp``.

        >>> cal = Calibration.from_ggir({"scale.x": 1.01, "scale.y": 1, "scale.z": 0.99,
        ...                              "offset.x": 0.02, "offset.y": 0, "offset.z": 0})
        >>> cal.matrix.diagonal().tolist(), cal.offset.round(4).tolist()
        ([1.01, 1.0, 0.99], [0.0202, 0.0, 0.0])
        """
        from ._ggir_row import parse_row

        s, o, tc, mean_temp = parse_row(row)
        temp = None
        if np.any(tc != 0):
            temp = TemperatureTerms(t0=mean_temp, offset_tc=tc)
        return cls(matrix=np.diag(s), offset=s * o, units="g", raw_units="g", model="gain",
                   temperature=temp)

    def save(self, path: Any) -> None:
        """Write the calibration to `path` as JSON (atomically)."""
        from .io.files import atomic_write_text

        atomic_write_text(path, self.to_json())

    @classmethod
    def load(cls, path: Any) -> Calibration:
        """Read a calibration JSON file (`calibration_file`, then `from_dict`)."""
        doc = calibration_file(path)
        try:
            return cls.from_dict(doc)
        except InputError as exc:
            raise InputError(f"{path}: " + message_of(exc)) from None

    def allclose(self, other: Calibration, *, rtol: float = 1e-9, atol: float = 1e-12) -> bool:
        """True when matrix and offset agree (no gauge removal)."""
        return bool(
            np.allclose(self.matrix, other.matrix, rtol=rtol, atol=atol)
            and np.allclose(self.offset, other.offset, rtol=rtol, atol=atol)
        )


def calibration_document(text: str) -> dict[str, Any]:
    """The JSON object of a calibration file's text.

    Refuses, as `InputError` "not a calibration file: ...", text that is not JSON, JSON
    that Python cannot hold (an integer of more than 4300 digits, arrays nested thousands
    deep) and JSON that is not an object. The fields are checked by `Calibration.from_dict`.

    Examples
    --------
    >>> calibration_document('{"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}')["matrix"][0]
    [1, 0, 0]
    >>> calibration_document("[1, 2]")
    Traceback (most recent call last):
    ...
    accelcal._errors.InputError: not a calibration file: a JSON object with `matrix` and \
`offset` is needed, got a list
    """
    if not isinstance(text, str):
        raise InputError(f"a calibration file's text must be a str, got {type(text).__name__}")
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError("not a calibration file: not valid JSON: " + message_of(exc)) from None
    except RecursionError:
        raise InputError("not a calibration file: its JSON is nested too deeply") from None
    except ValueError as exc:  # an integer beyond Python's digit limit
        what = "a number with too many digits" if "digits" in str(exc) else str(exc)
        raise InputError(f"not a calibration file: its JSON holds {what}") from None
    if not isinstance(d, dict):
        raise InputError("not a calibration file: a JSON object with `matrix` and `offset` "
                         f"is needed, got a {type(d).__name__}")
    _check_blocks(d)
    return d


def calibration_file(path: Any) -> dict[str, Any]:
    """The JSON object of the calibration file at `path` (`calibration_document` of its
    text), every error one line naming the file.

    A file that is not a calibration but another input accelcal reads (a recording, GGIR's
    coefficient table) is named as what it is, with where it belongs.
    """
    from .io.files import read_text

    try:
        text = read_text(path)
    except InputError as exc:
        raise misplaced(path) or exc from None
    try:
        return calibration_document(text)
    except InputError as exc:
        raise misplaced(path) or InputError(f"{path}: " + message_of(exc)) from None


def misplaced(path: Any, expected: str = "calibration") -> InputError | None:
    """The error for an existing file that is a recording, or a GGIR table where an
    accelcal calibration is `expected` (None else: the file's own error stands)."""
    from .io.inputs import sniff

    found = sniff(path)
    if found.kind == "recording":
        return InputError(f"{path}: is {found.label}, not a calibration: give the "
                          "calibration (the JSON file accelcal calibrate -o writes) first, "
                          "then the recording (accelcal apply CAL INPUT -o OUT)")
    if found.kind == "ggir" and expected != "ggir":
        return InputError(f"{path}: is {found.label}, not an accelcal calibration: apply it "
                          f"with --ggir-coefficients {path} (accelcal.ggir.parse_csv in "
                          "Python)")
    return None


_BLOCKS = ("uncertainty", "fit", "still", "provenance", "gyroscope")  # objects, or null
_TEXTS = ("convention",)


def _check_blocks(d: dict[str, Any]) -> None:
    """The optional blocks a calibration file carries beside matrix and offset (what
    `calibrate` writes: uncertainty, fit, still, provenance; an IMU's gyroscope) are JSON
    objects, and the provenance's file names are text, so that no reader of a block trips
    on a list or a number where it expects an object."""
    for key in _BLOCKS:
        value = d.get(key)
        if value is not None and not isinstance(value, dict):
            raise InputError(f"calibration `{key}` must be a JSON object (or absent), got "
                             f"a {_json_type(value)}; fix or remove it")
    for key in _TEXTS:
        value = d.get(key)
        if value is not None and not isinstance(value, str):
            raise InputError(f"calibration `{key}` must be text, got a {_json_type(value)}")
    prov = d.get("provenance") or {}
    for key in ("input", "sha256", "gyro_input", "gyro_sha256", "date", "accelcal"):
        value = prov.get(key)
        if value is not None and not isinstance(value, str):
            raise InputError(f"calibration `provenance.{key}` must be text, got a "
                             f"{_json_type(value)}; fix or remove it")


def _json_type(value: Any) -> str:
    """The JSON name of a parsed value's type ("list", "number", ...)."""
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, (int, float)):
        return "number"
    return {"list": "list", "str": "string", "dict": "object"}.get(type(value).__name__,
                                                                     type(value).__name__)


def _field(d: dict[str, Any], key: str, default: str) -> Any:
    """A name field of a file; missing or null means `default` ("unknown", "custom")."""
    value = d.get(key)
    return default if value is None else value


def _check_document(d: Any) -> None:
    """The object's identity: a known format and version, matrix and offset present."""
    if not isinstance(d, dict):
        raise InputError("not a calibration file: a JSON object with `matrix` and `offset` "
                         f"is needed, got a {type(d).__name__}")
    if "format" in d and d["format"] != FORMAT_NAME:
        raise InputError(f"not a calibration file: its `format` is {d['format']!r:.60}, not "
                         f"{FORMAT_NAME!r} (a file of another program?)")
    version = d.get("version", FORMAT_VERSION)
    if isinstance(version, float) and version.is_integer():  # 1.0, as some writers put it
        version = int(version)
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise InputError(f"calibration `version` must be a whole number >= 1, got {version!r:.40}")
    if version > FORMAT_VERSION:
        raise InputError(
            f"calibration format version {version!r} is newer than this accelcal reads "
            f"({FORMAT_VERSION}); upgrade accelcal")
    missing = [k for k in ("matrix", "offset") if k not in d]
    if missing:
        raise InputError(
            f"not a calibration file: lacks {' and '.join(missing)} (both are required)")


# -- data frames ---------------------------------------------------------------------------


def _frame_kind(x: Any) -> str | None:
    """"pandas", "polars" or "lazy" for a data frame, None otherwise (pandas is imported
    only when `x` comes from it)."""
    module = type(x).__module__.split(".")[0]
    if module == "polars":
        import polars as pl

        if isinstance(x, pl.LazyFrame):
            return "lazy"
        return "polars" if isinstance(x, pl.DataFrame) else None
    if module == "pandas":
        import pandas as pd

        return "pandas" if isinstance(x, pd.DataFrame) else None
    return None


def _apply_frame(cal: Calibration, frame: Any, kind: str, temperature: Any,
                 out: np.ndarray | None, columns: Any) -> Any:
    """`Calibration.apply` on a data frame: the same frame type, the axis columns replaced."""
    if out is not None:
        raise InputError("`out` applies to arrays; a data frame is calibrated into a new frame")
    if temperature is not None:
        raise InputError("a data frame's temperature is its column: name it with "
                         "columns={'x': .., 'y': .., 'z': .., 'temperature': ..}")
    if kind == "pandas":
        names = {str(c): c for c in frame.columns}
        dtypes = {str(c): d.kind for c, d in zip(frame.columns, frame.dtypes, strict=True)}
    else:
        schema = frame.collect_schema() if kind == "lazy" else frame.schema
        names = {n: n for n in schema.names()}
        dtypes = {n: "f" if d.is_numeric() else str(d) for n, d in schema.items()}
    roles = _frame_roles(list(names), columns, cal.temperature is not None)
    for role, name in roles.items():
        if dtypes[name] not in ("i", "u", "f"):
            raise InputError(f"data frame column {name!r} ({role}) holds non-numbers "
                             f"({dtypes[name]}); give numbers, or other columns with `columns`")
    if kind == "pandas":
        return _apply_pandas(cal, frame, {r: names[n] for r, n in roles.items()})
    if kind == "polars" and "temperature" in roles:  # refused as for arrays
        import polars as pl

        temp = frame.get_column(roles["temperature"]).cast(pl.Float64).to_numpy()
        cal._check_temperature(temp, len(temp))
    return frame.with_columns(_polars_expressions(cal, roles))


def _frame_roles(names: list[str], columns: Any, needs_temperature: bool) -> dict[str, str]:
    """Axis columns (and the temperature column if needed) by the readers' naming rules."""
    from pathlib import Path

    from .io.inputs import resolve_columns

    roles = resolve_columns(Path("<data frame>"), names, columns, headerless=False).roles
    if needs_temperature and "temperature" not in roles:
        raise InputError(
            "this calibration has temperature terms, but the data frame has no temperature "
            "column: name one `temperature` (or `temp`, `temperature_c`), or give "
            "columns={'x': .., 'y': .., 'z': .., 'temperature': ..}")
    wanted = ("x", "y", "z", "temperature") if needs_temperature else ("x", "y", "z")
    return {r: roles[r] for r in wanted}


def _apply_pandas(cal: Calibration, frame: Any, keys: dict[str, Any]) -> Any:
    axes = [keys[a] for a in "xyz"]
    acc = frame[axes].to_numpy(dtype=np.float64, na_value=np.nan)
    temp = None
    if "temperature" in keys:
        temp = frame[keys["temperature"]].to_numpy(dtype=np.float64, na_value=np.nan)
    f = cal._apply_array(acc, temp, None)
    result = frame.copy(deep=False)  # the caller's frame is left as it is
    for i, name in enumerate(axes):
        result[name] = f[:, i]
    return result


def _polars_expressions(cal: Calibration, roles: dict[str, str]) -> list[Any]:
    """One expression per axis column: ``f = M r + B`` (with the temperature terms)."""
    import polars as pl

    r = [pl.col(roles[a]).cast(pl.Float64) for a in "xyz"]
    m, b, temp = cal.matrix, cal.offset, cal.temperature
    exprs = []
    for i, axis in enumerate("xyz"):
        f = r[0] * float(m[i, 0]) + r[1] * float(m[i, 1]) + r[2] * float(m[i, 2])
        if temp is not None:
            dt = pl.col(roles["temperature"]).cast(pl.Float64) - temp.t0
            f = f * (1.0 + dt * float(temp.gain_tc[i])) + dt * float(temp.offset_tc[i])
            f = pl.when(dt.is_finite()).then(f)  # no temperature: null, never a guess
        exprs.append((f + float(b[i])).alias(roles[axis]))
    return exprs
