"""Reading and writing recordings: one front door (`read`, `scan`), then the readers.

`read` and `scan` pick the reader from the file through the registry of input formats
(`accelcal.io._formats.INPUT_FORMATS`, one record per format): PX4 ULog logs (``.ulg`` or
their magic) go to `accelcal.io.ulog`, ROS 1 and ROS 2 bags (``.bag``, a bag folder,
``.db3``, ``.mcap``) to `accelcal.io.rosbag`, device files (the suffixes of the device format
registry `accelcal.io.devices.FORMATS`: ``.cwa``, ``.bin``, ``.gt3x``, ``.agdc``) to
`accelcal.io.devices`; everything else (CSV/TSV/text, Parquet, NPY, imu_tk's ASCII
``.mat``) to `accelcal.io.tables`, which tells them by their content.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from .._clock import with_zone, zone_keyword
from .._errors import InputError
from .._units import POSE_NAMES
from ..recording import Recording, RecordingStream
from ._formats import entry, input_format
from .devices import DEVICE_SUFFIXES

# the tables' reader and the writers load pyarrow (a tenth of a second): on first use
_LAZY = {"read_table": "tables", "scan_table": "tables", "TableWriter": "writers",
         "output_format": "writers", "write_table": "writers"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


__all__ = [
    "DEVICE_SUFFIXES",
    "POSE_NAMES",
    "TableWriter",
    "output_format",
    "read",
    "read_mag",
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
    topic: str | None = None,
    instance: int | None = None,
    timezone: str | None = None,
) -> Recording:
    """Read any supported file into one `Recording`.

    Parameters are those of `accelcal.io.tables.read_table`; `columns` applies to tables
    only, `topic` to ROS bags and ULog logs (`accelcal.io.rosbag`, `accelcal.io.ulog`: the
    topic or message name) and `instance` to ULog's multi-instance sensors. Device files are
    read by `accelcal.io.devices.read_device`. `timezone` (an IANA name such as
    ``"Europe/London"`` or ``"+01:00"``) is the zone of the file's clock, over the zone the
    file states: for a device's local clock the zone it kept, for epoch seconds the zone to
    show them in (``metadata["zone"]``; the times themselves are not changed).

    Returns
    -------
    Recording
        ``acc`` (n, 3) in raw units (the file's type for float32, int16 and int32 tables,
        else float64), with time (s), temperature (degC), pose and gyro when the file has
        them.
    """
    zone = zone_keyword(timezone)
    fmt = input_format(path)
    kw = fmt.keywords(path, {"topic": topic, "instance": instance, "columns": columns,
                             "fs": fs, "units": units})
    if "chunk_size" in fmt.takes and chunk_size is not None:
        kw["chunk_size"] = chunk_size
    return with_zone(fmt.reader(whole=True)(path, **kw), zone)


def read_mag(
    path: str | Path,
    *,
    columns: Columns = None,
    fs: float | None = None,
    topic: str | None = None,
    instance: int | None = None,
) -> Recording:
    """Read the magnetometer of any supported file as a recording of its own.

    A table's mx, my, mz columns (mag_x, magnetometer_x, ``m_x (uT)``, magnetic_field_x,
    ...; or a file of the magnetometer alone), a PX4 ULog's magnetometer
    (`accelcal.io.ulog.read_ulog_mag`: ``sensor_mag``, ``vehicle_magnetometer``), a ROS
    bag's ``sensor_msgs/msg/MagneticField`` topic (`accelcal.io.rosbag.read_rosbag_mag`,
    tesla read as uT). `topic`
    and `instance` choose in a log; `columns` and `fs` are those of `read`.

    Returns
    -------
    Recording
        ``acc`` (n, 3) the field in the magnetometer's raw units, its ``time`` (s, on the
        file's clock; None for a table without times: sample `i` is the file's row `i`),
        ``metadata["sensor"] == "magnetometer"`` and ``metadata["mag_units"]`` ("uT", "G",
        ... or "unknown").

    Raises
    ------
    InputError
        When the file holds no magnetometer.
    """
    fmt = input_format(path)
    if fmt.mag is None:
        raise InputError(f"{path}: accelcal reads a magnetometer from tables (mx, my, mz "
                         "columns), PX4 logs and ROS bags; export its samples to a table")
    kw = fmt.keywords(path, {"topic": topic, "instance": instance, "columns": columns,
                             "fs": fs})
    return entry(fmt.mag)(path, **kw)  # type: ignore[no-any-return]


def _read_table_mag(path: str | Path, *, columns: Columns = None,
                   fs: float | None = None) -> Recording:
    """The magnetometer of a table (`read_mag`'s reader of tables): its mx, my, mz columns,
    or the whole table when it holds the magnetometer alone."""
    from dataclasses import replace

    from .tables import read_table

    rec = read_table(path, columns=columns, fs=fs)
    meta = dict(rec.metadata or {})
    if meta.get("sensor") == "magnetometer":
        return rec
    if rec.mag is None:
        raise InputError(f"{path}: no magnetometer columns (mx, my, mz, mag_x, magnetometer_x, "
                         "m_x (uT), magnetic_field_x, ...)")
    meta["sensor"] = "magnetometer"
    return replace(rec, acc=rec.mag, mag=None, gyro=None, temperature=None, pose=None,
                   units="unknown", metadata=meta)


def scan(
    path: str | Path,
    *,
    columns: Columns = None,
    fs: float | None = None,
    units: str | None = None,
    chunk_size: int | None = None,
    topic: str | None = None,
    instance: int | None = None,
    timezone: str | None = None,
) -> RecordingStream:
    """Open any supported file for reading in chunks (bounded memory).

    Parameters are those of `read`; `chunk_size` defaults to 250 000 samples (bounded
    memory at any file length). Device files go to `accelcal.io.devices.scan_device`, ROS
    bags to `accelcal.io.rosbag.scan_rosbag`, ULog logs to `accelcal.io.ulog.scan_ulog`.
    """
    zone = zone_keyword(timezone)
    fmt = input_format(path)
    kw = fmt.keywords(path, {"topic": topic, "instance": instance, "columns": columns,
                             "fs": fs, "units": units})
    size = fmt.chunk if chunk_size is None else chunk_size
    if size is not None:
        kw["chunk_size"] = size
    return with_zone(fmt.reader(whole=False)(path, **kw), zone)
