r"""ArduPilot and PX4 parameter files of the whole IMU: the accelerometer's per-axis offsets
and scales (`accelcal.export.firmware`), the gyroscope's offsets and the compass's hard and
soft iron, for one sensor instance.

The firmwares' conventions
--------------------------
ArduPilot (``AP_Compass::correct_field`` in ``libraries/AP_Compass/AP_Compass_Backend.cpp``;
``_rotate_and_correct_gyro`` in ``AP_InertialSensor_Backend.cpp``), raw in milligauss and
rad/s:

.. math::

    m = S\,(r + \mathrm{OFS}), \quad S = \begin{pmatrix} \mathrm{DIA_X} & \mathrm{ODI_X} &
    \mathrm{ODI_Y} \\ \mathrm{ODI_X} & \mathrm{DIA_Y} & \mathrm{ODI_Z} \\ \mathrm{ODI_Y} &
    \mathrm{ODI_Z} & \mathrm{DIA_Z} \end{pmatrix}, \qquad \omega = r_g - \mathrm{GYROFFS}.

PX4 (``calibration::Magnetometer::Correct`` and ``calibration::Gyroscope::Correct`` in
``src/lib/sensor_calibration``), raw in gauss and rad/s: :math:`m = S\,(r - \mathrm{OFF})`
with ``XSCALE..ZSCALE`` on the diagonal and ``XODIAG, YODIAG, ZODIAG`` at (x, y), (x, z),
(y, z); :math:`\omega = r_g - \mathrm{OFF}`.

From accelcal's :math:`m = M_m r + B_m` (raw in `raw_units`, `u` mG or G per raw unit;
output in `units`, `v` per output unit): :math:`A = (v/u) M_m`, the offset is the centre
:math:`c = -M_m^{-1} B_m` in the firmware's units (ArduPilot adds it: OFS = :math:`-u c`;
PX4 subtracts it: OFF = :math:`u c`), exact. Both take a symmetric `S`: a magnetometer in
the accelerometer's axes (:math:`A = R\,S`, `R` a rotation) is written as `S`, its closest
symmetric form, which keeps :math:`|m|` exactly; the rotation `R` is dropped, with its angle
stated (the firmware's board orientation, ``COMPASS_ORIENT`` or ``CAL_MAG0_ROT``, carries
the mounting). The gyroscope's offset is its raw rate at rest, :math:`-M_g^{-1} B_g`, in
rad/s; neither firmware holds a gyroscope scale or misalignment: they are dropped, with the
largest rate error they leave (the top singular value of :math:`A_g - I`, in percent of the
rate) stated.

Instances: accelcal's `instance` counts from 0, as PX4's names do (``CAL_MAG1_*``); ArduPilot
numbers its second and third sensors 2 and 3 (``COMPASS_OFS2_X``, ``INS_ACC2OFFS_X``,
``INS_GYR2OFFS_X``).
"""

from __future__ import annotations

import json
import math
import re
from typing import TYPE_CHECKING, Any

import numpy as np

from .._errors import InputError, Notice
from ._common import _Draft
from .firmware import _param_float, _read_params

if TYPE_CHECKING:
    from ..gyro.model import GyroCalibration
    from ..imu_calibration import ImuCalibration
    from ..mag.model import MagCalibration

_MAG_META = "accelcal-mag-meta:"
_TITLE = {"ardupilot": "ArduPilot", "px4": "PX4"}
_MAX_INSTANCE = {"ardupilot": 2, "px4": 3}  # ArduPilot: 3 compasses and IMUs; PX4: 4
_FIELD_UNIT = {"ardupilot": "mG", "px4": "G"}


def check_instance(instance: Any, fmt: str) -> int:
    """The sensor instance (0 the first) a firmware's names can hold."""
    top = _MAX_INSTANCE.get(fmt, 0)
    if isinstance(instance, bool) or not isinstance(instance, (int, np.integer)) \
            or not 0 <= instance <= top:
        raise InputError(f"`instance` must be a whole number 0..{top} for {_TITLE.get(fmt, fmt)} "
                         f"(0 the first sensor), got {instance!r}")
    return int(instance)


