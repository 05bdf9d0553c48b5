"""ActiGraph log.bin: its records, read in blocks, and what each library makes of them.

`accelcal.io.gt3x` (the chunked .gt3x reader) sits on top: this module reads ``log.bin``
through `zipfile`'s decompressing reader a block of records at a time (`_blocks`: separator,
type, Unix second, payload size, payload and checksum of each record as arrays) and turns
the records into a sequence of operations (`_walk`): runs of sample-bearing activity records
(`_Act`), idle-sleep fills (`_Fill`) and ``("message" | "damage" | "sleep_mode", ...)``
tuples, as actfast (``"actfast"``) or pygt3x (``"pygt3x"``) reads the same records. What
cannot be reproduced exactly raises `FallbackNeeded`.
"""

from __future__ import annotations

import math
import struct
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from .._errors import InputError
from .._kernel_path import kernels as _kernels
from ._readers import MAX_RATE_HZ, _when

__all__ = ["ZIP_ERRORS", "FallbackNeeded", "zip_damage"]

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
_MAX_FILL_SECONDS = 100 * 86400  # a longer idle sleep is a damaged time, not a device asleep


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


def _blocks(p: Path, compiled: bool = False) -> Iterator[_Block | tuple[Any, ...]]:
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
            pos = _record_starts_compiled(buf) if compiled else _record_starts(buf)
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


