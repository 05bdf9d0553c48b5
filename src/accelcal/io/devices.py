"""Readers for wearable device files: Axivity .cwa, GENEActiv .bin, ActiGraph .gt3x/.agdc.

`read_device` returns one `Recording`; `scan_device` returns a `RecordingStream` of chunks.
Both give acceleration in g (float64, shape (n, 3)) and the same metadata.

Libraries: actfast (Rust, fast) decodes .cwa, GENEActiv .bin and most .gt3x files. Several
ActiGraph files (GT9X Link "ACTIVITY2" logs, the old NHANES layout, Insight Watch .agdc)
come out of actfast with zero samples and no warning; those are read with pygt3x, ActiGraph's
own reader. A file that yields no samples is an `InputError`, never an empty success.

Conventions of the returned `Recording`
---------------------------------------
``acc``
    (n, 3) float64 in g (or m/s^2 with ``units="m/s^2"``). ActiGraph .agdc files are raw LSB
    on disk; the factory calibration in the file (calibration.json, method 2) is applied, as
    ActiLife does (``metadata["factory_calibration_applied"]``).
``time``
    float64 seconds since 1970-01-01 of the **device clock read as UTC**: devices store local
    wall-clock time, as actfast and the reference exports give it. The header's time zone, when
    the format has one, is in ``metadata["timezone"]``; nothing is shifted.
``temperature``
    degC per sample where the device records it: Axivity (once per 512-byte block, Open
    Movement formula ``raw*75/256 - 50``), GENEActiv (once per 300-sample page) and ActiGraph
    .agdc (ADXL sensor temperature every few seconds, calibrated with the file's
    temperature_calibration.json). The low-rate values are linearly interpolated onto the
    sample times (held constant beyond the ends). ``None`` for .gt3x (no such channel).
``fs``
    The nominal rate from the header (median sample spacing when the header has none).
``metadata``
    ``path``, ``format``, ``reader``, ``device``, ``serial``, ``firmware``, ``range_g`` (when
    known), ``sample_rate``, ``timezone``, ``corrupt_blocks`` (checksum failures skipped by the
    reader; a warning says how many), ``imputed_ranges`` and format-specific extras
    (``gyro`` is not kept).

Damaged files
-------------
A damaged file is an `InputError` of one line naming the file and the damage, or, where the
records before the damage can be kept, a warning saying how much is lost. Header values are
checked (finite, in range) before any arithmetic uses them. Time that repeats a stretch
already read is dropped with a warning and time before the first sample refused
(`TimeOrder`), in `read_device` and in the chunked readers alike
(``metadata["repeated_samples_dropped"]`` when any was).

Idle-sleep mode (ActiGraph)
---------------------------
With idle-sleep mode on, an ActiGraph device stops sampling while still and the readers fill
the gap with copies of the last sample. actfast leaves the gap out (a jump in ``time``);
pygt3x fills it. Filled samples are flat (zero variance) and must not be taken for still
data, so their positions are listed in ``metadata["imputed_ranges"]``: a list of
``(start, stop)`` sample-index pairs, half-open, in the indexing of the `Recording` they sit
in (for the chunks of `scan_device`, relative to the chunk; ``metadata["chunk_start"]`` gives
the chunk's first index in the whole file). It is an empty list when nothing was imputed.
"""

from __future__ import annotations

import contextlib
import logging
import math
import re
import warnings
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import AccelcalWarning, InputError
from ..recording import Recording, RecordingStream
from .cwa import _unit_scale
from .files import check_input_file

__all__ = ["SUPPORTED_FORMATS", "detect_format", "read_device", "scan_device"]

SUPPORTED_FORMATS = "Axivity .cwa, GENEActiv .bin, ActiGraph .gt3x/.agdc"
STANDARD_GRAVITY = 9.80665
# .NET ticks (100 ns since 0001-01-01) at the Unix epoch.
_DOTNET_EPOCH_TICKS = 621_355_968_000_000_000


