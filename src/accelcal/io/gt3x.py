"""Chunked reader for ActiGraph .gt3x files (log.bin layout) in numpy, memory bounded by the chunk.

`scan_gt3x` returns a `RecordingStream`: every pass (each call of ``open_chunks``) opens the
zip again, streams ``log.bin`` through `zipfile`'s decompressing reader a block of a few
hundred kB at a time, and yields `Recording` chunks of at most `chunk_size` samples. Memory is
proportional to the chunk and the read block, not to the file: a week at 100 Hz (~60 M
samples, several GB of decoded arrays) is read in pieces of a few MB.

The format (``actigraph/GT3X-File-Format``; see ``shared/notes/device-formats.md`` 7.3):
``log.bin`` is a sequence of records ``0x1E, u8 type, u32 LE Unix seconds, u16 LE payload
size, payload, 1-byte checksum``. The whole-file path of `accelcal.io.devices` reads these
files with actfast and, when actfast finds no samples, with pygt3x; the two differ, and
this reader reproduces whichever of them `read_device` would use, sample by sample:

- **as actfast** (files with ACTIVITY records, type 0x00, e.g. wGT3X-BT): samples are 12-bit
  two's complement, MSB first, in Y, X, Z order, as many whole samples as the payload holds
  (a 1-byte USB-event payload holds none); ``float32(v) / float32(scale)`` g with the scale
  and the rate of the latest PARAMETERS record (ACCEL_SCALE, SAMPLE_RATE; before the first
  one 1/256 and 30 Hz, as actfast); sample ``i`` of a record is at
  ``t * 1e9 + (1e9 // rate) * i`` ns (u32 arithmetic). Checksums are not checked; a bad
  separator or a record cut short ends the data, as in actfast, and is reported in
  ``metadata["reader_warnings"]`` with actfast's message. Idle-sleep gaps stay gaps (a jump
  in ``time``), ``imputed_ranges`` is empty.
- **as pygt3x** (files with ACTIVITY2 records, type 0x1A, int16 LE X, Y, Z, e.g. GT9X Link):
  ``v / Acceleration Scale`` (info.txt) g, sample ``i`` at ``t + i / rate`` s. Records whose
  checksum fails are skipped, counted in ``metadata["corrupt_blocks"]`` with one
  `AccelcalWarning`, as `read_device` does; a record cut short ends the data. Idle sleep
  (EVENT records 0x08 enter / 0x09 exit, or a file that ends asleep) is filled with copies
  of the last sample for every whole second from the one after the last record to the
  wake-up, exactly as pygt3x fills it, and those samples are listed in
  ``metadata["imputed_ranges"]`` (per chunk, relative to the chunk) and counted in
  ``n_imputed``.

Damage and repeated time. A zip archive that does not open (a bad directory or header) or a
log.bin whose CRC-32 fails (the damage may be anywhere, so no sample can be trusted) is an
`InputError`; a deflate stream that stops decompressing keeps the whole records before the
damage, and a warning says how many bytes of the log are lost (as does a record cut short or
a bad separator). info.txt's Sample Rate, Acceleration Scale, Min and Max and the PARAMETERS
records' rate and scale must be plausible numbers, or the file is refused naming the field.
Log records are one second each, stamped by the device: records in time already read are a
copy and are dropped with a warning (``metadata["repeated_samples_dropped"]``), as pygt3x
itself drops repeated seconds; records before the first one mean the log is out of order
and the file is refused (`accelcal.io._readers.TimeOrder`).

What this reader cannot reproduce exactly raises `FallbackNeeded` (an `InputError`), and
`accelcal.io.devices.scan_device` then reads the file whole as before: the old NHANES layout
(no log.bin), .agdc files, factory calibration (calibration.json method 2), temperature or
ACTIVITY3 records, records of irregular size, and the cases where pygt3x reorders, drops or
overwrites seconds or logs a problem (duplicate or out-of-order seconds, unpaired idle-sleep
events).

Opening the stream makes one quick pass over the record headers (no sample decoding) to
choose the mode, count the samples exactly (`RecordingStream.n_samples`), find the imputed
ranges and the corrupt records; the samples are decoded on iteration.
"""

from __future__ import annotations

import json
import math
import struct
import warnings
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from .._errors import AccelcalWarning, InputError
from ..recording import Recording, RecordingStream
from ._readers import (
    MAX_RATE_HZ,
    TimeOrder,
    _actfast_version,
    _actigraph_meta,
    _nominal_fs,
    _pygt3x_info_meta,
    _ranges_of,
    _unit_scale,
    _warn_skipped,
    _when,
    check_actigraph_info,
)
from .files import check_input_file

__all__ = ["ZIP_ERRORS", "FallbackNeeded", "scan_gt3x", "zip_damage"]

