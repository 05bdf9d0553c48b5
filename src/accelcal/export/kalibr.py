"""kalibr's imu.yaml: its six keys (``rostopic``, ``update_rate`` and both sensors' noise,
continuous time, m/s^2 and rad/s units), the calibration kept as comments; and the file of
a noise report (`kalibr_noise_yaml`)."""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .._errors import InputError, InsufficientDataError, Notice
from .._format import raw_name
from .._hints import Hint, hinted
from .._values import as_float as _as_float
from ..model import Calibration
from ._common import _SI, _build, _Draft, _gyro_meta_line, _meta_line, _units_text

if TYPE_CHECKING:
    from ..gyro.model import GyroCalibration

DEFAULT_ROSTOPIC = "/imu0"
"""The topic written when the recording names none (kalibr's own examples use /imu0)."""

_NOISE_FIELDS = {"noise_density": "accelerometer_noise_density",
                 "random_walk": "accelerometer_random_walk"}
_GYRO_FIELDS = {"noise_density": "gyroscope_noise_density",
                "random_walk": "gyroscope_random_walk"}
_ALL_FIELDS = (*_NOISE_FIELDS.values(), *_GYRO_FIELDS.values())
_RAD = {"rad/s": 1.0, "deg/s": math.pi / 180.0}  # rad/s per unit
_SENSOR_KEYS = {*_NOISE_FIELDS, "random_walk_bound", "random_walk_bound_tau", "units", "reasons"}
_TOP_KEYS = {*_SENSOR_KEYS, "gyroscope", "update_rate", "rostopic"}


@dataclass(frozen=True)
class _Sensor:
    """One sensor's kalibr readings in SI units (m/s^2 or rad/s based; None: not
    determined), the random walk's upper bound where it is not, and why not."""

    noise_density: float | None
    random_walk: float | None
    bound: float | None
    bound_tau: float | None
    reasons: dict[str, str]


@dataclass(frozen=True)
class _Noise:
    """What kalibr's imu.yaml holds, checked: both sensors, the rate and the topic."""

    acc: _Sensor
    gyro: _Sensor | None
    update_rate: float
    rostopic: str | None


def _check_noise(noise: dict[str, Any] | None, cal_units: str | None) -> _Noise:
    """The `noise` argument of a kalibr export, checked (see `export`)."""
    if noise is None:
        raise InsufficientDataError(
            hinted(f"kalibr's imu.yaml needs the IMU's noise ({', '.join(_ALL_FIELDS)}) and "
                   "none was given: run `accelcal noise --json` on a still recording of the "
                   "IMU and give it (", Hint("noise"), "); kalibr cannot load the file "
                   "without them"))
    if not isinstance(noise, dict):
        raise InputError("`noise` must be a dict with `noise_density`, `random_walk`, "
                         "`update_rate` and a `gyroscope` part (kalibr_noise of a noise report)")
    unknown = sorted(set(noise) - _TOP_KEYS)
    if unknown:
        raise InputError(f"`noise` has unknown keys {unknown}: use {', '.join(sorted(_TOP_KEYS))}")
    units = noise.get("units", cal_units)
    if units not in ("g", "m/s^2"):
        raise InputError(
            f"noise units are {units!r}: give noise['units'] as 'g' or 'm/s^2' (kalibr needs m/s^2)"
        )
    acc = _sensor(noise, "noise", _SI[units])
    return _Noise(acc, _check_gyro_noise(noise), _update_rate(noise), _rostopic(noise))


def _check_gyro_noise(noise: dict[str, Any]) -> _Sensor | None:
    """The gyroscope part of `noise` in rad/s units (None: not given)."""
    g = noise.get("gyroscope")
    if g is None:
        return None
    if not isinstance(g, dict):
        raise InputError("`noise['gyroscope']` must be a dict with `noise_density`, "
                         "`random_walk` and `units` ('rad/s' or 'deg/s')")
    unknown = sorted(set(g) - _SENSOR_KEYS)
    if unknown:
        raise InputError(f"`noise['gyroscope']` has unknown keys {unknown}: use "
                         f"{', '.join(sorted(_SENSOR_KEYS))}")
    units = g.get("units")
    if units not in _RAD:
        raise InputError(f"gyroscope noise units are {units!r}: give noise['gyroscope']"
                         "['units'] as 'rad/s' or 'deg/s' (kalibr needs rad/s)")
    return _sensor(g, "noise['gyroscope']", _RAD[units])


