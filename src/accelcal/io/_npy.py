"""NPY arrays, memory-mapped and streamed chunk by chunk.

An (n, 3) array is x, y, z; an (n, 4) array time, x, y, z. The file is mapped read-only
(`numpy.load` with ``mmap_mode='r'``) and each chunk is copied out in the file's own type;
the pages of the rows already copied are then given back (``madvise(MADV_DONTNEED)``: they
stay in the page cache, not in this process), so that reading a week's file leaves the
process's resident memory bounded by a chunk, not grown by the whole mapping.
"""

from __future__ import annotations

import mmap
from collections.abc import Iterator
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from .._errors import InputError
from ._columns import Columns
from ._source import Source, arrow_array, metadata

__all__ = ["open_npy"]

_PAGE = mmap.PAGESIZE


def open_npy(p: Path, columns: Any) -> Source:
    """The `Source` of NPY file `p` (its shape and type checked, nothing read yet)."""
    if columns is not None:
        raise InputError(
            f"{p}: `columns` applies to tables with named columns; an NPY file holds an "
            "(n, 3) x, y, z or (n, 4) time, x, y, z array"
        )
    arr = _load_npy(p)
    names = ["time", "x", "y", "z"] if arr.shape[1] == 4 else ["x", "y", "z"]
    cols = Columns(roles={n: n for n in ("x", "y", "z", "time") if n in names})
    return Source(
        path=p,
        format="npy",
        columns=cols,
        batches=partial(_npy_batches, p, names),
        n_rows=int(arr.shape[0]),
        metadata=metadata(p, "npy", cols),
    )


def _load_npy(p: Path) -> np.memmap:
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
    """Role-named tables of `size` rows, each column a copy in the file's type."""
    arr = _load_npy(p)
    n = arr.shape[0]
    for start in range(0, n, size):
        block = arr[start : start + size]
        table = pa.Table.from_arrays([arrow_array(block[:, i]) for i in range(len(names))],
                                     names=names)
        _release(arr, start, min(start + size, n))
        yield table
    _release(arr, 0, n)


def _release(arr: np.memmap, start: int, stop: int) -> None:
    """Give back the mapped pages of rows ``start:stop`` (copied already): they leave this
    process's resident set and are read again from the page cache if touched."""
    mm = getattr(arr, "_mmap", None)  # numpy.memmap's mapping
    if mm is None or not hasattr(mm, "madvise") or not hasattr(mmap, "MADV_DONTNEED"):
        return
    n, k = arr.shape
    item = arr.dtype.itemsize
    if arr.flags.c_contiguous:
        spans = [(start * k * item, stop * k * item)]
    else:  # Fortran order: one span per column
        spans = [((j * n + start) * item, (j * n + stop) * item) for j in range(k)]
    base = arr.offset % mmap.ALLOCATIONGRANULARITY  # numpy maps from a granule's start
    for a, b in spans:
        a += base
        b += base
        lo = a - a % _PAGE
        if b > lo:
            mm.madvise(mmap.MADV_DONTNEED, lo, b - lo)
