"""`accelcal report`: calibrate a recording and write an HTML report."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import ConvergenceError, InsufficientDataError
from ._flags import as_flags
from ._options import (
    fit_flags,
    fit_keywords,
    output_flag,
    read_flags,
    read_keywords,
    still_flags,
    still_keywords,
    warnings_seen,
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
    r.add_argument("--noise", action="store_true",
                   help="also analyse noise on the longest still period")
    r.add_argument("--json", action="store_true",
                   help="print what was written as JSON (output, format, status, warnings)")
    r.set_defaults(func=_cmd_report)


def _cmd_report(args: argparse.Namespace) -> int:
    from ..io.files import check_paths

    check_paths({"the input": args.input},
                {"-o": args.output, "--calibration-out": args.calibration_out})
    with warnings_seen() as seen:
        try:
            res, _rec = _report(args)
        except (InsufficientDataError, ConvergenceError) as exc:
            if args.json:
                print(json.dumps({"status": "refused", "reason": as_flags(str(exc)),
                                  "output": args.output, "format": "html", "warnings": seen()},
                                 indent=2))
            raise
        if args.json:
            print(json.dumps({"status": res.status.value, "output": args.output,
                              "format": "html", "calibration_out": args.calibration_out,
                              "warnings": seen()}, indent=2))
    if not args.json:
        print(f"report -> {args.output} ({res.status.value})")
    return 0


def _report(args: argparse.Namespace) -> tuple[Any, Any]:
    """Calibrate and write the report (a refusal report when the data cannot support a fit)."""
    from ..io import read
    from ..pipeline import sha256_of
    from ..report import write_refusal_report, write_report
    from .calibrate import refusal_periods

    rec = read(args.input, **read_keywords(args))
    try:
        res = _calibrated(args, rec)
    except (InsufficientDataError, ConvergenceError) as exc:
        still = refusal_periods(exc, rec, args)
        write_refusal_report(args.output, exc, still, recording=rec, model=args.model,
                             wording=as_flags)
        raise
    acc = getattr(res, "accelerometer", res)  # an ImuResult holds both sensors
    acc.provenance["input"] = args.input
    acc.provenance["sha256"] = sha256_of(Path(args.input))
    noise = _longest_still_noise(rec, acc) if args.noise else None
    write_report(args.output, res, recording=rec, noise=noise)
    if args.calibration_out:
        from ..io.files import atomic_write_text

        atomic_write_text(args.calibration_out, json.dumps(res.to_dict(), indent=2) + "\n")
    return res, rec


_GYRO_SESSION_HOURS = 2.0  # as `calibrate`: longer recordings are free-living


def _calibrated(args: argparse.Namespace, rec: Any) -> Any:
    """The accelerometer's calibration, and the gyroscope's on top when the recording is a
    session with gyro columns (as `calibrate` does)."""
    from ..pipeline import calibrate

    if rec.gyro is None or len(rec) / rec.fs > _GYRO_SESSION_HOURS * 3600.0:
        return calibrate(rec, **fit_keywords(args), **still_keywords(args),
                         raw_units=args.raw_units)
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
    acc = res.calibration.apply(rec.acc[p.start[k]: p.stop[k]],
                                None if rec.temperature is None else
                                rec.temperature[p.start[k]: p.stop[k]])
    return characterise(acc, rec.fs, units=res.calibration.units)
