"""`write_gt3x`: samples in g as an ActiGraph .gt3x file, for device-format data with a known
truth (the simulated recordings of `accelcal.simulate`, which re-exports it).

The layout is ActiGraph's documented one (``actigraph/GT3X-File-Format``: README.md,
info.txt.md, LogRecords/Activity.md, Activity2.md, Parameters.md), the one
`accelcal.io.gt3x` reads: a zip archive of

- ``log.bin``: records ``0x1E, u8 type, u32 LE Unix seconds, u16 LE payload size, payload,
  checksum = ~(XOR of header and payload)``: first a PARAMETERS record (0x15: SAMPLE_RATE
  and ACCEL_SCALE = 256 counts per g in ActiGraph's float encoding), then one record of
  samples per second. ``record="activity"`` (a wGT3X-BT, serial MOS2...) writes ACTIVITY
  records (0x00: 12-bit two's complement samples packed MSB first in Y, X, Z order; actfast,
  pygt3x and accelcal read them); ``record="activity2"`` (a GT9X Link, serial TAS1...)
  ACTIVITY2 records (0x1A: int16 LE X, Y, Z; pygt3x and accelcal read them, actfast not);
- ``info.txt``: ``key: value`` lines with Serial Number, Device Type, Firmware, Sample Rate,
  Start Date, Stop Date, Last Sample Time and Download Date in .NET ticks (100 ns since
  0001-01-01, on the device's clock, which is log.bin's), TimeZone, Acceleration Scale, Min
  and Max.

Both members are stored, not deflated, as the devices write them. ``log.bin`` is written
before ``info.txt`` (whose last sample time is known only at the end), a chunk at a time,
so a week at 100 Hz is written in memory bounded by the largest chunk.
"""

from __future__ import annotations

import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from ..recording import Recording
from .files import atomic_path

__all__ = ["DEVICE_RATES", "write_gt3x"]

#: The rates ActiGraph's devices record at (info.txt.md: 30, 40, ... 100 Hz).
DEVICE_RATES = (30, 40, 50, 60, 70, 80, 90, 100)
_SCALE = 256  # counts per g (MOS and TAS devices: +-8 g)
_LIMIT = 2048  # 12 bits: counts from -2048 to 2047, +-8 g at 256 counts per g
_ACTIVITY, _PARAMETERS, _ACTIVITY2 = 0x00, 0x15, 0x1A
_TICKS_AT_EPOCH = 621_355_968_000_000_000  # .NET ticks of 1970-01-01T00:00:00
_DEVICES = {  # record kind -> (record type, serial, Device Type, Firmware)
    "activity": (_ACTIVITY, "MOS2E00000001", "wGT3XBT", "1.9.2"),
    "activity2": (_ACTIVITY2, "TAS1E00000001", "Link", "1.7.2"),
}


def write_gt3x(path: Any, recordings: Recording | Iterable[Recording], *,
               t0: float = 1_600_000_000.0, record: str = "activity",
               serial: str | None = None, subject: str = "simulated") -> Path:
    """Write samples in g as an ActiGraph .gt3x file (log.bin layout, 256 counts per g,
    +-8 g).

    Device-format data with a known truth, for testing a wearable pipeline end to end: a
    simulated week can be written day by day (`recordings` an iterable of chunks). The rate
    must be one the devices record at (30, 40, ... 100 Hz); times run on from `t0`, a whole
    number of seconds (the device's clock, written with TimeZone 00:00:00), at exactly that
    rate, one log record a second. Values are rounded to the device's 1/256 g and clipped to
    its 12 bits (-8 g to 8 - 1/256 g); a temperature is not kept (the format has none). The
    file holds whole seconds: the last ``len % rate`` samples are left out.

    Parameters
    ----------
    path : str or Path
        The .gt3x file to write (written to a temporary file beside it, then renamed).
    recordings : Recording or iterable of Recording
        The samples, in g, at one rate.
    t0 : float
        The time of the first sample, whole seconds since the epoch.
    record : {"activity", "activity2"}
        ACTIVITY records of 12-bit samples (a wGT3X-BT) or ACTIVITY2 records of 16-bit ones
        (a GT9X Link).
    serial : str, optional
        info.txt's Serial Number; default a wGT3X-BT's ``MOS2...`` or a Link's ``TAS1...``.
    subject : str
        info.txt's Subject Name.
    """
    if record not in _DEVICES:
        raise InputError(f"write_gt3x writes record='activity' or 'activity2', got {record!r}")
    if not float(t0).is_integer():
        raise InputError(f"write_gt3x needs `t0` in whole seconds, got {t0}")
    kind, default_serial, device, firmware = _DEVICES[record]
    chunks = [recordings] if isinstance(recordings, Recording) else recordings
    start = int(t0)
    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED) as z:
        rate, seconds = None, 0
        with z.open("log.bin", "w") as log:
            carry = np.zeros((0, 3))
            for rec in chunks:
                if rec.units != "g":
                    raise InputError(f"write_gt3x takes samples in g, got {rec.units}")
                if not np.all(np.isfinite(rec.acc)):
                    raise InputError("write_gt3x needs finite samples (NaN or inf in a chunk)")
                if rate is None:
                    rate = _device_rate(rec.fs)
                    log.write(_record(_PARAMETERS, start, _parameters(rate)))
                elif rec.fs != rate:
                    raise InputError(f"write_gt3x needs one rate: {rate} Hz, then {rec.fs:g}")
                carry = np.concatenate([carry, rec.acc]) if len(carry) else rec.acc
                whole = len(carry) // rate * rate
                log.write(_seconds(carry[:whole], rate, start + seconds, kind))
                seconds += whole // rate
                carry = carry[whole:]
            if rate is None:
                raise InputError("write_gt3x needs at least one chunk of samples")
            if seconds == 0:  # a device file without samples is an error, not a file
                raise InputError(f"write_gt3x needs at least one second of samples ({rate} "
                                 f"at {rate} Hz), got {len(carry)}")
        z.writestr("info.txt", _info(serial or default_serial, device, firmware, rate,
                                     start, start + seconds, subject))
    return Path(path)


