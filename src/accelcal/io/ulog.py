"""PX4 ULog flight logs (``.ulg``): the IMU messages as a `Recording` (with pyulog).

Messages read
-------------
``sensor_accel`` / ``sensor_gyro``
    One instance per physical IMU (``multi_id``: 0, 1, 2 ...), **before** PX4's calibration
    (offsets and scales not applied), with the sensor temperature: what a calibration should
    be fitted on. ``x``, ``y``, ``z`` in m/s^2 and rad/s. The accelerometer and the gyroscope
    of one instance are stamped separately: the gyroscope is interpolated linearly onto the
    accelerometer's times (NaN where it has no samples on both sides).
``sensor_combined``
    The vehicle's IMU at its full rate (``accelerometer_m_s2[0..2]``, ``gyro_rad[0..2]``),
    **after** PX4's calibration. Reading it for a calibration gives a correction on top of
    PX4's own, so a warning (kind ``"already-calibrated"``) says so.
``sensor_mag`` / ``vehicle_magnetometer``
    The magnetometer, read by `read_ulog_mag` as a recording of its own (the field in
    gauss in ``acc``, ``metadata["sensor"] == "magnetometer"``, its own times):
    ``sensor_mag`` per instance before PX4's calibration, ``vehicle_magnetometer`` after
    it (a warning says so), and in older logs ``sensor_combined``'s ``magnetometer_ga``
    (after PX4's calibration; a held value repeated between magnetometer samples is read
    once). Listed by `info_ulog`; never read as acceleration.

The default
-----------
A drone engineer calibrating wants the raw sensor: the default is ``sensor_accel`` instance 0
(the primary IMU) when the log holds it at a usable rate (at least `MIN_RAW_RATE_HZ` and
`MIN_RAW_SAMPLES` samples). PX4's default logging profile keeps ``sensor_accel`` at about
1 Hz only, too slow for still periods; then ``sensor_combined`` is read, with the warning. To
log the raw sensors at full rate, set ``SDLOG_PROFILE``'s "thermal calibration" or "sensor
comparison" bit before the session. ``topic=`` (the message name) and ``instance=`` choose
explicitly.

Time and rate
-------------
``time`` is in seconds since the autopilot booted (ULog stamps are microseconds since boot),
from ``timestamp_sample`` where the message has it (the moment of sampling), else
``timestamp`` (``sensor_combined``: plus ``accelerometer_timestamp_relative``). ``fs`` is one
over the median spacing of those times.

Memory
------
pyulog parses a whole file at once; only the sensor messages are kept (a filter), so memory
is that of their samples (an hour at 1 kHz: about 200 MB). `scan_ulog` loads once and cuts the
arrays into chunks; this is acceptable for flight logs (tens of minutes), unlike ROS bags,
which are streamed.

Damage
------
A log cut short (a crash, a full SD card) ends inside a message: everything up to it is read
and a warning gives the bytes that could not be. Messages pyulog finds corrupt are skipped
with a warning. A file that is not a ULog, or that holds no IMU samples, is an `InputError`.
"""

from __future__ import annotations

import contextlib
import io
import mmap
import struct
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import AccelcalWarning, InputError, Notice
from .._hints import Hint, hinted, message_of
from ..recording import Recording, RecordingStream
from ._robotics import (
    align,
    array_chunks,
    check_chunk_size,
    choices,
    library_version,
    need,
    rate_of,
    required_rate,
)
from .files import check_input_file

__all__ = [
    "IMU_MESSAGES",
    "MAG_MESSAGES",
    "MIN_RAW_RATE_HZ",
    "MIN_RAW_SAMPLES",
    "SENSOR_MESSAGES",
    "info_ulog",
    "read_ulog",
    "read_ulog_mag",
    "scan_ulog",
]

#: The ULog messages read as acceleration.
IMU_MESSAGES: tuple[str, ...] = ("sensor_accel", "sensor_combined")
#: Every sensor message the reader loads (the others of a log are not parsed).
SENSOR_MESSAGES: tuple[str, ...] = ("sensor_accel", "sensor_gyro", "sensor_combined", "sensor_mag",
                                    "vehicle_magnetometer")
