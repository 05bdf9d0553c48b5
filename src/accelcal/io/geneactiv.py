"""Chunked reader for GENEActiv .bin files, with memory bounded by the chunk.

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
  computed in float32 as actfast does, and returned in float32 (float64 in m/s^2);
- time: the page's ``Page Time`` (``YYYY-MM-DD HH:MM:SS:mmm``) is the time of its first
  sample; sample ``i`` is ``i * trunc(1e9 / f)`` ns later, with ``f`` the page's
  ``Measurement Frequency`` and the division in float32 (actfast's integer-nanosecond
  spacing). Integer nanoseconds, then float64 seconds since the epoch (device clock read
  as UTC; the header's ``Time Zone`` is in ``metadata["timezone"]``, normalised in
  ``metadata["zone"]`` with ``time_is_local`` True, nothing is shifted);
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

Batches of pages in the usual layout (every page a device writes) are parsed, checked and
hex-decoded by `accelcal._kernels.bin_pages` and their samples converted by
``bin_samples``, with no Python per page; any other batch, and any number the kernel does
not read as a plain decimal, goes to the numpy parser (`_geneactiv_pages`), the reference
both are tested against sample for sample (``tests/test_io_compiled.py``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._clock import mark_local, zone_of_text
from .._errors import InputError
from .._kernel_path import kernels as _kernels
from ..recording import RecordingStream
from ._geneactiv_pages import _MARKER, SAMPLES_PER_PAGE, _Batch, _parse, _text_views, _texts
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
    later_than_before,
    note_repeats,
    shown,
    warn,
)

__all__ = ["SAMPLES_PER_PAGE", "scan_geneactiv"]

_PAGE_BYTES = 3700  # a page on disk, about
_MAX_BATCH_PAGES = 2000
_MIN_BATCH_PAGES = 8
_SURVEY_BATCH_PAGES = 256
_MAX_HEADER_LINES = 500
_MAX_HEADER_LINE = 4096
_CALIBRATION_KEYS = ("x gain", "y gain", "z gain", "x offset", "y offset", "z offset")


@dataclass(frozen=True)
class _Header:
    """What the header says: its sections as text, the calibration, where the data start."""

    sections: dict[str, dict[str, str]]
    gain: np.ndarray  # (3,) float32
    offset: np.ndarray  # (3,) float32
    data_offset: int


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
        ``firmware``, ``range_g``, ``timezone`` (the header's text; ``zone`` its offset
        ``+HH:MM`` when it states one, ``time_is_local``), ``device_calibration``, ``header_pages``
        when the header has it, ``sample_rate``, ``corrupt_blocks`` (pages skipped),
        ``imputed_ranges``, ``reader_warnings`` when there were problems). Each chunk's
        metadata adds ``chunk_start``, the index of its first sample in the whole recording.

    Raises
    ------
    InputError
        The file is missing, is not a GENEActiv .bin file, its calibration is unreadable, or
        it holds no readable sample.
    """
    # the compiled parser where the extension is built (and ACCELCAL_KERNELS allows it)
    return _scan(ScanStart.of(path, chunk_size, units), compiled=hasattr(_kernels, "bin_pages"))


def _scan(start: ScanStart, *, compiled: bool) -> RecordingStream:
    """`scan_geneactiv` with the compiled page parser and sample decoder (`compiled`) or
    the numpy ones, their reference. The compiled parser takes the batches of pages in the
    usual layout (every page of a device's file); the others go to the numpy parser."""
    p = start.path
    header = _read_header(p)
    n_samples, pages, corrupt, truncated, first_rate, order = _survey(p, header, compiled)
    if n_samples == 0:
        what = f"{_plural(pages, 'page')}, none readable" if pages else "no data pages"
        raise InputError(f"{p}: the GENEActiv file holds no accelerometer samples ({what})")
    meta = _metadata(p, header, first_rate)
    meta["reader"] = f"accelcal.io.geneactiv ({'compiled' if compiled else 'numpy'})"
    meta["corrupt_blocks"] = corrupt
    _note_damage(p, meta, pages, truncated)
    fs = meta["sample_rate"]
    note_repeats(order, fs, meta)
    batch = start.batch(SAMPLES_PER_PAGE, _MIN_BATCH_PAGES, _MAX_BATCH_PAGES)

    def open_chunks() -> Iterator[Any]:
        decoded = _decode(p, header, batch, compiled=compiled, float32=start.scale == 1.0)
        pieces = _with_temperature(in_time_order(p, "page", decoded))
        return _rechunk(pieces, start.size, fs, start.units, start.scale, meta, n_samples)

    if (compiled and start.scale == 1.0 and hasattr(_kernels, "bin_stats")
            and not order.dropped):
        # the still detector's pass: block sums straight from the pages (`_native_blocks`)
        open_chunks.blocks = lambda size: _native_blocks(p, header, batch, size, meta)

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
    mark_local(meta, zone_of_text(meta["timezone"]))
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


