"""The export targets: one record per target tool, with its writers and parsers.

`accelcal.export` checks what it is given, builds a `Request` and calls the record's
functions; it branches on no target. Adding a target is adding a module with its writer
and parser and one record to `TARGETS`.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .._errors import InputError
from ..imu_calibration import ImuCalibration
from ..model import Calibration
from ._common import _Draft, _read_gyro_meta, _read_meta
from .c_header import _parse_c, _parse_c_gyro, _parse_c_mag, _write_c
from .firmware import _parse_ardupilot, _parse_px4, _write_ardupilot, _write_px4
from .ggir import _parse_ggir, _write_ggir
from .imu_params import parse_imu as _parse_firmware_imu
from .imu_params import write_imu as _write_firmware_imu
from .imu_tk import _parse_imu_tk, _parse_imu_tk_gyro, _write_imu_tk, _write_imu_tk_gyro
from .kalibr import (
    _check_noise,
    _parse_kalibr,
    _parse_kalibr_gyro,
    _write_kalibr,
    _write_kalibr_gyro,
)
from .magneto import _parse_magneto, _write_magneto

if TYPE_CHECKING:
    from ..gyro.model import GyroCalibration
    from ..mag.model import MagCalibration

_BOTH = ("accelerometer", "gyroscope")
_ACCELEROMETER = ("accelerometer",)


@dataclass(frozen=True)
class Request:
    """What an export writes, checked by `accelcal.export.export` or `export_gyro`.

    `cal` is the accelerometer's calibration (None for a gyroscope export without one),
    `gyro` the gyroscope's; `noise` the kalibr noise as given (its writer checks it),
    `means` (k, 3) and `temperatures` (k,) the still periods', `source` the recording's
    path; `mag` the magnetometer's (`export_imu`), `instance` the sensors' instance (0 the
    first) and `accel_draft` the accelerometer's part already written (with its loss).
    """

    cal: Calibration | None
    gyro: GyroCalibration | None = None
    noise: dict[str, Any] | None = None
    means: np.ndarray | None = None
    temperatures: np.ndarray | None = None
    source: str | None = None
    mag: MagCalibration | None = None
    instance: int = 0
    accel_draft: _Draft | None = None

    @property
    def imu(self) -> ImuCalibration:
        """The request's sensors as one `ImuCalibration`."""
        return ImuCalibration(self.cal, self.gyro, self.mag)


@dataclass(frozen=True)
class ExportTarget:
    """One export target: its file, its convention, and the functions that write and read it.

    Attributes
    ----------
    name : str
        The format's name (``fmt=``, ``--format``).
    title : str
        The target tool's name in messages ("ArduPilot").
    convention : str
        The target's convention, as the file states it.
    lost : str
        What of an accelcal calibration the target cannot hold.
    holds : tuple of str
        The sensors one file of the target holds ("accelerometer", "gyroscope").
    write : callable
        ``write(request) -> _Draft``: the accelerometer's file (with the gyroscope's part
        where the file `holds` both).
    parse : callable
        ``parse(text) -> Calibration``: the accelerometer's calibration back.
    write_gyro, parse_gyro : callable, optional
        The same for the gyroscope's file; None for a target with no gyroscope form.
    takes, gyro_takes : tuple of str
        The request's other parts that `write` (of ``noise``, ``source``) and `write_gyro`
        (of ``noise``, ``accel``: the accelerometer's calibration beside the gyroscope's)
        write; given to a target that takes none, they are ignored with a warning.
    write_imu, parse_imu : callable, optional
        The whole IMU's file (`accelcal.export.export_imu`: every sensor the request holds,
        for its `instance`) and ``parse_imu(text, instance) -> ImuCalibration``; None: the
        target holds no magnetometer (``export_imu`` writes its `holds` with a warning).
    comments : {"before", "after", "block"} or None
        Where the comment lines go: ``#`` lines before the data, ``#`` lines after them
        (imu_tk's reader stops at its 21 numbers), one C block comment before; None: the
        file has none (the warnings are the result's only).
    """

    name: str
    title: str
    convention: str
    lost: str
    holds: tuple[str, ...]
    write: Callable[[Request], _Draft]
    parse: Callable[[str], Calibration]
    write_gyro: Callable[[Request], _Draft] | None = None
    parse_gyro: Callable[[str], GyroCalibration] | None = None
    takes: tuple[str, ...] = ()
    gyro_takes: tuple[str, ...] = ()
    comments: str | None = "before"
    write_imu: Callable[[Request], _Draft] | None = None
    parse_imu: Callable[[str, int], ImuCalibration] | None = None

    def uses(self, *, gyro: bool = False) -> tuple[str, ...]:
        """What of the request the writer (the gyroscope's with `gyro`) writes."""
        return self.gyro_takes if gyro else self.takes

    @property
    def both_sensors(self) -> bool:
        """Whether one file holds both sensors (``export(cal, fmt, gyro=...)``)."""
        return "gyroscope" in self.holds