#: The ULog messages read as the magnetometer, in the order the default prefers them.
MAG_MESSAGES: tuple[str, ...] = ("sensor_mag", "vehicle_magnetometer", "sensor_combined")
#: ``sensor_accel`` is the default only when logged at least this fast and this long.
MIN_RAW_RATE_HZ = 20.0
MIN_RAW_SAMPLES = 200

_KIND = {
    "sensor_accel": ("accelerometer", "m/s^2", False),
    "sensor_gyro": ("gyroscope", "rad/s", False),
    "sensor_combined": ("accelerometer+gyroscope", "m/s^2, rad/s", True),
    "sensor_mag": ("magnetometer", "gauss", False),
    "vehicle_magnetometer": ("magnetometer", "gauss", True),
}
_RELATIVE_INVALID = 2**31 - 1  # PX4's RELATIVE_TIMESTAMP_INVALID
_COMBINED_FIX = hinted(
    "log the raw sensors at full rate (SDLOG_PROFILE's 'thermal calibration' or 'sensor "
    "comparison' bit) and read ", Hint("topic", "sensor_accel"))


@dataclass
class _Log:
    """A parsed log: its sensor data sets by (message, instance) and what was damaged."""

    path: Path
    ulog: Any
    data: dict[tuple[str, int], dict[str, np.ndarray]] = field(default_factory=dict)
    damage: str | None = None


# --------------------------------------------------------------------------------------
# public API


def read_ulog(
    path: str | Path, *, topic: str | None = None, instance: int | None = None
) -> Recording:
    """Read the IMU of a PX4 ULog file into one `Recording`.

    Parameters
    ----------
    path : str or Path
        The ``.ulg`` file.
    topic : {"sensor_accel", "sensor_combined"}, optional
        The message to read; default: raw ``sensor_accel`` when logged at a usable rate, else
        ``sensor_combined`` (see the module notes).
    instance : int, optional
        The sensor instance (``multi_id``) of multi-sensor vehicles; default 0.

    Returns
    -------
    Recording
        ``acc`` (n, 3) float64 in m/s^2, ``gyro`` (n, 3) float64 in rad/s (or None),
        ``time`` (n,) s since boot, ``temperature`` (n,) degC (``sensor_accel`` only).

    Raises
    ------
    InputError
        Not a ULog, no such message or instance, or no IMU samples.
    """
    stream = scan_ulog(path, topic=topic, instance=instance, chunk_size=2**62)
    return next(iter(stream))


def scan_ulog(
    path: str | Path,
    *,
    topic: str | None = None,
    instance: int | None = None,
    chunk_size: int | None = None,
) -> RecordingStream:
    """Open the IMU of a PX4 ULog file as a `RecordingStream` of chunks.

    Parameters are those of `read_ulog`, and `chunk_size` (samples per chunk, default
    250 000). The log is parsed once, here (pyulog reads whole files); the chunks are views
    of the arrays.
    """
    size = check_chunk_size(chunk_size)
    log = _load(path)
    try:
        name, inst, _ = _choose(log, topic, instance)
    except InputError as exc:
        if log.damage is None:
            raise
        raise InputError(message_of(exc) + f"; {log.damage}") from None
    _warn_damage(log)
    if name == "sensor_combined":
        warnings.warn(
            Notice(
                f"{log.path}: reading 'sensor_combined', which PX4 has already calibrated "
                "(offsets and scales applied): a calibration fitted on it is a correction on "
                "top of PX4's own, not the sensor's",
                kind="already-calibrated",
                fix=_COMBINED_FIX,
            ),
            AccelcalWarning,
            stacklevel=2,
        )
    arrays = _arrays(log, name, inst)
    where = f"{log.path}: {name} instance {inst}"
    fs = required_rate(arrays["time"], where)
    meta = _metadata(log, name, inst, fs)
    n = int(arrays["acc"].shape[0])

    def open_chunks() -> Iterator[Recording]:
        return array_chunks(arrays, size, fs, meta)

    return RecordingStream(open_chunks, fs=fs, units="m/s^2", metadata=meta, n_samples=n)


