"""kalibr's imu.yaml: the accelerometer noise fields (continuous time, m/s^2 units), the
calibration kept as comments; and the noise block of a noise report (`kalibr_noise_yaml`)."""

from __future__ import annotations

import json
import math
import re
from typing import TYPE_CHECKING, Any

from .._errors import InputError, InsufficientDataError, Notice
from .._format import raw_name
from ..model import Calibration, _as_float
from ._common import _SI, _build, _Draft, _gyro_meta_line, _meta_line, _units_text

if TYPE_CHECKING:
    from ..gyro.model import GyroCalibration

_NOISE_FIELDS = {"noise_density": "accelerometer_noise_density",
                 "random_walk": "accelerometer_random_walk"}
_GYRO_FIELDS = {"noise_density": "gyroscope_noise_density",
                "random_walk": "gyroscope_random_walk"}
_RAD = {"rad/s": 1.0, "deg/s": math.pi / 180.0}  # rad/s per unit


def _check_noise(
    noise: dict[str, Any] | None, cal_units: str
) -> tuple[dict[str, float | None], dict[str, str]] | None:
    """Noise density and random walk in m/s^2 units (None: not determined), and reasons."""
    if noise is None:
        return None
    if not isinstance(noise, dict):
        raise InputError("`noise` must be a dict with `noise_density` and `random_walk`")
    unknown = sorted(set(noise) - {*_NOISE_FIELDS, "units", "reasons", "gyroscope"})
    if unknown:
        raise InputError(f"`noise` has unknown keys {unknown}: use noise_density, random_walk, "
                         "units, reasons, gyroscope")
    units = noise.get("units", cal_units)
    if units not in ("g", "m/s^2"):
        raise InputError(
            f"noise units are {units!r}: give noise['units'] as 'g' or 'm/s^2' (kalibr needs m/s^2)"
        )
    return _readings(noise, "noise", _SI[units])


def _check_gyro_noise(noise: dict[str, Any] | None
                      ) -> tuple[dict[str, float | None], dict[str, str]] | None:
    """The gyroscope part of `noise` in rad/s units (None: not given), and reasons."""
    g = None if noise is None else noise.get("gyroscope")
    if g is None:
        return None
    if not isinstance(g, dict):
        raise InputError("`noise['gyroscope']` must be a dict with `noise_density`, "
                         "`random_walk` and `units` ('rad/s' or 'deg/s')")
    unknown = sorted(set(g) - {*_NOISE_FIELDS, "units", "reasons"})
    if unknown:
        raise InputError(f"`noise['gyroscope']` has unknown keys {unknown}: use "
                         "noise_density, random_walk, units, reasons")
    units = g.get("units")
    if units not in _RAD:
        raise InputError(f"gyroscope noise units are {units!r}: give noise['gyroscope']"
                         "['units'] as 'rad/s' or 'deg/s' (kalibr needs rad/s)")
    return _readings(g, "noise['gyroscope']", _RAD[units])


def _readings(noise: dict[str, Any], name: str, si: float
              ) -> tuple[dict[str, float | None], dict[str, str]]:
    """The two readings of `noise` times `si` (None where not determined), and reasons."""
    values: dict[str, float | None] = {}
    for key in _NOISE_FIELDS:
        if key not in noise:
            raise InputError(f"`{name}` lacks {key!r}: run `accelcal noise` to get it "
                             "(None when it could not be determined)")
        if noise[key] is None:
            values[key] = None
            continue
        x = _as_float(noise[key], f"{name}[{key!r}]", "a finite number >= 0, or None")
        if x < 0:
            raise InputError(f"`{name}[{key!r}]` must be a finite number >= 0, or None, got {x}")
        values[key] = x * si
    reasons = noise.get("reasons") or {}
    if not isinstance(reasons, dict) or not all(
            k in _NOISE_FIELDS and isinstance(v, str) for k, v in reasons.items()):
        raise InputError(f"`{name}['reasons']` must map noise_density or random_walk to a "
                         "text saying why it was not determined")
    return values, reasons


