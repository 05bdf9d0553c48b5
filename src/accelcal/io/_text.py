"""Text tables (CSV, TSV, whitespace-separated, optionally gzip-compressed): sniffing the
layout (preamble, delimiter, header, column names and types) from the first 256 kB, then
streaming the rows through pyarrow's CSV reader in blocks of 1 MB.

`open_text` returns the `Source` that `accelcal.io.tables` iterates (`open_text_file`, the
text format's source in `accelcal.io._formats`, refuses first what is no recording).
Whitespace-separated text is seen as comma-separated on the fly (`_SqueezedCsv`), so one
parser serves every layout. Arrow's threads are never handed a Python object (a file
object, the bytes of a block): one released there at interpreter exit would abort the
process.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv

from .._errors import InputError
from .._hints import Hint, hinted, message_of
from ._columns import Columns, resolve_columns
from ._source import Source, is_number, metadata

__all__ = ["open_text", "open_text_file"]

_HEAD_BYTES = 1 << 18
_BLOCK_BYTES = 1 << 20  # pyarrow keeps a few dozen blocks in flight: keep them small
_ISO_RE = re.compile(r"^\s*\d{4}-\d{2}-\d{2}([T ]\d{1,2}:\d{2}.*)?$")
_CONV_RE = re.compile(r"In CSV column #(\d+): .*invalid value '(.*)'")
_BLOCK_ROW_RE = re.compile(r"Row #\d+: ")
_GZIP_MAGIC = b"\x1f\x8b"


def open_text_file(p: Path, columns: Any) -> Source:
    """`open_text` of `p`, gzip-compressed or not as its first bytes say, after refusing a
    text file that is not a recording (`_refuse_non_recording`)."""
    _refuse_non_recording(p)
    with p.open("rb") as f:
        gz = f.read(2) == _GZIP_MAGIC
    return open_text(p, columns, gz)


_GIVE_AS_CALIBRATION = ("give it as the calibration (accelcal apply CAL INPUT -o OUT; "
                        "in Python, accelcal.Calibration.load)")
_NOT_RECORDINGS = {  # what a text file that is not a recording is, and what to do with it
    "calibration": _GIVE_AS_CALIBRATION,
    "ggir": "give it as the calibration (accelcal apply TABLE INPUT -o OUT, or "
            "--ggir-coefficients TABLE; in Python, accelcal.ggir.parse_csv)",
    "json": "give a recording here (a CSV, Parquet or NPY table, or a device file)",
}


def _refuse_non_recording(p: Path) -> None:
    """A calibration, a GGIR coefficient table or another JSON file where a recording is
    expected: say what it is, not what the table parser stumbles on."""
    from ._sniff import sniff

    found = sniff(p)
    if found.kind in _NOT_RECORDINGS:
        raise InputError(f"{p}: is {found.label}, not a recording: "
                         f"{_NOT_RECORDINGS[found.kind]}")


@dataclass(frozen=True)
class _TextLayout:
    path: Path
    gz: bool
    delimiter: str  # "," "\t" ";" or " " (runs of whitespace)
    skip: int  # lines before the header (or the data)
    header: bool
    names: list[str]


def open_text(p: Path, columns: Any, gz: bool) -> Source:
    """The layout of text file `p` (gzip-compressed when `gz`), checked on its first rows."""
    head = _read_head(p, gz)
    lines, complete = _head_lines(p, head)
    skip, fs_hint = _preamble(lines) if lines else (0, None)
    if not complete and len(lines) - skip < 2:  # the header or first row is cut off
        raise _long_line(p, gz, skip)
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
    cols = resolve_columns(p, names, columns, headerless=not header)
    layout = _TextLayout(p, gz, delim, skip, header, names)
    types = _text_types(p, cols, rows)
    fmt = {"\t": "tsv", " ": "text"}.get(delim, "csv")
    return Source(
        path=p,
        format=fmt,
        columns=cols,
        batches=partial(_csv_batches, layout, cols, types),
        line_offset=skip + int(header),
        n_rows=rows.num_rows if complete else None,
        rows_estimate=None if complete or gz else _rows_estimate(p, head, skip + int(header)),
        fs_hint=fs_hint,
        metadata=metadata(p, fmt, cols),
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
        raise InputError(f"{p}: cannot read: " + message_of(exc)) from None


def _head_lines(p: Path, head: bytes) -> tuple[list[str], bool]:
    complete = len(head) < _HEAD_BYTES
    if not complete:
        head = head[: head.rfind(b"\n") + 1]
    try:
        text = head.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{p}: is not UTF-8 text; save it as UTF-8 CSV") from None
    lines = text.splitlines()
    if complete and not any(line.strip() for line in lines):
        raise InputError(f"{p}: file is empty; give a file with a header and data rows")
    return lines, complete


_LONG_LINE_CAP = 1 << 26  # bytes read to see a header longer than the head (64 MB)


def _long_line(p: Path, gz: bool, skip: int) -> InputError:
    """The error of a table whose header (line `skip`) or first data row is longer than
    the head that the layout is sniffed from: what the header holds, in one line."""
    with _open_raw(p, gz) as f:
        try:
            data = f.read(_LONG_LINE_CAP)
        except OSError as exc:
            return _read_error(p, gz, exc)
    line = data.split(b"\n", skip + 1)[skip] if data.count(b"\n") > skip else data[skip:]
    header = line.decode("utf-8", errors="replace").strip()
    sep = max((",", "\t", ";"), key=header.count)
    names = [n.strip() for n in (header.split(sep) if sep in header else header.split())]
    long = f"{len(line):,} bytes{'' if len(line) < _LONG_LINE_CAP else ' or more'}"
    roles = {_role_of(n) for n in names}
    if not {"x", "y", "z"} <= roles:
        shown = ", ".join(repr(n[:20]) for n in names[:3])
        return InputError(
            f"{p}: no x, y, z acceleration columns among the {len(names):,} columns of its "
            f"first line ({shown}, ...; {long}): not a table of accelerometer readings; give "
            + hinted("a table with x, y, z columns (or name them with ",
                     Hint("columns", "x,y,z"), ")"))
    return InputError(
        f"{p}: its header has {len(names):,} columns, a line of {long}: longer than the "
        f"{_HEAD_BYTES // 1024} kB accelcal reads a header from; keep the columns needed "
        "(time, x, y, z, ...) and save the table again")


def _role_of(name: str) -> str | None:
    from ._columns import column_role

    return column_role(name)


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


class _SqueezedCsv:
    """pyarrow's CSV parsing of whitespace-separated text, in blocks of whole lines: each
    block is read and squeezed to commas here, then parsed from memory Arrow owns.

    Not pyarrow's streaming reader over a Python file object: its threads hold the file,
    and the one that releases it last may do so while the interpreter exits; it then
    needs the GIL, is stopped by the exiting interpreter, and the process aborts
    ("terminate called without an active exception"). Nothing here reaches Arrow's
    threads but Arrow's own buffers.
    """

    def __init__(self, raw: Any, options: dict[str, Any]) -> None:
        self._raw = raw
        self._options = options  # the first block's: its preamble and header are skipped
        self._tail = b""
        self._eof = False
        self._batches: list[pa.RecordBatch] = []

    def __iter__(self) -> Iterator[pa.RecordBatch]:
        while True:
            try:
                yield self.read_next_batch()
            except StopIteration:
                return

    def read_next_batch(self) -> pa.RecordBatch:
        """The next batch of rows; StopIteration at the end (as pyarrow's readers)."""
        while not self._batches:
            block = self._next_block()
            if block is None:
                raise StopIteration
            try:
                table = pacsv.read_csv(pa.BufferReader(_arrow_owned(block)), **self._options)
            except pa.ArrowInvalid as exc:  # its row numbers count from the block's start
                raise pa.ArrowInvalid(_BLOCK_ROW_RE.sub("", str(exc))) from None
            self._options = _after_first_block(self._options)
            self._batches = table.to_batches()
        return self._batches.pop(0)

    def _next_block(self) -> bytes | None:
        """The next `_BLOCK_BYTES` or so of whole lines, squeezed (None at the end)."""
        while not self._eof:
            data = self._raw.read(_BLOCK_BYTES)
            if data:
                data = self._tail + data
                cut = data.rfind(b"\n") + 1
                data, self._tail = data[:cut], data[cut:]
            else:
                data, self._tail, self._eof = self._tail, b"", True
            if data:
                return _squeeze(data)
        return None

    def close(self) -> None:
        self._raw.close()


def _arrow_owned(data: bytes) -> pa.Buffer:
    """`data` copied into a buffer of Arrow's memory pool (no Python object behind it)."""
    sink = pa.BufferOutputStream()
    sink.write(data)
    return sink.getvalue()


def _after_first_block(options: dict[str, Any]) -> dict[str, Any]:
    """The options of the blocks after the first: no rows to skip."""
    ropts = options["read_options"]
    if ropts.skip_rows == 0:
        return options
    later = pacsv.ReadOptions(column_names=ropts.column_names, skip_rows=0,
                              block_size=ropts.block_size, use_threads=False)
    return {**options, "read_options": later}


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
) -> tuple[Any, Any]:
    """(The stream to close, a reader of its batches): pyarrow's streaming reader on the
    file itself, or `_SqueezedCsv` for whitespace-separated text."""
    raw = _open_raw(layout.path, layout.gz)
    options = _csv_options(layout, types, include)
    if layout.delimiter == " ":
        squeezed = _SqueezedCsv(raw, {**options, "read_options": _serial(options)})
        return squeezed, squeezed
    try:
        return raw, pacsv.open_csv(raw, **options)
    except (pa.ArrowInvalid, OSError) as exc:
        raw.close()
        raise _csv_error(exc, layout) from None


