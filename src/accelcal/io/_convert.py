"""Role-named pyarrow tables to `Recording` chunks, and the checks of their values.

`to_recording` converts a table (samples in their own type where the detector reads it,
time in seconds, pose codes); `check_samples` refuses NaN, infinite or empty values and time
that goes back, naming the row; `sample_rate` and `time_divisor` read the time column.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa

from .._errors import InputError
from .._hints import Hint, hinted
from .._units import MAX_RAW, POSE_NAMES
from ..recording import Recording
from ._source import Source, axes_of, is_number, numpy_of, where

__all__ = ["check_fs", "check_samples", "sample_rate", "time_divisor", "to_recording"]

_UNKNOWN_POSE = ("", "unknown", "?", "none", "nan", "na", "n/a", "-1")
_KEPT = {pa.float64(): np.dtype(np.float64), pa.float32(): np.dtype(np.float32),
         pa.int16(): np.dtype(np.int16), pa.int32(): np.dtype(np.int32)}


def to_recording(tbl: pa.Table, src: Source, start: int, fs: float) -> Recording:
    """Turn a role-named table of `n` rows into a Recording (no checks of the values).

    The samples keep their column type where the still detector reads it in place (float64,
    float32, int16, int32, the three axes alike and without nulls); others become float64.
    """
    names = set(tbl.column_names)
    kept = _sample_type(tbl)
    # column by column (Fortran order): each axis is one contiguous copy of its column,
    # and the still detector's kernel reads either layout in place
    acc = None if kept is None else axes_of([tbl.column(a) for a in "xyz"], kept)
    if acc is None:  # not one buffer (`columns_of`): a copy
        acc = np.empty((tbl.num_rows, 3), dtype=kept or np.float64, order="F")
        for i, axis in enumerate("xyz"):
            acc[:, i] = numpy_of(tbl.column(axis)) if kept else _floats(tbl, axis, src, start)
    gyro, mag = None, None
    if "gx" in names:
        gyro = np.empty((tbl.num_rows, 3), dtype=np.float64, order="F")
        for i, axis in enumerate(("gx", "gy", "gz")):
            gyro[:, i] = _floats(tbl, axis, src, start)
    if "mx" in names:
        mag = np.empty((tbl.num_rows, 3), dtype=np.float64, order="F")
        for i, axis in enumerate(("mx", "my", "mz")):
            mag[:, i] = _floats(tbl, axis, src, start)
    return Recording(
        acc=acc,
        fs=fs,
        units=src.units,
        time=_seconds(tbl, src, start) if "time" in names else None,
        temperature=_floats(tbl, "temperature", src, start) if "temperature" in names else None,
        pose=_pose_codes(tbl, src, start) if "pose" in names else None,
        metadata=src.metadata,
        gyro=gyro,
        mag=mag,
    )


def _sample_type(tbl: pa.Table) -> np.dtype | None:
    """The numpy type of the x, y, z columns when they share one of `_KEPT`, else None."""
    types = {tbl.schema.field(axis).type for axis in "xyz"}
    kept = _KEPT.get(types.pop()) if len(types) == 1 else None
    if kept is None or tbl.num_rows == 0:
        return None
    if kept.kind != "f" and any(tbl.column(axis).null_count for axis in "xyz"):
        return None  # missing integers: as NaN in float64, which the checks refuse
    return kept


def _floats(tbl: pa.Table, role: str, src: Source, start: int) -> np.ndarray:
    import pyarrow.compute as pc  # here: a float NPY or Parquet never needs it

    col = tbl.column(role)
    try:
        col = pc.cast(col, pa.float64())
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        values = col.to_pylist()
        i = next((k for k, v in enumerate(values) if v is not None and not is_number(str(v))), 0)
        raise InputError(
            f"{src.path}: column {src.columns.roles[role]!r} holds {values[i]!r} at "
            f"{where(src, start, i)}, expected a number; fix or delete that row"
        ) from None
    return np.asarray(numpy_of(col), dtype=np.float64)


def _seconds(tbl: pa.Table, src: Source, start: int) -> np.ndarray:
    import pyarrow.compute as pc  # here: a float NPY or Parquet never needs it

    col = tbl.column("time")
    if pa.types.is_timestamp(col.type):
        ns = numpy_of(pc.cast(pc.cast(col, pa.timestamp("ns")), pa.int64()))
        return np.asarray(ns, dtype=np.float64) / 1e9
    if pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
        return _iso_seconds(col, src, start)
    return _floats(tbl, "time", src, start) / src.time_divisor


def _iso_seconds(col: pa.ChunkedArray, src: Source, start: int) -> np.ndarray:
    import polars as pl
    import pyarrow.compute as pc  # here: a float NPY or Parquet never needs it

    text = pl.Series(pc.utf8_trim_whitespace(col).combine_chunks())
    parsed = text.str.to_datetime(time_unit="ns", time_zone="UTC", strict=False)
    bad = (parsed.is_null() & (text.fill_null("") != "")).to_numpy()
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(
            f"{src.path}: time column {src.columns.roles['time']!r} holds {text[i]!r} at "
            f"{where(src, start, i)}, not an ISO date-time like the rows before; fix it"
        )
    ns = parsed.dt.epoch("ns").to_numpy()
    return np.asarray(ns, dtype=np.float64) / 1e9


def _pose_codes(tbl: pa.Table, src: Source, start: int) -> np.ndarray:
    import pyarrow.compute as pc  # here: a float NPY or Parquet never needs it

    text = pc.utf8_lower(pc.utf8_trim_whitespace(pc.cast(tbl.column("pose"), pa.string())))
    codes = pc.index_in(text, value_set=pa.array(POSE_NAMES))
    unknown = pc.or_kleene(pc.is_null(text), pc.is_in(text, value_set=pa.array(_UNKNOWN_POSE)))
    bad = np.asarray(pc.and_(pc.is_null(codes), pc.invert(unknown)).to_numpy(), dtype=bool)
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(
            f"{src.path}: column {src.columns.roles['pose']!r} holds pose "
            f"{text[i].as_py()!r} at {where(src, start, i)}; use +x, -x, +y, -y, +z, -z "
            "(that axis points up) or leave it empty"
        )
    return np.asarray(pc.fill_null(codes, -1).to_numpy(), dtype=np.int8)


# ------------------------------------------------------------------- checks


def time_divisor(src: Source, head: Recording) -> float:
    """Seconds per unit of a numeric time column (header suffix, else magnitude)."""
    if src.columns.time_divisor is not None:
        return src.columns.time_divisor
    t = head.time
    if t is None:
        return 1.0
    return _epoch_divisor(t[np.isfinite(t)])


def _epoch_divisor(t: np.ndarray) -> float:
    if t.size == 0:
        return 1.0
    mag = float(np.median(np.abs(t)))
    step = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    for divisor, low in ((1e9, 1e17), (1e6, 1e14), (1e3, 1e11)):
        if mag >= low:
            ok = step == 0.0 or 1e-6 <= step / divisor <= 1e4
            return divisor if ok else 1.0
    return 1.0


def check_samples(
    rec: Recording, src: Source, start: int, last: float | None, *, whole: bool
) -> None:
    """Refuse rows with NaN/inf/empty cells and times that go back."""
    # finite extremes mean finite samples (NaN propagates through max and min), and the
    # range check below reuses them: two passes, no temporary; a finite sum says it for
    # the other columns (one pass); otherwise (a non-finite value, or huge ones whose sum
    # overflows) look row by row
    extremes = _extremes(rec.acc)
    with np.errstate(over="ignore", invalid="ignore"):
        finite = bool(np.isfinite(extremes).all()) and (
            rec.time is None or np.isfinite(np.sum(rec.time))) and (
            rec.gyro is None or np.isfinite(np.sum(rec.gyro))) and (
            rec.mag is None or np.isfinite(np.sum(rec.mag)))
    bad = None if finite else ~np.isfinite(rec.acc).all(axis=1)
    if bad is not None and rec.time is not None:
        bad |= ~np.isfinite(rec.time)
    if bad is not None and rec.gyro is not None:
        bad |= ~np.isfinite(rec.gyro).all(axis=1)
    if bad is not None and rec.mag is not None:
        bad |= ~np.isfinite(rec.mag).all(axis=1)
    if bad is not None and bad.any():
        scope = "" if whole else f" (in rows {start + 1}..{start + len(rec)})"
        raise InputError(
            f"{src.path}: {int(bad.sum())} rows{scope} hold empty, NaN or infinite values, "
            f"the first at {where(src, start, int(np.argmax(bad)))}; remove or fill them"
        )
    _check_range(rec.acc, src, start, "acceleration", extremes)
    if rec.gyro is not None:
        _check_range(rec.gyro, src, start, "gyroscope")
    if rec.mag is not None:
        _check_range(rec.mag, src, start, "magnetometer")
    if rec.time is not None and len(rec):
        t = rec.time
        prev = t[0] if last is None else last
        if t[0] < prev or np.any(t[1:] < t[:-1]):
            back = np.diff(t, prepend=prev) < 0
            raise InputError(
                f"{src.path}: time goes back at {where(src, start, int(np.argmax(back)))}; "
                "sort the rows by time or remove the repeated block"
            )


def _extremes(values: np.ndarray) -> tuple[float, float]:
    """(min, max) of the samples, NaN when one is NaN; (0, 0) for none and for 32-bit
    counts, which are finite and within `MAX_RAW` whatever they hold."""
    if not len(values) or (values.dtype.kind in "iu" and values.dtype.itemsize <= 4):
        return 0.0, 0.0
    return float(values.min()), float(values.max())


def _check_range(values: np.ndarray, src: Source, start: int, what: str,
                 extremes: tuple[float, float] | None = None) -> None:
    """Refuse readings beyond any sensor's range (`MAX_RAW`), naming the first row: damage
    or a wrong scale, whose squares would overflow the detector's sums. `extremes`: the
    values' `_extremes`, when known."""
    lo, hi = _extremes(values) if extremes is None else extremes
    if max(hi, -lo) <= MAX_RAW:
        return
    big = np.abs(values) > MAX_RAW
    row = int(np.argmax(big.any(axis=1)))
    value = float(values[row][big[row]][0])
    raise InputError(
        f"{src.path}: the {what} reads {value:.3g} at {where(src, start, row)}: beyond any "
        f"sensor's range (at most {MAX_RAW:.3g} in any unit, a 32-bit count); the values are "
        "damaged or scaled wrongly: fix the file or its export")


