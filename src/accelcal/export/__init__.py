r"""Export a calibration to the formats of other tools, and read those exports back.

accelcal's convention is :math:`f = M r + B`: the offset `B` is added *after* the matrix, in
output units. Other tools use other conventions; every export states its own in a comment
(JSON carries a ``convention`` field) and `parse` reads each export back into a `Calibration`,
so a round trip can be checked on data.

=============  ==========================================================  ================
format         convention of the target                                    what is lost
=============  ==========================================================  ================
``c``          ``out = M raw + B`` (float32), C header with an inline      nothing (float32)
               ``accelcal_apply``
``ardupilot``  ``corrected = (raw - INS_ACCOFFS) * INS_ACCSCAL`` per axis,  cross-axis terms,
               m/s^2 [AP_InertialSensor_Backend.cpp]                        temperature
``px4``        ``corrected = (raw - CAL_ACC0_xOFF) * CAL_ACC0_xSCALE``      cross-axis terms,
               per axis, m/s^2 [sensor_calibration/Accelerometer.hpp]       temperature
``kalibr``     imu.yaml: topic, rate, both sensors' noise; the calibration  nothing (kalibr
               as comments [kalibr wiki "IMU Noise Model", "YAML formats"]  applies none)
``imu_tk``     ``out = T K (raw - b)``, `T` unit-diagonal misalignment,     temperature
               `K` diagonal scale, `b` raw units [imu_tk calibration.h]
``ggir``       GGIR's coefficient CSV (``backup.cal.coef``): per axis       cross-axis terms,
               ``(x + offset) * scale + (T - mean.temp) * temperature.``    gain drift
               ``offset`` in g [GGIR g.part1, g.getmeta]                    (closest form)
``json``       accelcal's own file (`ImuCalibration.to_json`)               nothing
``magneto``    the magnetometer alone: ``corrected = A^-1 (raw - b)``,       nothing
               Magneto's combined bias `b` (raw units) and `A^-1`
=============  ==========================================================  ================

Each row is one record of `accelcal.export._targets.TARGETS`: the target's writer and parser
(and its gyroscope's), the sensors one file holds, its convention and what it loses;
`export`, `export_gyro`, `parse` and `parse_gyro` check what they are given and call the
record's functions, and `FORMATS` and `GYRO_FORMATS` are the records' names.

The whole IMU
-------------
`export_imu` writes every sensor of an `accelcal.imu_calibration.ImuCalibration` (the
magnetometer too) in the formats of `IMU_FORMATS`, read back by `parse_imu`: ArduPilot's and
PX4's parameter files of the accelerometer's offsets and scales, the gyroscope's offsets and
the compass's hard and soft iron, for a sensor `instance` (`accelcal.export.imu_params`
gives both firmwares' conventions and what each loses: the gyroscope's scale and
misalignment, the compass's rotation into the accelerometer's axes, written as its closest
symmetric form, the loss stated); the C header with ``accelcal_apply_mag``; JSON; Magneto's
b and A^-1. kalibr, imu_tk and GGIR have no magnetometer: their files hold the other
sensors, and a warning says the magnetometer is not written (refused when it is the only
sensor).

The gyroscope
-------------
A calibration file with a ``gyroscope`` section (`accelcal.gyro.GyroCalibration`,
``w = Mg raw + Bg [+ G f]``) exports it with `export_gyro` in the formats of
`GYRO_FORMATS`, read back by `parse_gyro`: imu_tk's file of the same T, K, b layout
(``w = T K (raw - b)``; imu_tk's gyroscope T is full, its axes the accelerometer's; the
g-sensitivity G is dropped with a warning), the C header (``accelcal_apply_gyro``, taking the
calibrated specific force in g for a ``full+g`` gyroscope), kalibr's imu.yaml (its six
keys, the gyroscope's calibration as comments) and JSON (the ``gyroscope`` section).
``export(cal, "c", gyro=...)`` writes both sensors' functions in one header,
``export(cal, "json", gyro=...)`` the whole file, ``export(cal, "kalibr", gyro=...)`` both
calibrations' comments; a kalibr file always holds both sensors' noise fields (`noise`
with its ``gyroscope`` part).

Per-axis formats (ArduPilot, PX4)
---------------------------------
Both firmwares correct the vector their driver reports, in m/s^2, as
:math:`f = S (r_\mathrm{fw} - o)` with `S` diagonal (ArduPilot:
``AP_InertialSensor_Backend::_rotate_and_correct_accel`` in
``libraries/AP_InertialSensor/AP_InertialSensor_Backend.cpp``; PX4:
``calibration::Accelerometer::Correct`` in ``src/lib/sensor_calibration/Accelerometer.hpp``:
``(data - thermal_offset - offset).emult(scale)``, then the board rotation). accelcal assumes
that its raw data are that same vector (recorded with the firmware's own calibration reset to
offset 0 and scale 1) in g or m/s^2; counts are refused. With :math:`r_\mathrm{fw} = u\,r`
(``u`` = 9.80665 for raw g, 1 for raw m/s^2) and :math:`f_\mathrm{SI} = v f` (``v`` likewise
for the output units), :math:`f_\mathrm{SI} = A r_\mathrm{fw} + v B` with :math:`A = (v/u) M`.
The export keeps what a per-axis model can hold:

.. math::

    o = u\,c = -u M^{-1} B, \qquad S_{ii} = \operatorname{sign}(A_{ii})\, \lVert A_{:,i} \rVert,

the centre (raw reading at zero specific force) and the gain of each raw axis; both equal the
exact values when `M` is diagonal. The cross-axis terms are dropped. The norm error this
leaves, :math:`|f_\mathrm{export}| - |f|`, is measured on the given still-period means (or, without
them, on 256 orientations spread over the sphere at gravity) and reported in mg in
`ExportResult.loss_mg`, with its maximum and the direction error in the warning. Calibrations
whose axes are more than 30 degrees from the sensor's (a mounting rotation) are refused: export
their canonical form instead.

The firmware sanity limits are checked and warned about: ArduPilot's own accelerometer
calibration rejects offsets beyond 1 g and scales outside 0.8..1.2
(``AccelCalibrator::accept_result`` in ``libraries/AP_AccelCal/AccelCalibrator.cpp``).

File formats: ArduPilot parameters are written as Mission Planner ``.param`` lines
``NAME,VALUE`` with ``#`` comments; PX4 parameters as QGroundControl ``.params`` lines
``vehicle-id<TAB>component-id<TAB>NAME<TAB>VALUE<TAB>type`` (type 9 = MAV_PARAM_TYPE_REAL32);
both layouts as read by mavros' ``param.py`` (``MissionPlannerParam``, ``QGroundControlParam``).
Values are written positionally (always with a decimal point, never an exponent), shortest
digits that round-trip float32 (both firmwares store float32).

imu_tk
------
``CalibratedTriad_`` (``include/imu_tk/calibration.h``) maps :math:`X' = T K (X - b)` with

.. math::

    T = \begin{pmatrix} 1 & -m_{yz} & m_{zy} \\ m_{xz} & 1 & -m_{zx} \\
        -m_{xy} & m_{yx} & 1 \end{pmatrix}, \quad K = \operatorname{diag}(s_x, s_y, s_z),

and ``save`` writes `T` (3x3), `K` (3x3) and `b` (3x1) as whitespace-separated text that
``load`` reads back as 21 numbers, row-major. accelcal writes :math:`K = \operatorname{diag}(M)`,
:math:`T = M K^{-1}` (unit diagonal, exact for any `M` with a non-zero diagonal) and
:math:`b = c = -M^{-1} B` in raw units. imu_tk's accelerometer fit (``MultiPosAccResidual`` in
``src/calibration.cpp``) keeps the lower triangle of `T` at zero (its "body frame" case), which
is accelcal's triangular gauge; a non-triangular `M` is written in full with a warning. The
comment lines go *after* the 21 numbers, where ``load`` never reads.

kalibr
------
kalibr's imu.yaml (``ImuParameters`` in kalibr's ``kalibr_common/ConfigReader.py``) needs
six keys: ``rostopic`` (a string), ``update_rate`` (Hz) and the continuous-time noise,
``accelerometer_noise_density`` (m/s^2/sqrt(Hz), the Allan velocity random walk N),
``accelerometer_random_walk`` (m/s^3/sqrt(Hz), the rate random walk K) and the gyroscope's
two (rad/s/sqrt(Hz), rad/s^2/sqrt(Hz)), each positive. A random walk the recording is too
short to show is written as its upper bound from the Allan curve's longest cluster time
(`accelcal.noise.noise_readings`), marked in a comment and a warning; a file kalibr could
not load (no noise, no gyroscope noise, a noise density not determined) is refused, never
written with a guess. It has no calibration fields: kalibr expects calibrated data, so the
calibration is written as comments (read back by `parse`) and a warning says to apply it
before kalibr sees the data.

GGIR
----
One row of GGIR's coefficient table (`accelcal.ggir`): exact for a calibration of GGIR's
form (diagonal matrix, offset drift only); otherwise the closest GGIR form over the
calibration's still periods, lossy, with its loss in mg. GGIR matches a row to a recording
by file name: `source` (the recording's path) gives it, else "unknown". The convention is
stated in the row's ``QCmessage`` (a CSV GGIR reads has no comment lines).

Every other text export carries a machine-readable comment ``accelcal-meta: {...}`` with the
model, units, raw units and gravity, which `parse` uses to restore them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .._errors import InputError, Notice
from .._values import as_array as _as_array
from ..model import STANDARD_GRAVITY, Calibration, gravity_for_units
from ._common import _SI, _assemble, _Draft
from ._targets import TARGETS, ExportTarget, Request, target
from .kalibr import kalibr_noise, kalibr_noise_yaml

if TYPE_CHECKING:
    from ..gyro.model import GyroCalibration
    from ..imu_calibration import ImuCalibration

__all__ = ["FORMATS", "GYRO_FORMATS", "IMU_FORMATS", "ExportResult", "export", "export_gyro",
           "export_imu", "kalibr_noise", "kalibr_noise_yaml", "parse", "parse_gyro",
           "parse_imu", "still_means", "still_temperatures"]

# the records of `_targets.TARGETS`: those of an accelerometer, a gyroscope, the whole IMU
FORMATS: tuple[str, ...] = tuple(t.name for t in TARGETS if "accelerometer" in t.holds)
GYRO_FORMATS: tuple[str, ...] = tuple(t.name for t in TARGETS if t.write_gyro is not None)
IMU_FORMATS: tuple[str, ...] = tuple(t.name for t in TARGETS if t.write_imu is not None)
_ALL_FORMATS: tuple[str, ...] = tuple(t.name for t in TARGETS)

_SPHERE_POINTS = 256


@dataclass(frozen=True)
class ExportResult:
    """The text of an export and what it could not carry.

    Attributes
    ----------
    text : str
        The file contents (the caller writes them).
    format : str
        One of `FORMATS`.
    lossy : bool
        True when the target cannot reproduce the calibration (cross-axis terms or
        temperature terms dropped); float32 rounding does not count.
    loss_mg : float or None
        RMS over the evaluation points of ``|f_export| - |f|`` in mg, where cross-axis terms
        were dropped; None when the matrix and offset are carried exactly (temperature terms
        dropped alone are reported in `warnings`, not here).
    warnings : tuple of Notice
        What the user must know before using the file (also written into its comments);
        each an `accelcal.Notice` (a str with a `kind` and a `fix`).
    """

    text: str
    format: str
    lossy: bool
    loss_mg: float | None
    warnings: tuple[str, ...]


def export(
    cal: Calibration,
    fmt: str,
    *,
    noise: dict[str, Any] | None = None,
    still_means: np.ndarray | None = None,
    still_temperature: np.ndarray | None = None,
    source: str | None = None,
    gyro: GyroCalibration | None = None,
    wording: Callable[[str], str] | None = None,
) -> ExportResult:
    """Write `cal` in the format `fmt` (text only; nothing touches a file).

    Parameters
    ----------
    cal : Calibration
    fmt : {"c", "ardupilot", "px4", "kalibr", "imu_tk", "ggir", "json"}
    noise : dict, optional
        For ``kalibr``, required (kalibr loads no imu.yaml without its noise):
        ``{"noise_density": N, "random_walk": K, "update_rate": fs, "gyroscope": {...}}``,
        `N` and `K` in the calibration's output units per sqrt(Hz) (and per s for `K`), or
        in ``noise["units"]`` ("g" or "m/s^2") when given, the Allan readings of
        `accelcal.noise` (kalibr takes one value for all three axes: pass the largest
        axis'); `fs` the IMU's sample rate, Hz; ``noise["gyroscope"]`` the same reading
        keys for the rates (units "rad/s" or "deg/s"). A random walk the analysis could
        not determine is None, and ``random_walk_bound`` (with ``random_walk_bound_tau``,
        s) its upper bound, written in its place (marked so, with a warning that gives
        ``noise["reasons"]["random_walk"]``); ``rostopic`` the bag's Imu topic (default
        ``/imu0``, with a warning). Values must be positive (kalibr refuses 0). A file
        kalibr could not load is refused: no noise, no gyroscope part, a noise density
        not determined. `kalibr_noise` builds this from a noise report. Other formats
        ignore `noise` (with a warning).
    still_means : (k, 3) array, raw units, optional
        Still-period means on which the loss of a per-axis export is measured (and GGIR's
        closest form fitted); without them, orientations spread over the sphere at gravity.
    still_temperature : (k,) array, degC, optional
        The still periods' temperatures (NaN where unknown), for GGIR's closest form of a
        calibration with temperature terms.
    source : str, optional
        For ``ggir``: the recording's path; its file name is the row's ``filename``, which
        GGIR matches to the recording ("unknown" without it).
    gyro : GyroCalibration, optional
        The gyroscope's calibration, for the formats that hold both sensors in one file:
        ``c`` (``accelcal_apply_gyro`` beside ``accelcal_apply``), ``json`` (the
        ``gyroscope`` section) and ``kalibr`` (its calibration as comments). Other formats
        hold one sensor: use `export_gyro` (the gyroscope is ignored, with a warning).
    wording : callable, optional
        Maps the warnings' text (and their fixes), which name this function's parameters
        (``noise=...``), to the words of the file's readers; applied to the warnings as
        `ExportResult.warnings` holds them and as the file's comments say them (the command
        line passes its flags: ``--noise NOISE.json``). Default: as written here.

    Returns
    -------
    ExportResult

    Raises
    ------
    InputError
        Unknown format, bad `noise` or `still_means`, or a calibration the format cannot
        hold (raw counts for a firmware or GGIR, a zero gain for imu_tk, ...).
    InsufficientDataError
        For ``kalibr``, when a field kalibr needs cannot be written (see `noise`).

    Examples
    --------
    >>> import numpy as np
    >>> cal = Calibration(np.diag([1.02, 0.98, 1.0]), np.array([0.01, -0.02, 0.0]),
    ...                   units="g", raw_units="g")
    >>> res = export(cal, "ardupilot")
    >>> [line for line in res.text.splitlines() if line.startswith("INS_")][:2]
    ['INS_ACCOFFS_X,-0.096143626', 'INS_ACCOFFS_Y,0.20013571']
    >>> res.lossy, res.loss_mg
    (False, None)
    >>> parse(res.text, "ardupilot").allclose(cal, rtol=1e-6, atol=1e-7)
    True
    """
    fmt = _check_format(fmt)
    if not isinstance(cal, Calibration):
        raise InputError(f"`cal` must be a Calibration, got {type(cal).__name__}")
    means = None if still_means is None else _check_means(still_means)
    temps = _check_temperatures(still_temperature, means)
    gyro = _check_gyro(gyro)
    tgt = target(fmt)
    extra = _ignored(tgt, {"noise": noise, "source": source, "gyro": gyro})
    say = _wording(wording)
    draft = tgt.write(Request(cal, gyro, noise, means, temps, source))
    loss_mg = draft.loss_mg
    if draft.dropped_cross_terms:
        loss_mg = _cross_term_loss(cal, tgt, draft, means)
    return _result(tgt, draft, extra, loss_mg, say)


def _wording(wording: Callable[[str], str] | None) -> Callable[[Sequence[Notice]],
                                                                tuple[Notice, ...]]:
    """The notices as `wording` words them (their kinds kept)."""
    if wording is None:
        return tuple
    if not callable(wording):
        raise InputError(f"`wording` must be a function of a text, got {wording!r}")
    return lambda notices: tuple(n.worded(wording) for n in notices)


def _result(tgt: ExportTarget, draft: _Draft, extra: list[Notice], loss_mg: float | None,
            say: Callable[[Sequence[Notice]], tuple[Notice, ...]] = tuple) -> ExportResult:
    """The assembled text of `draft` with its warnings (and those of `extra`), worded by
    `say`, as comments where the target has them."""
    warnings = say([*draft.warnings, *extra])
    text = _assemble(tgt.comments, [*draft.notes, *("WARNING: " + str(w) for w in warnings)],
                     draft.body)
    lossy = draft.dropped_cross_terms or draft.dropped_temperature or draft.dropped_other
    return ExportResult(text, tgt.name, lossy, loss_mg, warnings)


def _ignored(tgt: ExportTarget, given: Mapping[str, Any], *, gyro: bool = False
             ) -> list[Notice]:
    """A warning for each argument of `given` (name: value) that the target's writer (its
    gyroscope writer with `gyro`) does not use, in the order given."""
    out: list[Notice] = []
    for key, value in given.items():
        if value is None:
            continue
        if key == "gyro":
            if not tgt.both_sensors:
                out.append(Notice(
                    f"`gyro` ignored: a {tgt.title} file holds the accelerometer only; export "
                    f"the gyroscope with export_gyro(gyro, fmt) ({', '.join(GYRO_FORMATS)})",
                    kind="ignored", fix="use export_gyro"))
        elif key not in tgt.uses(gyro=gyro):
            users = " and ".join(t.name for t in TARGETS if key in t.uses(gyro=gyro))
            out.append(Notice(f"`{key}` is written only by the {users} format; ignored",
                              kind="ignored", fix=f"drop {key}=..."))
    return out


def export_gyro(
    gyro: GyroCalibration,
    fmt: str,
    *,
    accel: Calibration | None = None,
    noise: dict[str, Any] | None = None,
    wording: Callable[[str], str] | None = None,
) -> ExportResult:
    """Write the gyroscope's calibration `gyro` in the format `fmt` (text only).

    Parameters
    ----------
    gyro : GyroCalibration
    fmt : {"c", "kalibr", "imu_tk", "json"}
        imu_tk: its gyroscope file, ``w = T K (raw - b)`` (g-sensitivity dropped with a
        warning); c: a header with ``accelcal_apply_gyro`` (and ``accelcal_apply`` when
        `accel` is given); kalibr: the gyroscope's noise fields and its calibration as
        comments; json: the ``gyroscope`` section of a calibration file.
    accel : Calibration, optional
        For ``c``: the accelerometer's calibration, written beside the gyroscope's.
    noise : dict, optional
        For ``kalibr``, required: as for `export` (kalibr's file holds both sensors' noise).
    wording : callable, optional
        As for `export`.

    Returns
    -------
    ExportResult
        `loss_mg` is None (a rate has no mg); `lossy` when g-sensitivity terms are dropped.

    Raises
    ------
    InputError
        A format with no gyroscope form (ardupilot, px4, ggir), or a calibration it cannot
        hold.
    """
    from ..gyro.model import GyroCalibration

    fmt = _check_format(fmt)
    tgt = target(fmt)
    if tgt.write_gyro is None:
        raise InputError(f"the {tgt.title} format has no gyroscope form: export the "
                         f"gyroscope as one of {', '.join(GYRO_FORMATS)}")
    if not isinstance(gyro, GyroCalibration):
        raise InputError(f"`gyro` must be a GyroCalibration, got {type(gyro).__name__}")
    if accel is not None and not isinstance(accel, Calibration):
        raise InputError(f"`accel` must be a Calibration, got {type(accel).__name__}")
    extra = _ignored(tgt, {"noise": noise, "accel": accel}, gyro=True)
    say = _wording(wording)
    draft = tgt.write_gyro(Request(accel, gyro, noise))
    return _result(tgt, draft, extra, None, say)


def export_imu(
    imu: ImuCalibration,
    fmt: str,
    *,
    instance: int = 0,
    still_means: np.ndarray | None = None,
    noise: dict[str, Any] | None = None,
    wording: Callable[[str], str] | None = None,
) -> ExportResult:
    """Write every sensor of `imu` in the format `fmt`: the whole IMU (text only).

    Parameters
    ----------
    imu : ImuCalibration
    fmt : str
        ``ardupilot`` and ``px4``: one parameter file of the accelerometer's offsets and
        scales, the gyroscope's offsets and the compass's hard and soft iron
        (`accelcal.export.imu_params`: ArduPilot ``COMPASS_OFS/DIA/ODI``, mG; PX4
        ``CAL_MAG0_xOFF/xSCALE/xODIAG``, G); ``c``: ``accelcal_apply``,
        ``accelcal_apply_gyro`` and ``accelcal_apply_mag`` in one header; ``json``:
        accelcal's own file; ``magneto``: the magnetometer's b and A^-1. Formats without a
        magnetometer (kalibr, imu_tk, ggir) write their sensors, with a warning that the
        magnetometer is not written.
    instance : int
        The sensors' instance, 0 the first (ArduPilot's ``COMPASS_OFS2_X``,
        ``INS_ACC2OFFS_X``, ``INS_GYR2OFFS_X`` for 1; PX4's ``CAL_MAG1_*``); the firmwares
        only.
    still_means, noise, wording
        As for `export` (the accelerometer's part).

    Returns
    -------
    ExportResult
        `loss_mg` the accelerometer's (as `export`); the gyroscope's dropped scale and the
        compass's dropped rotation are stated in `warnings` (`lossy` then).

    Examples
    --------
    >>> from accelcal.imu_calibration import ImuCalibration
    >>> from accelcal.mag import MagCalibration
    >>> mag = MagCalibration(np.diag([1.1, 0.9, 1.0]), np.array([-11.0, 4.5, 0.0]),
    ...                      units="uT", raw_units="uT", field=48.0)
    >>> res = export_imu(ImuCalibration(None, magnetometer=mag), "ardupilot", instance=1)
    >>> [ln for ln in res.text.splitlines() if ln.startswith("COMPASS_")][:4]
    ['COMPASS_OFS2_X,-100.0', 'COMPASS_OFS2_Y,50.0', 'COMPASS_OFS2_Z,0.0', 'COMPASS_DIA2_X,1.1']
    >>> back = parse_imu(res.text, "ardupilot", instance=1).magnetometer
    >>> np.allclose(back.apply([[10.0, 5.0, 2.0]]), mag.apply([[10.0, 5.0, 2.0]]))
    True
    """
    from ..imu_calibration import ImuCalibration
    from .imu_params import check_instance

    fmt = _check_format(fmt)
    if not isinstance(imu, ImuCalibration):
        raise InputError(f"`imu` must be an ImuCalibration, got {type(imu).__name__}")
    tgt = target(fmt)
    if fmt in ("ardupilot", "px4"):
        instance = check_instance(instance, fmt)
    elif instance != 0:
        raise InputError(f"`instance` names a firmware's sensor (ardupilot, px4); the "
                         f"{tgt.title} format has none: leave it out")
    cal, gyro, mag = imu.accelerometer, imu.gyroscope, imu.magnetometer
    if tgt.write_imu is None:
        return _without_mag(imu, tgt, still_means, noise, wording)
    say = _wording(wording)
    means = None if still_means is None else _check_means(still_means)
    extra = _ignored(tgt, {"noise": noise})
    accel, loss_mg = None, None
    if fmt in ("ardupilot", "px4") and cal is not None:
        accel = tgt.write(Request(cal, means=means))
        if accel.dropped_cross_terms:
            loss_mg = _cross_term_loss(cal, tgt, accel, means)
    draft = tgt.write_imu(Request(cal, gyro, noise, means, mag=mag, instance=instance,
                                  accel_draft=accel))
    return _result(tgt, draft, extra, loss_mg if loss_mg is not None else draft.loss_mg, say)


def _without_mag(imu: ImuCalibration, tgt: ExportTarget, still_means: Any, noise: Any,
                 wording: Any) -> ExportResult:
    """The sensors a target without a magnetometer holds, the magnetometer said to be left
    out (refused when it is all there is)."""
    forms = ", ".join(IMU_FORMATS)
    why = f"{tgt.title} has no magnetometer" + (
        " (its imu.yaml describes the accelerometer and the gyroscope)"
        if tgt.name == "kalibr" else "")
    if imu.accelerometer is None:
        raise InputError(f"{why}: export the magnetometer as one of {forms}")
    res = export(imu.accelerometer, tgt.name, noise=noise, still_means=still_means,
                 gyro=imu.gyroscope, wording=wording)  # a gyroscope it cannot hold: said
    if imu.magnetometer is None:
        return res
    note = Notice(f"{why}: the magnetometer's calibration is not written; export it as one "
                  f"of {forms}", kind="ignored", fix="export the magnetometer elsewhere")
    text = res.text
    if tgt.comments in ("before", "after"):
        text = _assemble(tgt.comments, [f"WARNING: {note}"], "") + text \
            if tgt.comments == "before" else text + _assemble("after", [f"WARNING: {note}"], "")
    return ExportResult(text, res.format, res.lossy, res.loss_mg, (*res.warnings, note))


def parse_imu(text: str, fmt: str, *, instance: int = 0) -> ImuCalibration:
    """Read a whole-IMU export (`export_imu`, one of `IMU_FORMATS`) back: the sensors the
    file holds (a firmware's gyroscope as its offsets alone, its compass symmetric).

    Raises
    ------
    InputError
        When the text holds no calibration of that format and instance.
    """
    fmt = _check_format(fmt)
    tgt = target(fmt)
    if tgt.parse_imu is None:
        raise InputError(f"the {tgt.title} format holds no whole IMU; one of "
                         f"{', '.join(IMU_FORMATS)} does")
    if not isinstance(text, str):
        raise InputError(f"`text` must be a str, got {type(text).__name__}")
    if fmt in ("ardupilot", "px4"):
        from .imu_params import check_instance

        instance = check_instance(instance, fmt)
    return tgt.parse_imu(text, instance)


def _check_gyro(gyro: Any) -> GyroCalibration | None:
    if gyro is None:
        return None
    from ..gyro.model import GyroCalibration

    if not isinstance(gyro, GyroCalibration):
        raise InputError(f"`gyro` must be a GyroCalibration, got {type(gyro).__name__}")
    return gyro


def _check_temperatures(temps: Any, means: np.ndarray | None) -> np.ndarray | None:
    """Still-period temperatures as floats (None -> NaN), one per still-period mean."""
    if temps is None:
        return None
    try:
        t = np.array([math.nan if x is None else x for x in np.ravel(temps)], dtype=float)
    except (TypeError, ValueError):
        raise InputError("`still_temperature` must hold numbers (degC) or None") from None
    if np.ndim(temps) != 1 or means is None or len(t) != len(means):
        raise InputError("`still_temperature` must be a (k,) array, one temperature per "
                         "row of `still_means`")
    return t


def _cross_term_loss(cal: Calibration, tgt: ExportTarget, draft: _Draft,
                     means: np.ndarray | None) -> float:
    """The RMS norm error (mg) of a per-axis draft; its warning goes first in the draft."""
    approx = tgt.parse(_assemble(tgt.comments, draft.notes, draft.body))
    points, where = _evaluation_points(cal, means)
    loss_mg, worst_mg, angle = _norm_loss(cal, approx, points)
    if not all(map(math.isfinite, (loss_mg, worst_mg, angle))):
        raise InputError(
            f"the loss of the {tgt.title} export cannot be measured: the calibrated still "
            "means overflow; `still_means` must be raw readings of the calibrated sensor")
    draft.warnings.insert(0, Notice(
        f"{tgt.title} holds one offset and one scale per axis: the cross-axis terms of "
        f"the matrix are dropped; norm error {loss_mg:.3g} mg RMS, {worst_mg:.3g} mg max, "
        f"direction error up to {angle:.3g} deg over {where}", kind="cross_terms_dropped",
        fix="use a format that holds the whole matrix (c, imu_tk, json) if the loss matters"))
    return loss_mg


def parse(text: str, fmt: str) -> Calibration:
    """Read an export of format `fmt` back into a `Calibration`.

    Units, raw units, model and gravity come from the ``accelcal-meta`` comment when it is
    there; without it the target's native units are assumed (m/s^2 for ArduPilot, PX4 and
    kalibr's convention; "unknown" for C and imu_tk). ArduPilot and PX4 files may be whole
    parameter dumps: only the six accelerometer parameters are read.

    Raises
    ------
    InputError
        When the text is not a valid file of that format.
    """
    fmt = _check_format(fmt)
    if not isinstance(text, str):
        raise InputError(f"`text` must be a str, got {type(text).__name__}")
    return target(fmt).parse(text)


def parse_gyro(text: str, fmt: str) -> GyroCalibration:
    """Read a gyroscope export of format `fmt` (one of `GYRO_FORMATS`) back.

    JSON may be the ``gyroscope`` section or a whole calibration file holding one; units
    come from the ``accelcal-gyro-meta`` comment of the text formats (rad/s and "unknown"
    raw units without it).

    Raises
    ------
    InputError
        When the text holds no gyroscope calibration of that format.
    """
    fmt = _check_format(fmt)
    tgt = target(fmt)
    if tgt.parse_gyro is None:
        raise InputError(f"the {tgt.title} format has no gyroscope form; one of "
                         f"{', '.join(GYRO_FORMATS)} has")
    if not isinstance(text, str):
        raise InputError(f"`text` must be a str, got {type(text).__name__}")
    return tgt.parse_gyro(text)


def _check_format(fmt: Any) -> str:
    """`fmt` in lower case, one of the targets' names (each refuses what it cannot hold)."""
    if not isinstance(fmt, str) or fmt.lower() not in _ALL_FORMATS:
        raise InputError(f"`fmt` must be one of {', '.join(_ALL_FORMATS)}; got {fmt!r}")
    return fmt.lower()


def _check_means(still_means: Any, name: str = "still_means") -> np.ndarray:
    if isinstance(still_means, np.ndarray) and still_means.dtype.kind in "iuf":
        still_means = still_means.astype(np.float64, copy=False)
    return _as_array(still_means, name, (None, 3))


def still_means(doc: Any) -> np.ndarray | None:
    """The still-period means of a calibration file's JSON object, or None.

    `calibrate` writes them as ``still.mean`` ((k, 3), raw units); `export` measures the
    loss of a per-axis format on them. A file without a ``still`` block (a calibration
    brought from firmware) gives None; a ``still`` block without a valid ``mean`` is
    refused.

    Parameters
    ----------
    doc : dict
        The file's JSON object (`accelcal.model.calibration_document`).

    Returns
    -------
    (k, 3) float64 array, raw units, or None

    Examples
    --------
    >>> still_means({"matrix": [], "still": {"mean": [[0.0, 0.0, 1.0]]}})
    array([[0., 0., 1.]])
    >>> still_means({"matrix": []}) is None
    True
    """
    if not isinstance(doc, dict) or doc.get("still") is None:
        return None
    still = doc["still"]
    if not isinstance(still, dict) or "mean" not in still:
        raise InputError(
            "`still.mean` is missing: the `still` block must hold the (k, 3) still-period "
            "means in raw units (as `accelcal calibrate` writes them); fix or remove the block")
    return _check_means(still["mean"], "still.mean")


def still_temperatures(doc: Any) -> np.ndarray | None:
    """The still periods' temperatures of a calibration file's JSON object, or None.

    `calibrate` writes them as ``still.temperature`` ((k,), degC, null where unknown);
    None when the file has none or none is known.

    Examples
    --------
    >>> still_temperatures({"still": {"mean": [[0, 0, 1]] * 2, "temperature": [21.5, None]}})
    array([21.5,  nan])
    >>> still_temperatures({"still": {"mean": [[0, 0, 1]], "temperature": [None]}}) is None
    True
    """
    if not isinstance(doc, dict) or not isinstance(doc.get("still"), dict):
        return None
    temps = doc["still"].get("temperature")
    if temps is None or not isinstance(temps, list):
        return None
    if not all(t is None or (isinstance(t, (int, float)) and not isinstance(t, bool))
               for t in temps):
        raise InputError("`still.temperature` must hold numbers (degC) or null, one per "
                         "still period; fix or remove it")
    t = np.array([math.nan if x is None else x for x in temps], dtype=float)
    return t if np.any(np.isfinite(t)) else None


def _evaluation_points(cal: Calibration, means: np.ndarray | None) -> tuple[np.ndarray, str]:
    if means is not None:
        return means, f"the {len(means)} given still-period means"
    n = _SPHERE_POINTS
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i  # Fibonacci sphere
    r = np.sqrt(1.0 - z * z)
    u = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    g = cal.gravity if cal.gravity is not None else gravity_for_units(cal.units)
    plain = Calibration(cal.matrix, cal.offset)
    return plain.invert(g * u), f"{n} orientations spread over the sphere at gravity"


def _norm_loss(
    cal: Calibration, approx: Calibration, raw: np.ndarray
) -> tuple[float, float, float]:
    """RMS and max of ``|f_approx| - |f|`` in mg, and the max angle between them in deg."""
    with np.errstate(over="ignore", invalid="ignore"):  # overflow: non-finite, refused
        f = raw @ cal.matrix.T + cal.offset
        fa = raw @ approx.matrix.T + approx.offset
        mg = 1000.0 * _SI.get(cal.units, STANDARD_GRAVITY) / STANDARD_GRAVITY  # mg per unit
        nf, na = np.linalg.norm(f, axis=1), np.linalg.norm(fa, axis=1)
        d = (na - nf) * mg
        cos = np.einsum("ij,ij->i", f, fa) / np.maximum(nf * na, np.finfo(float).tiny)
        angle = float(np.degrees(np.max(np.arccos(np.clip(cos, -1.0, 1.0)))))
        return float(np.sqrt(np.mean(d * d))), float(np.max(np.abs(d))), angle
