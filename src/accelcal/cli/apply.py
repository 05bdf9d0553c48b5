"""`accelcal apply`: calibrate a recording with a calibration file, in bounded memory."""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from .._hints import message_of
from ._options import (
    check_paths,
    gyro_file_flag,
    gyro_of,
    json_flag,
    opened,
    output_flag,
    print_json,
    progress,
    read_flags,
    read_keywords,
)

__all__ = ["register"]


def register(sub: Any) -> None:
    """Add `apply` to the `accelcal` sub-parsers `sub`."""
    a = sub.add_parser("apply", help="calibrate a recording with a calibration file")
    a.add_argument("calibration", nargs="?",
                   help="calibration JSON (at least `matrix` and `offset`), or GGIR's "
                        "coefficient table (.csv, the input's row); left out with "
                        "--ggir-coefficients")
    a.add_argument("input", help="the recording")
    a.add_argument("--ggir-coefficients", metavar="FILE.csv",
                   help="GGIR's coefficient table (its data_quality_report.csv, or a table of "
                        "`accelcal export --format ggir` or `batch --ggir-coefficients`): "
                        "apply the input's row, matched by file name, in place of a "
                        "calibration file")
    output_flag(a, "-o", "--output", required=True, help="output file (.csv, .parquet, .npy)")
    json_flag(a, "what was written")
    read_flags(a)
    gyro_file_flag(a)
    a.set_defaults(func=_cmd_apply)


# a rate for reading a table without time in `apply`, which uses none: the output has no
# time column then, and nothing reads the stream's `fs`
_RATE_UNUSED = 1.0
_KNOWN_UNITS = ("g", "m/s^2", "counts")


def _cmd_apply(args: argparse.Namespace) -> int:
    from ..imu_calibration import ImuCalibration
    from ..io.files import check_input_file
    from ..io.writers import TableWriter, output_format
    from ..pipeline import iter_calibrated

    args.calibration, args.input = _calibration_and_input(args)
    check_input_file(args.input)
    _refuse_swapped(args.calibration, args.input)
    if args.ggir_coefficients or Path(args.calibration).suffix.lower() == ".csv":
        # GGIR's coefficients, the input's row by file name
        imu = ImuCalibration(_ggir_calibration(args.calibration, args.input))
    else:
        imu = ImuCalibration.load(args.calibration, accelerometer=True)  # errors name it
    cal, gcal = imu.accelerometer, imu.gyroscope
    check_paths({"the calibration": args.calibration, "the input": args.input,
                 "--gyro": args.gyro}, {"-o": args.output})
    out = Path(args.output)
    output_format(out)
    if args.gyro is not None and gcal is None:
        raise InputError(f"{args.calibration} has no gyroscope section, so --gyro's rates "
                         "would not be calibrated: calibrate the IMU with its gyroscope "
                         "(accelcal calibrate ... --gyro FILE), or drop --gyro")
    gyro = gyro_of(args)
    stream = _apply_stream(args)
    clock, imputed = _time_layout(stream)
    update, close = progress(stream.n_samples or stream.n_estimate, "apply")
    n, facts = 0, {}
    try:
        with TableWriter.open(out, clock=clock, imputed=imputed) as writer:
            chunks = _gyro_joined(args, gyro, _units_checked(args, cal, stream, facts))
            for chunk in _with_gyro(imu, iter_calibrated(cal, chunks), args.input):
                if n == 0:
                    _refuse_implausible(args, cal, chunk)
                    facts["units"] = _calibrated_units(cal, chunk)
                    facts["time"] = chunk.time is not None
                    facts["gyro"] = chunk.gyro is not None
                writer.write(chunk)
                n += len(chunk)
                if update:
                    update(len(chunk))
            if n == 0:  # inside the with block: no empty output is left
                raise InputError(f"{args.input}: no samples to calibrate")
    finally:
        close()
    units = facts["units"] or "units unknown: the calibration does not record them"
    gyro_units = gcal.units if gcal is not None and facts.get("gyro") else None
    written = _time_facts(out, clock, imputed, facts["time"])
    if args.json:
        d = {"output": str(out), "samples": n, "units": facts["units"],
             "raw_units": facts["raw_units"], "time": facts["time"]}
        if gyro_units:  # only where calibrated gyro columns were written
            d["gyro_units"] = gyro_units
        print_json({**d, **written})
    else:
        rates = f"; gx, gy, gz in {gyro_units}" if gyro_units else ""
        zone = f"; time in {written['timezone']}" if "timezone" in written else ""
        print(f"calibrated {n} samples -> {out} ({units}{rates}{zone})")
    return 0


