"""NPY arrays, memory-mapped and streamed chunk by chunk.

An (n, 3) array is x, y, z; an (n, 4) array time, x, y, z. The file is mapped read-only
(`numpy.load` with ``mmap_mode='r'``) and each chunk is copied out in the file's own type;
the pages of the rows already copied are then given back (``madvise(MADV_DONTNEED)``: they
stay in the page cache, not in this process), so that reading a week's file leaves the
process's resident memory bounded by a chunk, not grown by the whole mapping.

An (n, 3) array of a type the block kernel reads in place also gives the still detector
its block sums straight from the mapping (`npy_sums`): no copy of the samples, no table.
"""

from __future__ import annotations

import mmap
from collections.abc import Iterator
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from .._blocks import SAMPLE_TYPES, block_stats
from .._errors import InputError
from ._columns import Columns
from ._source import Source, columns_of, metadata

__all__ = ["npy_rows", "npy_sums", "open_npy"]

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
    summed = arr.shape[1] == 3 and arr.dtype.isnative and arr.dtype in SAMPLE_TYPES
    return Source(
        path=p,
        format="npy",
        columns=cols,
        batches=partial(_npy_batches, p, names),
        n_rows=int(arr.shape[0]),
        metadata=metadata(p, "npy", cols),
        sums=partial(npy_sums, p) if summed else None,
    )


def _load_npy(p: Path) -> np.memmap:
    """The file mapped read-only, after its header was checked (`_header`): the mapping
    then cannot fail on a damaged shape or type."""
    _header(p)
    try:
        return np.load(p, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(
            f"{p}: not a readable NPY file ({exc}); re-save it with numpy.save"
        ) from None


_NUMBERS = "iuf"  # dtype kinds of real numbers (timedelta64, bool, complex, ... are not)


def _header(p: Path) -> tuple[tuple[int, ...], np.dtype]:
    """The NPY header's shape and dtype, every way it can be damaged an `InputError`: a
    header that does not parse, a type that is not real numbers, a shape that is not
    (n, 3) or (n, 4), or one that the file's size does not hold."""
    shape, dtype, offset = _parse_header(p)
    if dtype.names or dtype.kind not in _NUMBERS:
        raise InputError(f"{p}: NPY dtype {dtype} is not real numbers; save a float array")
    if any(k < 0 for k in shape):
        raise InputError(f"{p}: the NPY header's shape {shape} has a negative length: the "
                         "file is damaged; save it again with numpy.save")
    if len(shape) != 2 or shape[1] not in (3, 4):
        raise InputError(
            f"{p}: NPY array has shape {shape}; expected (n, 3) x, y, z or (n, 4) time, x, y, z"
        )
    if shape[0] == 0:
        raise InputError(f"{p}: holds zero samples; give a file with data rows")
    need = shape[0] * shape[1] * dtype.itemsize  # Python ints: no overflow
    have = p.stat().st_size - offset
    if need > have:
        raise InputError(f"{p}: the NPY header says {shape[0]} rows ({need} bytes), but the "
                         f"file holds {have} bytes of data: the file is damaged or cut "
                         "short; save it again with numpy.save")
    return shape, dtype


def _parse_header(p: Path) -> tuple[tuple[int, ...], np.dtype, int]:
    """(shape, dtype, offset of the data) as numpy's own header reader gives them."""
    from numpy.lib import format as npf

    try:
        with p.open("rb") as f:
            version = npf.read_magic(f)
            read = npf.read_array_header_1_0 if version == (1, 0) else \
                npf.read_array_header_2_0
            shape, _, dtype = read(f)
            offset = f.tell()
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror or exc}") from None
    except Exception as exc:  # numpy parses the header as Python literals: any error
        what = " ".join(str(exc).split())[:80] or type(exc).__name__
        raise InputError(f"{p}: the NPY header does not parse ({type(exc).__name__}: "
                         f"{what}); the file is damaged: save it again with numpy.save"
                         ) from None
    if not (isinstance(shape, tuple) and all(isinstance(k, int) for k in shape)):
        raise InputError(f"{p}: the NPY header's shape {shape!r:.40} is not whole numbers; "
                         "the file is damaged: save it again with numpy.save")
    return shape, dtype, offset


def _npy_batches(p: Path, names: list[str], size: int) -> Iterator[pa.Table]:
    """Role-named tables of `size` rows in the file's type: one column-major copy of the
    rows, its columns one after another in one buffer (which `to_recording` then takes as
    the samples without copying them again)."""
    arr = _load_npy(p)
    n = arr.shape[0]
    for start in range(0, n, size):
        block = np.asfortranarray(arr[start : start + size],
                                  dtype=arr.dtype.newbyteorder("="))  # native order
        table = pa.Table.from_arrays(columns_of(block), names=names)
        _release(arr, start, min(start + size, n))
        yield table
    _release(arr, 0, n)


_SUM_ROWS = 1 << 20  # rows summed per batch (whole blocks), 12 MB of float32 samples


def npy_sums(p: Path, size: int, fs: float, meta: Any) -> Iterator[Any]:
    """The still detector's block sums of the file's x, y, z (an (n, 3) array of a type in
    `SAMPLE_TYPES`), batch after batch of whole blocks, as `accelcal.io.cwa.BlockSums`
    without times or temperature: the block kernel reads the mapping in place, the rows in
    the file's order and type (native), as the chunks of `_npy_batches` give it them (to the
    bit), and each batch's pages are given back once summed. The sums of a block holding a
    non-finite sample are NaN: the caller checks them (`accelcal.io.tables`)."""
    from .cwa import BlockSums

    arr = _load_npy(p)
    n = arr.shape[0]
    batch = max(1, _SUM_ROWS // size) * size
    rows = -(-min(batch, n) // size)
    cols = [np.empty((rows, 3)) for _ in range(4)]
    for start in range(0, n, batch):
        stop = min(start + batch, n)
        nb = -(-(stop - start) // size)
        out = [c[:nb] for c in cols]
        block_stats(arr[start:stop], size, *out)
        _release(arr, start, stop)
        yield BlockSums(meta, start // size, nb, stop - start, *out, None, None, None, fs)
    _release(arr, 0, n)


def npy_rows(p: Path, names: list[str], start: int, stop: int) -> pa.Table:
    """Rows ``start:stop`` as the table `_npy_batches` makes of them (for a message)."""
    arr = _load_npy(p)
    block = np.asfortranarray(arr[start:stop], dtype=arr.dtype.newbyteorder("="))
    return pa.Table.from_arrays(columns_of(block), names=names)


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
