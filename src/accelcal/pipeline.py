"""The front doors: `calibrate` and `apply_calibration` on anything a user has.

Accepted inputs: a path (any format `accelcal.io.scan` reads), a `Recording`, a
`RecordingStream`, an (n, 3) array (with `fs`), a pandas or polars frame (columns found by
name, as for files), or `StillPeriods` (skips detection). Everything is normalised here;
the kernels in `still` and `fit` take clean arrays.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import sys
import threading
import warnings
from collections.abc import Callable, Iterable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ._blocks import as_samples
from ._errors import AccelcalWarning, InputError, InsufficientDataError
from ._units import convert
from .fit import CalibrationResult, Status, fit, fit_ggir
from .model import Calibration
from .recording import Recording, RecordingStream
from .still import StillPeriods, find_still, guess_units, still_from_points

__all__ = ["calibrate", "iter_calibrated", "sha256_of", "sha256_soon", "to_stream"]


class _Digest:
    """A file's SHA-256 computed on a daemon thread; `result()` waits for it, `cancel()`
    stops the reading (a failed run does not wait for, or keep the disk busy with, it)."""

    def __init__(self, path: Path):
        self._stop = threading.Event()
        self._out: dict[str, Any] = {}
        self._thread = threading.Thread(target=self._run, args=(path,), daemon=True,
                                        name="accelcal-sha256")
        self._thread.start()

    def _run(self, path: Path) -> None:
        try:
            self._out["digest"] = sha256_of(path, stop=self._stop)
        except BaseException as exc:  # handed to the caller by result()
            self._out["error"] = exc

    def result(self) -> str:
        self._thread.join()
        if "error" in self._out:
            raise self._out["error"]
        return self._out["digest"]

    def cancel(self) -> None:
        self._stop.set()


def sha256_soon(path: str | Path) -> _Digest:
    """Start hashing `path` beside the detector's pass (hashlib releases the GIL)."""
    return _Digest(Path(path))


