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
``kalibr``     imu.yaml noise fields (m/s^2); the calibration as comments   nothing (kalibr
               [kalibr wiki "IMU Noise Model", "YAML formats"]              applies none)
``imu_tk``     ``out = T K (raw - b)``, `T` unit-diagonal misalignment,     temperature
               `K` diagonal scale, `b` raw units [imu_tk calibration.h]
``json``       accelcal's own file (`Calibration.to_json`)                  nothing
=============  ==========================================================  ================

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
kalibr's imu.yaml holds continuous-time noise: ``accelerometer_noise_density``
(m/s^2/sqrt(Hz), the Allan velocity random walk N) and ``accelerometer_random_walk``
(m/s^3/sqrt(Hz), the rate random walk K); a reading the noise analysis could not determine
is left out, with a warning, never written as 0. It has no calibration fields: kalibr expects
calibrated data, so the calibration is written as comments (read back by `parse`) and a
warning says to apply it before kalibr sees the data.

Every text export carries a machine-readable comment ``accelcal-meta: {...}`` with the
model, units, raw units and gravity, which `parse` uses to restore them.
"""

from __future__ import annotations

import json
import math
import re
import textwrap
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._errors import InputError
from .model import STANDARD_GRAVITY, Calibration, _as_array, _as_float, gravity_for_units

__all__ = ["FORMATS", "ExportResult", "export", "parse", "still_means"]

FORMATS: tuple[str, ...] = ("c", "ardupilot", "px4", "kalibr", "imu_tk", "json")

_META = "accelcal-meta:"
_MAX_AXIS_ANGLE_DEG = 30.0  # refuse per-axis export of calibrations rotated further than this
_SPHERE_POINTS = 256
_NEGLIGIBLE = 1e-9  # relative size of a matrix term that counts as zero
_AP_SCALE_RANGE = (0.8, 1.2)  # AccelCalibrator::accept_result
_SI = {"g": STANDARD_GRAVITY, "m/s^2": 1.0}  # m/s^2 per unit
_KEEP_LINE = re.compile(r"\s*(matrix|offset|temperature|accelcal-meta|[MB] \(double\)):")
_NUMBER = r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?"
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
    warnings : tuple of str
        What the user must know before using the file (also written into its comments).
    """

    text: str
    format: str
    lossy: bool
    loss_mg: float | None
    warnings: tuple[str, ...]


@dataclass
class _Draft:
    """A writer's output before assembly: comment lines, data and warnings."""

    notes: list[str]
    body: str
    warnings: list[str] = field(default_factory=list)
    dropped_cross_terms: bool = False
    dropped_temperature: bool = False


