"""Plain-text tables for people: the result of a fit, the still periods, the demo."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .fit import CalibrationResult
from .model import Calibration
from .still import POSE_NAMES, StillPeriods

__all__ = ["demo_text", "describe", "format_result", "format_still"]


def _mg_per_unit(units: str) -> float:
    return 1000.0 if units == "g" else 1000.0 / 9.80665


def describe(cal: Calibration) -> dict[str, np.ndarray]:
    """Physical reading of a calibration (canonical form): offsets in mg, scale errors in
    %, non-orthogonality in degrees (angle between the calibrated axes and the sensor's)."""
    c = replace(cal, temperature=None).canonical()  # the matrix and offset at T0
    r = c.matrix
    mg = _mg_per_unit(cal.units)
    cols = r / np.linalg.norm(r, axis=0)  # sensor axes in the calibrated frame
    ang = lambda i, j: np.rad2deg(np.arccos(np.clip(cols[:, i] @ cols[:, j], -1, 1)))  # noqa: E731
    unit_len = np.linalg.norm(r, axis=0)  # output units per raw unit along each sensor axis
    return {
        "offset_mg": c.offset * mg,
        "centre_raw": cal.centre,
        "sensitivity": unit_len,
        "non_orthogonality_deg": np.array([90 - ang(0, 1), 90 - ang(0, 2), 90 - ang(1, 2)]),
    }


def format_result(res: CalibrationResult) -> str:
    """The result of a fit as a few aligned lines."""
    cal, u, d = res.calibration, res.uncertainty, res.diagnostics
    unit = cal.units
    lines = [
        f"model {cal.model} ({d.solver}, loss {d.loss}): {res.status.value} - {res.message}",
        f"still periods used: {d.n_periods} ({d.n_samples} samples), "
        f"distinct orientations: {d.coverage.distinct}",
        f"norm error RMS: before {_fmt(d.rms_before_mg)} mg, after {_fmt(d.rms_after_mg)} mg "
        f"(extra scatter {_fmt(d.scatter_mg)} mg); held-out {_fmt(d.held_out_mg)} mg",
        f"GGIR's error (mean | |f| - g |): before {_fmt(d.mean_abs_before_mg)} mg, after "
        f"{_fmt(d.mean_abs_after_mg)} mg, over {d.hours_still:.2f} h of still data",
        f"f = M @ raw + B   ({cal.raw_units} -> {unit}, gravity {cal.gravity:.6g} {unit})",
        "M =                                          +- 1 sigma",
    ]
    for i in range(3):
        row = "  ".join(f"{v: .7g}" for v in cal.matrix[i])
        err = "  ".join(f"{v:.2g}" for v in u.matrix[i])
        lines.append(f"  [{row}]   [{err}]")
    b = "  ".join(f"{v: .7g}" for v in cal.offset)
    be = "  ".join(f"{v:.2g}" for v in u.offset)
    lines.append(f"B = [{b}]   +- [{be}] {unit}")
    if cal.temperature is not None:
        t = cal.temperature
        gain = f"gain drift {np.round(t.gain_tc * 100, 5)} %/degC" \
            if u.gain_tc is not None else "no gain drift fitted"
        lines.append(f"temperature terms about T0 = {t.t0:.2f} degC: offset drift "
                     f"{np.round(t.offset_tc * _mg_per_unit(unit), 4)} mg/degC, {gain}")
    ph = describe(cal)
    angles = f"non-orthogonality xy/xz/yz {np.round(ph['non_orthogonality_deg'], 3)} deg"
    if cal.raw_units in ("g", "m/s^2"):
        lines.append(f"offsets (canonical) {np.round(ph['offset_mg'], 2)} mg; scale errors "
                     f"{np.round((ph['sensitivity'] * _raw_per_out(cal) - 1) * 100, 3)} %; "
                     + angles)
    else:
        lines.append(f"zero-g reading {np.round(ph['centre_raw'], 2)} {cal.raw_units}; "
                     f"sensitivity {np.round(1 / ph['sensitivity'], 2)} {cal.raw_units}/{unit}; "
                     + angles)
    for w in res.warnings:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def _raw_per_out(cal: Calibration) -> float:
    """Raw units per output unit of an ideal sensor (1 for g -> g)."""
    table = {("g", "m/s^2"): 1 / 9.80665, ("m/s^2", "g"): 9.80665}
    return table.get((cal.raw_units, cal.units), 1.0)


def _fmt(x: float) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.3f}"


def format_still(p: StillPeriods) -> str:
    """The still periods as a table."""
    head = (f"{len(p)} still periods (threshold {p.threshold:.4g} {p.units}, noise floor "
            f"{p.info.get('noise_floor', float('nan')):.4g})")
    rows = [head, "   #    t_start     t_stop      n       mean_x       mean_y       mean_z"
                  "     std_max  pose"]
    for i in range(len(p)):
        pose = POSE_NAMES[p.pose[i]] if p.pose[i] >= 0 else ""
        rows.append(
            f"{i:4d} {p.t_start[i]:10.2f} {p.t_stop[i]:10.2f} {p.n[i]:6d} "
            + " ".join(f"{v:12.6g}" for v in p.mean[i])
            + f" {np.max(p.std[i]):11.4g}  {pose}")
    return "\n".join(rows)


def demo_text(units: str = "g", seed: int = 2020) -> str:
    """Simulate a lab session, calibrate it and compare with the truth (`accelcal demo`)."""
    import warnings

    from ._errors import AccelcalWarning
    from .pipeline import calibrate
    from .simulate import lab_session, random_sensor

    rng = np.random.default_rng(seed)
    sensor = random_sensor(units, rng=rng)
    sim = lab_session(sensor, n_poses=24, rng=rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        res = calibrate(sim.recording)
    est, true = res.calibration.canonical(), sim.truth.canonical()
    r = sim.recording
    out = [
        f"accelcal demo: a simulated hand-placed lab session, {len(sim.still)} poses, "
        f"{len(r)} samples at {r.fs:g} Hz, raw units {units}",
        "",
        format_result(res),
        "",
        "true vs estimated (canonical triangular form, f = R raw + b):",
        "            true            estimated        error / sigma",
    ]
    su = res.uncertainty
    names = ["R_xx", "R_xy", "R_xz", "R_yy", "R_yz", "R_zz"]
    idx = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
    for nm, (i, j) in zip(names, idx, strict=True):
        e, t = est.matrix[i, j], true.matrix[i, j]
        out.append(f"  {nm}  {t: .9g}  {e: .9g}   {_ratio(e - t, su.matrix[i, j])}")
    for k, ax in enumerate("xyz"):
        e, t = est.offset[k], true.offset[k]
        out.append(f"  b_{ax}   {t: .9g}  {e: .9g}   {_ratio(e - t, su.offset[k])}")
    out += ["", "norms of the first still periods (g): before (raw as read) | after | truth"]
    f = res.calibration.apply(res.still.mean[:6])
    for m, fi in zip(res.still.mean[:6], f, strict=True):
        out.append(f"  {np.linalg.norm(m):12.6g} | {np.linalg.norm(fi):.6f} | 1.000000")
    return "\n".join(out)


def _ratio(err: float, sigma: float) -> str:
    return f"{err: .2e} ({err / sigma: .1f} sigma)" if sigma > 0 else f"{err: .2e}"