def info_ulog(path: str | Path) -> dict[str, Any]:
    """What a ULog file holds for accelcal, as a JSON-ready dict.

    Keys: ``path``, ``format``, ``reader``, ``system`` (``sys_name``, ``ver_hw``, ...),
    ``start`` and ``span_s`` (the first sample time, s since boot, and the time span of the
    samples `read_ulog` reads by default, its ``default`` message and instance; None when
    there is nothing to read), ``log_start`` and ``log_span_s`` (the whole log: its
    header's time to its last message, s), ``messages`` (one entry per sensor message and
    instance: ``name``, ``instance``, ``kind``, ``samples``, ``rate_hz``, ``span_s``,
    ``units``, ``calibrated``), ``dropouts`` (count and total ms the logger lost),
    ``damage`` (text or None) and ``default`` (the message and instance `read_ulog` reads
    when given none, and why; None when there is nothing to read).

    Every message is parsed (the log's last one may be any), so this takes about the
    file's size of memory while it runs.
    """
    log = _load(path, every_message=True)
    u = log.ulog
    rows = [_info_row(name, inst, d) for (name, inst), d in sorted(log.data.items())]
    try:
        name, inst, why = _choose(log, None, None)
        default: dict[str, Any] | None = {"topic": name, "instance": inst, "why": why}
    except InputError as exc:
        default = {"topic": None, "instance": None, "why": message_of(exc)}
    system = {k: u.msg_info_dict[k] for k in ("sys_name", "ver_hw", "ver_sw") if
              k in u.msg_info_dict}
    start, span = None, None
    if default["topic"] is not None:
        t = _times(log.data[(default["topic"], default["instance"])])
        start, span = float(t.min()), float(t.max() - t.min())
    return {
        "path": str(log.path),
        "format": "PX4 ULog",
        "reader": library_version("pyulog"),
        "system": {k: str(v) for k, v in system.items()},
        "start": start,
        "span_s": span,
        "log_start": int(u.start_timestamp) / 1e6,
        "log_span_s": (int(u.last_timestamp) - int(u.start_timestamp)) / 1e6,
        "messages": rows,
        "dropouts": _dropouts(u),
        "damage": log.damage,
        "default": default,
    }


def read_ulog_mag(
    path: str | Path, *, topic: str | None = None, instance: int | None = None
) -> Recording:
    """Read the magnetometer of a PX4 ULog file as a recording of its own.

    Parameters
    ----------
    path : str or Path
        The ``.ulg`` file.
    topic : {"sensor_mag", "vehicle_magnetometer", "sensor_combined"}, optional
        The message; default: ``sensor_mag`` (before PX4's calibration) when it holds at
        least `MIN_RAW_SAMPLES` samples, else ``vehicle_magnetometer``, else the
        ``magnetometer_ga`` of ``sensor_combined`` (older logs); the last two are after
        PX4's calibration, and a warning says so.
    instance : int, optional
        The sensor instance (default 0, or the only one).

    Returns
    -------
    Recording
        ``acc`` (n, 3) the field in gauss, ``time`` (n,) s since boot, ``metadata`` with
        ``sensor`` "magnetometer", ``mag_units`` "G", ``topic``, ``instance`` and
        ``already_calibrated``.

    Raises
    ------
    InputError
        Not a ULog, or no magnetometer samples in it.
    """
    log = _load(path)
    name, inst = _choose_mag(log, topic, instance)
    _warn_damage(log)
    time, field = _mag_arrays(log.data[(name, inst)], name)
    calibrated = name != "sensor_mag"
    if calibrated:
        warnings.warn(Notice(
            f"{log.path}: reading the magnetometer from {name!r}, which PX4 has already "
            "calibrated: a calibration fitted on it is a correction on top of PX4's own",
            kind="already-calibrated",
            fix="log sensor_mag at full rate (SDLOG_PROFILE's 'sensor comparison' bit)"),
            AccelcalWarning, stacklevel=2)
    fs = required_rate(time, f"{log.path}: {name} instance {inst} (magnetometer)")
    meta = {"path": str(log.path), "format": "PX4 ULog", "reader": library_version("pyulog"),
            "topic": name, "instance": inst, "sensor": "magnetometer", "mag_units": "G",
            "already_calibrated": calibrated, "time_reference": "s since boot",
            "sample_rate": fs, "damage": log.damage}
    return Recording(acc=field, fs=fs, units="unknown", time=time, metadata=meta)


