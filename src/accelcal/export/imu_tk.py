r"""imu_tk's ``CalibratedTriad_`` file: ``out = T K (raw - b)``, 21 numbers row-major (see
`accelcal.export` for the convention)."""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from .._errors import InputError, Notice
from ..model import Calibration
from ._common import _NEGLIGIBLE, _build, _Draft, _meta_line, _temperature_dropped, _units_text


def _write_imu_tk(cal: Calibration) -> _Draft:
    m = cal.matrix
    k = np.diag(m)
    if np.any(k == 0):
        axis = "xyz"[int(np.argmax(k == 0))]
        raise InputError(
            f"imu_tk's T*K form needs a non-zero gain on every axis, but M[{axis}][{axis}] is 0 "
            "(the axes are permuted): export cal.canonical() instead"
        )
    with np.errstate(over="ignore"):
        t = m / k  # column j divided by K_jj: M = T K with unit diagonal T
    np.fill_diagonal(t, 1.0)
    b = cal.centre
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(b))):
        raise InputError(
            "imu_tk's T*K form overflows: a gain on the diagonal is tiny beside its column "
            "(or the centre -M^-1 B is beyond the float range): export cal.canonical() instead")

    def rows(a: np.ndarray) -> str:
        return "".join(" ".join(repr(float(x)) for x in row) + "\n" for row in np.atleast_2d(a))

    body = rows(t) + "\n" + rows(np.diag(k)) + "\n" + rows(b[:, None])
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


def _parse_imu_tk(text: str, meta: dict[str, Any]) -> Calibration:
    tokens = re.sub(r"#[^\n]*", " ", text).split()
    try:
        numbers = [float(t) for t in tokens]
    except ValueError as exc:
        raise InputError(f"imu_tk calibration file holds a non-number: {exc}") from None
    if len(numbers) != 21:
        raise InputError(
            f"imu_tk calibration file must hold 21 numbers (T 3x3, K 3x3, b 3x1), "
            f"got {len(numbers)}"
        )
    t = np.reshape(numbers[:9], (3, 3))
    k = np.reshape(numbers[9:18], (3, 3))
    b = np.array(numbers[18:])
    m = t @ k
    return _build(meta, m, -m @ b)
