"""Writers for recordings: CSV, TSV, Parquet and NPY, atomic and streaming.

`write_table` writes a whole `Recording`; `TableWriter` writes one chunk at a time, so
calibrated week-long recordings go out in bounded memory. Both write into a temporary file
beside the target and rename it onto the target only when everything went well: on any
error nothing is left behind and an existing target is untouched.

Layout: columns ``time`` (s, when the recording has times), the three acceleration columns
(``x, y, z`` or the given names), ``temperature`` (degC) and ``pose`` (``+x`` .. ``-z``,
empty where unknown) when present, and ``imputed`` (true for samples the reader filled in,
e.g. ActiGraph idle sleep) when asked for. NPY holds an (n, 3) x, y, z or (n, 4) time, x,
y, z float64 array and so drops temperature, pose and imputed.

Time zones. Given a `Clock`, ``time`` becomes time-zone-aware: a Parquet
``timestamp[us, tz=ZONE]`` column, ISO 8601 text with the offset in CSV/TSV
(``2019-09-17T18:40:00.000000-04:00``); NPY keeps float seconds. Device clocks
(``Clock.local``) run on the offset their zone had at the first reading, for the whole
recording (a device does not follow summer time: `accelcal._clock`); each instant is then
shown in the zone's local time of that instant.
"""

from __future__ import annotations

import contextlib
import os
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from .._clock import Clock, local_offset
from .._errors import InputError
from .._units import POSE_NAMES
from ..recording import Recording
from ._source import arrow_array, numpy_of
from .files import atomic_path, write_error

__all__ = [
    "OUTPUT_FORMATS",
    "Clock",
    "TableWriter",
    "output_format",
    "write_columns",
    "write_table",
]

OUTPUT_FORMATS: dict[str, str] = {
    ".csv": "csv", ".tsv": "tsv", ".tab": "tsv", ".txt": "tsv",
    ".parquet": "parquet", ".pq": "parquet", ".npy": "npy",
}  # fmt: skip
_POSE_TEXT = np.array([*POSE_NAMES, ""], dtype=object)  # code -1 -> ""
_NPY_HEADER = 128  # bytes: room for any shape
_WRITE_CHUNK = 1 << 20


def output_format(path: str | Path, format: str | None = None) -> str:
    """The output format for `path`: `format` if given, else from the extension."""
    if format is not None:
        if format not in set(OUTPUT_FORMATS.values()):
            raise InputError(f"`format` must be csv, tsv, parquet or npy, got {format!r}")
        return format
    fmt = OUTPUT_FORMATS.get(Path(path).suffix.lower())
    if fmt is None:
        raise InputError(
            f"{path}: cannot tell the output format from the extension; use .csv, .tsv, "
            ".parquet or .npy (or pass format=...)"
        )
    return fmt


def write_table(
    path: str | Path,
    recording: Recording | Iterable[Recording],
    *,
    format: str | None = None,
    names: Sequence[str] = ("x", "y", "z"),
    clock: Clock | None = None,
    imputed: bool = False,
) -> None:
    """Write a recording (or its chunks) to CSV, TSV, Parquet or NPY, atomically.

    Parameters
    ----------
    path : str or Path
        The output file; an existing file is replaced only when the write succeeds.
    recording : Recording or iterable of Recording
        ``acc`` (n, 3) in any units, optional ``time`` (n,) s, ``temperature`` (n,) degC,
        ``pose`` (n,) int8. A `RecordingStream` is written chunk by chunk.
    format : {"csv", "tsv", "parquet", "npy"}, optional
        Defaults to the extension's format.
    names : sequence of 3 str
        Names of the acceleration columns.
    clock : Clock, optional
        Write ``time`` as time-zone-aware timestamps in ``clock.zone`` (see the module
        notes); without it ``time`` is float seconds.
    imputed : bool
        Add the boolean ``imputed`` column from each chunk's ``metadata["imputed_ranges"]``.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from accelcal import Recording
    >>> from accelcal.io import read_table
    >>> rec = Recording(acc=np.eye(3), fs=10.0, time=np.array([0.0, 0.1, 0.2]))
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "rec.csv"
    >>> write_table(out, rec)
    >>> read_table(out).acc.tolist() == np.eye(3).tolist()
    True
    """
    chunks = recording.chunks(_WRITE_CHUNK) if isinstance(recording, Recording) else recording
    with TableWriter.open(path, format=format, names=names, clock=clock, imputed=imputed) as writer:
        for chunk in chunks:
            writer.write(chunk)