def names(fmt: str, instance: int) -> dict[str, tuple[str, str, str]]:
    """The parameters' names of a sensor instance, x, y, z each: ``acc_off``, ``acc_scale``,
    ``gyro_off``, ``mag_off``, ``mag_diag``, ``mag_offdiag``.

    >>> names("ardupilot", 1)["mag_off"]
    ('COMPASS_OFS2_X', 'COMPASS_OFS2_Y', 'COMPASS_OFS2_Z')
    >>> names("px4", 1)["gyro_off"]
    ('CAL_GYRO1_XOFF', 'CAL_GYRO1_YOFF', 'CAL_GYRO1_ZOFF')
    """
    if fmt == "ardupilot":
        n = "" if instance == 0 else str(instance + 1)
        pattern = {"acc_off": f"INS_ACC{n}OFFS_{{}}", "acc_scale": f"INS_ACC{n}SCAL_{{}}",
                   "gyro_off": f"INS_GYR{n}OFFS_{{}}", "mag_off": f"COMPASS_OFS{n}_{{}}",
                   "mag_diag": f"COMPASS_DIA{n}_{{}}", "mag_offdiag": f"COMPASS_ODI{n}_{{}}"}
    else:
        i = instance
        pattern = {"acc_off": f"CAL_ACC{i}_{{}}OFF", "acc_scale": f"CAL_ACC{i}_{{}}SCALE",
                   "gyro_off": f"CAL_GYRO{i}_{{}}OFF", "mag_off": f"CAL_MAG{i}_{{}}OFF",
                   "mag_diag": f"CAL_MAG{i}_{{}}SCALE", "mag_offdiag": f"CAL_MAG{i}_{{}}ODIAG"}
    return {k: tuple(p.format(a) for a in "XYZ") for k, p in pattern.items()}  # type: ignore[misc]


def _lines(fmt: str, values: list[tuple[str, float]]) -> str:
    if fmt == "ardupilot":
        return "".join(f"{name},{_param_float(x)}\n" for name, x in values)
    return "".join(f"1\t1\t{name}\t{_param_float(x)}\t9\n" for name, x in values)


# -- the magnetometer ----------------------------------------------------------------------
def _field_factor(units: str, what: str, fmt: str) -> float:
    """The firmware's field units (mG for ArduPilot, G for PX4) per unit of `units`."""
    from ..mag.model import FIELD_UNITS, per_ut

    if units not in FIELD_UNITS:
        fix = ("calibrate with --field (or --location) so that the field has units"
               if what == "units" else "give the magnetometer's raw units (--mag-raw-units) and "
               "recalibrate, or export the C header or Magneto's form")
        raise InputError(f"{_TITLE[fmt]} export needs the magnetometer's {what.replace('_', ' ')}"
                         f" in uT, nT, G or mG (the firmware corrects readings in "
                         f"{_FIELD_UNIT[fmt]}), got {units!r}: {fix}")
    return per_ut(_FIELD_UNIT[fmt]) / per_ut(units)


def mag_form(mag: MagCalibration, fmt: str) -> tuple[np.ndarray, np.ndarray, float]:
    """The firmware's offset (mG or G) and symmetric matrix `S`, and the rotation (degrees)
    of the calibration that `S` drops (0 for a symmetric one, up to rounding)."""
    u = _field_factor(mag.raw_units, "raw_units", fmt)
    v = _field_factor(mag.units, "units", fmt)
    a = mag.matrix * (v / u)
    uu, s, vt = np.linalg.svd(a)
    rot = uu @ vt
    if np.linalg.det(rot) < 0:
        raise InputError(f"the magnetometer's calibration mirrors its axes (a left-handed "
                         f"mount); {_TITLE[fmt]}'s symmetric matrix cannot hold it: set the "
                         "board orientation or export the C header")
    sym = (vt.T * s) @ vt
    sym = (sym + sym.T) / 2
    axial = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]]) / 2
    angle = math.degrees(math.atan2(float(np.linalg.norm(axial)), (np.trace(rot) - 1) / 2))
    centre = mag.hard_iron * u
    offset = -centre if fmt == "ardupilot" else centre
    return offset, sym, angle


def _mag_part(mag: MagCalibration, fmt: str, instance: int
              ) -> tuple[list[str], list[tuple[str, float]], list[Notice], bool]:
    offset, sym, angle = mag_form(mag, fmt)
    n = names(fmt, instance)
    unit = _FIELD_UNIT[fmt]
    formula = ("corrected = [DIA/ODI] @ (raw + OFS)" if fmt == "ardupilot"
               else "corrected = [SCALE/ODIAG] @ (raw - OFF)")
    notes = [f"magnetometer: {formula}, raw and corrected in {unit}, the matrix symmetric "
             f"(offset {'added' if fmt == 'ardupilot' else 'subtracted'} BEFORE the matrix); "
             f"source: m = Mm @ raw + Bm, raw in {mag.raw_units}, output in {mag.units} "
             f"(field {mag.field:g} {mag.units}), frame {mag.frame}.",
             f"{_MAG_META} " + json.dumps({"units": mag.units, "raw_units": mag.raw_units,
                                           "field": mag.field, "frame": mag.frame})]
    values = [*zip(n["mag_off"], offset, strict=True),
              *zip(n["mag_diag"], np.diag(sym), strict=True),
              *zip(n["mag_offdiag"], (sym[0, 1], sym[0, 2], sym[1, 2]), strict=True)]
    warnings: list[Notice] = []
    lossy = angle > 1e-6
    if lossy:
        warnings.append(Notice(
            f"{_TITLE[fmt]} takes a symmetric compass matrix: the rotation of the magnetometer "
            f"into the accelerometer's axes ({angle:.3g} deg) is dropped, written as its "
            "closest symmetric form (|m| kept exactly; directions off by up to "
            f"{angle:.3g} deg)", kind="rotation_dropped",
            fix="set the board orientation (COMPASS_ORIENT, CAL_MAG0_ROT) to the mounting"))
    return notes, values, warnings, lossy


