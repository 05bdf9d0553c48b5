"""`write_cwa`: samples in g as an Axivity AX3 .cwa file, for device-format data with a known
truth (the simulated recordings of `accelcal.simulate`, which re-exports it).

The layout is the one `accelcal.io.cwa` reads: a 1024-byte header, then 512-byte blocks of
80 unpacked 16-bit samples of 3 axes at 1/256 g (+-8 g), each with its sequence number,
packed RTC time, temperature, rate code and checksum.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from ..recording import Recording
from .cwa import BLOCK_DTYPE
from .files import atomic_path

__all__ = ["cwa_timestamps", "write_cwa"]

_CWA_SAMPLES = 80  # unpacked 16-bit samples of 3 axes per 512-byte block
_CWA_LSB_G = 256.0  # counts per g at +-8 g


def write_cwa(path: Any, recordings: Recording | Iterable[Recording], *,
              t0: float = 1_600_000_000.0, device_id: int = 12345) -> Path:
    """Write samples in g as an Axivity AX3 .cwa file (unpacked 16-bit, +-8 g, 1/256 g).

    Device-format data with a known truth, for testing a wearable pipeline end to end: a
    simulated week can be written day by day (`recordings` an iterable of chunks). The
    rate must be 3200 / 2^k Hz (100, 50, 25 ... as the device records); times run on from
    `t0`, a whole number of seconds since the epoch, at exactly that rate; the temperature,
    when the chunks have one, is kept once per block. Values are rounded to the device's
    1/256 g and clipped to +-8 g. The file holds whole blocks of 80 samples: the last
    ``len % 80`` samples are left out.
    """
    if not float(t0).is_integer():
        raise InputError(f"write_cwa needs `t0` in whole seconds, got {t0}")
    chunks = [recordings] if isinstance(recordings, Recording) else recordings
    with atomic_path(path) as tmp, tmp.open("wb") as f:
        f.write(_cwa_header(device_id))
        carry = np.zeros((0, 3))
        carry_t = np.zeros(0)
        sent, rate = 0, None
        for rec in chunks:
            if rec.units != "g":
                raise InputError(f"write_cwa takes samples in g, got {rec.units}")
            if not np.all(np.isfinite(rec.acc)):
                raise InputError("write_cwa needs finite samples (NaN or inf in a chunk)")
            if rate is None:
                rate = _cwa_rate_code(rec.fs)
            temp = np.full(len(rec), 25.0) if rec.temperature is None else \
                np.where(np.isfinite(rec.temperature), rec.temperature, 25.0)
            carry = np.concatenate([carry, rec.acc])
            carry_t = np.concatenate([carry_t, temp])
            whole = len(carry) // _CWA_SAMPLES * _CWA_SAMPLES
            f.write(_cwa_blocks(carry[:whole], carry_t[:whole], sent, rate, t0, device_id))
            sent += whole // _CWA_SAMPLES
            carry, carry_t = carry[whole:], carry_t[whole:]
        if rate is None:
            raise InputError("write_cwa needs at least one chunk of samples")
    return Path(path)


def _cwa_rate_code(fs: float) -> int:
    k = 15 - np.log2(3200.0 / fs)
    if not (float(k).is_integer() and 0 <= k <= 15):
        raise InputError(f"a .cwa rate is 3200 / 2^k Hz (100, 50, 25 ...), got {fs:g} Hz")
    return 0x40 | int(k)  # range bits 01: +-8 g


def _cwa_header(device_id: int) -> bytes:
    head = bytearray(1024)
    head[0:2] = b"MD"
    head[2:4] = (1020).to_bytes(2, "little")
    head[4] = 0x17  # AX3
    head[5:7] = (device_id & 0xFFFF).to_bytes(2, "little")
    head[11:13] = (device_id >> 16).to_bytes(2, "little")
    head[64:512] = b"\xff" * 448  # empty annotation
    return bytes(head)


def _cwa_blocks(acc, temp, first: int, rate: int, t0: float, device_id: int) -> bytes:
    """Whole 80-sample blocks numbered from `first` (sequence, RTC time, checksum)."""
    k = len(acc) // _CWA_SAMPLES
    blocks = np.zeros(k, dtype=BLOCK_DTYPE)
    nps = 312_500 << (15 - (rate & 0x0F))  # nanoseconds per sample
    seq = first + np.arange(k)
    # the block's timestamp is the first whole second that falls on one of its samples (or
    # a later sample: the offset may pass the block's end), so every time is exact
    period = 10**9 // math.gcd(nps, 10**9)  # samples between whole seconds on the grid
    offset = (-seq * _CWA_SAMPLES) % period
    ts = int(t0) + (seq * _CWA_SAMPLES + offset) * nps // 10**9
    blocks["magic"] = 0x5841
    blocks["length"] = 508
    blocks["fractional"] = 0x8000  # fractional-time format, fraction 0
    blocks["session_id"] = device_id
    blocks["sequence_id"] = seq
    blocks["timestamp"] = cwa_timestamps(ts)
    raw_t = np.round((temp.reshape(k, -1)[:, 0] + 50.0) * 256.0 / 75.0)
    blocks["temperature"] = np.clip(raw_t, 0, 0x3FF).astype(np.uint16)
    blocks["rate"] = rate
    blocks["axes_bps"] = 0x32  # 3 axes, 2 bytes each
    blocks["timestamp_offset"] = offset
    blocks["sample_count"] = _CWA_SAMPLES
    full_scale = 8 * _CWA_LSB_G  # +-8 g
    counts = np.clip(np.round(acc * _CWA_LSB_G), -full_scale, full_scale - 1).astype("<i2")
    blocks["samples"] = counts.reshape(k, -1).view("V480").ravel()
    words = blocks.view("<u2").reshape(k, -1)
    words[:, -1] = (-words[:, :-1].sum(axis=1, dtype=np.uint32)) & 0xFFFF
    return blocks.tobytes()


def cwa_timestamps(seconds: np.ndarray) -> np.ndarray:
    """Seconds since the epoch as the device's packed RTC words (year from 2000)."""
    dt = np.asarray(seconds, dtype=np.int64).astype("datetime64[s]")
    year = dt.astype("datetime64[Y]").astype(np.int64) + 1970
    month = dt.astype("datetime64[M]").astype(np.int64) % 12 + 1
    day = (dt.astype("datetime64[D]") - dt.astype("datetime64[M]")).astype(np.int64) + 1
    sod = (dt - dt.astype("datetime64[D]")).astype(np.int64)
    h, mi, s = sod // 3600, sod // 60 % 60, sod % 60
    return ((year - 2000) << 26 | month << 22 | day << 17 | h << 12 | mi << 6 | s).astype("<u4")