def sample_rate(fs: float | None, time: np.ndarray | None, src: Source) -> float:
    if fs is not None:
        return check_fs(fs)
    if time is not None:
        return _rate_from_time(time, src)
    if src.fs_hint is not None:
        return src.fs_hint
    if src.columns.sensor == "magnetometer":  # a set of points: no rate needed
        return 1.0
    raise InputError(
        hinted(f"{src.path}: has no time column, so the sample rate is unknown; give it "
               "with ", Hint("fs"), ", or use ", Hint("points", True),
               " if every row is one static pose")
    )


def check_fs(fs: Any) -> float:
    try:
        value = float(fs)
    except (TypeError, ValueError):
        raise InputError(f"`fs` must be a positive number of Hz, got {fs!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise InputError(f"`fs` must be positive, got {fs!r}")
    return value


def _rate_from_time(time: np.ndarray, src: Source) -> float:
    if time.size < 2:
        raise InputError(hinted(f"{src.path}: a single sample gives no sample rate; give it "
                                "with ", Hint("fs")))
    step = float(np.median(np.diff(time)))
    if not step > 0:
        raise InputError(
            hinted(f"{src.path}: the median time step is zero (repeated time stamps); give "
                   "the sample rate with ", Hint("fs"))
        )
    return 1.0 / step