def _record_starts_compiled(buf: bytes) -> np.ndarray:
    """`_record_starts` in `accelcal._kernels.gt3x_starts`, the same offsets."""
    out = np.empty(len(buf) // 9 + 1, dtype=np.int64)
    return out[: _kernels.gt3x_starts(buf, out)]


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


def _walk(p: Path, mode: str, rate: int, compiled: bool = False) -> Iterator[Any]:
    """The operations of log.bin as `mode` reads it; the records found by the compiled
    `_record_starts_compiled` when `compiled`."""
    if mode == "actfast":
        return _walk_actfast(p, compiled)
    return _walk_pygt3x(p, rate, compiled)


def _walk_actfast(p: Path, compiled: bool = False) -> Iterator[Any]:
    rate, scale = 30, np.float32(1.0 / 256.0)
    sleep = False
    for blk in _blocks(p, compiled):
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
        size = blk.size[:stop]
        act2 = (blk.type[:stop] == _ACTIVITY2) & blk.ok[:stop] & (size > 0) & (size % 6 == 0)
        if act2.any():  # int16 x, y, z: the samples of each second as pygt3x reads them
            yield ("activity2", size[act2] // 6)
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


@dataclass
class _Pygt3xWalk:
    """pygt3x's `FileReader._get_data_default` as a state machine over the records, for the
    files it reads without surprises (anything else is `FallbackNeeded`)."""

    p: Path
    rate: int
    activated: bool | None = None
    asleep: int | None = None  # timestamp of the pending 0x08
    dt_sleep: float = 0.0
    last_second: float | None = None
    last_values: np.ndarray | None = None
    last_event_ts: int | None = None
    last_sleep_ts: int = 0

    def block(self, blk: _Block) -> Iterator[Any]:
        """The operations of the records of one block."""
        self.last_event_ts = int(blk.ts[-1])
        run: list[int] = []
        for i in np.flatnonzero(_pygt3x_interesting(blk)).tolist():
            t, typ = int(blk.ts[i]), int(blk.type[i])
            if not blk.ok[i]:
                yield ("message", f"Event checksum does not match at {t} .")
            elif typ >= _PYGT3X_TYPES:
                yield ("message", f"Unsupported event type {typ}")
            elif typ == _ACTIVITY2:
                self.second(int(blk.size[i]), t)
                run.append(i)
            else:
                if run:
                    yield self.run(blk, run)
                    run = []
                yield from self.other(blk, i, t, typ)
        if run:
            yield self.run(blk, run)

    def second(self, size: int, t: int) -> None:
        """An ACTIVITY2 record (one second of samples) at `t`."""
        if size != 6 * self.rate:
            raise FallbackNeeded(f"{self.p}: an ACTIVITY2 record of {size} bytes")
        if self.last_sleep_ts - t > 0 or (self.last_second is not None and t <= self.last_second):
            raise FallbackNeeded(f"{self.p}: seconds out of order at {t}")
        self.last_second = float(t)
        self.asleep = None

    def run(self, blk: _Block, run: list[int]) -> _Act:
        self.last_values = _last_values(blk, run[-1])
        return _act_run(blk, run, self.rate)

    def other(self, blk: _Block, i: int, t: int, typ: int) -> Iterator[Any]:
        """A PARAMETERS or EVENT record; any other type is read whole."""
        size, start = int(blk.size[i]), int(blk.pos[i]) + 8
        if typ == _PARAMETERS:
            if size % 8:
                raise FallbackNeeded(f"{self.p}: a PARAMETERS record of {size} bytes")
            params = blk.data[start : start + size].reshape(-1, 8)
            for row in params[params[:, 2] == 0x02]:
                self.activated = bool(row[4] & 4)
            yield ("sleep_mode", bool(self.activated))
        elif typ == _EVENT:
            yield from self.event(blk.data[start : start + size].tobytes(), t)
        else:  # temperature, ACTIVITY/ACTIVITY3 with samples
            raise FallbackNeeded(f"{self.p}: record type 0x{typ:02x} is read whole")

    def event(self, code: bytes, t: int) -> Iterator[_Fill]:
        """Idle sleep: 0x08 starts it, 0x09 ends it with a fill."""
        if code == b"\x08":
            if not self.activated or self.asleep is not None:
                raise FallbackNeeded(f"{self.p}: unexpected idle-sleep start at {t}")
            self.last_sleep_ts = t
            self.dt_sleep = 0.0 if self.last_second is None else t - self.last_second
            self.asleep = t
        elif code == b"\x09":
            if self.asleep is None or self.last_values is None:
                raise FallbackNeeded(f"{self.p}: unpaired idle-sleep end at {t}")
            self.last_sleep_ts = t
            fill = self.fill(t)
            if fill is not None:
                self.last_second = fill.start + fill.seconds - 1
                yield fill
            self.asleep = None

    def fill(self, end: int) -> _Fill | None:
        assert self.asleep is not None and self.last_values is not None
        start = self.asleep - (self.dt_sleep - 1)
        return _fill(self.p, start, end, self.last_values, self.last_second)

    def end(self) -> Iterator[_Fill]:
        """A file that ends asleep: filled up to its last record."""
        if self.asleep is None:
            return
        if self.last_values is None or self.last_event_ts is None:
            raise FallbackNeeded(f"{self.p}: idle sleep before any sample")
        fill = self.fill(self.last_event_ts)
        if fill is not None:
            yield fill


def _pygt3x_interesting(blk: _Block) -> np.ndarray:
    """(k,) bool: the records that do something in pygt3x (not a valid USB or empty
    activity record, known and ignored)."""
    types, size, ok = blk.type, blk.size, blk.ok
    interesting = ~ok | (types >= _PYGT3X_TYPES)
    interesting |= np.isin(types, (_EVENT, _PARAMETERS, _TEMPERATURE))
    interesting |= ((types == _ACTIVITY) | (types == _ACTIVITY3)) & (size != 1)
    interesting |= (types == _ACTIVITY2) & ok & (size % 6 != 1) & (size > 0)
    return interesting


def _walk_pygt3x(p: Path, rate: int, compiled: bool = False) -> Iterator[Any]:
    """The operations of log.bin as pygt3x reads it."""
    walk = _Pygt3xWalk(p, rate)
    for blk in _blocks(p, compiled):
        if isinstance(blk, tuple):
            yield _damage_op(blk)
            break
        yield from walk.block(blk)
    yield from walk.end()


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

