"""Parquet tables, read by row groups: `pyarrow.parquet.ParquetFile.iter_batches` decodes
one row group's columns at a time, so memory is bounded by a row group and a chunk, never
the whole file."""

from __future__ import annotations

from collections.abc import Iterator
from functools import partial
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from .._errors import InputError
from ._columns import Columns, resolve_columns
from ._source import Source, metadata

__all__ = ["open_parquet"]

_READ_BUFFER = 1 << 20  # bytes read from the file at a time


def open_parquet(p: Path, columns: Any) -> Source:
    """The `Source` of Parquet file `p`: its columns found by name as for text tables."""
    pf = _parquet_file(p)
    try:
        cols = resolve_columns(p, list(pf.schema_arrow.names), columns, headerless=False)
        n = pf.metadata.num_rows
    finally:
        pf.close()
    if n == 0:
        raise InputError(f"{p}: holds zero samples; give a file with data rows")
    return Source(
        path=p,
        format="parquet",
        columns=cols,
        batches=partial(_parquet_batches, p, cols),
        n_rows=n,
        metadata=metadata(p, "parquet", cols),
    )


def _parquet_file(p: Path) -> pq.ParquetFile:
    try:
        # pre_buffer reads whole column chunks ahead; a read buffer streams their pages
        return pq.ParquetFile(p, pre_buffer=False, buffer_size=_READ_BUFFER)
    except (pa.ArrowException, OSError) as exc:
        msg = str(exc).splitlines()[0]
        raise InputError(f"{p}: not a readable Parquet file ({msg}); re-export it") from None


def _parquet_batches(p: Path, cols: Columns, size: int) -> Iterator[pa.Table]:
    """Role-named tables of at most `size` rows, one row group's columns decoded at a time
    (no read-ahead threads: they would hold several row groups at once)."""
    pf = _parquet_file(p)
    try:
        for batch in pf.iter_batches(batch_size=size, columns=list(cols.roles.values()),
                                     use_threads=False):
            yield pa.Table.from_batches([batch]).rename_columns(list(cols.roles))
    finally:
        pf.close()