_UNITS = {"noise_density": "m/s^2/sqrt(Hz)", "random_walk": "m/s^3/sqrt(Hz)"}
_GYRO_UNITS = {"noise_density": "rad/s/sqrt(Hz)", "random_walk": "rad/s^2/sqrt(Hz)"}
_DOC = """\
# accelerometer noise from `accelcal noise` (IEEE Std 952 readings of the Allan deviation):
#   accelerometer_noise_density: white noise N, m/s^2/sqrt(Hz) (the -1/2 line at tau = 1 s);
#     the per-sample sigma at rate fs is N * sqrt(fs)
#   accelerometer_random_walk:   bias random walk K, m/s^3/sqrt(Hz) (the +1/2 line at 3 s)
# worst axis of x, y, z; kalibr takes one value for all three
"""
_GYRO_DOC = """\
# gyroscope noise from `accelcal noise`, the same readings of the rates' Allan deviation:
#   gyroscope_noise_density: angle random walk N, rad/s/sqrt(Hz)
#   gyroscope_random_walk:   rate random walk K, rad/s^2/sqrt(Hz)
"""
_Noise = tuple[dict[str, float | None], dict[str, str]]


def _noise_lines(values: dict[str, float | None], note: str = "", *, gyro: bool = False
                 ) -> tuple[str, list[str]]:
    """The imu.yaml lines of the readings known (m/s^2 or rad/s units), and the keys left
    out (kalibr parses neither 0 nor null: an unknown field is not written)."""
    fields, units = (_GYRO_FIELDS, _GYRO_UNITS) if gyro else (_NOISE_FIELDS, _UNITS)
    body, missing = "", []
    for key, field_name in fields.items():
        x = values[key]
        if x is None:
            missing.append(key)
        else:
            body += f"{field_name}: {_yaml_float(x)}  # {units[key]}{note}\n"
    return body, missing


def _yaml_float(x: float) -> str:
    """`x` as YAML 1.1 reads a float (PyYAML, as kalibr uses, reads 2e-05 as a string: its
    float needs a point in the mantissa)."""
    s = repr(float(x))
    mantissa, e, exponent = s.partition("e")
    return s if not e or "." in mantissa else f"{mantissa}.0e{exponent}"


def _missing_notices(noise: _Noise, *, gyro: bool = False) -> tuple[str, list[Notice]]:
    """The lines of the readings known and a warning for each one left out."""
    values, reasons = noise
    body, missing = _noise_lines(values, gyro=gyro)
    fields = _GYRO_FIELDS if gyro else _NOISE_FIELDS
    warnings = []
    for key in missing:
        why = reasons.get(key, "the recording is too short or its Allan curve has no such slope")
        warnings.append(Notice(
            f"{fields[key]} left out: the noise analysis could not determine it "
            f"({why}); record a longer still recording, run `accelcal noise` and export "
            "again (kalibr needs the field)", kind="noise_missing",
            fix="record a longer still recording"))
    return body, warnings


def _gyro_notes(gyro: GyroCalibration) -> list[str]:
    """The gyroscope's calibration as comments (read back by `_parse_kalibr_gyro`)."""
    g = None if gyro.g_sensitivity is None else gyro.g_sensitivity.tolist()
    return [
        "kalibr applies no gyroscope calibration either; accelcal's is kept here:",
        "  convention: w = gyro_matrix @ raw + gyro_offset [+ gyro_g_sensitivity @ f] "
        "(offset AFTER the matrix, output units; f the calibrated specific force in g)",
        f"  units: raw in {gyro.raw_units}, output in {gyro.units}",
        "  gyro_matrix: " + json.dumps(gyro.matrix.tolist(), allow_nan=False),
        "  gyro_offset: " + json.dumps(gyro.offset.tolist(), allow_nan=False),
        "  gyro_g_sensitivity: " + json.dumps(g, allow_nan=False),
        _gyro_meta_line(gyro),
    ]


