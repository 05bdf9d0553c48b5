"""The report's magnetometer section: the field, dip, hard and soft iron with their 1-sigma
uncertainty, the samples on the sphere before and after calibration (the 100 equal-area
sections of `accelcal.mag.coverage_of`, those covered filled), the |m| residual over time,
the dip over the still periods, the interference count and the fit's warnings; a refused
magnetometer gets its reason and the directions it was seen along.

The magnetometer is calibrated as ``m = Mm raw + Bm`` (`accelcal.mag.MagCalibration`):
in the calibrated accelerometer's axes when the session has one, else symmetric.
"""

from __future__ import annotations

from collections.abc import Callable
from html import escape
from typing import Any

import numpy as np

from .._errors import InputError
from .._hints import message_of
from . import figures
from ._draw import drawn
from ._markup import fmt, img, params_table, section, table
from .tables import _cells, _pm

__all__ = ["MagSamples", "mag_html", "mag_rows", "still_dips"]


class MagSamples:
    """The magnetometer's raw samples as the report needs them: (n, 3) readings in its raw
    units and their times (s, on the accelerometer's clock; None: sample `i` is the
    accelerometer's sample `i`)."""

    def __init__(self, raw: Any, time: Any = None) -> None:
        r = np.asarray(raw, dtype=float)
        if r.ndim != 2 or r.shape[1] != 3 or not len(r):
            raise InputError(f"the magnetometer's samples must be an (n, 3) array, got shape "
                             f"{r.shape}")
        t = None if time is None else np.asarray(time, dtype=float).ravel()
        if t is not None and t.shape != (len(r),):
            raise InputError(f"the magnetometer's times must be one per sample ({len(r)}), "
                             f"got {t.shape[0]}")
        self.raw, self.time = r, t

    @classmethod
    def of(cls, recording: Any) -> MagSamples | None:
        """From a recording: its `mag` (a table's mx, my, mz) or, for `accelcal.io.read_mag`'s
        recording of the magnetometer alone, its `acc`; None without a magnetometer."""
        if recording is None:
            return None
        if getattr(recording, "mag", None) is not None:
            return cls(recording.mag, recording.time)
        if (recording.metadata or {}).get("sensor") == "magnetometer":
            return cls(recording.acc, recording.time)
        return None


def _check(mag: Any) -> None:
    from ..mag import MagResult

    if not isinstance(mag, MagResult | BaseException):
        raise InputError(f"`mag` must be a MagResult (accelcal.mag.calibrate_mag or "
                         f"ImuResult.magnetometer) or its refusal, got {type(mag).__name__}")


def still_dips(cal: Any, accel: Any, samples: MagSamples) -> tuple[np.ndarray, np.ndarray]:
    """The dip of the field in each still period of `accel` (a CalibrationResult) with at
    least 3 magnetometer samples: (the periods' middles, s since the first still period's
    clock zero; the dips, degrees). The calibrated field `cal` must be in the calibrated
    accelerometer's axes (frame "accelerometer")."""
    per = accel.still
    if samples.time is not None:
        lo = np.searchsorted(samples.time, per.t_start, side="left")
        hi = np.searchsorted(samples.time, per.t_stop, side="left")
    else:
        lo = np.minimum(np.asarray(per.start), len(samples.raw))
        hi = np.minimum(np.asarray(per.stop), len(samples.raw))
    use = np.flatnonzero(hi - lo >= 3)
    if not len(use):
        return np.zeros(0), np.zeros(0)
    m = cal.apply(np.array([samples.raw[lo[k]:hi[k]].mean(axis=0) for k in use]))
    acal = accel.calibration
    temp = per.temperature[use] if acal.temperature is not None else None
    f = acal.apply(per.mean[use], temp)
    cos = np.sum(f * m, axis=1) / (np.linalg.norm(f, axis=1) * np.linalg.norm(m, axis=1))
    dip = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))) - 90.0
    t_mid = 0.5 * (np.asarray(per.t_start, float) + np.asarray(per.t_stop, float))[use]
    return t_mid, dip


