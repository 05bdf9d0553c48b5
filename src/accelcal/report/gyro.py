"""The report's gyroscope section: the calibration in physical terms with its 1-sigma
uncertainty, the residual of every move, what the moves covered, and the fit's warnings.

The gyroscope is calibrated in the calibrated accelerometer's frame (``w = Mg raw + Bg``):
its gains are the column norms of ``Mg``, its misalignment the tilt of each gyro axis toward
the accelerometer's axes (`accelcal.gyro.GyroCalibration`).
"""

from __future__ import annotations

from html import escape
from typing import Any

import numpy as np

from .._errors import InputError
from . import figures
from ._draw import drawn
from ._markup import fmt, img, params_table, section, table
from .tables import _cells, _pm

__all__ = ["BARELY_TURNED_DEG", "barely_turned", "g_sensitivity_rows", "gyro_html",
           "gyro_rows"]

BARELY_TURNED_DEG = 90.0  # an axis turned less than this in all (or < 1/4 of the most) is weak
_RAD = {"rad/s": 180.0 / np.pi, "deg/s": 1.0}  # deg/s per unit


def _check(gyro: Any) -> None:
    from ..gyro import GyroResult

    if not isinstance(gyro, GyroResult):
        raise InputError(f"`gyro` must be a GyroResult (accelcal.gyro.calibrate_gyro or "
                         f"ImuResult.gyroscope), got {type(gyro).__name__}")


def gyro_rows(gyro: Any) -> list[tuple[str, list[str], str]]:
    """The gyroscope in physical terms: (quantity, [x, y, z] cells, meaning) rows.

    Bias in deg/s (for raw counts: the zero-rate reading in counts, with its 1-sigma also
    as a rate), scale errors in % (for counts: the sensitivity in counts per deg/s), and the
    tilt of each gyro axis (column) toward each accelerometer axis, degrees; each ± 1 sigma.
    """
    cal, unc = gyro.calibration, gyro.uncertainty
    fitted = gyro.diagnostics.model != "bias"
    k = _RAD[cal.units]  # deg/s per output unit
    gains = cal.gains * k  # deg/s per raw unit
    rows: list[tuple[str, list[str], str]] = []
    if cal.raw_units in _RAD:
        rows.append(("Bias (°/s)", _cells(cal.bias * _RAD[cal.raw_units], unc.bias_dps),
                     "what each axis reads at rest; the calibration subtracts it"))
        scale = (gains / _RAD[cal.raw_units] - 1) * 100
        rows.append(("Scale error (%)", _cells(scale, unc.gain_pct * gains / _RAD[cal.raw_units])
                     if fitted else ["0 (not fitted)"] * 3,
                     "how much each axis over-reads (+) or under-reads (-)"))
    else:
        raw = "counts" if cal.raw_units == "counts" else "raw units"
        sd_raw = unc.bias_dps / gains
        rows.append((f"Zero-rate reading ({raw})",
                     [f"{_pm(float(b), float(s), False)} ({fmt(float(d))} °/s)"
                      for b, s, d in zip(cal.bias, sd_raw, unc.bias_dps, strict=True)],
                     "what each axis reads at rest (its 1 σ also as a rate)"))
        sens = 1.0 / gains
        rows.append((f"Sensitivity ({raw} per °/s)",
                     _cells(sens, unc.gain_pct / 100 * sens, signed=False) if fitted
                     else [f"{v:.5g} (nominal)" for v in sens],
                     "raw reading per degree per second along each axis"))
    mis, sd = cal.misalignment_deg, unc.misalignment_deg
    for i, ax in enumerate("xyz"):
        cells = ["—" if i == j else (_pm(mis[i, j], sd[i, j]) if fitted else "0 (not fitted)")
                 for j in range(3)]
        rows.append((f"Tilt toward accelerometer {ax} (°)", cells,
                     f"how far each gyro axis leans toward the accelerometer's {ax} axis"))
    return rows