def _sensor(noise: dict[str, Any], name: str, si: float) -> _Sensor:
    """The readings of one sensor's part of `noise` times `si`, checked."""
    values: dict[str, float | None] = {}
    for key in (*_NOISE_FIELDS, "random_walk_bound"):
        if key not in noise and key != "random_walk_bound":
            raise InputError(f"`{name}` lacks {key!r}: run `accelcal noise` to get it "
                             "(None when it could not be determined)")
        x = noise.get(key)
        values[key] = None if x is None else _positive(x, f"{name}[{key!r}]") * si
    tau = noise.get("random_walk_bound_tau")
    tau = None if tau is None else _positive(tau, f"{name}['random_walk_bound_tau']")
    reasons = noise.get("reasons") or {}
    if not isinstance(reasons, dict) or not all(
            k in _NOISE_FIELDS and isinstance(v, str) for k, v in reasons.items()):
        raise InputError(f"`{name}['reasons']` must map noise_density or random_walk to a "
                         "text saying why it was not determined")
    return _Sensor(values["noise_density"], values["random_walk"], values["random_walk_bound"],
                   tau, reasons)


def _positive(x: Any, name: str) -> float:
    """`x` as a positive finite float (kalibr refuses 0 and negative noise)."""
    v = _as_float(x, name, "a positive finite number, or None")
    if not v > 0:
        raise InputError(f"`{name}` must be a positive finite number, or None (kalibr refuses "
                         f"0), got {v}")
    return v


def _update_rate(noise: dict[str, Any]) -> float:
    if noise.get("update_rate") is None:
        raise InputError("`noise` lacks 'update_rate', the IMU's sample rate in Hz that kalibr "
                         "needs: kalibr_noise(report) takes it from the noise report")
    return _positive(noise["update_rate"], "noise['update_rate']")


def _rostopic(noise: dict[str, Any]) -> str | None:
    topic = noise.get("rostopic")
    if topic is None:
        return None
    if not isinstance(topic, str) or not topic.strip() or any(c in topic for c in "\n\r#"):
        raise InputError(f"`noise['rostopic']` must be a ROS topic name such as /imu0, got "
                         f"{topic!r}")
    return topic.strip()


_UNITS = {"noise_density": "m/s^2/sqrt(Hz)", "random_walk": "m/s^3/sqrt(Hz)"}
_GYRO_UNITS = {"noise_density": "rad/s/sqrt(Hz)", "random_walk": "rad/s^2/sqrt(Hz)"}
_DOC = """\
# kalibr imu.yaml from `accelcal noise`: the IEEE Std 952 readings of the Allan deviation,
# continuous time (kalibr wiki "IMU Noise Model"), each the worst axis of x, y, z:
#   *_noise_density: white noise N, the -1/2 line at tau = 1 s (m/s^2/sqrt(Hz), rad/s/sqrt(Hz));
#     the per-sample sigma at update_rate fs is N * sqrt(fs)
#   *_random_walk: bias random walk K, the +1/2 line at tau = 3 s (m/s^3/sqrt(Hz),
#     rad/s^2/sqrt(Hz)); where the recording is too short to show it, the upper bound
#     sigma(tau_max) * sqrt(3 / tau_max) at its longest cluster time, sigma at its 95 %
#     upper limit (marked so)
"""