def _has_mag_ga(d: dict[str, np.ndarray]) -> bool:
    return "magnetometer_ga[0]" in d and bool(np.any(d["magnetometer_ga[0]"] != 0))


def _choose_mag(log: _Log, topic: str | None, instance: int | None) -> tuple[str, int]:
    """The magnetometer message and instance to read, or an `InputError`."""
    have = {n: sorted(i for m, i in log.data if m == n) for n in MAG_MESSAGES}
    combined = log.data.get(("sensor_combined", 0))
    have["sensor_combined"] = [0] if combined is not None and _has_mag_ga(combined) else []
    if topic is not None and topic not in MAG_MESSAGES:
        raise InputError(f"{log.path}: the magnetometer is read from "
                         f"{choices(list(MAG_MESSAGES))}, not {topic!r}")
    order = [topic] if topic is not None else list(MAG_MESSAGES)
    for name in order:
        insts = have[name]
        if not insts:
            continue
        inst = (instance if instance in insts else 0 if 0 in insts else insts[0])
        n = len(log.data[(name, inst)]["timestamp"])
        if topic is None and name == "sensor_mag" and n < MIN_RAW_SAMPLES and (
                have["vehicle_magnetometer"] or have["sensor_combined"]):
            continue  # logged at a few Hz only: the calibrated message has the samples
        return name, inst
    raise InputError(f"{log.path}: no magnetometer samples in the log "
                     f"({topic!r} is absent)" if topic else
                     f"{log.path}: no magnetometer samples in the log (none of "
                     f"{choices(list(MAG_MESSAGES))})")


def _mag_arrays(d: dict[str, np.ndarray], name: str) -> tuple[np.ndarray, np.ndarray]:
    """(time s, field G) of a magnetometer message, in time order, each sample once."""
    if name == "sensor_combined":
        stamp = d["timestamp"].astype(np.int64)
        rel = d.get("magnetometer_timestamp_relative")
        if rel is not None:
            rel = rel.astype(np.int64)
            stamp = np.where(rel != _RELATIVE_INVALID, stamp + rel, stamp)
        time = stamp / 1e6
        field = _xyz(d, tuple(f"magnetometer_ga[{i}]" for i in range(3)))
    else:
        time = _times(d)
        cols = ("x", "y", "z") if name == "sensor_mag" else tuple(
            f"magnetometer_ga[{i}]" for i in range(3))
        field = _xyz(d, cols)
    order = np.argsort(time, kind="stable")
    time, field = time[order], field[order]
    new = np.concatenate([[True], (np.diff(time) > 0) & np.any(np.diff(field, axis=0) != 0,
                                                              axis=1)])
    return time[new], field[new]


# --------------------------------------------------------------------------------------
# loading


def _load(path: str | Path, *, every_message: bool = False) -> _Log:
    """The log's sensor data sets (`every_message`: parse the other messages too, for the
    log's true last time; their data are not kept)."""
    p = check_input_file(path)
    pyulog = need("pyulog", "reading PX4 ULog files")
    said = io.StringIO()  # pyulog prints what it finds corrupt: kept out of our output
    try:
        with p.open("rb") as f, contextlib.redirect_stdout(said):
            # (a file object: pyulog leaves its own handle open when the header is bad)
            u = pyulog.ULog(f, message_name_filter_list=None if every_message
                            else list(SENSOR_MESSAGES))
    except Exception as exc:  # pyulog raises ULogException, struct.error, IndexError ...
        raise InputError(
            f"{p}: not a readable PX4 ULog file ({str(exc) or type(exc).__name__}); give a "
            ".ulg log as the autopilot wrote it"
        ) from None
    log = _Log(p, u)
    for d in u.data_list:
        if d.name in SENSOR_MESSAGES and len(d.data.get("timestamp", ())):
            log.data[(d.name, int(d.multi_id))] = d.data
    log.damage = _damage(p, u, "corrupt" in said.getvalue())
    return log


