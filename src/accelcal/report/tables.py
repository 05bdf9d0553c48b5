"""The report's tables of numbers: the calibration in physical terms with its 1-sigma
uncertainty, the matrix and offset, and the noise readings."""

from __future__ import annotations

import json
from collections.abc import Mapping
from html import escape
from typing import Any

import numpy as np

from .._explain import model_choice
from .._format import describe_sigma, error_unit, plus_minus, raw_name
from .._units import STANDARD_GRAVITY, convert, to_mg
from ..fit import CalibrationResult
from ..model import Calibration
from . import figures
from ._draw import drawn
from ._markup import fmt, img, params_table, section, table

__all__ = ["details_html", "noise_html", "parameter_rows", "parameters_html"]


def parameter_rows(result: CalibrationResult) -> list[tuple[str, list[str], str]]:
    """The calibration in physical terms: (quantity, [x, y, z] cells, meaning) rows.

    Offsets in mg, scale errors in %, axis misalignment in degrees (for raw counts: the
    zero-g reading and the sensitivity in counts/g instead of offsets and scale errors),
    each with its 1-sigma uncertainty propagated to first order from the uncertainty of
    the matrix and offset entries (their correlations neglected). Everything is in the
    canonical (triangular) frame: the calibrated x axis is the sensor's x axis.
    """
    cal, unc = result.calibration, result.uncertainty
    val, sig = describe_sigma(cal, unc.matrix, unc.offset)
    rpo = _raw_per_out(cal)
    rows: list[tuple[str, list[str], str]] = []
    eu, to_eu = error_unit(cal.units)  # mg for g, mm/s^2 for m/s^2
    if cal.raw_units in ("g", "m/s^2"):
        rows.append((f"Offset ({eu})", _cells(val["offset_mg"] * to_eu,
                                              sig["offset_mg"] * to_eu),
                     "reading of each axis at zero acceleration; subtract it"))
        rows.append(("Scale error (%)", _cells((val["sensitivity"] * rpo - 1) * 100,
                                               sig["sensitivity"] * rpo * 100),
                     "how much each axis over-reads (+) or under-reads (-)"))
    else:
        raw = raw_name(cal.raw_units)
        sens = 1.0 / val["sensitivity"]  # raw units per output unit
        rows.append((f"Zero-g reading ({raw})",
                     _cells(val["centre_raw"], sig["centre_raw"], signed=False),
                     "raw reading of each axis at zero acceleration"))
        rows.append((f"Sensitivity ({raw} per {cal.units})",
                     _cells(sens, sig["sensitivity"] * sens**2, signed=False),
                     f"raw reading per {cal.units} along each axis"))
    fixed = cal.model in ("sphere", "gain")
    mis = ["0 (not fitted)"] * 3 if fixed else _cells(val["non_orthogonality_deg"],
                                                      sig["non_orthogonality_deg"])
    rows.append(("Axis misalignment (°): x–y, x–z, y–z", mis,
                 "how far each pair of sensor axes is from 90 degrees"))
    temp = cal.temperature
    if temp is not None:
        mg = to_mg(cal.units) * to_eu
        otc_sd = unc.offset_tc if unc.offset_tc is not None else np.zeros(3)
        gtc_sd = unc.gain_tc if unc.gain_tc is not None else np.zeros(3)
        rows.append((f"Offset drift ({eu}/°C, about {temp.t0:.1f} °C)",
                     _cells(temp.offset_tc * mg, otc_sd * mg), "change of the offset per degree"))
        gain = _cells(temp.gain_tc * 100, gtc_sd * 100) if unc.gain_tc is not None \
            else ["0 (not fitted)"] * 3
        rows.append(("Gain drift (%/°C)", gain, "change of the scale per degree"))
    return rows


def _cells(values: np.ndarray, sigmas: np.ndarray, signed: bool = True) -> list[str]:
    return [_pm(float(v), float(s), signed) for v, s in zip(values, sigmas, strict=True)]


def _pm(v: float, s: float, signed: bool = True) -> str:
    """``v ± s`` (`accelcal._format.plus_minus`)."""
    return plus_minus(v, s, signed)


def _raw_per_out(cal: Calibration) -> float:
    return (convert(cal.units, cal.raw_units) or 1.0)


