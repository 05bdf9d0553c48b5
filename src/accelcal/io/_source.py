"""An opened table (`Source`): how the table readers iterate a file as role-named pyarrow
tables, whatever its format (text, Parquet, NPY or a data frame)."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from ._columns import Columns

__all__ = ["Source", "arrow_array", "is_number", "metadata", "numpy_of", "where"]


@dataclass(frozen=True)
class Source:
    """An opened table: how to iterate it as role-named pyarrow tables.

    ``batches(size)`` starts a pass from the first row and yields tables whose columns are
    named by role (``x``, ``y``, ``z``, ``time``, ...), of about `size` rows each.
    """

    path: Path
    format: str
    columns: Columns
    batches: Callable[[int], Iterator[pa.Table]]
    units: str = "unknown"
    line_offset: int | None = None  # file lines before data row 1 (text formats)
    n_rows: int | None = None
    rows_estimate: int | None = None  # from the file size, where n_rows is unknown
    fs_hint: float | None = None
    time_divisor: float = 1.0
    metadata: Mapping[str, Any] = field(default_factory=dict)
    # ``sums(size, fs, metadata)``: the still detector's block sums of x, y, z straight from
    # the file (`accelcal.io.cwa.BlockSums`, no times or temperature), where it has them
    sums: Callable[[int, float, Any], Iterator[Any]] | None = None


def metadata(path: Path, fmt: str, cols: Columns) -> dict[str, Any]:
    """A recording's metadata from a table: ``path``, ``format``, the ``columns`` used and,
    with gyroscope columns, their ``gyro_units``."""
    out = {"path": str(path), "format": fmt, "columns": dict(cols.roles)}
    if "gx" in cols.roles:
        out["gyro_units"] = cols.gyro_units
    if "mx" in cols.roles or cols.sensor == "magnetometer":
        out["mag_units"] = cols.mag_units
    if cols.sensor is not None:
        out["sensor"] = cols.sensor
    return out


def where(src: Source, start: int, index: int) -> str:
    """Row `index` of the table that starts at row `start`, for a message ("row 3 (line 4)")."""
    row = start + index + 1
    line = "" if src.line_offset is None else f" (line {row + src.line_offset})"
    return f"row {row}{line}"


def is_number(text: str) -> bool:
    """True when `text` parses as a float."""
    try:
        float(text)
    except ValueError:
        return False
    return True


# pyarrow's own conversions (`pa.array`, `Array.to_numpy`) import pandas to check for its
# types: 30-40 MB and a third of a second in every process that reads a file. Numeric
# columns without nulls go through their buffers instead.


def numpy_of(col: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """A numeric column as a numpy array: a view of a one-chunk column without nulls."""
    chunks = col.chunks if isinstance(col, pa.ChunkedArray) else [col]
    kind = col.type
    if not (pa.types.is_integer(kind) or pa.types.is_floating(kind)) or col.null_count:
        return col.to_numpy()
    dtype = np.dtype(kind.to_pandas_dtype())
    parts = [np.frombuffer(c.buffers()[1], dtype=dtype, count=len(c),
                           offset=c.offset * dtype.itemsize) for c in chunks if len(c)]
    if len(parts) == 1:
        return parts[0]
    return np.concatenate(parts) if parts else np.empty(0, dtype)


def columns_of(block: np.ndarray) -> list[pa.Array]:
    """The columns of a column-major (n, k) array in native byte order as pyarrow arrays,
    all views of one buffer holding `block`, at offsets 0, n, 2n, ... (`axes_of` finds
    them so)."""
    n = block.shape[0]
    buffer = pa.py_buffer(block.ravel(order="F"))  # a view: `block` is column-major
    kind = pa.from_numpy_dtype(block.dtype)
    return [pa.Array.from_buffers(kind, n, [None, buffer], offset=j * n)
            for j in range(block.shape[1])]


def axes_of(columns: list[pa.ChunkedArray], dtype: np.dtype) -> np.ndarray | None:
    """Columns that lie one after another in one buffer (`columns_of`) as one (n, k)
    column-major numpy view of it, without copying; None when they do not."""
    parts = []
    for col in columns:
        chunks = [c for c in col.chunks if len(c)]
        if len(chunks) != 1 or chunks[0].null_count:
            return None
        parts.append(chunks[0])
    if not parts:
        return None
    n, first, at = len(parts[0]), parts[0].buffers()[1], parts[0].offset
    if any(len(c) != n or c.buffers()[1].address != first.address or c.offset != at + j * n
           for j, c in enumerate(parts)):
        return None
    flat = np.frombuffer(first, dtype=dtype, count=n * len(parts), offset=at * dtype.itemsize)
    return flat.reshape(len(parts), n).T


def arrow_array(values: np.ndarray) -> pa.Array:
    """A 1-d numeric numpy array as a pyarrow array sharing its memory (a copy when it is
    not contiguous or not in the machine's byte order)."""
    values = np.ascontiguousarray(values, dtype=values.dtype.newbyteorder("="))  # native
    buffer = pa.py_buffer(values)
    return pa.Array.from_buffers(pa.from_numpy_dtype(values.dtype), len(values), [None, buffer])
