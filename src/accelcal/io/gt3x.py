"""Chunked reader for ActiGraph .gt3x files (log.bin layout), memory bounded by the chunk.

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

The records of each block of log.bin are found by `accelcal._kernels.gt3x_starts` and the
12-bit ACTIVITY samples decoded by ``gt3x_activity`` (in float32 in g: the values actfast
computes), with no Python per record; the numpy versions (`_gt3x_log._record_starts`,
`_gt3x_decode._decode_activity`) stay as the reference both are tested against sample for
sample (``tests/test_io_compiled.py``). The rest (the zip's decompression, the walk over
the records' types, ACTIVITY2 and idle-sleep fills) is shared.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from .._clock import mark_local, zone_of_text
from .._errors import InputError
from .._kernel_path import kernels as _kernels
from ..recording import Recording, RecordingStream
from ._gt3x_decode import MAX_RUN, MIN_RUN, block_sums, op_spans, op_times, pieces
from ._gt3x_log import (
    ZIP_ERRORS,
    FallbackNeeded,
    _Act,
    _Fill,
    _walk,
    zip_damage,
)
from ._readers import (
    MAX_RATE_HZ,
    ScanStart,
    TimeOrder,
    _actfast_version,
    _actigraph_meta,
    _Piece,
    _pygt3x_info_meta,
    _rechunk,
    _warn_skipped,
    check_actigraph_info,
    note_repeats,
    warn,
)

__all__ = ["ZIP_ERRORS", "FallbackNeeded", "scan_gt3x", "zip_damage"]

_NO_ANCHORS = np.empty(0)  # log records carry no temperature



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
    per_record: dict[int, int] = field(default_factory=dict)  # samples in a record -> records
    per_record2: dict[int, int] = field(default_factory=dict)  # the same, ACTIVITY2 records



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
        ``range_g``, ``timezone`` (info.txt's TimeZone; ``zone`` its ``+HH:MM``, and
        ``time_is_local``: log.bin's seconds are the device's local clock, read as UTC),
        ``corrupt_blocks``, ``imputed_ranges``, ``reader``,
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
    # the compiled decoders where the extension is built (and ACCELCAL_KERNELS allows it)
    compiled = hasattr(_kernels, "gt3x_activity")
    return _scan(ScanStart.of(path, chunk_size, units), compiled=compiled)


def _scan(start: ScanStart, *, compiled: bool) -> RecordingStream:
    """`scan_gt3x` with the compiled record finder and ACTIVITY decoder (`compiled`) or
    the numpy ones, their reference."""
    p = start.path
    info_text, calibration, temp_cal, log_size = _read_zip_texts(p)
    survey, meta, fs, rate, acc_scale = _survey_as_read(p, info_text, calibration, temp_cal,
                                                        compiled)
    if compiled:
        meta["reader"] = meta["reader"].replace("(numpy,", "(compiled,")
    note_repeats(survey.order, fs, meta)
    _warn_damage(p, survey, log_size)
    run = start.batch(max(int(rate or fs), 1), MIN_RUN, MAX_RUN)

    def open_chunks() -> Iterator[Recording]:
        ops = _walk(p, survey.mode, rate, compiled)
        decoded = _in_time_order(p, pieces(ops, survey.mode, rate, acc_scale, run,
                                           compiled=compiled, float32=start.scale == 1.0))
        return _rechunk(decoded, start.size, fs, start.units, start.scale, meta,
                        survey.n_samples)

    if (compiled and start.scale == 1.0 and hasattr(_kernels, "gt3x_stats")
            and survey.mode == "actfast" and not survey.imputed and not survey.repeated):
        # the still detector's pass: block sums straight from the records (`block_sums`)
        open_chunks.blocks = lambda size: block_sums(_walk(p, "actfast", rate, True), size,
                                                     meta)
    return RecordingStream(
        open_chunks=open_chunks, fs=fs, units=start.units, metadata=meta,
        n_samples=survey.n_samples,
    )


def _survey_as_read(
    p: Path, info_text: bytes, calibration: Any, temp_cal: bool, compiled: bool = False
) -> tuple[_Survey, dict[str, Any], float, int, float]:
    """The survey as actfast reads the file, else (no samples) as pygt3x; with the metadata,
    rate (Hz), the pygt3x sample rate (0 as actfast) and acceleration scale."""
    survey = _survey(p, "actfast", compiled=compiled)
    if survey.n_samples == 0 and survey.damage is not None and survey.undecodable:
        raise InputError(
            f"{p}: the ActiGraph file holds no accelerometer samples before the damage "
            f"({survey.damage[1]}); copy the file again from the device or its original"
        )
    if survey.n_samples:
        return (survey, *_actfast_meta(p, info_text, survey))
    if temp_cal:
        raise FallbackNeeded(f"{p}: temperature calibration is read whole")
    info = _pygt3x_info(p, info_text, calibration)
    stated = actfast_info(p, info_text, strict=False).get("Sample Rate")
    rate = int(log_rate(p, stated, survey.per_record2))
    survey = _survey(p, "pygt3x", rate, compiled)
    if survey.n_samples == 0:
        damage = "" if survey.damage is None else f" before the damage ({survey.damage[1]})"
        raise InputError(f"{p}: the ActiGraph file holds no accelerometer samples{damage}")
    return (survey, *_pygt3x_meta(p, info, survey, rate))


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
    fs = log_rate(p, info.get("Sample Rate"), survey.per_record)
    meta = _actigraph_meta(info, p)
    mark_local(meta, zone_of_text(meta["timezone"]))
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
    if not float(info.acceleration_scale) > 0:
        raise FallbackNeeded(f"{p}: info.txt has no acceleration scale")
    return info


def _pygt3x_meta(p: Path, info: Any, survey: _Survey, rate: int
                 ) -> tuple[dict[str, Any], float, int, float]:
    fs = float(rate)
    meta = _pygt3x_info_meta(info, p)
    mark_local(meta, zone_of_text(meta["timezone"]))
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



def _survey(p: Path, mode: str, rate: int = 0, compiled: bool = False) -> _Survey:
    """The header pass: samples (those `_in_time_order` keeps), imputed ranges, messages,
    and how many samples the activity records hold (each is one second)."""
    out = _Survey(mode)
    order = TimeOrder(p, "log record")
    for op in _walk(p, mode, rate, compiled):
        if isinstance(op, _Act) and mode == "actfast":
            _count(out.per_record, op.n)
        if isinstance(op, _Act | _Fill):
            n = 0
            for part, span, count in op_spans(op, mode, rate, MAX_RUN):
                if span is not None and order.advance(*span, count):
                    n += count  # every record after all before it: `keep` keeps them all
                else:
                    n += _kept(order, next(op_times(op, mode, rate, MAX_RUN, part)))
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
        elif op[0] == "activity2":
            _count(out.per_record2, op[1])
        else:
            out.sleep_mode = op[1]
    out.repeated = order.dropped
    out.order = order
    return out


def check_log(p: Path) -> tuple[bool, float | None]:
    """Refuse a log.bin that the whole-file readers must not be given: a zip stream that
    does not decompress or fails its CRC-32 (actfast reads either without a word), a
    PARAMETERS record with a rate of 0 (actfast panics) or out-of-range values, records
    out of time order, a Sample Rate that records of mixed lengths contradict. One pass
    over the record headers, as `scan_gt3x` makes.

    Returns whether actfast reads samples from the log (else pygt3x does), and the rate
    the records hold when info.txt's Sample Rate differs from it or is missing (`log_rate`;
    None when the stated rate is the records' own). For actfast's files the warning of a
    corrected rate is given here."""
    survey = _survey(p, "actfast")
    if survey.undecodable and survey.damage is not None:
        raise zip_damage(p, RuntimeError(survey.damage[1]))
    info_text, calibration, _, _ = _read_zip_texts(p)
    stated = actfast_info(p, info_text, strict=False).get("Sample Rate")
    if survey.n_samples:
        rate = log_rate(p, stated, survey.per_record)
        return True, None if rate == _stated(stated) else rate
    try:  # as pygt3x reads it: an idle-sleep fill of damaged length
        _pygt3x_info(p, info_text, calibration)
        rate = log_rate(p, stated, survey.per_record2, warn_fix=False)
        _survey(p, "pygt3x", int(rate))
    except FallbackNeeded:
        return False, None
    return False, None if rate == _stated(stated) else rate


def _count(counts: dict[int, int], n: np.ndarray) -> None:
    """Add the records of `n` (samples of each) to `counts` (samples -> records)."""
    values, k = np.unique(n, return_counts=True)
    for v, c in zip(values.tolist(), k.tolist(), strict=True):
        counts[v] = counts.get(v, 0) + c


_CONSISTENT = 0.9  # records holding the usual count: the rate they give is the file's own


def _stated(text: Any) -> float | None:
    """info.txt's Sample Rate as a number (None when absent or not a number)."""
    try:
        rate = float(str(text).replace(",", ".").strip())
    except (TypeError, ValueError):
        return None
    return rate if 0 < rate <= MAX_RATE_HZ else None