def sha256_of(path: Path, block: int = 1 << 22, stop: threading.Event | None = None) -> str:
    """Hex SHA-256 of a file, read in blocks (`stop` set: give up, raising InterruptedError)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        while chunk := fh.read(block):
            if stop is not None and stop.is_set():
                raise InterruptedError(f"hashing {path} was cancelled")
            h.update(chunk)
    return h.hexdigest()


_FILE_CHUNK = 1 << 18  # rows per chunk read from a file: ~10 MB of samples, and what the
#                       reader buffers around them, whatever the file's length
_MEMORY_CHUNK = 1 << 20  # rows per chunk of samples already in memory (views, not copies)


def to_stream(data: Any, *, fs: float | None = None, units: str | None = None,
              columns: Any = None, chunk_size: int | None = None) -> RecordingStream:
    """Normalise any supported input into a `RecordingStream` (chunks of `chunk_size` rows;
    by default 2^18 from a file, 2^20 from memory)."""
    if isinstance(data, RecordingStream):
        return data
    if isinstance(data, (str, Path)):
        from .io import scan

        return scan(data, columns=columns, fs=fs, units=units,
                    chunk_size=_FILE_CHUNK if chunk_size is None else chunk_size)
    size = _MEMORY_CHUNK if chunk_size is None else int(chunk_size)
    if size < 1:
        raise InputError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    rec = data if isinstance(data, Recording) else _frame_or_array(data, fs, units, columns)
    return RecordingStream(lambda: rec.chunks(size), rec.fs, rec.units, rec.metadata, len(rec))


def _frame_or_array(data: Any, fs: float | None, units: str | None, columns: Any) -> Recording:
    mod = type(data).__module__.split(".")[0]
    if mod in ("pandas", "polars"):
        from .io.tables import recording_from_frame

        return recording_from_frame(data, columns=columns, fs=fs, units=units)
    try:
        acc = as_samples(data)  # float32 and int16 samples stay as they are (no copy)
    except (TypeError, ValueError):
        raise InputError(
            f"cannot calibrate a {type(data).__name__}: give a path, a Recording, an (n, 3) "
            "array with fs, or a data frame") from None
    if acc.ndim != 2 or acc.shape[1] != 3:
        raise InputError(f"`data` must be an (n, 3) array, got shape {acc.shape}")
    if fs is None or not fs > 0:
        raise InputError(f"`fs` must be a positive sample rate in Hz for an array, got {fs}")
    return Recording(acc, float(fs), units or "unknown")


def _refuse_non_finite(periods: StillPeriods) -> None:
    """Samples are refused when they hold NaN or inf, whatever brought them (the file
    readers refuse such rows as they read, with the file's row number); the detector finds
    them in its pass, so the check costs no pass of its own."""
    bad = periods.info.get("first_non_finite")
    if bad is not None:
        raise InputError(f"`data` holds NaN or infinite values (first at row {bad}); remove "
                         "or interpolate those samples")


def calibrate(
    data: Any,
    *,
    model: str = "triangular",
    solver: str = "lm",
    units: str = "g",
    gravity: float | None = None,
    loss: str = "huber",
    temperature: bool | None = None,
    fs: float | None = None,
    raw_units: str | None = None,
    columns: Any = None,
    points: bool = False,
    window: float = 1.0,
    threshold: float | None = None,
    min_duration: float = 2.0,
    method: str = "accelcal",
    progress: Callable[[int], None] | None = None,
) -> CalibrationResult:
    """Find the still periods of `data` and fit a calibration to them.

    Parameters
    ----------
    data : path, Recording, RecordingStream, (n, 3) array, data frame, or StillPeriods
        The recording (raw units). With ``points=True`` every row is one still period.
    model, solver, units, gravity, loss, temperature
        As in `accelcal.fit.fit`.
    fs : float, optional
        Sample rate in Hz, for arrays and tables without a time column.
    raw_units : {"g", "m/s^2", "counts"}, optional
        Units of the input, when the reader cannot tell.
    window, threshold, min_duration
        Still detector settings (`accelcal.find_still`).
    method : {"accelcal", "ggir"}
        "ggir" reproduces GGIR's auto-calibration (van Hees et al. 2014): non-overlapping
        10-s windows with every axis' standard deviation below 13 mg, the sphere criterion
        (every axis' window means beyond -0.3 g and +0.3 g), the offset + gain model with
        GGIR's window weights, and temperature offsets when every window has a temperature
        reading 40 degC or less on average (`accelcal.fit.fit_ggir`). Raw data must be in g
        or m/s^2.

    Returns
    -------
    CalibrationResult

    Examples
    --------
    >>> from accelcal.simulate import lab_session
    >>> sim = lab_session(rng=1)
    >>> res = calibrate(sim.recording)
    >>> res.status.value, res.diagnostics.rms_after_mg < 1.0
    ('ok', True)
    """
    if method not in ("accelcal", "ggir"):
        raise InputError(f"`method` must be 'accelcal' or 'ggir', got {method!r}")
    if method == "ggir":
        return _calibrate_ggir(data, units=units, gravity=gravity, fs=fs, raw_units=raw_units,
                               columns=columns, progress=progress)
    provenance: dict[str, Any] = {
        "accelcal": _version(),
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    if isinstance(data, (str, Path)):
        provenance["input"] = str(data)
    if isinstance(data, StillPeriods):
        periods = data
    elif points:
        periods = _points(data, fs=fs, units=raw_units, columns=columns)
    else:
        stream = to_stream(data, fs=fs, units=raw_units, columns=columns)
        digest = sha256_soon(data) if isinstance(data, (str, Path)) else None
        try:
            periods = find_still(_units_override(stream, raw_units), window=window,
                                 threshold=threshold, min_duration=min_duration,
                                 progress=progress)
        except BaseException:
            if digest is not None:
                digest.cancel()
            raise
        _refuse_non_finite(periods)
        provenance["samples"] = int(periods.info.get("samples", 0))
        provenance["fs"] = stream.fs
        provenance["metadata"] = _jsonable(stream.metadata)
        if digest is not None:
            provenance["sha256"] = digest.result()
    if points and isinstance(data, (str, Path)):
        provenance["sha256"] = sha256_of(Path(data))
    kw = {"model": model, "solver": solver, "units": units, "gravity": gravity, "loss": loss,
          "temperature": temperature}
    try:
        if len(periods) == 0:
            raise InsufficientDataError(_none_found(periods, min_duration))
        res = fit(periods, raw_units=_raw_units(periods, raw_units, provenance), **kw)
    except InsufficientDataError:
        if isinstance(data, StillPeriods) or points or threshold is not None:
            raise
        res = _retry_higher_threshold(stream, periods, raw_units, window, min_duration, kw,
                                      provenance, first=sys.exc_info()[1])
    return _with_provenance(res, provenance)


_RETRY_FACTORS = (2.0, 4.0, 8.0)


def _retry_higher_threshold(stream, periods, raw_units, window, min_duration, kw, provenance,
                            first):
    """Poses held by hand shake more than a sensor at rest: when the periods found at the
    noise floor's threshold cannot support the model (say a rest on the table, then
    hand-held poses), look again at 2, 4 and 8 times the threshold (at most 40 mg), and keep
    the first fit that is clean (status ok, 90 % of the periods within 3 sigma). Otherwise
    the first refusal stands."""
    thr0 = periods.threshold
    scale = convert("g", periods.units)
    for factor in _RETRY_FACTORS:
        thr = thr0 * factor
        if not np.isfinite(thr) or (scale is not None and thr > 0.040 * scale * 1.0001):
            break
        again = find_still(_units_override(stream, raw_units), window=window, threshold=thr,
                           min_duration=min_duration)
        if len(again) <= len(periods):
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", AccelcalWarning)
                res = fit(again, raw_units=_raw_units(again, raw_units, provenance), **kw)
        except InsufficientDataError:
            continue
        if res.status is Status.OK and np.mean(res.diagnostics.inliers) >= 0.9:
            note = (f"the still periods at the noise floor's threshold ({thr0:.3g} "
                    f"{periods.units}) could not determine the model; found them at {thr:.3g} "
                    "(poses held by hand?)")
            warnings.warn(note, AccelcalWarning, stacklevel=3)
            provenance["threshold_raised"] = thr
            return replace(res, message=f"{res.message}; {note}")
    raise first


def _raw_units(periods: StillPeriods, raw_units: str | None, provenance: dict) -> str:
    raw = raw_units or periods.units
    if raw == "unknown":
        raw = guess_units(periods.mean)
        if raw != "unknown":
            provenance["raw_units_guessed"] = raw
    return raw


def _units_override(stream: RecordingStream, raw_units: str | None) -> RecordingStream:
    if raw_units is None:
        return stream
    return replace(stream, units=raw_units,
                   open_chunks=lambda: (replace(c, units=raw_units) for c in stream))


def _none_found(periods: StillPeriods, min_duration: float = 2.0, hint: bool = True) -> str:
    info = periods.info
    n = info.get("samples", 0)
    fs = info.get("fs") or 1.0
    if n / fs < 10.0:
        return (f"the input holds {n} samples ({n / fs:.1f} s): too short to hold still "
                "windows; if each row is one static pose, use --points")
    window = info.get("window", 1.0)
    text = (f"no still periods found: no {window:g}-s window below the threshold "
            f"({periods.threshold:.3g} {periods.units}) lasted {max(min_duration, window):g} s")
    if hint:
        text += "; check the recording, or give --threshold (raw units) or a shorter --min-duration"
    return text


def _points(data: Any, *, fs, units, columns) -> StillPeriods:
    if isinstance(data, (str, Path)):
        from .io import read

        rec = read(data, columns=columns, fs=fs or 1.0, units=units)
    elif isinstance(data, Recording):
        rec = data
    else:
        rec = _frame_or_array(data, fs or 1.0, units, columns)
    return still_from_points(rec.acc, units=rec.units, temperature=rec.temperature,
                             pose=rec.pose)


def _with_provenance(res: CalibrationResult, prov: dict[str, Any]) -> CalibrationResult:
    from dataclasses import replace

    return replace(res, provenance={**res.provenance, **prov})


def _jsonable(meta: Any) -> dict[str, Any]:
    out = {}
    for k, v in dict(meta).items():
        if isinstance(v, (str, int, float, bool)) or v is None:
            out[k] = v
    return out


def _version() -> str:
    from ._version import __version__

    return __version__


def iter_calibrated(cal: Calibration, stream: Iterable[Recording]) -> Iterable[Recording]:
    """Yield calibrated chunks of `stream` (bounded memory: one chunk at a time)."""
    from dataclasses import replace

    for chunk in stream:
        f = cal.apply(chunk.acc, chunk.temperature)
        yield replace(chunk, acc=f, units=cal.units)


_GGIR_WINDOW = 10.0  # s
_GGIR_SD = 0.013  # g
_GGIR_SPHERE = 0.3  # g
_GGIR_MAX_TEMP = 40.0  # degC


def _calibrate_ggir(data, *, units, gravity, fs, raw_units, columns, progress):
    """GGIR's method on accelcal's kernels (see `calibrate`, method="ggir")."""
    from dataclasses import replace

    stream = to_stream(data, fs=fs, units=raw_units, columns=columns)
    chunks = _units_override(stream, raw_units)
    first = raw_units or stream.units
    if first == "unknown":  # the first chunk tells, as in the detector
        head = next(iter(stream), None)
        first = "unknown" if head is None else guess_units(head.acc)
    scale = convert("g", first)
    if scale is None:
        raise InputError("method 'ggir' needs raw data in g or m/s^2 (GGIR's 13 mg threshold "
                         "is in g): give --raw-units, or use the default method")
    periods = find_still(chunks, window=_GGIR_WINDOW, threshold=_GGIR_SD * scale,
                         min_duration=0.0, merge=False, progress=progress)
    _refuse_non_finite(periods)
    if len(periods) == 0:
        raise InsufficientDataError(_none_found(periods, _GGIR_WINDOW, hint=False))
    lo, hi = periods.mean.min(axis=0) / scale, periods.mean.max(axis=0) / scale
    short = [ax for ax, a, b in zip("xyz", lo, hi, strict=True)
             if not a < -_GGIR_SPHERE < _GGIR_SPHERE < b]
    if short:
        raise InsufficientDataError(
            f"GGIR's sphere criterion is not met: the still windows' means do not reach "
            f"-0.3 g and +0.3 g on axis {', '.join(short)}; the recording needs more "
            "orientations (wear time), or use the default method")
    periods = replace(periods, std=np.full_like(periods.std, np.nan), units=first)
    temp = periods.temperature
    # GGIR fits temperature offsets when the file has temperatures, unless they read above
    # 40 degC (not a skin temperature)
    use_temp = bool(np.all(np.isfinite(temp)) and np.mean(temp) <= _GGIR_MAX_TEMP)
    res = None
    if use_temp:
        try:
            res = fit_ggir(periods, units=units, gravity=gravity, temperature=True,
                           raw_units=first)
            res = replace(res, message=f"{res.message}; temperature offsets fitted, as GGIR "
                                       "does for recordings with a temperature")
        except InsufficientDataError:  # the windows cannot separate drift from offsets
            res = None
    if res is None:
        res = fit_ggir(periods, units=units, gravity=gravity, raw_units=first)
    prov = {"method": "ggir", "accelcal": _version(), "samples": periods.info.get("samples"),
            "fs": stream.fs}
    if isinstance(data, (str, Path)):
        prov["input"] = str(data)
    return _with_provenance(res, prov)
