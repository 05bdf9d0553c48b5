"""The front doors: `calibrate` and `apply_calibration` on anything a user has.

Accepted inputs: a path (any format `accelcal.io.scan` reads), a `Recording`, a
`RecordingStream`, an (n, 3) array (with `fs`), a pandas or polars frame (columns found by
name, as for files), or `StillPeriods` (skips detection). Everything is normalised here;
the kernels in `still` and `fit` take clean arrays.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ._blocks import BLOCKS_PER_WINDOW, as_samples
from ._errors import AccelcalWarning, ConvergenceError, InputError, InsufficientDataError
from ._hints import Hint, hinted
from ._preload import solver_soon
from ._provenance import _Digest, jsonable, sha256_of, sha256_soon, stamp, stamped, version
from ._spec import CalibrateSpec
from ._units import convert
from .fit import (
    CalibrationResult,
    Status,
    TemperatureChoice,
    ThresholdRaised,
    WindowsShortened,
    fit,
    fit_ggir,
)
from .model import Calibration
from .options import StillOptions
from .recording import Recording, RecordingStream
from .still import Detection, StillPeriods, detect, find_still, guess_units, still_from_points

__all__ = ["calibrate", "calibrate_spec", "iter_calibrated", "sha256_of", "sha256_soon",
           "to_stream"]


_FILE_CHUNK = 1 << 18  # rows per chunk read from a file: ~10 MB of samples, and what the
#                       reader buffers around them, whatever the file's length
_MEMORY_CHUNK = 1 << 20  # rows per chunk of samples already in memory (views, not copies)


def to_stream(data: Any, *, fs: float | None = None, units: str | None = None,
              columns: Any = None, chunk_size: int | None = None, topic: str | None = None,
              instance: int | None = None, timezone: str | None = None) -> RecordingStream:
    """Normalise any supported input into a `RecordingStream` (chunks of `chunk_size` rows;
    by default 2^18 from a file, 2^20 from memory). `topic` and `instance` select a robot
    log's sensor, `timezone` is the zone of its clock (`accelcal.io.scan`)."""
    from ._clock import with_zone, zone_keyword
    from .io.inputs import check_chunk_size

    zone = zone_keyword(timezone)
    if isinstance(data, RecordingStream):
        return with_zone(data, zone)
    if isinstance(data, (str, Path)):
        from .io import scan

        return scan(data, columns=columns, fs=fs, units=units, topic=topic, instance=instance,
                    chunk_size=_FILE_CHUNK if chunk_size is None else chunk_size,
                    timezone=zone)
    size = _MEMORY_CHUNK if chunk_size is None else check_chunk_size(chunk_size)
    rec = data if isinstance(data, Recording) else _frame_or_array(data, fs, units, columns)
    if units is not None and not _is_frame(data):  # frames are checked as they are read
        from .io.inputs import check_units
        from .io.tables import check_raw_units

        check_raw_units("`data`", check_units(units) or units, rec.acc)
    return with_zone(RecordingStream(lambda: rec.chunks(size), rec.fs, rec.units,
                                     rec.metadata, len(rec)), zone)


def _is_frame(data: Any) -> bool:
    return type(data).__module__.split(".")[0] in ("pandas", "polars")


