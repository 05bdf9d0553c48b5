"""Helpers shared by the device-file readers (cwa, geneactiv, gt3x and the registry in devices).

They sit below the readers: each reader imports this module (and the package's lower layers),
never another reader or `accelcal.io.devices`; `accelcal.io.devices` imports the readers.
The arguments every reader checks the same way (`check_chunk_size`, `ScanStart`), header
values checked before use (`header_number`), time order (`TimeOrder`), the decoded pieces of
the chunked readers (`in_time_order`, `_with_temperature`, `_rechunk`) and the ActiGraph
info.txt metadata.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import AccelcalWarning, InputError, Notice
from .._hints import Hint, hinted
from .._units import STANDARD_GRAVITY as STANDARD_GRAVITY
from ..recording import Recording
from .files import check_input_file

# --------------------------------------------------------------------------------------
# arguments


def check_chunk_size(size: Any) -> int:
    """`size` as an int: a positive integer (not a bool, not a float), or `InputError`.

    >>> check_chunk_size(1000)
    1000
    >>> check_chunk_size(2.5)
    Traceback (most recent call last):
    ...
    accelcal._errors.InputError: `chunk_size` must be a positive integer, got 2.5
    """
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
        raise InputError(f"`chunk_size` must be a positive integer, got {size!r}")
    return int(size)


def warn(text: str, kind: str, fix: str = "", stacklevel: int = 3) -> None:
    """Raise an `AccelcalWarning` carrying ``Notice(text, kind=kind, fix=fix)``."""
    warnings.warn(AccelcalWarning(Notice(text, kind=kind, fix=fix)), stacklevel=stacklevel)


@dataclass(frozen=True)
class ScanStart:
    """The checked arguments of a chunked device reader (``scan_x(path, *, chunk_size,
    units)``): the file, the chunk size, the factor from g to the output units and their
    name."""

    path: Path
    size: int
    scale: float
    units: str

    @classmethod
    def of(cls, path: Any, chunk_size: Any, units: str | None) -> ScanStart:
        size = check_chunk_size(chunk_size)
        scale = _unit_scale(units)
        return cls(check_input_file(path), size, scale, "g" if scale == 1.0 else "m/s^2")

    def batch(self, per_unit: int, low: int, high: int) -> int:
        """Units (blocks, pages, records) decoded together: about a quarter of a chunk, from
        `low` to `high`: bounded memory, few numpy calls per sample."""
        return int(min(high, max(low, -(-self.size // (4 * per_unit)))))


def note_repeats(order: TimeOrder, fs: float, meta: dict[str, Any]) -> None:
    """`order`'s warning, and ``meta["repeated_samples_dropped"]`` when samples were."""
    order.warn(fs)
    if order.dropped:
        meta["repeated_samples_dropped"] = order.dropped


# --------------------------------------------------------------------------------------
# header values

MAX_RATE_HZ = 100_000.0  # no wearable or IMU samples faster; a larger header rate is damage


def _unit_scale(units: str | None) -> float:
    if units is None or units == "g":
        return 1.0
    if units == "m/s^2":
        return STANDARD_GRAVITY
    raise InputError(
        hinted(Hint("units", units), " is not available for device files; they are read in "
               "'g' (or converted to 'm/s^2')")
    )


def shown(text: str, width: int = 40) -> str:
    """`text` for a message: cut to `width` characters (a damaged field can be long)."""
    return text if len(text) <= width else text[: width - 3] + "..."


def header_number(
    p: Path, field: str, value: Any, *, low: float, high: float, unit: str = ""
) -> float | None:
    """A numeric header field, checked: None when absent, else a finite number in [low, high].

    `field` names it for the message ("the header's Measurement Frequency").
    Header values are taken from the file as text ("100 Hz", "12,5"); a value that is not a
    number, not finite or out of range is an `InputError` naming the field and the value, so
    that a damaged header never reaches the arithmetic (a rate of 0 or 1e308, a scale of 0).
    """
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    text = str(value).strip()
    try:
        number = float(text.removesuffix(unit).strip().replace(",", ".") if unit else text)
    except ValueError:
        number = float("nan")
    if not (math.isfinite(number) and low <= number <= high):
        raise InputError(
            f"{p}: {field} is {shown(text)!r}, not a number from {low:g} to {high:g}"
            f"{' ' + unit if unit else ''}; the file is damaged: re-export it from the device"
        )
    return number


def _to_float(value: Any) -> float | None:
    try:
        return float(str(value).replace(",", "."))
    except (TypeError, ValueError):
        return None


def _range_from_text(text: Any) -> float | None:
    """'-8 to 8' -> 8.0."""
    if not text:
        return None
    nums = [abs(float(x)) for x in re.findall(r"-?\d+(?:\.\d+)?", str(text))]
    return max(nums) if nums else None


