r"""imu_tk's ``CalibratedTriad_`` file: ``out = T K (raw - b)``, 21 numbers row-major (see
`accelcal.export` for the convention)."""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Any

import numpy as np

from .._errors import InputError, Notice
from .._hints import message_of
from ..model import Calibration
from ._common import (
    _NEGLIGIBLE,
    _build,
    _Draft,
    _gyro_meta_line,
    _meta_line,
    _temperature_dropped,
    _units_text,
)

if TYPE_CHECKING:
    from ..gyro.model import GyroCalibration


def _triad(m: np.ndarray, b: np.ndarray, name: str,
           hint: str = "export cal.canonical() instead") -> str:
    """imu_tk's 21 numbers of ``T K (raw - b)`` with ``T K = m`` (unit-diagonal T)."""
    k = np.diag(m)
    if np.any(k == 0):
        axis = "xyz"[int(np.argmax(k == 0))]
        raise InputError(
            f"imu_tk's T*K form needs a non-zero gain on every axis, but {name}[{axis}][{axis}] "
            f"is 0 (the axes are permuted): {hint}"
        )
    with np.errstate(over="ignore"):
        t = m / k  # column j divided by K_jj: M = T K with unit diagonal T
    np.fill_diagonal(t, 1.0)
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(b))):
        raise InputError(
            "imu_tk's T*K form overflows: a gain on the diagonal is tiny beside its column "
            "(or the centre -M^-1 B is beyond the float range): export cal.canonical() instead")

    def rows(a: np.ndarray) -> str:
        return "".join(" ".join(repr(float(x)) for x in row) + "\n" for row in np.atleast_2d(a))

    return rows(t) + "\n" + rows(np.diag(k)) + "\n" + rows(b[:, None])


def _write_imu_tk(cal: Calibration) -> _Draft:
    m = cal.matrix
    body = _triad(m, cal.centre, "M")
    notes = [
        "accelcal export for imu_tk CalibratedTriad_::load: misalignment T (3x3), scale K",
        "  (3x3), bias b (3x1), row-major (include/imu_tk/calibration.h).",
        "convention: out = T * K * (raw - b) (bias b subtracted BEFORE the matrix, in raw",
        "  units); T has a unit diagonal; accelcal's M = T K and offset B = -M b.",
        _units_text(cal) + f"; model {cal.model}",
        _meta_line(cal),
    ]
    draft = _Draft(notes, body)
    if np.any(np.abs(np.tril(m, -1)) > _NEGLIGIBLE * np.linalg.norm(m, axis=0)):
        draft.warnings.append(Notice(
            "M is not upper-triangular: imu_tk's accelerometer fit keeps T's lower triangle "
            "at zero (body frame = sensor frame); this T is full, which load() reads as is; "
            "export cal.canonical() for imu_tk's own gauge", kind="not_triangular",
            fix="export cal.canonical()"))
    if cal.temperature is not None:
        draft.dropped_temperature = True
        draft.warnings.append(_temperature_dropped(cal, "imu_tk"))
    return draft


def _write_imu_tk_gyro(gyro: GyroCalibration) -> _Draft:
    """imu_tk's gyroscope file: the same T, K, b layout, ``w = T K (raw - b)``."""
    body = _triad(gyro.matrix, gyro.bias, "Mg", "export the C header or JSON, which hold any "
                  "matrix")
    notes = [
        "accelcal gyroscope export for imu_tk CalibratedTriad_::load: misalignment T (3x3),",
        "  scale K (3x3), bias b (3x1), row-major (include/imu_tk/calibration.h).",
        "convention: w = T * K * (raw - b) (bias b subtracted BEFORE the matrix, in raw",
        "  units); T has a unit diagonal; accelcal's Mg = T K and offset Bg = -Mg b; the",
        "  axes are the calibrated accelerometer's (imu_tk's gyroscope T is full).",
        f"units: raw in {gyro.raw_units}, output in {gyro.units}",
        _gyro_meta_line(gyro),
    ]
    draft = _Draft(notes, body)
    if gyro.g_sensitivity is not None:
        draft.dropped_other = True
        draft.warnings.append(Notice(
            "g-sensitivity terms dropped (imu_tk's gyroscope model has none): the rates are "
            "off by G f under a specific force f; the C header holds them",
            kind="g_sensitivity_dropped", fix="export the C header"))
    return draft


def _parse_imu_tk_gyro(text: str, meta: dict[str, Any]) -> GyroCalibration:
    from ..gyro.model import GyroCalibration

    m, b = _read_triad(text)
    return GyroCalibration(m, -m @ b, meta.get("units", "rad/s"),
                           meta.get("raw_units", "unknown"))


def _parse_imu_tk(text: str, meta: dict[str, Any]) -> Calibration:
    m, b = _read_triad(text)
    return _build(meta, m, -m @ b)


def _read_triad(text: str) -> tuple[np.ndarray, np.ndarray]:
    """``T K`` and ``b`` of imu_tk's 21 numbers (comments after ``#`` skipped)."""
    tokens = re.sub(r"#[^\n]*", " ", text).split()
    try:
        numbers = [float(t) for t in tokens]
    except ValueError as exc:
        raise InputError("imu_tk calibration file holds a non-number: " + message_of(exc)) from None
    if len(numbers) != 21:
        raise InputError(
            f"imu_tk calibration file must hold 21 numbers (T 3x3, K 3x3, b 3x1), "
            f"got {len(numbers)}"
        )
    t = np.reshape(numbers[:9], (3, 3))
    k = np.reshape(numbers[9:18], (3, 3))
    return t @ k, np.array(numbers[18:])