def _gyro_noise_draft(draft: _Draft, gnoise: _Noise | None, gyro: GyroCalibration | None,
                      noise_given: bool) -> None:
    """Add the gyroscope's noise fields (or say why not) and calibration comments."""
    if gyro is not None:
        draft.notes += _gyro_notes(gyro)
        draft.warnings.append(Notice(
            "kalibr applies no gyroscope calibration from imu.yaml: calibrate the rates "
            "before kalibr sees them", kind="calibration_not_applied",
            fix="calibrate the rates before kalibr reads them"))
    if gnoise is not None:
        body, warnings = _missing_notices(gnoise, gyro=True)
        draft.body += body
        draft.warnings += warnings
    elif gyro is not None or not noise_given:
        why = ("the noise given has no gyroscope part" if noise_given else "no noise given")
        draft.warnings.append(Notice(
            f"gyroscope_noise_density and gyroscope_random_walk left out ({why}): run "
            "`accelcal noise --json` on a long still recording of the IMU and export again "
            "with noise=... (kalibr needs both fields)", kind="noise_missing",
            fix="export again with the noise of a long still recording of the IMU"))
    else:
        draft.notes.append("Add gyroscope_noise_density and gyroscope_random_walk.")


def _write_kalibr(cal: Calibration, noise: _Noise | None, gnoise: _Noise | None = None,
                  gyro: GyroCalibration | None = None) -> _Draft:
    temp = None if cal.temperature is None else cal.temperature.to_dict()
    notes = [
        "accelcal export: kalibr imu.yaml, accelerometer and gyroscope fields (kalibr wiki:",
        "  YAML formats, IMU Noise Model). Continuous-time noise: accelerometer_noise_density",
        "  in m/s^2/sqrt(Hz) (Allan N), accelerometer_random_walk in m/s^3/sqrt(Hz) (Allan K),",
        "  gyroscope_noise_density in rad/s/sqrt(Hz), gyroscope_random_walk in rad/s^2/sqrt(Hz).",
        "Add rostopic and update_rate.",
        "kalibr's imu.yaml has no calibration fields; accelcal's is kept here as comments:",
        "  convention: f = matrix @ raw + offset (offset AFTER the matrix, in output units)",
        "  " + _units_text(cal) + f"; model {cal.model}",
        "  matrix: " + json.dumps(cal.matrix.tolist(), allow_nan=False),
        "  offset: " + json.dumps(cal.offset.tolist(), allow_nan=False),
        "  temperature: " + json.dumps(temp, allow_nan=False),
        _meta_line(cal),
    ]
    warnings = [Notice(
        "kalibr applies no accelerometer calibration from imu.yaml: calibrate the data "
        "(accelcal apply) before kalibr sees them", kind="calibration_not_applied",
        fix="calibrate the data before kalibr reads them")]
    draft = _Draft(notes, "", warnings)
    if noise is None:  # kalibr parses neither 0 nor null: the fields are left out
        warnings.append(Notice(
            "accelerometer_noise_density and accelerometer_random_walk left out (no noise "
            "given): run `accelcal noise --json` on a long still recording and export again "
            "with noise=... (kalibr needs both fields)", kind="noise_missing",
            fix="export again with the noise of a long still recording"))
        notes.append("accelerometer_noise_density, accelerometer_random_walk: not known; "
                     "run `accelcal noise`")
    else:
        draft.body, missing = _missing_notices(noise)
        warnings += missing
    if gyro is not None or gnoise is not None:
        _gyro_noise_draft(draft, gnoise, gyro, noise is not None)
    else:
        notes.append("Add gyroscope_noise_density and gyroscope_random_walk.")
    return draft