class TableWriter:
    """Write a recording chunk by chunk; `close` commits the file atomically.

    Use `TableWriter.open` (not the constructor), preferably as a context manager: leaving
    the ``with`` block normally commits, an exception removes the temporary file.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from accelcal import Recording
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "big.parquet"
    >>> with TableWriter.open(out) as w:
    ...     for _ in range(3):
    ...         w.write(Recording(acc=np.zeros((5, 3)), fs=1.0))
    >>> import pyarrow.parquet as pq
    >>> pq.ParquetFile(out).metadata.num_rows
    15
    """

    def __init__(
        self,
        stack: contextlib.ExitStack,
        tmp: Path,
        fmt: str,
        layout: _Layout,
        target: Path | None = None,
    ) -> None:
        self._target = tmp if target is None else target
        self._stack = stack
        self._tmp = tmp
        self._format = fmt
        self._layout = layout
        self._sink: _Sink | None = None
        self._closed = False

    @classmethod
    def open(
        cls,
        path: str | Path,
        *,
        format: str | None = None,
        names: Sequence[str] = ("x", "y", "z"),
        clock: Clock | None = None,
        imputed: bool = False,
        flags: Mapping[str, bool] | None = None,
    ) -> TableWriter:
        """Start writing `path` (via a temporary file beside it); `clock` and `imputed` as
        in `write_table`; `flags` adds boolean columns of one value on every row (CSV and
        Parquet), e.g. ``{"uncalibrated": True}``."""
        fmt = output_format(path, format)
        given = tuple((str(k), bool(v)) for k, v in (flags or {}).items())
        cols = _Layout(_check_names(names, imputed, [k for k, _ in given]), clock, imputed,
                       given)
        stack = contextlib.ExitStack()
        tmp = stack.enter_context(atomic_path(path))
        _usual_mode(tmp)
        return cls(stack, tmp, fmt, cols, Path(path))

    def write(self, chunk: Recording) -> None:
        """Append the samples of `chunk` ((n, 3) ``acc`` plus its optional columns)."""
        if self._closed:
            raise InputError("this TableWriter is closed; open a new one")
        clock = self._layout.clock
        if clock is not None and clock.local and clock.offset_s is None \
                and chunk.time is not None and len(chunk.time):
            finite = np.asarray(chunk.time, dtype=np.float64)
            finite = finite[np.isfinite(finite)]
            if len(finite):  # the clock's one offset: at its first reading
                clock = replace(clock, offset_s=local_offset(clock.zone, float(finite[0])))
                self._layout = replace(self._layout, clock=clock)
        table = _to_table(chunk, self._layout, self._format)
        if self._sink is None:
            self._sink = _open_sink(self._tmp, self._format, table.schema)
        elif table.schema != self._sink.schema:
            raise InputError(
                f"chunk columns {table.schema.names} differ from the first chunk's "
                f"{self._sink.schema.names}; every chunk must carry the same columns"
            )
        self._sink.write(table)

    def close(self) -> None:
        """Finish the file and move it onto the target path."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._sink is None:
                schema = _to_table(_EMPTY, self._layout, self._format).schema
                self._sink = _open_sink(self._tmp, self._format, schema)
            self._sink.close()
        except BaseException as exc:
            self._stack.__exit__(type(exc), exc, exc.__traceback__)
            raise
        self._stack.close()

    def abort(self) -> None:
        """Discard everything written; the target path is left as it was."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            if self._sink is not None:
                self._sink.close()
        exc = InputError("write aborted")
        self._stack.__exit__(InputError, exc, None)

    def __enter__(self) -> TableWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
            return
        self.abort()
        if isinstance(exc, OSError) and not isinstance(exc, BrokenPipeError):
            # a full disk, a file size limit: one line naming the file, not a traceback
            raise write_error(self._target, self._tmp, exc) from None


_EMPTY = Recording(acc=np.zeros((0, 3)), fs=1.0)


def _usual_mode(tmp: Path) -> None:
    """Give the temporary file (created 0600 by mkstemp) the mode a new file would get."""
    umask = os.umask(0o022)
    os.umask(umask)
    tmp.chmod(0o666 & ~umask)