def log_rate(p: Path, stated: Any, per_record: dict[int, int], *,
             warn_fix: bool = True) -> float:
    """The sample rate of an ActiGraph log: info.txt's Sample Rate (`stated`) checked
    against its one-second records (`per_record`: samples in a record -> how many records).

    When at least 90 % of the records hold the same number of samples, that number is the
    rate: a Sample Rate that differs or is missing is corrected, with a warning naming both
    (unless not `warn_fix`). Records of mixed lengths that contradict the stated rate are an
    `InputError`; without records the stated rate stands (`FallbackNeeded` without one).
    """
    rate = _stated(stated)
    total = sum(per_record.values())
    usual = max(per_record, key=per_record.__getitem__) if total else None
    if usual is None or rate == usual:
        if rate is None:
            raise FallbackNeeded(f"{p}: info.txt has no sample rate")
        return rate
    said = "has no Sample Rate" if rate is None else f"says Sample Rate: {shown_rate(stated)}"
    if per_record[usual] < _CONSISTENT * total:
        lengths = sorted(per_record)
        raise InputError(
            f"{p}: info.txt {said}, and its one-second log records hold from {lengths[0]} "
            f"to {lengths[-1]} samples: the sample rate cannot be told; re-export the file "
            "from the device")
    if warn_fix:
        warn(f"{p}: info.txt {said} but its log records hold {usual} samples each second: "
             f"read at {usual} Hz, the records' own rate", "sample-rate",
             "correct info.txt's Sample Rate, or re-export the file from the device",
             stacklevel=5)
    return float(usual)