def _damage(p: Path, u: Any, corrupt: bool) -> str | None:
    """A sentence about the damage (corrupt messages skipped, a cut end), or None."""
    if u.file_corruption or corrupt:
        return "pyulog found corrupt messages and skipped them; their samples are missing"
    total = p.stat().st_size
    good = _complete_bytes(p)
    if good >= total:
        return None
    return (f"the log is cut inside a message: the last {total - good} bytes of {total} could "
            "not be read (whatever the logger wrote after them is lost)")


def _complete_bytes(p: Path) -> int:
    """Bytes of `p` that are whole ULog messages (16-byte header, then size-prefixed
    messages): the file's size unless it ends inside a message."""
    unpack = struct.Struct("<H").unpack_from
    with p.open("rb") as f:
        size = p.stat().st_size
        if size < 16:
            return 0
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            pos = 16
            while pos + 3 <= size:
                nxt = pos + 3 + unpack(buf, pos)[0]
                if nxt > size:
                    break
                pos = nxt
    return pos


def _warn_damage(log: _Log) -> None:
    if log.damage:
        warnings.warn(
            Notice(f"{log.path}: {log.damage}; read what comes before", kind="damaged",
                   fix="copy the log from the vehicle again"),
            AccelcalWarning,
            stacklevel=3,
        )


def _dropouts(u: Any) -> dict[str, Any]:
    durations = [int(d.duration) for d in u.dropouts]
    return {"count": len(durations), "total_ms": int(sum(durations))}


# --------------------------------------------------------------------------------------
# selection


def _choose(log: _Log, topic: str | None, instance: int | None) -> tuple[str, int, str]:
    """(message, instance, why) to read, or an `InputError` naming what the log holds."""
    present = sorted({name for name, _ in log.data})
    if topic is None:
        name, why = _default_message(log, instance)
    else:
        name, why = _given_message(log, topic, present), "asked for"
    instances = sorted(i for n, i in log.data if n == name)
    if instance is None:
        inst = 0 if 0 in instances else instances[0]
    elif instance in instances:
        inst = int(instance)
    else:
        raise InputError(
            hinted(f"{log.path}: {name} has no ", Hint("instance", instance), "; the log "
                   f"holds instance {', '.join(map(str, instances))}: give one of them as ",
                   Hint("instance"))
        )
    return name, inst, why


def _default_message(log: _Log, instance: int | None) -> tuple[str, str]:
    inst = 0 if instance is None else instance
    raw = log.data.get(("sensor_accel", inst))
    combined = ("sensor_combined", 0) in log.data
    if inst != 0 and any(n == "sensor_accel" for n, _ in log.data):
        return "sensor_accel", "raw (before PX4's calibration), the instance asked for"
    if raw is not None:
        fs = rate_of(_times(raw))
        n = len(raw["timestamp"])
        if (fs is not None and fs >= MIN_RAW_RATE_HZ and n >= MIN_RAW_SAMPLES) or not combined:
            return "sensor_accel", "raw (before PX4's calibration)"
        return "sensor_combined", (
            f"sensor_accel is logged at {fs or 0:.3g} Hz ({n} samples), too few for still "
            "periods; sensor_combined is already calibrated by PX4"
        )
    if combined:
        return "sensor_combined", "no raw sensor_accel in the log; already calibrated by PX4"
    if any(n == "sensor_accel" for n, _ in log.data):
        return "sensor_accel", "raw (before PX4's calibration)"
    present = sorted({name for name, _ in log.data})
    raise InputError(
        f"{log.path}: no IMU samples in the log (it holds "
        f"{choices(present) if present else 'no sensor messages'}); accelcal reads "
        f"{choices(list(IMU_MESSAGES))}"
    )


