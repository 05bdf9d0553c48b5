r"""ArduPilot and PX4 parameter files: one offset and one scale per axis, in m/s^2 (see
`accelcal.export` for the conventions and what is lost)."""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from .._errors import InputError, Notice
from .._hints import Hint, hinted
from ..model import STANDARD_GRAVITY, Calibration
from ._common import (
    _NEGLIGIBLE,
    _SI,
    _build,
    _Draft,
    _f32,
    _meta_line,
    _temperature_dropped,
    _units_text,
)

_MAX_AXIS_ANGLE_DEG = 30.0  # refuse per-axis export of calibrations rotated further than this
_AP_SCALE_RANGE = (0.8, 1.2)  # AccelCalibrator::accept_result
_FIRMWARE = {
    "ardupilot": (
        "ArduPilot",
        ("INS_ACCOFFS_X", "INS_ACCOFFS_Y", "INS_ACCOFFS_Z"),
        ("INS_ACCSCAL_X", "INS_ACCSCAL_Y", "INS_ACCSCAL_Z"),
    ),
    "px4": (
        "PX4",
        ("CAL_ACC0_XOFF", "CAL_ACC0_YOFF", "CAL_ACC0_ZOFF"),
        ("CAL_ACC0_XSCALE", "CAL_ACC0_YSCALE", "CAL_ACC0_ZSCALE"),
    ),
}


def _title(fmt: str) -> str:
    """The firmware's name in texts ("ArduPilot", "PX4")."""
    return _FIRMWARE[fmt][0]


def _param_float(x: float) -> str:
    """Positional float32 digits with a decimal point (mavros reads 'x' without '.' as int)."""
    return np.format_float_positional(_f32(x), unique=True, trim="0")


def _si_factor(units: str, what: str, fmt: str) -> float:
    """m/s^2 per unit of `units` (raw or output), refusing what a firmware cannot take."""
    if units in _SI:
        return _SI[units]
    if what == "raw_units":
        hint = (
            "convert the raw data to g or m/s^2 (counts / datasheet sensitivity) and "
            "recalibrate, or export the C header instead"
        )
    else:
        hint = hinted("recalibrate with ", Hint("units", "g"), " or ",
                      Hint("units", "m/s^2"))
    raise InputError(
        f"{_title(fmt)} export needs {what} g or m/s^2 (the firmware corrects readings in "
        f"m/s^2), got {units!r}: " + hint
    )


def _per_axis(cal: Calibration, fmt: str) -> tuple[np.ndarray, np.ndarray, bool, float, float]:
    """Firmware offset (m/s^2) and scale, whether cross terms were dropped, u and v."""
    u = _si_factor(cal.raw_units, "raw_units", fmt)
    v = _si_factor(cal.units, "units", fmt)
    a = cal.matrix * (v / u)
    column = np.linalg.norm(a, axis=0)
    diag = np.diag(a)
    angle = np.degrees(np.arccos(np.clip(np.abs(diag) / column, 0.0, 1.0)))
    worst = int(np.argmax(angle))
    if angle[worst] > _MAX_AXIS_ANGLE_DEG:
        raise InputError(
            f"the calibration turns raw axis {'xyz'[worst]} by {angle[worst]:.0f} deg (a "
            f"mounting rotation); {_title(fmt)}'s per-axis scale cannot hold it: export "
            + hinted("cal.canonical() or refit with ", Hint("model", "triangular"))
        )
    scale = np.where(diag < 0, -1.0, 1.0) * column
    offset = cal.centre * u
    # cross terms below 1e-9 of their column are far under float32 resolution: not a loss
    dropped = bool(np.any(np.abs(a - np.diag(diag)) > _NEGLIGIBLE * column))
    return offset, scale, dropped, u, v


def _firmware_notes(cal: Calibration, fmt: str, u: float) -> list[str]:
    offs, scal, source = {
        "ardupilot": (
            "INS_ACCOFFS_[XYZ]",
            "INS_ACCSCAL_[XYZ]",
            "AP_InertialSensor_Backend.cpp, _rotate_and_correct_accel",
        ),
        "px4": (
            "CAL_ACC0_[XYZ]OFF",
            "CAL_ACC0_[XYZ]SCALE",
            "sensor_calibration/Accelerometer.hpp, Correct",
        ),
    }[fmt]
    raw_note = (
        "accelcal's raw data were in m/s^2"
        if u == 1.0
        else f"accelcal's raw data in g were multiplied by {STANDARD_GRAVITY!r}"
    )
    return [
        f"accelcal accelerometer calibration for {_title(fmt)}.",
        f"convention: corrected = (raw - {offs}) * {scal} per axis (offset BEFORE the "
        f"scale), raw and corrected in m/s^2 ({source}).",
        f"assumption: raw is the vector {_title(fmt)} corrects (driver output in m/s^2, "
        f"recorded with offsets 0 and scales 1); {raw_note}.",
        f"source calibration: model {cal.model}; " + _units_text(cal),
    ]


