"""Plain-text tables for people: the result of a fit, the still periods, the demo."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ._clock import instant_text
from ._explain import model_choice
from ._format import column_spec, describe, details, raw_name
from ._units import POSE_NAMES
from .still import StillPeriods

if TYPE_CHECKING:
    from .fit import CalibrationResult
    from .simulate import Simulation

__all__ = ["demo_parameters", "describe", "format_demo", "format_result", "format_still"]


def format_result(res: CalibrationResult) -> str:
    """The result of a fit as a few aligned lines, what `accelcal calibrate` prints: the
    verdict, then which model and why (`accelcal._explain.model_choice`: what the model
    fits, whether the still periods determine each parameter, how well the cross-axis terms
    are known, the temperature decision), then every figure of `CalibrationResult.details`
    (the offsets in mg with their 1-sigma beside them).
    """
    first, *rest = details(res).splitlines()
    why = [f"  {label}: {text}" for label, text in model_choice(res)]
    return "\n".join([first, *why, *rest])


def format_still(p: StillPeriods, metadata: Mapping[str, Any] | None = None) -> str:
    """The still periods as a table.

    Times that are dates (seconds since 1970) are shown as the clock tells them, with its
    offset, from the recording's `metadata` (``zone``, ``time_is_local``: a device's clock in
    its zone, on the offset of its first reading ``p.info["first_time"]``, epoch seconds in
    the zone given or UTC; `accelcal._clock.instant_text`), each period by its start and its
    length; other times (seconds since the start) as they are.
    """
    unit = raw_name(p.units)
    floor = p.info.get("noise_floor", float("nan"))
    head = (f"{len(p)} still period{'' if len(p) == 1 else 's'} (threshold "
            f"{p.threshold:.4g} {unit}, noise floor {floor:.4g} {unit})")
    meta = metadata or {}
    dated = len(p) > 0 and instant_text(float(p.t_start[0])) is not None
    if dated:
        local = bool(meta.get("time_is_local"))
        zone = None if not meta.get("zone") else str(meta["zone"])
        first = p.info.get("first_time")  # a device clock's offset is that of its first
        first = float(p.t_start[0]) if first is None else float(first)  # reading
        width = len(_clock(p.t_start[0], local, zone, first))
        if local and zone is None:
            head += "; times on the device's clock, its zone not stated"
    means, std = _column(p.mean, 6, 12), _column(np.max(p.std, axis=1), 4, 11)
    wm, ws = (len(c.flat[0]) if c.size else w for c, w in ((means, 12), (std, 11)))
    names = " ".join(f"mean_{a}".rjust(wm) for a in "xyz") + f" {'std_max':>{ws}}  pose"
    if dated:
        rows = [head, f"   #  {'start':<{width}}  length s      n {names}"]
    else:
        rows = [head, f"   #    t_start     t_stop      n {names}"]
    for i in range(len(p)):
        pose = POSE_NAMES[p.pose[i]] if p.pose[i] >= 0 else ""
        if dated:
            span = (f"{_clock(p.t_start[i], local, zone, first):<{width}}  "
                    f"{p.t_stop[i] - p.t_start[i]:8.2f}")
        else:
            span = f"{p.t_start[i]:10.2f} {p.t_stop[i]:10.2f}"
        rows.append(f"{i:4d} {' ' if dated else ''}{span} {p.n[i]:6d} "
                    + " ".join(means[i]) + f" {std[i]}  {pose}")
    return "\n".join(rows)


def _column(values: np.ndarray, digits: int, width: int) -> np.ndarray:
    """The cells of a column of numbers (or of a (k, 3) block: one format for its three
    columns, as they read the same axes), in one format (`column_spec`), right-aligned to
    one width of at least `width`."""
    spec = column_spec(values, digits)
    cells = np.array([format(float(v), spec) for v in np.ravel(values)], dtype=object)
    w = max([width, *map(len, cells)])
    return np.array([c.rjust(w) for c in cells], dtype=object).reshape(np.shape(values))


def _clock(t: float, local: bool, zone: str | None, first: float | None = None) -> str:
    text = instant_text(float(t), local=local, zone=zone, sep=" ", timespec="milliseconds",
                        first=first)
    return text or ""


def format_demo(sim: Simulation, res: CalibrationResult) -> str:
    """A simulated session's calibration beside its truth (what `accelcal demo` prints).

    Parameters
    ----------
    sim : Simulation
        The session, with its true calibration (`accelcal.simulate.lab_session`).
    res : CalibrationResult
        The calibration of ``sim.recording`` (`accelcal.calibrate`).
    """
    r = sim.recording
    out = [
        f"accelcal demo: a simulated hand-placed lab session, {len(sim.still)} poses, "
        f"{len(r)} samples at {r.fs:g} Hz, raw units {r.units}",
        "",
        format_result(res),
        "",
        "true vs estimated (canonical triangular form, f = R raw + b):",
        "            true            estimated        error / sigma",
    ]
    for nm, t, e, sigma in demo_parameters(sim, res):
        pad = " " if nm.startswith("b_") else ""
        out.append(f"  {nm}  {pad}{t: .9g}  {e: .9g}   {_ratio(e - t, sigma)}")
    out += ["", "norms of the first still periods (g): before (raw as read) | after | truth"]
    f = res.calibration.apply(res.still.mean[:6])
    for m, fi in zip(res.still.mean[:6], f, strict=True):
        out.append(f"  {np.linalg.norm(m):12.6g} | {np.linalg.norm(fi):.6f} | 1.000000")
    return "\n".join(out)


def demo_parameters(sim: Simulation, res: CalibrationResult
                    ) -> list[tuple[str, float, float, float]]:
    """(name, true, estimated, 1-sigma) of each parameter of the canonical triangular form
    (``R_xx`` ... ``R_zz``, ``b_x`` ... ``b_z``) of a simulated session's calibration."""
    est, true = res.calibration.canonical(), sim.truth.canonical()
    su = res.uncertainty
    idx = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
    rows = [(f"R_{'xyz'[i]}{'xyz'[j]}", float(true.matrix[i, j]), float(est.matrix[i, j]),
             float(su.matrix[i, j])) for i, j in idx]
    return rows + [(f"b_{ax}", float(true.offset[k]), float(est.offset[k]),
                    float(su.offset[k])) for k, ax in enumerate("xyz")]


def _ratio(err: float, sigma: float) -> str:
    return f"{err: .2e} ({err / sigma: .1f} sigma)" if sigma > 0 else f"{err: .2e}"