# --------------------------------------------------------------------------------------
# format detection


def detect_format(path: Any) -> str:
    """Name the device format of `path` from its first bytes.

    Returns one of ``"cwa"``, ``"geneactiv"``, ``"actigraph"``, ``"genea"``,
    ``"parmay-matrix"`` or ``"unknown"``.
    """
    p = Path(path)
    with p.open("rb") as f:
        head = f.read(1024)
    if head[:2] == b"MD" and len(head) >= 4 and head[2:4] == (1020).to_bytes(2, "little"):
        return "cwa"
    if head.startswith(b"Device Identity"):
        return "geneactiv"
    if head.startswith(b"GENEA/"):
        return "genea"
    if head[:4] == b"PK\x03\x04":
        return "actigraph"
    if head[512:516] == b"MDTC":
        return "parmay-matrix"
    return "unknown"


#: What a device file is a sequence of, self-timed (for the messages of `TimeOrder`).
_RECORD_UNIT = {"cwa": "data block", "geneactiv": "page", "actigraph": "log record"}

_UNSUPPORTED = {
    "genea": "the original GENEA (2010) .bin format",
    "parmay-matrix": "the Parmay Matrix .BIN format",
}


# --------------------------------------------------------------------------------------
# public API


def read_device(
    path: Any,
    *,
    units: str | None = None,
    fs: float | None = None,
    columns: Any = None,
    chunk_size: int | None = None,
    **_ignored: Any,
) -> Recording:
    """Read a whole device file into one `Recording` (acceleration in g).

    Parameters
    ----------
    path : str or Path
        An Axivity .cwa, GENEActiv .bin, ActiGraph .gt3x or .agdc file.
    units : {"g", "m/s^2"}, optional
        Units of the returned acceleration; default g.
    fs, columns, chunk_size
        Accepted for a uniform reader signature and ignored: device files carry their own
        rate and layout.

    Raises
    ------
    InputError
        The file is missing, of an unsupported format, corrupt beyond reading, or holds no
        accelerometer samples.
    """
    del fs, columns, chunk_size
    p = check_input_file(path)
    scale = _unit_scale(units)
    fmt = detect_format(p)
    if fmt in _UNSUPPORTED:
        raise InputError(
            f"{p}: {_UNSUPPORTED[fmt]} is not supported; supported device files: "
            f"{SUPPORTED_FORMATS}"
        )
    if fmt == "unknown":
        raise InputError(
            f"{p}: not a recognised device file; supported device files: {SUPPORTED_FORMATS}"
        )
    rec = _read_actigraph(p) if fmt == "actigraph" else _read_actfast(p, fmt)
    rec = _in_time_order(rec, _RECORD_UNIT[fmt])
    if scale != 1.0:
        rec = Recording(
            acc=rec.acc * scale,
            fs=rec.fs,
            units="m/s^2",
            time=rec.time,
            temperature=rec.temperature,
            metadata=rec.metadata,
        )
    return rec


