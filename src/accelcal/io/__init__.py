"""Reading and writing recordings: one front door (`read`, `scan`), then the readers.

`read` and `scan` pick the reader from the file: device files (the suffixes of the format
registry `accelcal.io.devices.FORMATS`: ``.cwa``, ``.bin``, ``.gt3x``, ``.agdc``) go to
`accelcal.io.devices`; everything else (CSV/TSV/text, Parquet,
NPY, imu_tk's ASCII ``.mat``) to `accelcal.io.tables`, which sniffs the content.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .._errors import InputError
from ..recording import Recording, RecordingStream
from . import devices
from .devices import DEVICE_SUFFIXES
from .tables import POSE_NAMES, read_table, scan_table
from .writers import TableWriter, output_format, write_table

__all__ = [
    "DEVICE_SUFFIXES",
    "POSE_NAMES",
    "TableWriter",
    "output_format",
    "read",
    "read_table",
    "scan",
    "scan_table",
    "write_table",
]

Columns = Sequence[str] | Mapping[str, str | None] | str | None


def read(
    path: str | Path,
    *,
    columns: Columns = None,
    fs: float | None = None,
    units: str | None = None,
    chunk_size: int | None = None,
) -> Recording:
    """Read any supported file into one `Recording`.

    Parameters are those of `accelcal.io.tables.read_table`; `columns` applies to tables
    only. Device files are read by `accelcal.io.devices.read_device`.

    Returns
    -------
    Recording
        ``acc`` (n, 3) in raw units (the file's type for float32, int16 and int32 tables,
        else float64), with time (s), temperature (degC) and pose when the file has them.
    """
    if _is_device(path):
        return devices.read_device(path, **_device_kwargs(path, columns, fs, units, chunk_size))
    return read_table(path, columns=columns, fs=fs, units=units, chunk_size=chunk_size)


def scan(
    path: str | Path,
    *,
    columns: Columns = None,
    fs: float | None = None,
    units: str | None = None,
    chunk_size: int | None = None,
) -> RecordingStream:
    """Open any supported file for reading in chunks (bounded memory).

    Parameters are those of `accelcal.io.tables.scan_table`; `chunk_size` defaults to
    250 000 samples (bounded memory at any file length). Device files go to
    `accelcal.io.devices.scan_device`.
    """
    if _is_device(path):
        return devices.scan_device(path, **_device_kwargs(path, columns, fs, units, chunk_size))
    size = 250_000 if chunk_size is None else chunk_size
    return scan_table(path, columns=columns, fs=fs, units=units, chunk_size=size)


def _is_device(path: str | Path) -> bool:
    return Path(path).suffix.lower() in DEVICE_SUFFIXES


def _device_kwargs(
    path: str | Path, columns: Columns, fs: float | None, units: str | None, chunk: int | None
) -> dict[str, Any]:
    if columns is not None:
        raise InputError(f"{path}: columns=... applies to tables (CSV, Parquet), not to "
                         "device files; leave it out")
    given = {"fs": fs, "units": units, "chunk_size": chunk}
    return {k: v for k, v in given.items() if v is not None}
