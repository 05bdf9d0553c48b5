"""Chunked reader for Axivity .cwa files (AX3/AX6), with memory bounded by the chunk.

`scan_cwa` returns a `RecordingStream`: every pass (each call of ``open_chunks``) reads the
file again from the first data block, a batch of 512-byte blocks at a time, and yields
`Recording` chunks of at most `chunk_size` samples. Memory is proportional to the chunk,
not to the file: a week at 100 Hz (~60 M samples, 1.2 GB of decoded arrays) is read in
pieces of a few MB.

The decoding follows the Open Movement format (``cwa.h``; see
``shared/notes/device-formats.md``) and reproduces actfast's whole-file reader sample by
sample, so that `accelcal.io.devices.scan_device` (this reader) and
`accelcal.io.devices.read_device` (actfast) agree:

- samples: packed (one u32: three 10-bit signed fields and a 2-bit exponent) or unpacked
  (int16 per axis); 3, 6 or 9 axes, of which only the accelerometer is kept (6-/9-axis
  blocks store the gyroscope first). The scale is ``1 / 2**(8 + A)`` g with ``A`` the top
  three bits of the block's ``lightScale`` word (AX6: 1/2048 g at +-16 g);
- the format parameters (packing, axes, scale, rate, fractional-time format) are those of
  the first valid block, as actfast does;
- time: the block's RTC timestamp, plus its 15-bit fraction of a second, is the time of
  sample ``timestampOffset`` (corrected for the fraction, ``+ (frac * f) >> 16``); samples
  inside a block are spaced at the nominal rate from there. Integer nanoseconds, then
  float64 seconds since the epoch (device clock read as UTC), exactly as actfast;
- temperature: once per block, ``(raw & 0x3FF) * 75 / 256 - 50`` degC at the time of the
  block's first sample, linearly interpolated onto the samples (ends held), as
  `accelcal.io.devices` does for the whole file;
- corrupt blocks (no "AX" magic, a 16-bit word sum of the block that is not 0, or a
  timestamp that is not a date) are skipped; their number is
  ``metadata["corrupt_blocks"]`` and one `AccelcalWarning` says how many, when the stream
  is opened.
- time that repeats (`accelcal.io._readers.TimeOrder`): each block carries its own
  timestamp, so a block whose samples lie in time already read is a copy (a file appended
  to itself, blocks written twice) and its samples are dropped, counted in
  ``metadata["repeated_samples_dropped"]`` with one warning; the copy holds nothing the
  recording lacks, so dropping it loses nothing. A block before the first sample means the
  blocks are out of order (reversed, shuffled), not copied: the file is refused, since
  sorting them would be guessing. `read_device` applies the same rule to actfast's samples.

Opening the stream makes one quick pass over the file (block headers and checksums only,
in batches) to count the samples exactly (`RecordingStream.n_samples`) and the corrupt
blocks; the samples are decoded on iteration.

Two decoders do this. The compiled one (`accelcal._kernels`: ``cwa_check``, ``cwa_times``,
``cwa_decode``) reads every file whose valid blocks run forward in time, which is every
file a device writes, corrupt blocks or not: it checks and decodes batches of 8192 blocks on
the kernel threads straight into each chunk's arrays (acceleration in float32 when in g:
the counts times a power of two, exact), with no Python per block. The numpy decoder, the
reference it is tested against sample for sample (``tests/test_io_compiled.py``), reads
the others (blocks written twice, out of order, or without samples).

For the still detector the compiled decoder goes one step further (``cwa_stats``,
`_native_blocks`): it sums each detector block straight from the file's bytes (mean,
squared deviations, extremes, first and last time, mean temperature), with no float32
copy of the samples and no per-sample time or temperature in memory, on the kernel threads;
``RecordingStream.open_chunks.blocks(size)`` offers it, and the detector's table is the
one the chunks would give, to the bit (``tests/test_io_compiled.py``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from .._blocks import in_parts
from .._clock import mark_local, zone_of_minutes
from .._errors import InputError
from .._hints import message_of
from .._kernel_path import kernels as _kernels
from ..recording import Recording, RecordingStream
from ._readers import (
    ScanStart,
    TimeOrder,
    _Piece,
    _rechunk,
    _seconds,
    _with_temperature,
    in_time_order,
    note_repeats,
    warn,
)

__all__ = ["BLOCK_DTYPE", "scan_cwa"]

HEADER_SIZE = 1024
BLOCK_SIZE = 512
_DATA_MAGIC = 0x5841  # "AX"
_MAX_BATCH_BLOCKS = 2000
_MIN_BATCH_BLOCKS = 8

#: One 512-byte data block (``OM_READER_DATA_PACKET``), little-endian, packed.
BLOCK_DTYPE = np.dtype(
    [
        ("magic", "<u2"),
        ("length", "<u2"),
        ("fractional", "<u2"),
        ("session_id", "<u4"),
        ("sequence_id", "<u4"),
        ("timestamp", "<u4"),
        ("light_scale", "<u2"),
        ("temperature", "<u2"),
        ("events", "u1"),
        ("battery", "u1"),
        ("rate", "u1"),
        ("axes_bps", "u1"),
        ("timestamp_offset", "<i2"),
        ("sample_count", "<u2"),
        ("samples", "V480"),
        ("checksum", "<u2"),
    ]
)
assert BLOCK_DTYPE.itemsize == BLOCK_SIZE


@dataclass(frozen=True)
class _Params:
    """Format parameters, from the first valid block (constant for the recording)."""

    num_axes: int
    packed: bool
    accel_scale: float
    nanos_per_sample: int
    fractional_format: bool

    @property
    def bytes_per_sample(self) -> int:
        return 4 if self.packed else 2 * self.num_axes

    @property
    def max_samples(self) -> int:
        return 480 // self.bytes_per_sample

    @property
    def freq(self) -> int:
        return 1_000_000_000 // max(self.nanos_per_sample, 1)


# --------------------------------------------------------------------------------------
# public API


def scan_cwa(
    path: Any, *, chunk_size: int = 1_000_000, units: str | None = None
) -> RecordingStream:
    """Open an Axivity .cwa file for reading in chunks of at most `chunk_size` samples.

    Parameters
    ----------
    path : str or Path
        An Axivity AX3 or AX6 .cwa file.
    chunk_size : int
        Samples per chunk (the last one may be shorter). Memory while iterating is a few
        times the chunk's arrays, whatever the length of the file.
    units : {"g", "m/s^2"}, optional
        Units of the acceleration; default g.

    Returns
    -------
    RecordingStream
        ``n_samples`` is exact; ``metadata`` has the keys of `accelcal.io.devices`'s .cwa
        reader (``path``, ``format``, ``reader``, ``device``, ``serial``, ``firmware``,
        ``session_id``, ``range_g``, ``has_gyro``, ``sample_rate``, ``corrupt_blocks``,
        ``imputed_ranges``, ``annotation`` when set, ``time_is_local`` (block times are the
        device clock, read as UTC) and ``zone`` (``+HH:MM``) when the header's time zone
        field states one, not -1). Each chunk's metadata adds
        ``chunk_start``, the index of its first sample in the whole recording.

    Raises
    ------
    InputError
        The file is missing, is not a .cwa file, or holds no valid data block.
    """
    # the compiled decoder where the extension is built (and ACCELCAL_KERNELS allows it)
    return _scan(ScanStart.of(path, chunk_size, units), native=hasattr(_kernels, "cwa_decode"))


def _scan(start: ScanStart, *, native: bool) -> RecordingStream:
    """`scan_cwa` with the compiled decoder (`native`) or the numpy one, its reference.

    The compiled decoder reads files whose valid blocks run forward in time (every file a
    device writes, with or without corrupt blocks); the others (blocks written twice, out
    of order, of a layout it does not decode) go to the numpy decoder.
    """
    p = start.path
    header = _read_header(p)
    survey = _survey_native(p) if native else _survey(p)
    params, n_samples, corrupt, order = survey[:4]
    if params is None or n_samples == 0:
        raise InputError(f"{p}: the Axivity file holds no accelerometer samples")
    native = native and survey[4] and (params.packed or params.num_axes >= 3)
    meta = _metadata(p, header, params, corrupt, native)
    fs = meta["sample_rate"]
    if corrupt:
        warn(f"{p}: {corrupt} corrupt blocks skipped (bad checksum or header); their samples "
             "are missing", "corrupt-data", "copy the file again from the device")
    note_repeats(order, fs, meta)
    rng = header["gyro_range_dps"]
    gyro_scale = 1.0 if rng is None else rng / 32768.0

    def open_chunks() -> Iterator[Recording]:
        if native:
            return _native_chunks(p, params, start, meta, n_samples, gyro_scale)
        batch = start.batch(params.max_samples, _MIN_BATCH_BLOCKS, _MAX_BATCH_BLOCKS)
        decoded = _decode(p, params, batch, gyro_scale=gyro_scale)
        pieces = _with_temperature(in_time_order(p, "data block", decoded))
        return _rechunk(pieces, start.size, fs, start.units, start.scale, meta, n_samples)

    if native and start.scale == 1.0 and hasattr(_kernels, "cwa_stats"):
        # the still detector's pass: block sums straight from the blocks (`_native_blocks`)
        open_chunks.blocks = lambda size: _native_blocks(p, params, meta, n_samples, size)
    return RecordingStream(
        open_chunks=open_chunks, fs=fs, units=start.units, metadata=meta, n_samples=n_samples
    )


def _gyro_meta(header: dict[str, Any], params: _Params) -> dict[str, Any]:
    """An AX6's gyroscope: in deg/s when the header gives its range, else raw counts."""
    if params.packed or params.num_axes < 6:
        return {}
    rng = header["gyro_range_dps"]
    return {"gyro_units": "counts"} if rng is None else {"gyro_units": "deg/s",
                                                        "gyro_range_dps": rng}