def scan_device(
    path: Any,
    *,
    chunk_size: int = 1_000_000,
    units: str | None = None,
    fs: float | None = None,
    columns: Any = None,
    **_ignored: Any,
) -> RecordingStream:
    """Read a device file as a stream of `Recording` chunks of at most `chunk_size` samples.

    Axivity .cwa and GENEActiv .bin files are decoded chunk by chunk
    (`accelcal.io.cwa.scan_cwa`, `accelcal.io.geneactiv.scan_geneactiv`: memory bounded by
    the chunk, samples identical to `read_device`'s), and so are ActiGraph .gt3x files with a
    log.bin (`accelcal.io.gt3x.scan_gt3x`) when that reader reproduces `read_device` for
    them. Other ActiGraph files (.agdc, the old NHANES layout, the variants `scan_gt3x`
    refuses with `FallbackNeeded`) are read whole once, here, and iteration slices them.
    Every pass (each call of ``open_chunks``) starts again at the first sample. Each chunk's
    metadata adds ``chunk_start`` and has ``imputed_ranges`` relative to the chunk.
    """
    if chunk_size is None or int(chunk_size) < 1:
        raise InputError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    size = int(chunk_size)
    fmt = detect_format(check_input_file(path))
    if fmt == "cwa":
        from .cwa import scan_cwa

        return scan_cwa(path, chunk_size=size, units=units)
    if fmt == "geneactiv":
        from .geneactiv import scan_geneactiv

        return scan_geneactiv(path, chunk_size=size, units=units)
    if fmt == "actigraph" and Path(path).suffix.lower() == ".gt3x":
        from .gt3x import FallbackNeeded, scan_gt3x

        with contextlib.suppress(FallbackNeeded):
            return scan_gt3x(path, chunk_size=size, units=units)
    rec = read_device(path, units=units, fs=fs, columns=columns)

    def open_chunks() -> Iterator[Recording]:
        return _chunks(rec, size)

    return RecordingStream(
        open_chunks=open_chunks,
        fs=rec.fs,
        units=rec.units,
        metadata=rec.metadata,
        n_samples=len(rec),
    )


# --------------------------------------------------------------------------------------
# helpers shared by the readers


def _chunks(rec: Recording, size: int) -> Iterator[Recording]:
    ranges = list(rec.metadata.get("imputed_ranges", []))
    for start in range(0, len(rec), size):
        stop = min(start + size, len(rec))
        part = rec.slice(start, stop)
        local = [
            (max(a, start) - start, min(b, stop) - start)
            for a, b in ranges
            if a < stop and b > start
        ]
        meta = {**rec.metadata, "chunk_start": start, "imputed_ranges": local}
        yield Recording(
            acc=part.acc,
            fs=part.fs,
            units=part.units,
            time=part.time,
            temperature=part.temperature,
            metadata=meta,
        )