# -- front doors ---------------------------------------------------------------------------
def export(
    cal: Calibration,
    fmt: str,
    *,
    noise: dict[str, Any] | None = None,
    still_means: np.ndarray | None = None,
) -> ExportResult:
    """Write `cal` in the format `fmt` (text only; nothing touches a file).

    Parameters
    ----------
    cal : Calibration
    fmt : {"c", "ardupilot", "px4", "kalibr", "imu_tk", "json"}
    noise : dict, optional
        For ``kalibr``: ``{"noise_density": N, "random_walk": K}`` in the calibration's output
        units per sqrt(Hz) (and per s for `K`), or in ``noise["units"]`` ("g" or "m/s^2")
        when given; `N` and `K` are the Allan readings of `accelcal.noise`. kalibr takes one
        value for all three axes: pass the largest axis' readings. A reading the analysis
        could not determine is None: its field is left out of the file (never 0 or null),
        with a warning that gives ``noise["reasons"][key]`` (why it was not determined)
        when given. Other formats ignore `noise` (with a warning).
    still_means : (k, 3) array, raw units, optional
        Still-period means on which the loss of a per-axis export is measured; without
        them it is measured on 256 orientations spread over the sphere at gravity.

    Returns
    -------
    ExportResult

    Raises
    ------
    InputError
        Unknown format, bad `noise` or `still_means`, or a calibration the format cannot
        hold (raw counts for a firmware, a zero gain for imu_tk, ...).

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
    extra: list[str] = []
    if noise is not None and fmt != "kalibr":
        extra.append("`noise` is written only by the kalibr format; ignored")
    if fmt == "json":
        return ExportResult(cal.to_json(), fmt, False, None, tuple(extra))
    if fmt == "kalibr":
        draft = _write_kalibr(cal, _check_noise(noise, cal.units))
    else:
        draft = _WRITERS[fmt](cal)
    loss_mg = _cross_term_loss(cal, fmt, draft, means) if draft.dropped_cross_terms else None
    warnings = [*draft.warnings, *extra]
    text = _assemble(fmt, [*draft.notes, *(f"WARNING: {w}" for w in warnings)], draft.body)
    lossy = draft.dropped_cross_terms or draft.dropped_temperature
    return ExportResult(text, fmt, lossy, loss_mg, tuple(warnings))


def _cross_term_loss(cal: Calibration, fmt: str, draft: _Draft, means: np.ndarray | None
                     ) -> float:
    """The RMS norm error (mg) of a per-axis draft; its warning goes first in the draft."""
    approx = parse(_assemble(fmt, draft.notes, draft.body), fmt)
    points, where = _evaluation_points(cal, means)
    loss_mg, worst_mg, angle = _norm_loss(cal, approx, points)
    if not all(map(math.isfinite, (loss_mg, worst_mg, angle))):
        raise InputError(
            f"the loss of the {_name(fmt)} export cannot be measured: the calibrated still "
            "means overflow; `still_means` must be raw readings of the calibrated sensor")
    draft.warnings.insert(
        0,
        f"{_name(fmt)} holds one offset and one scale per axis: the cross-axis terms of "
        f"the matrix are dropped; norm error {loss_mg:.3g} mg RMS, {worst_mg:.3g} mg max, "
        f"direction error up to {angle:.3g} deg over {where}",
    )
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
    if fmt == "json":
        return Calibration.from_json(text)
    return _PARSERS[fmt](text, _read_meta(text))


# -- validation ----------------------------------------------------------------------------
def _check_format(fmt: Any) -> str:
    if not isinstance(fmt, str) or fmt.lower() not in FORMATS:
        raise InputError(f"`fmt` must be one of {', '.join(FORMATS)}; got {fmt!r}")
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


_NOISE_FIELDS = {"noise_density": "accelerometer_noise_density",
                 "random_walk": "accelerometer_random_walk"}


def _check_noise(
    noise: dict[str, Any] | None, cal_units: str
) -> tuple[dict[str, float | None], dict[str, str]] | None:
    """Noise density and random walk in m/s^2 units (None: not determined), and reasons."""
    if noise is None:
        return None
    if not isinstance(noise, dict):
        raise InputError("`noise` must be a dict with `noise_density` and `random_walk`")
    unknown = sorted(set(noise) - {*_NOISE_FIELDS, "units", "reasons"})
    if unknown:
        raise InputError(f"`noise` has unknown keys {unknown}: use noise_density, random_walk, "
                         "units, reasons")
    units = noise.get("units", cal_units)
    if units not in ("g", "m/s^2"):
        raise InputError(
            f"noise units are {units!r}: give noise['units'] as 'g' or 'm/s^2' (kalibr needs m/s^2)"
        )
    values: dict[str, float | None] = {}
    for key in _NOISE_FIELDS:
        if key not in noise:
            raise InputError(f"`noise` lacks {key!r}: run `accelcal noise` to get it "
                             "(None when it could not be determined)")
        if noise[key] is None:
            values[key] = None
            continue
        x = _as_float(noise[key], f"noise[{key!r}]", "a finite number >= 0, or None")
        if x < 0:
            raise InputError(f"`noise[{key!r}]` must be a finite number >= 0, or None, got {x}")
        values[key] = x * _SI[units]
    reasons = noise.get("reasons") or {}
    if not isinstance(reasons, dict) or not all(
            k in _NOISE_FIELDS and isinstance(v, str) for k, v in reasons.items()):
        raise InputError("`noise['reasons']` must map noise_density or random_walk to a text "
                         "saying why it was not determined")
    return values, reasons


# -- formatting helpers --------------------------------------------------------------------
def _name(fmt: str) -> str:
    return {
        "c": "C",
        "ardupilot": "ArduPilot",
        "px4": "PX4",
        "kalibr": "kalibr",
        "imu_tk": "imu_tk",
    }[fmt]


def _f32(x: float) -> np.float32:
    with np.errstate(over="ignore"):
        v = np.float32(x)
    if not np.isfinite(v):
        raise InputError(f"{x!r} does not fit a float32: this calibration cannot be exported")
    return v


def _c_float(x: float) -> str:
    """A C float literal holding exactly float32(x) (%.9g round-trips every float32)."""
    s = f"{float(_f32(x)):.9g}"
    if not any(ch in s for ch in ".e"):
        s += ".0"
    return s + "f"


def _param_float(x: float) -> str:
    """Positional float32 digits with a decimal point (mavros reads 'x' without '.' as int)."""
    return np.format_float_positional(_f32(x), unique=True, trim="0")


def _meta_line(cal: Calibration, *, model: str | None = None) -> str:
    d = {
        "model": model or cal.model,
        "units": cal.units,
        "raw_units": cal.raw_units,
        "gravity": cal.gravity,
    }
    return f"{_META} {json.dumps(d, allow_nan=False)}"


def _read_meta(text: str) -> dict[str, Any]:
    m = re.search(r"accelcal-meta:\s*(\{.*\})", text)
    if m is None:
        return {}
    try:
        d = json.loads(m.group(1))
    except json.JSONDecodeError:
        raise InputError(
            "the `accelcal-meta` comment is not valid JSON: fix or remove it"
        ) from None
    if not isinstance(d, dict):
        raise InputError("the `accelcal-meta` comment must hold a JSON object")
    return {k: d[k] for k in ("model", "units", "raw_units", "gravity") if k in d}


def _units_text(cal: Calibration) -> str:
    g = "unknown" if cal.gravity is None else f"{cal.gravity!r} {cal.units}"
    return f"units: raw in {cal.raw_units}, output in {cal.units} (gravity {g})"


def _temperature_dropped(cal: Calibration, target: str) -> str:
    assert cal.temperature is not None
    return (
        f"temperature terms dropped ({target} cannot hold accelcal's linear drift): the "
        f"values are correct at T0 = {cal.temperature.t0:g} degC only"
    )


def _wrap(notes: list[str]) -> list[str]:
    """Wrap comment lines at 92 characters, except those a parser reads back."""
    out: list[str] = []
    for note in notes:
        if _KEEP_LINE.match(note):
            out.append(note)
        else:
            out += textwrap.wrap(
                note, 92, subsequent_indent="  ", break_long_words=False, break_on_hyphens=False
            ) or [""]
    return out


def _assemble(fmt: str, notes: list[str], body: str) -> str:
    notes = _wrap(notes)
    if fmt == "c":
        lines = "".join(f" * {n.replace('*/', '* /')}".rstrip() + "\n" for n in notes)
        return "/*\n" + lines + " */\n" + body
    comments = "".join(f"# {n}".rstrip() + "\n" for n in notes)
    return body + "\n" + comments if fmt == "imu_tk" else comments + body


# -- C header ------------------------------------------------------------------------------
def _write_c(cal: Calibration) -> _Draft:
    m, b = cal.matrix, cal.offset
    notes = [
        "accelcal calibration as a C header (generated by accelcal; do not edit by hand).",
        "convention: out = M * raw + B, i.e. out[i] = sum_j M[i][j] * raw[j] + B[i]",
        "  (offset B added AFTER the matrix, in output units; M row-major).",
        _units_text(cal),
        f"model: {cal.model}",
        "float literals: %.9g of the float32 value, so each parses back to exactly that float.",
        f"M (double) = {json.dumps(m.tolist())}",
        f"B (double) = {json.dumps(b.tolist())}",
    ]
    rows = ",\n".join("    {" + ", ".join(_c_float(x) for x in row) + "}" for row in m)
    lines = [
        "#ifndef ACCELCAL_CALIBRATION_H",
        "#define ACCELCAL_CALIBRATION_H",
        "",
        "/* M: output units per raw unit */",
        "static const float ACCELCAL_MATRIX[3][3] = {\n" + rows + "\n};",
        "/* B: output units */",
        "static const float ACCELCAL_OFFSET[3] = {" + ", ".join(map(_c_float, b)) + "};",
    ]
    temp = cal.temperature
    if temp is not None:
        notes.append(
            "temperature: out = diag(1 + GAIN_TC dT) M raw + B + OFFSET_TC dT, "
            "dT = T - T0 (degC); accelcal_apply_temp applies it, accelcal_apply is at T0"
        )
        lines += [
            "/* temperature terms: reference temperature (degC), offset drift (output units"
            " per degC), relative gain drift (1/degC) */",
            f"static const float ACCELCAL_T0 = {_c_float(temp.t0)};",
            "static const float ACCELCAL_OFFSET_TC[3] = {"
            + ", ".join(map(_c_float, temp.offset_tc))
            + "};",
            "static const float ACCELCAL_GAIN_TC[3] = {"
            + ", ".join(map(_c_float, temp.gain_tc))
            + "};",
        ]
    notes.append(_meta_line(cal))
    body_fn = (
        "",
        "/* Calibrate one sample: out = M * raw + B (raw and out may be the same array). */",
        "static inline void accelcal_apply(const float raw[3], float out[3])",
        "{",
        "    const float x = raw[0], y = raw[1], z = raw[2];",
        "    int i;",
        "    for (i = 0; i < 3; ++i) {",
        "        out[i] = ACCELCAL_MATRIX[i][0] * x + ACCELCAL_MATRIX[i][1] * y",
        "                 + ACCELCAL_MATRIX[i][2] * z + ACCELCAL_OFFSET[i];",
        "    }",
        "}",
    )
    lines += body_fn
    if temp is not None:
        lines += [
            "",
            "/* Calibrate one sample at temperature temp_c (degC). */",
            "static inline void accelcal_apply_temp(const float raw[3], float temp_c,"
            " float out[3])",
            "{",
            "    const float x = raw[0], y = raw[1], z = raw[2];",
            "    const float dt = temp_c - ACCELCAL_T0;",
            "    int i;",
            "    for (i = 0; i < 3; ++i) {",
            "        out[i] = (ACCELCAL_MATRIX[i][0] * x + ACCELCAL_MATRIX[i][1] * y",
            "                  + ACCELCAL_MATRIX[i][2] * z) * (1.0f + dt * ACCELCAL_GAIN_TC[i])",
            "                 + ACCELCAL_OFFSET[i] + dt * ACCELCAL_OFFSET_TC[i];",
            "    }",
            "}",
        ]
    lines += ["", "#endif /* ACCELCAL_CALIBRATION_H */", ""]
    return _Draft(notes, "\n".join(lines))


def _c_numbers(code: str, pattern: str, n: int, what: str) -> list[float]:
    m = re.search(pattern, code, re.S)
    if m is None:
        raise InputError(f"the C header has no {what}: is it an accelcal export?")
    # float literals (suffix f) are float32 in C: round them the way the compiler does
    numbers = [float(np.float32(x)) for x in re.findall(_NUMBER, m.group(1))]
    if len(numbers) != n:
        raise InputError(f"the C header's {what} holds {len(numbers)} numbers, expected {n}")
    return numbers


def _parse_c(text: str, meta: dict[str, Any]) -> Calibration:
    code = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    code = re.sub(r"//[^\n]*", " ", code)
    matrix = _c_numbers(
        code, r"ACCELCAL_MATRIX\s*\[3\]\s*\[3\]\s*=\s*\{(.*?)\}\s*;", 9, "ACCELCAL_MATRIX[3][3]"
    )
    offset = _c_numbers(
        code, r"ACCELCAL_OFFSET\s*\[3\]\s*=\s*\{(.*?)\}\s*;", 3, "ACCELCAL_OFFSET[3]"
    )
    temperature = None
    if re.search(r"\bACCELCAL_T0\b", code):
        t0 = _c_numbers(code, r"ACCELCAL_T0\s*=\s*([^;]*);", 1, "ACCELCAL_T0")[0]
        otc = _c_numbers(
            code, r"ACCELCAL_OFFSET_TC\s*\[3\]\s*=\s*\{(.*?)\}\s*;", 3, "ACCELCAL_OFFSET_TC[3]"
        )
        gtc = _c_numbers(
            code, r"ACCELCAL_GAIN_TC\s*\[3\]\s*=\s*\{(.*?)\}\s*;", 3, "ACCELCAL_GAIN_TC[3]"
        )
        temperature = {"t0": t0, "offset_tc": otc, "gain_tc": gtc}
    return _build(meta, np.reshape(matrix, (3, 3)), offset, temperature)


def _build(
    meta: dict[str, Any],
    matrix: Any,
    offset: Any,
    temperature: dict[str, Any] | None = None,
    **defaults: Any,
) -> Calibration:
    d = {**defaults, **meta}
    d.update(
        matrix=np.asarray(matrix, dtype=float).tolist(),
        offset=np.asarray(offset, dtype=float).tolist(),
        temperature=temperature,
    )
    return Calibration.from_dict(d)


# -- ArduPilot and PX4 ---------------------------------------------------------------------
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
        hint = "recalibrate with --units g or --units m/s^2"
    raise InputError(
        f"{_name(fmt)} export needs {what} g or m/s^2 (the firmware corrects readings in "
        f"m/s^2), got {units!r}: {hint}"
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
            f"mounting rotation); {_name(fmt)}'s per-axis scale cannot hold it: export "
            "cal.canonical() or refit with --model triangular"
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
        f"accelcal accelerometer calibration for {_name(fmt)}.",
        f"convention: corrected = (raw - {offs}) * {scal} per axis (offset BEFORE the "
        f"scale), raw and corrected in m/s^2 ({source}).",
        f"assumption: raw is the vector {_name(fmt)} corrects (driver output in m/s^2, "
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
        draft.warnings.append(_temperature_dropped(cal, _name(fmt)))
    if fmt != "ardupilot":
        return draft, offset, scale
    if np.any(np.abs(offset) > STANDARD_GRAVITY):
        draft.warnings.append(
            "an offset exceeds 1 g; ArduPilot's own calibration rejects that "
            "(AccelCalibrator::accept_result): check the raw units"
        )
    lo, hi = _AP_SCALE_RANGE
    if np.any((scale < lo) | (scale > hi)):
        draft.warnings.append(
            f"a scale lies outside {lo}..{hi}, which ArduPilot's own calibration rejects "
            "(AccelCalibrator::accept_result): check the raw units"
        )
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
    draft.warnings.append(
        "PX4 applies CAL_ACC0_* only to the accelerometer whose device id is CAL_ACC0_ID: "
        "set it (or load these values over an existing calibration of that sensor)"
    )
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
            raise InputError(f"{_name(fmt)} parameter file line {number} is not {layout}: {line!r}")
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
        raise InputError(f"{_name(fmt)} parameter file lacks {', '.join(missing)}")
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


# -- kalibr --------------------------------------------------------------------------------
def _write_kalibr(
    cal: Calibration, noise: tuple[dict[str, float | None], dict[str, str]] | None
) -> _Draft:
    temp = None if cal.temperature is None else cal.temperature.to_dict()
    notes = [
        "accelcal export: kalibr imu.yaml, accelerometer fields (kalibr wiki: YAML formats,",
        "  IMU Noise Model). Continuous-time noise: accelerometer_noise_density in",
        "  m/s^2/sqrt(Hz) (Allan N), accelerometer_random_walk in m/s^3/sqrt(Hz) (Allan K).",
        "Add gyroscope_noise_density, gyroscope_random_walk, rostopic and update_rate.",
        "kalibr's imu.yaml has no calibration fields; accelcal's is kept here as comments:",
        "  convention: f = matrix @ raw + offset (offset AFTER the matrix, in output units)",
        "  " + _units_text(cal) + f"; model {cal.model}",
        "  matrix: " + json.dumps(cal.matrix.tolist(), allow_nan=False),
        "  offset: " + json.dumps(cal.offset.tolist(), allow_nan=False),
        "  temperature: " + json.dumps(temp, allow_nan=False),
        _meta_line(cal),
    ]
    warnings = [
        "kalibr applies no accelerometer calibration from imu.yaml: calibrate the data "
        "(accelcal apply) before kalibr sees them"
    ]
    if noise is None:  # kalibr parses neither 0 nor null: the fields are left out
        warnings.append(
            "accelerometer_noise_density and accelerometer_random_walk left out (no noise "
            "given): run `accelcal noise --json` on a long still recording and export again "
            "with --noise (kalibr needs both fields)"
        )
        notes.append("accelerometer_noise_density, accelerometer_random_walk: not known; "
                     "run `accelcal noise`")
        return _Draft(notes, "", warnings)
    values, reasons = noise
    units = {"noise_density": "m/s^2/sqrt(Hz)", "random_walk": "m/s^3/sqrt(Hz)"}
    body = ""
    for key, field_name in _NOISE_FIELDS.items():
        x = values[key]
        if x is not None:
            body += f"{field_name}: {x!r}  # {units[key]}\n"
            continue
        why = reasons.get(key, "the recording is too short or its Allan curve has no such slope")
        warnings.append(
            f"{field_name} left out: the noise analysis could not determine it ({why}); "
            "record a longer still recording, run `accelcal noise` and export again "
            "(kalibr needs the field)")
    return _Draft(notes, body, warnings)


def _parse_kalibr(text: str, meta: dict[str, Any]) -> Calibration:
    found = {}
    for key in ("matrix", "offset", "temperature"):
        m = re.search(rf"^#\s*{key}:\s*(.+)$", text, re.M)
        if m is None:
            if key == "temperature":
                found[key] = None
                continue
            raise InputError(
                f"this imu.yaml has no accelcal `{key}` comment (kalibr's imu.yaml holds no "
                "calibration): read the accelcal JSON file instead"
            )
        try:
            found[key] = json.loads(m.group(1))
        except json.JSONDecodeError:
            raise InputError(f"the `{key}` comment of this imu.yaml is not valid JSON") from None
    return _build(meta, found["matrix"], found["offset"], found["temperature"], units="m/s^2")


# -- imu_tk --------------------------------------------------------------------------------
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
        draft.warnings.append(
            "M is not upper-triangular: imu_tk's accelerometer fit keeps T's lower triangle "
            "at zero (body frame = sensor frame); this T is full, which load() reads as is; "
            "export cal.canonical() for imu_tk's own gauge"
        )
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


# -- loss ----------------------------------------------------------------------------------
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


_WRITERS = {
    "c": _write_c,
    "ardupilot": _write_ardupilot,
    "px4": _write_px4,
    "imu_tk": _write_imu_tk,
}
_PARSERS = {
    "c": _parse_c,
    "ardupilot": _parse_ardupilot,
    "px4": _parse_px4,
    "kalibr": _parse_kalibr,
    "imu_tk": _parse_imu_tk,
}
