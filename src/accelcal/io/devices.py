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
import zipfile
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from ..recording import Recording, RecordingStream
from ._readers import MAX_RATE_HZ as MAX_RATE_HZ
from ._readers import STANDARD_GRAVITY as STANDARD_GRAVITY
from ._readers import (
    TimeOrder,
    _actfast_version,
    _actigraph_meta,
    _nominal_fs,
    _pygt3x_info_meta,
    _range_from_text,
    _ranges_of,
    _to_float,
    _unit_scale,
    _warn_skipped,
    check_actigraph_info,
    check_chunk_size,
    warn,
)
from ._readers import header_number as header_number
from ._readers import later_than_before as later_than_before
from ._readers import shown as shown
from .cwa import scan_cwa
from .files import check_input_file
from .geneactiv import _read_header as _read_geneactiv_header
from .geneactiv import scan_geneactiv
from .gt3x import ZIP_ERRORS, FallbackNeeded, actfast_info, check_log, scan_gt3x, zip_damage

__all__ = [
    "DEVICE_SUFFIXES",
    "FORMATS",
    "SUPPORTED_FORMATS",
    "DeviceFormat",
    "detect_format",
    "read_device",
    "scan_device",
]

# .NET ticks (100 ns since 0001-01-01) at the Unix epoch.
_DOTNET_EPOCH_TICKS = 621_355_968_000_000_000


# --------------------------------------------------------------------------------------
# the format registry


@dataclass(frozen=True)
class DeviceFormat:
    """One device file format: how to know it, and how to read it whole and in chunks.

    A format that is recognised but not read has ``read=None`` (its `label` says what it
    is, for the refusal). Adding a format means adding one entry to `FORMATS`.
    """

    name: str  # what `detect_format` answers
    label: str  # for messages: "Axivity .cwa"
    suffixes: tuple[str, ...]  # the file names `accelcal.io.read` sends here
    magic: Callable[[bytes], bool]  # on the file's first 1024 bytes
    unit: str = ""  # what the file is a sequence of, self-timed (`TimeOrder`'s messages)
    read: Callable[[Path], Recording] | None = None  # whole file, acceleration in g
    scan: Callable[[Path, int, str | None], RecordingStream | None] | None = None  # chunks;
    #   None (or a scan that returns None): read whole, then sliced


def _scan_actigraph(p: Path, size: int, units: str | None) -> RecordingStream | None:
    """.gt3x files with a log.bin that `scan_gt3x` reproduces; None for the others."""
    if p.suffix.lower() != ".gt3x":
        return None
    with contextlib.suppress(FallbackNeeded):
        return scan_gt3x(p, chunk_size=size, units=units)
    return None


FORMATS: tuple[DeviceFormat, ...] = (
    DeviceFormat(
        "cwa", "Axivity .cwa", (".cwa",),
        lambda head: head[:2] == b"MD" and head[2:4] == (1020).to_bytes(2, "little"),
        "data block", lambda p: _read_actfast(p, "cwa"),
        lambda p, size, units: scan_cwa(p, chunk_size=size, units=units),
    ),
    DeviceFormat(
        "geneactiv", "GENEActiv .bin", (".bin",), lambda head: head.startswith(b"Device Identity"),
        "page", lambda p: _read_actfast(p, "geneactiv"),
        lambda p, size, units: scan_geneactiv(p, chunk_size=size, units=units),
    ),
    DeviceFormat(
        "genea", "the original GENEA (2010) .bin format", (),
        lambda head: head.startswith(b"GENEA/"),
    ),
    DeviceFormat(
        "actigraph", "ActiGraph .gt3x/.agdc", (".gt3x", ".agdc"),
        lambda head: head[:4] == b"PK\x03\x04", "log record", lambda p: _read_actigraph(p),
        _scan_actigraph,
    ),
    DeviceFormat(
        "parmay-matrix", "the Parmay Matrix .BIN format", (),
        lambda head: head[512:516] == b"MDTC",
    ),
)
_BY_NAME = {f.name: f for f in FORMATS}
SUPPORTED_FORMATS = ", ".join(f.label for f in FORMATS if f.read is not None)
DEVICE_SUFFIXES: tuple[str, ...] = tuple(s for f in FORMATS for s in f.suffixes)


def detect_format(path: Any) -> str:
    """Name the device format of `path` from its first bytes.

    Returns the `DeviceFormat.name` of the first entry of `FORMATS` whose magic matches
    (``"cwa"``, ``"geneactiv"``, ``"actigraph"``, ``"genea"``, ``"parmay-matrix"``), or
    ``"unknown"``.
    """
    with Path(path).open("rb") as f:
        head = f.read(1024)
    return next((f.name for f in FORMATS if f.magic(head)), "unknown")