def _kalibr_body(k: _Noise, note: str = "") -> tuple[str, list[Notice]]:
    """kalibr's six keys (rostopic, update_rate, both sensors' noise) and the warnings;
    refused when one of them cannot be written (kalibr loads no file without all six)."""
    if k.gyro is None:
        raise InsufficientDataError(
            "kalibr's imu.yaml needs the gyroscope's noise too (gyroscope_noise_density, "
            "gyroscope_random_walk) and the noise given has none (an accelerometer-only "
            + hinted("analysis): analyse the IMU's rates over the same still span (a "
                     "recording with gyro columns, or ", Hint("gyro"), "); kalibr cannot load "
                     "the file without them, and accelcal does not invent them"))
    warnings: list[Notice] = []
    topic = k.rostopic
    if topic is None:
        topic = DEFAULT_ROSTOPIC
        warnings.append(Notice(
            hinted(f"rostopic is {DEFAULT_ROSTOPIC}: the noise names no ROS topic (its "
                   "recording is not a ROS bag); give ", Hint("rostopic"),
                   " the Imu topic kalibr reads"),
            kind="rostopic_default",
            fix="give the topic of the IMU in the bag kalibr reads"))
    body = (f"rostopic: {json.dumps(topic)}  # the Imu topic kalibr reads\n"
            f"update_rate: {_yaml_float(float(f'{k.update_rate:.9g}'))}  # Hz, the recording's "
            "sample rate\n")
    for sensor, gyro in ((k.acc, False), (k.gyro, True)):
        lines, notices = _sensor_lines(sensor, note, gyro=gyro)
        body += lines
        warnings += notices
    return body, warnings


def _sensor_lines(s: _Sensor, note: str, *, gyro: bool) -> tuple[str, list[Notice]]:
    """One sensor's two lines: its noise density, and its random walk or that one's bound."""
    fields, units = (_GYRO_FIELDS, _GYRO_UNITS) if gyro else (_NOISE_FIELDS, _UNITS)
    if s.noise_density is None:
        raise InsufficientDataError(
            f"{fields['noise_density']} cannot be written: the noise analysis could not "
            f"determine it ({_why(s, 'noise_density')}); kalibr cannot load imu.yaml without "
            "it")
    body = f"{fields['noise_density']}: {_yaml_float(s.noise_density)}  # " \
           f"{units['noise_density']}{note}\n"
    name = fields["random_walk"]
    if s.bound is not None and (s.random_walk is None or s.bound > s.random_walk):
        at = "" if s.bound_tau is None else f" ({s.bound_tau:g} s)"
        body += (f"{name}: {_yaml_float(s.bound)}  # {units['random_walk']}, upper bound "
                 f"(not determined): sigma95(tau) * sqrt(3 / tau) at tau_max{at}\n")
        return body, [Notice(
            f"{name} is an upper bound, {s.bound:.3g} {units['random_walk']}: the random walk "
            f"could not be determined ({_why(s, 'random_walk')}); the Allan deviation at the "
            f"longest cluster time{at} bounds it, sigma(tau) * sqrt(3 / tau) with sigma at its "
            "95 % upper limit, which over-states it for a filter; a longer still recording "
            "determines it", kind="noise_bound",
            fix="record a longer still recording to read the random walk itself")]
    if s.random_walk is None:
        raise InsufficientDataError(
            f"{name} cannot be written: the noise analysis could not determine it "
            f"({_why(s, 'random_walk')}) and gives no upper bound for it; run `accelcal "
            "noise --json` again (its report carries the bound) or analyse a longer still "
            "stretch")
    return body + f"{name}: {_yaml_float(s.random_walk)}  # {units['random_walk']}{note}\n", []


def _why(s: _Sensor, key: str) -> str:
    return s.reasons.get(key, "the recording is too short or its Allan curve has no such slope")


def _yaml_float(x: float) -> str:
    """`x` as YAML 1.1 reads a float (PyYAML, as kalibr uses, reads 2e-05 as a string: its
    float needs a point in the mantissa)."""
    s = repr(float(x))
    mantissa, e, exponent = s.partition("e")
    return s if not e or "." in mantissa else f"{mantissa}.0e{exponent}"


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


