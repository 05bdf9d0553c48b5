"""Chunked reader for GENEActiv .bin files in numpy, with memory bounded by the chunk.

`scan_geneactiv` returns a `RecordingStream`: every pass (each call of ``open_chunks``) reads
the file again from the first page, a batch of pages at a time (buffered reads of a few
hundred kB to a few MB), and yields `Recording` chunks of at most `chunk_size` samples.
Memory is proportional to the chunk and the batch, not to the file: a week at 100 Hz
(~60 M samples, a 750 MB file, 2.4 GB of decoded arrays) is read in pieces of a few MB.

The format (GENEActiv operating instructions, "Decoding .bin files"; GGIRread's
``GENEActivReader.cpp``; see ``shared/notes/device-formats.md``) is text: a header of
``Section`` / ``key:value`` lines (59 in practice), then pages of 10 lines, ``Recorded
Data``, ``Device Unique Serial Code``, ``Sequence Number``, ``Page Time``, ``Unassigned``,
``Temperature``, ``Battery voltage``, ``Device Status``, ``Measurement Frequency`` and one
line of 300 samples x 12 hex digits (x, y, z as 12-bit two's complement, then light and
button). The decoding reproduces actfast's whole-file reader sample by sample, so that
`accelcal.io.devices.scan_device` (this reader) and `accelcal.io.devices.read_device`
(actfast) agree:

- acceleration: ``(raw * 100 - offset) / gain`` g with the header's ``Calibration Data``,
  computed in float32 as actfast does, then returned as float64;
- time: the page's ``Page Time`` (``YYYY-MM-DD HH:MM:SS:mmm``) is the time of its first
  sample; sample ``i`` is ``i * trunc(1e9 / f)`` ns later, with ``f`` the page's
  ``Measurement Frequency`` and the division in float32 (actfast's integer-nanosecond
  spacing). Integer nanoseconds, then float64 seconds since the epoch (device clock read
  as UTC; the header's ``Time Zone`` is in ``metadata["timezone"]``, nothing is shifted);
- temperature: once per page (degC, at the page time), linearly interpolated onto the
  samples (ends held), as `accelcal.io.devices` does for the whole file;
- a page is **skipped** (its samples are missing; ``metadata["corrupt_blocks"]`` counts it
  and one `AccelcalWarning` says how many) when it does not have its 10 lines, its page
  time, temperature or frequency does not parse, or its data line is not hex or is longer
  than 300 samples. Lines outside any page (a damaged ``Recorded Data`` line, padding)
  count as one corrupt page per run. A page whose data line is short (a file cut inside a
  page) keeps its whole samples, as actfast does, and says so in a warning and in
  ``metadata["reader_warnings"]`` (pages counted from 0), as does a file with fewer pages
  than its header announces. The temperature of a page whose header is intact is used
  even when its data line is corrupt (as actfast does).

Time that repeats is dropped, and time before the first sample refused, as for .cwa blocks
(`accelcal.io._readers.TimeOrder`): each page carries its own ``Page Time``, so a page in time
already read is a copy of data the recording holds (``metadata["repeated_samples_dropped"]``,
one warning), while a page before the first one means the pages are out of order. Header
values the samples depend on (``Measurement Frequency``, ``Number of Pages``, ``Accelerometer
Range``, the calibration) must be finite numbers in range, or the file is refused naming the
field.

Pages are found by their ``Recorded Data`` line rather than counted in tens from the header,
so a page with a missing or extra line costs that page only (actfast loses every page
after it). actfast's other departures from this reader, on damaged pages only: a data line
longer than 300 samples is decoded (here: skipped), a missing frequency or temperature
becomes 1 Hz or 0 degC (here: the page is skipped).

Opening the stream makes one quick pass over the file (page headers and hex validity only,
in batches) to count the samples exactly (`RecordingStream.n_samples`) and the corrupt
pages; the samples are decoded on iteration.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from itertools import repeat
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from ..recording import RecordingStream
from ._readers import (
    MAX_RATE_HZ,
    ScanStart,
    TimeOrder,
    _nominal_fs,
    _Piece,
    _range_from_text,
    _rechunk,
    _seconds,
    _to_float,
    _with_temperature,
    header_number,
    in_time_order,
    note_repeats,
    shown,
    warn,
)

__all__ = ["SAMPLES_PER_PAGE", "scan_geneactiv"]

SAMPLES_PER_PAGE = 300
HEX_PER_SAMPLE = 12
HEX_PER_PAGE = SAMPLES_PER_PAGE * HEX_PER_SAMPLE
PAGE_LINES = 10
_MARKER = b"Recorded Data"
_SPLIT = b"\n" + _MARKER
_PAGE_BYTES = 3700  # a page on disk, about
_MAX_BATCH_PAGES = 2000
_MIN_BATCH_PAGES = 8
_SURVEY_BATCH_PAGES = 256
_MAX_HEADER_LINES = 500
_MAX_HEADER_LINE = 4096
_TIME = re.compile(rb"(\d{4})-(\d{1,2})-(\d{1,2}) (\d{1,2}):(\d{1,2}):(\d{1,2}):(\d{3})")
_EPOCH = datetime(1970, 1, 1)
_SECOND = timedelta(seconds=1)
_CALIBRATION_KEYS = ("x gain", "y gain", "z gain", "x offset", "y offset", "z offset")

#: ASCII byte -> hex digit value; 255 for a byte that is not a hex digit.
_HEX_VALUE = np.full(256, 255, dtype=np.uint8)
_HEX_VALUE[list(b"0123456789ABCDEFabcdef")] = [*range(16), *range(10, 16)]


@dataclass(frozen=True)
class _Header:
    """What the header says: its sections as text, the calibration, where the data start."""

    sections: dict[str, dict[str, str]]
    gain: np.ndarray  # (3,) float32
    offset: np.ndarray  # (3,) float32
    data_offset: int


@dataclass
class _Batch:
    """The pages of one read: per page with samples, and per temperature anchor."""

    page_ns: np.ndarray  # (k,) int64, time of each page's first sample
    period_ns: np.ndarray  # (k,) int64, sample spacing of each page
    counts: np.ndarray  # (k,) int64, samples per page (300, fewer when truncated)
    data: bytes  # k * 1800: 6 bytes per sample (hex decoded), short pages padded with 0
    anchor_ns: np.ndarray  # (j,) int64, page times of the temperature values
    anchor_temp: np.ndarray  # (j,) float64, degC (float32 values, as actfast parses them)
    pages: int = 0  # pages seen: Recorded Data lines and runs of stray lines
    corrupt: int = 0  # pages skipped, runs of stray lines
    truncated: list[tuple[int, int]] = field(default_factory=list)  # (page, samples kept)
    first_rate: float | None = None  # the first good page's frequency, Hz


# --------------------------------------------------------------------------------------
# public API


def scan_geneactiv(
    path: Any, *, chunk_size: int = 1_000_000, units: str | None = None
) -> RecordingStream:
    """Open a GENEActiv .bin file for reading in chunks of at most `chunk_size` samples.

    Parameters
    ----------
    path : str or Path
        A GENEActiv (1.1, 1.2) .bin file, the text format that starts "Device Identity".
    chunk_size : int
        Samples per chunk (the last one may be shorter). Memory while iterating is a few
        times the chunk's arrays, whatever the length of the file.
    units : {"g", "m/s^2"}, optional
        Units of the acceleration; default g.

    Returns
    -------
    RecordingStream
        ``n_samples`` is exact; ``metadata`` has the keys of `accelcal.io.devices`'s
        GENEActiv reader (``path``, ``format``, ``reader``, ``device``, ``serial``,
        ``firmware``, ``range_g``, ``timezone``, ``device_calibration``, ``header_pages``
        when the header has it, ``sample_rate``, ``corrupt_blocks`` (pages skipped),
        ``imputed_ranges``, ``reader_warnings`` when there were problems). Each chunk's
        metadata adds ``chunk_start``, the index of its first sample in the whole recording.

    Raises
    ------
    InputError
        The file is missing, is not a GENEActiv .bin file, its calibration is unreadable, or
        it holds no readable sample.
    """
    start = ScanStart.of(path, chunk_size, units)
    p = start.path
    header = _read_header(p)
    n_samples, pages, corrupt, truncated, first_rate, order = _survey(p, header)
    if n_samples == 0:
        what = f"{_plural(pages, 'page')}, none readable" if pages else "no data pages"
        raise InputError(f"{p}: the GENEActiv file holds no accelerometer samples ({what})")
    meta = _metadata(p, header, first_rate)
    meta["corrupt_blocks"] = corrupt
    _note_damage(p, meta, pages, truncated)
    fs = meta["sample_rate"]
    note_repeats(order, fs, meta)
    batch = start.batch(SAMPLES_PER_PAGE, _MIN_BATCH_PAGES, _MAX_BATCH_PAGES)

    def open_chunks() -> Iterator[Any]:
        pieces = _with_temperature(in_time_order(p, "page", _decode(p, header, batch)))
        return _rechunk(pieces, start.size, fs, start.units, start.scale, meta, n_samples)

    return RecordingStream(
        open_chunks=open_chunks, fs=fs, units=start.units, metadata=meta, n_samples=n_samples
    )


def _note_damage(
    p: Path, meta: dict[str, Any], pages: int, truncated: list[tuple[int, int]]
) -> None:
    """The warnings (and ``reader_warnings``) of skipped, truncated and missing pages."""
    corrupt = meta["corrupt_blocks"]
    problems = [f"page {i} is truncated: {k} of 300 samples kept" for i, k in truncated]
    announced = meta.get("header_pages")
    if announced is not None and pages < announced:
        problems.append(f"the header announces {announced} pages, the file holds {pages}")
    if problems:
        meta["reader_warnings"] = problems
    if corrupt:
        warn(f"{p}: {_plural(corrupt, 'corrupt page')} skipped (missing lines, unreadable page "
             "header or data line, or lines outside any page); their samples are missing",
             "corrupt-data", "copy the file again from the device", stacklevel=4)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        warn(f"{p}: the file is incomplete: {problems[0]}{more}; the rest is missing",
             "incomplete-file", "copy the file again from the device", stacklevel=4)


def _plural(n: int, what: str) -> str:
    return f"{n} {what}" if n == 1 else f"{n} {what}s"


# --------------------------------------------------------------------------------------
# header


def _read_header(p: Path) -> _Header:
    """The header's lines up to the first ``Recorded Data`` line, as actfast reads them."""
    sections: dict[str, dict[str, str]] = {}
    category = ""
    try:
        with p.open("rb") as f:
            first = f.readline(_MAX_HEADER_LINE)
            if not first.startswith(b"Device Identity"):
                raise InputError(f"{p}: not a GENEActiv .bin file (no 'Device Identity' line)")
            line = first
            for _ in range(_MAX_HEADER_LINES):
                if line.strip() == _MARKER or not line:
                    break
                if len(line) >= _MAX_HEADER_LINE:
                    raise InputError(f"{p}: not a GENEActiv .bin file (binary header)")
                text = line.decode("utf-8", errors="replace").strip()
                if text:
                    key, colon, value = text.partition(":")
                    if not colon:
                        category = text
                    else:
                        sections.setdefault(category, {})[key] = value
                pos = f.tell()
                line = f.readline(_MAX_HEADER_LINE)
            else:
                raise InputError(f"{p}: not a GENEActiv .bin file (no 'Recorded Data' line)")
            data_offset = pos if line else f.tell()
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror}") from None
    cal = sections.get("Calibration Data", {})
    values = {}
    for key in _CALIBRATION_KEYS:
        try:
            values[key] = int(cal.get(key, "").strip())
        except ValueError:
            raise InputError(
                f"{p}: the header's Calibration Data has no valid '{key}' "
                f"(got {shown(str(cal.get(key)))!r}); the samples cannot be converted to g"
            ) from None
        if abs(values[key]) >= 2**31:
            raise InputError(
                f"{p}: the header's Calibration Data '{key}' is {shown(str(values[key]))}, "
                "not a 32-bit integer; the file is damaged: re-export it from the device"
            )
    gain = np.array([values[f"{a} gain"] for a in "xyz"], dtype=np.float32)
    if np.any(gain == 0):
        raise InputError(f"{p}: the header's Calibration Data has a zero gain")
    offset = np.array([values[f"{a} offset"] for a in "xyz"], dtype=np.float32)
    _check_header(p, sections)
    return _Header(sections=sections, gain=gain, offset=offset, data_offset=data_offset)