def _write_kalibr_gyro(gyro: GyroCalibration, gnoise: _Noise | None, noise_given: bool
                       ) -> _Draft:
    """imu.yaml's gyroscope fields, the gyroscope's calibration as comments."""
    notes = [
        "accelcal export: kalibr imu.yaml, gyroscope fields (kalibr wiki: YAML formats, IMU",
        "  Noise Model). Continuous-time noise: gyroscope_noise_density in rad/s/sqrt(Hz)",
        "  (Allan N), gyroscope_random_walk in rad/s^2/sqrt(Hz) (Allan K).",
        "Add accelerometer_noise_density, accelerometer_random_walk, rostopic, update_rate.",
    ]
    draft = _Draft(notes, "")
    _gyro_noise_draft(draft, gnoise, gyro, noise_given)
    return draft


def kalibr_noise(report: dict[str, Any]) -> dict[str, Any]:
    """The kalibr noise of a noise report: per reading its worst axis, and why not where
    no axis determined it.

    Parameters
    ----------
    report : dict
        The JSON object of a noise analysis (``NoiseReport.to_dict()``, what
        ``accelcal noise --json`` prints): ``units`` and per axis the readings; optionally
        a ``gyroscope`` object of the same shape (rates in rad/s or deg/s).

    Returns
    -------
    dict
        ``noise_density`` and ``random_walk`` (the largest over the axes, in the report's
        units; None where no axis determined it), ``units`` and ``reasons``: the `noise`
        argument of ``export(cal, "kalibr", noise=...)``; and ``gyroscope``, the same four
        keys for the rates, when the report has a gyroscope part (readings of rates in raw
        units are None, with the reason).

    Raises
    ------
    InputError
        When `report` is not a noise report, or its readings are not in g or m/s^2.

    Examples
    --------
    >>> axes = {"x": {"noise_density": 1e-4, "random_walk": None},
    ...         "y": {"noise_density": 2e-4, "random_walk": 3e-6}}
    >>> kalibr_noise({"units": "g", "axes": axes})
    {'units': 'g', 'reasons': {}, 'noise_density': 0.0002, 'random_walk': 3e-06}
    """
    axes = report.get("axes") if isinstance(report, dict) else None
    if not isinstance(axes, dict) or not axes:
        raise InputError("`report` is not a noise report: give the JSON object of a noise "
                         "analysis (`accelcal noise --json`, or NoiseReport.to_dict())")
    units = report.get("units")
    if units not in ("g", "m/s^2"):
        raise InputError(f"the noise readings are in {raw_name(str(units))}; kalibr needs g "
                         "or m/s^2: analyse calibrated readings (calibrate the still "
                         "recording first)")
    out = _worst_readings(axes, units)
    if report.get("gyroscope") is not None:
        out["gyroscope"] = _gyro_kalibr_noise(report["gyroscope"])
    return out


def _worst_readings(axes: dict[str, Any], units: str) -> dict[str, Any]:
    out: dict[str, Any] = {"units": units, "reasons": {}}
    for key in _NOISE_FIELDS:
        try:
            out[key], _ = _worst(axes, key)
        except (TypeError, AttributeError):
            raise InputError(f"`{key}` of an axis is not a number; give the noise report "
                             "as the analysis wrote it") from None
        if out[key] is None:
            out["reasons"][key] = _reason(axes, key)
    return out


def _gyro_kalibr_noise(g: Any) -> dict[str, Any]:
    """The gyroscope part of `kalibr_noise`: readings of rates in raw units are unknown."""
    axes = g.get("axes") if isinstance(g, dict) else None
    if not isinstance(axes, dict) or not axes:
        raise InputError("the report's `gyroscope` is not a noise report: it needs `units` "
                         "and `axes`, as `accelcal noise --json` writes them")
    units = g.get("units")
    if units in _RAD:
        return _worst_readings(axes, units)
    why = (f"the gyroscope's readings are in {raw_name(str(units))}, not rad/s: analyse "
           "calibrated rates (a calibration with a gyroscope section)")
    return {"units": "rad/s", "reasons": dict.fromkeys(_NOISE_FIELDS, why),
            "noise_density": None, "random_walk": None}