def _write_kalibr(cal: Calibration, noise: _Noise, gyro: GyroCalibration | None = None
                  ) -> _Draft:
    """imu.yaml's six keys, both calibrations as comments."""
    temp = None if cal.temperature is None else cal.temperature.to_dict()
    notes = [
        "accelcal export: kalibr imu.yaml (kalibr wiki: YAML formats, IMU Noise Model).",
        "  Continuous-time noise: accelerometer_noise_density in m/s^2/sqrt(Hz) (Allan N),",
        "  accelerometer_random_walk in m/s^3/sqrt(Hz) (Allan K, or its upper bound where the",
        "  recording cannot show it), gyroscope_noise_density in rad/s/sqrt(Hz),",
        "  gyroscope_random_walk in rad/s^2/sqrt(Hz); update_rate the recording's rate, Hz.",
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
    body, noted = _kalibr_body(noise)
    draft = _Draft(notes, body, [*warnings, *noted])
    if gyro is not None:
        _add_gyro_notes(draft, gyro)
    return draft


def _write_kalibr_gyro(gyro: GyroCalibration, noise: _Noise) -> _Draft:
    """imu.yaml's six keys, the gyroscope's calibration as comments."""
    notes = [
        "accelcal export: kalibr imu.yaml (kalibr wiki: YAML formats, IMU Noise Model), the",
        "  gyroscope's calibration. Continuous-time noise: *_noise_density (Allan N),",
        "  *_random_walk (Allan K, or its upper bound), in m/s^2 and rad/s units.",
    ]
    body, noted = _kalibr_body(noise)
    draft = _Draft(notes, body, noted)
    _add_gyro_notes(draft, gyro)
    return draft


def _add_gyro_notes(draft: _Draft, gyro: GyroCalibration) -> None:
    draft.notes += _gyro_notes(gyro)
    draft.warnings.append(Notice(
        "kalibr applies no gyroscope calibration from imu.yaml: calibrate the rates "
        "before kalibr sees them", kind="calibration_not_applied",
        fix="calibrate the rates before kalibr reads them"))


def kalibr_noise(report: dict[str, Any], *, rostopic: str | None = None) -> dict[str, Any]:
    """The kalibr noise of a noise report: per reading its worst axis, and why not where
    no axis determined it; the random walk's upper bound, the rate and the topic.

    Parameters
    ----------
    report : dict
        The JSON object of a noise analysis (``NoiseReport.to_dict()``, what
        ``accelcal noise --json`` prints): ``units``, ``fs`` and per axis the readings;
        optionally ``rostopic`` (the bag's Imu topic) and a ``gyroscope`` object of the
        same shape (rates in rad/s or deg/s).
    rostopic : str, optional
        The ROS topic kalibr reads the IMU from, over the report's.

    Returns
    -------
    dict
        The `noise` argument of ``export(cal, "kalibr", noise=...)``: ``noise_density`` and
        ``random_walk`` (the largest over the axes, in the report's units; None where no
        axis determined it), ``random_walk_bound`` (the largest upper bound over the axes
        where the random walk is not determined, `AxisNoise.random_walk_bound`; None where
        every axis determined it) and its cluster time ``random_walk_bound_tau`` (s),
        ``units`` and ``reasons``; ``update_rate`` (the report's ``fs``, Hz) and
        ``rostopic`` (None when neither names one); and ``gyroscope``, the same sensor keys
        for the rates, when the report has a gyroscope part (readings of rates in raw units
        are None, with the reason).

    Raises
    ------
    InputError
        When `report` is not a noise report, or its readings are not in g or m/s^2.

    Examples
    --------
    >>> axes = {"x": {"noise_density": 1e-4, "random_walk": None, "random_walk_bound": 5e-6},
    ...         "y": {"noise_density": 2e-4, "random_walk": 3e-6}}
    >>> k = kalibr_noise({"units": "g", "fs": 100.0, "axes": axes}, rostopic="/imu")
    >>> k["noise_density"], k["random_walk"], k["random_walk_bound"]
    (0.0002, 3e-06, 5e-06)
    >>> k["update_rate"], k["rostopic"]
    (100.0, '/imu')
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
    out["update_rate"] = report.get("fs")
    out["rostopic"] = rostopic if rostopic is not None else report.get("rostopic")
    if report.get("gyroscope") is not None:
        out["gyroscope"] = _gyro_kalibr_noise(report["gyroscope"])
    return out


def _worst_readings(axes: dict[str, Any], units: str) -> dict[str, Any]:
    out: dict[str, Any] = {"units": units, "reasons": {}}
    for key in (*_NOISE_FIELDS, "random_walk_bound"):
        try:
            unread = "random_walk" if key == "random_walk_bound" else None
            out[key], missing = _worst(axes, key, unread)
        except (TypeError, AttributeError):
            raise InputError(f"`{key}` of an axis is not a number; give the noise report "
                             "as the analysis wrote it") from None
        if missing and key in _NOISE_FIELDS:  # why, from the axes that did not read it
            out["reasons"][key] = _reason({a: axes[a] for a in missing}, key)
    out["random_walk_bound_tau"] = _bound_tau(axes) if out["random_walk_bound"] else None
    return out


def _bound_tau(axes: dict[str, Any]) -> float | None:
    """The cluster time the random walk's bound was read at (the same on every axis)."""
    for ax in axes.values():
        r = (ax.get("readings") or {}).get("random_walk_bound") or {}
        if isinstance(r.get("tau_max"), (int, float)) and not isinstance(r["tau_max"], bool):
            return float(r["tau_max"])
    return None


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


def kalibr_noise_yaml(report: dict[str, Any], *, rostopic: str | None = None) -> Any:
    """kalibr's imu.yaml from a noise report: ``rostopic``, ``update_rate`` and both
    sensors' noise fields, each the worst axis of its reading (kalibr takes one value for
    all three), in m/s^2 and rad/s units.

    kalibr loads an imu.yaml only with all six keys, each positive: a random walk the
    recording is too short to show is written as its upper bound
    (`AxisNoise.random_walk_bound`), marked so in a comment and a warning; a noise
    density not determined, or a report without the gyroscope's part, is refused (never a
    guess, never a file kalibr cannot load). Without a topic (a recording that is not a
    ROS bag) ``rostopic`` is ``/imu0``, with a warning.

    Parameters
    ----------
    report : dict
        As for `kalibr_noise`.
    rostopic : str, optional
        The ROS topic kalibr reads the IMU from, over the report's.

    Returns
    -------
    ExportResult
        Format ``kalibr``; its warnings (`accelcal.Notice`) say what is a bound, what was
        read on fewer than three axes and where the topic is the default.

    Raises
    ------
    InputError
        As `kalibr_noise`.
    InsufficientDataError
        When one of kalibr's fields cannot be written (a noise density not determined, no
        gyroscope part, no random walk and no bound).
    """
    from . import ExportResult

    noise = kalibr_noise(report, rostopic=rostopic)
    body, warnings = _kalibr_body(_check_noise(noise, noise["units"]), ", worst axis")
    warnings += _partial(report["axes"], noise, gyro=False)
    if "gyroscope" in noise:
        warnings += _partial(report["gyroscope"]["axes"], noise["gyroscope"], gyro=True)
    return ExportResult(_DOC + body, "kalibr", False, None, tuple(warnings))


def _partial(axes: dict[str, Any], noise: dict[str, Any], *, gyro: bool) -> list[Notice]:
    """A warning for each reading determined on some axes only (a random walk whose other
    axes have their bound is covered by it: the larger of the two is written)."""
    warnings = []
    for key, field_name in (_GYRO_FIELDS if gyro else _NOISE_FIELDS).items():
        value, missing = _worst(axes, key)
        bounded = key == "random_walk" and noise.get("random_walk_bound") is not None
        if value is not None and missing and not bounded:
            warnings.append(Notice(
                f"{field_name} is the largest of the other axes: not determined on "
                f"{', '.join(missing)}", kind="noise_partial"))
    return warnings


def _worst(axes: dict[str, Any], key: str, unread: str | None = None
           ) -> tuple[float | None, list[str]]:
    """The largest reading `key` over the axes (those where reading `unread` is None, when
    given), and the axes where it is not determined."""
    use = {n: ax for n, ax in axes.items() if unread is None or ax.get(unread) is None}
    vals = [ax[key] for ax in use.values() if ax.get(key) is not None]
    missing = [name for name, ax in use.items() if ax.get(key) is None]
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
