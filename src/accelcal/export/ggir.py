r"""GGIR's coefficient CSV: one row of ``(x + offset) * scale + (T - mean.temp) *
temperature.offset`` per axis, in g (see `accelcal.ggir` for the model and the closest form
of a calibration GGIR cannot hold)."""

from __future__ import annotations

from pathlib import PurePath

import numpy as np

from .._errors import InputError, Notice
from ..ggir import from_ggir, parse_csv, to_csv, to_ggir
from ..model import Calibration

_CONVENTION = ("convention: GGIR's (x + offset) * scale + (T - mean.temp) * temperature.offset "
               "per axis in g (offset added BEFORE the scale)")


def _write_ggir(cal: Calibration, means: np.ndarray | None, temps: np.ndarray | None,
                source: str | None) -> tuple[str, float | None, list[Notice]]:
    """The CSV text, the loss (mg RMS, None when exact) and the warnings."""
    coef = to_ggir(cal, means, temps)
    name = "unknown" if not source else PurePath(source).name
    message = f"accelcal export (model {cal.model}); {_CONVENTION}"
    warnings: list[Notice] = []
    if name == "unknown":
        warnings.append(Notice(
            "filename is 'unknown': GGIR matches a row to its recording by file name; give "
            "source=... (the recording's path) or edit the filename column",
            kind="filename_unknown", fix="give source=..."))
    if not coef.exact:
        where = (f"the {len(means)} given still-period means" if means is not None
                 and len(means) >= 4 else "directions spread over the sphere")
        m = cal.matrix
        cross = np.any(np.abs(m - np.diag(np.diag(m))) > 1e-9 * np.abs(m).max())
        drift = cal.temperature is not None and np.any(cal.temperature.gain_tc != 0)
        why = " and ".join(w for w, on in (("cross-axis terms", cross),
                                           ("gain drift with temperature", drift)) if on)
        message += f"; closest GGIR form, {coef.loss_mg:.3g} mg RMS from the calibration"
        warnings.insert(0, Notice(
            f"GGIR holds one offset, one scale and one temperature offset per axis: the "
            f"calibration's {why or 'form'} cannot be held; the closest form is written, "
            f"{coef.loss_mg:.3g} mg RMS from the calibration over {where}",
            kind="cross_terms_dropped",
            fix="fit with ggir=True or model='gain' for an exact GGIR file"))
    text = to_csv([coef.row(name, {"QCmessage": message})])
    return text, None if coef.exact else coef.loss_mg, warnings


def _parse_ggir(text: str) -> Calibration:
    """The calibration of a one-recording GGIR coefficient table."""
    rows = {id(r): r for r in parse_csv(text).values()}
    if len(rows) != 1:
        raise InputError(
            f"the GGIR coefficient table holds {len(rows)} recordings' rows, not one: pick "
            "the row with accelcal.ggir.parse_csv(text)[name] and read it with from_ggir")
    return from_ggir(next(iter(rows.values())))
