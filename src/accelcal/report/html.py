"""Render a calibration (or a refused fit) as one self-contained HTML page.

The page needs nothing but itself: the figures are embedded as base64 PNG, the style sheet
is inline, there is no script, and a Content-Security-Policy forbids any network access.
Every piece of text from the data (file names, metadata, messages) is escaped.

`render_report` and `render_refusal` return the page as a string; only `write_report` and
`write_refusal_report` touch files, atomically (`accelcal.io.files.atomic_write_text`). The
tables of numbers are in `accelcal.report.tables`, the gyroscope's section in
`accelcal.report.gyro`, the next poses in `accelcal.report.guidance`, the HTML pieces in
`_markup`, the figures in `accelcal.report.figures`.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from html import escape
from pathlib import Path
from typing import Any

import numpy as np

from .._clock import clock_text, instant_text
from .._errors import InputError
from .._format import error_unit, raw_name
from .._hints import Hint, hinted, joined, message_of
from .._units import POSE_NAMES, STANDARD_GRAVITY
from ..fit import CalibrationResult, Status
from ..model import Calibration
from ..recording import Recording, RecordingStream
from ..still import StillPeriods
from . import figures
from ._draw import drawn, require_matplotlib, resolved
from ._markup import figure_to_data_uri, fmt, img, section, table
from .guidance import guidance_html, is_session, next_poses, no_guidance_html
from .tables import details_html, noise_html, parameter_rows, parameters_html

__all__ = [
    "Verdict",
    "figure_to_data_uri",
    "parameter_rows",
    "render_refusal",
    "render_report",
    "verdict_of",
    "write_refusal_report",
    "write_report",
]

_MAX_TABLE_ROWS = 300


# ---------------------------------------------------------------------------------------
# Front doors
# ---------------------------------------------------------------------------------------
def write_report(
    path: Any,
    result: Any,
    recording: Recording | RecordingStream | None = None,
    noise: Any = None,
    gyro: Any = None,
    mag: Any = None,
    mag_recording: Recording | None = None,
    envelope: figures.SignalEnvelope | None = None,
    wording: Callable[[str], str] | None = None,
) -> None:
    """Write the HTML report of a calibration to `path` (atomically).

    Parameters
    ----------
    path : str or Path
        The HTML file to write; its folder must exist.
    result : CalibrationResult or ImuResult
        From `accelcal.calibrate`, or `accelcal.imu.calibrate_imu` (whose gyroscope is
        then reported as if given as `gyro`).
    recording : Recording or RecordingStream, optional
        The recording the result came from; with it the report plots the signal under
        the still periods (decimated to at most ~5 000 points per line: the extremes of
        about two bins per column of pixels).
    noise : object with ``to_dict()`` (or a mapping), optional
        An `accelcal.noise` report: adds the Allan deviation plot and its readings.
    gyro : GyroResult, optional
        The gyroscope calibrated on top of `result` (`accelcal.gyro.calibrate_gyro`):
        adds its section (bias, gains, misalignment, the residual of every move, what the
        moves covered, its warnings).
    mag : MagResult or Exception, optional
        The magnetometer calibrated on top of `result` (`accelcal.mag.calibrate_mag`; an
        ImuResult's own ``magnetometer`` otherwise), or its refusal: adds its section (field,
        dip, hard and soft iron, the samples on the sphere before and after, the |m|
        residual over time, the dip over the still periods; a refusal's reason).
    mag_recording : Recording, optional
        The magnetometer's samples, when `recording` does not hold them as ``mag``
        (`accelcal.io.read_mag`'s recording: ``acc`` the field, ``time`` on the
        accelerometer's clock).
    envelope : SignalEnvelope, optional
        The signal to plot, when made already (`accelcal.report.figures.envelope`, or
        `overview_envelope` of the detector's pass, which reads no sample again); default:
        made from `recording`.
    wording : callable, optional
        Maps the library's text of a refusal shown in the page (the magnetometer's: its
        keywords, such as ``frame='symmetric'``) to the reader's (the command line passes
        its keyword-to-flag translation).

    Raises
    ------
    InputError
        When matplotlib is missing, or `path` cannot be written.

    Notes
    -----
    When the fit of a session (a recording of up to 2 h,
    `accelcal.report.guidance.is_session`) does not meet the default target
    `accelcal.guide.Target()`, the coverage section marks and lists the 3 poses to take next
    (`accelcal.guide.plan(result.still, poses=3, model=..., fitted=result)`); hours of
    free-living wear get no poses, and the section says why.
    """
    from ..io.files import atomic_write_text

    page = render_report(result, recording=recording, noise=noise, gyro=gyro, mag=mag,
                         mag_recording=mag_recording, envelope=envelope, wording=wording)
    atomic_write_text(path, page)


def write_refusal_report(
    path: Any,
    refusal: Exception | str,
    still: StillPeriods | None = None,
    recording: Recording | RecordingStream | None = None,
    *,
    model: str = "triangular",
    wording: Callable[[str], str] | None = None,
) -> None:
    """Write the HTML report of a refused fit: the verdict, the still periods, their
    coverage of the sphere and the poses to take next.

    Parameters
    ----------
    path : str or Path
    refusal : InsufficientDataError (or another AccelcalError), or str
        The refusal. From the exception the report takes its message (shown whole), its
        ``fix`` when it carries one, the models that fit instead (``alternatives``), its
        ``reason`` and ``periods`` count, and its ``still`` periods. A str (the message,
        ``"why: fix"``) is still accepted and split at its last ": ", as before.
    still : StillPeriods, optional
        The still periods the fit was refused on; default: the refusal's ``still``.
    recording : Recording or RecordingStream, optional
    model : str
        The model that was refused: the next poses are planned for it.
    wording : callable, optional
        Maps the library's text (keywords such as ``model='gain'``) to the reader's (the
        command line passes its keyword-to-flag translation).

    Raises
    ------
    InputError
        When there are no still periods to show (neither `still` nor ``refusal.still``).
    """
    from ..io.files import atomic_write_text

    atomic_write_text(path, render_refusal(refusal, still, recording=recording, model=model,
                                           wording=wording))


def render_report(
    result: Any,
    recording: Recording | RecordingStream | None = None,
    noise: Any = None,
    gyro: Any = None,
    mag: Any = None,
    mag_recording: Recording | None = None,
    envelope: figures.SignalEnvelope | None = None,
    wording: Callable[[str], str] | None = None,
) -> str:
    """The HTML page of `write_report`, as a string (no file is touched)."""
    require_matplotlib()
    if mag is None:
        mag = getattr(result, "magnetometer", None)
    result, gyro = _unpack_imu(result, gyro)
    noise_dict = _noise_dict(noise)
    cal, d, per = result.calibration, result.diagnostics, result.still
    verdict = verdict_of(result)
    up = _directions(cal, per)
    hours = _hours(result.provenance, recording, per)
    guide = next_poses(per, cal.model, fitted=result) if is_session(hours) else None
    def still() -> str:
        return _still_html(per, recording, _calibrated_norm(cal),
                           f"|f| calibrated ({cal.units})",
                           period_norm=np.linalg.norm(up, axis=1), flagged=~d.inliers,
                           after=d.residuals_mg, before=d.residuals_before_mg, env=envelope)

    # the signal's figure (the longest to draw) goes to the workers (`drawn`) first, unless
    # its envelope is still to be read here: then the others go first, drawn meanwhile
    signal = still() if envelope is not None or recording is None else None
    coverage = _coverage_html(up, d.residuals_mg, ~d.inliers,
                              "norm error after calibration (mg)", d.coverage.reach,
                              d.coverage.distinct, guide=guide, hours=hours)
    norm_error = _norm_error_html(per, recording, d.residuals_mg, d.residuals_before_mg,
                                  ~d.inliers, (d.rms_before_mg, d.rms_after_mg),
                                  None if envelope is None else envelope.t0)
    sections = [
        _verdict_html(verdict, result.warnings),
        _input_html(_input_rows(result.provenance, recording, per, cal)),
        parameters_html(result),
        still() if signal is None else signal,
        coverage,
        norm_error,
    ]
    if cal.temperature is not None:
        sections.append(_temperature_html(per.temperature, d.residuals_mg,
                                          d.residuals_before_mg))
    if gyro is not None:
        from .gyro import gyro_html

        sections.append(gyro_html(gyro))
    if mag is not None:
        from .mag import MagSamples, mag_html

        samples = MagSamples.of(mag_recording) or MagSamples.of(recording)
        sections.append(mag_html(mag, samples, result, wording))
    if noise_dict is not None:
        sections.append(noise_html(noise_dict))
    sections.append(details_html(result))
    return resolved(_page("accelcal calibration report",
                          _source_name(result.provenance, recording), verdict, sections,
                          result.provenance))


def render_refusal(
    refusal: Exception | str,
    still: StillPeriods | None = None,
    recording: Recording | RecordingStream | None = None,
    *,
    model: str = "triangular",
    wording: Callable[[str], str] | None = None,
) -> str:
    """The HTML page of `write_refusal_report`, as a string (no file is touched)."""
    require_matplotlib()
    if still is None and isinstance(refusal, BaseException):
        still = getattr(refusal, "still", None)
    if not isinstance(still, StillPeriods):
        raise InputError(f"`still` must be StillPeriods (or the refusal must carry them as "
                         f"`still`), got {type(still).__name__}")
    prov: dict[str, Any] = {}
    if recording is not None:
        prov = {"metadata": dict(recording.metadata), "fs": recording.fs}
    hours = _hours(prov, recording, still)
    guide = next_poses(still, model) if is_session(hours) else None
    if isinstance(refusal, BaseException):
        verdict = refused_verdict(refusal, wording, guide)
        extra = _refusal_facts(refusal, len(still))
    else:
        verdict, extra = _refused(str(refusal)), ""
    before = _before_mg(still)
    up = _rough_directions(still)
    sections = [
        _verdict_html(verdict, (), extra),
        _input_html(_input_rows(prov, recording, still, None)),
        _still_html(still, recording, None, _raw_norm_label(still.units),
                    period_norm=np.linalg.norm(np.asarray(still.mean, float), axis=1)
                    if len(still) else None, flagged=None, after=None, before=before),
    ]
    if len(still):
        from ..fit import coverage_of

        cov = coverage_of(up / np.linalg.norm(up, axis=1, keepdims=True))
        sections.append(_coverage_html(up, before, None, "norm error of the raw means (mg)",
                                       cov.reach, cov.distinct, approximate=True,
                                       guide=guide, hours=hours))
    elif guide is not None:
        sections.append(section("coverage", "Orientation coverage", guidance_html(guide)))
    return resolved(_page("accelcal calibration report: fit refused",
                          _source_name(prov, recording), verdict, sections, prov))


# ---------------------------------------------------------------------------------------
# Verdict
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Verdict:
    """What the report says first.

    Attributes
    ----------
    label : {"ok", "poor coverage", "poor", "refused"}
    headline : str
        One sentence on the result.
    fix : str or None
        What to do about it (None for "ok").
    """

    label: str
    headline: str
    fix: str | None

    @property
    def css(self) -> str:
        return {"ok": "ok", "refused": "refused"}.get(self.label, "poor")


_COVERAGE_KINDS = ("coverage", "weak")  # warnings a better spread of poses would lift


def verdict_of(result: CalibrationResult) -> Verdict:
    """The verdict of a fit: ok, poor coverage (or poor, for other warnings), with a fix.

    Read from the warnings' records (`accelcal.Notice`: ``kind`` and ``fix``), never from
    their words; a warning without a record counts as "other", with no fix of its own.
    """
    d = result.diagnostics
    eu, f = error_unit(result.calibration.units)
    rms = (f"norm error RMS {fmt(d.rms_before_mg * f)} {eu} before, "
           f"{fmt(d.rms_after_mg * f)} {eu} after" if np.isfinite(d.rms_before_mg)
           else f"norm error RMS {fmt(d.rms_after_mg * f)} {eu}")
    if result.status is Status.OK and not result.warnings:
        return Verdict("ok", f"{result.message}: {rms}.", None)
    records = [(getattr(w, "kind", "other"), getattr(w, "fix", "")) for w in result.warnings]
    if any(kind in _COVERAGE_KINDS for kind, _ in records):
        fixes = [fix for kind, fix in records if kind in _COVERAGE_KINDS and fix]
        fix = " and ".join(dict.fromkeys(fixes)) or "add still poses in other orientations"
        return Verdict("poor coverage", f"{result.message}: {rms}; the poses leave part of "
                       "the sphere uncovered, so the fit extrapolates there.",
                       f"{fix}, then calibrate again")
    fix = "; ".join(dict.fromkeys(fix for _, fix in records if fix))
    return Verdict("poor", f"{result.message}: {rms}.",
                   fix or "check the still periods (`accelcal still`)")


def _refused(message: str) -> Verdict:
    """The verdict of a refusal given as text only (split at its last ": ", as before)."""
    why, sep, fix = message.rpartition(": ")
    if not sep:
        why, fix = message, "hold the sensor still in more orientations and calibrate again"
    return Verdict("refused", f"No calibration: {why}.", fix)


def refused_verdict(exc: BaseException, wording: Callable[[str], str] | None = None,
                    guide: Any = None) -> Verdict:
    """The verdict of a refusal from the exception's attributes, its words never parsed.

    The headline is the whole message. The fix is the refusal's own ``fix`` when it
    carries one; else the models that fit instead (``alternatives``); else, when a plan
    of the next poses exists, to take them; else none (the message says it all).
    """
    say = wording or (lambda text: text)
    message = say(message_of(exc)).strip()
    fix = getattr(exc, "fix", None)
    if isinstance(fix, str) and fix.strip():
        fix = say(fix).strip()
    elif getattr(exc, "alternatives", None):
        names = [Hint("model", m) for m in exc.alternatives]  # type: ignore[attr-defined]
        fix = say(hinted("calibrate again with ", joined(" or ", names),
                         ", which these still periods support"))
    elif guide is not None and guide.next and not guide.met:
        fix = "take the next poses listed under Orientation coverage, then calibrate again"
    else:
        fix = None
    end = "" if message.endswith((".", "!", "?")) else "."
    return Verdict("refused", f"No calibration: {message}{end}", fix)


def _refusal_facts(exc: BaseException, found: int) -> str:
    reason = getattr(exc, "reason", None)
    n = getattr(exc, "periods", None)
    parts = [f"reason: {reason}"] if reason else []
    parts.append(f"{n if isinstance(n, int) else found} still periods judged")
    return f'<p class="muted">{escape("; ".join(parts))}.</p>'


def _unpack_imu(result: Any, gyro: Any) -> tuple[CalibrationResult, Any]:
    """The accelerometer's result and the gyroscope's, from a CalibrationResult (and
    `gyro`) or an ImuResult."""
    from ..imu import ImuResult

    if isinstance(result, ImuResult):
        if gyro is not None and gyro is not result.gyroscope:
            raise InputError(hinted("`result` is an ImuResult with its own gyroscope: give no "
                                    "second one (", Hint("gyro"), ")"))
        result, gyro = result.accelerometer, result.gyroscope
    if not isinstance(result, CalibrationResult):
        raise InputError(f"`result` must be a CalibrationResult or an ImuResult, got "
                         f"{type(result).__name__}")
    if gyro is not None:
        from .gyro import _check

        _check(gyro)
    return result, gyro


# ---------------------------------------------------------------------------------------
# Physical parameters with their 1-sigma uncertainty
# ---------------------------------------------------------------------------------------
# ---------------------------------------------------------------------------------------
# Data for the figures
# ---------------------------------------------------------------------------------------
def _noise_dict(noise: Any) -> dict[str, Any] | None:
    if noise is None:
        return None
    d = noise if isinstance(noise, Mapping) else getattr(noise, "to_dict", None)
    if callable(d):
        d = d()
    if not isinstance(d, Mapping) or not isinstance(d.get("axes"), Mapping):
        raise InputError("`noise` must have a to_dict() giving {'fs', 'units', 'axes': {...}} "
                         "(an accelcal.noise report)")
    return dict(d)


def _temps(per: StillPeriods, cal: Calibration) -> np.ndarray | None:
    if cal.temperature is None:
        return None
    t = np.asarray(per.temperature, dtype=float)
    return np.where(np.isfinite(t), t, cal.temperature.t0)


def _directions(cal: Calibration, per: StillPeriods) -> np.ndarray:
    """Calibrated mean of every period ((k, 3), output units): where "up" points."""
    if not len(per):
        return np.zeros((0, 3))
    return cal.apply(np.asarray(per.mean, dtype=float), _temps(per, cal))


def _rough_directions(per: StillPeriods) -> np.ndarray:
    """Directions without a calibration: the raw means, about the middle of their range
    for counts (whose zero-g reading is unknown)."""
    m = np.asarray(per.mean, dtype=float).reshape(-1, 3)
    if per.units in ("g", "m/s^2") or not len(m):
        out = m
    else:
        out = m - 0.5 * (m.max(axis=0) + m.min(axis=0))
    bad = np.linalg.norm(out, axis=1) == 0
    out[bad] = np.array([0.0, 0.0, 1e-12])
    return out


def _before_mg(per: StillPeriods) -> np.ndarray | None:
    if per.units not in ("g", "m/s^2") or not len(per):
        return None
    g = 1.0 if per.units == "g" else STANDARD_GRAVITY
    return (np.linalg.norm(np.asarray(per.mean, float), axis=1) - g) / g * 1000.0


def _calibrated_norm(cal: Calibration):
    def norm(chunk: Recording) -> np.ndarray:
        temp = chunk.temperature
        if cal.temperature is not None and temp is None:
            temp = np.full(len(chunk), cal.temperature.t0)
        elif temp is not None:
            temp = np.asarray(temp, dtype=float)
            if cal.temperature is not None:
                temp = np.where(np.isfinite(temp), temp, cal.temperature.t0)
        f = cal.apply(np.asarray(chunk.acc, float), temp)
        out = f[:, 0] * f[:, 0]  # |f| as np.linalg.norm sums it, with no (n, 3) temporary
        out += f[:, 1] * f[:, 1]
        out += f[:, 2] * f[:, 2]
        return np.sqrt(out, out=out)

    return norm


def _raw_norm_label(units: str) -> str:
    return f"|raw| ({raw_name(units)})"


def _time_zero(per: StillPeriods, env: figures.SignalEnvelope | None) -> float:
    if env is not None:
        return env.t0
    if len(per) and float(np.min(per.t_start)) > 1e8:  # epoch seconds
        return float(np.min(per.t_start))
    return 0.0


# ---------------------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------------------
def _verdict_html(v: Verdict, warns: Sequence[str], extra: str = "") -> str:
    body = [f'<div class="verdict {v.css}"><div class="label">{escape(v.label)}</div>',
            f'<div><p class="headline">{escape(v.headline)}</p>']
    if v.fix:
        body.append(f'<p class="fix"><b>How to fix:</b> {escape(v.fix)}.</p>')
    body.append(extra + "</div></div>")
    if warns:
        body.append("<h3>Warnings</h3><ul class=\"warnings\">"
                    + "".join(f"<li>{escape(w)}</li>" for w in warns) + "</ul>")
    else:
        body.append('<p class="muted">No warnings.</p>' if v.label != "refused" else "")
    return section("verdict", "Verdict", "".join(body))


def _input_rows(prov: Mapping[str, Any], rec: Recording | RecordingStream | None,
                per: StillPeriods, cal: Calibration | None) -> list[tuple[str, str]]:
    meta = dict(prov.get("metadata") or {})
    if rec is not None:
        meta = {**{k: v for k, v in dict(rec.metadata).items()
                   if isinstance(v, (str, int, float, bool))}, **meta}
    n, fs = _samples_and_rate(prov, rec, per)
    rows = [("File", str(prov.get("input") or meta.get("path") or "(data given in memory)"))]
    if prov.get("sha256"):
        rows.append(("SHA-256", str(prov["sha256"])))
    rows.append(("Samples", f"{int(n):,}" if n else "unknown"))
    if n and fs:
        rows.append(("Duration", _duration(int(n) / float(fs))))
    rows.append(("Sample rate", f"{float(fs):g} Hz" if fs else "unknown"))
    raw_units = cal.raw_units if cal is not None else per.units
    units = f"raw: {raw_name(raw_units)}"
    if cal is not None:
        units += f" → calibrated {cal.units} (gravity {cal.gravity:.6g} {cal.units})"
    rows.append(("Units", units))
    start = _start_time(rec, per, meta)
    if start:
        rows.append(start)
    clock = _clock_row(meta)
    if clock:
        rows.append(clock)
    rows.append(("Still periods", f"{len(per)} ({int(np.sum(per.n)):,} samples)"
                 + (f", threshold {per.threshold:.4g} {raw_name(per.units)}"
                    if np.isfinite(per.threshold) else "")))
    temp = np.asarray(per.temperature, dtype=float)
    if temp.size and np.any(np.isfinite(temp)):
        rows.append(("Temperature of the periods",
                     f"{np.nanmin(temp):.1f} to {np.nanmax(temp):.1f} °C"))
    imputed = _imputed_row(meta, n)
    if imputed:
        rows.append(imputed)
    for k, v in meta.items():
        if k not in _SHOWN_APART:
            rows.append((f"Device: {k}", str(v)))
    for k, label in (("accelcal", "accelcal version"), ("date", "Calibrated on")):
        if prov.get(k):
            rows.append((label, str(prov[k])))
    return rows


_SHOWN_APART = ("path", "zone", "timezone", "time_is_local", "n_imputed")  # rows of their own


def _clock_row(meta: Mapping[str, Any]) -> tuple[str, str] | None:
    """("Clock zone", the zone the times are shown in, once, and whether they are a device
    clock's local readings); None for a recording without a zone or a local clock. The
    zone is ``meta["zone"]`` (normalised, or the one given), never the file's own text
    (``meta["timezone"]``, "-05:00:00" in an ActiGraph file)."""
    zone = str(meta["zone"]) if meta.get("zone") else None
    if meta.get("time_is_local"):
        return ("Clock zone", f"{zone} (the device's clock, in local time)" if zone
                else "not stated (the device's clock, in local time)")
    return None if zone is None else ("Clock zone", f"{zone} (the times are shown in it)")


def _imputed_row(meta: Mapping[str, Any], n: Any) -> tuple[str, str] | None:
    """("Imputed samples", how many, their share of the recording, and what they are);
    None when the reader filled none in."""
    k = meta.get("n_imputed")
    if not isinstance(k, (int, np.integer)) or k <= 0:
        return None
    share = f" ({100.0 * int(k) / int(n):.1f} % of the recording)" if n else ""
    how = (" (idle sleep: the device stops sampling while it lies still, and the reader "
           "repeats the last sample)" if meta.get("idle_sleep_mode") else "")
    return ("Imputed samples", f"{int(k):,}{share}: samples the reader filled in where the "
            f"device recorded none{how}; these flat stretches never count as still")


def _samples_and_rate(prov: Mapping[str, Any], rec: Recording | RecordingStream | None,
                      per: StillPeriods) -> tuple[Any, Any]:
    """The recording's number of samples and sample rate (None where unknown): from the
    calibration's provenance, else the recording, else what the detector saw."""
    fs = prov.get("fs") or (rec.fs if rec is not None else None) or per.info.get("fs")
    n = prov.get("samples") or per.info.get("samples")
    if n is None and isinstance(rec, Recording):
        n = len(rec)
    elif n is None and isinstance(rec, RecordingStream):
        n = rec.n_samples
    return n, fs


def _hours(prov: Mapping[str, Any], rec: Recording | RecordingStream | None,
           per: StillPeriods) -> float | None:
    """The recording's length in hours, None where unknown."""
    n, fs = _samples_and_rate(prov, rec, per)
    return int(n) / float(fs) / 3600.0 if n and fs else None


def _start_time(rec: Recording | RecordingStream | None, per: StillPeriods,
                meta: Mapping[str, Any]) -> tuple[str, str] | None:
    """(Label, the first time as its clock tells it: `accelcal._clock`): the recording's
    first sample (from the recording, else as the detector saw it), or its first still
    period; a device's clock reading in its zone's local time (the zone of `meta`: the
    calibration's provenance over the recording's), epoch seconds in that zone or UTC; None
    when the times are not dates."""
    t0, label = per.info.get("first_time"), "Start"
    if isinstance(rec, Recording) and rec.time is not None and len(rec):
        t0 = float(rec.time[0])
    elif t0 is None and len(per):
        t0, label = float(np.min(per.t_start)), "First still period"
    zone = meta.get("zone")  # the calibration's (the zone it was given), else the recording's
    text = instant_text(None if t0 is None else float(t0), local=bool(meta.get("time_is_local")),
                        zone=None if zone is None else str(zone))
    return None if text is None else (label, clock_text(text))


def _duration(s: float) -> str:
    if s < 120:
        return f"{s:.1f} s"
    if s < 7200:
        return f"{s / 60:.1f} min ({s:,.0f} s)"
    if s < 3 * 86400:
        return f"{s / 3600:.2f} h"
    return f"{s / 86400:.2f} days"


def _input_html(rows: list[tuple[str, str]]) -> str:
    return section("input", "Input", table(rows, cls="kv"))


def _still_html(per: StillPeriods, rec: Recording | RecordingStream | None, norm, norm_label,
                *, period_norm, flagged, after, before, env=None) -> str:
    if env is None and rec is not None:
        env = figures.envelope(rec, norm=norm)
    t0 = _time_zero(per, env)
    spans = np.column_stack([per.t_start - t0, per.t_stop - t0]) if len(per) else np.zeros((0, 2))
    fig = drawn(figures.signal_figure, env, spans, raw_units=per.units, norm_label=norm_label,
                flagged=flagged, period_norm=period_norm)
    body = [img(fig, "signal over time with the still periods shaded")]
    red = flagged is not None and np.any(flagged)
    body.append('<p class="muted">Yellow: still periods'
                + ("; red: periods more than 3 σ off the fit" if red else "") + ".</p>")
    body.append(_period_table(per, t0, after, before, flagged))
    return section("still", "Still periods over time", "".join(body))


def _period_table(per, t0, after, before, flagged) -> str:
    k = len(per)
    if not k:
        return '<p class="muted">No still periods were found.</p>'
    head = ["#", "start (s)", "duration (s)", "samples", "mean x", "mean y", "mean z",
            "max std", "°C", "pose"]
    if before is not None:
        head.append("before (mg)")
    if after is not None:
        head.append("after (mg)")
    rows = []
    for i in range(min(k, _MAX_TABLE_ROWS)):
        r = [str(i), f"{per.t_start[i] - t0:.1f}", f"{per.t_stop[i] - per.t_start[i]:.1f}",
             str(int(per.n[i]))]
        r += [f"{v:.6g}" for v in per.mean[i]]
        sd = per.std[i]
        r.append(f"{np.nanmax(sd):.3g}" if np.any(np.isfinite(sd)) else "")
        tt = per.temperature[i]
        r.append(f"{tt:.1f}" if np.isfinite(tt) else "")
        r.append(POSE_NAMES[per.pose[i]] if per.pose[i] >= 0 else "")
        if before is not None:
            r.append(f"{before[i]:+.3f}")
        if after is not None:
            r.append(f"{after[i]:+.3f}" + (" (outlier)" if flagged is not None and flagged[i]
                                            else ""))
        rows.append(r)
    more = (f"<p class=\"muted\">First {_MAX_TABLE_ROWS} of {k} periods shown.</p>"
            if k > _MAX_TABLE_ROWS else "")
    return (f"<details><summary>Table of the {k} still periods (raw units "
            f"{escape(per.units)})</summary>{table(rows, head, cls='periods')}{more}"
            "</details>")


def _coverage_html(up, values, flagged, label, reach, distinct, approximate=False,
                   guide=None, hours=None) -> str:
    nxt = (np.array([s.direction for s in guide.next])
           if guide is not None and guide.next and guide.met is False else None)
    fig = drawn(figures.coverage_figure, up, values, label=label, flagged=flagged,
                suggested=nxt)
    body = [img(fig, "directions of the still periods on the sphere")]
    note = ("Each point is the direction of 'up' (gravity's reaction) in the sensor frame "
            "during one still period, in an equal-area projection: equal areas of the "
            "sphere have equal areas here, so gaps are real gaps.")
    if approximate:
        note += (" Without a calibration the directions are those of the raw means"
                 " (about the middle of their range for counts), so they are approximate.")
    body.append(f'<p class="muted">{escape(note)}</p>')
    rows = []
    for j, ax in enumerate("xyz"):
        cells = [ax]
        for s in (0, 1):
            ang = np.rad2deg(np.arccos(np.clip(reach[j, s], -1, 1)))
            cells.append(f"{ang:.0f}°" + ("" if ang <= 45 else "  (missing)"))
        rows.append(cells)
    body.append(table(rows, ["axis", "closest pose to +axis up", "closest pose to −axis up"],
                       cls="small"))
    body.append(f"<p>{int(distinct)} distinct orientations (more than 10° apart).</p>")
    body.append(guidance_html(guide) if is_session(hours) else no_guidance_html(hours))
    return section("coverage", "Orientation coverage", "".join(body))


def _norm_error_html(per, rec, after, before, flagged, rms, t0=None) -> str:
    if t0 is None and rec is None and len(per) and per.t_start.min() > 1e8:
        t0 = per.t_start.min()
    elif t0 is None and rec is not None:
        t0 = float(rec.time[0]) if isinstance(rec, Recording) and rec.time is not None \
            else _first_time(rec)
    mid = 0.5 * (per.t_start + per.t_stop) - (t0 or 0.0)
    fig = drawn(figures.norm_error_figure, mid, after, before, flagged=flagged, rms_mg=rms)
    body = [img(fig, "norm error of every still period before and after")]
    if before is None:
        body.append('<p class="muted">The raw units are not g or m/s², so the norm error '
                    "before calibration is not defined.</p>")
    return section("norm-error", "Norm error of the still periods", "".join(body))


def _first_time(rec: Recording | RecordingStream) -> float:
    for chunk in iter(rec) if isinstance(rec, RecordingStream) else [rec]:
        if chunk.time is not None and len(chunk):
            return float(chunk.time[0])
        return 0.0
    return 0.0


def _temperature_html(temp, after, before) -> str:
    fig = drawn(figures.temperature_figure, temp, after, before)
    body = [img(fig, "norm error against the temperature of each period"),
            '<p class="muted">With the temperature terms applied, the norm error should '
            "show no trend with temperature.</p>"]
    return section("temperature", "Temperature", "".join(body))


def _source_name(prov: Mapping[str, Any], rec: Any) -> str:
    meta = dict(prov.get("metadata") or {})
    if rec is not None:
        meta = {**dict(rec.metadata), **meta}
    return str(prov.get("input") or meta.get("path") or "data given in memory")


# ---------------------------------------------------------------------------------------
# Page
# ---------------------------------------------------------------------------------------
_CSS = """
:root { --ok: #1e7b34; --poor: #b36b00; --refused: #b3261e; --muted: #5f6368; }
* { box-sizing: border-box; }
body { font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif;
       color: #202124; background: #f4f5f7; margin: 0; }
main { max-width: 1180px; margin: 0 auto; padding: 20px 24px 40px; }
header h1 { margin: 0 0 2px; font-size: 24px; }
header p { margin: 0; color: var(--muted); }
section { background: #fff; border-radius: 8px; padding: 14px 20px 16px; margin: 16px 0;
          box-shadow: 0 1px 3px rgba(0,0,0,.12); }
h2 { margin: 0 0 10px; font-size: 19px; border-bottom: 1px solid #e3e3e3; padding-bottom: 6px; }
h3 { font-size: 15px; margin: 12px 0 4px; }
img.fig { display: block; width: 100%; height: auto; margin: 6px 0; }
table { border-collapse: collapse; margin: 8px 0; }
td, th { padding: 4px 10px; border-bottom: 1px solid #ececec; text-align: left;
         vertical-align: top; }
th { font-weight: 600; }
table.kv td:first-child { color: var(--muted); white-space: nowrap; }
table.kv td { word-break: break-all; }
table.params td.num { font-variant-numeric: tabular-nums; white-space: nowrap;
                      font-family: ui-monospace, "DejaVu Sans Mono", monospace; }
table.params tr.sub th { color: var(--muted); font-weight: 500; font-size: 13px;
                         border-bottom: none; padding-bottom: 0; }
table.small td, table.small th, table.periods td, table.periods th { font-size: 13px; }
table.mono td { font-family: ui-monospace, "DejaVu Sans Mono", monospace; }
table.periods td { font-variant-numeric: tabular-nums; white-space: nowrap; }
.muted { color: var(--muted); font-size: 13.5px; }
.verdict { display: flex; gap: 18px; align-items: center; border-radius: 8px;
           padding: 12px 16px; border-left: 8px solid; }
.verdict .label { flex: none; font-size: 22px; font-weight: 700; text-transform: uppercase;
                  white-space: nowrap; min-width: 150px; }
.verdict p { margin: 2px 0; }
.verdict.ok { background: #e6f4ea; border-color: var(--ok); }
.verdict.ok .label { color: var(--ok); }
.verdict.poor { background: #fff4e0; border-color: var(--poor); }
.verdict.poor .label { color: var(--poor); }
.verdict.refused { background: #fce8e6; border-color: var(--refused); }
.verdict.refused .label { color: var(--refused); }
ul.warnings li { color: var(--poor); }
p.warn { color: var(--poor); }
.guide { border-left: 4px solid #8e24aa; padding: 2px 12px; margin: 10px 0; }
.guide p.met { color: var(--ok); }
details summary { cursor: pointer; color: #1a5fb4; margin: 6px 0; }
pre { font-size: 12px; background: #f6f8fa; padding: 8px; overflow-x: auto; }
footer { color: var(--muted); font-size: 12.5px; text-align: center; }
"""

_CSP = ("default-src 'none'; img-src data:; style-src 'unsafe-inline'; "
        "base-uri 'none'; form-action 'none'")


def _page(title: str, source: str, verdict: Verdict, sections: list[str],
          prov: Mapping[str, Any]) -> str:
    from .._version import __version__

    made = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return "\n".join([
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f'<meta http-equiv="Content-Security-Policy" content="{_CSP}">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{escape(title)}: {escape(source)}</title>",
        f"<style>{_CSS}</style></head><body><main>",
        f"<header><h1>{escape(title)}</h1><p>{escape(source)} · verdict "
        f"<b>{escape(verdict.label)}</b></p></header>",
        *sections,
        f"<footer>Made by accelcal {escape(str(prov.get('accelcal') or __version__))} "
        f"on {made}. This file is self-contained: it needs no network.</footer>",
        "</main></body></html>",
    ])


def write_allan_plot(path: Any, noise: Any) -> None:
    """Write the Allan deviation figure of `noise` (a NoiseReport or its dict) as PNG/SVG."""
    from ..io.files import atomic_path

    nd = _noise_dict(noise)
    if nd is None:
        raise InputError("`noise` must be a noise report (accelcal.noise.characterise)")
    suffix = Path(str(path)).suffix.lower()
    if suffix not in (".png", ".svg", ".pdf"):
        raise InputError(f"{path}: the plot is written as .png, .svg or .pdf")
    fig = figures.allan_figure(nd)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=suffix[1:], dpi=120, bbox_inches="tight")