def _with_meta(parse: Callable[[str, dict[str, Any]], Any],
               meta: Callable[[str], dict[str, Any]] = _read_meta) -> Callable[[str], Any]:
    """A parser of the text alone, its ``accelcal-meta`` comment read first."""
    return lambda text: parse(text, meta(text))


def _write_json(req: Request) -> _Draft:
    """accelcal's own file: both sensors' calibrations in their one JSON form."""
    assert req.cal is not None
    return _Draft([], ImuCalibration(req.cal, req.gyro).to_json())


def _write_json_gyro(req: Request) -> _Draft:
    assert req.gyro is not None
    return _Draft([], json.dumps(req.gyro.to_dict(), indent=2, allow_nan=False) + "\n")


def _parse_json_gyro(text: str) -> GyroCalibration:
    """The ``gyroscope`` section, alone or in a whole calibration file."""
    from ..gyro.model import GyroCalibration
    from ..model import calibration_document

    d = calibration_document(text) if text.lstrip().startswith("{") else None
    if d is None or not isinstance(d.get("gyroscope", d), dict):
        raise InputError("not a gyroscope calibration: a JSON object with `matrix` and "
                         "`offset` (or a file with a `gyroscope` section) is needed")
    return GyroCalibration.from_dict(d.get("gyroscope", d))


def _write_json_imu(req: Request) -> _Draft:
    """accelcal's own file of every sensor the request holds."""
    return _Draft([], req.imu.to_json())


def _parse_c_imu(text: str, instance: int) -> ImuCalibration:
    """The sensors of an accelcal C header: those whose arrays it holds."""
    code = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    accel = _with_meta(_parse_c)(text) if re.search(r"\bACCELCAL_MATRIX\b", code) else None
    gyro = (_with_meta(_parse_c_gyro, _read_gyro_meta)(text)
            if accel is not None and re.search(r"\bACCELCAL_GYRO_MATRIX\b", code) else None)
    mag = _parse_c_mag(text) if re.search(r"\bACCELCAL_MAG_MATRIX\b", code) else None
    if accel is None and mag is None:
        raise InputError("the C header holds no ACCELCAL_MATRIX or ACCELCAL_MAG_MATRIX: is it "
                         "an accelcal export?")
    return ImuCalibration(accel, gyro, mag)


def _firmware_imu(fmt: str) -> Callable[[Request], _Draft]:
    return lambda r: _write_firmware_imu(r.imu, fmt, r.instance, r.accel_draft)


def _firmware_parse(fmt: str, parse: Callable[[str], Calibration]
                    ) -> Callable[[str, int], ImuCalibration]:
    return lambda text, instance: _parse_firmware_imu(text, fmt, instance, parse)


def _mag_only(req: Request) -> _Draft:
    raise InputError("Magneto's form holds a magnetometer only: export the magnetometer "
                     "(export_imu, accelcal export --sensor mag)")


def _write_magneto_imu(req: Request) -> _Draft:
    if req.mag is None:
        raise InputError("Magneto's form holds a magnetometer: this calibration has none")
    return _write_magneto(req.mag)


def _parse_magneto_accel(text: str) -> Calibration:
    raise InputError("Magneto's form holds a magnetometer only: read it with parse_imu")


def _write_ggir_row(req: Request) -> _Draft:
    assert req.cal is not None
    text, loss_mg, notices = _write_ggir(req.cal, req.means, req.temperatures, req.source)
    return _Draft([], text, notices, dropped_other=loss_mg is not None, loss_mg=loss_mg)


def _cal(req: Request) -> Calibration:
    assert req.cal is not None
    return req.cal


def _gyro(req: Request) -> GyroCalibration:
    assert req.gyro is not None
    return req.gyro