def _metadata(p: Path, header: dict[str, Any], params: _Params, corrupt: int,
              native: bool = False) -> dict[str, Any]:
    """The metadata keys and values of `accelcal.io.devices`'s actfast .cwa path."""
    fs = _rate_hz(header["rate_code"])
    if not (math.isfinite(fs) and fs > 0) or header["rate_code"] & 0x0F == 0:
        fs = 1e9 / params.nanos_per_sample
    meta: dict[str, Any] = {
        "path": str(p),
        "reader": f"accelcal.io.cwa ({'compiled' if native else 'numpy'})",
        "corrupt_blocks": corrupt,
        "imputed_ranges": [],
        "format": "Axivity CWA",
        "device": f"Axivity {header['hardware_type']}",
        "serial": str(header["device_id"]),
        "firmware": str(header["firmware"]),
        "session_id": str(header["session_id"]),
        "range_g": float(16 >> (header["rate_code"] >> 6)),
        "has_gyro": (not params.packed) and params.num_axes >= 6,
        **_gyro_meta(header, params),
    }
    if header["annotation"]:
        meta["annotation"] = header["annotation"]
    meta["sample_rate"] = fs
    return mark_local(meta, zone_of_minutes(header["time_zone"]))


# --------------------------------------------------------------------------------------
# header and block validity