def parse_mag(params: dict[str, float], text: str, fmt: str, instance: int
              ) -> MagCalibration | None:
    """The magnetometer of a parameter file's values (None when it has no compass's)."""
    from ..mag.model import MagCalibration

    n = names(fmt, instance)
    wanted = (*n["mag_off"], *n["mag_diag"], *n["mag_offdiag"])
    if not any(k in params for k in wanted):
        return None
    missing = [k for k in wanted if k not in params]
    if missing:
        raise InputError(f"{_TITLE[fmt]} parameter file lacks {', '.join(missing)}")
    off = np.array([params[k] for k in n["mag_off"]])
    d = [params[k] for k in n["mag_diag"]]
    o = [params[k] for k in n["mag_offdiag"]]
    sym = np.array([[d[0], o[0], o[1]], [o[0], d[1], o[2]], [o[1], o[2], d[2]]])
    meta = _read_mag_meta(text)
    units, raw_units = meta.get("units", _FIELD_UNIT[fmt]), meta.get("raw_units",
                                                                     _FIELD_UNIT[fmt])
    u = _field_factor(raw_units, "raw_units", fmt)
    v = _field_factor(units, "units", fmt)
    # m_fw = S (u r + OFS) (ArduPilot; PX4: - OFF)  ->  m = (u/v) S r + S OFS / v
    sign = 1.0 if fmt == "ardupilot" else -1.0
    return MagCalibration(sym * (u / v), sym @ (sign * off) / v, units, raw_units,
                          meta.get("field", 1.0), frame="symmetric")


def _read_mag_meta(text: str) -> dict[str, Any]:
    m = re.search(r"accelcal-mag-meta:\s*(\{.*\})", text)
    if m is None:
        return {}
    try:
        d = json.loads(m.group(1))
    except json.JSONDecodeError:
        raise InputError("the `accelcal-mag-meta` comment is not valid JSON: fix or remove "
                         "it") from None
    return {k: d[k] for k in ("units", "raw_units", "field") if isinstance(d, dict) and k in d}


# -- the gyroscope --------------------------------------------------------------------------
def gyro_form(gyro: GyroCalibration, fmt: str) -> tuple[np.ndarray, float]:
    """The firmware's gyroscope offsets (rad/s, subtracted from the raw rate) and the largest
    relative rate error (percent) that dropping its scale and misalignment leaves."""
    per_rad = {"rad/s": 1.0, "deg/s": 180.0 / math.pi}
    if gyro.raw_units not in per_rad:
        raise InputError(f"{_TITLE[fmt]} export of the gyroscope needs its raw units rad/s or "
                         f"deg/s (the firmware corrects rates in rad/s), got "
                         f"{gyro.raw_units!r}: recalibrate with --gyro-raw-units")
    u = 1.0 / per_rad[gyro.raw_units]  # rad/s per raw unit
    v = 1.0 / per_rad[gyro.units]
    a = gyro.matrix * (v / u)
    rest = -np.linalg.solve(gyro.matrix, gyro.offset) * u  # the raw rate at rest, rad/s
    error = 100.0 * float(np.linalg.svd(a - np.eye(3), compute_uv=False)[0])
    return rest, error


def _gyro_part(gyro: GyroCalibration, fmt: str, instance: int
               ) -> tuple[list[str], list[tuple[str, float]], list[Notice]]:
    rest, error = gyro_form(gyro, fmt)
    label = "INS_GYROFFS" if fmt == "ardupilot" else "CAL_GYRO0_xOFF"
    notes = [f"gyroscope: corrected = raw - {label} per axis, rad/s (the raw rate at rest); "
             f"source: w = Mg @ raw + Bg, raw in {gyro.raw_units}."]
    dropped = ["its scale factors and axis misalignment"]
    if gyro.g_sensitivity is not None:
        dropped.append("its g-sensitivity")
    warnings = [Notice(
        f"{_TITLE[fmt]} holds the gyroscope's offsets only: {' and '.join(dropped)} are "
        f"dropped (rates off by up to {error:.3g} % of the rate)", kind="gyro_terms_dropped",
        fix="apply the full gyroscope calibration where the rates are used (c, json)")]
    return notes, list(zip(names(fmt, instance)["gyro_off"], rest, strict=True)), warnings