def _check_header(p: Path, sections: dict[str, dict[str, str]]) -> None:
    """Refuse a header whose rate, page count or range is not a plausible number."""
    rate = sections.get("Configuration Info", {}).get("Measurement Frequency")
    header_number(
        p, "the header's Measurement Frequency", rate, low=1e-3, high=MAX_RATE_HZ, unit="Hz"
    )
    pages = sections.get("Memory Status", {}).get("Number of Pages")
    header_number(p, "the header's Number of Pages", pages, low=0, high=1e12)
    text = sections.get("Device Capabilities", {}).get("Accelerometer Range")
    range_g = _range_from_text(text)
    if range_g is not None and not (math.isfinite(range_g) and 0 < range_g <= 1000):
        raise InputError(
            f"{p}: the header's Accelerometer Range is {shown(str(text))!r}, not a range of "
            "0 to 1000 g; "
            "the file is damaged: re-export it from the device"
        )


def _metadata(p: Path, header: _Header, first_rate: float | None) -> dict[str, Any]:
    """The metadata keys and values of `accelcal.io.devices`'s actfast GENEActiv path."""
    ident = header.sections.get("Device Identity", {})
    conf = header.sections.get("Configuration Info", {})
    caps = header.sections.get("Device Capabilities", {})
    meta: dict[str, Any] = {
        "path": str(p),
        "reader": "accelcal.io.geneactiv (numpy)",
        "corrupt_blocks": 0,
        "imputed_ranges": [],
        "format": "GENEActiv BIN",
        "device": " ".join(
            str(x) for x in (ident.get("Device Type", "GENEActiv"), ident.get("Device Model")) if x
        ),
        "serial": ident.get("Device Unique Serial Code"),
        "firmware": ident.get("Device Firmware Version"),
        "range_g": _range_from_text(caps.get("Accelerometer Range")),
        "timezone": conf.get("Time Zone"),
        "device_calibration": dict(header.sections.get("Calibration Data", {})),
    }
    pages = _to_float(header.sections.get("Memory Status", {}).get("Number of Pages"))
    if pages is not None:
        meta["header_pages"] = int(pages)
    try:
        meta["sample_rate"] = _nominal_fs(conf.get("Measurement Frequency"), np.empty(0))
    except InputError:  # no rate in the header: the first readable page's
        meta["sample_rate"] = _nominal_fs(first_rate, np.empty(0))
    return meta