def _nominal_fs(header_rate: Any, time: np.ndarray) -> float:
    try:
        rate = float(str(header_rate).replace("Hz", "").replace(",", ".").strip())
    except (TypeError, ValueError):
        rate = float("nan")
    if np.isfinite(rate) and 0 < rate <= MAX_RATE_HZ:
        return rate
    if time.size > 1:
        dt = float(np.median(np.diff(time)))
        if dt > 0:
            return 1.0 / dt
    raise InputError("cannot tell the sample rate: the header has none and too few samples")


def _warn_skipped(p: Path, n: int, what: str) -> None:
    if n:
        warn(f"{p}: {n} corrupt {what} skipped (checksum failed); their samples are missing",
             "corrupt-data", "copy the file again from the device", stacklevel=4)


def _ranges_of(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open (start, stop) index pairs of the runs of True in `mask`."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


# --------------------------------------------------------------------------------------
# time order


def later_than_before(time: np.ndarray, last: float) -> np.ndarray:
    """(n,) bool: each time is later than `last` and than every time before it in `time`."""
    before = np.empty(time.size)
    before[0] = last
    np.maximum.accumulate(time[:-1], out=before[1:])
    np.maximum(before, last, out=before)
    return time > before


class TimeOrder:
    """Samples whose time repeats a stretch already read, found chunk by chunk (O(1) memory).

    Device files are sequences of self-timed blocks (.cwa blocks, GENEActiv pages, ActiGraph
    log records), each stamped with its own time by the device. A sample is kept when its
    time is later than every time before it. A stretch whose times were read already (a
    file appended to itself, blocks written twice) is a copy: it is dropped and `warn` says
    how much, since what it holds is already in the recording. A time before the
    recording's first sample cannot be a copy: the blocks are out of order (reversed,
    shuffled) and putting them back in order would be guessing, so `keep` refuses the file.
    Times that run forward are untouched: `keep` of a file in time order keeps every sample
    (the real recordings have strictly increasing times).

    The same instance is fed every chunk of one pass, in order; a pass over the same file
    gives the same decisions, so a survey pass can count what the decoding pass keeps.
    """

    def __init__(self, p: Path, unit: str) -> None:
        self.p, self.unit = p, unit
        self.first: float | None = None
        self.last = -math.inf
        self.seen = self.dropped = self.stretches = 0
        self.first_dropped: int | None = None
        self._dropping = False

    def keep(self, time: np.ndarray) -> np.ndarray | None:
        """Mask of the samples of this chunk to keep; None when all are kept."""
        n = int(time.size)
        if n == 0:
            return None
        if self.first is None:
            self.first = float(time[0])
        keep = later_than_before(time, self.last)
        early = time < self.first
        if early.any():
            i = int(np.argmax(early))
            raise InputError(
                f"{self.p}: time runs back at sample {self.seen + i} to {_when(time[i])}, "
                f"before the first sample ({_when(self.first)}): the {self.unit}s are out of "
                "order (the file is damaged); re-export it from the device"
            )
        self.last = max(self.last, float(np.max(time)))
        if keep.all():
            self.seen += n
            self._dropping = False
            return None
        drop = ~keep
        starts = drop.copy()
        starts[0] &= not self._dropping
        starts[1:] &= keep[:-1]
        if self.first_dropped is None:
            self.first_dropped = self.seen + int(np.argmax(drop))
        self.stretches += int(starts.sum())
        self.dropped += int(drop.sum())
        self.seen += n
        self._dropping = bool(drop[-1])
        return keep

    def advance(self, first: np.ndarray, last: np.ndarray, n: int) -> bool:
        """Blocks of `n` samples in all, in increasing time from `first` to `last` (each (k,)
        s): when every block starts after all before it, take them as `keep` would (all
        kept) and return True; else False (then give `keep` the samples). A survey's fast
        path."""
        if first.size == 0:
            return True
        if not (first[0] > self.last and np.all(first[1:] > last[:-1])):
            return False
        if self.first is None:
            self.first = float(first[0])
        self.last = float(last[-1])
        self.seen += n
        self._dropping = False
        return True

    def warn(self, fs: float) -> None:
        """One `AccelcalWarning` with how much was dropped (nothing when nothing was)."""
        if not self.dropped:
            return
        stretches = f"{self.stretches} stretch{'es' if self.stretches > 1 else ''}"
        warn(
            f"{self.p}: {self.dropped} samples ({self.dropped / fs:.1f} s) repeat times already "
            f"read ({stretches}, the first at sample {self.first_dropped}) and were dropped: "
            f"the file holds {self.unit}s written twice or with a damaged time",
            "repeated-time",
            stacklevel=4,
        )


def _when(t: float) -> str:
    """A device time (s since 1970, the device clock read as UTC) for a message."""
    import datetime as dt

    try:
        when = dt.datetime.fromtimestamp(round(float(t), 3), dt.timezone.utc)
    except (OverflowError, OSError, ValueError):
        return f"{float(t):.3f} s"
    return when.strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]