def _frame_or_array(data: Any, fs: float | None, units: str | None, columns: Any) -> Recording:
    if _is_frame(data):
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
    timezone: str | None = None,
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
    timezone : str, optional
        The zone of the recording's clock (an IANA name such as ``"Europe/London"``, or
        ``"+01:00"``), over the zone the file states: the provenance's metadata and the
        report show times in it (`accelcal.io.read`).
    window, threshold, min_duration
        Still detector settings (`accelcal.find_still`). At the defaults (1-s windows,
        periods of 2 s or more), when the periods found cannot support the model and hold
        under a quarter of the recording (a sensor turned by hand with short pauses), they
        are found again in 0.25-s windows of 0.5 s or more, and a fit of those is kept
        when it is clean, with a warning of kind ``"windows_shortened"`` that says so (and
        ``provenance["windows_shortened"]``).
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

    Raises
    ------
    InsufficientDataError, ConvergenceError
        When the data cannot support the fit; the error's ``still`` holds the still periods
        it judged (a report of the refusal needs no second pass over the recording).

    Examples
    --------
    >>> from accelcal.simulate import lab_session
    >>> sim = lab_session(rng=1)
    >>> res = calibrate(sim.recording)
    >>> res.status.value, res.diagnostics.rms_after_mg < 1.0
    ('ok', True)
    """
    spec = CalibrateSpec.from_arguments(locals())  # the options, validated once
    return calibrate_spec(data, spec, progress=progress)


def calibrate_spec(data: Any, spec: CalibrateSpec, *,
                   progress: Callable[[int], None] | None = None) -> CalibrationResult:
    """`calibrate` with its options as one validated `CalibrateSpec` (a batch's workers
    receive them so).

    A refusal (`InsufficientDataError`, `ConvergenceError`) carries the still periods it
    judged as ``still`` (None when there were none to find), so that a report of it needs
    no second pass over the recording.
    """
    if spec.method == "ggir":
        return _calibrate_ggir(data, spec, progress)
    prov = stamp(data)
    periods, found, stream = _still_periods(data, spec, prov, progress)
    try:
        return stamped(_fit_or_retry(periods, found, stream, spec, prov), prov)
    except (InsufficientDataError, ConvergenceError) as exc:
        exc.still = periods
        raise


_SOLVER_SOON = 1_000_000  # samples: from about 3 h at 100 Hz the detection outlasts the import


def _still_periods(data: Any, spec: CalibrateSpec, prov: dict[str, Any], progress: Any
                   ) -> tuple[StillPeriods, Detection | None, RecordingStream | None]:
    """The still periods of `data`, the detector's table and the stream it read (None for
    periods and points given), with what provenance learns on the way."""
    read, still, raw_units = spec.read, spec.still, spec.fit.raw_units
    if isinstance(data, StillPeriods):
        return data, None, None
    if read.points:
        periods = _points(data, read, raw_units)
        if isinstance(data, (str, Path)):
            prov["sha256"] = sha256_of(Path(data))
        return periods, None, None
    stream = _units_override(
        to_stream(data, fs=read.fs, units=raw_units, columns=read.columns,
                  timezone=read.timezone), raw_units)
    digest = _Digest(Path(data)) if isinstance(data, (str, Path)) else None
    if (stream.n_samples or stream.n_estimate or 0) >= _SOLVER_SOON:
        solver_soon()  # the fit's imports, loaded while the detector reads
    try:
        found = detect(stream, window=still.window, threshold=still.threshold,
                       progress=progress)
        periods = found.periods(window=still.window, threshold=still.threshold,
                                min_duration=still.min_duration)
    except BaseException:
        if digest is not None:
            digest.cancel()
        raise
    _refuse_non_finite(periods)
    prov.update(samples=int(periods.info.get("samples", 0)), fs=stream.fs,
                metadata=jsonable(stream.metadata))
    if digest is not None:
        prov["sha256"] = digest.result()
    return periods, found, stream


def _fit_or_retry(periods: StillPeriods, found: Detection | None,
                  stream: RecordingStream | None, spec: CalibrateSpec,
                  prov: dict[str, Any]) -> CalibrationResult:
    """The fit of the periods found; a refusal at the automatic threshold is retried at
    higher ones (`_retry_higher_threshold`), and then one at the default windows with
    shorter windows (`_retry_shorter_windows`)."""
    try:
        return _fit_or_raise_threshold(periods, found, stream, spec, prov)
    except InsufficientDataError as first:
        if stream is None or not _too_little(periods, spec.still):
            raise
        return _retry_shorter_windows(stream, periods, spec, prov, first)


_DEFAULT_STILL = StillOptions()
_TOO_LITTLE = 0.25  # the default windows found too little: still periods hold less of it
_SHORT_WINDOW = 0.25  # s: the windows looked at when the default ones find too little
_SHORT_MIN_DURATION = 0.5  # s: the shortest period then kept


def _too_little(periods: StillPeriods, still: StillOptions) -> bool:
    """Whether the default windows (1 s, periods of 2 s or more) found too little: still
    periods that hold under a quarter of the samples. A session of poses held for seconds
    is mostly still (a refusal there is about its poses, not its windows); one turned by
    hand with short pauses has no period at all."""
    if still.window != _DEFAULT_STILL.window or still.min_duration != _DEFAULT_STILL.min_duration:
        return False
    samples = periods.info.get("samples", 0)
    return samples > 0 and int(periods.n.sum()) < _TOO_LITTLE * samples


def _retry_shorter_windows(stream: RecordingStream, periods: StillPeriods,
                           spec: CalibrateSpec, prov: dict[str, Any], first: Exception
                           ) -> CalibrationResult:
    """A sensor turned by hand with short pauses between turns (half a second to a second,
    as Magneto's and MotionCal's users record) has no 2-s still periods in 1-s windows: when
    the periods of the default windows (1 s, periods of 2 s or more) cannot support the
    model and hold under a quarter of the recording (`_too_little`), find them again in
    0.25-s windows (at least 8 samples) of 0.5 s or more (a second pass over the recording;
    the threshold retried as at the default windows), and keep that fit when it rests on
    more periods and is clean (status ok, 90 % of the periods within 3 sigma), saying so: an
    `AccelcalWarning` with a `Notice` of kind ``"windows_shortened"``, the result's message
    and ``provenance["windows_shortened"]`` (the window and minimum used). Otherwise the
    first refusal stands. A recording whose default periods calibrate never gets here: its
    periods and its fit are those of the default windows."""
    # 8 samples at least (2 a block), in whole hundredths of a second
    window = max(_SHORT_WINDOW, math.ceil(2 * BLOCKS_PER_WINDOW / stream.fs * 100) / 100)
    if window >= spec.still.window:
        raise first
    still = replace(spec.still, window=window, min_duration=max(_SHORT_MIN_DURATION, window))
    short = replace(spec, still=still)
    found = detect(stream, window=still.window, threshold=still.threshold)
    again = found.periods(window=still.window, threshold=still.threshold,
                          min_duration=still.min_duration)
    if len(again) <= len(periods):
        raise first
    _refuse_non_finite(again)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", AccelcalWarning)
            res = _fit_or_raise_threshold(again, found, stream, short, prov)
    except (InsufficientDataError, ConvergenceError):
        raise first from None
    if res.status is not Status.OK or np.mean(res.diagnostics.inliers) < 0.9:
        raise first
    choice = WindowsShortened(spec.still.window, spec.still.min_duration, len(periods),
                              still.window, still.min_duration, len(again))
    warnings.warn(choice.notice(), AccelcalWarning, stacklevel=5)
    prov["windows_shortened"] = {"window": still.window, "min_duration": still.min_duration}
    return replace(res, still_choices=(*res.still_choices, choice))


def _fit_or_raise_threshold(periods: StillPeriods, found: Detection | None,
                            stream: RecordingStream | None, spec: CalibrateSpec,
                            prov: dict[str, Any]) -> CalibrationResult:
    """The fit of the periods found; a refusal at the automatic threshold is retried at
    higher ones (`_retry_higher_threshold`)."""
    try:
        if len(periods) == 0:
            raise InsufficientDataError(_none_found(periods, spec.still.min_duration))
        return fit(periods, raw_units=_raw_units(periods, spec.fit.raw_units, prov),
                   **spec.fit_keywords())
    except InsufficientDataError as first:
        if found is None or stream is None or spec.still.threshold is not None:
            raise
        return _retry_higher_threshold(found, stream, periods, spec, prov, first)


_RETRY_FACTORS = (2.0, 4.0, 8.0)
_RETRY_MAX_G = 0.040  # the highest threshold looked at, g (the detector's own ceiling)


def _retry_higher_threshold(found: Detection, stream: RecordingStream,
                            periods: StillPeriods, spec: CalibrateSpec,
                            prov: dict[str, Any], first: Exception) -> CalibrationResult:
    """Poses held by hand shake more than a sensor at rest: when the periods found at the
    noise floor's threshold cannot support the model (say a rest on the table, then
    hand-held poses), look again at 2, 4 and 8 times the threshold (at most 40 mg), and keep
    the first fit that is clean (status ok, 90 % of the periods within 3 sigma). Otherwise
    the first refusal stands. The detector's table answers every threshold it covers."""
    thr0 = periods.threshold
    scale = convert("g", periods.units)
    for factor in _RETRY_FACTORS:
        thr = thr0 * factor
        if not np.isfinite(thr) or (scale is not None and thr > _RETRY_MAX_G * scale * 1.0001):
            break
        again = _periods_at(found, stream, spec.still, thr)
        if len(again) <= len(periods):
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", AccelcalWarning)
                res = fit(again, raw_units=_raw_units(again, spec.fit.raw_units, prov),
                          **spec.fit_keywords())
        except InsufficientDataError:
            continue
        if res.status is Status.OK and np.mean(res.diagnostics.inliers) >= 0.9:
            choice = ThresholdRaised(thr0, thr, periods.units)
            warnings.warn(choice.notice(), AccelcalWarning, stacklevel=5)
            prov["threshold_raised"] = thr
            return replace(res, still_choices=(*res.still_choices, choice))
    raise first