@dataclass(frozen=True)
class _Layout:
    """The output's columns: acceleration names, time zone, whether to add ``imputed``."""

    names: tuple[str, str, str]
    clock: Clock | None = None
    imputed: bool = False
    flags: tuple[tuple[str, bool], ...] = ()


def _check_names(names: Sequence[str], imputed: bool = False,
                 flags: Sequence[str] = ()) -> tuple[str, str, str]:
    cols = tuple(str(n) for n in names)
    if len(cols) != 3 or len(set(cols)) != 3:
        raise InputError(f"`names` must be three different column names, got {names!r}")
    if set(cols) & {"time", "temperature", "pose"}:
        raise InputError(f"`names` must not reuse time, temperature or pose, got {names!r}")
    if imputed and "imputed" in cols:
        raise InputError(f"`names` must not reuse imputed, got {names!r}")
    taken = {*cols, "time", "temperature", "pose", "gx", "gy", "gz", "imputed"}
    if set(flags) & taken:
        raise InputError(f"`flags` must not reuse the recording's columns {sorted(taken)}, "
                         f"got {list(flags)!r}")
    return cols  # type: ignore[return-value]


def _time_column(time: Any, clock: Clock | None, fmt: str) -> Any:
    """Float seconds, or (with a clock) tz-aware timestamps: Parquet values, CSV ISO text.

    A local clock's readings become instants with its one offset (`Clock.offset_s`, fixed
    by `TableWriter.write` from the first reading): a device's clock does not follow
    summer time; the zone then shows each instant in its own local time.
    """
    t = np.asarray(time, dtype=np.float64)
    if clock is None or fmt == "npy":
        return arrow_array(t)
    import pyarrow.compute as pc

    bad = ~np.isfinite(t)
    shift = clock.offset_s if clock.local and clock.offset_s is not None else 0.0
    us = np.round((np.where(bad, 0.0, t) - shift) * 1e6).astype(np.int64)
    ts = pa.array(us, pa.timestamp("us", tz=clock.zone), mask=bad)
    if fmt == "parquet":
        return ts
    text = pc.strftime(ts, format="%Y-%m-%dT%H:%M:%S%z")  # %z is +HHMM: ISO wants +HH:MM
    return pc.replace_substring_regex(text, pattern=r"([+-]\d\d)(\d\d)$", replacement=r"\1:\2")


def _imputed_column(chunk: Recording, n: int) -> pa.Array:
    mask = np.zeros(n, dtype=bool)
    for start, stop in (chunk.metadata or {}).get("imputed_ranges", ()):
        mask[start:stop] = True
    return pa.array(mask, pa.bool_())


def _to_table(chunk: Recording, layout: _Layout, fmt: str) -> pa.Table:
    acc = np.asarray(chunk.acc, dtype=np.float64)
    if acc.ndim != 2 or acc.shape[1] != 3:
        raise InputError(f"`acc` must have shape (n, 3), got {acc.shape}")
    cols: dict[str, Any] = {}
    if chunk.time is not None:
        cols["time"] = _time_column(chunk.time, layout.clock, fmt)
    for i, name in enumerate(layout.names):
        cols[name] = arrow_array(acc[:, i])
    if fmt != "npy" and chunk.gyro is not None:
        gyro = np.asarray(chunk.gyro, dtype=np.float64)
        for i, name in enumerate(("gx", "gy", "gz")):
            cols[name] = arrow_array(gyro[:, i])
    if fmt != "npy" and chunk.mag is not None:
        mag = np.asarray(chunk.mag, dtype=np.float64)
        told = (chunk.metadata or {}).get("mag_units", "unknown")
        suffix = f" ({told})" if told not in (None, "unknown") else ""
        for i, name in enumerate(("mx", "my", "mz")):
            cols[name + suffix] = arrow_array(mag[:, i])
    if fmt != "npy" and chunk.temperature is not None:
        cols["temperature"] = arrow_array(np.asarray(chunk.temperature, dtype=np.float64))
    if fmt != "npy" and chunk.pose is not None:
        cols["pose"] = pa.array(_POSE_TEXT[np.asarray(chunk.pose, dtype=np.int64)], pa.string())
    if fmt != "npy" and layout.imputed:
        cols["imputed"] = _imputed_column(chunk, len(acc))
    if fmt != "npy":
        for name, value in layout.flags:
            cols[name] = pa.array(np.full(len(acc), value), pa.bool_())
    if len({len(c) for c in cols.values()}) > 1:
        lengths = {k: len(c) for k, c in cols.items()}
        raise InputError(f"the columns of the recording differ in length: {lengths}")
    return pa.Table.from_arrays(list(cols.values()), names=list(cols))