def kalibr_noise_yaml(report: dict[str, Any]) -> Any:
    """The noise block of kalibr's imu.yaml from a noise report: the accelerometer's and,
    when the report has a ``gyroscope`` part, the gyroscope's fields.

    Each field is the worst axis of its reading (kalibr takes one value for all three),
    in m/s^2 (rad/s) units; a reading no axis determined is left out with a warning
    (kalibr reads neither null nor a guess).

    Parameters
    ----------
    report : dict
        As for `kalibr_noise`.

    Returns
    -------
    ExportResult
        Format ``kalibr``; its warnings (`accelcal.Notice`) say what was left out or read
        on fewer than three axes.

    Raises
    ------
    InputError
        As `kalibr_noise`.
    InsufficientDataError
        When no reading is determined (nothing to write).
    """
    from . import ExportResult

    noise = kalibr_noise(report)
    body, warnings = _yaml_block(report["axes"], noise, gyro=False)
    text = _DOC + body
    if "gyroscope" in noise:
        gbody, gwarnings = _yaml_block(report["gyroscope"]["axes"], noise["gyroscope"],
                                       gyro=True)
        body += gbody
        text += _GYRO_DOC + gbody
        warnings += gwarnings
    if not body:
        raise InsufficientDataError(
            "neither the noise density nor the random walk could be read off the Allan "
            "deviation: nothing to write; record a longer still stretch")
    return ExportResult(text, "kalibr", False, None, tuple(warnings))


def _yaml_block(axes: dict[str, Any], noise: dict[str, Any], *, gyro: bool
                ) -> tuple[str, list[Notice]]:
    """One sensor's lines of `kalibr_noise_yaml` and its warnings."""
    si = _RAD[noise["units"]] if gyro else _SI[noise["units"]]
    values = {k: None if noise[k] is None else noise[k] * si for k in _NOISE_FIELDS}
    body, missing = _noise_lines(values, ", worst axis", gyro=gyro)
    warnings = []
    for key, field_name in (_GYRO_FIELDS if gyro else _NOISE_FIELDS).items():
        if key in missing:
            warnings.append(Notice(
                f"{field_name} left out: not determined on any axis ({noise['reasons'][key]}); "
                "kalibr needs it: add it by hand", kind="noise_missing",
                fix="record a longer still stretch, or add the field by hand"))
        elif partial := _worst(axes, key)[1]:
            warnings.append(Notice(
                f"{field_name} is the largest of the other axes: not determined on "
                f"{', '.join(partial)}", kind="noise_partial"))
    return body, warnings


def _worst(axes: dict[str, Any], key: str) -> tuple[float | None, list[str]]:
    """The largest reading `key` over the axes, and the axes where it is not determined."""
    vals = [ax[key] for ax in axes.values() if ax.get(key) is not None]
    missing = [name for name, ax in axes.items() if ax.get(key) is None]
    return (max(vals) if vals else None), missing


def _reason(axes: dict[str, Any], key: str) -> str:
    """Why reading `key` is not determined, from the first axis that says."""
    for ax in axes.values():
        why = ((ax.get("readings") or {}).get(key) or {}).get("reason")
        if isinstance(why, str) and why:
            return why
    return "not determined on any axis"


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


def _parse_kalibr_gyro(text: str, meta: dict[str, Any]) -> GyroCalibration:
    from ..gyro.model import GyroCalibration

    found: dict[str, Any] = {}
    for key in ("gyro_matrix", "gyro_offset", "gyro_g_sensitivity"):
        m = re.search(rf"^#\s*{key}:\s*(.+)$", text, re.M)
        if m is None:
            if key == "gyro_g_sensitivity":
                found[key] = None
                continue
            raise InputError(f"this imu.yaml has no accelcal `{key}` comment: it holds no "
                             "gyroscope calibration; read the accelcal JSON file instead")
        try:
            found[key] = json.loads(m.group(1))
        except json.JSONDecodeError:
            raise InputError(f"the `{key}` comment of this imu.yaml is not valid JSON") from None
    return GyroCalibration(found["gyro_matrix"], found["gyro_offset"],
                           meta.get("units", "rad/s"), meta.get("raw_units", "unknown"),
                           found["gyro_g_sensitivity"])