def mag_rows(mag: Any) -> list[tuple[str, list[str], str]]:
    """The magnetometer in physical terms: (quantity, [x, y, z] cells, meaning) rows, each
    value ± 1 sigma: the hard iron (raw units), the soft iron's scale factors and the
    calibration matrix's rows."""
    cal, unc = mag.calibration, mag.uncertainty
    raw = cal.raw_units if cal.raw_units != "unknown" else "raw units"
    units = cal.units if cal.units != "raw" else "raw-norm units"
    rows: list[tuple[str, list[str], str]] = [
        (f"Hard iron ({raw})", _cells(cal.hard_iron, unc.hard_iron),
         "the centre of the raw readings' ellipsoid: what the calibration takes away"),
        (f"Soft-iron scale ({units} per {raw})",
         [_pm(float(a), float(a * p / 100.0), False)
          for a, p in zip(cal.axes, unc.axes_pct, strict=True)],
         "the soft iron's scale factors (the singular values of Mm)"),
    ]
    for i, ax in enumerate("xyz"):
        rows.append((f"Mm row {ax}", _cells(cal.matrix[i], unc.matrix[i]),
                     f"the calibrated field's {ax} from the raw x, y, z"))
    return rows


_SOURCES = {"given": "given", "wmm": "the World Magnetic Model",
            "mean norm": "the raw readings' mean norm (no --field: the output is in the raw "
                         "units' scale)"}


def _facts(mag: Any) -> list[tuple[str, str]]:
    cal, unc, d = mag.calibration, mag.uncertainty, mag.diagnostics
    units = cal.units if cal.units != "raw" else "raw-norm units"
    cov = d.coverage
    rows = [
        ("Frame", "the calibrated accelerometer's axes (rotation fixed by the dip)"
         if cal.frame == "accelerometer" else
         "symmetric matrix (no accelerometer: the rotation of its axes is not seen)"),
        ("Field strength", f"{_pm(cal.field, unc.field, False)} {units} "
                           f"({_SOURCES.get(d.field_source, d.field_source)})"),
    ]
    if cal.dip_deg is not None:
        rows.append(("Dip", f"{_pm(cal.dip_deg, unc.dip_deg or 0.0)}° over {d.n_still} "
                            f"still periods (scatter beyond the noise "
                            f"{fmt(d.dip_scatter_deg)}°)"))
    rows += [
        ("Samples", f"{d.n_samples}"),
        ("|m| residual RMS", f"{fmt(d.residual_rms)} {units} ({d.residual_pct:.2f} % of the "
                             f"field; {d.residual_before_pct:.1f} % before calibration)"),
        ("Noise", f"{fmt(d.noise)} {units} (robust σ of the |m| residual)"),
        ("Interference", f"{d.interference} samples far off the field (down-weighted by the "
                         "robust loss)"),
        ("Coverage", f"{cov.sections} of {cov.total} equal-area sections of the sphere"
                     + (f"; never along {', '.join(cov.missing)}" if cov.missing else "")
                     + f"; turned through {cov.spread_deg:.0f}°"),
        ("Field strength over time", f"changes by {fmt(d.field_variation_pct)} %"),
        ("Worst dilution of precision",
         f"{max(d.dop.values()):.3g} ({max(d.dop, key=d.dop.get)})" if d.dop else "n/a"),
        ("Solver", f"{d.iterations} iterations, "
                   + ("converged" if d.converged else "NOT converged")),
    ]
    return rows


def _sphere_rows(mag: Any, samples: MagSamples) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """The figure's rows: the raw readings as read (from zero: the hard iron not taken
    away) and, for a fit, the calibrated field with the fit's coverage counts."""
    from ..mag import coverage_of

    raw = samples.raw
    u = raw / np.maximum(np.linalg.norm(raw, axis=1), 1e-300)[:, None]
    rows = [("Before calibration (raw readings, hard iron not removed)", raw,
             coverage_of(u).counts)]
    if not isinstance(mag, BaseException):
        rows.append(("After calibration (interference left out of the counts)",
                     mag.calibration.apply(raw), mag.diagnostics.coverage.counts))
    return rows