TARGETS: tuple[ExportTarget, ...] = (
    ExportTarget(
        "c", "C", "out = M raw + B (float32), C header with an inline accelcal_apply",
        "nothing (float32)", _BOTH, lambda r: _write_c(r.cal, r.gyro), _with_meta(_parse_c),
        lambda r: _write_c(r.cal, r.gyro), _with_meta(_parse_c_gyro, _read_gyro_meta),
        gyro_takes=("accel",), comments="block",
        write_imu=lambda r: _write_c(r.cal, r.gyro, r.mag), parse_imu=_parse_c_imu),
    ExportTarget(
        "ardupilot", "ArduPilot", "corrected = (raw - INS_ACCOFFS) * INS_ACCSCAL per axis, "
        "m/s^2; compass corrected = [DIA/ODI] @ (raw + COMPASS_OFS), mG; rates raw - "
        "INS_GYROFFS", "cross-axis terms, temperature; the gyroscope's scale; the compass's "
        "rotation", _ACCELEROMETER, lambda r: _write_ardupilot(_cal(r)),
        _with_meta(_parse_ardupilot), write_imu=_firmware_imu("ardupilot"),
        parse_imu=_firmware_parse("ardupilot", _with_meta(_parse_ardupilot))),
    ExportTarget(
        "px4", "PX4", "corrected = (raw - CAL_ACC0_xOFF) * CAL_ACC0_xSCALE per axis, m/s^2; "
        "compass corrected = [SCALE/ODIAG] @ (raw - CAL_MAG0_xOFF), G; rates raw - "
        "CAL_GYRO0_xOFF", "cross-axis terms, temperature; the gyroscope's scale; the "
        "compass's rotation", _ACCELEROMETER, lambda r: _write_px4(_cal(r)),
        _with_meta(_parse_px4), write_imu=_firmware_imu("px4"),
        parse_imu=_firmware_parse("px4", _with_meta(_parse_px4))),
    ExportTarget(
        "kalibr", "kalibr", "imu.yaml: topic, rate, both sensors' noise; the calibration as "
        "comments", "nothing (kalibr applies none)", _BOTH,
        lambda r: _write_kalibr(_cal(r), _check_noise(r.noise, _cal(r).units), r.gyro),
        _with_meta(_parse_kalibr),
        lambda r: _write_kalibr_gyro(_gyro(r), _check_noise(r.noise, None)),
        _with_meta(_parse_kalibr_gyro, _read_gyro_meta), takes=("noise",),
        gyro_takes=("noise",)),
    ExportTarget(
        "imu_tk", "imu_tk", "out = T K (raw - b), T unit-diagonal misalignment, K diagonal "
        "scale, b raw units", "temperature", _ACCELEROMETER,
        lambda r: _write_imu_tk(_cal(r)), _with_meta(_parse_imu_tk),
        lambda r: _write_imu_tk_gyro(_gyro(r)), _with_meta(_parse_imu_tk_gyro, _read_gyro_meta),
        comments="after"),
    ExportTarget(
        "ggir", "GGIR", "GGIR's coefficient CSV: per axis (x + offset) * scale + (T - "
        "mean.temp) * temperature.offset, offset in g", "cross-axis terms, gain drift "
        "(closest form)", _ACCELEROMETER, _write_ggir_row, _parse_ggir, takes=("source",),
        comments=None),
    ExportTarget(
        "json", "JSON", "accelcal's own file (ImuCalibration.to_json)", "nothing", _BOTH,
        _write_json, Calibration.from_json, _write_json_gyro, _parse_json_gyro,
        comments=None, write_imu=_write_json_imu,
        parse_imu=lambda text, instance: ImuCalibration.from_json(text)),
    ExportTarget(
        "magneto", "Magneto", "corrected = A^-1 @ (raw - b), the magnetometer's combined bias "
        "b (raw units) and correction matrix A^-1", "nothing", ("magnetometer",), _mag_only,
        _parse_magneto_accel, write_imu=_write_magneto_imu,
        parse_imu=lambda text, instance: ImuCalibration(None, None, _parse_magneto(text))),
)
_BY_NAME = {t.name: t for t in TARGETS}


def target(name: str) -> ExportTarget:
    """The record of the target `name` (one of `TARGETS`' names, lower case)."""
    return _BY_NAME[name]