def _firmware_draft(cal: Calibration, fmt: str) -> tuple[_Draft, np.ndarray, np.ndarray]:
    offset, scale, dropped, u, _ = _per_axis(cal, fmt)
    notes = _firmware_notes(cal, fmt, u)
    meta = Calibration(
        np.eye(3),
        np.zeros(3),
        model="gain" if dropped else cal.model,
        units=cal.units,
        gravity=cal.gravity,
        raw_units=cal.raw_units,
    )
    notes.append(_meta_line(meta))
    draft = _Draft(notes, "", dropped_cross_terms=dropped)
    if cal.temperature is not None:
        draft.dropped_temperature = True
        draft.warnings.append(_temperature_dropped(cal, _title(fmt)))
    if fmt != "ardupilot":
        return draft, offset, scale
    if np.any(np.abs(offset) > STANDARD_GRAVITY):
        draft.warnings.append(Notice(
            "an offset exceeds 1 g; ArduPilot's own calibration rejects that "
            "(AccelCalibrator::accept_result): check the raw units", kind="firmware_limit",
            fix="check the raw units"))
    lo, hi = _AP_SCALE_RANGE
    if np.any((scale < lo) | (scale > hi)):
        draft.warnings.append(Notice(
            f"a scale lies outside {lo}..{hi}, which ArduPilot's own calibration rejects "
            "(AccelCalibrator::accept_result): check the raw units", kind="firmware_limit",
            fix="check the raw units"))
    return draft, offset, scale


def _write_ardupilot(cal: Calibration) -> _Draft:
    draft, offset, scale = _firmware_draft(cal, "ardupilot")
    draft.notes[0] += " Mission Planner .param file: NAME,VALUE lines."
    _, offs, scal = _FIRMWARE["ardupilot"]
    values = [*zip(offs, offset, strict=True), *zip(scal, scale, strict=True)]
    draft.body = "".join(f"{name},{_param_float(x)}\n" for name, x in values)
    return draft


def _write_px4(cal: Calibration) -> _Draft:
    draft, offset, scale = _firmware_draft(cal, "px4")
    draft.notes[0] += " QGroundControl .params file."
    draft.warnings.append(Notice(
        "PX4 applies CAL_ACC0_* only to the accelerometer whose device id is CAL_ACC0_ID: "
        "set it (or load these values over an existing calibration of that sensor)",
        kind="device_id", fix="set CAL_ACC0_ID"))
    draft.notes.append("Vehicle-Id\tComponent-Id\tName\tValue\tType (9 = REAL32)")
    _, offs, scal = _FIRMWARE["px4"]
    values = [*zip(offs, offset, strict=True), *zip(scal, scale, strict=True)]
    draft.body = "".join(f"1\t1\t{name}\t{_param_float(x)}\t9\n" for name, x in values)
    return draft


def _read_params(text: str, fmt: str) -> dict[str, float]:
    params: dict[str, float] = {}
    for number, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f for f in re.split(r"\t" if fmt == "px4" else r"[,\s]+", line) if f != ""]
        if fmt == "px4" and len(fields) == 5:
            name, value = fields[2].strip(), fields[3].strip()
        elif fmt == "ardupilot" and len(fields) == 2:
            name, value = fields
        else:
            layout = "5 tab-separated fields" if fmt == "px4" else "NAME,VALUE"
            raise InputError(f"{_title(fmt)} parameter file line {number} is not {layout}: "
                             f"{line!r}")
        try:
            params[name] = float(value)
        except ValueError:
            raise InputError(f"line {number}: {name} has a non-numeric value {value!r}") from None
    return params


def _parse_firmware(text: str, meta: dict[str, Any], fmt: str) -> Calibration:
    params = _read_params(text, fmt)
    _, offs, scal = _FIRMWARE[fmt]
    missing = [n for n in (*offs, *scal) if n not in params]
    if missing:
        raise InputError(f"{_title(fmt)} parameter file lacks {', '.join(missing)}")
    offset = np.array([params[n] for n in offs])
    scale = np.array([params[n] for n in scal])
    units, raw_units = meta.get("units", "m/s^2"), meta.get("raw_units", "m/s^2")
    u = _si_factor(raw_units, "raw_units", fmt)
    v = _si_factor(units, "units", fmt)
    # f_SI = S (u r - o)  ->  f = (S u / v) r - S o / v
    return _build(
        {"model": "gain", **meta, "units": units, "raw_units": raw_units},
        np.diag(scale * u / v),
        -scale * offset / v,
    )


def _parse_ardupilot(text: str, meta: dict[str, Any]) -> Calibration:
    return _parse_firmware(text, meta, "ardupilot")


def _parse_px4(text: str, meta: dict[str, Any]) -> Calibration:
    return _parse_firmware(text, meta, "px4")