def _rate_hz(code: int) -> float:
    return 3200.0 / 2.0 ** (15 - (code & 0x0F))


def _nanos_per_sample(code: int) -> int:
    shift = 15 - (code & 0x0F)
    return 312_500 << shift if shift >= 0 else 312_500 >> -shift


def _read_header(p: Path) -> dict[str, Any]:
    try:
        with p.open("rb") as f:
            head = f.read(HEADER_SIZE)
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror}") from None
    if len(head) < HEADER_SIZE or head[:2] != b"MD":
        raise InputError(f"{p}: not an Axivity .cwa file (no 1024-byte 'MD' header)")
    hw = head[4]
    lower = int.from_bytes(head[5:7], "little")
    upper = int.from_bytes(head[11:13], "little")
    upper = 0 if upper == 0xFFFF else upper
    annotation = head[64:512]
    for stop in (b"\x00", b"\xff"):
        annotation = annotation.split(stop, 1)[0]
    try:
        text = annotation.decode("utf-8").strip()
    except UnicodeDecodeError:
        text = ""
    return {
        "hardware_type": "AX6" if hw == 0x64 else "AX3" if hw in (0x00, 0xFF, 0x17) else "Unknown",
        "device_id": (upper << 16) | lower,
        "session_id": int.from_bytes(head[7:11], "little"),
        "rate_code": head[36],
        "gyro_range_dps": _gyro_range(head[35]),
        "firmware": head[41],
        "time_zone": int.from_bytes(head[42:44], "little", signed=True),  # minutes, -1 unknown
        "annotation": text,
    }


def _gyro_range(code: int) -> float | None:
    """The AX6 gyroscope's range in deg/s from the header's sensor configuration byte
    (8000 / 2**n deg/s, n in its low bits: 5 gives 250), None where it is not set."""
    n = code & 0x0F
    return None if code in (0x00, 0xFF) or not 1 <= n <= 5 else float(8000 >> n)