def parse_gyro_offsets(params: dict[str, float], fmt: str, instance: int
                       ) -> GyroCalibration | None:
    """The gyroscope of a parameter file (offsets only, rad/s; None without them)."""
    from ..gyro.model import GyroCalibration

    n = names(fmt, instance)["gyro_off"]
    if not any(k in params for k in n):
        return None
    missing = [k for k in n if k not in params]
    if missing:
        raise InputError(f"{_TITLE[fmt]} parameter file lacks {', '.join(missing)}")
    return GyroCalibration(np.eye(3), -np.array([params[k] for k in n]), "rad/s", "rad/s")


# -- the whole IMU --------------------------------------------------------------------------
def write_imu(imu: ImuCalibration, fmt: str, instance: int, accel: _Draft | None) -> _Draft:
    """The whole IMU's parameter file: the accelerometer's `accel` draft (its names turned to
    the instance's), then the gyroscope's and the magnetometer's parts."""
    n = names(fmt, instance)
    first = names(fmt, 0)
    draft = accel or _Draft([f"accelcal IMU calibration for {_TITLE[fmt]}."], "")
    for key in ("acc_off", "acc_scale"):
        for old, new in zip(first[key], n[key], strict=True):
            draft.body = re.sub(rf"(?m)(^|\t){re.escape(old)}(?=[,\t])", rf"\g<1>{new}",
                                draft.body)
    values: list[tuple[str, float]] = []
    if fmt == "px4":
        draft.warnings = [w for w in draft.warnings if w.kind != "device_id"]
    if imu.gyroscope is not None:
        notes, vals, warnings = _gyro_part(imu.gyroscope, fmt, instance)
        draft.notes += notes
        values += vals
        draft.warnings += warnings
        draft.dropped_other = True
    if imu.magnetometer is not None:
        notes, vals, warnings, lossy = _mag_part(imu.magnetometer, fmt, instance)
        draft.notes += notes
        values += vals
        draft.warnings += warnings
        draft.dropped_other = draft.dropped_other or lossy
    if fmt == "px4":
        sensors = [s for s, c in (("ACC", imu.accelerometer), ("GYRO", imu.gyroscope),
                                  ("MAG", imu.magnetometer)) if c is not None]
        ids = ", ".join(f"CAL_{s}{instance}_ID" for s in sensors)
        draft.warnings.append(Notice(
            f"PX4 applies CAL_*{instance}_* only to the sensor whose device id is its "
            f"CAL_*{instance}_ID: set {ids} (or load these values over an existing "
            "calibration of those sensors)", kind="device_id", fix=f"set {ids}"))
        if not any(n.startswith("Vehicle-Id") for n in draft.notes):
            draft.notes.append("Vehicle-Id\tComponent-Id\tName\tValue\tType (9 = REAL32)")
    draft.body += _lines(fmt, values)
    return draft


def parse_imu(text: str, fmt: str, instance: int, parse_accel: Any) -> ImuCalibration:
    """The IMU of a parameter file: the accelerometer (`parse_accel` of the file with the
    instance's names turned to the first's) where its parameters are, the gyroscope's
    offsets and the compass."""
    from ..imu_calibration import ImuCalibration

    params = _read_params(text, fmt)
    n, first = names(fmt, instance), names(fmt, 0)
    accel = None
    if any(k in params for k in (*n["acc_off"], *n["acc_scale"])):
        renamed = text
        if instance:
            for key in ("acc_off", "acc_scale"):
                for old, new in zip(n[key], first[key], strict=True):
                    renamed = re.sub(rf"(?m)(^|\t){re.escape(old)}(?=[,\t])", rf"\g<1>{new}",
                                     renamed)
        accel = parse_accel(renamed)
    gyro = parse_gyro_offsets(params, fmt, instance)
    mag = parse_mag(params, text, fmt, instance)
    if accel is None and mag is None:
        raise InputError(f"the {_TITLE[fmt]} parameter file holds no accelerometer or compass "
                         f"calibration of instance {instance}")
    if accel is None:
        return ImuCalibration(None, None, mag)
    return ImuCalibration(accel, gyro, mag)