def _batches(p: Path, header: _Header, batch_pages: int, *, compiled: bool = False,
             decode: bool = True) -> Iterator[_Batch]:
    pages = 0
    junk_open = False
    texts = _text_views if compiled else _texts
    for text, continues in texts(p, header.data_offset, batch_pages * _PAGE_BYTES):
        batch = _parse(text, pages, junk_open, compiled=compiled, decode=decode)
        pages += batch.pages
        junk_open = continues
        yield batch


def _survey(
    p: Path, header: _Header, compiled: bool = False
) -> tuple[int, int, int, list[tuple[int, int]], float | None, Any]:
    """One pass over the pages: the samples `in_time_order` keeps, pages, corrupt pages,
    truncated pages, first rate, and the `TimeOrder` of the pass (for its warning)."""
    n_samples = pages = corrupt = 0
    truncated: list[tuple[int, int]] = []
    first_rate = None
    order = TimeOrder(p, "page")
    try:
        for batch in _batches(p, header, _SURVEY_BATCH_PAGES, compiled=compiled, decode=False):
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


def _span(batch: _Batch) -> tuple[np.ndarray, np.ndarray] | None:
    """The times (s) of the first and last sample of each page that holds samples, when
    the samples of every such page are apart in float seconds (a usable rate, `_periods_ns`,
    over four float steps at these times: then they strictly increase); else None."""
    has = batch.counts > 0
    if not has.any():
        return None
    first, period = batch.page_ns[has], batch.period_ns[has]
    last = first + (batch.counts[has] - 1) * period
    big = float(max(np.abs(first).max(), np.abs(last).max()))
    if not period.min() > 4.0 * (np.spacing(big) + 1e9 * np.spacing(big / 1e9)):
        return None
    return _seconds(first), _seconds(last)


def _times_ns(batch: _Batch) -> np.ndarray:
    """(m,) int64 ns of the samples of `batch`, page by page."""
    steps = np.arange(SAMPLES_PER_PAGE, dtype=np.int64)
    t_ns = batch.page_ns[:, None] + batch.period_ns[:, None] * steps[None, :]
    if np.all(batch.counts == SAMPLES_PER_PAGE):
        return t_ns.reshape(-1)
    return t_ns[steps[None, :] < batch.counts[:, None]]


# --------------------------------------------------------------------------------------
# decoding


def _decode(p: Path, header: _Header, batch_pages: int, *, compiled: bool = False,
            float32: bool = False) -> Iterator[_Piece]:
    """Decoded samples per batch of pages, with the batch's temperature anchors; compiled
    (`accelcal._kernels.bin_samples`, the same float32 operations) when asked, and then in
    float32 when `float32` (the values actfast computes; else float64, as the reference)."""
    steps = np.arange(SAMPLES_PER_PAGE, dtype=np.int64)
    gain, offset = header.gain.astype(np.float64), header.offset.astype(np.float64)
    for batch in _batches(p, header, batch_pages, compiled=compiled):
        if batch.anchor_ns.size == 0:  # nothing readable: no samples either
            continue
        k = batch.counts.size
        if compiled:
            acc32 = np.empty((k, SAMPLES_PER_PAGE, 3), dtype=np.float32)
            _kernels.bin_samples(batch.data, k * SAMPLES_PER_PAGE, gain, offset, acc32)
            if not np.all(batch.counts == SAMPLES_PER_PAGE):
                acc32 = acc32[steps[None, :] < batch.counts[:, None]]
            yield _Piece(
                time=_seconds(_times_ns(batch)),
                acc=acc32.reshape(-1, 3) if float32 else acc32.reshape(-1, 3).astype(np.float64),
                anchor_time=batch.anchor_ns.astype(np.float64) / 1e9,
                anchor_temp=batch.anchor_temp,
                span=_span(batch),
            )
            continue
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