def _serial(options: dict[str, Any]) -> pacsv.ReadOptions:
    """The read options without threads (a block of 1 MB is parsed at once)."""
    ropts = options["read_options"]
    return pacsv.ReadOptions(column_names=ropts.column_names, skip_rows=ropts.skip_rows,
                             block_size=ropts.block_size, use_threads=False)


def _csv_batches(
    layout: _TextLayout, cols: Columns, types: dict[str, pa.DataType], size: int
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
            + hinted("fix or delete that row, or pick other columns with ",
                     Hint("columns", "x,y,z"))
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
            pa.BufferReader(_arrow_owned(data)),  # no Python object in Arrow's threads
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


def _is_header(cells: list[str]) -> bool:
    return not all(is_number(c) or _ISO_RE.match(c) for c in cells)


def _column_names(first: pa.Table, header: bool) -> list[str]:
    if not header:
        return [str(i + 1) for i in range(first.num_columns)]
    names: list[str] = []
    for i, cell in enumerate(first.slice(0, 1).to_pylist()[0].values()):
        name = str(cell).strip() or f"column_{i + 1}"
        names.append(name if name not in names else f"{name}_{i + 1}")
    return names


def _text_types(p: Path, cols: Columns, rows: pa.Table) -> dict[str, pa.DataType]:
    types: dict[str, pa.DataType] = {}
    for role, name in cols.roles.items():
        types[name] = pa.string() if role == "pose" else pa.float64()
    tname = cols.roles.get("time")
    if tname is not None:
        types[tname] = _time_type(p, tname, rows.column(tname).to_pylist())
    return types


def _time_type(p: Path, name: str, values: list[str | None]) -> pa.DataType:
    first = next((v.strip() for v in values if v and v.strip()), None)
    if first is None or is_number(first):
        return pa.float64()
    if _ISO_RE.match(first):
        return pa.string()
    raise InputError(
        f"{p}: time column {name!r} holds {first!r}, neither seconds nor an ISO date-time "
        + hinted("such as 2024-01-31T12:00:00.000; fix it or name the columns with ",
                 Hint("columns"))
    )
