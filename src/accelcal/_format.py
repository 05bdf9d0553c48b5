"""Numbers as people read them: the text of a fit's result, below the fit and the CLI.

One format per matrix (entries right-aligned in columns), units always named ("raw units"
where the file does not say), errors in the output units' natural unit (mg for g, mm/s^2 for
m/s^2). `accelcal.fit.CalibrationResult` prints `short` and `details` from here; the
command line prints `details` after which model and why (`accelcal.summary.format_result`).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from ._units import STANDARD_GRAVITY, convert, to_mg
from .model import Calibration

__all__ = [
    "column_spec", "describe", "describe_sigma", "details", "error_unit", "matrix_lines",
    "plus_minus", "raw_name", "short", "with_sigma"
]



def raw_name(units: str) -> str:
    """A raw unit as a person reads it ("raw units" where the file does not say)."""
    return "raw units" if units in ("unknown", "", None) else units


def error_unit(units: str) -> tuple[str, float]:
    """The natural unit of small errors in output `units` and its factor from mg."""
    return ("mg", 1.0) if units == "g" else ("mm/s^2", STANDARD_GRAVITY)




def describe(cal: Calibration) -> dict[str, np.ndarray]:
    """Physical reading of a calibration (canonical form): offsets in mg, scale errors in
    %, non-orthogonality in degrees (angle between the calibrated axes and the sensor's)."""
    c = replace(cal, temperature=None).canonical()  # the matrix and offset at T0
    r = c.matrix
    mg = to_mg(cal.units)
    cols = r / np.linalg.norm(r, axis=0)  # sensor axes in the calibrated frame
    ang = lambda i, j: np.rad2deg(np.arccos(np.clip(cols[:, i] @ cols[:, j], -1, 1)))  # noqa: E731
    unit_len = np.linalg.norm(r, axis=0)  # output units per raw unit along each sensor axis
    return {
        "offset_mg": c.offset * mg,
        "centre_raw": cal.centre,
        "sensitivity": unit_len,
        "non_orthogonality_deg": np.array([90 - ang(0, 1), 90 - ang(0, 2), 90 - ang(1, 2)]),
    }


_DESCRIBED = ("offset_mg", "centre_raw", "sensitivity", "non_orthogonality_deg")


def describe_sigma(cal: Calibration, sd_matrix: np.ndarray, sd_offset: np.ndarray
                   ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """`describe` of `cal` and the 1-sigma of each of its values.

    Propagated to first order (central differences of `describe`, one matrix or offset
    entry at a time, by its 1-sigma `sd_matrix` (3, 3) or `sd_offset` (3,), output units);
    the correlations between the entries are neglected.
    """
    base = replace(cal, temperature=None)

    def q(m: np.ndarray, b: np.ndarray) -> np.ndarray:
        dd = describe(replace(base, matrix=m, offset=b))
        return np.concatenate([dd[k] for k in _DESCRIBED])

    p0 = np.concatenate([base.matrix.ravel(), base.offset])
    sd = np.nan_to_num(np.concatenate([np.ravel(sd_matrix), np.ravel(sd_offset)]))
    q0 = q(base.matrix, base.offset)
    var = np.zeros_like(q0)
    for k in np.flatnonzero(sd > 0):
        step = np.zeros(12)
        step[k] = sd[k]
        hi, lo = p0 + step, p0 - step
        dq = (q(hi[:9].reshape(3, 3), hi[9:]) - q(lo[:9].reshape(3, 3), lo[9:])) / 2
        var += dq * dq
    split = lambda a: dict(zip(_DESCRIBED, np.split(a, 4), strict=True))  # noqa: E731
    return split(q0), split(np.sqrt(var))


def plus_minus(v: float, s: float, signed: bool = True, sep: str = " ± ") -> str:
    """``v ± s`` with s to two significant digits and v to the same decimal place.

    >>> plus_minus(35.6123, 0.0561), plus_minus(4076.96, 0.45, signed=False)
    ('+35.612 ± 0.056', '4076.96 ± 0.45')
    >>> plus_minus(0.0, 0.0), plus_minus(-6.5296, 0.4012, sep=" +- ")
    ('0', '-6.53 +- 0.40')
    """
    sign = "+" if signed else ""
    if not np.isfinite(v):
        return "n/a"
    if not (np.isfinite(s) and s > 0):
        return "0" if v == 0 else f"{v:{sign}.4g}"
    dec = int(min(8, max(0, 1 - math.floor(math.log10(s)))))
    return f"{v:{sign}.{dec}f}{sep}{s:.{dec}f}"


def _cells(values: np.ndarray, spec: str, fixed: np.ndarray | None = None) -> list[str]:
    out = [format(float(v), spec) for v in np.ravel(values)]
    if fixed is not None:
        out = ["-" if f else s for s, f in zip(out, np.ravel(fixed), strict=True)]
    return out


def _spec(values: np.ndarray, digits: int = 7) -> str:
    """One format for all of `values`: fixed point when their size allows, else scientific."""
    big = float(np.max(np.abs(values))) if np.size(values) else 0.0
    if big == 0.0 or 1e-2 <= big < 1e4:
        decimals = max(digits - 1 - int(np.floor(np.log10(big))) if big else digits - 1, 1)
        return f".{decimals}f"
    return f".{digits - 1}e"


def column_spec(values: Any, digits: int = 6) -> str:
    """One format for a column of a table: fixed point with the decimals that give its
    largest value `digits` significant digits (none for large whole numbers), scientific
    only where fixed point cannot show the magnitude (below 1e-6 or from 1e12).

    >>> [format(v, column_spec([0.951, -0.949598, 0.01])) for v in (0.951, -0.949598)]
    ['0.951000', '-0.949598']
    >>> column_spec([32292.0, 36350.7]), column_spec([4.127e-3, 3.97e-3], digits=4)
    ('.1f', '.6f')
    """
    v = np.abs(np.asarray(values, dtype=float))
    v = v[np.isfinite(v)]
    big = float(v.max()) if v.size else 0.0
    if big == 0.0:
        return f".{digits - 1}f"
    if not 1e-6 <= big < 1e12:
        return f".{digits - 1}e"
    return f".{max(digits - 1 - int(np.floor(np.log10(big))), 0)}f"


def matrix_lines(value: np.ndarray, sigma: np.ndarray | None = None,
                 fixed: np.ndarray | None = None) -> list[str]:
    """Rows of a (3, 3) matrix (and its 1-sigma beside it), each column right-aligned, one
    format per matrix; entries the model does not fit (`fixed`) read "-" in the sigma."""
    v = _cells(value, _spec(value))
    s = _cells(sigma, ".1e", fixed) if sigma is not None else None
    wv = max(map(len, v))
    lines = []
    for i in range(3):
        row = "  ".join(c.rjust(wv) for c in v[3 * i: 3 * i + 3])
        if s is not None:
            ws = max(map(len, s))
            row += "   +- " + "  ".join(c.rjust(ws) for c in s[3 * i: 3 * i + 3])
        lines.append(row)
    return lines


def _vector(value: np.ndarray, spec: str | None = None) -> str:
    cells = _cells(value, spec or _spec(value))
    w = max(map(len, cells))
    return "[" + "  ".join(c.rjust(w) for c in cells) + "]"


def _fmt(x: float | None, factor: float = 1.0) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x * factor:.3f}"


def _periods(n: int) -> str:
    return f"{n} still period{'' if n == 1 else 's'}"


def short(res: Any) -> str:
    """A few lines: the verdict, the error after, the matrix and the offsets."""
    cal, d = res.calibration, res.diagnostics
    eu, f = error_unit(cal.units)
    m = matrix_lines(cal.matrix)
    return "\n".join([
        f"CalibrationResult: {res.status.value} - {cal.model} model, {_periods(d.n_periods)}, "
        f"norm error {_fmt(d.rms_after_mg, f)} {eu} RMS after",
        f"f = M @ raw + B  ({raw_name(cal.raw_units)} -> {cal.units})",
        "M = " + m[0], *("    " + r for r in m[1:]),
        f"B = {_vector(cal.offset)} {cal.units}",
        "(.details() for the uncertainties and diagnostics)",
    ])


def details(res: Any) -> str:
    """The result of a fit as a few aligned lines (what `accelcal calibrate` prints, after
    which model and why: `accelcal.summary.format_result`)."""
    cal, u, d = res.calibration, res.uncertainty, res.diagnostics
    unit = cal.units
    eu, f = error_unit(unit)
    fixed = (u.matrix == 0) & (cal.matrix == 0)
    lines = [
        f"model {cal.model} ({d.solver}, loss {d.loss}): {res.status.value} - {res.message}",
        f"still periods used: {d.n_periods} ({d.n_samples} samples), "
        f"distinct orientations: {d.coverage.distinct}",
        f"norm error RMS: before {_fmt(d.rms_before_mg, f)} {eu}, after "
        f"{_fmt(d.rms_after_mg, f)} {eu} (extra scatter {_fmt(d.scatter_mg, f)} {eu}); "
        f"held-out {_fmt(d.held_out_mg, f)} {eu}",
        f"GGIR's error (mean | |f| - g |): before {_fmt(d.mean_abs_before_mg, f)} {eu}, after "
        f"{_fmt(d.mean_abs_after_mg, f)} {eu}, over {d.hours_still:.2f} h of still data",
        f"f = M @ raw + B   ({raw_name(cal.raw_units)} -> {unit}, gravity {cal.gravity:.6g} "
        f"{unit})",
    ]
    m = matrix_lines(cal.matrix, u.matrix, fixed)
    lines += ["M = " + m[0], *("    " + r for r in m[1:])]
    spec = ".1e"
    lines.append(f"B = {_vector(cal.offset)}   +- {_vector(u.offset, spec)} {unit}")
    if cal.temperature is not None:
        t = cal.temperature
        gain = (f"gain drift {_vector(t.gain_tc * 100, '.5f')} %/degC"
                if u.gain_tc is not None else "no gain drift fitted")
        lines.append(f"temperature terms about T0 = {t.t0:.2f} degC: offset drift "
                     f"{_vector(t.offset_tc * to_mg(unit) * f, '.4f')} {eu}/degC, {gain}")
    lines += _physical(cal, u)
    lines += [f"warning: {w}" for w in res.warnings]
    return "\n".join(lines)


def _pairs(names: Any, values: np.ndarray, sigmas: np.ndarray) -> str:
    """"x -6.53 +- 0.40, y +12.95 +- 0.39, ..." (`plus_minus` of each value)."""
    return ", ".join(f"{n} {plus_minus(float(v), float(s), sep=' +- ')}"
                     for n, v, s in zip(names, values, sigmas, strict=True))


def _physical(cal: Calibration, u: Any) -> list[str]:
    """The calibration in physical terms (canonical frame), each value +- its 1-sigma: the
    offsets in the natural error unit (mg for g) and the scale errors in % (for raw counts:
    the zero-g reading and the sensitivity, as vectors), and the axes' non-orthogonality."""
    val, sig = describe_sigma(cal, u.matrix, u.offset)
    eu, f = error_unit(cal.units)
    if cal.model in ("sphere", "gain"):
        angles = f"non-orthogonality (deg): not fitted by the {cal.model} model"
    else:
        angles = "non-orthogonality (deg): " + _pairs(
            ("x-y", "x-z", "y-z"), val["non_orthogonality_deg"], sig["non_orthogonality_deg"])
    if cal.raw_units in ("g", "m/s^2"):
        per = (convert(cal.units, cal.raw_units) or 1.0)
        offsets = _pairs("xyz", val["offset_mg"] * f, sig["offset_mg"] * f)
        scale = _pairs("xyz", (val["sensitivity"] * per - 1) * 100,
                       sig["sensitivity"] * per * 100)
        return [f"offsets ({eu}, canonical): {offsets}", f"scale errors (%): {scale}", angles]
    raw = raw_name(cal.raw_units)
    sens = 1 / val["sensitivity"]
    return [f"zero-g reading {_vector(val['centre_raw'], '.2f')} +- "
            f"{_vector(sig['centre_raw'], '.2f')} {raw}; sensitivity {_vector(sens, '.2f')} "
            f"+- {_vector(sig['sensitivity'] * sens**2, '.2f')} {raw} per {cal.units}",
            angles]


def with_sigma(value: float, sigma: float, *, sign: bool = False) -> str:
    """``value +- sigma`` to the decimals of the sigma's second significant digit (the value
    alone, to 6 significant digits, when the sigma is not a positive number).

    >>> with_sigma(32771.5318, 0.7012), with_sigma(0.1234, 0.0084, sign=True)
    ('32771.53 +- 0.70', '+0.1234 +- 0.0084')
    >>> with_sigma(48.0123, 0.0213), with_sigma(3.0, 0.0)
    ('48.012 +- 0.021', '3')
    """
    if not (math.isfinite(sigma) and sigma > 0):
        return f"{value:{'+' if sign else ''}.6g}"
    d = max(1 - math.floor(math.log10(sigma)), 0)
    return f"{value:{'+' if sign else ''}.{d}f} +- {sigma:.{d}f}"
