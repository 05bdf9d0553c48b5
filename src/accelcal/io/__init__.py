"""Reading and writing recordings: one front door (`read`, `scan`), then the readers.

`read` and `scan` pick the reader from the file: PX4 ULog logs (``.ulg`` or their magic)
go to `accelcal.io.ulog`, ROS 1 and ROS 2 bags (``.bag``, a bag folder, ``.db3``, ``.mcap``)
to `accelcal.io.rosbag`, device files (the suffixes of the format registry
`accelcal.io.devices.FORMATS`: ``.cwa``, ``.bin``, ``.gt3x``, ``.agdc``) to
`accelcal.io.devices`; everything else (CSV/TSV/text, Parquet, NPY, imu_tk's ASCII
``.mat``) to `accelcal.io.tables`, which sniffs the content.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .._clock import with_zone, zone_keyword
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
    kind = _kind(path, topic, instance)
    if kind in ("ulog", "ros bag"):
        reader = _log_reader(path, kind, (columns, fs, units), whole=True)
        return with_zone(reader(path, **_selection(kind, topic, instance)), zone)
    if kind == "device":
        rec = devices.read_device(path, **_device_kwargs(path, columns, fs, units, chunk_size))
        return with_zone(rec, zone)
    return with_zone(read_table(path, columns=columns, fs=fs, units=units,
                                chunk_size=chunk_size), zone)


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
    (`accelcal.io.ulog.read_ulog_mag`: ``sensor_mag``, ``vehicle_magnetometer``). `topic`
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
    from dataclasses import replace

    kind = _kind(path, topic, instance)
    if kind == "ulog":
        _log_kwargs(path, columns, fs, None)
        from .ulog import read_ulog_mag

        return read_ulog_mag(path, topic=topic, instance=instance)
    if kind in ("ros bag", "device"):
        raise InputError(f"{path}: accelcal reads a magnetometer from tables (mx, my, mz "
                         "columns) and PX4 logs; export its samples to a table")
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
    kind = _kind(path, topic, instance)
    if kind in ("ulog", "ros bag"):
        reader = _log_reader(path, kind, (columns, fs, units), whole=False)
        stream = reader(path, **_selection(kind, topic, instance), chunk_size=chunk_size)
    elif kind == "device":
        stream = devices.scan_device(path, **_device_kwargs(path, columns, fs, units,
                                                             chunk_size))
    else:
        size = 250_000 if chunk_size is None else chunk_size
        stream = scan_table(path, columns=columns, fs=fs, units=units, chunk_size=size)
    return with_zone(stream, zone)


def _kind(path: str | Path, topic: str | None, instance: int | None) -> str:
    """Which reader `path` goes to; `topic` and `instance` only where they mean something."""
    from .fileinfo import input_kind

    kind = input_kind(path)
    if topic is not None and kind not in ("ulog", "ros bag"):
        raise InputError(f"{path}: topic=... applies to ROS bags and ULog logs, and this "
                         "file is neither: leave it out")
    if instance is not None and kind != "ulog":
        raise InputError(f"{path}: instance=... applies to ULog logs (one of several "
                         "sensors), and this file is not one: leave it out")
    return kind


def _selection(kind: str, topic: str | None, instance: int | None) -> dict[str, Any]:
    """The keywords that pick a log's sensor: a topic, and for ULog an instance."""
    return {"topic": topic, "instance": instance} if kind == "ulog" else {"topic": topic}


def _log_reader(path: str | Path, kind: str, given: tuple[Any, Any, Any], *,
                whole: bool) -> Any:
    """The whole-file or chunked reader of a robot log, after refusing table options."""
    _log_kwargs(path, *given)
    if kind == "ulog":
        from . import ulog

        return ulog.read_ulog if whole else ulog.scan_ulog
    from . import rosbag

    return rosbag.read_rosbag if whole else rosbag.scan_rosbag


def _log_kwargs(path: str | Path, columns: Columns, fs: float | None,
                units: str | None) -> None:
    """Robot logs carry their own layout, times and units: refuse options that say else."""
    if columns is not None:
        raise InputError(f"{path}: columns=... applies to tables; a log names its topics "
                         "(topic=...)")
    if fs is not None:
        raise InputError(f"{path}: the log's timestamps give the sample rate; leave fs=... "
                         "out")
    if units not in (None, "m/s^2"):
        raise InputError(f"{path}: a log's accelerations are in m/s^2 by definition; give "
                         "no raw units for it")


def _device_kwargs(
    path: str | Path, columns: Columns, fs: float | None, units: str | None, chunk: int | None
) -> dict[str, Any]:
    if columns is not None:
        raise InputError(f"{path}: columns=... applies to tables (CSV, Parquet), not to "
                         "device files; leave it out")
    given = {"fs": fs, "units": units, "chunk_size": chunk}
    return {k: v for k, v in given.items() if v is not None}
