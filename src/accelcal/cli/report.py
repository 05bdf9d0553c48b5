"""`accelcal report`: calibrate a recording and write an HTML report."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import ConvergenceError, InputError, InsufficientDataError
from .._overview import collecting
from .._preload import solver_soon
from ..recording import Recording
from ._flags import flagged, worded
from ._options import (
    fit_flags,
    fit_keywords,
    gyro_file_flag,
    json_flag,
    opened,
    output_flag,
    print_json,
    print_refusal,
    read_flags,
    read_keywords,
    still_flags,
    still_keywords,
    warnings_seen,
    with_gyro_file,
)

__all__ = ["register"]


def register(sub: Any) -> None:
    """Add `report` to the `accelcal` sub-parsers `sub`."""
    r = sub.add_parser("report", help="calibrate a recording and write an HTML report")
    r.add_argument("input")
    output_flag(r, "-o", "--output", required=True, help="report file (.html)")
    output_flag(r, "--calibration-out", help="also write the calibration JSON here")
    fit_flags(r)
    read_flags(r)
    still_flags(r)
    gyro_file_flag(r)
    from .calibrate import mag_flags

    mag_flags(r)
    r.add_argument("--noise", action="store_true",
                   help="also analyse noise on the longest still period")
    json_flag(r, "what was written (output, format, status, warnings)")
    r.set_defaults(func=_cmd_report)


def _cmd_report(args: argparse.Namespace) -> int:
    from ..io.files import check_paths

    check_paths({"the input": args.input, "--gyro": args.gyro},
                {"-o": args.output, "--calibration-out": args.calibration_out})
    with warnings_seen() as seen:
        try:
            res, _rec = _report(args)
        except (InsufficientDataError, ConvergenceError) as exc:
            print_refusal(args, exc, output=args.output, format="html", warnings=seen())
            raise
        if args.json:
            print_json({"status": res.status.value, "output": args.output, "format": "html",
                        "calibration_out": args.calibration_out, "warnings": seen()})
    if not args.json:
        print(f"report -> {args.output} ({res.status.value})")
    return 0


def _report(args: argparse.Namespace) -> tuple[Any, Any]:
    """Calibrate and write the report (a refusal report when the data cannot support a fit),
    with a progress bar on a terminal: reading, still periods, figures."""
    if args.sensor == "magnetometer":
        raise InputError("accelcal report describes an accelerometer session (and its "
                         "gyroscope and magnetometer): a magnetometer alone is calibrated by "
                         "accelcal calibrate; drop --sensor magnetometer")
    from ..report import figure_workers

    with figure_workers():  # the figures' processes, started before any thread: they load
        return _report_drawn(args)  # matplotlib while the recording is calibrated


def _report_drawn(args: argparse.Namespace) -> tuple[Any, Any]:
    from ..pipeline import sha256_of, sha256_soon
    from ..report import write_refusal_report, write_report
    from .calibrate import _magnetometer, refusal_periods

    solver_soon()  # the fit's libraries beside the reader's survey and the detector's pass
    mag = _magnetometer(args)
    bar = _Stages()
    digest = sha256_soon(args.input)  # hashed beside the calibration's pass
    try:
        rec = with_gyro_file(args, _read(args, bar))
        bar.stage("still periods", _samples(rec))
        try:
            with collecting() as passes:  # a stream's signal, drawn from the detector's pass
                res = worded(_calibrated(args, rec, bar.update))
        except (InsufficientDataError, ConvergenceError) as exc:
            bar.stage("drawing the figures")
            still = refusal_periods(exc, rec, args)
            write_refusal_report(args.output, exc, still, recording=rec, model=args.model,
                                 wording=flagged)
            raise
        acc = getattr(res, "accelerometer", res)  # an ImuResult holds both sensors
        acc.provenance["input"] = args.input
        acc.provenance["sha256"] = digest.result()
        if args.gyro is not None:
            acc.provenance["gyro_input"] = args.gyro
            acc.provenance["gyro_sha256"] = sha256_of(Path(args.gyro))
        noise = _longest_still_noise(rec, acc) if args.noise else None
        env = None
        if not isinstance(rec, Recording) and passes:  # no second pass over the stream
            from ..report.figures import overview_envelope

            env = overview_envelope(passes[-1], acc.calibration)
        if mag is not None:
            res = _with_mag(args, res, mag, rec, bar, env)
        bar.stage("drawing the figures")
        write_report(args.output, res, recording=rec, noise=noise, mag_recording=mag,
                     envelope=env)
    finally:
        digest.cancel()  # (nothing once it is done)
        bar.close()
    if args.calibration_out:
        from ..io.files import atomic_write_text

        atomic_write_text(args.calibration_out, json.dumps(res.to_dict(), indent=2) + "\n")
    return res, rec


def _with_mag(args: argparse.Namespace, res: Any, mag: Any, rec: Any, bar: Any,
              env: Any = None) -> Any:
    """`res` with the magnetometer fitted on top (an ImuResult); a refused magnetometer
    leaves the report of the other sensors with its reason, then the refusal goes on."""
    from ..imu import ImuResult
    from ..report import write_report
    from .calibrate import _mag_result

    imu = res if isinstance(res, ImuResult) else ImuResult(res, None)
    try:
        return dataclasses.replace(imu, magnetometer=worded(
            _mag_result(args, mag, imu.accelerometer)))
    except InsufficientDataError as exc:
        bar.stage("drawing the figures")
        write_report(args.output, imu, recording=rec, mag=exc, mag_recording=mag,
                     envelope=env, wording=flagged)
        raise


class _Stages:
    """The report's progress bar on a terminal (nothing in pipes, as `progress`): the samples
    read, then searched for still periods, then the figures drawn."""

    _COUNTED = "{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}]"
    _UNCOUNTED = "{desc}"

    def __init__(self) -> None:
        self._tty = sys.stderr.isatty()
        self._bar: Any = None

    @property
    def update(self) -> Callable[[int], Any] | None:
        """The callback of the samples done (None in pipes)."""
        return None if self._bar is None else self._bar.update

    def stage(self, label: str, total: int | None = None) -> None:
        """Start the stage `label` over `total` samples (None: a stage without a count)."""
        if not self._tty:
            return
        form = self._COUNTED if total else self._UNCOUNTED
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=total, unit="sample", unit_scale=True, desc=label,
                             file=sys.stderr, leave=False, bar_format=form)
            return
        self._bar.set_description_str(label, refresh=False)
        self._bar.bar_format = form
        self._bar.reset(total=total)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _read(args: argparse.Namespace, bar: _Stages) -> Any:
    """The recording, read chunk by chunk as `calibrate` reads it (the same reader), counted
    on the progress bar; a long recording without a gyroscope (free-living data) stays a
    stream: the calibration and the figures each read it chunk by chunk, in bounded
    memory, as `calibrate` does."""
    from ..pipeline import to_stream
    from ..recording import concat

    stream = opened(to_stream, args.input, **read_keywords(args))
    n = stream.n_samples or stream.n_estimate or 0
    if (args.gyro is None and "gyro_units" not in stream.metadata
            and n / stream.fs > _STREAM_HOURS * 3600.0):
        return stream
    bar.stage("reading", stream.n_samples or stream.n_estimate)
    parts = []
    for chunk in stream:
        parts.append(chunk)
        if bar.update is not None:
            bar.update(len(chunk))
    if not parts:
        raise InputError(f"{args.input}: the recording holds no samples")
    return dataclasses.replace(concat(parts), metadata=dict(stream.metadata))


_GYRO_SESSION_HOURS = 2.0  # as `calibrate`: longer recordings are free-living
_STREAM_HOURS = 2.0  # longer recordings without a gyroscope are reported from a stream


def _samples(rec: Any) -> int | None:
    """The samples of a Recording or a RecordingStream (None where a stream cannot tell)."""
    return len(rec) if isinstance(rec, Recording) else (rec.n_samples or rec.n_estimate)


def _calibrated(args: argparse.Namespace, rec: Any, update: Any = None) -> Any:
    """The accelerometer's calibration, and the gyroscope's on top when the recording is a
    session with gyro columns (as `calibrate` does); `update` counts the samples searched
    for still periods."""
    from ..pipeline import calibrate

    if (not isinstance(rec, Recording) or rec.gyro is None
            or len(rec) / rec.fs > _GYRO_SESSION_HOURS * 3600.0):
        return calibrate(rec, **fit_keywords(args), **still_keywords(args),
                         raw_units=args.raw_units, progress=update)
    from ..imu import GyroOptions, calibrate_imu
    from ..options import FitOptions, StillOptions

    told = rec.metadata.get("gyro_units", "unknown")
    return calibrate_imu(rec, fit=FitOptions(**fit_keywords(args), raw_units=args.raw_units),
                         still=StillOptions(**still_keywords(args)),
                         gyro_options=GyroOptions(raw_units=told))


def _longest_still_noise(rec: Any, res: Any) -> Any:
    from ..noise import characterise

    p = res.still
    k = int(np.argmax(p.n))
    period = _between(rec, int(p.start[k]), int(p.stop[k]))
    acc = res.calibration.apply(period.acc, period.temperature)
    return characterise(acc, rec.fs, units=res.calibration.units)


def _between(rec: Any, start: int, stop: int) -> Recording:
    """Samples [start, stop) of a Recording, or of a stream read up to them."""
    if isinstance(rec, Recording):
        return rec.slice(start, stop)
    from ..recording import concat

    parts, at = [], 0
    for chunk in rec:
        a, b = max(start - at, 0), min(stop - at, len(chunk))
        if a < b:
            parts.append(chunk.slice(a, b))
        at += len(chunk)
        if at >= stop:
            break
    if not parts:
        raise InputError(f"the recording holds no samples {start} to {stop}")
    return concat(parts)
