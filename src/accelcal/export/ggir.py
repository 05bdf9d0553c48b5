r"""GGIR's coefficient CSV: one row of ``(x + offset) * scale + (T - mean.temp) *
temperature.offset`` per axis, in g (see `accelcal.ggir`: a calibration of another form gets
GGIR's form fitted anew on its still periods, never a projection)."""

from __future__ import annotations

from pathlib import PurePath

import numpy as np

from .._errors import InputError, Notice
from .._hints import Hint, hinted
from ..ggir import from_ggir, parse_csv, to_csv, to_ggir
from ..model import Calibration

_CONVENTION = ("convention: GGIR's (x + offset) * scale + (T - mean.temp) * temperature.offset "
               "per axis in g (offset added BEFORE the scale)")


def _write_ggir(cal: Calibration, means: np.ndarray | None, temps: np.ndarray | None,
                source: str | None) -> tuple[str, float | None, list[Notice]]:
    """The CSV text, the loss (mg of mean | |f| - g | beyond the calibration's; None when
    exact) and the warnings."""
    coef = to_ggir(cal, means, temps)
    name = "unknown" if not source else PurePath(source).name
    message = f"accelcal export (model {cal.model}); {_CONVENTION}"
    warnings: list[Notice] = []
    if name == "unknown":
        warnings.append(Notice(
            "filename is 'unknown': GGIR matches a row to its recording by file name; give "
            "source=... (the recording's path) or edit the filename column",
            kind="filename_unknown", fix="give source=..."))
    facts: dict[str, object] = {}
    if coef.periods:
        facts = {"cal.error.start": coef.error_start_mg / 1000.0,
                 "cal.error.end": coef.error_end_mg / 1000.0}
        message += (f"; cal.error over the calibration's {coef.periods} still periods (not "
                    "GGIR's 10-s windows)")
    if not coef.exact:
        m = cal.matrix
        cross = np.any(np.abs(m - np.diag(np.diag(m))) > 1e-9 * np.abs(m).max())
        drift = cal.temperature is not None and np.any(cal.temperature.gain_tc != 0)
        why = " and ".join(w for w, on in (("cross-axis terms", cross),
                                           ("gain drift with temperature", drift)) if on)
        message += (f"; GGIR's form fitted by GGIR's method on those periods: it leaves "
                    f"{coef.error_end_mg:.3g} mg where the calibration leaves "
                    f"{coef.reference_mg:.3g} mg")
        warnings.insert(0, Notice(
            f"GGIR holds one offset, one scale and one temperature offset per axis: the "
            f"calibration's {why or 'form'} cannot be held, so GGIR's form was fitted anew "
            f"(GGIR's method) on the calibration's {coef.periods} still periods; it leaves "
            f"{coef.error_end_mg:.3g} mg mean | |f| - g | there, {coef.loss_mg:+.3g} mg against "
            f"the calibration's {coef.reference_mg:.3g} mg",
            kind="cross_terms_dropped",
            fix=hinted("fit with ", Hint("ggir", True), " or ", Hint("model", "gain"),
                       " for an exact GGIR file")))
    text = to_csv([coef.row(name, {**facts, "QCmessage": message})])
    return text, None if coef.exact else coef.loss_mg, warnings


def _parse_ggir(text: str) -> Calibration:
    """The calibration of a one-recording GGIR coefficient table."""
    rows = {id(r): r for r in parse_csv(text).values()}
    if len(rows) != 1:
        raise InputError(
            f"the GGIR coefficient table holds {len(rows)} recordings' rows, not one: pick "
            "the row with accelcal.ggir.parse_csv(text)[name] and read it with from_ggir")
    return from_ggir(next(iter(rows.values())))