def _residual_figure(mag: Any, samples: MagSamples) -> str:
    from ..mag import INTERFERENCE_SIGMA

    cal, d = mag.calibration, mag.diagnostics
    norm_raw = np.linalg.norm(samples.raw, axis=1)
    before = (norm_raw / norm_raw.mean() - 1.0) * 100.0
    resid = np.linalg.norm(cal.apply(samples.raw), axis=1) - cal.field
    flagged = np.abs(resid) > INTERFERENCE_SIGMA * d.noise
    t = None if samples.time is None else samples.time - samples.time[0]
    fig = drawn(figures.mag_residual_figure, t, resid / cal.field * 100.0, before,
                flagged=flagged, rms_pct=(d.residual_before_pct, d.residual_pct))
    return img(fig, "the magnetometer's |m| residual over time, before and after calibration")


def _dip_figure(mag: Any, samples: MagSamples, accel: Any) -> str:
    cal, unc = mag.calibration, mag.uncertainty
    t_mid, dip = still_dips(cal, accel, samples)
    if not len(dip):
        return '<p class="muted">No still period holds magnetometer samples: no dip plot.</p>'
    t0 = float(samples.time[0]) if samples.time is not None else 0.0
    fig = drawn(figures.mag_dip_figure, t_mid - t0, dip, float(cal.dip_deg),
                float(unc.dip_deg or 0.0))
    return img(fig, "the dip of the field in every still period")


def _refused_html(exc: BaseException, samples: MagSamples | None,
                  wording: Callable[[str], str] | None = None) -> str:
    text = str(exc) if wording is None else wording(message_of(exc))
    body = [f'<p class="warn"><strong>Magnetometer refused:</strong> {escape(text)}</p>',
            '<p class="muted">The accelerometer (and gyroscope) above are calibrated; the '
            "magnetometer is not written. The plan (<code>accelcal plan</code>) names the "
            "orientations to add.</p>"]
    if samples is not None:
        fig = drawn(figures.mag_sphere_figure, _sphere_rows(exc, samples))
        body.append(img(fig, "the magnetometer's raw readings on the sphere"))
    return section("magnetometer", "Magnetometer: refused", "".join(body))


def mag_html(mag: Any, samples: MagSamples | None = None, accel: Any = None,
             wording: Callable[[str], str] | None = None) -> str:
    """The magnetometer section of a fit (a MagResult) or of its refusal (the exception).

    Parameters
    ----------
    mag : MagResult or Exception
    samples : MagSamples, optional
        The raw readings: with them the section draws the samples on the sphere before and
        after, and the |m| residual over time.
    accel : CalibrationResult, optional
        The accelerometer's fit (its still periods): with it, and a magnetometer in its
        axes, the dip of every still period is drawn.
    wording : callable, optional
        Maps a refusal's text (the library's keywords, ``frame='symmetric'``) to the
        reader's (the command line's flags).
    """
    _check(mag)
    if isinstance(mag, BaseException):
        return _refused_html(mag, samples, wording)
    cal = mag.calibration
    body = [table(_facts(mag), cls="kv"), params_table(mag_rows(mag))]
    if samples is not None:
        fig = drawn(figures.mag_sphere_figure, _sphere_rows(mag, samples))
        body.append(img(fig, "the magnetometer's samples on the sphere before and after "
                             "calibration"))
        body.append(_residual_figure(mag, samples))
        if accel is not None and cal.frame == "accelerometer" and cal.dip_deg is not None:
            body.append(_dip_figure(mag, samples, accel))
    else:
        body.append('<p class="muted">No magnetometer samples given: no figures.</p>')
    if mag.warnings:
        body.append("<h3>Magnetometer warnings</h3><ul class=\"warnings\">"
                    + "".join(f"<li>{escape(str(w))}</li>" for w in mag.warnings) + "</ul>")
    else:
        body.append('<p class="muted">No magnetometer warnings.</p>')
    body.append(f'<p class="muted">m = Mm · raw + Bm ({escape(cal.raw_units)} → '
                f"{escape(cal.units)}); uncertainties are 1 σ, from the fit's "
                "covariance.</p>")
    return section("magnetometer", "Magnetometer calibration", "".join(body))