def shown_rate(text: Any) -> str:
    """info.txt's Sample Rate as given, for a message."""
    return " ".join(str(text).split())[:20]


def _kept(order: Any, time: np.ndarray) -> int:
    keep = order.keep(time)
    return int(time.size if keep is None else np.count_nonzero(keep))


def _warn_damage(p: Path, survey: _Survey, log_size: int) -> None:
    """The warning of a log.bin whose data end early."""
    if survey.damage is None:
        return
    at, what = survey.damage
    lost = max(log_size - at, 0)
    share = f", {100 * lost / log_size:.0f}% of the log" if log_size else ""
    warn(f"{p}: log.bin is damaged at byte {at} ({what}); the records after it "
         f"({lost} bytes{share}) are lost", "damaged-file",
         "copy the file again from the device or its original", stacklevel=4)


def _in_time_order(
    p: Path, decoded: Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, Any]]
) -> Iterator[_Piece]:
    """The pieces without the samples whose time repeats (as `_survey` counted them)."""
    order = TimeOrder(p, "log record")
    for time, acc, imputed, span in decoded:
        if span is not None and order.advance(*span, int(time.size)):
            keep = None  # every record after all before it: `keep` would keep them all
        else:
            keep = order.keep(time)
        if keep is not None:
            time, acc, imputed = time[keep], acc[keep], imputed[keep]
        yield _Piece(time, acc, _NO_ANCHORS, _NO_ANCHORS, imputed=imputed)