# --------------------------------------------------------------------------------------
# decoded pieces: time order, temperature, chunks of the chunked readers


@dataclass
class _Piece:
    """Decoded samples of one batch of blocks and the batch's per-block anchors."""

    time: np.ndarray  # (m,) float64 s
    acc: np.ndarray  # (m, 3) float64, g
    anchor_time: np.ndarray  # (k,) float64 s, time of each block's first sample
    anchor_temp: np.ndarray  # (k,) float64, degC
    temperature: np.ndarray | None = None  # (m,) degC, from the anchors
    imputed: np.ndarray | None = None  # (m,) bool, samples filled in (ActiGraph idle sleep)
    gyro: np.ndarray | None = None  # (m, 3) gyroscope, raw counts (Axivity AX6)
    # (first, last) s of each block's samples when each block's times strictly increase:
    # `in_time_order` then tests the blocks (`TimeOrder.advance`), not every sample
    span: tuple[np.ndarray, np.ndarray] | None = None

    def columns(self) -> dict[str, np.ndarray]:
        """The per-sample arrays: time, acc and, when present, temperature, imputed and
        gyro."""
        cols = {"time": self.time, "acc": self.acc}
        for name in ("temperature", "imputed", "gyro"):
            value = getattr(self, name)
            if value is not None:
                cols[name] = value
        return cols


def _seconds(t_ns: np.ndarray) -> np.ndarray:
    """float seconds as actfast's int64 ns become in accelcal.io.devices."""
    time = t_ns.astype(np.float64)
    time /= 1e9
    return time


def in_time_order(p: Path, unit: str, pieces: Iterator[_Piece]) -> Iterator[_Piece]:
    """The pieces without the samples whose time repeats (`TimeOrder`), as the survey
    counted them; temperature anchors that do not advance are dropped too."""
    order = TimeOrder(p, unit)
    last_anchor = -math.inf
    for piece in pieces:
        span = piece.span
        if span is not None and order.advance(*span, int(piece.time.size)):
            keep = None  # every block after all before it: `keep` would keep every sample
        else:
            keep = order.keep(piece.time)
        if keep is not None:
            piece.time, piece.acc = piece.time[keep], piece.acc[keep]
            if piece.gyro is not None:
                piece.gyro = piece.gyro[keep]
        if piece.anchor_time.size:
            later = later_than_before(piece.anchor_time, last_anchor)
            last_anchor = max(last_anchor, float(piece.anchor_time.max()))
            if not later.all():
                piece.anchor_time, piece.anchor_temp = (
                    piece.anchor_time[later],
                    piece.anchor_temp[later],
                )
        if piece.time.size:
            yield piece


def _with_temperature(pieces: Iterator[_Piece]) -> Iterator[_Piece]:
    """Interpolate the block temperatures onto the samples, one batch behind.

    A batch's samples need the last anchor of the batch before and the first of the batch
    after, so each batch is held until the next one is decoded. With anchors in time order
    this equals interpolating over the whole file at once.
    """
    prev: tuple[np.ndarray, np.ndarray] | None = None  # last anchor before `pending`
    pending: _Piece | None = None
    for piece in pieces:
        if pending is not None:
            _interp(pending, prev, (piece.anchor_time[:1], piece.anchor_temp[:1]))
            prev = (pending.anchor_time[-1:], pending.anchor_temp[-1:])
            yield pending
        pending = piece
    if pending is not None:
        _interp(pending, prev, None)
        yield pending


def _interp(
    piece: _Piece,
    before: tuple[np.ndarray, np.ndarray] | None,
    after: tuple[np.ndarray, np.ndarray] | None,
) -> None:
    t_low = [piece.anchor_time]
    values = [piece.anchor_temp]
    for side in (before, after):
        if side is not None:
            t_low.append(side[0])
            values.append(side[1])
    t = np.concatenate(t_low)
    v = np.concatenate(values)
    if t.size == 0:  # every anchor dropped (`in_time_order` of a damaged file)
        piece.temperature = np.full(piece.time.size, np.nan)
        return
    order = np.argsort(t, kind="stable")
    piece.temperature = np.interp(piece.time, t[order], v[order])