def _format_of(p: Path) -> DeviceFormat:
    """The readable format of `p`, or an `InputError` naming what it is."""
    fmt = _BY_NAME.get(detect_format(p))
    if fmt is None:
        raise InputError(
            f"{p}: not a recognised device file; supported device files: {SUPPORTED_FORMATS}"
        )
    if fmt.read is None:
        raise InputError(
            f"{p}: {fmt.label} is not supported; supported device files: {SUPPORTED_FORMATS}"
        )
    return fmt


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
    fmt = _format_of(p)
    assert fmt.read is not None
    rec = _in_time_order(fmt.read(p), fmt.unit)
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
    size = check_chunk_size(chunk_size)
    p = check_input_file(path)
    fmt = _format_of(p)
    stream = None if fmt.scan is None else fmt.scan(p, size, units)
    if stream is not None:
        return stream
    rec = read_device(p, units=units, fs=fs, columns=columns)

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
# helpers of read_device and scan_device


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


def _no_samples(p: Path, fmt: str) -> InputError:
    return InputError(f"{p}: the {fmt} file holds no accelerometer samples")


def _time_s(datetime_ns: np.ndarray) -> np.ndarray:
    return np.asarray(datetime_ns, dtype=np.int64).astype(np.float64) / 1e9


# --------------------------------------------------------------------------------------
# time order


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


def _read_actfast(p: Path, fmt: str) -> Recording:
    """An Axivity .cwa or GENEActiv .bin file, whole, by actfast."""
    if fmt == "geneactiv":  # the header's values, checked as the chunked reader checks them
        _read_geneactiv_header(p)
    res = _actfast_read(p)
    ts = res.get("timeseries", {})
    hf = ts.get("high_frequency", {})
    acc = np.asarray(hf.get("acceleration", np.empty((0, 3))), dtype=np.float64)
    if acc.ndim != 2 or acc.shape[0] == 0:
        raise _no_samples(p, "Axivity" if fmt == "cwa" else "GENEActiv")
    time = _time_s(hf["datetime"])
    lf = ts.get("low_frequency", {})
    temperature = None
    if "temperature" in lf and len(lf["temperature"]):
        temperature = _interp_onto(time, _time_s(lf["datetime"]), lf["temperature"])
    meta: dict[str, Any] = {
        "path": str(p), "reader": _actfast_version(), "corrupt_blocks": 0, "imputed_ranges": [],
    }
    describe = _cwa_meta if fmt == "cwa" else _geneactiv_meta
    fs = describe(meta, res.get("metadata", {}), hf, time)
    meta["sample_rate"] = fs
    _reader_notes(p, meta, [str(w) for w in res.get("warnings", [])],
                  "blocks" if fmt == "cwa" else "pages")
    return Recording(acc=acc, fs=fs, units="g", time=time, temperature=temperature, metadata=meta)


def _cwa_meta(
    meta: dict[str, Any], meta_in: Mapping[str, Any], hf: Mapping[str, Any], time: np.ndarray
) -> float:
    """actfast's .cwa metadata into `meta` as accelcal's keys; the sample rate."""
    dev = meta_in.get("device", {})
    conf = meta_in.get("configuration", {})
    meta.update({
        "format": "Axivity CWA",
        "device": f"Axivity {dev.get('hardware_type', 'AX3')}",
        "serial": dev.get("device_id"),
        "firmware": dev.get("firmware_revision"),
        "session_id": dev.get("session_id"),
        "range_g": _to_float(conf.get("accelerometer_range_g")),
        "has_gyro": "gyroscope" in hf,
    })
    annotation = meta_in.get("session", {}).get("annotation")
    if annotation:
        meta["annotation"] = annotation
    return _nominal_fs(conf.get("sample_rate_hz"), time)


def _geneactiv_meta(
    meta: dict[str, Any], meta_in: Mapping[str, Any], hf: Mapping[str, Any], time: np.ndarray
) -> float:
    """actfast's GENEActiv metadata into `meta` as accelcal's keys; the sample rate."""
    ident = meta_in.get("Device Identity", {})
    conf = meta_in.get("Configuration Info", {})
    caps = meta_in.get("Device Capabilities", {})
    device = (ident.get("Device Type", "GENEActiv"), ident.get("Device Model"))
    meta.update({
        "format": "GENEActiv BIN",
        "device": " ".join(str(x) for x in device if x),
        "serial": ident.get("Device Unique Serial Code"),
        "firmware": ident.get("Device Firmware Version"),
        "range_g": _range_from_text(caps.get("Accelerometer Range")),
        "timezone": conf.get("Time Zone"),
        "device_calibration": dict(meta_in.get("Calibration Data", {})),
    })
    pages = _to_float(meta_in.get("Memory Status", {}).get("Number of Pages"))
    if pages is not None:
        meta["header_pages"] = int(pages)
    return _nominal_fs(conf.get("Measurement Frequency"), time)


