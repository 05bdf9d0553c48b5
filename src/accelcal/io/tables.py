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
- **Parquet**: read by row groups/batches with `pyarrow.parquet.ParquetFile.iter_batches`.
- **NPY**: an (n, 3) array x, y, z or (n, 4) array time, x, y, z, memory-mapped.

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

import io
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from .._errors import InputError
from .._units import POSE_NAMES
from ..recording import RAW_UNITS, Recording, RecordingStream, concat
from .files import check_input_file

__all__ = ["POSE_NAMES", "read_table", "scan_table"]

_UNKNOWN_POSE = pa.array(["", "unknown", "?", "none", "nan", "na", "n/a", "-1"])
_HEAD_BYTES = 1 << 18
_HEAD_ROWS = 10_000
_BLOCK_BYTES = 1 << 20  # pyarrow keeps a few dozen blocks in flight: keep them small
_READ_CHUNK = 1 << 20
_ROLES = ("x", "y", "z", "time", "temperature", "pose")

_ACC_RE = re.compile(
    r"^(?:(?:a|acc|accel|acceleration|accelerometer|linear_acceleration)_?)?"
    r"(?:axis_?)?([xyz])(?:_?axis)?$"
)
_TIME_RE = re.compile(
    r"^(?:t|time|times|timestamp|timestamps|time_stamp|seconds|sec|secs|datetime|date_time"
    r"|unix_time|unixtime|epoch|elapsed|elapsed_time)$"
)
_TEMP_RE = re.compile(r"^(?:temperature|temp|temperature_sensor)$")
_ACC_UNITS = {
    "g": "g", "mg": "unknown", "mps2": "m/s^2", "m_s2": "m/s^2", "m_s_2": "m/s^2",
    "ms2": "m/s^2", "ms_2": "m/s^2", "counts": "counts", "count": "counts", "lsb": "counts",
    "raw": "counts", "adc": "counts",
}  # fmt: skip
_TIME_UNITS = {"s": 1.0, "sec": 1.0, "secs": 1.0, "ms": 1e3, "msec": 1e3, "us": 1e6, "ns": 1e9}
_TEMP_UNITS = {"c", "degc", "deg_c", "celsius", "degrees_c"}
_UNIT_ALIASES = {"m/s2": "m/s^2", "m/s²": "m/s^2", "mps2": "m/s^2", "count": "counts"}
_ISO_RE = re.compile(r"^\s*\d{4}-\d{2}-\d{2}([T ]\d{1,2}:\d{2}.*)?$")
_CONV_RE = re.compile(r"In CSV column #(\d+): .*invalid value '(.*)'")


@dataclass(frozen=True)
class _Columns:
    """Which source column plays which role, and what the names say about units."""

    roles: dict[str, str]  # role -> source column name
    units: str = "unknown"
    time_divisor: float | None = None  # from a header suffix such as "time_ms"