_SEPARATOR = 0x1E
_ACTIVITY, _EVENT, _PARAMETERS, _ACTIVITY2 = 0x00, 0x03, 0x15, 0x1A
_ACTIVITY3, _TEMPERATURE = 0x1B, 0x1E
_PYGT3X_TYPES = 31  # pygt3x's `Types` enum: 0..30
_READ_BLOCK = 1 << 20  # bytes of log.bin per block of records
_READ_PIECE = 1 << 16  # bytes per read call: decompressing damage loses at most one piece
#: What `zipfile` raises on a damaged archive: a bad header, directory or CRC, a deflate
#: stream that does not decompress, a member cut short.
ZIP_ERRORS = (
    zipfile.BadZipFile,
    zlib.error,
    EOFError,
    OSError,
    ValueError,
    NotImplementedError,
    RuntimeError,
    struct.error,
)
_FILL_SECONDS = 4096  # idle-sleep seconds per decoded piece
_MIN_RUN, _MAX_RUN = 8, 4096  # activity records per decoded piece
_MAX_FILL_SECONDS = 100 * 86400  # a longer idle sleep is a damaged time, not a device asleep


@dataclass
class _Survey:
    """What the header pass found (the samples are decoded later)."""

    mode: str  # "actfast" or "pygt3x"
    n_samples: int = 0
    imputed: list[tuple[int, int]] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)
    sleep_mode: bool = False
    damage: tuple[int, str] | None = None  # (byte of log.bin, what) where the data end early
    repeated: int = 0  # samples dropped because their time repeats (`TimeOrder`)
    order: Any = None  # the `TimeOrder` of the pass, for its warning
    undecodable: bool = False  # the damage is in the zip (deflate), not in the records


class FallbackNeeded(InputError):
    """This .gt3x file is a variant the chunked reader does not reproduce; read it whole."""


def zip_damage(p: Path, exc: BaseException) -> InputError:
    """The one-line error of a .gt3x/.agdc file whose zip archive cannot be read."""
    what = " ".join(str(exc).split()) or type(exc).__name__
    return InputError(
        f"{p}: the ActiGraph file's zip archive is damaged ({what}); copy the file again "
        "from the device or its original"
    )


# --------------------------------------------------------------------------------------
# public API