def _reader_notes(p: Path, meta: dict[str, Any], lib_warnings: list[str], what: str) -> None:
    """actfast's warnings: checksum failures counted (``corrupt_blocks``), the others kept
    (``reader_warnings``); one `AccelcalWarning` for each kind."""
    corrupt = sum(1 for w in lib_warnings if "checksum" in w.lower())
    other = [w for w in lib_warnings if "checksum" not in w.lower()]
    meta["corrupt_blocks"] = corrupt
    if other:
        meta["reader_warnings"] = other
    _warn_skipped(p, corrupt, what)
    if other:
        warn(f"{p}: the reader reported {len(other)} problem(s), e.g. {other[0]}", "reader",
             stacklevel=4)


# --------------------------------------------------------------------------------------
# ActiGraph: actfast first, pygt3x when actfast finds no samples


def _read_actigraph(p: Path) -> Recording:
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


@dataclass
class _Pygt3xData:
    """What pygt3x's `FileReader` gives for one file."""

    raw: np.ndarray  # (n, 5) float64: time, x, y, z, imputed flag
    acc: np.ndarray  # (n, 3) g, calibrated where the file asks for it
    temp_raw: np.ndarray  # (k, 3): time, MCU, ADXL degC
    info: Any
    nhanes: bool
    calibration: Any
    idle_sleep: bool
    messages: list[str]


def _pygt3x_data(p: Path) -> _Pygt3xData:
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
                nhanes = bool(reader.nhanes)
                acc, temp_raw = np.empty((0, 3)), np.empty((0, 3))
                if raw.shape[0]:
                    acc = raw[:, 1:4] if nhanes else reader.calibrate_acceleration(raw[:, 1:4])
                    if len(reader.temperature):
                        temp_raw = np.asarray(reader.calibrate_temperature(), dtype=float)
                return _Pygt3xData(raw, acc, temp_raw, reader.info, nhanes, reader.calibration,
                                   bool(reader.idle_sleep_mode_activated), log.messages)
        except InputError:
            raise
        except NotImplementedError as exc:
            raise InputError(f"{p}: cannot calibrate this ActiGraph file: {exc}") from None
        except Exception as exc:
            msg = " ".join(str(exc).split()) or type(exc).__name__
            raise InputError(f"{p}: cannot read the ActiGraph file: {msg}") from None


def _read_pygt3x(p: Path) -> Recording:
    """An ActiGraph file, whole, by pygt3x (the variants actfast reads as empty)."""
    d = _pygt3x_data(p)
    if d.raw.shape[0] == 0:
        raise _no_samples(p, "ActiGraph")
    acc = np.ascontiguousarray(d.acc, dtype=np.float64)
    rate = int(d.info.sample_rate)
    if d.nhanes:
        # pygt3x times NHANES files as start_ticks / 1e9, which is not Unix time.
        start = (int(d.info.start_date) - _DOTNET_EPOCH_TICKS) / 1e7
        time = start + np.arange(d.raw.shape[0], dtype=np.float64) / rate
    else:
        time = d.raw[:, 0].copy()
    fs = _nominal_fs(rate, time)
    meta = _pygt3x_meta(p, d, fs)
    temperature = None
    if d.temp_raw.shape[0]:
        # columns: timestamp, MCU, ADXL; the ADXL sensor is the accelerometer itself.
        temperature = _interp_onto(time, d.temp_raw[:, 0], d.temp_raw[:, 2])
        meta["temperature_source"] = "ADXL"
    _warn_skipped(p, meta["corrupt_blocks"], "log records")
    return Recording(acc=acc, fs=fs, units="g", time=time, temperature=temperature, metadata=meta)


def _pygt3x_meta(p: Path, d: _Pygt3xData, fs: float) -> dict[str, Any]:
    meta = _pygt3x_info_meta(d.info, p)
    if meta["range_g"] is None and d.nhanes:
        meta["range_g"] = 6.0  # NEO/CLE: +-6 g (341 LSB/g)
    imputed = d.raw[:, 4] == 1
    cal = d.calibration
    method = None if not cal else cal.get("calibrationMethod")
    meta.update(
        reader="pygt3x",
        sample_rate=fs,
        corrupt_blocks=sum(1 for m in d.messages if "checksum" in m.lower()),
        idle_sleep_mode=d.idle_sleep,
        imputed_ranges=_ranges_of(imputed),
        n_imputed=int(imputed.sum()),
        factory_calibration_applied=bool(
            cal and cal.get("isCalibrated") is False and method == 2
        ),
    )
    if d.messages:
        meta["reader_warnings"] = d.messages[:20]
        meta["n_reader_warnings"] = len(d.messages)
    return meta