class _Sink:
    """One output format: write pyarrow tables, then close."""

    schema: pa.Schema

    def write(self, table: pa.Table) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


class _CsvSink(_Sink):
    def __init__(self, writer: Any, schema: pa.Schema, file: Any = None) -> None:
        self._writer = writer
        self._file = file
        self.schema = schema

    def write(self, table: pa.Table) -> None:
        self._writer.write_table(table)

    def close(self) -> None:
        self._writer.close()
        if self._file is not None:
            self._file.close()


class _ParquetSink(_CsvSink):
    pass


class _NpySink(_Sink):
    """Raw float64 rows after a fixed-size header that `close` fills with the shape."""

    def __init__(self, file: BinaryIO, schema: pa.Schema) -> None:
        self._file = file
        self.schema = schema
        self._rows = 0

    def write(self, table: pa.Table) -> None:
        block = np.empty((table.num_rows, table.num_columns), dtype="<f8")  # rows, C order
        for j, column in enumerate(table.columns):
            block[:, j] = numpy_of(column)
        self._file.write(memoryview(block).cast("B"))
        self._rows += table.num_rows

    def close(self) -> None:
        self._file.seek(0)
        self._file.write(_npy_header(self._rows, len(self.schema)))
        self._file.close()


def _npy_header(rows: int, cols: int) -> bytes:
    """An NPY v1.0 header of exactly `_NPY_HEADER` bytes for a C-order float64 array."""
    text = f"{{'descr': '<f8', 'fortran_order': False, 'shape': ({rows}, {cols}), }}"
    size = _NPY_HEADER - 10
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", size) + text.ljust(size - 1).encode() + b"\n"


def _open_sink(tmp: Path, fmt: str, schema: pa.Schema) -> _Sink:
    if fmt in ("csv", "tsv"):
        return _csv_sink(tmp, "\t" if fmt == "tsv" else ",", schema)
    if fmt == "parquet":
        # no dictionary encoding: samples rarely repeat, and trying it costs 5x the writing
        # time (and a larger file) for the fallback to plain encoding
        return _ParquetSink(pq.ParquetWriter(str(tmp), schema, use_dictionary=False), schema)
    file = tmp.open("wb")
    file.write(_npy_header(0, len(schema)))
    return _NpySink(file, schema)


def _csv_sink(tmp: Path, delimiter: str, schema: pa.Schema) -> _CsvSink:
    """A CSV writer with a plain (unquoted where possible) header line."""
    file = pa.OSFile(str(tmp), "wb")
    file.write((delimiter.join(_quote(n, delimiter) for n in schema.names) + "\n").encode())
    options = pacsv.WriteOptions(include_header=False, delimiter=delimiter, quoting_style="needed")
    return _CsvSink(pacsv.CSVWriter(file, schema, write_options=options), schema, file)


def _quote(name: str, delimiter: str) -> str:
    if any(c in name for c in (delimiter, '"', "\n", "\r")):
        return '"' + name.replace('"', '""') + '"'
    return name


def write_columns(path: str | Path, columns: dict[str, np.ndarray]) -> None:
    """Write named columns (a small table, e.g. still periods) to CSV/TSV/Parquet atomically."""
    fmt = output_format(path)
    if fmt == "npy":
        raise InputError(f"{path}: a table of named columns needs .csv, .tsv or .parquet")
    tbl = pa.table({k: pa.array(np.asarray(v)) for k, v in columns.items()})
    with atomic_path(path) as tmp:
        _usual_mode(tmp)
        if fmt == "parquet":
            pq.write_table(tbl, tmp)
        else:
            opts = pacsv.WriteOptions(delimiter="\t" if fmt == "tsv" else ",")
            pacsv.write_csv(tbl, tmp, write_options=opts)