def parameters_html(result: CalibrationResult) -> str:
    """The parameters section: `parameter_rows`, which model and why
    (`accelcal._explain.model_choice`) and the fit's facts (solver, errors)."""
    cal, d = result.calibration, result.diagnostics
    eu, f = error_unit(cal.units)
    rows = parameter_rows(result)
    body = [params_table([(name.split(":")[0], cells, meaning) for name, cells, meaning in rows],
                         subheads={"Axis misalignment": ("x–y", "x–z", "y–z")})]
    why = {label: text for label, text in model_choice(result)}
    facts = [
        ("Model", why["model"]),
        ("Determined", why["determined"]),
        ("Cross-axis terms", why["cross-axis terms"]),
    ]
    if "dilution of precision" in why:
        facts.append(("Dilution of precision", why["dilution of precision"]))
    facts += [
        ("Temperature", why["temperature"]),
        ("Solver", f"{d.solver}, loss {d.loss}, {d.iterations} iterations, "
                   + ("converged" if d.converged else "NOT converged")),
        ("Norm error RMS (weighted)",
         (f"{fmt(d.rms_before_mg * f)} {eu} before → " if np.isfinite(d.rms_before_mg)
          else "")
         + f"{fmt(d.rms_after_mg * f)} {eu} after (extra scatter {fmt(d.scatter_mg * f)} "
           f"{eu}); held-out {fmt(d.held_out_mg * f)} {eu}"),
        ("GGIR's error (mean | |f| − g |)",
         (f"{fmt(d.mean_abs_before_mg * f)} {eu} before → "
          if np.isfinite(d.mean_abs_before_mg) else "")
         + f"{fmt(d.mean_abs_after_mg * f)} {eu} after, over {d.hours_still:.2f} h of still "
           "data"),
        ("Still periods used", f"{d.n_periods} ({d.n_samples:,} samples), "
                               f"{int(np.sum(~d.inliers))} outside 3 σ"),
    ]
    body.append(table(facts, cls="kv"))
    body.append('<p class="muted">Offsets, scale errors and misalignment are given in the '
                "canonical frame (the calibrated x axis is the sensor's x axis, y lies in the "
                "sensor's x–y plane); uncertainties are 1 σ, from the fit's covariance, "
                "propagated to first order.</p>")
    return section("parameters", "Calibration parameters", "".join(body))


def details_html(result: CalibrationResult) -> str:
    """The matrix and offset with their 1-sigma, and the whole result as JSON."""
    cal, u = result.calibration, result.uncertainty
    rows = []
    for i in range(3):
        rows.append([f"row {i + 1}", *[_pm(cal.matrix[i, j], u.matrix[i, j])
                                       for j in range(3)], _pm(cal.offset[i], u.offset[i])])
    body = [f"<p>f = M · raw + B ({escape(cal.raw_units)} → {escape(cal.units)}), each entry "
            "± 1 σ:</p>", table(rows, ["", "M col 1", "M col 2", "M col 3",
                                        f"B ({cal.units})"], cls="small mono")]
    js = json.dumps(result.to_dict(), indent=1, default=_jsonable)
    body.append("<details><summary>The full result as JSON</summary>"
                f"<pre>{escape(js)}</pre></details>")
    return section("details", "Calibration matrix and offset", "".join(body))


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return str(x)


_READINGS = (("noise_density", "Noise density N", "/√Hz"),
             ("bias_instability", "Bias instability B", ""),
             ("random_walk", "Rate random walk K", "/√s"))


def noise_html(nd: Mapping[str, Any]) -> str:
    """The noise section: the Allan deviation figure and the IEEE-952 readings per axis."""
    fig = drawn(figures.allan_figure, dict(nd))
    units = str(nd.get("units", ""))
    scale, shown = _noise_units(units)
    axes = dict(nd["axes"])
    rows = []
    for key, name, suffix in _READINGS:
        cells = [f"{name} ({shown}{suffix})"]
        for ax in axes.values():
            v = ax.get(key)
            cells.append(f"{v * scale:.4g}" if isinstance(v, (int, float)) and np.isfinite(v)
                         else "not determined")
        rows.append(cells)
    body = [img(fig, "Allan deviation per axis"),
            table(rows, ["reading (IEEE Std 952)", *axes.keys()], cls="small")]
    fs = nd.get("fs")
    ns = nd.get("n_samples")
    ns_text = f"{ns:,}" if isinstance(ns, int) else str(ns or "the")
    body.append(f'<p class="muted">From {escape(ns_text)} samples at '
                f"{escape(f'{fs:g}' if isinstance(fs, (int, float)) else str(fs))} Hz. "
                "N is read on the −1/2 slope at τ = 1 s, B is the flat minimum / 0.664, "
                "K is read on the +1/2 slope at τ = 3 s.</p>")
    return section("noise", "Noise (Allan deviation)", "".join(body))


def _noise_units(units: str) -> tuple[float, str]:
    if units == "g":
        return 1e6, "µg"
    if units == "m/s^2":
        return 1e6 / STANDARD_GRAVITY, "µg"
    return 1.0, units