def _rechunk(
    pieces: Iterator[_Piece],
    size: int,
    fs: float,
    units: str,
    scale: float,
    meta: dict[str, Any],
    expected: int,
) -> Iterator[Recording]:
    """Cut the decoded batches into chunks of exactly `size` samples (the last: fewer).

    A chunk that lies inside one batch is a view of it; the others are filled into arrays
    allocated once per chunk (no list of pieces, no concatenation), sized by the samples
    still `expected` so that a short file does not allocate a whole chunk. Pieces with an
    ``imputed`` mask give each chunk its ``imputed_ranges`` (relative to the chunk).
    """
    start = 0

    def emit(cols: dict[str, np.ndarray]) -> Recording:
        nonlocal start
        acc = cols["acc"] * scale if scale != 1.0 else np.ascontiguousarray(cols["acc"])
        chunk_meta = {**meta, "chunk_start": start}
        if "imputed" in cols:
            chunk_meta["imputed_ranges"] = _ranges_of(cols["imputed"])
        rec = Recording(acc=acc, fs=fs, units=units, time=cols["time"],
                        temperature=cols.get("temperature"), metadata=chunk_meta,
                        gyro=cols.get("gyro"))
        start += len(cols["time"])
        return rec

    out: _Filling | None = None
    for piece in pieces:
        cols = piece.columns()
        m, pos = len(piece.time), 0
        while pos < m:
            if out is None and m - pos >= size:
                yield emit({k: a[pos : pos + size] for k, a in cols.items()})
                pos += size
                continue
            if out is None:
                out = _Filling(cols, min(size, max(expected - start, m - pos)))
            pos += out.take(cols, pos, size)
            if out.filled == size:
                yield emit(out.arrays)
                out = None
        del piece, cols
    if out is not None and out.filled:
        yield emit({k: a[: out.filled] for k, a in out.arrays.items()})


class _Filling:
    """A chunk being filled from several pieces: arrays allocated once, grown (doubled, up
    to the chunk size) only when more samples come than the survey counted."""

    def __init__(self, like: dict[str, np.ndarray], n: int) -> None:
        self.arrays = {k: np.empty((n, *a.shape[1:]), a.dtype) for k, a in like.items()}
        self.filled = 0

    def take(self, cols: dict[str, np.ndarray], pos: int, size: int) -> int:
        """Copy samples of `cols` from `pos` on; returns how many."""
        room = len(self.arrays["time"])
        if self.filled == room:
            grown = min(size, 2 * room)
            self.arrays = {k: np.concatenate([a, np.empty((grown - room, *a.shape[1:]), a.dtype)])
                           for k, a in self.arrays.items()}
            room = grown
        take = min(room - self.filled, len(cols["time"]) - pos)
        for k, a in self.arrays.items():
            a[self.filled : self.filled + take] = cols[k][pos : pos + take]
        self.filled += take
        return take


# --------------------------------------------------------------------------------------
# ActiGraph metadata (info.txt), for actfast's and pygt3x's paths and accelcal.io.gt3x


def _actfast_version() -> str:
    try:
        from importlib.metadata import version

        return f"actfast {version('actfast')}"
    except Exception:  # pragma: no cover
        return "actfast"


def check_actigraph_info(p: Path, info: Mapping[str, str]) -> None:
    """Refuse an info.txt whose rate, scale or range is not a plausible number."""
    header_number(p, "info.txt's Sample Rate", info.get("Sample Rate"), low=1, high=MAX_RATE_HZ)
    header_number(
        p, "info.txt's Acceleration Scale", info.get("Acceleration Scale"), low=1e-6, high=1e9
    )
    for key in ("Acceleration Min", "Acceleration Max"):
        header_number(p, f"info.txt's {key}", info.get(key), low=-1000, high=1000)


def _actigraph_meta(info: Mapping[str, Any], p: Path) -> dict[str, Any]:
    lo, hi = _to_float(info.get("Acceleration Min")), _to_float(info.get("Acceleration Max"))
    range_g = max(abs(lo), abs(hi)) if lo is not None and hi is not None and hi > 0 else None
    scale = _to_float(info.get("Acceleration Scale"))
    meta: dict[str, Any] = {
        "path": str(p),
        "format": "ActiGraph AGDC" if p.suffix.lower() == ".agdc" else "ActiGraph GT3X",
        "device": f"ActiGraph {info.get('Device Type') or ''}".strip(),
        "serial": info.get("Serial Number"),
        "firmware": info.get("Firmware"),
        "range_g": range_g,
        "timezone": info.get("TimeZone"),
        "corrupt_blocks": 0,
        "imputed_ranges": [],
    }
    if scale:
        meta["acceleration_scale"] = scale
    return meta


def _pygt3x_info_meta(info: Any, p: Path) -> dict[str, Any]:
    """`_actigraph_meta` of a pygt3x `Info` (the fields info.txt gives)."""
    return _actigraph_meta(
        {
            "Device Type": info.device_type,
            "Serial Number": info.serial_number,
            "Firmware": info.firmware,
            "Acceleration Min": info.acceleration_min,
            "Acceleration Max": info.acceleration_max,
            "Acceleration Scale": info.acceleration_scale,
            "TimeZone": info.timezone,
        },
        p,
    )