def _interp_onto(t_samples: np.ndarray, t_low: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Linear interpolation of a low-rate channel onto the sample times (ends held)."""
    t_low = np.asarray(t_low, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(t_low) & np.isfinite(values)
    t_low, values = t_low[ok], values[ok]
    if values.size == 0:
        return np.full(t_samples.shape, np.nan)
    order = np.argsort(t_low, kind="stable")
    return np.interp(t_samples, t_low[order], values[order])


def _ranges_of(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open (start, stop) index pairs of the runs of True in `mask`."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


MAX_RATE_HZ = 100_000.0  # no wearable or IMU samples faster; a larger header rate is damage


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


def shown(text: str, width: int = 40) -> str:
    """`text` for a message: cut to `width` characters (a damaged field can be long)."""
    return text if len(text) <= width else text[: width - 3] + "..."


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


def _no_samples(p: Path, fmt: str) -> InputError:
    return InputError(f"{p}: the {fmt} file holds no accelerometer samples")


def _warn_skipped(p: Path, n: int, what: str) -> None:
    if n:
        warnings.warn(
            f"{p}: {n} corrupt {what} skipped (checksum failed); their samples are missing",
            AccelcalWarning,
            stacklevel=3,
        )


def _to_float(value: Any) -> float | None:
    try:
        return float(str(value).replace(",", "."))
    except (TypeError, ValueError):
        return None


def _time_s(datetime_ns: np.ndarray) -> np.ndarray:
    return np.asarray(datetime_ns, dtype=np.int64).astype(np.float64) / 1e9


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
        warnings.warn(
            f"{self.p}: {self.dropped} samples ({self.dropped / fs:.1f} s) repeat times already "
            f"read ({stretches}, the first at sample {self.first_dropped}) and were dropped: "
            f"the file holds {self.unit}s written twice or with a damaged time",
            AccelcalWarning,
            stacklevel=3,
        )


def _when(t: float) -> str:
    """A device time (s since 1970, the device clock read as UTC) for a message."""
    import datetime as dt

    try:
        when = dt.datetime.fromtimestamp(round(float(t), 3), dt.timezone.utc)
    except (OverflowError, OSError, ValueError):
        return f"{float(t):.3f} s"
    return when.strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]


def _in_time_order(rec: Recording, unit: str) -> Recording:
    """`rec` without the samples whose time repeats (`TimeOrder`), with a warning."""
    order = TimeOrder(Path(rec.metadata["path"]), unit)
    keep = order.keep(rec.time)
    if keep is None:
        return rec
    order.warn(rec.fs)
    meta = dict(rec.metadata)
    if meta.get("imputed_ranges"):
        imputed = np.zeros(len(rec), dtype=bool)
        for a, b in meta["imputed_ranges"]:
            imputed[a:b] = True
        meta["imputed_ranges"] = _ranges_of(imputed[keep])
        meta["n_imputed"] = int(imputed[keep].sum())
    meta["repeated_samples_dropped"] = order.dropped

    def cut(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else a[keep]

    return Recording(
        acc=np.ascontiguousarray(rec.acc[keep]),
        fs=rec.fs,
        units=rec.units,
        time=cut(rec.time),
        temperature=cut(rec.temperature),
        metadata=meta,
    )


# --------------------------------------------------------------------------------------
# actfast: .cwa, GENEActiv .bin, most .gt3x


def _actfast_read(p: Path) -> dict[str, Any]:
    try:
        import actfast
    except ImportError:  # pragma: no cover - depends on the environment
        raise InputError(
            f"{p}: reading device files needs actfast: pip install 'accelcal[devices]'"
        ) from None
    try:
        return actfast.read(str(p), lenient=True)
    except (ValueError, OSError, RuntimeError) as exc:
        msg = " ".join(str(exc).split())
        raise InputError(f"{p}: cannot read the device file: {msg}") from None
    except BaseException as exc:  # a Rust panic in actfast (pyo3's PanicException)
        if type(exc).__name__ != "PanicException":
            raise
        msg = " ".join(str(exc).split())
        raise InputError(f"{p}: the device file is damaged: its reader failed ({msg})") from None


def _actfast_version() -> str:
    try:
        from importlib.metadata import version

        return f"actfast {version('actfast')}"
    except Exception:  # pragma: no cover
        return "actfast"


def _read_actfast(p: Path, fmt: str) -> Recording:
    if fmt == "geneactiv":  # the header's values, checked as the chunked reader checks them
        from .geneactiv import _read_header

        _read_header(p)
    res = _actfast_read(p)
    ts = res.get("timeseries", {})
    meta_in = res.get("metadata", {})
    lib_warnings = [str(w) for w in res.get("warnings", [])]
    hf = ts.get("high_frequency", {})
    acc = np.asarray(hf.get("acceleration", np.empty((0, 3))), dtype=np.float64)
    if acc.ndim != 2 or acc.shape[0] == 0:
        raise _no_samples(p, "Axivity" if fmt == "cwa" else "GENEActiv")
    time = _time_s(hf["datetime"])
    lf = ts.get("low_frequency", {})
    temperature = None
    if "temperature" in lf and len(lf["temperature"]):
        temperature = _interp_onto(time, _time_s(lf["datetime"]), lf["temperature"])

    corrupt = sum(1 for w in lib_warnings if "checksum" in w.lower())
    meta: dict[str, Any] = {
        "path": str(p),
        "reader": _actfast_version(),
        "corrupt_blocks": corrupt,
        "imputed_ranges": [],
    }
    if fmt == "cwa":
        dev = meta_in.get("device", {})
        conf = meta_in.get("configuration", {})
        fs = _nominal_fs(conf.get("sample_rate_hz"), time)
        meta.update(
            format="Axivity CWA",
            device=f"Axivity {dev.get('hardware_type', 'AX3')}",
            serial=dev.get("device_id"),
            firmware=dev.get("firmware_revision"),
            session_id=dev.get("session_id"),
            range_g=_to_float(conf.get("accelerometer_range_g")),
            has_gyro="gyroscope" in hf,
        )
        annotation = meta_in.get("session", {}).get("annotation")
        if annotation:
            meta["annotation"] = annotation
        what = "blocks"
    else:
        ident = meta_in.get("Device Identity", {})
        conf = meta_in.get("Configuration Info", {})
        caps = meta_in.get("Device Capabilities", {})
        fs = _nominal_fs(conf.get("Measurement Frequency"), time)
        meta.update(
            format="GENEActiv BIN",
            device=" ".join(
                str(x)
                for x in (ident.get("Device Type", "GENEActiv"), ident.get("Device Model"))
                if x
            ),
            serial=ident.get("Device Unique Serial Code"),
            firmware=ident.get("Device Firmware Version"),
            range_g=_range_from_text(caps.get("Accelerometer Range")),
            timezone=conf.get("Time Zone"),
            device_calibration=dict(meta_in.get("Calibration Data", {})),
        )
        pages = _to_float(meta_in.get("Memory Status", {}).get("Number of Pages"))
        if pages is not None:
            meta["header_pages"] = int(pages)
        what = "pages"
    meta["sample_rate"] = fs
    other = [w for w in lib_warnings if "checksum" not in w.lower()]
    if other:
        meta["reader_warnings"] = other
    _warn_skipped(p, corrupt, what)
    if other:
        warnings.warn(
            f"{p}: the reader reported {len(other)} problem(s), e.g. {other[0]}",
            AccelcalWarning,
            stacklevel=2,
        )
    return Recording(acc=acc, fs=fs, units="g", time=time, temperature=temperature, metadata=meta)


def _range_from_text(text: Any) -> float | None:
    """'-8 to 8' -> 8.0."""
    if not text:
        return None
    nums = [abs(float(x)) for x in re.findall(r"-?\d+(?:\.\d+)?", str(text))]
    return max(nums) if nums else None


# --------------------------------------------------------------------------------------
# ActiGraph: actfast first, pygt3x when actfast finds no samples


def _read_actigraph(p: Path) -> Recording:
    from .gt3x import ZIP_ERRORS, actfast_info, check_log, zip_damage

    try:
        with zipfile.ZipFile(p) as z:
            names = set(z.namelist())
            if "info.txt" not in names:
                raise InputError(f"{p}: a zip file without info.txt is not an ActiGraph file")
            check_actigraph_info(p, actfast_info(p, z.read("info.txt"), strict=False))
    except InputError:
        raise
    except ZIP_ERRORS as exc:
        raise zip_damage(p, exc) from None
    if "log.bin" in names:
        check_log(p)
        res = _actfast_read(p)
        acc_ts = res.get("timeseries", {}).get("acceleration", {})
        acc = np.asarray(acc_ts.get("acceleration", np.empty((0, 3))), dtype=np.float64)
        if acc.ndim == 2 and acc.shape[0] > 0:
            return _actigraph_from_actfast(p, res, acc, _time_s(acc_ts["datetime"]))
    return _read_pygt3x(p)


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


def _actigraph_from_actfast(
    p: Path, res: Mapping[str, Any], acc: np.ndarray, time: np.ndarray
) -> Recording:
    meta_in = res.get("metadata", {})
    info = meta_in.get("info", {})
    fs = _nominal_fs(info.get("Sample Rate"), time)
    meta = _actigraph_meta(info, p)
    lib_warnings = [str(w) for w in res.get("warnings", [])]
    corrupt = sum(1 for w in lib_warnings if "checksum" in w.lower())
    features = meta_in.get("device_feature_enabled", {})
    meta.update(
        reader=_actfast_version(),
        sample_rate=fs,
        corrupt_blocks=corrupt,
        idle_sleep_mode=str(features.get("sleep_mode", "")).lower() == "true",
    )
    if lib_warnings:
        meta["reader_warnings"] = lib_warnings
    _warn_skipped(p, corrupt, "records")
    return Recording(acc=acc, fs=fs, units="g", time=time, metadata=meta)


class _Collect(logging.Handler):
    def __init__(self) -> None:
        super().__init__(level=logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


@contextlib.contextmanager
def _capture_pygt3x_log() -> Iterator[_Collect]:
    """Collect pygt3x's log warnings (it logs instead of warning) without printing them."""
    logger = logging.getLogger("pygt3x")
    handler = _Collect()
    old_propagate, old_level = logger.propagate, logger.level
    logger.addHandler(handler)
    logger.propagate = False
    if logger.level == logging.NOTSET or logger.level > logging.WARNING:
        logger.setLevel(logging.WARNING)
    try:
        yield handler
    finally:
        logger.removeHandler(handler)
        logger.propagate = old_propagate
        logger.setLevel(old_level)


def _read_pygt3x(p: Path) -> Recording:
    try:
        from pygt3x.reader import FileReader
    except ImportError:  # pragma: no cover - depends on the environment
        raise InputError(
            f"{p}: this ActiGraph file needs pygt3x: pip install 'accelcal[devices]'"
        ) from None
    with _capture_pygt3x_log() as log:
        try:
            with FileReader(str(p)) as reader:
                raw = np.asarray(reader.acceleration, dtype=np.float64)
                info = reader.info
                nhanes = bool(reader.nhanes)
                calibration = reader.calibration
                acc = np.empty((0, 3))
                temp_raw = np.empty((0, 3))
                if raw.shape[0]:
                    acc = raw[:, 1:4] if nhanes else reader.calibrate_acceleration(raw[:, 1:4])
                    if len(reader.temperature):
                        temp_raw = np.asarray(reader.calibrate_temperature(), dtype=float)
                ism = reader.idle_sleep_mode_activated
        except InputError:
            raise
        except NotImplementedError as exc:
            raise InputError(f"{p}: cannot calibrate this ActiGraph file: {exc}") from None
        except Exception as exc:
            msg = " ".join(str(exc).split()) or type(exc).__name__
            raise InputError(f"{p}: cannot read the ActiGraph file: {msg}") from None
    if raw.shape[0] == 0:
        raise _no_samples(p, "ActiGraph")
    acc = np.ascontiguousarray(acc, dtype=np.float64)
    rate = int(info.sample_rate)
    if nhanes:
        # pygt3x times NHANES files as start_ticks / 1e9, which is not Unix time.
        start = (int(info.start_date) - _DOTNET_EPOCH_TICKS) / 1e7
        time = start + np.arange(raw.shape[0], dtype=np.float64) / rate
    else:
        time = raw[:, 0].copy()
    fs = _nominal_fs(rate, time)
    meta = _pygt3x_info_meta(info, p)
    if meta["range_g"] is None and nhanes:
        meta["range_g"] = 6.0  # NEO/CLE: +-6 g (341 LSB/g)
    imputed = raw[:, 4] == 1
    corrupt = sum(1 for m in log.messages if "checksum" in m.lower())
    method = None if not calibration else calibration.get("calibrationMethod")
    meta.update(
        reader="pygt3x",
        sample_rate=fs,
        corrupt_blocks=corrupt,
        idle_sleep_mode=bool(ism),
        imputed_ranges=_ranges_of(imputed),
        n_imputed=int(imputed.sum()),
        factory_calibration_applied=bool(
            calibration and calibration.get("isCalibrated") is False and method == 2
        ),
    )
    if log.messages:
        meta["reader_warnings"] = log.messages[:20]
        meta["n_reader_warnings"] = len(log.messages)
    temperature = None
    if temp_raw.shape[0]:
        # columns: timestamp, MCU, ADXL; the ADXL sensor is the accelerometer itself.
        temperature = _interp_onto(time, temp_raw[:, 0], temp_raw[:, 2])
        meta["temperature_source"] = "ADXL"
    _warn_skipped(p, corrupt, "log records")
    return Recording(acc=acc, fs=fs, units="g", time=time, temperature=temperature, metadata=meta)
