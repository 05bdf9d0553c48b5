"""Readers for tables of samples: CSV/TSV/text, Parquet, NPY and imu_tk's ASCII ``.mat``.

Every reader has the signature ``f(path, *, columns=None, fs=None, units=None,
chunk_size=...)``; `read_table` returns one `Recording`, `scan_table` a `RecordingStream`
that re-reads the file chunk by chunk on every pass, in memory bounded by `chunk_size`.

Formats (found from the content, not only the extension)
---------------------------------------------------------
- **Text tables** (``.csv``, ``.tsv``, ``.txt``, ``.mat`` that is ASCII, optionally ``.gz``):
  the delimiter is sniffed (comma, tab, semicolon, else runs of whitespace). A first line
  that holds anything but numbers and date-times is the header. ActiGraph's ten-line
  preamble is skipped (its "at 30 Hz" gives the sample rate) and so are leading ``#`` lines.
  Without a header the columns are named ``"1"``, ``"2"``, ...: three columns are x, y, z;
  four or more are time, x, y, z (imu_tk's ``t x y z``, GGIR's test files) and the rest
  are ignored. Parsing is pyarrow's CSV reader (streaming, multithreaded).
- **Parquet**: read by row groups with `pyarrow.parquet.ParquetFile.iter_batches`.
- **NPY**: an (n, 3) array x, y, z or (n, 4) array time, x, y, z, memory-mapped and copied
  out chunk by chunk.

The samples keep the file's type where the still detector reads it in place (float32,
int16 and int32 NPY arrays and Parquet columns; float64), so a week of float32 samples is
read into as much memory as the file holds; other types (text, float16, int64, ...) become
float64.

Columns are found by name, case-insensitively, with an optional units suffix such as
``"x (g)"``, ``"acc_x_mps2"`` or ``"time_ms"``: acceleration ``x``, ``ax``, ``acc_x``,
``accel_x``, ``accx``, ``acceleration_x``, ``accelerometer x``, ``x_axis`` (and y, z); time
``t``, ``time``, ``timestamp``, ``seconds``, ``datetime``, ...; temperature ``temperature`` or
``temp``; and ``pose`` (``+x``, ``-x``, ``+y``, ``-y``, ``+z``, ``-z``: that sensor axis points
up; coded 0..5, empty or ``unknown`` is -1).

Times are numbers or ISO 8601 date-times. Date-times become seconds since the Unix epoch
(UTC; strings without a zone are taken as UTC). Numbers are seconds unless the header says
``ms``/``us``/``ns``, or their magnitude shows an epoch in another unit: a median above
1e11 (after the year 5000 in seconds) is read as milliseconds (1e11..1e14), microseconds
(1e14..1e17) or nanoseconds (above 1e17) since the epoch, provided the median step in that
unit is between 1 us and 3 h; otherwise they stay seconds.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import re
import warnings
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from .._clock import check_zone, mark_local
from .._errors import AccelcalWarning, InputError, Notice
from .._hints import Hint, hinted, message_of
from .._units import MAX_RAW, POSE_NAMES, STANDARD_GRAVITY
from ..recording import Recording, RecordingStream, concat
from ._columns import check_units, resolve_columns
from ._convert import check_samples, sample_rate, time_divisor, to_recording
from ._formats import entry, table_format
from ._npy import npy_rows
from ._readers import check_chunk_size
from ._source import Source
from .files import check_input_file

__all__ = ["POSE_NAMES", "check_raw_units", "read_table", "recording_from_frame", "scan_table"]

_HEAD_ROWS = 10_000
# a time of day ending in an ISO offset or Z ("21:04:06.5+01:00", "21:04Z"); a date alone
# ("2021-03-28") has none
_OFFSET_END = re.compile(r"\d\d:\d\d(?::\d\d(?:[.,]\d*)?)?\s*(?:Z|[+-]\d\d(?::?\d\d)?)$",
                         re.IGNORECASE)
_READ_CHUNK = 1 << 20

Columns = Sequence[str] | Mapping[str, str | None] | str | None


# ---------------------------------------------------------------------------- public


def read_table(
    path: str | Path,
    *,
    columns: Columns = None,
    fs: float | None = None,
    units: str | None = None,
    chunk_size: int | None = None,
) -> Recording:
    """Read a CSV/TSV/text, Parquet or NPY table of accelerometer samples.

    Parameters
    ----------
    path : str or Path
        The file. Its format is found from its content (see the module docstring).
    columns : sequence of 3 str, str "x,y,z" or mapping, optional
        Explicit column names: ``(x, y, z)`` or ``{"x": .., "y": .., "z": .., "time": ..,
        "temperature": .., "pose": ..}`` (a role mapped to None is not read). Roles not given
        are still found by name. Headerless files name their columns "1", "2", ...
    fs : float, optional
        Sample rate in Hz. Required when the file has no time column; wins over the time
        column when both exist.
    units : {"g", "m/s^2", "counts", "unknown"}, optional
        Units of the samples; guessed from a header suffix ("x (g)") when not given.
    chunk_size : int, optional
        Rows parsed per batch (memory of the parser, not of the result).

    Returns
    -------
    Recording
        ``acc`` (n, 3) C-contiguous, raw units, in the file's type when it is float32,
        int16 or int32 (NPY, Parquet), else float64; ``time`` (n,) float64 s;
        ``temperature`` (n,) degC; ``pose`` (n,) int8; ``metadata`` with ``path``,
        ``format``, ``columns``.

    Raises
    ------
    InputError
        With a one-line message naming the file, the problem and the fix.
    """
    src = _open_source(path, columns, units)
    size = check_chunk_size(_READ_CHUNK if chunk_size is None else chunk_size)
    rec = _whole(src, size)
    check_samples(rec, src, 0, None, whole=True)
    return replace(rec, fs=sample_rate(fs, rec.time, src))


def scan_table(
    path: str | Path,
    *,
    columns: Columns = None,
    fs: float | None = None,
    units: str | None = None,
    chunk_size: int = 1_000_000,
) -> RecordingStream:
    """Open a table for reading in chunks of `chunk_size` samples.

    Parameters are those of `read_table`. The sample rate comes from the median time step
    of the first 10 000 rows. Each iteration of the returned stream re-reads the file from
    its start; memory stays bounded by `chunk_size` (NPY files are memory-mapped and the
    pages read are given back, Parquet files are decoded a row group at a time). Errors in
    rows after the first 10 000 (text in a cell, NaN rows, time going back) are raised
    during the iteration, with the row where they occur.

    Returns
    -------
    RecordingStream
        Yields `Recording` chunks of at most `chunk_size` samples, in the file's sample
        type as `read_table` keeps it; ``n_samples`` is set for Parquet and NPY.
    """
    src = _open_source(path, columns, units)
    size = check_chunk_size(chunk_size)
    head = _head(src)
    check_samples(head, src, 0, None, whole=False)
    rate = sample_rate(fs, head.time, src)
    open_chunks = partial(_stream, src, size, rate)
    if src.sums is not None:  # the still detector's pass: block sums from the file itself
        open_chunks.blocks = partial(_checked_sums, src, size, rate)
    return RecordingStream(
        open_chunks=open_chunks,
        fs=rate,
        units=src.units,
        metadata=src.metadata,
        n_samples=src.n_rows,
        n_estimate=src.rows_estimate,
    )


# ----------------------------------------------------------------------- iteration


def _tables(src: Source, size: int) -> Iterator[tuple[int, pa.Table]]:
    """Yield ``(first_row, table)`` with tables of exactly `size` rows (the last fewer)."""
    start = 0
    for tbl in _rebatch(src.batches(size), size):
        yield start, tbl
        start += tbl.num_rows


def _rebatch(tables: Iterator[pa.Table], size: int) -> Iterator[pa.Table]:
    pending: list[pa.Table] = []
    count = 0
    for tbl in tables:
        pending.append(tbl)
        count += tbl.num_rows
        while count >= size:
            joined = pa.concat_tables(pending)
            yield joined.slice(0, size)
            pending, count = [joined.slice(size)], count - size
    if count:
        yield pa.concat_tables(pending)


def _stream(src: Source, size: int, fs: float) -> Iterator[Recording]:
    last: float | None = None
    for start, tbl in _tables(src, size):
        rec = to_recording(tbl, src, start, fs)
        check_samples(rec, src, start, last, whole=False)
        if rec.time is not None and len(rec):
            last = float(rec.time[-1])
        yield rec


def _checked_sums(src: Source, size: int, fs: float, block: int) -> Iterator[Any]:
    """`src.sums` of blocks of `block` samples, checked as `_stream` checks its chunks: a
    block holding a NaN, an infinite value or one beyond any sensor's range (its sums say
    so) is refused with the error of `_stream`'s chunk that holds it, word for word."""
    for sums in src.sums(block, fs, src.metadata):
        lo, hi = sums.lo[:sums.nb], sums.hi[:sums.nb]
        if not (np.isfinite(sums.mean[:sums.nb]).all() and lo.min() >= -MAX_RAW
                and hi.max() <= MAX_RAW):
            bad = ~np.isfinite(sums.mean[:sums.nb]).all(axis=1) | (lo < -MAX_RAW).any(axis=1) \
                | (hi > MAX_RAW).any(axis=1)
            row = (sums.first + int(np.argmax(bad))) * block
            end = min(row + block, int(src.n_rows))  # the block's rows: one chunk or two
            for start in range(row // size * size, end, size):
                stop = min(start + size, int(src.n_rows))
                rec = to_recording(npy_rows(src.path, ["x", "y", "z"], start, stop), src,
                                   start, fs)
                check_samples(rec, src, start, None, whole=False)
            raise RuntimeError(f"{src.path}: block sums not finite in rows {row + 1} to "
                               f"{end}, but those rows pass the checks")  # not reached
        yield sums


def _head(src: Source) -> Recording:
    """The first rows of the source, converted (for the sample rate)."""
    for _, tbl in _tables(src, _HEAD_ROWS):
        _mark_clock(src, tbl)
        return to_recording(tbl, src, 0, 1.0)
    raise InputError(f"{src.path}: holds zero samples; give a file with data rows")


def _whole(src: Source, size: int) -> Recording:
    """Every row of `src` in one `Recording` (fs 1.0: the caller sets it), filled into
    arrays allocated once for the rows the file holds (or, for text, about holds)."""
    chunks = (to_recording(_mark_clock(src, t) if start == 0 else t, src, start, 1.0)
              for start, t in _tables(src, size))
    rows = src.n_rows or src.rows_estimate
    return concat(chunks) if rows is None else _filled(chunks, rows + rows // 50)


def _mark_clock(src: Source, tbl: Any) -> Any:
    """Record in the source's metadata that its times are clock readings of no stated
    zone (``time_is_local``, as the device readers say it) when the first table's time
    column is date-times without an offset (``2019-12-23 21:04:06``, a Parquet timestamp
    without a zone); `tbl` itself. Date-times with an offset or ``Z`` are instants; a
    Parquet timestamp's zone (as `accelcal apply` writes it) is the zone to show them in
    (``zone``)."""
    if "time" not in tbl.column_names or not len(tbl):
        return tbl
    col = tbl.column("time")
    if pa.types.is_timestamp(col.type):
        naive = col.type.tz is None
        if not naive and isinstance(src.metadata, dict):  # instants, shown in their zone
            with contextlib.suppress(InputError):
                src.metadata.setdefault("zone", check_zone(col.type.tz))
    elif pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
        first = col[0].as_py() or ""
        naive = _OFFSET_END.search(first.strip()) is None
    else:
        return tbl
    if naive and isinstance(src.metadata, dict):
        mark_local(src.metadata, None)
    return tbl


def _filled(chunks: Iterable[Recording], n: int) -> Recording:
    """The chunks of a recording copied into arrays of `n` rows allocated once (half the
    memory of a list of chunks and their concatenation); grown by half when more come."""
    it = iter(chunks)
    first = next(it)
    names = [k for k in ("acc", "time", "temperature", "pose", "gyro", "mag")
             if getattr(first, k) is not None]
    out = {k: np.empty((n, *getattr(first, k).shape[1:]), getattr(first, k).dtype) for k in names}
    pos = 0
    for rec in itertools.chain([first], it):
        k = len(rec)
        if pos + k > len(out["acc"]):
            grown = max(pos + k, len(out["acc"]) * 3 // 2)
            out = {name: _grown(a, pos, grown) for name, a in out.items()}
        for name in names:
            out[name][pos : pos + k] = getattr(rec, name)
        pos += k
    if pos < len(out["acc"]) * 0.9:  # an estimate well above the rows: no idle memory
        out = {name: a[:pos].copy() for name, a in out.items()}
    return Recording(fs=first.fs, units=first.units, metadata=first.metadata,
                     **{k: a[:pos] for k, a in out.items()})


def _grown(a: np.ndarray, filled: int, rows: int) -> np.ndarray:
    out = np.empty((rows, *a.shape[1:]), a.dtype)
    out[:filled] = a[:filled]
    return out


# ------------------------------------------------------------------------ opening


def _open_source(path: str | Path, columns: Any, units: str | None) -> Source:
    """Check the file, sniff its format and columns, and fix the time unit."""
    p = check_input_file(path)
    if p.stat().st_size == 0:
        raise InputError(f"{p}: file is empty; give a file with a header and data rows")
    units = check_units(units)
    with p.open("rb") as f:
        magic = f.read(8)
    fmt = table_format(p, magic)  # NPY, Parquet or text (accelcal.io._formats)
    assert fmt.source is not None
    src = entry(fmt.source)(p, columns)
    header = src.columns.units
    src = replace(src, units=units or header)
    head = _head(src)
    if units is not None:
        check_raw_units(p, units, head.acc, header, src.columns.roles["x"])
    return replace(src, time_divisor=time_divisor(src, head))


_PLAUSIBLE = (0.5, 2.0)  # median norms, in g, that a recording in g could have


def check_raw_units(name: Any, told: str, acc: np.ndarray, header: str = "unknown",
                    column: str | None = None) -> None:
    """Refuse raw units `told` for readings `acc` ((n, 3), the first rows of `name`) that
    contradict them: g or m/s^2 whose median norm is nowhere near gravity (counts, or the
    other unit), or units other than the `header`'s (from `column`'s name) when the norms
    agree with the header. Given units that the norms bear out against the header are
    taken, with a warning (the header is wrong).

    >>> import numpy as np
    >>> check_raw_units("a.csv", "g", np.full((10, 3), 19000.0))
    Traceback (most recent call last):
    ...
    accelcal._errors.InputError: a.csv: the readings' norms are about 3.29e+04 (median of \
the first 10 rows): raw counts, not g; drop raw_units='g' (the units are then judged from \
the data) or give raw_units='counts'
    """
    med = _median_norm(acc)
    if told in ("g", "m/s^2") and not _fits(med, told):
        raise InputError(
            f"{name}: the readings' norms are about {med:.3g} (median of the first "
            f"{min(len(acc), _NORM_ROWS)} rows): {_looks(med)}, not {told}; drop "
            + hinted(Hint("raw_units", told), " (the units are then judged from the data) "
                     "or give ", _fix(med)))
    if header in ("unknown", told):
        return
    if header in ("g", "m/s^2") and _fits(med, header):
        raise InputError(
            f"{name}: its header gives the acceleration in {header} ({column!r}), and "
            f"the readings' norms (about {med:.3g}) agree: they are not {told}; drop "
            + hinted(Hint("raw_units", told)))
    warnings.warn(AccelcalWarning(Notice(
        f"{name}: its header gives the acceleration in {header} ({column!r}), but the "
        f"readings' norms (about {med:.3g}) fit {told}, as given: read as {told}",
        kind="units", fix="correct the header's units")), stacklevel=5)


_NORM_ROWS = 100_000


def _median_norm(acc: np.ndarray) -> float:
    with np.errstate(over="ignore", invalid="ignore"):
        norms = np.linalg.norm(np.asarray(acc[:_NORM_ROWS], dtype=float), axis=1)
    norms = norms[np.isfinite(norms)]
    return float(np.median(norms)) if len(norms) else math.nan


def _fits(med: float, units: str) -> bool:
    """Whether a median norm `med` could be gravity in `units` (g or m/s^2)."""
    g = 1.0 if units == "g" else STANDARD_GRAVITY
    return _PLAUSIBLE[0] * g <= med <= _PLAUSIBLE[1] * g


def _looks(med: float) -> str:
    """What a median norm looks like (`accelcal.still.guess_units`' bands)."""
    from ..still import guess_units

    guess = guess_units(np.array([[med, 0.0, 0.0]]))
    if guess != "unknown":
        return guess
    if med > 50 * STANDARD_GRAVITY:
        return "raw counts"
    return "neither g (about 1) nor m/s^2 (about 9.8)"


def _fix(med: float) -> str:
    looks = _looks(med)
    if looks in ("g", "m/s^2"):
        return hinted(Hint("raw_units", looks))
    if looks == "raw counts":
        return hinted(Hint("raw_units", "counts"))
    return hinted("the right columns (", Hint("columns"), "), or ", Hint("raw_units", "counts"),
                  " for raw readings")


# ---------------------------------------------------------------------------- frames


def recording_from_frame(
    frame: Any,
    *,
    columns: Columns = None,
    fs: float | None = None,
    units: str | None = None,
) -> Recording:
    """A `Recording` from a pandas or polars data frame, columns found as for files.

    Examples
    --------
    >>> import polars as pl
    >>> rec = recording_from_frame(pl.DataFrame({"ax": [0.0, 0.1], "ay": [0.0, 0.0],
    ...                                          "az": [1.0, 1.0]}), fs=50.0)
    >>> rec.acc.shape, rec.fs
    ((2, 3), 50.0)
    """
    try:
        tbl = pa.table(frame) if type(frame).__module__.startswith("pandas") else frame.to_arrow()
    except Exception as exc:
        raise InputError("cannot read the data frame: " + message_of(exc)) from None
    p = Path("<data frame>")
    cols = resolve_columns(p, [str(n) for n in tbl.column_names], columns, headerless=False)
    if tbl.num_rows == 0:
        raise InputError("the data frame holds zero rows")

    def batches(size: int) -> Iterator[pa.Table]:
        sel = tbl.select(list(cols.roles.values())).rename_columns(list(cols.roles))
        yield from (pa.Table.from_batches([b]) for b in sel.to_batches(max_chunksize=size))

    src = Source(path=p, format="frame", columns=cols, batches=batches,
                 units=check_units(units) or cols.units, n_rows=tbl.num_rows,
                 metadata={"format": "frame"})
    rec = _whole(src, _READ_CHUNK)
    check_samples(rec, src, 0, None, whole=True)
    if units is not None:
        check_raw_units("the data frame", src.units, rec.acc, cols.units, cols.roles["x"])
    return replace(rec, fs=sample_rate(fs, rec.time, src))