def _periods_at(found: Detection, stream: RecordingStream, still: StillOptions,
                threshold: float) -> StillPeriods:
    """The periods at `threshold` from the table, or from a new pass where the table was
    cut below it (a threshold a hair above the detector's 40 mg ceiling)."""
    if found.covers(window=still.window, threshold=threshold):
        return found.periods(window=still.window, threshold=threshold,
                             min_duration=still.min_duration)
    return find_still(stream, window=still.window, threshold=threshold,
                      min_duration=still.min_duration)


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
        return hinted(f"the input holds {n} samples ({n / fs:.1f} s): too short to hold "
                      "still windows; if each row is one static pose, use ",
                      Hint("points", True))
    window = info.get("window", 1.0)
    text = (f"no still periods found: no {window:g}-s window below the threshold "
            f"({periods.threshold:.3g} {periods.units}) lasted {max(min_duration, window):g} s")
    if hint:
        text += hinted("; check the recording, or give ", Hint("threshold"),
                       " (raw units) or a shorter ", Hint("min_duration"))
    return text


def _points(data: Any, read: Any, units: str | None) -> StillPeriods:
    if isinstance(data, (str, Path)):
        from .io import read as read_file

        rec = read_file(data, columns=read.columns, fs=read.fs or 1.0, units=units)
    elif isinstance(data, Recording):
        rec = data
    else:
        rec = _frame_or_array(data, read.fs or 1.0, units, read.columns)
    return still_from_points(rec.acc, units=rec.units, temperature=rec.temperature,
                             pose=rec.pose)