def _device_rate(fs: float) -> int:
    if fs not in DEVICE_RATES:
        raise InputError(f"a .gt3x rate is one of {', '.join(map(str, DEVICE_RATES))} Hz "
                         f"(as ActiGraph's devices record), got {fs:g} Hz")
    return int(fs)


def ticks(seconds: int) -> int:
    """.NET ticks (100 ns since 0001-01-01) of whole seconds since the epoch."""
    return _TICKS_AT_EPOCH + int(seconds) * 10_000_000


def _info(serial: str, device: str, firmware: str, rate: int, start: int, stop: int,
          subject: str) -> str:
    lines = {
        "Serial Number": serial,
        "Device Type": device,
        "Firmware": firmware,
        "Battery Voltage": "4.10",
        "Sample Rate": rate,
        "Start Date": ticks(start),
        "Stop Date": ticks(stop),
        "Last Sample Time": ticks(stop),
        "TimeZone": "00:00:00",
        "Download Date": ticks(stop),
        "Board Revision": 5,
        "Unexpected Resets": 0,
        "Acceleration Scale": f"{_SCALE:.1f}",
        "Acceleration Min": f"{-_LIMIT / _SCALE:.1f}",
        "Acceleration Max": f"{_LIMIT / _SCALE:.1f}",
        "Subject Name": subject,
    }
    return "".join(f"{k}: {v}\r\n" for k, v in lines.items())


def ssp_encode(value: float) -> int:
    """ActiGraph's float encoding (Parameters.md): a 24-bit two's complement fraction of
    2^23 times the mantissa (0.5 <= m < 1), and an 8-bit exponent."""
    m, e = np.frexp(abs(value))
    if m == 0:
        return 0
    code = int(m * 8388608.0)
    if value < 0:
        code = -code
    return (code & 0x00FFFFFF) | ((int(e) & 0xFF) << 24)


def _parameters(rate: int) -> bytes:
    """SAMPLE_RATE (address space 1, id 10) and ACCEL_SCALE (0, 55): 8-byte key/values."""
    pairs = [(1, 10, rate), (0, 55, ssp_encode(_SCALE))]
    return b"".join(a.to_bytes(2, "little") + i.to_bytes(2, "little") + v.to_bytes(4, "little")
                    for a, i, v in pairs)


def _record(kind: int, t: int, payload: bytes) -> bytes:
    head = bytes([0x1E, kind]) + int(t).to_bytes(4, "little") + len(payload).to_bytes(2, "little")
    xor = np.bitwise_xor.reduce(np.frombuffer(head + payload, dtype=np.uint8))
    return head + payload + bytes([~int(xor) & 0xFF])


def _seconds(acc: np.ndarray, rate: int, first: int, kind: int) -> bytes:
    """Whole seconds of samples (g) as one record each, the first at Unix second `first`."""
    k = len(acc) // rate
    if k == 0:
        return b""
    counts = np.clip(np.round(acc * _SCALE), -_LIMIT, _LIMIT - 1).astype(np.int16)
    if kind == _ACTIVITY2:  # int16 LE, X Y Z
        payload = np.ascontiguousarray(counts, dtype="<i2").view(np.uint8).reshape(k, 6 * rate)
    else:  # 12 bits each, Y X Z, two values in three bytes, MSB first
        v = (counts[:, [1, 0, 2]].astype(np.int32) & 0xFFF).reshape(-1, 2)
        packed = np.empty((len(v), 3), dtype=np.uint8)
        packed[:, 0] = v[:, 0] >> 4
        packed[:, 1] = ((v[:, 0] & 0x0F) << 4) | (v[:, 1] >> 8)
        packed[:, 2] = v[:, 1] & 0xFF
        payload = packed.reshape(k, -1)  # the device rates make 3 * rate values even
    size = payload.shape[1]
    out = np.empty((k, 9 + size), dtype=np.uint8)
    out[:, 0] = 0x1E
    out[:, 1] = kind
    ts = (first + np.arange(k, dtype=np.int64)).astype("<u4")
    out[:, 2:6] = ts.view(np.uint8).reshape(k, 4)
    out[:, 6:8] = np.frombuffer(size.to_bytes(2, "little"), dtype=np.uint8)
    out[:, 8:-1] = payload
    out[:, -1] = ~np.bitwise_xor.reduce(out[:, :-1], axis=1)
    return out.tobytes()
