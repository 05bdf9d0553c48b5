"""One row of GGIR's coefficient table, read as numbers (below `model` and `ggir`).

`Calibration.from_ggir` builds the calibration of a row; `accelcal.ggir` writes rows and
reads whole tables. The row's columns are those of GGIR's ``data_quality_report.csv``:
``scale.x`` ... ``offset.z`` in g, optional ``temperature.offset.x`` ... and the mean
temperature ``mean.temp`` (or ``meantempcal``, the name GGIR's g.part1 reads).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ._errors import InputError

__all__ = ["no_value", "number", "parse_row"]


def parse_row(row: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray, float | None]:
    """(scale, offset, temperature offset, mean temperature or None) of one GGIR row.

    Absent temperature offsets are 0; a row with non-zero ones needs its mean temperature.
    """
    s = _triple(row, "scale", required=True)
    o = _triple(row, "offset", required=True)
    tc = _triple(row, "temperature.offset", required=False)
    mean_temp = number(row, "mean.temp")
    if mean_temp is None:
        mean_temp = number(row, "meantempcal")
    if np.any(tc != 0) and mean_temp is None:
        raise InputError("a GGIR row with temperature offsets needs `mean.temp`")
    return s, o, tc, mean_temp


def no_value(v: Any) -> str | None:
    """How `v` says "no value" (``'NA'``, ``'empty'``...), None when it holds one."""
    if v is None:
        return "empty"
    if isinstance(v, str) and v.strip() in ("", "NA", "NaN"):
        return v.strip() or "empty"
    if isinstance(v, float) and math.isnan(v):
        return "NaN"
    return None


def number(row: Mapping[str, Any], key: str, *, positive: bool = False) -> float | None:
    """The number in column `key`; None when the row has no value there (absent, NA)."""
    v = row.get(key)
    if no_value(v) is not None:
        return None
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise InputError(f"GGIR column `{key}` must be a number, got {v!r}") from None
    if positive and not (math.isfinite(x) and x > 0):
        raise InputError(f"GGIR column `{key}` must be positive, got {str(v).strip()}")
    if not math.isfinite(x):
        raise InputError(f"GGIR column `{key}` must be finite, got {str(v).strip()}")
    return x


def _triple(row: Mapping[str, Any], name: str, *, required: bool) -> np.ndarray:
    out = []
    for a in "xyz":
        key = f"{name}.{a}"
        x = number(row, key, positive=name == "scale")
        if x is None:
            if required and key in row:
                raise InputError(f"GGIR column `{key}` is {no_value(row[key])} (no value): "
                                 "a coefficient row needs the scale and offset of every axis")
            if required:
                raise InputError(f"a GGIR coefficient row needs `{key}`; the row has "
                                 f"{', '.join(sorted(map(str, row)))[:200]}")
            x = 0.0
        out.append(x)
    return np.array(out)