def iter_calibrated(cal: Calibration, stream: Iterable[Recording]) -> Iterable[Recording]:
    """Yield calibrated chunks of `stream` (bounded memory: one chunk at a time)."""
    for chunk in stream:
        f = cal.apply(chunk.acc, chunk.temperature)
        yield replace(chunk, acc=f, units=cal.units)


_GGIR_WINDOW = 10.0  # s
_GGIR_SD = 0.013  # g
_GGIR_SPHERE = 0.3  # g
_GGIR_MAX_TEMP = 40.0  # degC


def _calibrate_ggir(data: Any, spec: CalibrateSpec, progress: Any) -> CalibrationResult:
    """GGIR's method on accelcal's kernels (see `calibrate`, method="ggir")."""
    read, raw_units = spec.read, spec.fit.raw_units
    stream = to_stream(data, fs=read.fs, units=raw_units, columns=read.columns,
                       timezone=read.timezone)
    first = raw_units or stream.units
    if first == "unknown":  # the first chunk tells, as in the detector
        head = next(iter(stream), None)
        first = "unknown" if head is None else guess_units(head.acc)
    scale = convert("g", first)
    if scale is None:
        raise InputError(hinted("method 'ggir' needs raw data in g or m/s^2 (GGIR's 13 mg "
                                "threshold is in g): give ", Hint("raw_units"),
                                ", or use the default method"))
    periods = find_still(_units_override(stream, raw_units), window=_GGIR_WINDOW,
                         threshold=_GGIR_SD * scale, min_duration=0.0, merge=False,
                         progress=progress)
    _refuse_non_finite(periods)
    try:
        res = _fit_ggir_windows(periods, spec, first, scale)
    except (InsufficientDataError, ConvergenceError) as exc:
        exc.still = periods
        raise
    prov = {"method": "ggir", "accelcal": version(),
            "samples": periods.info.get("samples"), "fs": stream.fs,
            "metadata": jsonable(stream.metadata)}
    if isinstance(data, (str, Path)):
        prov["input"] = str(data)
    return stamped(res, prov)


def _fit_ggir_windows(periods: StillPeriods, spec: CalibrateSpec, first: str, scale: float
                      ) -> CalibrationResult:
    """GGIR's sphere criterion, then its fit: with temperature offsets where the windows
    have temperatures of a wearer (40 degC or less) and can separate them from offsets."""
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
    units, gravity = spec.fit.units, spec.fit.gravity
    if np.all(np.isfinite(temp)) and np.mean(temp) <= _GGIR_MAX_TEMP:
        try:
            res = fit_ggir(periods, units=units, gravity=gravity, temperature=True,
                           raw_units=first)
            return replace(res, temperature_choice=TemperatureChoice(
                True, "as GGIR does for recordings with a temperature",
                terms="temperature offsets"))
        except InsufficientDataError:  # the windows cannot separate drift from offsets
            pass
    return fit_ggir(periods, units=units, gravity=gravity, raw_units=first)