# --------------------------------------------------------------------------------------
# pages


def _texts(p: Path, offset: int, block: int) -> Iterator[tuple[bytes, bool]]:
    """Whole pages of text, about `block` bytes at a time, each starting at a page.

    Yields ``(text, continues)``: `text` ends before a ``Recorded Data`` line (or at the end
    of the file); `continues` is True when a run of text without pages was cut at the end
    of `text` (bounded memory) and goes on in the next one.
    """
    carry = b""
    with p.open("rb") as f:
        f.seek(offset)
        while True:
            data = f.read(block)
            if not data:
                if carry:
                    yield carry, False
                return
            buf = carry + data if carry else data
            cut = buf.rfind(_SPLIT)
            if cut >= 0:
                yield buf[: cut + 1], False
                carry = buf[cut + 1 :]
            elif len(buf) > 4 * block + len(_SPLIT):  # no page for this long: junk
                keep = len(_SPLIT)
                yield buf[:-keep], True
                carry = buf[-keep:]
            else:
                carry = buf


def _page_time_ns(value: bytes) -> int | None:
    m = _TIME.fullmatch(value)
    if m is None:
        return None
    y, mo, d, h, mi, s, ms = (int(g) for g in m.groups())
    try:
        t = datetime(y, mo, d, h, mi, s)
    except ValueError:
        return None
    return ((t - _EPOCH) // _SECOND) * 1_000_000_000 + ms * 1_000_000


def _number(value: bytes) -> float | None:
    try:
        v = float(value)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def _page_fields(lines: list[bytes]) -> tuple[int | None, float | None, float | None]:
    """(page time ns, temperature, frequency) from the lines of a page before its data."""
    t_ns = temp = freq = None
    for raw in lines:
        key, colon, value = raw.strip().partition(b":")
        if not colon:
            continue
        if key == b"Page Time":
            t_ns = _page_time_ns(value.strip())
        elif key == b"Temperature":
            temp = _number(value)
        elif key == b"Measurement Frequency":
            freq = _number(value)
    return t_ns, temp, freq


def _periods_ns(freq: np.ndarray) -> np.ndarray:
    """actfast's sample spacing, ``(1e9 / f) as i64`` in float32; 0 where unusable (a
    rate above `MAX_RATE_HZ`, whose samples would not be apart in float seconds)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        period = np.float32(1e9) / np.asarray(freq, dtype=np.float64).astype(np.float32)
        ok = np.isfinite(period) & (period >= 1e9 / MAX_RATE_HZ) & (period < 1e12)
    return np.where(ok, period, 0).astype(np.int64)


def _parse(text: bytes, first_page: int, junk_open: bool) -> _Batch:
    """Split `text` into pages; check each page's lines and the hex digits of its data."""
    if text.startswith(_MARKER):
        batch = _parse_regular(text)
        if batch is not None:
            return batch
    return _parse_pages(text, first_page, junk_open)


def _parse_pages(text: bytes, first_page: int, junk_open: bool) -> _Batch:
    """Page by page: for any text, with damaged pages found and counted one by one."""
    parts = text.split(_SPLIT)
    lead = parts[0]
    if lead.startswith(_MARKER):
        parts[0] = lead[len(_MARKER) :]
        stray = False
    else:  # text before the first page: stray lines (or the tail of a run already counted)
        parts = parts[1:]
        stray = bool(lead.strip()) and not junk_open
    pages: list[tuple[int, float, float, int, bytes]] = []  # time, temp, freq, index, hex
    anchor_ns: list[int] = []
    anchor_temp: list[float] = []
    corrupt = int(stray)
    index = first_page + corrupt  # pages seen so far, a run of stray lines counting as one
    for body in parts:
        index += 1
        lines = body.split(b"\n")
        if len(lines) < PAGE_LINES or lines[0].strip():
            corrupt += 1
            continue
        t_ns, temp, freq = _page_fields(lines[1 : PAGE_LINES - 1])
        if t_ns is None or temp is None:
            corrupt += 1
            continue
        anchor_ns.append(t_ns)  # kept even when the data line is bad, as actfast
        anchor_temp.append(temp)
        data = lines[PAGE_LINES - 1].strip()
        n = len(data) // HEX_PER_SAMPLE
        tail = any(x.strip() for x in lines[PAGE_LINES:])
        if freq is None or not 0 < n <= SAMPLES_PER_PAGE or (tail and n < SAMPLES_PER_PAGE):
            corrupt += 1  # (lines after a short data line: the page is damaged)
            continue
        corrupt += tail  # a whole page followed by stray lines (padding): count the run
        pages.append((t_ns, temp, freq, index - 1, data))
        index += tail
    period = _periods_ns(np.array([pg[2] for pg in pages], dtype=np.float64))
    hex_digits = [
        data[: len(data) - len(data) % 2].ljust(HEX_PER_PAGE, b"0")  # short: whole samples
        for *_, data in pages
    ]
    if hex_digits:
        values = _HEX_VALUE[np.frombuffer(b"".join(hex_digits), np.uint8)]
        good = (values.reshape(len(pages), HEX_PER_PAGE).max(axis=1) != 255) & (period > 0)
        del values
    else:
        good = np.ones(0, dtype=bool)
    corrupt += int(np.count_nonzero(~good))
    kept = [pg for pg, ok in zip(pages, good.tolist(), strict=True) if ok]
    counts = [len(pg[4]) // HEX_PER_SAMPLE for pg in kept]
    return _Batch(
        page_ns=np.array([pg[0] for pg in kept], dtype=np.int64),
        period_ns=period[good],
        counts=np.array(counts, dtype=np.int64),
        data=bytes.fromhex(
            b"".join(h for h, ok in zip(hex_digits, good, strict=True) if ok).decode()
        ),
        anchor_ns=np.array(anchor_ns, dtype=np.int64),
        anchor_temp=np.array(anchor_temp, dtype=np.float32).astype(np.float64),
        pages=index - first_page,
        corrupt=corrupt,
        truncated=[(pg[3], n) for pg, n in zip(kept, counts, strict=True) if n < SAMPLES_PER_PAGE],
        first_rate=kept[0][2] if kept else None,
    )


_FIXED = (  # the lines of a page other than time, temperature, frequency and data
    (1, b"Device Unique Serial Code"),
    (2, b"Sequence Number"),
    (4, b"Unassigned"),
    (6, b"Battery voltage"),
    (7, b"Device Status"),
)
_TIME_PREFIX = b"Page Time:"
_TIME_LAYOUT = b"0000-00-00 00:00:00:000"
_DAYS_IN_MONTH = np.array([31, 31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31])


def _parse_regular(text: bytes) -> _Batch | None:
    """Whole-batch parse of the usual case, every page of the 10 lines in the usual order.

    Gives the batch `_parse_pages` gives, or None when anything departs from the usual
    layout (then `_parse_pages` looks at each page).
    """
    lines = text.split(b"\n")
    if lines[-1] == b"":
        lines.pop()
    k, rest = divmod(len(lines), PAGE_LINES)
    marker = lines[0]
    cr = len(marker) - len(_MARKER)
    if rest or k == 0 or cr not in (0, 1) or marker != _MARKER + b"\r" * cr:
        return None
    if lines[0::PAGE_LINES].count(marker) != k:
        return None
    for i, name in _FIXED:
        if not all(map(bytes.startswith, lines[i::PAGE_LINES], repeat(name + b":"))):
            return None
    t_ns = _times_regular(lines[3::PAGE_LINES], cr)
    temp = _values_regular(lines[5::PAGE_LINES], b"Temperature:")
    freq = _values_regular(lines[8::PAGE_LINES], b"Measurement Frequency:")
    data = _hex_regular(lines[9::PAGE_LINES], cr)
    if t_ns is None or temp is None or freq is None or data is None:
        return None
    period = _periods_ns(freq)
    if not np.all(period > 0):
        return None
    return _Batch(
        page_ns=t_ns,
        period_ns=period,
        counts=np.full(k, SAMPLES_PER_PAGE, dtype=np.int64),
        data=data,
        anchor_ns=t_ns,
        anchor_temp=temp.astype(np.float32).astype(np.float64),
        pages=k,
        first_rate=float(freq[0]),
    )


def _values_regular(lines: list[bytes], prefix: bytes) -> np.ndarray | None:
    """The numbers after `prefix` (float64, finite), or None."""
    if not all(map(bytes.startswith, lines, repeat(prefix))):
        return None
    try:
        values = np.array(list(map(float, (x[len(prefix) :] for x in lines))))
    except ValueError:
        return None
    return values if np.all(np.isfinite(values)) else None


def _times_regular(lines: list[bytes], cr: int) -> np.ndarray | None:
    """``Page Time:YYYY-MM-DD HH:MM:SS:mmm`` lines to int64 ns since 1970, or None."""
    width = len(_TIME_PREFIX) + len(_TIME_LAYOUT) + cr
    joined = b"".join(lines)
    if len(joined) != width * len(lines) or len(set(map(len, lines))) != 1:
        return None
    a = np.frombuffer(joined, np.uint8).reshape(len(lines), width)
    head = np.frombuffer(_TIME_PREFIX, np.uint8)
    layout = np.frombuffer(_TIME_LAYOUT, np.uint8)
    body = a[:, len(_TIME_PREFIX) : len(_TIME_PREFIX) + len(_TIME_LAYOUT)]
    is_digit = layout == ord("0")
    d = body.astype(np.int64) - ord("0")
    if not (
        np.all(a[:, : len(_TIME_PREFIX)] == head)
        and np.all(body[:, ~is_digit] == layout[~is_digit])
        and np.all((d[:, is_digit] >= 0) & (d[:, is_digit] <= 9))
        and (cr == 0 or np.all(a[:, -1] == ord("\r")))
    ):
        return None

    def num(a0: int, a1: int) -> np.ndarray:
        out = np.zeros(len(d), dtype=np.int64)
        for j in range(a0, a1):
            out = out * 10 + d[:, j]
        return out

    year, month, day = num(0, 4), num(5, 7), num(8, 10)
    hour, minute, second, milli = num(11, 13), num(14, 16), num(17, 19), num(20, 23)
    leap = (year % 4 == 0) & ((year % 100 != 0) | (year % 400 == 0))
    dim = _DAYS_IN_MONTH[month.clip(0, 12)] + ((month == 2) & leap)
    if not np.all(
        (year >= 1)
        & (month >= 1)
        & (month <= 12)
        & (day >= 1)
        & (day <= dim)
        & (hour < 24)
        & (minute < 60)
        & (second < 60)
    ):
        return None
    # days from civil (H. Hinnant)
    y = year - (month <= 2)
    era = y // 400
    yoe = y - era * 400
    mp = np.where(month > 2, month - 3, month + 9)
    doe = yoe * 365 + yoe // 4 - yoe // 100 + (153 * mp + 2) // 5 + day - 1
    days = era * 146097 + doe - 719468
    seconds = days * 86400 + hour * 3600 + minute * 60 + second
    return seconds * 1_000_000_000 + milli * 1_000_000


def _hex_regular(lines: list[bytes], cr: int) -> bytes | None:
    """The data lines (300 samples each) as bytes, 6 per sample, or None."""
    if len(set(map(len, lines))) != 1 or len(lines[0]) != HEX_PER_PAGE + cr:
        return None
    joined = b"".join(lines)
    if cr:
        a = np.frombuffer(joined, np.uint8).reshape(len(lines), HEX_PER_PAGE + 1)
        if not np.all(a[:, -1] == ord("\r")):
            return None
        joined = a[:, :-1].tobytes()
    try:  # fromhex skips whitespace: a short result means there was some
        data = bytes.fromhex(joined.decode("ascii"))
    except (ValueError, UnicodeDecodeError):
        return None
    return data if len(data) * 2 == len(joined) else None


def _batches(p: Path, header: _Header, batch_pages: int) -> Iterator[_Batch]:
    pages = 0
    junk_open = False
    for text, continues in _texts(p, header.data_offset, batch_pages * _PAGE_BYTES):
        batch = _parse(text, pages, junk_open)
        pages += batch.pages
        junk_open = continues
        yield batch


def _survey(
    p: Path, header: _Header
) -> tuple[int, int, int, list[tuple[int, int]], float | None, Any]:
    """One pass over the pages: the samples `in_time_order` keeps, pages, corrupt pages,
    truncated pages, first rate, and the `TimeOrder` of the pass (for its warning)."""
    n_samples = pages = corrupt = 0
    truncated: list[tuple[int, int]] = []
    first_rate = None
    order = TimeOrder(p, "page")
    try:
        for batch in _batches(p, header, _SURVEY_BATCH_PAGES):
            n_samples += _kept(order, batch)
            pages += batch.pages
            corrupt += batch.corrupt
            truncated += batch.truncated
            if first_rate is None:
                first_rate = batch.first_rate
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror}") from None
    return n_samples, pages, corrupt, truncated, first_rate, order


def _kept(order: Any, batch: _Batch) -> int:
    """The samples of `batch` that `in_time_order` keeps (pages in order: all of them)."""
    has = batch.counts > 0
    first = batch.page_ns[has]
    last = first + (batch.counts[has] - 1) * batch.period_ns[has]
    if order.advance(_seconds(first), _seconds(last), int(batch.counts.sum())):
        return int(batch.counts.sum())
    time = _seconds(_times_ns(batch))
    keep = order.keep(time)
    return time.size if keep is None else int(np.count_nonzero(keep))


def _times_ns(batch: _Batch) -> np.ndarray:
    """(m,) int64 ns of the samples of `batch`, page by page."""
    steps = np.arange(SAMPLES_PER_PAGE, dtype=np.int64)
    t_ns = batch.page_ns[:, None] + batch.period_ns[:, None] * steps[None, :]
    if np.all(batch.counts == SAMPLES_PER_PAGE):
        return t_ns.reshape(-1)
    return t_ns[steps[None, :] < batch.counts[:, None]]


# --------------------------------------------------------------------------------------
# decoding


def _decode(p: Path, header: _Header, batch_pages: int) -> Iterator[_Piece]:
    """Decoded samples per batch of pages, with the batch's temperature anchors."""
    steps = np.arange(SAMPLES_PER_PAGE, dtype=np.int64)
    for batch in _batches(p, header, batch_pages):
        if batch.anchor_ns.size == 0:  # nothing readable: no samples either
            continue
        k = batch.counts.size
        b = np.frombuffer(batch.data, np.uint8).reshape(k, SAMPLES_PER_PAGE, 6)
        # 6 bytes per sample, 12 bits per axis, most significant first: x = b0 and the
        # high half of b1, y = its low half and b2, z = b3 and the high half of b4; light
        # and button follow.
        raw = np.empty((k, SAMPLES_PER_PAGE, 3), dtype=np.int16)
        raw[:, :, 0] = (b[:, :, 0].astype(np.int16) << 4) | (b[:, :, 1] >> 4)
        raw[:, :, 1] = ((b[:, :, 1] & 0x0F).astype(np.int16) << 8) | b[:, :, 2]
        raw[:, :, 2] = (b[:, :, 3].astype(np.int16) << 4) | (b[:, :, 4] >> 4)
        del b
        raw -= (raw & 0x800) << 1  # 12-bit two's complement
        acc32 = raw.astype(np.float32)
        del raw
        acc32 *= np.float32(100.0)
        acc32 -= header.offset
        acc32 /= header.gain  # float32 throughout, as actfast
        if np.all(batch.counts == SAMPLES_PER_PAGE):
            acc32 = acc32.reshape(-1, 3)
        else:
            acc32 = acc32[steps[None, :] < batch.counts[:, None]]
        acc = acc32.astype(np.float64)
        del acc32
        time = _seconds(_times_ns(batch))
        yield _Piece(
            time=time,
            acc=acc,
            anchor_time=batch.anchor_ns.astype(np.float64) / 1e9,
            anchor_temp=batch.anchor_temp,
        )