def scan_gt3x(
    path: Any, *, chunk_size: int = 1_000_000, units: str | None = None
) -> RecordingStream:
    """Open an ActiGraph .gt3x file for reading in chunks of at most `chunk_size` samples.

    Parameters
    ----------
    path : str or Path
        An ActiGraph .gt3x file with a ``log.bin`` (GT3X+ firmware > 2.5, wGT3X-BT, GT9X).
    chunk_size : int
        Samples per chunk (the last one may be shorter). Memory while iterating is a few
        times the chunk's arrays plus a read block of 1 MB, whatever the length of the file.
    units : {"g", "m/s^2"}, optional
        Units of the acceleration; default g.

    Returns
    -------
    RecordingStream
        ``n_samples`` is exact; ``metadata`` has the keys of `accelcal.io.devices`'s
        ActiGraph reader (``path``, ``format``, ``device``, ``serial``, ``firmware``,
        ``range_g``, ``timezone``, ``corrupt_blocks``, ``imputed_ranges``, ``reader``,
        ``sample_rate``, ``idle_sleep_mode``, and as pygt3x ``n_imputed`` and
        ``factory_calibration_applied``). Each chunk's metadata adds ``chunk_start`` (the
        index of its first sample in the whole recording) and has ``imputed_ranges``
        relative to the chunk.

    Raises
    ------
    InputError
        The file is missing or holds no accelerometer samples.
    FallbackNeeded
        The file is a variant this reader does not reproduce exactly (see the module
        docstring); `accelcal.io.devices.read_device` reads it.
    """
    if chunk_size is None or isinstance(chunk_size, bool) or int(chunk_size) < 1:
        raise InputError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    size = int(chunk_size)
    scale = _unit_scale(units)
    p = check_input_file(path)
    info_text, calibration, temp_cal, log_size = _read_zip_texts(p)
    survey = _survey(p, "actfast", None)
    if survey.n_samples == 0 and survey.damage is not None and survey.undecodable:
        raise InputError(
            f"{p}: the ActiGraph file holds no accelerometer samples before the damage "
            f"({survey.damage[1]}); copy the file again from the device or its original"
        )
    if survey.n_samples == 0:
        if temp_cal:
            raise FallbackNeeded(f"{p}: temperature calibration is read whole")
        info = _pygt3x_info(p, info_text, calibration)
        survey = _survey(p, "pygt3x", info)
        if survey.n_samples == 0:
            damage = "" if survey.damage is None else f" before the damage ({survey.damage[1]})"
            raise InputError(f"{p}: the ActiGraph file holds no accelerometer samples{damage}")
        meta, fs, rate, acc_scale = _pygt3x_meta(p, info, survey)
    else:
        meta, fs, rate, acc_scale = _actfast_meta(p, info_text, survey)
    _warn_damage(p, survey, log_size, fs)
    if survey.repeated:
        meta["repeated_samples_dropped"] = survey.repeated
    out_units = "g" if scale == 1.0 else "m/s^2"
    per_record = max(int(rate or fs), 1)
    run = int(min(_MAX_RUN, max(_MIN_RUN, -(-size // (4 * per_record)))))

    def open_chunks() -> Iterator[Recording]:
        ops = _walk(p, survey.mode, rate)
        pieces = _in_time_order(p, _pieces(ops, survey.mode, rate, acc_scale, run))
        return _rechunk(pieces, size, fs, out_units, scale, meta)

    return RecordingStream(
        open_chunks=open_chunks, fs=fs, units=out_units, metadata=meta, n_samples=survey.n_samples
    )


# --------------------------------------------------------------------------------------
# zip members and metadata


def _read_zip_texts(p: Path) -> tuple[bytes, Any, bool, int]:
    """info.txt (checked), calibration.json, whether there is a temperature calibration,
    and the size of log.bin; a damaged zip is an `InputError`."""
    try:
        with zipfile.ZipFile(p) as z:
            names = set(z.namelist())
            if "info.txt" not in names or "log.bin" not in names:
                raise FallbackNeeded(f"{p}: no info.txt and log.bin: not the log.bin layout")
            info = z.read("info.txt")
            check_actigraph_info(p, actfast_info(p, info, strict=False))
            calibration = None
            if "calibration.json" in names:
                text = z.read("calibration.json")
                try:
                    calibration = json.loads(text)
                except ValueError:
                    raise FallbackNeeded(f"{p}: calibration.json does not parse") from None
            log_size = z.getinfo("log.bin").file_size
    except InputError:
        raise
    except ZIP_ERRORS as exc:
        raise zip_damage(p, exc) from None
    return info, calibration, "temperature_calibration.json" in names, log_size


def actfast_info(p: Path, text: bytes, *, strict: bool = True) -> dict[str, str]:
    """info.txt as actfast reads it: ``key: value`` lines, split at the first ': '.

    Text that is not UTF-8 is `FallbackNeeded` when `strict`, else decoded with
    replacement characters (for the checks of the header's numbers).
    """
    try:
        lines = text.decode("utf-8", errors="strict" if strict else "replace").split("\n")
    except UnicodeDecodeError:
        raise FallbackNeeded(f"{p}: info.txt is not UTF-8") from None
    out: dict[str, str] = {}
    for line in lines:
        parts = line.removesuffix("\r").split(": ", 1)
        if len(parts) == 2:
            out[parts[0]] = parts[1]
    return out


def _actfast_meta(
    p: Path, info_text: bytes, survey: _Survey
) -> tuple[dict[str, Any], float, int, float]:
    info = actfast_info(p, info_text)
    try:
        fs = _nominal_fs(info.get("Sample Rate"), np.empty(0))
    except InputError:
        raise FallbackNeeded(f"{p}: info.txt has no sample rate") from None
    meta = _actigraph_meta(info, p)
    meta.update(
        reader=f"accelcal.io.gt3x (numpy, as {_actfast_version()})",
        sample_rate=fs,
        corrupt_blocks=0,
        idle_sleep_mode=survey.sleep_mode,
    )
    if survey.messages:
        meta["reader_warnings"] = list(survey.messages)
    return meta, fs, 0, 1.0


def _pygt3x_info(p: Path, info_text: bytes, calibration: Any) -> Any:
    """pygt3x's own parse of info.txt, and the checks that keep its calibration trivial."""
    try:
        from pygt3x.components import Info
    except ImportError:
        raise FallbackNeeded(f"{p}: needs pygt3x") from None
    trivial = (
        calibration is None
        or "isCalibrated" not in calibration
        or bool(calibration["isCalibrated"])
    )
    if not (trivial and isinstance(calibration, dict | None)):
        raise FallbackNeeded(f"{p}: factory calibration to apply (calibration.json)")

    class _Zip:  # Info.read_zip only opens info.txt
        def open(self, name: str, mode: str = "r") -> IO[bytes]:
            import io

            return io.BytesIO(info_text)

    try:
        info = Info.read_zip(_Zip())
    except Exception:
        raise FallbackNeeded(f"{p}: info.txt does not parse as pygt3x reads it") from None
    if int(info.sample_rate) <= 0 or not float(info.acceleration_scale) > 0:
        raise FallbackNeeded(f"{p}: info.txt has no sample rate or acceleration scale")
    return info


def _pygt3x_meta(p: Path, info: Any, survey: _Survey) -> tuple[dict[str, Any], float, int, float]:
    rate = int(info.sample_rate)
    fs = _nominal_fs(rate, np.empty(0))
    meta = _pygt3x_info_meta(info, p)
    corrupt = sum(1 for m in survey.messages if "checksum" in m.lower())
    meta.update(
        reader="accelcal.io.gt3x (numpy, as pygt3x)",
        sample_rate=fs,
        corrupt_blocks=corrupt,
        idle_sleep_mode=survey.sleep_mode,
        imputed_ranges=list(survey.imputed),
        n_imputed=sum(b - a for a, b in survey.imputed),
        factory_calibration_applied=False,
    )
    if survey.messages:
        meta["reader_warnings"] = survey.messages[:20]
        meta["n_reader_warnings"] = len(survey.messages)
    _warn_skipped(p, corrupt, "log records")
    return meta, fs, rate, float(info.acceleration_scale)


# --------------------------------------------------------------------------------------
# records


@dataclass
class _Block:
    """The whole records of one read of log.bin."""

    data: np.ndarray  # uint8, the bytes the records sit in
    pos: np.ndarray  # (k,) int64, offset of each record in `data`
    offset: int  # byte offset of `data` in log.bin
    first: int  # index of the block's first record in the file
    sep: np.ndarray  # (k,) uint8
    type: np.ndarray  # (k,) uint8
    ts: np.ndarray  # (k,) int64, Unix seconds
    size: np.ndarray  # (k,) int64, payload bytes
    ok: np.ndarray  # (k,) bool, checksum valid


def _open_log(p: Path) -> tuple[zipfile.ZipFile, IO[bytes]]:
    try:
        z = zipfile.ZipFile(p)
        try:
            return z, z.open("log.bin")
        except BaseException:
            z.close()
            raise
    except ZIP_ERRORS as exc:
        raise zip_damage(p, exc) from None


def _read_log(p: Path, f: IO[bytes], offset: int) -> tuple[bytes, str | None]:
    """About `_READ_BLOCK` bytes of log.bin, and what stopped the reading early.

    A deflate stream that stops decompressing (damage in the compressed bytes) ends the
    data: the bytes before the damage are returned with the error's text, all but the last
    `_READ_PIECE` of them. A CRC-32 that does not match is found only at the end of the
    member, when every byte is read and any of them may be wrong: the file is refused.
    """
    parts: list[bytes] = []
    got = 0
    while got < _READ_BLOCK:
        try:
            piece = f.read(_READ_PIECE)
        except ZIP_ERRORS as exc:
            if "CRC" in str(exc):
                raise InputError(
                    f"{p}: log.bin fails its CRC-32 check: the file is damaged somewhere "
                    "inside and its samples cannot be trusted; copy it again from the device "
                    "or its original"
                ) from None
            what = " ".join(str(exc).split()) or type(exc).__name__
            stop = f"log.bin does not decompress after byte {offset + got} ({what})"
            return b"".join(parts), stop
        if not piece:
            break
        parts.append(piece)
        got += len(piece)
    return b"".join(parts), None


def _blocks(p: Path) -> Iterator[_Block | tuple[Any, ...]]:
    """The records of log.bin in blocks; last, ``("short", record, offset, separator)``.

    ``offset`` is that of the cut record (its header); a file that ends inside a header
    (fewer than 8 bytes) ends without the marker, as both libraries end silently there.
    A log.bin that stops decompressing ends with ``("damaged", record, offset, what)``
    after the whole records before the damage.
    """
    z, f = _open_log(p)
    with z, f:
        tail = b""
        offset = 0  # of `tail` in log.bin
        first = 0
        while True:
            chunk, damaged = _read_log(p, f, offset + len(tail))
            buf = tail + chunk if tail else chunk
            pos = _record_starts(buf)
            end = int(pos[-1]) if pos.size else 0  # start of the first incomplete record
            if pos.size > 1:
                yield _block(buf, pos[:-1], offset, first)
                first += pos.size - 1
            tail = buf[end:]
            offset += end
            if damaged is not None:
                yield ("damaged", first, offset, damaged)
                return
            if not chunk:
                if len(tail) >= 8:
                    yield ("short", first, offset, tail[0])
                return


def _record_starts(buf: bytes) -> np.ndarray:
    """Offsets of the whole records in `buf`, then that of the first incomplete one."""
    out = []
    pos = 0
    n = len(buf)
    append = out.append
    while pos + 8 <= n:
        stop = pos + 9 + (buf[pos + 6] | (buf[pos + 7] << 8))
        if stop > n:
            break
        append(pos)
        pos = stop
    append(pos)
    return np.asarray(out, dtype=np.int64)


def _block(buf: bytes, pos: np.ndarray, offset: int, first: int) -> _Block:
    data = np.frombuffer(buf, dtype=np.uint8)
    size = data[pos + 6].astype(np.int64) | (data[pos + 7].astype(np.int64) << 8)
    ts = (
        data[pos + 2].astype(np.int64)
        | (data[pos + 3].astype(np.int64) << 8)
        | (data[pos + 4].astype(np.int64) << 16)
        | (data[pos + 5].astype(np.int64) << 24)
    )
    chk = pos + 8 + size  # the checksum byte of each record
    bounds = np.empty(2 * pos.size, dtype=np.int64)
    bounds[0::2], bounds[1::2] = pos, chk
    xor = np.bitwise_xor.reduceat(data, bounds)[0::2]  # header and payload of each record
    ok = (~xor & 0xFF) == data[chk]
    return _Block(data, pos, offset, first, data[pos], data[pos + 1], ts, size, ok)


# --------------------------------------------------------------------------------------
# the walk: what each library makes of the records, as a sequence of operations


@dataclass
class _Act:
    """Consecutive sample-bearing activity records of one block."""

    block: _Block
    idx: np.ndarray  # record indices in the block
    rate: np.ndarray  # (k,) int64 sample rate of each record (as actfast: PARAMETERS)
    scale: np.ndarray  # (k,) float32 counts per g of each record (as actfast)
    n: np.ndarray  # (k,) int64 samples of each record


@dataclass
class _Fill:
    """Idle sleep as pygt3x fills it: `seconds` whole seconds from `start`."""

    start: float
    seconds: int
    values: np.ndarray  # (3,) raw int values of the last sample


def _walk(p: Path, mode: str, rate: int) -> Iterator[Any]:
    if mode == "actfast":
        return _walk_actfast(p)
    return _walk_pygt3x(p, rate)


def _walk_actfast(p: Path) -> Iterator[Any]:
    rate, scale = 30, np.float32(1.0 / 256.0)
    sleep = False
    for blk in _blocks(p):
        if isinstance(blk, tuple):
            kind, rec, off, sep = blk
            if kind == "damaged":
                yield ("damage", off, sep, True)
                return
            what = "unexpected end of file while reading record data"
            if sep != _SEPARATOR:
                what = f"invalid record separator 0x{sep:02x} at byte offset {off}"
            yield ("message", _actfast_error(rec, off + 8, what))
            yield ("damage", off, f"record {rec}: {what}", False)
            return
        bad = np.flatnonzero(blk.sep != _SEPARATOR)
        stop = int(bad[0]) if bad.size else len(blk.pos)
        special = np.flatnonzero(blk.type[:stop] == _PARAMETERS)
        rates = np.empty(stop, dtype=np.int64)
        scales = np.empty(stop, dtype=np.float32)
        cut = 0
        for i in [*special.tolist(), stop]:
            rates[cut:i], scales[cut:i] = rate, scale
            if i < stop:
                rate, scale, sleep = _parse_parameters(blk, i)
                yield ("sleep_mode", sleep)
            cut = i
        n = (blk.size[:stop] * 8) // 36
        act = np.flatnonzero((blk.type[:stop] == _ACTIVITY) & (n > 0))
        if act.size:
            _check_parameters(p, rates[act], scales[act])
            yield _Act(blk, act, rates[act], scales[act], n[act])
        if bad.size:
            i = int(bad[0])
            off = blk.offset + int(blk.pos[i])
            msg = f"invalid record separator 0x{int(blk.sep[i]):02x} at byte offset {off}"
            yield ("message", _actfast_error(blk.first + i, off + 8, msg))
            yield ("damage", off, f"record {blk.first + i}: {msg}", False)
            return


def _check_parameters(p: Path, rates: np.ndarray, scales: np.ndarray) -> None:
    """Refuse a sample rate or acceleration scale (PARAMETERS records) that is damage."""
    bad_rate = (rates < 1) | (rates > MAX_RATE_HZ)
    if bad_rate.any():
        raise InputError(
            f"{p}: log.bin's PARAMETERS record gives a sample rate of "
            f"{int(rates[np.argmax(bad_rate)])} Hz, not 1 to {MAX_RATE_HZ:g}; the file is "
            "damaged: re-export it from the device"
        )
    bad_scale = ~(np.isfinite(scales) & (scales > 0))
    if bad_scale.any():
        raise InputError(
            f"{p}: log.bin's PARAMETERS record gives an acceleration scale of "
            f"{float(scales[np.argmax(bad_scale)])!r}, not a positive number; the file is "
            "damaged: re-export it from the device"
        )


def _actfast_error(record: int, offset: int, what: str) -> str:
    return f"Failed to parse Actigraph GT3X file at record {record}, byte offset {offset}: {what}"


def _ssp_decode(value: int) -> float:
    """ActiGraph's float encoding (PARAMETERS): 24-bit fraction / 2**23 times 2**exponent."""
    if value == 0x007FFFFF:
        return float(np.finfo(np.float64).max)
    if value == 0x00800000:
        return -float(np.finfo(np.float64).max)
    exponent = (value >> 24) & 0xFF
    exponent = exponent - 256 if exponent & 0x80 else exponent
    significand = value & 0x00FFFFFF
    significand = significand - (1 << 24) if significand & 0x00800000 else significand
    return significand / 8388608.0 * 2.0**exponent


def _parse_parameters(blk: _Block, i: int) -> tuple[int, np.float32, bool]:
    """actfast's reading of one PARAMETERS record: rate, scale, sleep mode (defaults)."""
    rate, scale, sleep = 30, np.float32(1.0), False
    start = int(blk.pos[i]) + 8
    payload = blk.data[start : start + int(blk.size[i]) + 1].tobytes()  # + checksum byte
    for off in range(0, max(len(payload) - 1, 0), 8):
        if off + 8 > len(payload):
            break
        space = int.from_bytes(payload[off : off + 2], "little")
        ident = int.from_bytes(payload[off + 2 : off + 4], "little")
        value = int.from_bytes(payload[off + 4 : off + 8], "little")
        if (space, ident) == (1, 10):
            rate = value
        elif (space, ident) == (0, 55):
            with np.errstate(over="ignore"):  # beyond float32: inf, refused later
                scale = np.float32(_ssp_decode(value))
        elif (space, ident) == (1, 2):
            sleep = bool(value & 4)
    return rate, scale, sleep


def _walk_pygt3x(p: Path, rate: int) -> Iterator[Any]:
    """pygt3x's `FileReader._get_data_default`, for the files it reads without surprises."""
    activated: bool | None = None
    asleep: int | None = None  # timestamp of the pending 0x08
    dt_sleep = 0.0
    last_second: float | None = None
    last_values: np.ndarray | None = None
    last_event_ts: int | None = None
    last_sleep_ts = 0
    for blk in _blocks(p):
        if isinstance(blk, tuple):
            yield _damage_op(blk)
            break
        types, ts, size, ok = blk.type, blk.ts, blk.size, blk.ok
        last_event_ts = int(ts[-1])
        # records that do nothing in pygt3x: valid USB/empty activity, known and ignored
        interesting = ~ok | (types >= _PYGT3X_TYPES)
        interesting |= np.isin(types, (_EVENT, _PARAMETERS, _TEMPERATURE))
        interesting |= ((types == _ACTIVITY) | (types == _ACTIVITY3)) & (size != 1)
        act2 = (types == _ACTIVITY2) & ok & (size % 6 != 1) & (size > 0)
        interesting |= act2
        run: list[int] = []
        for i in np.flatnonzero(interesting).tolist():
            t = int(ts[i])
            if not ok[i]:
                yield ("message", f"Event checksum does not match at {t} .")
                continue
            typ = int(types[i])
            if typ >= _PYGT3X_TYPES:
                yield ("message", f"Unsupported event type {typ}")
                continue
            if typ == _ACTIVITY2:
                if int(size[i]) != 6 * rate:
                    raise FallbackNeeded(f"{p}: an ACTIVITY2 record of {int(size[i])} bytes")
                if last_sleep_ts - t > 0 or (last_second is not None and t <= last_second):
                    raise FallbackNeeded(f"{p}: seconds out of order at {t}")
                run.append(i)
                last_second = float(t)
                asleep = None
                continue
            if run:
                last_values = _last_values(blk, run[-1])
                yield _act_run(blk, run, rate)
                run = []
            if typ == _PARAMETERS:
                if int(size[i]) % 8:
                    raise FallbackNeeded(f"{p}: a PARAMETERS record of {int(size[i])} bytes")
                start = int(blk.pos[i]) + 8
                params = blk.data[start : start + int(size[i])].reshape(-1, 8)
                for row in params[params[:, 2] == 0x02]:
                    activated = bool(row[4] & 4)
                yield ("sleep_mode", bool(activated))
            elif typ == _EVENT:
                payload = blk.data[int(blk.pos[i]) + 8 : int(blk.pos[i]) + 8 + int(size[i])]
                code = payload.tobytes()
                if code == b"\x08":
                    if not activated or asleep is not None:
                        raise FallbackNeeded(f"{p}: unexpected idle-sleep start at {t}")
                    last_sleep_ts = t
                    dt_sleep = 0.0 if last_second is None else t - last_second
                    asleep = t
                elif code == b"\x09":
                    if asleep is None or last_values is None:
                        raise FallbackNeeded(f"{p}: unpaired idle-sleep end at {t}")
                    last_sleep_ts = t
                    fill = _fill(p, asleep - (dt_sleep - 1), t, last_values, last_second)
                    if fill is not None:
                        last_second = fill.start + fill.seconds - 1
                        yield fill
                    asleep = None
            else:  # temperature, ACTIVITY/ACTIVITY3 with samples
                raise FallbackNeeded(f"{p}: record type 0x{typ:02x} is read whole")
        if run:
            last_values = _last_values(blk, run[-1])
            yield _act_run(blk, run, rate)
    if asleep is not None:
        if last_values is None or last_event_ts is None:
            raise FallbackNeeded(f"{p}: idle sleep before any sample")
        fill = _fill(p, asleep - (dt_sleep - 1), last_event_ts, last_values, last_second)
        if fill is not None:
            yield fill


def _damage_op(marker: tuple[Any, ...]) -> tuple[str, int, str, bool]:
    """The ``("damage", offset, what, in the zip stream)`` op of `_blocks`' end marker."""
    kind, record, offset, detail = marker
    if kind == "damaged":
        return ("damage", offset, detail, True)
    return ("damage", offset, f"record {record}: a record cut short", False)


def _fill(
    p: Path, start: float, end: int, values: np.ndarray, last_second: float | None
) -> _Fill | None:
    seconds = max(0, math.ceil(end - start))
    if seconds <= 0:
        return None
    if seconds > _MAX_FILL_SECONDS:
        raise InputError(
            f"{p}: the log has an idle-sleep gap of {seconds / 86400:.0f} days from "
            f"{_when(start)}, to be filled with copies of the last sample: its times are "
            "damaged; copy the file again from the device or its original"
        )
    if last_second is not None and start <= last_second:
        raise FallbackNeeded(f"{p}: idle-sleep fill overlaps samples at {start}")
    return _Fill(float(start), seconds, values)


def _last_values(blk: _Block, i: int) -> np.ndarray:
    stop = int(blk.pos[i]) + 8 + int(blk.size[i])
    return blk.data[stop - 6 : stop].view("<i2").astype(np.int64)


def _act_run(blk: _Block, run: list[int], rate: int) -> _Act:
    k = len(run)
    return _Act(
        blk,
        np.asarray(run, dtype=np.int64),
        np.full(k, rate, dtype=np.int64),
        np.ones(k, dtype=np.float32),
        np.full(k, rate, dtype=np.int64),
    )


def _survey(p: Path, mode: str, info: Any) -> _Survey:
    """The header pass: samples (those `_in_time_order` keeps), imputed ranges, messages."""
    rate = 0 if info is None else int(info.sample_rate)
    out = _Survey(mode)
    order = TimeOrder(p, "log record")
    for op in _walk(p, mode, rate):
        if isinstance(op, _Act | _Fill):
            n = sum(_kept(order, t) for t in _op_times(op, mode, rate, _MAX_RUN))
            if isinstance(op, _Fill) and n:
                if out.imputed and out.imputed[-1][1] == out.n_samples:  # merge, as pygt3x
                    out.imputed[-1] = (out.imputed[-1][0], out.n_samples + n)
                else:
                    out.imputed.append((out.n_samples, out.n_samples + n))
            out.n_samples += n
        elif op[0] == "message":
            out.messages.append(op[1])
        elif op[0] == "damage":
            out.damage, out.undecodable = (op[1], op[2]), op[3]
        else:
            out.sleep_mode = op[1]
    out.repeated = order.dropped
    out.order = order
    return out


def check_log(p: Path) -> None:
    """Refuse a log.bin that the whole-file readers must not be given: a zip stream that
    does not decompress or fails its CRC-32 (actfast reads either without a word), a
    PARAMETERS record with a rate of 0 (actfast panics) or out-of-range values, records
    out of time order. One pass over the record headers, as `scan_gt3x` makes."""
    survey = _survey(p, "actfast", None)
    if survey.undecodable and survey.damage is not None:
        raise zip_damage(p, RuntimeError(survey.damage[1]))
    if survey.n_samples == 0:  # as pygt3x reads it: an idle-sleep fill of damaged length
        try:
            info_text, calibration, _, _ = _read_zip_texts(p)
            _survey(p, "pygt3x", _pygt3x_info(p, info_text, calibration))
        except FallbackNeeded:
            pass


def _kept(order: Any, time: np.ndarray) -> int:
    keep = order.keep(time)
    return int(time.size if keep is None else np.count_nonzero(keep))


def _warn_damage(p: Path, survey: _Survey, log_size: int, fs: float) -> None:
    """The warnings of a log.bin whose data end early, or with repeated times."""
    survey.order.warn(fs)
    if survey.damage is None:
        return
    at, what = survey.damage
    lost = max(log_size - at, 0)
    share = f", {100 * lost / log_size:.0f}% of the log" if log_size else ""
    warnings.warn(
        f"{p}: log.bin is damaged at byte {at} ({what}); the records after it "
        f"({lost} bytes{share}) are lost",
        AccelcalWarning,
        stacklevel=3,
    )


def _in_time_order(
    p: Path, pieces: Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The pieces without the samples whose time repeats (as `_survey` counted them)."""
    order = TimeOrder(p, "log record")
    for time, acc, imputed in pieces:
        keep = order.keep(time)
        yield (time, acc, imputed) if keep is None else (time[keep], acc[keep], imputed[keep])


# --------------------------------------------------------------------------------------
# decoding


def _parts(op: _Act | _Fill, rate: int, run: int) -> Iterator[slice]:
    """The records (of an `_Act`) or seconds (of a `_Fill`) decoded together."""
    if isinstance(op, _Act):
        total, step = len(op.idx), run
    else:
        total, step = op.seconds, max(1, _FILL_SECONDS * 30 // max(rate, 1))
    for a in range(0, total, step):
        yield slice(a, min(a + step, total))


def _op_times(op: _Act | _Fill, mode: str, rate: int, run: int) -> Iterator[np.ndarray]:
    """The sample times (s) of each part of `op`, as `_pieces` gives them."""
    for part in _parts(op, rate, run):
        if isinstance(op, _Fill):
            yield _fill_time(op, part, rate)
        elif mode == "actfast":
            yield _activity_time(op, part)
        else:
            yield _activity2_time(op, part, rate)


def _pieces(
    ops: Iterator[Any], mode: str, rate: int, acc_scale: float, run: int
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(time (m,) s, acc (m, 3) g, imputed (m,) bool) per run of records or fill."""
    for op in ops:
        if isinstance(op, _Act):
            for part in _parts(op, rate, run):
                if mode == "actfast":
                    yield _activity_time(op, part), _decode_activity(op, part), _none(op, part)
                else:
                    time = _activity2_time(op, part, rate)
                    yield time, _decode_activity2(op, part, rate, acc_scale), _none(op, part)
        elif isinstance(op, _Fill):
            for part in _parts(op, rate, run):
                time = _fill_time(op, part, rate)
                acc = np.broadcast_to(op.values / acc_scale, (time.size, 3))
                yield time, acc, np.ones(time.size, dtype=bool)


def _none(op: _Act, part: slice) -> np.ndarray:
    return np.zeros(int(op.n[part].sum()), dtype=bool)


def _fill_time(op: _Fill, part: slice, rate: int) -> np.ndarray:
    sec = op.start + np.arange(part.start, part.stop, dtype=np.float64)
    return (sec[:, None] + np.arange(rate) / rate).reshape(-1)


def _activity_time(op: _Act, part: slice) -> np.ndarray:
    """actfast's times: sample i of a record at ``t * 1e9 + (1e9 // rate) * i`` ns (u32)."""
    idx, n, rate = op.idx[part], op.n[part], op.rate[part]
    step = (1_000_000_000 // rate).astype(np.uint32)
    start = op.block.ts[idx] * 1_000_000_000
    if np.all(n == n[0]):
        offs = step[:, None] * np.arange(int(n[0]), dtype=np.uint32)[None, :]
        t_ns = (start[:, None] + offs.astype(np.int64)).reshape(-1)
    else:
        rec = np.repeat(np.arange(idx.size), n)
        i = (np.arange(rec.size) - np.repeat(np.cumsum(n) - n, n)).astype(np.uint32)
        t_ns = start[rec] + (step[rec] * i).astype(np.int64)
    time = t_ns.astype(np.float64)
    time /= 1e9
    return time


def _activity2_time(op: _Act, part: slice, rate: int) -> np.ndarray:
    sec = op.block.ts[op.idx[part]].astype(np.float64)
    return (sec[:, None] + np.arange(rate) / rate).reshape(-1)


def _gather(blk: _Block, idx: np.ndarray, nbytes: int) -> np.ndarray:
    """(k, nbytes) uint8: the first `nbytes` payload bytes of records `idx`."""
    at = (blk.pos[idx] + 8)[:, None] + np.arange(nbytes)[None, :]
    return blk.data[np.minimum(at, blk.data.size - 1)]


def _decode_activity(op: _Act, part: slice) -> np.ndarray:
    """(m, 3) g of the records `part` of `op`, in file order."""
    idx, n, scale = op.idx[part], op.n[part], op.scale[part]
    accs: list[tuple[np.ndarray, np.ndarray]] = []
    for m in np.unique(n).tolist():  # records of one length decode together
        sel = n == m
        nbytes = -(-m * 9 // 2)  # 36 bits per sample
        raw = _gather(op.block, idx[sel], nbytes + (-nbytes % 3)).astype(np.int32)
        b0, b1, b2 = raw[:, 0::3], raw[:, 1::3], raw[:, 2::3]
        v = np.empty((raw.shape[0], 2 * b0.shape[1]), dtype=np.int32)
        v[:, 0::2] = (b0 << 4) | (b1 >> 4)
        v[:, 1::2] = ((b1 & 0x0F) << 8) | b2
        v = v[:, : 3 * m]
        v[v > 2047] -= 4096
        yxz = v.reshape(-1, m, 3).astype(np.float32)
        acc = np.empty_like(yxz)
        s = scale[sel][:, None]
        np.divide(yxz[:, :, 1], s, out=acc[:, :, 0])
        np.divide(yxz[:, :, 0], s, out=acc[:, :, 1])
        np.divide(yxz[:, :, 2], s, out=acc[:, :, 2])
        accs.append((np.flatnonzero(sel), acc))
    if len(accs) == 1:
        acc = accs[0][1].reshape(-1, 3)
    else:  # back to file order
        starts = np.concatenate([[0], np.cumsum(n)[:-1]])
        acc = np.empty((int(n.sum()), 3), dtype=np.float32)
        for rows, a in accs:
            dest = (starts[rows][:, None] + np.arange(a.shape[1])[None, :]).reshape(-1)
            acc[dest] = a.reshape(-1, 3)
    return acc.astype(np.float64)


def _decode_activity2(op: _Act, part: slice, rate: int, acc_scale: float) -> np.ndarray:
    """(m, 3) g of the ACTIVITY2 records `part` of `op`."""
    raw = _gather(op.block, op.idx[part], 6 * rate)
    return raw.view("<i2").reshape(-1, 3).astype(np.float64) / acc_scale


def _rechunk(
    pieces: Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]],
    size: int,
    fs: float,
    units: str,
    scale: float,
    meta: dict[str, Any],
) -> Iterator[Recording]:
    """Cut the decoded pieces into chunks of exactly `size` samples (the last: fewer)."""
    start = 0
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    have = 0

    def emit() -> Recording:
        nonlocal start
        if len(parts) == 1:
            time, acc, imputed = parts[0]
        else:
            time, acc, imputed = (np.concatenate(c) for c in zip(*parts, strict=True))
        acc = np.ascontiguousarray(acc * scale if scale != 1.0 else acc)
        rec = Recording(
            acc=acc,
            fs=fs,
            units=units,
            time=time,
            metadata={**meta, "chunk_start": start, "imputed_ranges": _ranges_of(imputed)},
        )
        start += len(time)
        return rec

    for time, acc, imputed in pieces:
        pos = 0
        m = len(time)
        while pos < m:
            take = min(size - have, m - pos)
            parts.append((time[pos : pos + take], acc[pos : pos + take], imputed[pos : pos + take]))
            have += take
            pos += take
            if have == size:
                yield emit()
                parts, have = [], 0
    if have:
        yield emit()