def _calibration_and_input(args: argparse.Namespace) -> tuple[str, str]:
    """(The calibration's path: the positional one or --ggir-coefficients; the input's)."""
    if args.ggir_coefficients:
        if args.calibration is not None:
            raise InputError("give a calibration file or --ggir-coefficients, not both "
                             "(accelcal apply --ggir-coefficients FILE.csv INPUT -o OUT)")
        return str(args.ggir_coefficients), args.input
    if args.calibration is None:
        raise InputError("give a calibration file and the input (accelcal apply cal.json "
                         "INPUT -o OUT) or GGIR's coefficients (--ggir-coefficients FILE.csv)")
    return args.calibration, args.input


def _refuse_swapped(calibration: str, recording: str) -> None:
    """A recording given as the calibration and a calibration as the recording: say so,
    with the order that works (each file is judged by its content, `accelcal.io._sniff`)."""
    from ..io.files import check_input_file
    from ..io.inputs import sniff

    check_input_file(calibration)
    given, other = sniff(calibration), sniff(recording)
    if given.kind == "recording" and other.kind in ("calibration", "ggir"):
        raise InputError(f"{calibration} is {given.label} and {recording} {other.label}: "
                         "give the calibration first, then the recording: accelcal apply "
                         f"{recording} {calibration} -o OUT")


def _time_layout(stream: Any) -> tuple[Any, bool]:
    """The output's clock (the zone given with --timezone, else the zone the file states;
    None: float seconds) and whether it gets the `imputed` column (the reader filled
    samples in)."""
    from .._clock import clock_of

    return clock_of(stream.metadata), bool((stream.metadata or {}).get("n_imputed"))


def _time_facts(out: Path, clock: Any, imputed: bool, has_time: bool) -> dict[str, Any]:
    """The JSON keys for a time zone and an imputed column, only where they were written."""
    from ..io.writers import output_format

    if output_format(out) == "npy":
        return {}
    d: dict[str, Any] = {}
    if clock is not None and has_time:
        d["timezone"] = clock.zone
    if imputed:
        d["imputed"] = True
    return d


def _apply_stream(args: argparse.Namespace) -> Any:
    """The input as a stream; a table without time is read without --fs (`apply` needs no
    rate: time passes through when present, and is absent from the output otherwise)."""
    from ..pipeline import to_stream

    reading = read_keywords(args)
    try:
        return opened(to_stream, args.input, **reading)
    except InputError as exc:
        if args.fs is not None:
            raise
        first = exc
    try:  # only a rate could fail that a given rate fixes
        return opened(to_stream, args.input, **{**reading, "fs": _RATE_UNUSED})
    except InputError:
        raise first from None


def _units_checked(args: argparse.Namespace, cal: Any, stream: Any,
                   facts: dict[str, Any]) -> Iterator[Any]:
    """The chunks of `stream`, after the first was checked to be in the calibration's raw
    units (the file's units when it tells, else as judged from the norms); the data's raw
    units go into `facts`."""
    from ..still import guess_units

    for k, chunk in enumerate(stream):
        if k == 0:
            told = stream.units in _KNOWN_UNITS
            raw = stream.units if told else guess_units(chunk.acc)
            known = [u for u in (raw, cal.raw_units) if u in _KNOWN_UNITS]
            facts["raw_units"] = known[0] if known else None
            _refuse_other_units(args, cal, raw, told, chunk.acc)
        yield chunk


def _refuse_other_units(args: argparse.Namespace, cal: Any, raw: str, told: bool,
                        acc: np.ndarray) -> None:
    fitted = cal.raw_units
    if fitted not in _KNOWN_UNITS or raw == fitted:
        return
    fix = f"calibrate this sensor's {raw if raw in _KNOWN_UNITS else 'raw'} data instead"
    if args.raw_units:
        raise InputError(f"{args.input}: --raw-units says {raw} but the calibration was "
                         f"fitted to {fitted}; {fix}, or drop --raw-units")
    if told:
        raise InputError(f"{args.input}: holds {raw} but the calibration was fitted to "
                         f"{fitted}; {fix}, or give --raw-units if the file's units are wrong")
    if raw == "unknown" and fitted == "counts":
        return  # counts have no typical norm: nothing to judge by
    med = float(np.median(np.linalg.norm(acc[:100_000], axis=1)))
    looks = f"look like {raw}" if raw in _KNOWN_UNITS else "are in neither g nor m/s^2"
    # g and m/s^2 are judged by the norms, which contradict them here: only counts can be
    # asserted against the norms (--raw-units g on these readings is refused as they are read)
    hint = (f", or give --raw-units {fitted} if the file holds {fitted}"
            if fitted == "counts" else "")
    raise InputError(
        f"{args.input}: the readings {looks} (median norm {med:.4g}) but the calibration "
        f"was fitted to {fitted}; {fix}{hint}")