@dataclass(frozen=True)
class _Source:
    """An opened table: how to iterate it as role-named pyarrow tables."""

    path: Path
    format: str
    columns: _Columns
    batches: Callable[[int], Iterator[pa.Table]]
    units: str = "unknown"
    line_offset: int | None = None  # file lines before data row 1 (text formats)
    n_rows: int | None = None
    rows_estimate: int | None = None  # from the file size, where n_rows is unknown
    fs_hint: float | None = None
    time_divisor: float = 1.0
    metadata: Mapping[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------------- public


def read_table(
    path: str | Path,
    *,
    columns: Sequence[str] | Mapping[str, str | None] | str | None = None,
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
        ``acc`` (n, 3) float64 C-contiguous, raw units; ``time`` (n,) s; ``temperature``
        (n,) degC; ``pose`` (n,) int8; ``metadata`` with ``path``, ``format``, ``columns``.

    Raises
    ------
    InputError
        With a one-line message naming the file, the problem and the fix.
    """
    src = _open_source(path, columns, units)
    size = _check_chunk_size(_READ_CHUNK if chunk_size is None else chunk_size)
    rec = concat(_to_recording(t, src, start, 1.0) for start, t in _tables(src, size))
    _check_samples(rec, src, 0, None, whole=True)
    return replace(rec, fs=_sample_rate(fs, rec.time, src))


def scan_table(
    path: str | Path,
    *,
    columns: Sequence[str] | Mapping[str, str | None] | str | None = None,
    fs: float | None = None,
    units: str | None = None,
    chunk_size: int = 1_000_000,
) -> RecordingStream:
    """Open a table for reading in chunks of `chunk_size` samples.

    Parameters are those of `read_table`. The sample rate comes from the median time step
    of the first 10 000 rows. Each iteration of the returned stream re-reads the file from
    its start; memory stays bounded by `chunk_size`. Errors in rows after the first 10 000
    (text in a cell, NaN rows, time going back) are raised during the iteration, with the
    row where they occur.

    Returns
    -------
    RecordingStream
        Yields `Recording` chunks of at most `chunk_size` samples; ``n_samples`` is set for
        Parquet and NPY.
    """
    src = _open_source(path, columns, units)
    size = _check_chunk_size(chunk_size)
    head = _head(src)
    _check_samples(head, src, 0, None, whole=False)
    rate = _sample_rate(fs, head.time, src)
    return RecordingStream(
        open_chunks=partial(_stream, src, size, rate),
        fs=rate,
        units=src.units,
        metadata=src.metadata,
        n_samples=src.n_rows,
        n_estimate=src.rows_estimate,
    )


# ----------------------------------------------------------------------- iteration


def _tables(src: _Source, size: int) -> Iterator[tuple[int, pa.Table]]:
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


def _stream(src: _Source, size: int, fs: float) -> Iterator[Recording]:
    last: float | None = None
    for start, tbl in _tables(src, size):
        rec = _to_recording(tbl, src, start, fs)
        _check_samples(rec, src, start, last, whole=False)
        if rec.time is not None and len(rec):
            last = float(rec.time[-1])
        yield rec


def _head(src: _Source) -> Recording:
    """The first rows of the source, converted (for the sample rate)."""
    for _, tbl in _tables(src, _HEAD_ROWS):
        return _to_recording(tbl, src, 0, 1.0)
    raise InputError(f"{src.path}: holds zero samples; give a file with data rows")


# ------------------------------------------------------------------------ opening


def _open_source(path: str | Path, columns: Any, units: str | None) -> _Source:
    """Check the file, sniff its format and columns, and fix the time unit."""
    p = check_input_file(path)
    if p.stat().st_size == 0:
        raise InputError(f"{p}: file is empty; give a file with a header and data rows")
    units = _check_units(units)
    with p.open("rb") as f:
        magic = f.read(8)
    if magic.startswith(b"\x93NUMPY"):
        src = _open_npy(p, columns)
    elif magic.startswith(b"PAR1"):
        src = _open_parquet(p, columns)
    elif p.suffix.lower() in (".npy", ".parquet", ".pq"):
        raise InputError(f"{p}: not a valid {p.suffix} file (bad magic bytes); re-export it")
    else:
        src = _open_text(p, columns, magic.startswith(b"\x1f\x8b"))
    src = replace(src, units=units or src.columns.units)
    return replace(src, time_divisor=_time_divisor(src, _head(src)))


def _check_units(units: str | None) -> str | None:
    if units is None:
        return None
    u = _UNIT_ALIASES.get(units, units)
    if u not in RAW_UNITS:
        raise InputError(f"`units` must be one of {', '.join(RAW_UNITS)}, got {units!r}")
    return u


def _check_chunk_size(size: Any) -> int:
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
        raise InputError(f"`chunk_size` must be a positive integer, got {size!r}")
    return int(size)


def _metadata(path: Path, fmt: str, cols: _Columns) -> dict[str, Any]:
    return {"path": str(path), "format": fmt, "columns": dict(cols.roles)}


# --------------------------------------------------------------------------- text


@dataclass(frozen=True)
class _TextLayout:
    path: Path
    gz: bool
    delimiter: str  # "," "\t" ";" or " " (runs of whitespace)
    skip: int  # lines before the header (or the data)
    header: bool
    names: list[str]


def _open_text(p: Path, columns: Any, gz: bool) -> _Source:
    head = _read_head(p, gz)
    lines, complete = _head_lines(p, head)
    skip, fs_hint = _preamble(lines)
    if skip >= len(lines):
        raise InputError(f"{p}: holds no data rows; give a file with a header and data rows")
    delim = _sniff_delimiter(p, lines[skip:])
    first = _parse_head(p, lines[skip:], delim, header=None, names=None)
    header = _is_header([str(v) for v in first.slice(0, 1).to_pylist()[0].values()])
    names = _column_names(first, header)
    rows = _parse_head(p, lines[skip:], delim, header=header, names=names)
    if rows.num_rows == 0:
        what = "only a header" if header else "no data rows"
        raise InputError(f"{p}: holds {what}; give a file with data rows below the header")
    cols = _resolve_columns(p, names, columns, headerless=not header)
    layout = _TextLayout(p, gz, delim, skip, header, names)
    types = _text_types(p, cols, rows)
    fmt = {"\t": "tsv", " ": "text"}.get(delim, "csv")
    return _Source(
        path=p,
        format=fmt,
        columns=cols,
        batches=partial(_csv_batches, layout, cols, types),
        line_offset=skip + int(header),
        n_rows=rows.num_rows if complete else None,
        rows_estimate=None if complete or gz else _rows_estimate(p, head, skip + int(header)),
        fs_hint=fs_hint,
        metadata=_metadata(p, fmt, cols),
    )


def _rows_estimate(p: Path, head: bytes, before: int) -> int | None:
    """Data rows of a text file from its size and the mean length of the rows in `head`
    (for progress bars; exact only when every row has the same length)."""
    lines = head[: head.rfind(b"\n") + 1].split(b"\n")[before:-1]
    if not lines:
        return None
    per_row = sum(len(line) + 1 for line in lines) / len(lines)
    preamble = sum(len(line) + 1 for line in head.split(b"\n")[:before])
    return max(int((p.stat().st_size - preamble) / per_row), 1)


def _read_head(p: Path, gz: bool) -> bytes:
    with _open_raw(p, gz) as f:
        try:
            head = f.read(_HEAD_BYTES)
        except OSError as exc:
            raise _read_error(p, gz, exc) from None
    if head.startswith(b"MATLAB") or head.startswith(b"\x89HDF"):
        raise InputError(
            f"{p}: is a binary MATLAB .mat file, which accelcal does not read (only ASCII "
            "'t x y z' text named .mat, as imu_tk writes); export it to CSV in MATLAB with "
            "writematrix(data, 'data.csv')"
        )
    if b"\x00" in head:
        raise InputError(
            f"{p}: is a binary file, not a text table; convert it to CSV, Parquet or NPY "
            "(device files .cwa/.gt3x/.bin/.agdc are read by accelcal.io.read)"
        )
    return head


def _read_error(p: Path, gz: bool, exc: OSError) -> InputError:
    """A read that failed: for a .gz, a damaged or cut-short compressed stream."""
    msg = " ".join(str(exc).split()) or type(exc).__name__
    if gz:
        return InputError(
            f"{p}: the gzip stream is damaged or cut short ({msg}); copy the file again, or "
            "compress the table again from its source"
        )
    return InputError(f"{p}: cannot read: {msg}")


def _open_raw(p: Path, gz: bool) -> pa.NativeFile:
    try:
        return pa.input_stream(str(p), compression="gzip" if gz else None)
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc}") from None


def _head_lines(p: Path, head: bytes) -> tuple[list[str], bool]:
    complete = len(head) < _HEAD_BYTES
    if not complete:
        head = head[: head.rfind(b"\n") + 1]
    try:
        text = head.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{p}: is not UTF-8 text; save it as UTF-8 CSV") from None
    lines = text.splitlines()
    if not any(line.strip() for line in lines):
        raise InputError(f"{p}: file is empty; give a file with a header and data rows")
    return lines, complete


def _preamble(lines: list[str]) -> tuple[int, float | None]:
    """Lines to skip before the header (ActiGraph preamble, comments, blanks), and fs."""
    skip, fs = 0, None
    if lines[0].startswith("---") and "actigraph" in lines[0].lower():
        m = re.search(r"\bat (\d+(?:\.\d+)?) Hz", lines[0])
        fs = float(m[1]) if m else None
        ends = [i for i, line in enumerate(lines[1:], 1) if line.startswith("-----")]
        skip = ends[0] + 1 if ends else 1
    while skip < len(lines) and (not lines[skip].strip() or lines[skip].lstrip()[:1] == "#"):
        skip += 1
    return skip, fs


def _sniff_delimiter(p: Path, lines: list[str]) -> str:
    """Comma, tab or semicolon if on every line (same count preferred), else whitespace."""
    sample = [line for line in lines[:50] if line.strip()]
    body = sample[1:] if len(sample) > 1 else sample
    order = ["\t", ",", ";"] if p.suffix.lower() in (".tsv", ".tab") else [",", "\t", ";"]
    present = [d for d in order if all(d in line for line in body)]
    same = [d for d in present if len({line.count(d) for line in body}) == 1]
    if same or present:
        return (same or present)[0]
    if all(len(line.split()) > 1 for line in body):
        return " "
    used = [d for d in order if any(d in line for line in sample)]
    if used:
        return max(used, key=lambda d: sum(line.count(d) for line in sample))
    raise InputError(
        f"{p}: holds only one column; accelcal needs x, y, z columns separated by "
        "commas, tabs, semicolons or spaces"
    )


def _squeeze(data: bytes) -> bytes:
    """Whitespace-separated lines as comma-separated ones (runs of blanks -> one comma).

    `data` holds whole lines. Plain `bytes.replace` passes run at C speed.
    """
    data = data.replace(b"\r\n", b"\n").replace(b"\t", b" ")
    while b"  " in data:
        data = data.replace(b"  ", b" ")
    data = data.replace(b"\n ", b"\n").replace(b" \n", b"\n")
    data = data[1:] if data.startswith(b" ") else data
    data = data[:-1] if data.endswith(b" ") else data
    return data.replace(b" ", b",")


class _Squeezed(io.RawIOBase):
    """A read-only byte stream: whitespace-separated text seen as comma-separated."""

    def __init__(self, raw: Any) -> None:
        self._raw = raw
        self._tail = b""
        self._out = memoryview(b"")
        self._eof = False

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: Any) -> int:
        while not len(self._out) and not self._eof:
            self._fill()
        n = min(len(buffer), len(self._out))
        buffer[:n] = self._out[:n]
        self._out = self._out[n:]
        return n

    def _fill(self) -> None:
        block = self._raw.read(1 << 20)
        if block:
            data = self._tail + block
            cut = data.rfind(b"\n") + 1
            data, self._tail = data[:cut], data[cut:]
        else:
            data, self._tail, self._eof = self._tail, b"", True
        self._out = memoryview(_squeeze(data))

    def close(self) -> None:
        self._raw.close()
        super().close()


def _csv_options(
    layout: _TextLayout, types: dict[str, pa.DataType], include: list[str]
) -> dict[str, Any]:
    delimiter = "," if layout.delimiter == " " else layout.delimiter
    return {
        "read_options": pacsv.ReadOptions(
            column_names=layout.names,
            skip_rows=layout.skip + int(layout.header),
            block_size=_BLOCK_BYTES,
        ),
        "parse_options": pacsv.ParseOptions(delimiter=delimiter),
        "convert_options": pacsv.ConvertOptions(column_types=types, include_columns=include),
    }


def _open_csv(
    layout: _TextLayout, types: dict[str, pa.DataType], include: list[str]
) -> tuple[Any, pacsv.CSVStreamingReader]:
    raw = _open_raw(layout.path, layout.gz)
    stream = io.BufferedReader(_Squeezed(raw), 1 << 20) if layout.delimiter == " " else raw
    try:
        return stream, pacsv.open_csv(stream, **_csv_options(layout, types, include))
    except (pa.ArrowInvalid, OSError) as exc:
        stream.close()
        raise _csv_error(exc, layout) from None


def _csv_batches(
    layout: _TextLayout, cols: _Columns, types: dict[str, pa.DataType], size: int
) -> Iterator[pa.Table]:
    include = list(cols.roles.values())
    stream, reader = _open_csv(layout, types, include)
    try:
        while True:
            try:
                batch = reader.read_next_batch()
            except StopIteration:
                return
            except (pa.ArrowInvalid, OSError) as exc:
                raise _csv_error(exc, layout) from None
            yield pa.Table.from_batches([batch]).rename_columns(list(cols.roles))
    finally:
        stream.close()


def _csv_error(exc: Exception, layout: _TextLayout) -> InputError:
    if isinstance(exc, OSError) and not isinstance(exc, pa.ArrowInvalid):
        return _read_error(layout.path, layout.gz, exc)
    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    m = _CONV_RE.search(msg)
    if m and int(m[1]) < len(layout.names):
        name, value = layout.names[int(m[1])], m[2]
        row = _find_text_row(layout, name, value)
        return InputError(
            f"{layout.path}: column {name!r} holds text {value!r}{row}, expected a number; "
            "fix or delete that row, or pick other columns with --columns x,y,z"
        )
    return InputError(
        f"{layout.path}: cannot parse the table: {msg}; check that every row has "
        f"{len(layout.names)} fields separated by the same delimiter"
    )


def _find_text_row(layout: _TextLayout, name: str, value: str) -> str:
    """Where `value` first appears in column `name` (" at row r (line l)"), or ""."""
    stream, reader = _open_csv(layout, {name: pa.string()}, [name])
    start = 0
    try:
        for batch in reader:
            i = pc.index(batch.column(0), value).as_py()
            if i >= 0:
                row = start + i + 1
                return f" at row {row} (line {row + layout.skip + int(layout.header)})"
            start += batch.num_rows
    except (pa.ArrowInvalid, OSError):
        return ""
    finally:
        stream.close()
    return ""


def _parse_head(
    p: Path, lines: list[str], delim: str, header: bool | None, names: list[str] | None
) -> pa.Table:
    """Parse the first lines with pyarrow: all cells as strings when `names` is given."""
    data = "\n".join(lines).encode() + b"\n"
    if delim == " ":
        data, delim = _squeeze(data), ","
    ropts = pacsv.ReadOptions(  # no threads for a few lines (and none left at exit)
        autogenerate_column_names=names is None, column_names=names,
        skip_rows=int(bool(header)), use_threads=False,
    )
    types = {n: pa.string() for n in names} if names else None
    try:
        return pacsv.read_csv(
            pa.BufferReader(data),
            read_options=ropts,
            parse_options=pacsv.ParseOptions(delimiter=delim),
            convert_options=pacsv.ConvertOptions(column_types=types),
        )
    except pa.ArrowInvalid as exc:
        msg = str(exc).splitlines()[0]
        raise InputError(
            f"{p}: cannot parse the table: {msg}; check that every row has the same "
            "number of fields"
        ) from None


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _is_header(cells: list[str]) -> bool:
    return not all(_is_number(c) or _ISO_RE.match(c) for c in cells)


def _column_names(first: pa.Table, header: bool) -> list[str]:
    if not header:
        return [str(i + 1) for i in range(first.num_columns)]
    names: list[str] = []
    for i, cell in enumerate(first.slice(0, 1).to_pylist()[0].values()):
        name = str(cell).strip() or f"column_{i + 1}"
        names.append(name if name not in names else f"{name}_{i + 1}")
    return names


def _text_types(p: Path, cols: _Columns, rows: pa.Table) -> dict[str, pa.DataType]:
    types: dict[str, pa.DataType] = {}
    for role, name in cols.roles.items():
        types[name] = pa.string() if role == "pose" else pa.float64()
    tname = cols.roles.get("time")
    if tname is not None:
        types[tname] = _time_type(p, tname, rows.column(tname).to_pylist())
    return types


def _time_type(p: Path, name: str, values: list[str | None]) -> pa.DataType:
    first = next((v.strip() for v in values if v and v.strip()), None)
    if first is None or _is_number(first):
        return pa.float64()
    if _ISO_RE.match(first):
        return pa.string()
    raise InputError(
        f"{p}: time column {name!r} holds {first!r}, neither seconds nor an ISO date-time "
        "such as 2024-01-31T12:00:00.000; fix it or name the columns with --columns"
    )


# ------------------------------------------------------------------ parquet and npy


def _open_parquet(p: Path, columns: Any) -> _Source:
    pf = _parquet_file(p)
    cols = _resolve_columns(p, list(pf.schema_arrow.names), columns, headerless=False)
    n = pf.metadata.num_rows
    if n == 0:
        raise InputError(f"{p}: holds zero samples; give a file with data rows")
    return _Source(
        path=p,
        format="parquet",
        columns=cols,
        batches=partial(_parquet_batches, p, cols),
        n_rows=n,
        metadata=_metadata(p, "parquet", cols),
    )


def _parquet_file(p: Path) -> pq.ParquetFile:
    try:
        return pq.ParquetFile(p, pre_buffer=False)  # pre_buffer reads the whole file
    except (pa.ArrowException, OSError) as exc:
        msg = str(exc).splitlines()[0]
        raise InputError(f"{p}: not a readable Parquet file ({msg}); re-export it") from None


def _parquet_batches(p: Path, cols: _Columns, size: int) -> Iterator[pa.Table]:
    pf = _parquet_file(p)
    try:
        for batch in pf.iter_batches(batch_size=size, columns=list(cols.roles.values())):
            yield pa.Table.from_batches([batch]).rename_columns(list(cols.roles))
    finally:
        pf.close()


def _open_npy(p: Path, columns: Any) -> _Source:
    if columns is not None:
        raise InputError(
            f"{p}: `columns` (--columns) applies to tables with named columns; an NPY file "
            "holds an (n, 3) x, y, z or (n, 4) time, x, y, z array"
        )
    arr = _load_npy(p)
    names = ["time", "x", "y", "z"] if arr.shape[1] == 4 else ["x", "y", "z"]
    cols = _Columns(roles={n: n for n in ("x", "y", "z", "time") if n in names})
    return _Source(
        path=p,
        format="npy",
        columns=cols,
        batches=partial(_npy_batches, p, names),
        n_rows=int(arr.shape[0]),
        metadata=_metadata(p, "npy", cols),
    )


def _load_npy(p: Path) -> np.ndarray:
    try:
        arr = np.load(p, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(
            f"{p}: not a readable NPY file ({exc}); re-save it with numpy.save"
        ) from None
    if arr.dtype.names or not (
        np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
    ):
        raise InputError(f"{p}: NPY dtype {arr.dtype} is not real numbers; save a float array")
    if arr.ndim != 2 or arr.shape[1] not in (3, 4):
        raise InputError(
            f"{p}: NPY array has shape {arr.shape}; expected (n, 3) x, y, z or (n, 4) time, x, y, z"
        )
    if arr.shape[0] == 0:
        raise InputError(f"{p}: holds zero samples; give a file with data rows")
    return arr


def _npy_batches(p: Path, names: list[str], size: int) -> Iterator[pa.Table]:
    arr = np.load(p, mmap_mode="r", allow_pickle=False)
    for start in range(0, arr.shape[0], size):
        block = np.asarray(arr[start : start + size], dtype=np.float64)
        yield pa.table({n: block[:, i] for i, n in enumerate(names)})


# --------------------------------------------------------------------- columns


def _norm(text: str) -> str:
    s = text.strip().lower().replace("²", "2").replace("^", "").replace("µ", "u")
    s = s.replace("°", "deg")
    return re.sub(r"[^a-z0-9]+", "_", s).strip("_")


def _classify(name: str) -> tuple[str, str | None] | None:
    """``(role, unit token)`` for a column name, or None if it plays no role."""
    m = re.match(r"^(.*?)\s*[\(\[\{](.*)[\)\]\}]\s*$", name)
    base, unit = (_norm(m[1]), _norm(m[2])) if m else (_norm(name), None)
    candidates = [(base, unit)]
    if unit is None and "_" in base:
        stem, _, token = base.rpartition("_")
        candidates.append((stem, token))
    for stem, token in candidates:
        role = _role(stem, token)
        if role is not None:
            return role, token
    return None


def _role(stem: str, token: str | None) -> str | None:
    m = _ACC_RE.match(stem)
    if m and (token is None or token in _ACC_UNITS):
        return m[1]
    if _TIME_RE.match(stem) and (token is None or token in _TIME_UNITS):
        return "time"
    if _TEMP_RE.match(stem) and (token is None or token in _TEMP_UNITS):
        return "temperature"
    if stem == "pose" and token is None:
        return "pose"
    return None


def _resolve_columns(p: Path, names: list[str], columns: Any, headerless: bool) -> _Columns:
    explicit = _explicit_columns(p, names, columns)
    found = _find_by_name(p, [n for n in names if n not in explicit.values()])
    if headerless and not any(r in explicit or r in found for r in "xyz"):
        found = _positional(p, names)
    roles = {r: found[r] for r in _ROLES if r in found and r not in explicit}
    roles.update({r: n for r, n in explicit.items() if n is not None})
    missing = [r for r in "xyz" if r not in roles]
    if missing:
        raise _missing_columns(p, names, missing)
    ordered = {r: roles[r] for r in _ROLES if r in roles}
    return _Columns(ordered, _guess_units(ordered), _time_hint(ordered.get("time")))


def _missing_columns(p: Path, names: list[str], missing: list[str]) -> InputError:
    shown = ", ".join(repr(n) for n in names[:20]) + (", ..." if len(names) > 20 else "")
    if len(names) < 3:
        return InputError(
            f"{p}: found only {len(names)} column(s) ({shown}); need three acceleration "
            "columns x, y, z"
        )
    return InputError(
        f"{p}: cannot find acceleration column(s) {', '.join(missing)} among {shown}; "
        "name them with --columns x,y,z (e.g. --columns ax,ay,az)"
    )


def _explicit_columns(p: Path, names: list[str], columns: Any) -> dict[str, str | None]:
    if columns is None:
        return {}
    if isinstance(columns, str):
        columns = [c.strip() for c in columns.split(",")]
    if isinstance(columns, Mapping):
        spec = dict(columns)
        bad = [k for k in spec if k not in _ROLES]
        if bad or not all(k in spec for k in "xyz"):
            raise InputError(
                f"`columns` mapping needs keys x, y, z (and optionally time, temperature, "
                f"pose), got {sorted(map(str, spec))}"
            )
    elif isinstance(columns, Sequence) and len(columns) == 3:
        spec = dict(zip("xyz", columns, strict=True))
    else:
        raise InputError(
            f"`columns` must name three columns x,y,z or map roles to columns, got {columns!r}"
        )
    lookup: dict[str, str] = {}
    for n in names:
        lookup.setdefault(n.strip().lower(), n)
    out: dict[str, str | None] = {}
    for role, want in spec.items():
        if want is None:
            out[role] = None
            continue
        if str(want).strip().lower() not in lookup:
            shown = ", ".join(repr(n) for n in names[:20])
            raise InputError(
                f"{p}: no column {want!r} for {role}; the file has {shown}; fix --columns"
            )
        out[role] = lookup[str(want).strip().lower()]
    chosen = [n for n in out.values() if n is not None]
    if len(set(chosen)) != len(chosen):
        raise InputError(f"`columns` uses the same column for two roles: {spec}")
    return out


def _find_by_name(p: Path, names: list[str]) -> dict[str, str]:
    hits: dict[str, list[str]] = {}
    for name in names:
        c = _classify(name)
        if c is not None:
            hits.setdefault(c[0], []).append(name)
    for axis in "xyz":
        if len(hits.get(axis, [])) > 1:
            raise InputError(
                f"{p}: several columns could be {axis}: {', '.join(hits[axis])}; choose "
                "with --columns x,y,z"
            )
    return {role: found[0] for role, found in hits.items()}


def _positional(p: Path, names: list[str]) -> dict[str, str]:
    if len(names) < 3:
        raise _missing_columns(p, names, ["x", "y", "z"])
    if len(names) == 3:
        return dict(zip("xyz", names, strict=True))
    return dict(zip(("time", "x", "y", "z"), names[:4], strict=True))


def _guess_units(roles: Mapping[str, str]) -> str:
    found = set()
    for axis in "xyz":
        c = _classify(roles[axis])
        found.add(_ACC_UNITS.get(c[1] or "", "unknown") if c else "unknown")
    return found.pop() if len(found) == 1 else "unknown"


def _time_hint(name: str | None) -> float | None:
    c = _classify(name) if name is not None else None
    return _TIME_UNITS.get(c[1] or "") if c else None


# ------------------------------------------------------------------- conversion


def _to_recording(tbl: pa.Table, src: _Source, start: int, fs: float) -> Recording:
    """Turn a role-named table of `n` rows into a Recording (no checks of the values)."""
    names = set(tbl.column_names)
    # column by column (Fortran order): each axis is one contiguous copy of its column,
    # and the still detector's kernel reads either layout in place
    acc = np.empty((tbl.num_rows, 3), dtype=np.float64, order="F")
    for i, axis in enumerate("xyz"):
        acc[:, i] = _floats(tbl, axis, src, start)
    return Recording(
        acc=acc,
        fs=fs,
        units=src.units,
        time=_seconds(tbl, src, start) if "time" in names else None,
        temperature=_floats(tbl, "temperature", src, start) if "temperature" in names else None,
        pose=_pose_codes(tbl, src, start) if "pose" in names else None,
        metadata=src.metadata,
    )


def _where(src: _Source, start: int, index: int) -> str:
    row = start + index + 1
    line = "" if src.line_offset is None else f" (line {row + src.line_offset})"
    return f"row {row}{line}"


def _floats(tbl: pa.Table, role: str, src: _Source, start: int) -> np.ndarray:
    col = tbl.column(role)
    try:
        col = pc.cast(col, pa.float64())
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        values = col.to_pylist()
        i = next((k for k, v in enumerate(values) if v is not None and not _is_number(str(v))), 0)
        raise InputError(
            f"{src.path}: column {src.columns.roles[role]!r} holds {values[i]!r} at "
            f"{_where(src, start, i)}, expected a number; fix or delete that row"
        ) from None
    return np.asarray(col.to_numpy(), dtype=np.float64)


def _seconds(tbl: pa.Table, src: _Source, start: int) -> np.ndarray:
    col = tbl.column("time")
    if pa.types.is_timestamp(col.type):
        ns = pc.cast(pc.cast(col, pa.timestamp("ns")), pa.int64()).to_numpy()
        return np.asarray(ns, dtype=np.float64) / 1e9
    if pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
        return _iso_seconds(col, src, start)
    return _floats(tbl, "time", src, start) / src.time_divisor


def _iso_seconds(col: pa.ChunkedArray, src: _Source, start: int) -> np.ndarray:
    import polars as pl

    text = pl.Series(pc.utf8_trim_whitespace(col).combine_chunks())
    parsed = text.str.to_datetime(time_unit="ns", time_zone="UTC", strict=False)
    bad = (parsed.is_null() & (text.fill_null("") != "")).to_numpy()
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(
            f"{src.path}: time column {src.columns.roles['time']!r} holds {text[i]!r} at "
            f"{_where(src, start, i)}, not an ISO date-time like the rows before; fix it"
        )
    ns = parsed.dt.epoch("ns").to_numpy()
    return np.asarray(ns, dtype=np.float64) / 1e9


def _pose_codes(tbl: pa.Table, src: _Source, start: int) -> np.ndarray:
    text = pc.utf8_lower(pc.utf8_trim_whitespace(pc.cast(tbl.column("pose"), pa.string())))
    codes = pc.index_in(text, value_set=pa.array(POSE_NAMES))
    unknown = pc.or_kleene(pc.is_null(text), pc.is_in(text, value_set=_UNKNOWN_POSE))
    bad = np.asarray(pc.and_(pc.is_null(codes), pc.invert(unknown)).to_numpy(), dtype=bool)
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(
            f"{src.path}: column {src.columns.roles['pose']!r} holds pose "
            f"{text[i].as_py()!r} at {_where(src, start, i)}; use +x, -x, +y, -y, +z, -z "
            "(that axis points up) or leave it empty"
        )
    return np.asarray(pc.fill_null(codes, -1).to_numpy(), dtype=np.int8)


# ------------------------------------------------------------------- checks


def _time_divisor(src: _Source, head: Recording) -> float:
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


def _check_samples(
    rec: Recording, src: _Source, start: int, last: float | None, *, whole: bool
) -> None:
    """Refuse rows with NaN/inf/empty cells and times that go back."""
    # a finite sum means finite values (one pass, no temporary); otherwise (a non-finite
    # value, or huge ones whose sum overflows) look row by row
    with np.errstate(over="ignore", invalid="ignore"):
        finite = np.isfinite(np.sum(rec.acc)) and (
            rec.time is None or np.isfinite(np.sum(rec.time)))
    bad = None if finite else ~np.isfinite(rec.acc).all(axis=1)
    if bad is not None and rec.time is not None:
        bad |= ~np.isfinite(rec.time)
    if bad is not None and bad.any():
        scope = "" if whole else f" (in rows {start + 1}..{start + len(rec)})"
        raise InputError(
            f"{src.path}: {int(bad.sum())} rows{scope} hold empty, NaN or infinite values, "
            f"the first at {_where(src, start, int(np.argmax(bad)))}; remove or fill them"
        )
    if rec.time is not None and len(rec):
        t = rec.time
        prev = t[0] if last is None else last
        if t[0] < prev or np.any(t[1:] < t[:-1]):
            back = np.diff(t, prepend=prev) < 0
            raise InputError(
                f"{src.path}: time goes back at {_where(src, start, int(np.argmax(back)))}; "
                "sort the rows by time or remove the repeated block"
            )


def _sample_rate(fs: float | None, time: np.ndarray | None, src: _Source) -> float:
    if fs is not None:
        return _check_fs(fs)
    if time is not None:
        return _rate_from_time(time, src)
    if src.fs_hint is not None:
        return src.fs_hint
    raise InputError(
        f"{src.path}: has no time column, so the sample rate is unknown; give it with "
        "--fs HZ (fs=... in Python), or use --points if every row is one static pose"
    )


def _check_fs(fs: Any) -> float:
    try:
        value = float(fs)
    except (TypeError, ValueError):
        raise InputError(f"`fs` must be a positive number of Hz, got {fs!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise InputError(f"`fs` must be positive, got {fs!r}")
    return value


def _rate_from_time(time: np.ndarray, src: _Source) -> float:
    if time.size < 2:
        raise InputError(f"{src.path}: a single sample gives no sample rate; give it with --fs HZ")
    step = float(np.median(np.diff(time)))
    if not step > 0:
        raise InputError(
            f"{src.path}: the median time step is zero (repeated time stamps); give the "
            "sample rate with --fs HZ"
        )
    return 1.0 / step


# ---------------------------------------------------------------------------- frames


def recording_from_frame(
    frame: Any,
    *,
    columns: Sequence[str] | Mapping[str, str | None] | str | None = None,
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
        raise InputError(f"cannot read the data frame: {exc}") from None
    p = Path("<data frame>")
    cols = _resolve_columns(p, [str(n) for n in tbl.column_names], columns, headerless=False)
    if tbl.num_rows == 0:
        raise InputError("the data frame holds zero rows")

    def batches(size: int) -> Iterator[pa.Table]:
        sel = tbl.select(list(cols.roles.values())).rename_columns(list(cols.roles))
        yield from (pa.Table.from_batches([b]) for b in sel.to_batches(max_chunksize=size))

    src = _Source(path=p, format="frame", columns=cols, batches=batches,
                  units=_check_units(units) or cols.units, n_rows=tbl.num_rows,
                  metadata={"format": "frame"})
    rec = concat(_to_recording(t, src, start, 1.0) for start, t in _tables(src, _READ_CHUNK))
    _check_samples(rec, src, 0, None, whole=True)
    return replace(rec, fs=_sample_rate(fs, rec.time, src))
