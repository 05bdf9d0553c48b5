"""GENEActiv .bin pages: the text of a batch of pages split, checked and turned into
arrays (`_Batch`), for `accelcal.io.geneactiv`.

`_parse` takes the whole-batch path (`_parse_regular`: every page of the 10 usual lines, at
numpy speed; compiled, `_parse_compiled`, when asked) and falls back to the page-by-page
path (`_parse_pages`), which finds damaged pages and counts them one by one; all give the
same batch for intact pages.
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

from .._kernel_path import kernels as _kernels
from ._readers import MAX_RATE_HZ

__all__ = ["PAGE_LINES", "SAMPLES_PER_PAGE"]

SAMPLES_PER_PAGE = 300
HEX_PER_SAMPLE = 12
HEX_PER_PAGE = SAMPLES_PER_PAGE * HEX_PER_SAMPLE
PAGE_LINES = 10
_MARKER = b"Recorded Data"
_SPLIT = b"\n" + _MARKER
_TIME = re.compile(rb"(\d{4})-(\d{1,2})-(\d{1,2}) (\d{1,2}):(\d{1,2}):(\d{1,2}):(\d{3})")
_EPOCH = datetime(1970, 1, 1)
_SECOND = timedelta(seconds=1)

#: ASCII byte -> hex digit value; 255 for a byte that is not a hex digit.
_HEX_VALUE = np.full(256, 255, dtype=np.uint8)
_HEX_VALUE[list(b"0123456789ABCDEFabcdef")] = [*range(16), *range(10, 16)]


@dataclass
class _Batch:
    """The pages of one read: per page with samples, and per temperature anchor."""

    page_ns: np.ndarray  # (k,) int64, time of each page's first sample
    period_ns: np.ndarray  # (k,) int64, sample spacing of each page
    counts: np.ndarray  # (k,) int64, samples per page (300, fewer when truncated)
    data: Any  # k * 1800 bytes: 6 per sample (hex decoded), short pages padded with 0
    anchor_ns: np.ndarray  # (j,) int64, page times of the temperature values
    anchor_temp: np.ndarray  # (j,) float64, degC (float32 values, as actfast parses them)
    pages: int = 0  # pages seen: Recorded Data lines and runs of stray lines
    corrupt: int = 0  # pages skipped, runs of stray lines
    truncated: list[tuple[int, int]] = field(default_factory=list)  # (page, samples kept)
    first_rate: float | None = None  # the first good page's frequency, Hz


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


def _text_views(p: Path, offset: int, block: int) -> Iterator[tuple[memoryview, bool]]:
    """`_texts` without copying the text: each one a view of a single buffer, valid until
    the next one is asked for (the compiled parser reads it in place)."""
    keep = len(_SPLIT)
    buf = bytearray(block + block // 4 + keep)  # a read and the usual carry (part of a page)
    view = memoryview(buf)
    have = 0  # bytes carried over at the front of buf
    with p.open("rb") as f:
        f.seek(offset)
        while True:
            if have + block > len(buf):  # a long carry (text without pages): a new buffer,
                grown = bytearray(have + block)  # the last view may still be in use
                grown[:have] = view[:have]
                buf, view = grown, memoryview(grown)
            got = 0
            while got < block:
                n = f.readinto(view[have + got : have + block])
                if not n:
                    break
                got += n
            if not got:
                if have:
                    yield view[:have], False
                return
            end = have + got
            cut = buf.rfind(_SPLIT, 0, end)
            if cut >= 0:
                yield view[: cut + 1], False
                rest = end - cut - 1
                buf[:rest] = bytes(view[cut + 1 : end])  # (a copy: the two may overlap)
            elif end > 4 * block + keep:  # no page for this long: junk
                yield view[: end - keep], True
                rest = keep
                buf[:rest] = bytes(view[end - keep : end])
            else:
                rest = end
            have = rest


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


def _parse(text: bytes | memoryview, first_page: int, junk_open: bool, *,
           compiled: bool = False, decode: bool = True) -> _Batch:
    """Split `text` into pages; check each page's lines and the hex digits of its data.

    `compiled`: try `_parse_compiled` first (its samples hex-decoded only when `decode`;
    else its ``data`` is empty, for a pass that only counts).
    """
    if text[: len(_MARKER)] == _MARKER:
        batch = _parse_compiled(text, decode) if compiled else None
        if batch is None:
            text = bytes(text)  # a view of `_text_views`: the numpy parsers take bytes
            batch = _parse_regular(text)
        if batch is not None:
            return batch
    return _parse_pages(bytes(text), first_page, junk_open)


def _parse_compiled(text: bytes | memoryview, decode: bool) -> _Batch | None:
    """`_parse_regular` in `accelcal._kernels.bin_pages`: the same batch, or None when the
    kernel does not take the text (any departure from the usual layout, or numbers that
    are not plain decimals: then `_parse_regular` decides)."""
    cap = len(text) // HEX_PER_PAGE + 1  # a page holds at least its data line
    page_ns, temp, freq = np.empty(cap, dtype=np.int64), np.empty(cap), np.empty(cap)
    data = np.empty(cap * HEX_PER_PAGE // 2, dtype=np.uint8) if decode else None
    k = _kernels.bin_pages(text, page_ns, temp, freq, data)
    if k < 0:
        return None
    period = _periods_ns(freq[:k])
    if not np.all(period > 0):
        return None
    return _Batch(
        page_ns=page_ns[:k],
        period_ns=period,
        counts=np.full(k, SAMPLES_PER_PAGE, dtype=np.int64),
        data=b"" if data is None else data[: k * HEX_PER_PAGE // 2],
        anchor_ns=page_ns[:k],
        anchor_temp=temp[:k].astype(np.float32).astype(np.float64),
        pages=k,
        first_rate=float(freq[0]),
    )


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
