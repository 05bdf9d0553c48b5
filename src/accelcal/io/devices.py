"""Readers for wearable device files: Axivity .cwa, GENEActiv .bin, ActiGraph .gt3x/.agdc.

`read_device` returns one `Recording`; `scan_device` returns a `RecordingStream` of chunks.
Both give acceleration in g (float64, shape (n, 3)) and the same metadata.

Libraries: actfast (Rust, fast) decodes .cwa, GENEActiv .bin and most .gt3x files. Several
ActiGraph files (GT9X Link "ACTIVITY2" logs, the old NHANES layout, Insight Watch .agdc)
come out of actfast with zero samples and no warning; those are read with pygt3x, ActiGraph's
own reader. A file that yields no samples is an `InputError`, never an empty success.
Every format is one entry of the registry `FORMATS` (suffixes, magic bytes, whole-file and
chunked reader); the whole-file readers are in `accelcal.io._whole`.

Conventions of the returned `Recording`
---------------------------------------
``acc``
    (n, 3) float64 in g (or m/s^2 with ``units="m/s^2"``). ActiGraph .agdc files are raw LSB
    on disk; the factory calibration in the file (calibration.json, method 2) is applied, as
    ActiLife does (``metadata["factory_calibration_applied"]``).
``time``
    float64 seconds since 1970-01-01 of the **device clock read as UTC**: devices store local
    wall-clock time, as actfast and the reference exports give it. The header's time zone, when
    the format has one, is in ``metadata["timezone"]``; nothing is shifted.
``temperature``
    degC per sample where the device records it: Axivity (once per 512-byte block, Open
    Movement formula ``raw*75/256 - 50``), GENEActiv (once per 300-sample page) and ActiGraph
    .agdc (ADXL sensor temperature every few seconds, calibrated with the file's
    temperature_calibration.json). The low-rate values are linearly interpolated onto the
    sample times (held constant beyond the ends). ``None`` for .gt3x (no such channel).
``fs``
    The nominal rate from the header (median sample spacing when the header has none).
``metadata``
    ``path``, ``format``, ``reader``, ``device``, ``serial``, ``firmware``, ``range_g`` (when
    known), ``sample_rate``, ``timezone``, ``corrupt_blocks`` (checksum failures skipped by the
    reader; a warning says how many), ``imputed_ranges`` and format-specific extras
    (``gyro`` is not kept).

Damaged files
-------------
A damaged file is an `InputError` of one line naming the file and the damage, or, where the
records before the damage can be kept, a warning saying how much is lost. Header values are
checked (finite, in range) before any arithmetic uses them. Time that repeats a stretch
already read is dropped with a warning and time before the first sample refused
(`TimeOrder`), in `read_device` and in the chunked readers alike
(``metadata["repeated_samples_dropped"]`` when any was).

Idle-sleep mode (ActiGraph)
---------------------------
With idle-sleep mode on, an ActiGraph device stops sampling while still and the readers fill
the gap with copies of the last sample. actfast leaves the gap out (a jump in ``time``);
pygt3x fills it. Filled samples are flat (zero variance) and must not be taken for still
data, so their positions are listed in ``metadata["imputed_ranges"]``: a list of
``(start, stop)`` sample-index pairs, half-open, in the indexing of the `Recording` they sit
in (for the chunks of `scan_device`, relative to the chunk; ``metadata["chunk_start"]`` gives
the chunk's first index in the whole file). It is an empty list when nothing was imputed.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from ..recording import Recording, RecordingStream
from ._readers import MAX_RATE_HZ as MAX_RATE_HZ
from ._readers import STANDARD_GRAVITY as STANDARD_GRAVITY
from ._readers import (
    TimeOrder,
    _ranges_of,
    _unit_scale,
    check_chunk_size,
)
from ._readers import header_number as header_number
from ._readers import later_than_before as later_than_before
from ._readers import shown as shown
from ._whole import read_actfast, read_actigraph
from .cwa import scan_cwa
from .files import check_input_file
from .geneactiv import scan_geneactiv
from .gt3x import FallbackNeeded, scan_gt3x

__all__ = [
    "DEVICE_SUFFIXES",
    "FORMATS",
    "SUPPORTED_FORMATS",
    "DeviceFormat",
    "detect_format",
    "read_device",
    "scan_device",
]


# --------------------------------------------------------------------------------------
# the format registry


@dataclass(frozen=True)
class DeviceFormat:
    """One device file format: how to know it, and how to read it whole and in chunks.

    A format that is recognised but not read has ``read=None`` (its `label` says what it
    is, for the refusal). Adding a format means adding one entry to `FORMATS`.
    """

    name: str  # what `detect_format` answers
    label: str  # for messages: "Axivity .cwa"
    suffixes: tuple[str, ...]  # the file names `accelcal.io.read` sends here
    magic: Callable[[bytes], bool]  # on the file's first 1024 bytes
    unit: str = ""  # what the file is a sequence of, self-timed (`TimeOrder`'s messages)
    read: Callable[[Path], Recording] | None = None  # whole file, acceleration in g
    scan: Callable[[Path, int, str | None], RecordingStream | None] | None = None  # chunks;
    #   None (or a scan that returns None): read whole, then sliced


def _scan_actigraph(p: Path, size: int, units: str | None) -> RecordingStream | None:
    """.gt3x files with a log.bin that `scan_gt3x` reproduces; None for the others."""
    if p.suffix.lower() != ".gt3x":
        return None
    with contextlib.suppress(FallbackNeeded):
        return scan_gt3x(p, chunk_size=size, units=units)
    return None


FORMATS: tuple[DeviceFormat, ...] = (
    DeviceFormat(
        "cwa", "Axivity .cwa", (".cwa",),
        lambda head: head[:2] == b"MD" and head[2:4] == (1020).to_bytes(2, "little"),
        "data block", lambda p: read_actfast(p, "cwa"),
        lambda p, size, units: scan_cwa(p, chunk_size=size, units=units),
    ),
    DeviceFormat(
        "geneactiv", "GENEActiv .bin", (".bin",), lambda head: head.startswith(b"Device Identity"),
        "page", lambda p: read_actfast(p, "geneactiv"),
        lambda p, size, units: scan_geneactiv(p, chunk_size=size, units=units),
    ),
    DeviceFormat(
        "genea", "the original GENEA (2010) .bin format", (),
        lambda head: head.startswith(b"GENEA/"),
    ),
    DeviceFormat(
        "actigraph", "ActiGraph .gt3x/.agdc", (".gt3x", ".agdc"),
        lambda head: head[:4] == b"PK\x03\x04", "log record", read_actigraph,
        _scan_actigraph,
    ),
    DeviceFormat(
        "parmay-matrix", "the Parmay Matrix .BIN format", (),
        lambda head: head[512:516] == b"MDTC",
    ),
)
_BY_NAME = {f.name: f for f in FORMATS}
SUPPORTED_FORMATS = ", ".join(f.label for f in FORMATS if f.read is not None)
DEVICE_SUFFIXES: tuple[str, ...] = tuple(s for f in FORMATS for s in f.suffixes)


def detect_format(path: Any) -> str:
    """Name the device format of `path` from its first bytes.

    Returns the `DeviceFormat.name` of the first entry of `FORMATS` whose magic matches
    (``"cwa"``, ``"geneactiv"``, ``"actigraph"``, ``"genea"``, ``"parmay-matrix"``), or
    ``"unknown"``.
    """
    with Path(path).open("rb") as f:
        head = f.read(1024)
    return next((f.name for f in FORMATS if f.magic(head)), "unknown")


def _format_of(p: Path) -> DeviceFormat:
    """The readable format of `p`, or an `InputError` naming what it is."""
    fmt = _BY_NAME.get(detect_format(p))
    if fmt is None:
        raise InputError(
            f"{p}: not a recognised device file; supported device files: {SUPPORTED_FORMATS}"
        )
    if fmt.read is None:
        raise InputError(
            f"{p}: {fmt.label} is not supported; supported device files: {SUPPORTED_FORMATS}"
        )
    return fmt


# --------------------------------------------------------------------------------------
# public API


def read_device(
    path: Any,
    *,
    units: str | None = None,
    fs: float | None = None,
    columns: Any = None,
    chunk_size: int | None = None,
    **_ignored: Any,
) -> Recording:
    """Read a whole device file into one `Recording` (acceleration in g).

    Parameters
    ----------
    path : str or Path
        An Axivity .cwa, GENEActiv .bin, ActiGraph .gt3x or .agdc file.
    units : {"g", "m/s^2"}, optional
        Units of the returned acceleration; default g.
    fs, columns, chunk_size
        Accepted for a uniform reader signature and ignored: device files carry their own
        rate and layout.

    Raises
    ------
    InputError
        The file is missing, of an unsupported format, corrupt beyond reading, or holds no
        accelerometer samples.
    """
    del fs, columns, chunk_size
    p = check_input_file(path)
    scale = _unit_scale(units)
    fmt = _format_of(p)
    assert fmt.read is not None
    rec = _in_time_order(fmt.read(p), fmt.unit)
    if scale != 1.0:
        rec = Recording(
            acc=rec.acc * scale,
            fs=rec.fs,
            units="m/s^2",
            time=rec.time,
            temperature=rec.temperature,
            metadata=rec.metadata,
        )
    return rec


def scan_device(
    path: Any,
    *,
    chunk_size: int = 1_000_000,
    units: str | None = None,
    fs: float | None = None,
    columns: Any = None,
    **_ignored: Any,
) -> RecordingStream:
    """Read a device file as a stream of `Recording` chunks of at most `chunk_size` samples.

    Axivity .cwa and GENEActiv .bin files are decoded chunk by chunk
    (`accelcal.io.cwa.scan_cwa`, `accelcal.io.geneactiv.scan_geneactiv`: memory bounded by
    the chunk, samples identical to `read_device`'s), and so are ActiGraph .gt3x files with a
    log.bin (`accelcal.io.gt3x.scan_gt3x`) when that reader reproduces `read_device` for
    them. Other ActiGraph files (.agdc, the old NHANES layout, the variants `scan_gt3x`
    refuses with `FallbackNeeded`) are read whole once, here, and iteration slices them.
    Every pass (each call of ``open_chunks``) starts again at the first sample. Each chunk's
    metadata adds ``chunk_start`` and has ``imputed_ranges`` relative to the chunk.
    """
    size = check_chunk_size(chunk_size)
    p = check_input_file(path)
    fmt = _format_of(p)
    stream = None if fmt.scan is None else fmt.scan(p, size, units)
    if stream is not None:
        return stream
    rec = read_device(p, units=units, fs=fs, columns=columns)

    def open_chunks() -> Iterator[Recording]:
        return _chunks(rec, size)

    return RecordingStream(
        open_chunks=open_chunks,
        fs=rec.fs,
        units=rec.units,
        metadata=rec.metadata,
        n_samples=len(rec),
    )


# --------------------------------------------------------------------------------------
# helpers of read_device and scan_device


def _chunks(rec: Recording, size: int) -> Iterator[Recording]:
    ranges = list(rec.metadata.get("imputed_ranges", []))
    for start in range(0, len(rec), size):
        stop = min(start + size, len(rec))
        part = rec.slice(start, stop)
        local = [
            (max(a, start) - start, min(b, stop) - start)
            for a, b in ranges
            if a < stop and b > start
        ]
        meta = {**rec.metadata, "chunk_start": start, "imputed_ranges": local}
        yield Recording(
            acc=part.acc,
            fs=part.fs,
            units=part.units,
            time=part.time,
            temperature=part.temperature,
            metadata=meta,
        )


# --------------------------------------------------------------------------------------
# time order


def _in_time_order(rec: Recording, unit: str) -> Recording:
    """`rec` without the samples whose time repeats (`TimeOrder`), with a warning."""
    order = TimeOrder(Path(rec.metadata["path"]), unit)
    keep = order.keep(rec.time)
    if keep is None:
        return rec
    order.warn(rec.fs)
    meta = dict(rec.metadata)
    if meta.get("imputed_ranges"):
        imputed = np.zeros(len(rec), dtype=bool)
        for a, b in meta["imputed_ranges"]:
            imputed[a:b] = True
        meta["imputed_ranges"] = _ranges_of(imputed[keep])
        meta["n_imputed"] = int(imputed[keep].sum())
    meta["repeated_samples_dropped"] = order.dropped

    def cut(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else a[keep]

    return Recording(
        acc=np.ascontiguousarray(rec.acc[keep]),
        fs=rec.fs,
        units=rec.units,
        time=cut(rec.time),
        temperature=cut(rec.temperature),
        metadata=meta,
    )