def _epoch_seconds(packed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Packed RTC timestamps -> (seconds since 1970 as int64, valid date mask)."""
    v = packed.astype(np.int64)
    year = ((v >> 26) & 0x3F) + 2000
    month = (v >> 22) & 0x0F
    day = (v >> 17) & 0x1F
    hour = (v >> 12) & 0x1F
    minute = (v >> 6) & 0x3F
    second = v & 0x3F
    leap = (year % 4 == 0) & ((year % 100 != 0) | (year % 400 == 0))
    dim = np.array([31, 31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31])[month.clip(0, 12)]
    dim = dim + ((month == 2) & leap)
    ok = (
        (month >= 1)
        & (month <= 12)
        & (day >= 1)
        & (day <= dim)
        & (hour < 24)
        & (minute < 60)
        & (second < 60)
    )
    # days from civil (H. Hinnant); year >= 2000 so no negative eras
    y = year - (month <= 2)
    era = y // 400
    yoe = y - era * 400
    mp = np.where(month > 2, month - 3, month + 9)
    doy = (153 * mp + 2) // 5 + day - 1
    doe = yoe * 365 + yoe // 4 - yoe // 100 + doy
    days = era * 146097 + doe - 719468
    return days * 86400 + hour * 3600 + minute * 60 + second, ok


def _valid(raw: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """Blocks with the "AX" magic, a zero word sum (or rate code 0) and a real date."""
    words = raw.view("<u2").reshape(-1, BLOCK_SIZE // 2)
    summed = words.sum(axis=1, dtype=np.uint32) & 0xFFFF
    ok = (blocks["magic"] == _DATA_MAGIC) & ((summed == 0) | (blocks["rate"] == 0))
    return ok & _epoch_seconds(blocks["timestamp"])[1]


def _params_of(block: np.void) -> _Params:
    axes_bps = int(block["axes_bps"])
    packed = (axes_bps & 0x0F) == 0
    num_axes = (axes_bps >> 4) & 0x0F
    if (not packed and (axes_bps & 0x0F) != 2) or (not packed and num_axes == 0):
        raise InputError(f"unsupported numAxesBPS 0x{axes_bps:02x} (need packed or 16-bit)")
    return _Params(
        num_axes=num_axes,
        packed=packed,
        accel_scale=1.0 / float(1 << (8 + ((int(block["light_scale"]) >> 13) & 0x07))),
        nanos_per_sample=_nanos_per_sample(int(block["rate"])),
        fractional_format=bool(int(block["fractional"]) & 0x8000),
    )


def _batches(p: Path, n_blocks: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(raw (k, 512) uint8, structured view) per batch; the buffer is reused."""
    buf = np.empty(n_blocks * BLOCK_SIZE, dtype=np.uint8)
    with p.open("rb") as f:
        f.seek(HEADER_SIZE)
        while True:
            got = _readinto(f, buf)
            k = got // BLOCK_SIZE  # a partial last block is ignored, as actfast does
            if k == 0:
                return
            raw = buf[: k * BLOCK_SIZE].reshape(k, BLOCK_SIZE)
            yield raw, raw.reshape(-1).view(BLOCK_DTYPE)
            if got < buf.size:
                return


def _readinto(f: BinaryIO, buf: np.ndarray) -> int:
    view = memoryview(buf)
    got = 0
    while got < buf.size:
        n = f.readinto(view[got:])
        if not n:
            break
        got += n
    return got


def _survey(p: Path) -> tuple[_Params | None, int, int, Any]:
    """One pass over the block headers: format parameters, the samples `in_time_order`
    keeps, corrupt blocks, and the `TimeOrder` of the pass (for its warning)."""
    params: _Params | None = None
    n_samples = 0
    corrupt = 0
    order = TimeOrder(p, "data block")
    for raw, blocks in _batches(p, _MAX_BATCH_BLOCKS):
        ok = _valid(raw, blocks)
        corrupt += int(np.count_nonzero(~ok))
        if params is None and ok.any():
            try:
                params = _params_of(blocks[int(np.argmax(ok))])
            except InputError as exc:
                raise InputError(f"{p}: " + message_of(exc)) from None
        if params is not None and ok.any():
            n_samples += _kept(order, blocks[ok], params)
    return params, n_samples, corrupt, order


def _kept(order: Any, blocks: np.ndarray, params: _Params) -> int:
    """The samples of `blocks` that `in_time_order` keeps (blocks in order: all of them)."""
    counts = np.minimum(blocks["sample_count"].astype(np.int64), params.max_samples)
    first = _first_ns(blocks, params)
    has = counts > 0
    last = first[has] + (counts[has] - 1) * params.nanos_per_sample
    if order.advance(_seconds(first[has]), _seconds(last), int(counts.sum())):
        return int(counts.sum())
    time = _seconds(_flat(_slots_ns(first, params), _present(blocks, params)))
    keep = order.keep(time)
    return time.size if keep is None else int(np.count_nonzero(keep))


# --------------------------------------------------------------------------------------
# decoding


def _first_ns(blocks: np.ndarray, params: _Params) -> np.ndarray:
    """(k,) int64 ns of each block's sample 0."""
    sec, _ = _epoch_seconds(blocks["timestamp"])
    return _first_ns_of(sec, blocks["timestamp_offset"], blocks["fractional"], params)


def _first_ns_of(sec: np.ndarray, offset: np.ndarray, fractional: np.ndarray,
                 params: _Params) -> np.ndarray:
    """(k,) int64 ns of sample 0 of blocks with RTC seconds `sec`, `timestampOffset` and
    `deviceFractional` fields."""
    nps = params.nanos_per_sample
    shift = offset.astype(np.int64)
    origin = sec * 1_000_000_000
    if params.fractional_format:
        frac = (fractional.astype(np.int64) & 0x7FFF) << 1
        shift = shift + ((frac * params.freq) >> 16)
        origin = origin + ((frac * 1_000_000_000) >> 16)
    return origin - shift * nps


def _slots_ns(first: np.ndarray, params: _Params) -> np.ndarray:
    """(k, max_samples) int64 ns of every sample slot of blocks starting at `first`."""
    steps = np.arange(params.max_samples, dtype=np.int64) * params.nanos_per_sample
    return first[:, None] + steps[None, :]


def _present(blocks: np.ndarray, params: _Params) -> np.ndarray | None:
    """(k, max_samples) bool: the slots each block fills (None: all of them)."""
    maxs = params.max_samples
    counts = np.minimum(blocks["sample_count"].astype(np.int64), maxs)
    if np.all(counts == maxs):
        return None
    return np.arange(maxs)[None, :] < counts[:, None]


def _flat(a: np.ndarray, present: np.ndarray | None) -> np.ndarray:
    """The samples of per-slot array `a` (k, max_samples, ...) that blocks hold, in order."""
    return a.reshape(-1, *a.shape[2:]) if present is None else a[present]


def _decode(p: Path, params: _Params, batch_blocks: int, *,
            gyro_scale: float = 1.0) -> Iterator[_Piece]:
    maxs = params.max_samples
    for raw, blocks in _batches(p, batch_blocks):
        ok = _valid(raw, blocks)
        if not ok.any():
            continue
        if not ok.all():
            raw, blocks = raw[ok], blocks[ok]
        k = raw.shape[0]
        gyro = None
        first = _first_ns(blocks, params)
        t_ns = _slots_ns(first, params)

        data = np.ascontiguousarray(raw[:, 30 : 30 + maxs * params.bytes_per_sample])
        if params.packed:
            # eezzzzzz zzzzyyyy yyyyyyxx xxxxxxxx: shift each 10-bit field to the top of
            # an int32 and back (arithmetic shift: sign-extended), times 2**e * scale.
            w = data.view("<i4")  # (k, maxs)
            factor = (np.array([1.0, 2.0, 4.0, 8.0]) * params.accel_scale)[(w >> 30) & 0x03]
            acc = np.empty((k, maxs, 3), dtype=np.float64)
            for axis in range(3):
                np.multiply((w << (22 - 10 * axis)) >> 22, factor, out=acc[:, :, axis])
            del w, factor
        else:
            v = data.view("<i2").reshape(k, maxs, params.num_axes)
            cols = slice(3, 6) if params.num_axes >= 6 else slice(0, 3)
            acc = v[:, :, cols].astype(np.float64)
            acc *= params.accel_scale
            if params.num_axes >= 6:  # AX6: the gyroscope first (counts x its scale)
                gyro = v[:, :, 0:3].astype(np.float64)
                gyro *= gyro_scale
        del data

        present = _present(blocks, params)
        time, acc = _seconds(_flat(t_ns, present)), _flat(acc, present)
        if gyro is not None:
            gyro = _flat(gyro, present)
        del t_ns
        temp = (blocks["temperature"] & 0x3FF).astype(np.float64) * 75.0 / 256.0 - 50.0
        yield _Piece(
            time=time, acc=acc, anchor_time=first.astype(np.float64) / 1e9, anchor_temp=temp,
            gyro=gyro,
        )


# --------------------------------------------------------------------------------------
# the compiled decoder: files whose valid blocks run forward in time

_NATIVE_BATCH_BLOCKS = 8192  # blocks read and checked together (4 MB)
_NATIVE_MIN_BLOCKS = 64
_PARALLEL_BLOCKS = 1024  # batches at least this long are checked and decoded on threads


@dataclass
class _Kept:
    """The valid blocks of one batch: their rows in the batch and what decoding needs."""

    idx: np.ndarray  # (k,) int64, rows of the batch
    first_ns: np.ndarray  # (k,) int64, time of sample 0
    count: np.ndarray  # (k,) int64, samples held
    anchor: np.ndarray  # (k,) float64 s, the temperature's time (sample 0)
    temp: np.ndarray  # (k,) float64 degC


def _check(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(k,) bool valid and (k,) int64 RTC seconds of the (k, 512) blocks `raw`, compiled:
    the test of `_valid`, on the kernel threads for long batches."""
    k = raw.shape[0]
    ok, sec = np.empty(k, dtype=np.uint8), np.empty(k, dtype=np.int64)

    def part(a: int, z: int) -> None:
        _kernels.cwa_check(raw[a:z], z - a, ok[a:z], sec[a:z])

    in_parts(k, part, k >= _PARALLEL_BLOCKS)
    return ok.view(bool), sec


def _kept_blocks(raw: np.ndarray, ok: np.ndarray, sec: np.ndarray, params: _Params,
                 last: float) -> tuple[_Kept, bool, float]:
    """The valid blocks' times, counts and temperatures (compiled: the fields of
    `_first_ns` and `_decode`, the samples untouched), whether they run forward in time
    after `last` (see `_survey_native`), and the time of their last sample."""
    idx = np.flatnonzero(ok)
    k = idx.size
    kept = _Kept(idx, np.empty(k, dtype=np.int64), np.empty(k, dtype=np.int64), np.empty(k),
                 np.empty(k))
    forward, last = _kernels.cwa_times(raw, idx, sec, params.nanos_per_sample,
                                       int(params.fractional_format), params.max_samples,
                                       last, kept.first_ns, kept.count, kept.anchor, kept.temp)
    return kept, forward, last


def _survey_native(p: Path) -> tuple[_Params | None, int, int, Any, bool]:
    """`_survey` with the compiled block checks, and whether the file's valid blocks run
    forward in time (each holds samples and starts after the last sample before it), so
    that the compiled decoder reads it: then `in_time_order` would keep every sample and
    every temperature anchor, and each block's samples lie between its own anchor and the
    next block's. After a block that does not, the batches are counted as `_survey` does."""
    params: _Params | None = None
    n_samples = corrupt = 0
    order = TimeOrder(p, "data block")
    forward, last = True, -math.inf
    for raw, blocks in _batches(p, _NATIVE_BATCH_BLOCKS):
        ok, sec = _check(raw)
        corrupt += int(np.count_nonzero(~ok))
        if not ok.any():
            continue
        if params is None:
            try:
                params = _params_of(blocks[int(np.argmax(ok))])
            except InputError as exc:
                raise InputError(f"{p}: " + message_of(exc)) from None
        if forward:
            kept, forward, end = _kept_blocks(raw, ok, sec, params, last)
        if forward:  # as `_kept`, known to keep every sample (the batch's span suffices)
            order.advance(kept.anchor[:1], np.array([end]), int(kept.count.sum()))
            n_samples += int(kept.count.sum())
            last = end
        else:
            n_samples += _kept(order, blocks[ok], params)
    return params, n_samples, corrupt, order, forward


@dataclass
class _Chunk:
    """The arrays of one chunk being filled: `filled` rows of `room`."""

    start: int  # sample number of row 0 in the recording
    arrays: dict[str, np.ndarray]
    filled: int = 0

    @property
    def room(self) -> int:
        return len(self.arrays["time"])

    def grow(self, n: int) -> None:
        self.arrays = {k: np.concatenate([a, np.empty((n - self.room, *a.shape[1:]), a.dtype)])
                       for k, a in self.arrays.items()}


class _Filler:
    """Chunks of `size` samples filled by the compiled decoder, batch after batch of blocks.

    Each chunk's arrays are allocated once, sized by the samples still `expected` (so a
    short file does not allocate a whole chunk), and grown (doubled, up to the chunk size)
    only when more samples come than the survey counted (a file still being written). A
    block cut by the end of a chunk is decoded into both.
    """

    def __init__(self, params: _Params, start: ScanStart, meta: dict[str, Any],
                 expected: int, gyro_scale: float) -> None:
        self.params, self.start, self.meta = params, start, meta
        self.expected, self.gyro_scale = expected, gyro_scale
        self.gyro = (not params.packed) and params.num_axes >= 6
        self.done = 0  # samples decoded so far
        self.chunk = self._new(0)

    def _new(self, first: int) -> _Chunk:
        n = min(self.start.size, max(self.expected - first, 1))
        acc_type = np.float32 if self.start.scale == 1.0 else np.float64
        arrays = {"acc": np.empty((n, 3), dtype=acc_type), "time": np.empty(n),
                  "temperature": np.empty(n)}
        if self.gyro:
            arrays["gyro"] = np.empty((n, 3))
        return _Chunk(first, arrays)

    def add(self, raw: np.ndarray, kept: _Kept, nxt: tuple[float, float]) -> Iterator[Recording]:
        """Decode the blocks `kept` of the batch `raw`, yielding each chunk that fills;
        `nxt` is the next valid block's (anchor, temperature), NaN after the last."""
        anchor, temp = np.append(kept.anchor, nxt[0]), np.append(kept.temp, nxt[1])
        begin = self.done + np.cumsum(kept.count) - kept.count  # each block's first sample
        end = begin + kept.count
        total, size = int(end[-1]), self.start.size
        while self.done < total:
            c = self.chunk
            if c.filled == c.room:
                c.grow(min(size, 2 * c.room))
            stop = min(c.start + c.room, total)
            b0 = int(np.searchsorted(end, self.done, side="right"))
            b1 = int(np.searchsorted(begin, stop, side="left"))
            self._decode(raw, kept, b0, b1, begin[b0:b1] - c.start, anchor, temp, c.arrays)
            c.filled, self.done = stop - c.start, stop
            if c.filled == size:
                yield self._emit(size)
                self.chunk = self._new(c.start + size)

    def finish(self) -> Iterator[Recording]:
        """The last chunk, when it holds samples."""
        if self.chunk.filled:
            yield self._emit(self.chunk.filled)

    def _decode(self, raw: np.ndarray, kept: _Kept, b0: int, b1: int, pos: np.ndarray,
                anchor: np.ndarray, temp: np.ndarray, out: dict[str, np.ndarray]) -> None:
        """`_kernels.cwa_decode` of blocks [b0, b1) of `kept`, on the kernel threads when
        they are many (each thread its own blocks, rows apart)."""
        pr = self.params
        fixed = (int(pr.packed), pr.num_axes, pr.nanos_per_sample, pr.accel_scale,
                 self.start.scale, self.gyro_scale, out["acc"], out["time"],
                 out["temperature"], out.get("gyro"))

        def part(a: int, z: int) -> None:
            u = slice(b0 + a, b0 + z)
            _kernels.cwa_decode(raw, kept.idx[u], kept.first_ns[u], kept.count[u], pos[a:z],
                                anchor[b0 + a:b0 + z + 1], temp[b0 + a:b0 + z + 1], *fixed)

        in_parts(b1 - b0, part, b1 - b0 >= _PARALLEL_BLOCKS)

    def _emit(self, n: int) -> Recording:
        c = self.chunk
        cols = {k: a[:n] for k, a in c.arrays.items()}
        return Recording(acc=cols["acc"], fs=self.meta["sample_rate"], units=self.start.units,
                         time=cols["time"], temperature=cols["temperature"],
                         metadata={**self.meta, "chunk_start": c.start}, gyro=cols.get("gyro"))


def _valid_batches(p: Path, params: _Params, batch: int
                   ) -> Iterator[tuple[np.ndarray, _Kept, tuple[float, float], bool]]:
    """The file's blocks in batches of `batch`, read into two buffers in turn: each batch
    with valid blocks (its blocks, the valid ones) is given once the next valid block is
    known, with that block's anchor and temperature (NaN after the last batch), which bound
    the temperature of the batch's last block, and whether it is the last; its buffer
    stays whole while the next batch is read into the other, and is reused once the next
    is given."""
    buffers = [np.empty(batch * BLOCK_SIZE, dtype=np.uint8) for _ in range(2)]
    pending: tuple[int, np.ndarray, _Kept] | None = None  # (buffer, its blocks, valid ones)
    last = -math.inf  # the time of the last sample
    with p.open("rb") as f:
        f.seek(HEADER_SIZE)
        end = False
        while not end:
            which = 1 - pending[0] if pending is not None else 0
            got = _readinto(f, buffers[which]) // BLOCK_SIZE * BLOCK_SIZE
            end = got < buffers[which].size
            raw = buffers[which][:got].reshape(-1, BLOCK_SIZE)
            kept = None
            ok, sec = _check(raw)
            if ok.any():
                kept, forward, last = _kept_blocks(raw, ok, sec, params, last)
                if not forward:
                    raise InputError(f"{p}: the file changed while it was read (its blocks "
                                     "no longer run forward in time); read it again when the "
                                     "device has finished writing")
            if pending is not None and kept is not None:
                yield pending[1], pending[2], (kept.anchor[0], kept.temp[0]), False
                pending = None
            if kept is not None:
                pending = (which, raw, kept)
    if pending is not None:
        yield pending[1], pending[2], (np.nan, np.nan), True


def _native_chunks(p: Path, params: _Params, start: ScanStart, meta: dict[str, Any],
                   expected: int, gyro_scale: float) -> Iterator[Recording]:
    """One pass of the compiled decoder: chunks of `start.size` samples (the last: fewer).

    Batches of blocks are read into two buffers in turn: a batch is decoded once the next
    valid block is known (its anchor bounds the temperature of the batch's last block), so
    its buffer stays whole while the next batch is read into the other.
    """
    batch = int(min(_NATIVE_BATCH_BLOCKS,
                    max(_NATIVE_MIN_BLOCKS, -(-start.size // params.max_samples))))
    filler = _Filler(params, start, meta, expected, gyro_scale)
    for raw, kept, nxt, _final in _valid_batches(p, params, batch):
        yield from filler.add(raw, kept, nxt)
    yield from filler.finish()


# --------------------------------------------------------------------------------------
# the compiled decoder feeding the still detector: block sums, no array of samples


@dataclass
class BlockSums:
    """The detector's sums of `nb` consecutive blocks of `size` samples (the last of a
    recording may be shorter), the first being block `first` of the recording: per block
    the mean, squared deviations, minimum and maximum per axis ((nb, 3) float64, as
    `accelcal._kernels.block_stats` gives them), the times of its first and last sample
    and its mean temperature ((nb,) float64), `m` the samples they hold, and the metadata a
    chunk starting there would have. The arrays are reused for the next batch."""

    metadata: dict[str, Any]
    first: int
    nb: int
    m: int
    mean: np.ndarray
    m2: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    t0: np.ndarray | None  # None (and tl None): no times, sample numbers over `fs`
    tl: np.ndarray | None
    temp: np.ndarray | None  # None: no temperature
    fs: float = math.nan  # the sample rate, for sums without times


def _native_blocks(p: Path, params: _Params, meta: dict[str, Any], expected: int,
                   size: int) -> Iterator[BlockSums]:
    """One pass of the compiled decoder straight into the still detector's block sums
    (`_kernels.cwa_stats`): what `_native_chunks` (in g) followed by the detector's block
    kernels give, to the bit, with no samples, times or temperatures written to memory.
    Batches of blocks are read into two buffers in turn, each summed once the next valid
    block is known (its anchor bounds the temperature of the batch's last block), on the
    kernel threads, each thread its own blocks; a block cut by the end of a batch is
    carried to the next as partial sums."""
    batch = _NATIVE_BATCH_BLOCKS
    rows = batch * params.max_samples // size + 2
    cols = [np.empty((rows, 3)) for _ in range(4)] + [np.empty(rows) for _ in range(3)]
    carries = [np.zeros(_CARRY) for _ in range(2)]  # in, out: swapped batch after batch
    fixed = (int(params.packed), params.num_axes, params.nanos_per_sample,
             params.accel_scale, size)
    done = 0  # samples summed so far

    def sums(raw: np.ndarray, kept: _Kept, nxt: tuple[float, float], final: bool
             ) -> BlockSums | None:
        nonlocal done, carries
        anchor, temp = np.append(kept.anchor, nxt[0]), np.append(kept.temp, nxt[1])
        begin = done + np.cumsum(kept.count) - kept.count
        end = done + int(kept.count.sum())
        g_a, g_z = done // size, end // size  # blocks [g_a, g_z) end in this batch
        n = g_z - g_a
        cin, cout = carries

        def part(a: int, z: int) -> None:
            # the blocks [g_a + a, g_a + z): the cwa blocks that hold their samples
            lo = int(np.searchsorted(begin + kept.count, max((g_a + a) * size, done),
                                     side="right"))
            hi = int(np.searchsorted(begin, (g_a + z) * size if z < n else end, side="left"))
            hi = max(hi, lo + 1)
            u = slice(lo, hi)
            _kernels.cwa_stats(raw, kept.idx[u], kept.first_ns[u], kept.count[u], begin[u],
                               anchor[lo:hi + 1], temp[lo:hi + 1], *fixed, g_a + a, g_a + z,
                               z == n, final and z == n, cin, cout,
                               *(c[a:] for c in cols))

        if n:
            in_parts(n, part, n * size >= _PARALLEL_SAMPLES)
        else:  # the whole batch within one block
            part(0, 0)
        carries = [cout, cin]
        rows_out = n + (1 if final and end > g_z * size else 0)
        m = min(end, (g_a + rows_out) * size) - g_a * size
        done = end
        return BlockSums({**meta, "chunk_start": g_a * size}, g_a, rows_out, m,
                         *(c[:rows_out] for c in cols))

    for raw, kept, nxt, final in _valid_batches(p, params, batch):
        yield sums(raw, kept, nxt, final)


_CARRY = 20  # the partial sums of a block cut by the end of a batch (`cwa_stats`)
_PARALLEL_SAMPLES = 1 << 16  # batches of at least this many samples are summed on threads