def g_sensitivity_rows(gyro: Any) -> list[list[str]] | None:
    """Rows (gyro axis, then the rate error per g of force along x, y, z, ± 1 sigma, in
    deg/s per g) of a ``full+g`` fit; None without g-sensitivity terms."""
    cal, unc = gyro.calibration, gyro.uncertainty
    if cal.g_sensitivity is None:
        return None
    k = _RAD[cal.units]
    sd = unc.g_sensitivity if unc.g_sensitivity is not None else np.zeros((3, 3))
    return [[f"gyro {a}", *_cells(cal.g_sensitivity[i] * k, sd[i] * k)]
            for i, a in enumerate("xyz")]


def barely_turned(turned_deg: np.ndarray) -> list[str]:
    """The axes turned less than `BARELY_TURNED_DEG` in all, or less than a quarter of
    the most-turned axis (their gains and misalignment rest on little rotation)."""
    t = np.asarray(turned_deg, dtype=float)
    if not t.size or not np.all(np.isfinite(t)):
        return []
    limit = max(BARELY_TURNED_DEG, 0.25 * float(t.max()))
    return [a for a, v in zip("xyz", t, strict=False) if v < limit]


def gyro_html(gyro: Any) -> str:
    """The gyroscope section: parameters, per-move residuals, coverage of the turns,
    the g-sensitivity (model ``full+g``) and the fit's warnings."""
    _check(gyro)
    cal, d = gyro.calibration, gyro.diagnostics
    body = [params_table(gyro_rows(gyro), ("gyro x", "gyro y", "gyro z"))]
    g_rows = g_sensitivity_rows(gyro)
    if g_rows is not None:
        body.append("<h3>g-sensitivity (°/s per g, ± 1 σ)</h3>"
                    + table(g_rows, ["", "force x", "force y", "force z"], cls="small mono")
                    + '<p class="muted">The rate error of each gyro axis per g of specific '
                    "force along the calibrated accelerometer axes.</p>")
    kind = "turn" if d.method == "ferraris" else "move"
    fig = drawn(figures.gyro_moves_figure, d.residual_deg, d.turned_deg, rms_deg=d.rms_deg,
                kind=kind)
    body.append(img(fig, f"residual angle of every {kind} of the gyroscope fit"))
    body.append(_coverage_text(d.turned_deg))
    body.append(table(_facts(gyro, kind), cls="kv"))
    if gyro.warnings:
        body.append("<h3>Gyroscope warnings</h3><ul class=\"warnings\">"
                    + "".join(f"<li>{escape(str(w))}</li>" for w in gyro.warnings) + "</ul>")
    else:
        body.append('<p class="muted">No gyroscope warnings.</p>')
    body.append(f'<p class="muted">w = Mg · raw + Bg ({escape(cal.raw_units)} → '
                f"{escape(cal.units)}) in the axes of the calibrated accelerometer; "
                "uncertainties are 1 σ, from the fit's covariance.</p>")
    return section("gyroscope", "Gyroscope calibration", "".join(body))


def _coverage_text(turned_deg: np.ndarray) -> str:
    t = np.asarray(turned_deg, dtype=float)
    text = ("<p>Turned about x, y, z in all: "
            + ", ".join(f"{a} {v:.0f}°" for a, v in zip("xyz", t, strict=False)) + ".</p>")
    weak = barely_turned(t)
    if weak:
        names = " and ".join(weak)
        text += (f'<p class="warn">Axis {escape(names)} {"was" if len(weak) == 1 else "were"} '
                 "barely turned: its gain and misalignment rest on little rotation; turn the "
                 f"sensor about {escape(names)} between still poses and calibrate again.</p>")
    return text


def _facts(gyro: Any, kind: str) -> list[tuple[str, str]]:
    d = gyro.diagnostics
    worst = (f"{max(d.dop.values()):.3g} ({max(d.dop, key=d.dop.get)})" if d.dop else "n/a")
    return [
        ("Method, model", f"{d.method}, {d.model}"),
        (f"{kind.capitalize()}s used", f"{len(d.moves)}"
         + (f" ({d.skipped} left out: a gap in the time stamps)" if d.skipped else "")
         + f"; {d.n_still} still periods gave the bias"),
        ("Residual angle RMS", f"{fmt(d.rms_deg)}° (extra scatter {fmt(d.scatter_deg)}°)"),
        ("Solver", f"{d.iterations} iterations, "
                   + ("converged" if d.converged else "NOT converged")),
        ("Worst dilution of precision", worst),
    ]