def _given_message(log: _Log, topic: str, present: list[str]) -> str:
    if topic not in IMU_MESSAGES:
        what = f"holds {_KIND[topic][0]} data" if topic in _KIND else "is not an IMU message"
        raise InputError(
            hinted(f"{log.path}: ", Hint("topic", topic), f" {what}; accelcal reads "
                   f"acceleration from {choices(list(IMU_MESSAGES))} (the gyroscope comes "
                   "with it)")
        )
    if topic not in present:
        raise InputError(
            hinted(f"{log.path}: no message ", Hint("topic", topic), " in the log; it holds "
                   f"{choices(present) if present else 'no sensor messages'}")
        )
    return topic


# --------------------------------------------------------------------------------------
# arrays


def _times(d: dict[str, np.ndarray]) -> np.ndarray:
    """Sample times (s since boot) of a message's data set."""
    stamp = d.get("timestamp_sample", d["timestamp"]).astype(np.int64)
    rel = d.get("accelerometer_timestamp_relative")
    if rel is not None:
        rel = rel.astype(np.int64)
        stamp = np.where(rel != _RELATIVE_INVALID, stamp + rel, stamp)
    return stamp / 1e6


def _xyz(d: dict[str, np.ndarray], names: tuple[str, str, str]) -> np.ndarray:
    return np.column_stack([d[n].astype(np.float64) for n in names])


def _arrays(log: _Log, name: str, inst: int) -> dict[str, np.ndarray | None]:
    d = log.data[(name, inst)]
    time = _times(d)
    order = np.argsort(time, kind="stable") if np.any(np.diff(time) < 0) else slice(None)
    time = time[order]
    if name == "sensor_combined":
        acc = _xyz(d, tuple(f"accelerometer_m_s2[{i}]" for i in range(3)))[order]
        g_time = d["timestamp"].astype(np.int64) / 1e6
        g_vals = _xyz(d, tuple(f"gyro_rad[{i}]" for i in range(3)))
        temperature = None
    else:
        acc = _xyz(d, ("x", "y", "z"))[order]
        temperature = d["temperature"].astype(np.float64)[order] if "temperature" in d else None
        g = log.data.get(("sensor_gyro", inst))
        g_time = _times(g) if g is not None else np.empty(0)
        g_vals = _xyz(g, ("x", "y", "z")) if g is not None else np.empty((0, 3))
    g_order = np.argsort(g_time, kind="stable")
    gyro = align(g_time[g_order], g_vals[g_order], time)
    return {
        "acc": acc,
        "time": time,
        "temperature": temperature,
        "gyro": None if np.isnan(gyro).all() else gyro,
    }


def _metadata(log: _Log, name: str, inst: int, fs: float) -> dict[str, Any]:
    d = log.data[(name, inst)]
    u = log.ulog
    meta: dict[str, Any] = {
        "path": str(log.path),
        "format": "PX4 ULog",
        "reader": library_version("pyulog"),
        "topic": name,
        "instance": inst,
        "already_calibrated": name == "sensor_combined",
        "gyro_units": "rad/s",
        "time_reference": "s since boot",
        "sample_rate": fs,
        "device": str(u.msg_info_dict.get("ver_hw", "")) or None,
        "dropouts": _dropouts(u),
        "damage": log.damage,
    }
    if "device_id" in d and len(d["device_id"]):
        meta["device_id"] = int(d["device_id"][0])
    return meta


def _info_row(name: str, inst: int, d: dict[str, np.ndarray]) -> dict[str, Any]:
    time = _times(d)
    kind, units, calibrated = _KIND[name]
    row: dict[str, Any] = {
        "name": name,
        "instance": inst,
        "kind": kind,
        "samples": int(time.size),
        "rate_hz": rate_of(np.sort(time)),
        "span_s": float(time.max() - time.min()) if time.size else 0.0,
        "units": units,
        "calibrated": calibrated,
    }
    if "device_id" in d and len(d["device_id"]):
        row["device_id"] = int(d["device_id"][0])
    return row
