"""The whole-file device readers behind `accelcal.io.devices.read_device`: actfast (Rust)
for Axivity .cwa, GENEActiv .bin and most ActiGraph .gt3x files, and pygt3x (ActiGraph's
reader) for the ActiGraph variants actfast reads as empty. Each returns one `Recording` in
g with accelcal's metadata keys (see `accelcal.io.devices`).
"""

from __future__ import annotations

import contextlib
import logging
import zipfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._clock import mark_local, zone_of_minutes, zone_of_text
from .._errors import InputError
from .._hints import message_of
from ..recording import Recording
from ._readers import (
    _actfast_version,
    _actigraph_meta,
    _nominal_fs,
    _pygt3x_info_meta,
    _range_from_text,
    _ranges_of,
    _to_float,
    _warn_skipped,
    check_actigraph_info,
    warn,
)
from .geneactiv import _read_header as _read_geneactiv_header
from .gt3x import ZIP_ERRORS, actfast_info, check_log, zip_damage

__all__ = ["read_actfast", "read_actigraph"]

# .NET ticks (100 ns since 0001-01-01) at the Unix epoch.
_DOTNET_EPOCH_TICKS = 621_355_968_000_000_000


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


def read_actfast(p: Path, fmt: str) -> Recording:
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
    gyro = hf.get("gyroscope")
    if fmt == "cwa" and gyro is not None and len(gyro) == len(acc):  # AX6: in deg/s
        from .cwa import _read_header

        meta["gyro_units"] = "deg/s"
        rng = _read_header(p)["gyro_range_dps"]
        if rng is not None:
            meta["gyro_range_dps"] = rng
        gyro = np.asarray(gyro, dtype=np.float64)
    else:
        gyro = None
    return Recording(acc=acc, fs=fs, units="g", time=time, temperature=temperature, metadata=meta,
                     gyro=gyro)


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
    minutes = _to_float(dev.get("time_zone"))  # the header's offset in minutes, -1 unknown
    mark_local(meta, None if minutes is None else zone_of_minutes(int(minutes)))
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
    mark_local(meta, zone_of_text(meta["timezone"]))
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


def read_actigraph(p: Path) -> Recording:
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
        by_actfast, rate = check_log(p)
        if rate is not None and not by_actfast:  # pygt3x reads at info.txt's rate only
            return _read_chunked(p)
        res = _actfast_read(p)
        acc_ts = res.get("timeseries", {}).get("acceleration", {})
        acc = np.asarray(acc_ts.get("acceleration", np.empty((0, 3))), dtype=np.float64)
        if acc.ndim == 2 and acc.shape[0] > 0:
            return _actigraph_from_actfast(p, res, acc, _time_s(acc_ts["datetime"]), rate)
    return _read_pygt3x(p)


def _read_chunked(p: Path) -> Recording:
    """An ActiGraph log whose info.txt misstates the rate, read whole by
    `accelcal.io.gt3x.scan_gt3x` (which reads it at its records' rate)."""
    from ..recording import concat
    from .gt3x import scan_gt3x

    stream = scan_gt3x(p, chunk_size=1 << 20)
    rec = concat(stream)  # the stream's metadata: the whole file's (imputed ranges too)
    return Recording(acc=rec.acc, fs=stream.fs, units="g", time=rec.time,
                     metadata=dict(stream.metadata))


def _actigraph_from_actfast(
    p: Path, res: Mapping[str, Any], acc: np.ndarray, time: np.ndarray, rate: float | None
) -> Recording:
    """`rate`: the log records' rate where info.txt's Sample Rate misstates it."""
    meta_in = res.get("metadata", {})
    info = meta_in.get("info", {})
    fs = rate if rate is not None else _nominal_fs(info.get("Sample Rate"), time)
    meta = _actigraph_meta(info, p)
    mark_local(meta, zone_of_text(meta["timezone"]))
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
            raise InputError(f"{p}: cannot calibrate this ActiGraph file: "
                             + message_of(exc)) from None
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
    mark_local(meta, zone_of_text(meta["timezone"]))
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