# --------------------------------------------------------------------------------------
# the compiled decoder feeding the still detector: block sums, no array of samples


def _native_blocks(p: Path, header: _Header, batch_pages: int, size: int,
                   meta: dict[str, Any]) -> Iterator[Any]:
    """The still detector's block sums straight from the pages (`_kernels.bin_stats`):
    what `_decode` (compiled, float32), `in_time_order`, `_with_temperature` and the
    detector's block kernels give, to the bit, with no samples, times or temperatures in
    memory; `accelcal.io.cwa.BlockSums` per batch of pages. Only for a recording whose
    survey kept every sample (a page that repeats a time is an error here). A batch is
    summed once the next one's first temperature anchor is known, as `_with_temperature`
    interpolates it."""
    from .cwa import BlockSums

    order = TimeOrder(p, "page")
    gain, offset = header.gain.astype(np.float64), header.offset.astype(np.float64)
    carry = np.zeros(_BIN_CARRY)
    cols: list[np.ndarray] = []
    done = emitted = 0  # samples summed, rows given
    last_anchor = -math.inf

    def run(batch: _Batch, at: np.ndarray, av: np.ndarray, before, after,
            flush: bool) -> BlockSums:
        nonlocal cols, done, emitted
        t, v = [at], [av]
        for side in (before, after):
            if side is not None:
                t.append(side[0])
                v.append(side[1])
        xp, fp = np.concatenate(t), np.concatenate(v)
        rank = np.argsort(xp, kind="stable")
        n = int(batch.counts.sum())
        rows = (int(carry[0]) + n) // size + 1
        if not cols or len(cols[4]) < rows:
            cols = [np.empty((rows, 3)) for _ in range(4)] + [np.empty(rows) for _ in range(3)]
        got = _kernels.bin_stats(batch.data, batch.counts.astype(np.int64),
                                 batch.page_ns.astype(np.int64),
                                 batch.period_ns.astype(np.int64), gain, offset,
                                 np.ascontiguousarray(xp[rank], dtype=np.float64),
                                 np.ascontiguousarray(fp[rank], dtype=np.float64), size,
                                 flush, carry, *cols)
        first, done = emitted, done + n
        emitted += got
        m = min(done, emitted * size) - first * size
        return BlockSums({**meta, "chunk_start": first * size}, first, got, m,
                         *(c[:got] for c in cols))

    pending: tuple[_Batch, np.ndarray, np.ndarray] | None = None
    prev: tuple[np.ndarray, np.ndarray] | None = None  # the last anchor before `pending`
    for batch in _batches(p, header, batch_pages, compiled=True):
        if batch.anchor_ns.size == 0:  # nothing readable: no samples either
            continue
        n = int(batch.counts.sum())
        span = _span(batch)
        if (not (span is not None and order.advance(*span, n))
                and order.keep(_seconds(_times_ns(batch))) is not None):
            raise RuntimeError(f"{p}: a page repeats a time the survey did not find")
        at = batch.anchor_ns.astype(np.float64) / 1e9
        av = batch.anchor_temp
        later = later_than_before(at, last_anchor)  # as `in_time_order`
        last_anchor = max(last_anchor, float(at.max()))
        if not later.all():
            at, av = at[later], av[later]
        if n == 0:  # no samples: not a piece (`in_time_order`), its anchors serve none
            continue
        if pending is not None:
            yield run(*pending, prev, (at[:1], av[:1]), False)
            prev = (pending[1][-1:], pending[2][-1:])
        pending = (batch, at, av)
    if pending is not None:
        yield run(*pending, prev, None, True)


_BIN_CARRY = 20  # the partial sums of a block cut by the end of a batch (`bin_stats`)
