"""Why a fit came out as it did, in words: the model and what it fits, whether the still
periods determine each of its parameters (their dilution of precision), how well the
cross-axis terms are known, and the temperature decision.

`model_choice` reads it all from a `CalibrationResult` (its diagnostics, uncertainty,
`temperature_choice` and `cross_axis_choice`), never from the words of its message; the text summary
(`accelcal.summary.format_result`) and the HTML report render the same rows.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._format import describe_sigma, error_unit
from .estimate import DOP_GEOMETRY, DOP_REFUSED

__all__ = ["DOP_GEOMETRY", "DOP_REFUSED", "model_choice", "parameter_word"]


_WHAT = {"sphere": "offsets and one common gain",
         "gain": "offsets and a gain per axis",
         "triangular": "offsets, gains and cross-axis terms",
         "full": "offsets, gains, cross-axis terms and the mounting rotation"}
_KINDS = ("offset", "common gain", "gain", "cross-axis", "offset drift", "gain drift")


def parameter_word(name: str) -> str:
    """A fitted parameter's name as a person reads it.

    >>> [parameter_word(n) for n in ("B_x", "M_yy", "M_xz", "M_s", "Bt_z", "kt_y")]
    ['offset x', 'gain y', 'cross-axis x-z', 'common gain', 'offset drift z', 'gain drift y']
    """
    return " ".join(w for w in _parts(name) if w)


def _parts(name: str) -> tuple[str, str]:
    """(The kind of parameter, its axes): ("cross-axis", "x-z") for "M_xz"."""
    kind, _, axes = name.partition("_")
    if kind == "M":
        if len(axes) != 2:
            return "common gain", ""
        return ("gain", axes[0]) if axes[0] == axes[1] else ("cross-axis", f"{axes[0]}-{axes[1]}")
    return {"B": "offset", "Bt": "offset drift", "kt": "gain drift"}.get(kind, kind), axes


def model_choice(res: Any) -> list[tuple[str, str]]:
    """(Label, sentence) rows on the model of `res` (a `CalibrationResult`) and why.

    The rows: ``model`` (what it fits), ``determined`` (whether the still periods determine
    every parameter by their geometry: dilution of precision up to 30, or only through
    their low scatter, up to 100), ``cross-axis terms`` (their largest 1-sigma, in degrees,
    with the gain model's held-out error and offsets beside them; or that the model does
    not fit them, and why), ``dilution of precision`` (each parameter's), and
    ``temperature`` (the decision and its reason).
    """
    cal, d = res.calibration, res.diagnostics
    names = tuple(res.uncertainty.names) or tuple(d.dop)
    n_params = len(names)
    n_temp = sum(1 for k in names if k.startswith(("Bt_", "kt_")))
    temp = f", + {n_temp} temperature terms" if n_temp else ""
    rows = [("model", f"{cal.model}, which fits {_WHAT.get(cal.model, cal.model)} "
                      f"({n_params - n_temp} parameters{temp})")]
    rows.append(("determined", _determined(d, n_params)))
    rows.append(("cross-axis terms", _cross_axis(res)))
    if d.dop:
        rows.append(("dilution of precision", _dilutions(d.dop)))
    rows.append(("temperature", _temperature(res)))
    return rows


def _periods(d: Any) -> str:
    n = d.n_periods
    return (f"the {n} still period{'' if n == 1 else 's'} in {d.coverage.distinct} distinct "
            "orientations")


def _determined(d: Any, n_params: int) -> str:
    dop = {k: float(v) for k, v in d.dop.items()}
    if not dop:
        return f"fitted to {_periods(d)} (no dilution of precision recorded)"
    worst = max(dop, key=dop.get)
    weak = [k for k, v in dop.items() if not v <= DOP_GEOMETRY]
    if not weak:
        return (f"all {n_params} parameters, by the geometry of {_periods(d)} (worst dilution "
                f"of precision {_dop_text(dop[worst])}, {parameter_word(worst)}; up to "
                f"{DOP_GEOMETRY:.0f} the poses alone determine a parameter)")
    names = ", ".join(f"{parameter_word(k)} ({_dop_text(dop[k])})" for k in weak)
    them = "it" if len(weak) == 1 else "them"
    return (f"{n_params - len(weak)} of {n_params} parameters by the geometry of "
            f"{_periods(d)}; {names} only through the periods' low scatter (dilution of "
            f"precision over {DOP_GEOMETRY:.0f}: the poses leave {them} weakly constrained)")


def _cross_axis(res: Any) -> str:
    cal, d = res.calibration, res.diagnostics
    choice = getattr(res, "cross_axis_choice", None)
    if cal.model in ("sphere", "gain"):
        if choice is not None and not choice.fitted:
            return f"not fitted: {choice.text(cal.units)}; the gain model is fitted"
        return (f"not fitted: the {cal.model} model takes the axes as orthogonal (the "
                "triangular model fits them)")
    _, sig = describe_sigma(cal, res.uncertainty.matrix, res.uncertainty.offset)
    s = float(np.max(sig["non_orthogonality_deg"]))
    text = (f"determined to {s:.2g} degree (1 sigma, the worst of x-y, x-z and y-z) from "
            f"{d.n_periods} still periods")
    if choice is None or not np.isfinite(choice.held_out_gain_mg):
        return text
    eu, f = error_unit(cal.units)
    shift = ", ".join(f"{v * f:+.1f}" for v in choice.offset_shift_mg)
    text += (f"; without them the gain model's held-out error is "
             f"{choice.held_out_gain_mg * f:.3g} {eu} (against {choice.held_out_mg * f:.3g} "
             f"{eu}) and its offsets differ by ({shift}) {eu}")
    if choice.moves_offsets:
        pred = ", ".join(f"{v * f:+.1f}" for v in choice.predicted_shift_mg)
        text += (f": the terms correlate with the offsets over these still periods' "
                 f"directions ({choice.pair[0]} with {choice.pair[1]} "
                 f"{choice.correlation:+.2f}; the covariance predicts ({pred}) {eu})")
    return text


def _dilutions(dop: dict[str, float]) -> str:
    groups: dict[str, list[str]] = {}
    for name, v in dop.items():
        kind, axes = _parts(name)
        groups.setdefault(kind, []).append(f"{axes} {_dop_text(v)}".strip())
    order = [k for k in _KINDS if k in groups] + [k for k in groups if k not in _KINDS]
    text = "; ".join(f"{kind} {', '.join(groups[kind])}" for kind in order)
    return (f"{text} (1-3 good, over {DOP_GEOMETRY:.0f} weak, over {DOP_REFUSED:.0f} "
            "refused)")


def _dop_text(v: float) -> str:
    return "n/a" if not np.isfinite(v) else (f"{v:.1f}" if v < 10 else f"{v:.0f}")


def _temperature(res: Any) -> str:
    choice = getattr(res, "temperature_choice", None)
    fitted = res.calibration.temperature is not None
    head = "temperature terms fitted" if fitted else "no temperature terms"
    return head if choice is None else f"{head}: {choice.text(res.calibration.units)}"
