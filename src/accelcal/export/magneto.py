r"""Magneto's form of a magnetometer calibration: the combined bias `b` and the correction
matrix :math:`A^{-1}`, applied as :math:`m = A^{-1} (r - b)`.

Magneto (Merayo's ellipsoid fit, as its users apply it to hard and soft iron) prints "Combined
bias (b)" (raw units) and "Correction for combined scale factors, misalignments, and soft iron
(A^-1)"; accelcal's :math:`m = M_m r + B_m` is exactly :math:`b = -M_m^{-1} B_m` (the hard
iron, `MagCalibration.hard_iron`) and :math:`A^{-1} = M_m`, symmetric in the symmetric frame
(Magneto's own) and whole in the accelerometer's axes. The file holds both blocks as Magneto
prints them, ``#`` comments with the units before; `_parse_magneto` reads them back.
"""

from __future__ import annotations

import json
import re
from typing import TYPE_CHECKING, Any

import numpy as np

from .._errors import InputError
from ._common import _Draft

if TYPE_CHECKING:
    from ..mag.model import MagCalibration

_MAG_META = "accelcal-mag-meta:"
_BIAS = "Combined bias (b):"
_AINV = "Correction for combined scale factors, misalignments, and soft iron (A^-1):"
_NUMBER = r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?"


def _write_magneto(mag: MagCalibration) -> _Draft:
    """Magneto's b and A^-1 blocks of `mag`, with its units as comments."""
    notes = [
        "accelcal magnetometer calibration in Magneto's form.",
        f"convention: corrected = A^-1 @ (raw - b); b in raw units ({mag.raw_units}), corrected "
        f"in {mag.units} (|corrected| = {mag.field:g} {mag.units}); frame {mag.frame}.",
        f"{_MAG_META} " + json.dumps({"units": mag.units, "raw_units": mag.raw_units,
                                      "field": mag.field, "frame": mag.frame}),
    ]

    def row(values: Any) -> str:
        return " " + " ".join(f"{float(x): .12g}" for x in values)

    body = "\n".join([_BIAS, row(mag.hard_iron), "", _AINV,
                      *(row(r) for r in mag.matrix)]) + "\n"
    return _Draft(notes, body)


def _parse_magneto(text: str) -> MagCalibration:
    """The `MagCalibration` of Magneto's b and A^-1 blocks (units from the accelcal comment,
    else raw)."""
    from ..mag.model import MagCalibration

    if not isinstance(text, str) or _BIAS not in text or "(A^-1):" not in text:
        raise InputError("not Magneto's form: a 'Combined bias (b):' block with 3 numbers and "
                         "an '(A^-1):' block with 9 are needed")
    bias_text = text.split(_BIAS, 1)[1].split("(A^-1):", 1)[0]
    ainv_text = text.split("(A^-1):", 1)[1]
    b = [float(x) for x in re.findall(_NUMBER, _data(bias_text))]
    a = [float(x) for x in re.findall(_NUMBER, _data(ainv_text))]
    if len(b) != 3 or len(a) != 9:
        raise InputError(f"Magneto's form needs 3 numbers of b and 9 of A^-1, got {len(b)} "
                         f"and {len(a)}")
    m = re.search(r"accelcal-mag-meta:\s*(\{.*\})", text)
    meta = json.loads(m.group(1)) if m is not None else {}
    meta = meta if isinstance(meta, dict) else {}
    ainv = np.reshape(a, (3, 3))
    return MagCalibration(ainv, -ainv @ np.array(b), meta.get("units", "raw"),
                          meta.get("raw_units", "unknown"), meta.get("field", 1.0),
                          frame=meta.get("frame", "symmetric"))


def _data(text: str) -> str:
    """`text` without its comment lines and the blocks' titles."""
    return "\n".join(ln for ln in text.splitlines()
                     if ln.strip() and not ln.lstrip().startswith(("#", "Correction")))