def _refuse_implausible(args: argparse.Namespace, cal: Any, chunk: Any) -> None:
    """A calibration that does not record its raw units (fitted to unlabelled counts, or a
    bare matrix) is judged by its result: calibrated readings have a median norm near the
    calibration's gravity, in any recording where gravity dominates."""
    from ..still import guess_units

    if cal.raw_units in _KNOWN_UNITS or cal.units not in ("g", "m/s^2") or args.raw_units:
        return
    if guess_units(chunk.acc) == cal.units:
        return
    med = float(np.median(np.linalg.norm(chunk.acc[:100_000], axis=1)))
    raise InputError(
        f"{args.input}: calibrated, the readings' median norm is {med:.4g} {cal.units}, far "
        f"from gravity ({cal.gravity:g} {cal.units}): this is not the data the calibration "
        f"was fitted to; apply it to that sensor's raw data, or give --raw-units to apply "
        "it all the same")


def _calibrated_units(cal: Any, chunk: Any) -> str | None:
    """The output's units: the calibration's, else judged from the calibrated norms."""
    if cal.units in ("g", "m/s^2"):
        return str(cal.units)
    from ..still import guess_units

    guess = guess_units(chunk.acc)
    return f"{guess}, judged from the norms" if guess != "unknown" else None


def _gyro_joined(args: argparse.Namespace, gyro: Any, chunks: Iterator[Any]
                 ) -> Iterator[Any]:
    """The chunks with the --gyro file's rates joined onto each (`accelcal.imu.join_gyro`,
    by time: a table without time needs --fs), or the chunks as they are without it."""
    if gyro is None:
        yield from chunks
        return
    from dataclasses import replace

    from ..imu import join_gyro

    n = 0
    for chunk in chunks:
        if chunk.time is None:  # times from the rate, counted from the first sample
            if args.fs is None:
                raise InputError(f"{args.input} has no time column, and --gyro joins the "
                                 "rates by time: give --fs HZ (its sample rate, the first "
                                 "sample at the gyroscope's time 0)")
            chunk = replace(chunk, metadata={**dict(chunk.metadata or {}), "chunk_start": n})
        n += len(chunk)
        yield join_gyro(chunk, gyro)


def _with_gyro(imu: Any, chunks: Any, source: str) -> Iterator[Any]:
    """Calibrated chunks with their gyroscope calibrated too (`ImuCalibration.rates`: in
    the calibration's units, in the accelerometer's frame); without a gyroscope section the
    raw rates are left out, with a warning (a calibrated file must not carry uncalibrated
    columns); a gyroscope section with no rates to apply it to is said too."""
    import warnings
    from dataclasses import replace

    from .._errors import AccelcalWarning, Notice

    gcal = imu.gyroscope
    told, rates = False, False
    for chunk in chunks:
        rates = rates or chunk.gyro is not None
        if chunk.gyro is not None and gcal is None:
            if not told:
                warnings.warn(AccelcalWarning(Notice(
                    f"{source}: its gyroscope columns are left out: the calibration has no "
                    "gyroscope section", kind="gyro-dropped",
                    fix="calibrate the gyroscope too (accelcal calibrate with its columns)")),
                    stacklevel=2)
                told = True
            chunk = replace(chunk, gyro=None)
        elif chunk.gyro is not None:  # full+g: the bias follows the calibrated force
            chunk = replace(chunk, gyro=imu.rates(chunk.gyro, chunk.acc))
        yield chunk
    if gcal is not None and not rates:
        warnings.warn(AccelcalWarning(Notice(
            f"{source}: the calibration's gyroscope section was not used: the input has no "
            "gyro columns, so only the acceleration is written", kind="gyro-unused",
            fix="give the gyroscope's rates (gyro columns, or gyro=... for a file of their "
                "own) to calibrate them too")), stacklevel=2)


def _ggir_calibration(table: str, input_path: str) -> Any:
    """The calibration of `input_path`'s row in GGIR's coefficient table (its
    data_quality_report.csv or a file written by `accelcal export --format ggir`)."""
    from ..ggir import from_ggir, parse_csv
    from ..io.files import read_text
    from ..model import misplaced

    try:
        text = read_text(table)  # its errors name the file already
    except InputError as exc:
        raise misplaced(table, "ggir") or exc from None
    try:
        rows = parse_csv(text)
    except InputError as exc:
        raise misplaced(table, "ggir") or InputError(f"{table}: " + message_of(exc)) from None
    name = Path(input_path)
    row = rows.get(str(input_path)) or rows.get(name.name) or rows.get(name.stem)
    if row is None:
        listed = sorted({r["filename"] for r in rows.values()})
        raise InputError(f"{table}: no row for {name.name} (the table has "
                         f"{', '.join(listed[:5])}{', ...' if len(listed) > 5 else ''}); "
                         "give the table holding this file's coefficients")
    try:
        return from_ggir(row)
    except InputError as exc:
        raise InputError(f"{table}, row {name.name}: " + message_of(exc)) from None
