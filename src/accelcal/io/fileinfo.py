"""`file_info`: what an input file holds for accelcal, for every supported input.

A format that describes itself (its `accelcal.io._formats.InputFormat.info`: ROS bags'
`accelcal.io.rosbag.info_rosbag`, PX4 ULog logs' `accelcal.io.ulog.info_ulog`) is asked;
tables and device files are opened with `accelcal.io.scan` and described from its header and
their samples.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .._clock import instant_text, zone_keyword
from .._errors import InputError
from ._formats import ULOG_MAGIC as ULOG_MAGIC
from ._formats import entry, input_format

__all__ = ["ULOG_MAGIC", "file_info", "input_kind"]

_CHANNELS = ("time", "temperature", "gyro", "pose")


def input_kind(path: str | Path) -> str:
    """``"ros bag"``, ``"ulog"``, ``"device"`` or ``"table"``: which reader `path` goes to
    (the `kind` of its `accelcal.io._formats.InputFormat`)."""
    return input_format(path).kind


def file_info(
    path: str | Path,
    *,
    columns: Any = None,
    fs: float | None = None,
    units: str | None = None,
    timezone: str | None = None,
) -> dict[str, Any]:
    """Describe an input file as a JSON-ready dict.

    Parameters
    ----------
    path : str or Path
        Any input accelcal reads: a table, a device file, a ROS bag or a PX4 ULog log.
    columns, fs, units
        As in `accelcal.io.scan`, for tables and device files (a table without a time
        column needs `fs`); not for bags and logs.
    timezone : str, optional
        The zone of the file's clock, over the zone the file states (`accelcal.io.scan`).

    Returns
    -------
    dict
        ``input`` (``"table"``, ``"device"``, ``"ros bag"`` or ``"ulog"``) and ``path``,
        ``format``; for bags the keys of `info_rosbag`, for logs those of `info_ulog`; for
        tables and device files ``samples``, ``rate_hz``, ``span_s`` (last time minus first,
        or (samples - 1) over the rate when the file gives its length and is longer than
        one chunk), ``start`` (the first sample's time, s), ``units``, ``channels`` (of
        time, temperature, gyro, pose: those present), ``columns`` (tables) and
        ``metadata`` (the reader's, as JSON values). Where ``start`` is a date,
        ``start_time`` is its ISO 8601 text in the clock's zone with its offset
        (`accelcal._clock.instant_text`; bags and logs too).
    """
    zone = zone_keyword(timezone)
    info = _info(path, columns, fs, units, zone)
    if info.get("start") is not None:
        meta = info.get("metadata") or {}
        local = bool(meta.get("time_is_local"))
        info["start_time"] = instant_text(info["start"], local=local,
                                          zone=zone or meta.get("zone"))
    return info


def _info(path: str | Path, columns: Any, fs: float | None, units: str | None,
          zone: str | None) -> dict[str, Any]:
    fmt = input_format(path)
    if fmt.info is None:
        return {"input": fmt.kind, **_stream_info(path, columns, fs, units, zone)}
    given = {k: v for k, v in {"columns": columns, "fs": fs, "units": units}.items()
             if v is not None}
    if given:
        keys = ", ".join(f"{k}=..." for k in given)
        raise InputError(f"{path}: {keys} applies to tables and device files; a "
                         f"{fmt.noun} says it itself")
    return {"input": fmt.kind, **entry(fmt.info)(path)}


def _stream_info(path: str | Path, columns: Any, fs: float | None, units: str | None,
                 zone: str | None) -> dict[str, Any]:
    from . import scan

    stream = scan(path, columns=columns, fs=fs, units=units, timezone=zone)
    meta = dict(stream.metadata)
    known = stream.n_samples
    n, first, last, present = 0, None, None, set()
    for chunk in stream:
        n += len(chunk)
        present |= {c for c in _CHANNELS if getattr(chunk, c) is not None}
        if chunk.time is not None and len(chunk):
            first = float(chunk.time[0]) if first is None else first
            last = float(chunk.time[-1])
        if known is not None:  # the length is known: the first chunk tells the rest
            break
    samples = known if known is not None else n
    if n == samples and first is not None and last is not None:  # every time was read
        span = last - first
    else:
        span = (samples - 1) / stream.fs if stream.fs and samples else None
    return {
        "path": str(path),
        "format": meta.pop("format", None),
        "samples": samples,
        "rate_hz": stream.fs,
        "span_s": span,
        "start": first,
        "units": stream.units,
        "channels": ["acc", *(c for c in _CHANNELS if c in present)],
        "columns": meta.pop("columns", None),
        "metadata": _json_ready({k: v for k, v in meta.items()
                                 if k not in ("path", "chunk_start")}),
    }


def _json_ready(value: Any) -> Any:
    """`value` with numpy scalars and arrays as JSON values (non-finite floats as None)."""
    if isinstance(value, Mapping):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_ready(value.tolist()) if value.size <= 64 else f"array {value.shape}"
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    return str(value)
