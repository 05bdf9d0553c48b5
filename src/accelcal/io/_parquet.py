"""Parquet tables, read by row groups: `pyarrow.parquet.ParquetFile.iter_batches` decodes
one row group's columns at a time, so memory is bounded by a row group and a chunk, never
the whole file."""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from functools import partial
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from .._errors import AccelcalWarning, InputError, Notice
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
        # pre_buffer reads whole column chunks ahead; a read buffer streams their pages;
        # pages that carry a CRC are checked against it (damage inside a value is found)
        return pq.ParquetFile(p, pre_buffer=False, buffer_size=_READ_BUFFER,
                              page_checksum_verification=True)
    except (pa.ArrowException, OSError) as exc:
        msg = str(exc).splitlines()[0]
        raise InputError(f"{p}: not a readable Parquet file ({msg}); re-export it") from None


def _parquet_batches(p: Path, cols: Columns, size: int) -> Iterator[pa.Table]:
    """Role-named tables of at most `size` rows, one row group's columns decoded at a time
    (no read-ahead threads: they would hold several row groups at once).

    A damaged page (a header that does not parse, compressed data that does not
    decompress, a checksum that fails) loses the rows from the damage to the end of its row
    group: the rows before it are kept (the group read again in small batches, up to the
    damaged page) and, when the table has a time column to place them by, the later row
    groups too, as the device readers skip damaged blocks. At the end of the pass one
    warning says how many rows were lost; a table with nothing readable is an
    `InputError`."""
    pf = _parquet_file(p)
    names, roles = list(cols.roles.values()), list(cols.roles)
    damage = _Damage(p, pf.metadata.num_rows, "time" in cols.roles)
    try:
        for group in range(pf.metadata.num_row_groups):
            got = 0  # rows of this group yielded
            try:
                for batch in _group_batches(pf, group, names, size):
                    got += batch.num_rows
                    yield pa.Table.from_batches([batch]).rename_columns(roles)
            except _DAMAGE as exc:
                for batch in _salvage(pf, group, names, got):
                    got += batch.num_rows
                    yield pa.Table.from_batches([batch]).rename_columns(roles)
                if not damage.add(got, pf.metadata.row_group(group).num_rows, exc):
                    break
            else:
                damage.read += got
        damage.report()
    finally:
        pf.close()


class _Damage:
    """The rows of one pass lost to damaged pages, for its warning."""

    def __init__(self, p: Path, total: int, timed: bool) -> None:
        self.p, self.total, self.timed = p, total, timed
        self.read = self.lost = 0  # rows read and lost so far
        self.first: tuple[int, str] | None = None  # the first damaged row, what pyarrow said

    def add(self, got: int, group_rows: int, exc: Exception) -> bool:
        """A damaged row group of which `got` rows were read; whether to read on (only a
        table with a time column places the rows after a gap)."""
        if self.first is None:
            self.first = (self.read + self.lost + got, " ".join(str(exc).split()))
        self.read += got
        self.lost += group_rows - got if self.timed else self.total - self.read - self.lost
        return self.timed

    def report(self) -> None:
        """At the end of a pass: nothing (no damage), a warning, or an `InputError` when no
        row could be read."""
        if self.first is None:
            return
        row, what = self.first
        if self.read == 0:
            raise InputError(f"{self.p}: the Parquet data are damaged and no row can be "
                             f"read ({what}); export the file again from its source")
        after = ("" if self.timed else
                 "; without a time column, the rows after the damage cannot be placed")
        warnings.warn(AccelcalWarning(Notice(
            f"{self.p}: damaged Parquet data from row {row + 1} ({what}): {self.lost} of "
            f"{self.total} rows ({100 * self.lost / max(self.total, 1):.0f}%) are lost, the "
            f"others read{after}", kind="corrupt-data",
            fix="export the file again from its source")), stacklevel=4)


_DAMAGE = (pa.ArrowException, OSError)  # what pyarrow raises on a damaged page
_SALVAGE_ROWS = 256  # batch size when reading a damaged row group up to the damage


def _group_batches(pf: pq.ParquetFile, group: int, names: list[str], size: int
                   ) -> Iterator[pa.RecordBatch]:
    return pf.iter_batches(batch_size=size, row_groups=[group], columns=names,
                           use_threads=False)


def _salvage(pf: pq.ParquetFile, group: int, names: list[str], done: int
             ) -> Iterator[pa.RecordBatch]:
    """The rows of row group `group` after its first `done`, in small batches, up to the
    damaged page (which ends the iteration quietly)."""
    seen = 0
    try:
        for batch in _group_batches(pf, group, names, _SALVAGE_ROWS):
            if seen + batch.num_rows > done:
                yield batch.slice(max(done - seen, 0))
            seen += batch.num_rows
    except _DAMAGE:
        return
