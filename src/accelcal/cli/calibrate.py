"""`accelcal calibrate` and `accelcal demo`: fit a calibration to a recording."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from .._errors import ConvergenceError, InputError, InsufficientDataError
from .._hints import message_of, renamed
from ._flags import flagged, worded
from ._options import (
    check_ggir,
    check_paths,
    fit_flags,
    fit_keywords,
    ggir_flag,
    gyro_file_flag,
    json_flag,
    method,
    opened,
    output_flag,
    plain,
    print_json,
    print_refusal,
    progress,
    read_flags,
    read_keywords,
    still_flags,
    still_keywords,
    with_gyro_file,
)

__all__ = ["register"]


def register(sub: Any) -> None:
    """Add `demo` and `calibrate` to the `accelcal` sub-parsers `sub`."""
    d = sub.add_parser("demo", help="simulate a lab session, calibrate it, show the result")
    d.add_argument("--units", choices=["g", "m/s^2", "counts"], default="g",
                   help="raw units of the simulated sensor (default: g)")
    d.add_argument("--seed", type=int, default=2020, help="random seed")
    output_flag(d, "--files", metavar="DIR",
                help="write the documentation's example files into DIR instead (seed_rows.csv, "
                     "session.csv with truth.json, imu.csv, wrist.cwa)")
    json_flag(d, "the session, its truth and the calibration")
    d.set_defaults(func=_cmd_demo)

    c = sub.add_parser("calibrate", help="fit a calibration to a recording")
    c.add_argument("input", help="CSV/TSV/Parquet/NPY/imu_tk text or device file")
    output_flag(c, "-o", "--output", help="calibration JSON to write")
    fit_flags(c)
    read_flags(c)
    still_flags(c)
    ggir_flag(c)
    c.add_argument("--points", action="store_true",
                   help="every row of the input is one static pose (averaged readings)")
    json_flag(c, "the result")
    output_flag(c, "--report", help="also write an HTML report here")
    gyro_flags(c)
    mag_flags(c)
    c.set_defaults(func=_cmd_calibrate)


def gyro_flags(c: argparse.ArgumentParser) -> None:
    """The gyroscope's options of `calibrate`."""
    g = c.add_argument_group("gyroscope (fitted whenever the input has gyro columns)")
    gyro_file_flag(g)
    g.add_argument("--no-gyro", action="store_true", help="calibrate the accelerometer only")
    g.add_argument("--gyro-model", choices=["full", "full+g", "bias"], default=None,
                   help="full: gains, misalignments, bias (the default; giving it also fits "
                        "the gyroscope of a recording longer than 2 h); full+g: also the "
                        "bias's g-sensitivity; bias: the bias alone (too little motion)")
    g.add_argument("--gyro-units", choices=["rad/s", "deg/s"], default="rad/s",
                   help="output units of the rates (default rad/s)")
    g.add_argument("--gyro-raw-units", choices=["counts", "deg/s", "rad/s"],
                   help="what the gyroscope reports (needed by --gyro-model bias)")
    g.add_argument("--protocol", choices=["moves", "ferraris"], default="moves",
                   help="moves: rotations between still periods (default); ferraris: six "
                        "faces and a turn about each axis, labelled by --sections")
    g.add_argument("--sections", metavar="FILE.json",
                   help="imucal's section list (x_p x_a y_p y_a z_p z_a x_rot y_rot z_rot, "
                        "each {start, end} in samples) for --protocol ferraris")


def mag_flags(c: argparse.ArgumentParser) -> None:
    """The magnetometer's options of `calibrate`."""
    from .._units import MAG_RAW_UNITS  # not accelcal.mag: `--help` stays light

    g = c.add_argument_group("magnetometer (fitted whenever the input has mx, my, mz columns "
                             "or a log its magnetometer)")
    g.add_argument("--sensor", choices=["accelerometer", "magnetometer"], default=None,
                   help="magnetometer: the input's x, y, z (a headerless file) or a log's "
                        "magnetometer are calibrated alone, without an accelerometer")
    g.add_argument("--field", metavar="48uT",
                   help="the local field strength with its units (uT, nT, G, mG); default: "
                        "the raw readings' mean norm")
    g.add_argument("--location", metavar="LAT,LON[,ALT_M]",
                   help="field strength and dip from the World Magnetic Model (needs "
                        "accelcal[mag]); the fitted dip is checked against it")
    g.add_argument("--date", metavar="YYYY-MM-DD", help="with --location (default today)")
    g.add_argument("--mag-raw-units", choices=[u for u in MAG_RAW_UNITS if u != "unknown"],
                   help="what the magnetometer reports, when the file cannot tell")
    g.add_argument("--mag-frame", choices=["auto", "symmetric", "accelerometer"],
                   default="auto",
                   help="accelerometer (the default with one): the magnetometer in the "
                        "calibrated accelerometer's axes, fixed by the dip over the still "
                        "periods; symmetric: Magneto's and ArduPilot's symmetric matrix")
    g.add_argument("--mag-topic", metavar="TOPIC",
                   help="ROS bag: the sensor_msgs/MagneticField topic (needed when it has "
                        "several); PX4 ULog: sensor_mag or vehicle_magnetometer")
    g.add_argument("--no-mag", action="store_true", help="leave the magnetometer out")


_MAG_FLAGS = ("field", "location", "date", "mag_raw_units", "mag_topic")
_LOGS = ("ulog", "ros bag")  # logs that may hold a magnetometer: looked for in every one


def _mag_flags_given(args: argparse.Namespace) -> list[str]:
    given = [f"--{k.replace('_', '-')}" for k in _MAG_FLAGS if getattr(args, k) is not None]
    return given + (["--mag-frame"] if args.mag_frame != "auto" else [])


def _magnetometer(args: argparse.Namespace) -> Any:
    """The input's magnetometer as a recording of its own (`accelcal.io.read_mag`), or None
    when it has none (refusing magnetometer options then) or --no-mag says so."""
    from ..io.fileinfo import input_kind

    given = _mag_flags_given(args)
    if args.no_mag:
        if given or args.sensor == "magnetometer":
            raise InputError(f"--no-mag leaves the magnetometer out; drop "
                             f"{', '.join(given) or '--sensor magnetometer'}")
        return None
    kind = input_kind(args.input)
    has = False
    if kind in _LOGS:
        has = True
    elif kind == "table" and not getattr(args, "points", False):
        from ..pipeline import to_stream

        has = "mag_units" in opened(to_stream, args.input, **read_keywords(args)).metadata
    if not has:
        if given:
            raise InputError(f"{args.input}: {', '.join(given)} calibrate a magnetometer, and "
                             "the input has none (mx, my, mz columns; a log's sensor_mag)")
        return None
    try:
        return _read_mag(args, fs=args.fs, instance=args.instance)
    except InputError:
        if given or kind not in _LOGS:
            raise
        return None  # a log without a magnetometer


def _read_mag(args: argparse.Namespace, **keywords: Any) -> Any:
    """`accelcal.io.read_mag` of the input, its `topic` from --mag-topic (the errors say
    so: --topic chooses the accelerometer's)."""
    from ..io import read_mag

    try:
        return read_mag(args.input, topic=args.mag_topic, **keywords)
    except InputError as exc:  # the magnetometer's topic is --mag-topic here
        raise InputError(renamed(message_of(exc), {"topic": "mag_topic"})) from None


def _mag_only(args: argparse.Namespace) -> Any:
    """The recording of a magnetometer to calibrate alone (--sensor magnetometer, or a file
    of its columns only), else None."""
    from dataclasses import replace

    from ..io import read, read_mag
    from ..io.fileinfo import input_kind

    if args.sensor == "accelerometer" or getattr(args, "points", False):
        return None
    kind = input_kind(args.input)
    if args.sensor != "magnetometer":
        if kind != "table":
            return None
        from ..pipeline import to_stream

        meta = opened(to_stream, args.input, **read_keywords(args)).metadata
        if meta.get("sensor") != "magnetometer":
            return None
    if args.no_mag:
        raise InputError(f"{args.input}: --no-mag leaves the magnetometer out, and the input "
                         "holds a magnetometer only: drop --no-mag (or --sensor magnetometer)")
    if kind in _LOGS:
        return _read_mag(args, instance=args.instance)
    keywords = {k: v for k, v in read_keywords(args).items() if k != "units"}
    keywords["fs"] = args.fs or 1.0  # a magnetometer alone is a set of points: any rate
    rec = read(args.input, **keywords)
    if rec.metadata.get("sensor") == "magnetometer":
        return rec
    if rec.mag is not None:
        return read_mag(args.input, fs=args.fs)
    return replace(rec, metadata={**dict(rec.metadata), "sensor": "magnetometer",
                                  "mag_units": "unknown"})


def _mag_result(args: argparse.Namespace, mag: Any, accel: Any = None) -> Any:
    """The magnetometer's calibration from its recording, with `accel` (a CalibrationResult)
    in the accelerometer's axes."""
    from ..mag import calibrate_mag

    told = (mag.metadata or {}).get("mag_units", "unknown")
    location = None
    if args.location is not None:
        location = [v.strip() for v in args.location.split(",")]
    elif args.date is not None:
        raise InputError("--date is the date of --location's field: add --location")
    frame = args.mag_frame
    if accel is None and frame == "accelerometer":
        raise InputError("--mag-frame accelerometer needs an accelerometer in the input")
    return calibrate_mag(mag.acc, accel=accel, time=mag.time, field=args.field,
                         location=location, date=args.date,
                         raw_units=args.mag_raw_units or told,
                         frame=frame if accel is not None else "symmetric", loss=args.loss)


def _cmd_calibrate_mag(args: argparse.Namespace, mag: Any) -> int:
    """A magnetometer calibrated alone: its section written to -o, printed or as JSON."""
    from .._provenance import stamp
    from ..pipeline import sha256_of

    res = worded(_mag_result(args, mag))
    doc = {"magnetometer": res.to_dict(),
           "provenance": stamp(args.input, sha256=sha256_of(Path(args.input)))}
    if args.output is not None:
        from ..io.files import atomic_write_text

        atomic_write_text(args.output, json.dumps(doc, indent=2) + "\n")
    if args.json:
        print_json(doc)
    else:
        print(res)
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    check_ggir(args)
    check_paths({"the input": args.input, "--gyro": args.gyro, "--sections": args.sections},
                {"-o": args.output, "--report": args.report})
    if not args.report:
        return _calibrate_command(args)
    from ..report import figure_workers

    with figure_workers():  # the report's figures: processes started before any thread,
        return _calibrate_command(args)  # loading matplotlib while the recording is read


def _calibrate_command(args: argparse.Namespace) -> int:
    from .._preload import solver_soon
    from ..pipeline import sha256_soon, to_stream

    solver_soon()  # every calibration fits: its imports beside the reader's survey too
    alone = _mag_only(args)
    if alone is not None:
        if args.report:
            raise InputError("--report describes the accelerometer: a magnetometer "
                             "calibrated alone has no report yet; drop --report")
        return _cmd_calibrate_mag(args, alone)
    mag = _magnetometer(args)
    if _wants_gyro(args):
        return _cmd_calibrate_imu(args, mag)
    data: Any = args.input
    update, close = None, (lambda: None)
    if not args.points:
        data = getattr(args, "opened_stream", None)  # `_wants_gyro` opened it
        if data is None:
            data = opened(to_stream, args.input, **read_keywords(args))
        digest = sha256_soon(args.input)
        update, close = progress(data.n_samples or data.n_estimate, "still periods")
    try:
        res = _calibrate_or_report_refusal(args, data, update)
    except BaseException:
        if not args.points:
            digest.cancel()
        raise
    finally:
        close()
    if not args.points:
        res.provenance["input"] = args.input
        res.provenance["sha256"] = digest.result()
    if mag is not None:
        from ..imu import ImuResult

        res = _with_mag(args, ImuResult(res, None), mag)
    return _deliver(args, res, mag=mag)


def _with_mag(args: argparse.Namespace, res: Any, mag: Any, recording: Any = None) -> Any:
    """`res` (an ImuResult) with the magnetometer fitted on top; a refused magnetometer
    still leaves the report (--report) of the other sensors with its reason."""
    from dataclasses import replace

    try:
        return replace(res, magnetometer=_mag_result(args, mag, res.accelerometer))
    except InsufficientDataError as exc:
        if args.report:
            from ..report import write_report

            write_report(args.report, worded(res), recording=recording, mag=exc,
                         mag_recording=mag, wording=flagged)
        raise


def _deliver(args: argparse.Namespace, res: Any, recording: Any = None,
             mag: Any = None) -> int:
    """The result as a command-line user gets it, its texts in flags: the calibration file
    (-o), the report (--report), the JSON (--json) or the text on stdout."""
    res = worded(res)
    if args.output is not None:
        from ..io.files import atomic_write_text

        atomic_write_text(args.output, json.dumps(res.to_dict(), indent=2) + "\n")
    if args.report:
        from ..report import write_report

        write_report(args.report, res, recording=recording, mag_recording=mag)
    if args.json:
        print_json(res.to_dict())
    else:
        from ..imu import ImuResult
        from ..summary import format_result

        print(str(res) if isinstance(res, ImuResult) else format_result(res))
    return 0


_GYRO_SESSION_HOURS = 2.0  # longer recordings with gyro columns: free-living, not a session


def _wants_gyro(args: argparse.Namespace) -> bool:
    """Whether to fit the gyroscope: asked for, or the input carries gyro columns and is a
    session (hours of free-living data are calibrated for the accelerometer alone)."""
    asked = (args.gyro is not None or args.protocol == "ferraris"
             or args.gyro_model is not None)
    if args.no_gyro:
        if asked:
            raise InputError("--no-gyro calibrates the accelerometer only; drop --gyro / "
                             "--protocol ferraris, or drop --no-gyro")
        return False
    if args.sections is not None and args.protocol != "ferraris":
        raise InputError("--sections labels a Ferraris session: add --protocol ferraris")
    if asked:
        if args.points or args.ggir:
            raise InputError("the gyroscope is fitted from a recording's moves: drop "
                             f"{'--points' if args.points else '--ggir'}")
        _check_ferraris(args)
        return True
    if args.points or args.ggir:  # GGIR's method and static points: the accelerometer
        return False
    from ..pipeline import to_stream

    stream = opened(to_stream, args.input, **read_keywords(args))
    args.opened_stream = stream  # calibrate reads it (each pass starts afresh): one survey
    if "gyro_units" not in stream.metadata:  # the readers say so from the header: no read
        return False
    first = next(iter(stream), None)  # a topic may mark its rates absent: look
    if first is None or first.gyro is None:
        return False
    n = stream.n_samples or stream.n_estimate or 0
    if n / stream.fs > _GYRO_SESSION_HOURS * 3600.0:  # free-living: no session of moves
        import warnings

        from .._errors import AccelcalWarning, Notice

        warnings.warn(AccelcalWarning(Notice(
            f"{args.input}: the gyroscope is calibrated from a session of poses and moves; "
            f"this recording lasts {n / stream.fs / 3600.0:.1f} h, so only the "
            "accelerometer is calibrated", kind="gyro-skipped",
            fix="record a session of poses joined by turns, or give --gyro-model to fit it "
                "all the same")), stacklevel=2)
        return False
    return True


_FERRARIS_FIXED = {"model": "triangular", "loss": "huber", "temperature": None,
                   "threshold": None, "solver": "lm"}


def _check_ferraris(args: argparse.Namespace) -> None:
    """The Ferraris protocol fixes the accelerometer's fit (model full from its labelled
    faces): refuse options it would silently ignore."""
    if args.protocol != "ferraris":
        return
    clash = [f"--{k}" for k, v in _FERRARIS_FIXED.items() if getattr(args, k) != v]
    if clash:
        raise InputError("--protocol ferraris fits the accelerometer's full model from the "
                         f"six labelled faces of --sections; drop {', '.join(clash)}")


def _cmd_calibrate_imu(args: argparse.Namespace, mag: Any = None) -> int:
    """Accelerometer and gyroscope from one session: both written to -o; a refusal still
    leaves its report (--report) and its JSON (--json)."""
    from ..imu import GyroOptions, calibrate_imu
    from ..io import read
    from ..options import FitOptions, StillOptions
    from ..pipeline import sha256_of

    if args.protocol == "ferraris" and args.sections is None:
        raise InputError("--protocol ferraris needs --sections FILE.json (imucal's list)")
    sections = None
    if args.sections is not None:
        from ..gyro import sections_from_json
        from ..io.files import read_text

        try:
            sections = sections_from_json(read_text(args.sections))
        except InputError as exc:
            raise InputError(f"{args.sections}: " + message_of(exc)) from None
    rec = with_gyro_file(args, opened(read, args.input, **read_keywords(args)))
    told = rec.metadata.get("gyro_units", "unknown")
    options = GyroOptions(method=args.protocol, model=args.gyro_model or "full",
                          units=args.gyro_units, sections=sections,
                          raw_units=args.gyro_raw_units or told)
    try:
        result = calibrate_imu(
            rec, fit=FitOptions(**fit_keywords(args), raw_units=args.raw_units),
            still=StillOptions(**still_keywords(args)), gyro_options=options)
    except (InsufficientDataError, ConvergenceError) as exc:
        _report_refusal(args, exc, rec)
        raise
    prov = result.accelerometer.provenance
    prov["input"], prov["sha256"] = args.input, sha256_of(Path(args.input))
    if args.gyro is not None:
        prov["gyro_input"], prov["gyro_sha256"] = args.gyro, sha256_of(Path(args.gyro))
    if mag is not None:
        result = _with_mag(args, result, mag, rec)
    return _deliver(args, result, recording=rec, mag=mag)


def _report_refusal(args: argparse.Namespace, exc: Exception, data: Any) -> None:
    """A refused calibration's report (--report) and JSON (--json), before its error line."""
    still = refusal_periods(exc, data, args) if (args.report or args.json) else None
    if args.report:
        from ..report import write_refusal_report

        write_refusal_report(args.report, exc, still, recording=data, model=args.model,
                             wording=flagged)
    print_refusal(args, exc, **_refusal_facts(args, exc, still))


def _calibrate_or_report_refusal(args: argparse.Namespace, data: Any, update: Any) -> Any:
    """Calibrate; a refusal still leaves a report saying why (--report) and prints a JSON
    object (--json) before the error line."""
    from ..pipeline import calibrate

    reading = read_keywords(args)
    try:
        return calibrate(
            data, **fit_keywords(args), **still_keywords(args), fs=reading["fs"],
            columns=reading["columns"], raw_units=args.raw_units, points=args.points,
            progress=update, method=method(args),
        )
    except (InsufficientDataError, ConvergenceError) as exc:
        if args.points:
            print_refusal(args, exc, **_refusal_facts(args, exc, None))
        else:
            _report_refusal(args, exc, data)
        raise


def refusal_periods(exc: Exception, data: Any, args: argparse.Namespace) -> Any:
    """The still periods a refused calibration found: carried by the refusal when the
    pipeline gives them, else found again."""
    from ..still import StillPeriods, find_still

    for name in ("still", "periods"):
        found = getattr(exc, name, None)
        if isinstance(found, StillPeriods):
            return found
    return find_still(data, **still_keywords(args))


def _refusal_facts(args: argparse.Namespace, exc: Exception, still: Any) -> dict[str, Any]:
    """What the JSON of a refused calibration tells beside its reason: the model asked
    for, and what the search for still periods found."""
    periods = getattr(exc, "periods", None)
    if periods is None and still is not None:
        periods = len(still)
    return {
        "model": "ggir" if args.ggir else args.model,
        "periods": periods,
        "threshold": None if still is None else plain(still.threshold),
        "raw_units": None if still is None else still.units,
    }


def _cmd_demo(args: argparse.Namespace) -> int:
    """A simulated lab session, calibrated, printed beside its truth."""
    import warnings

    import numpy as np

    from .._errors import AccelcalWarning
    from ..pipeline import calibrate
    from ..simulate import lab_session, random_sensor
    from ..summary import demo_parameters, format_demo
    from .simulate import check_seed

    if args.files is not None:
        from ..datasets import write_examples

        written = write_examples(args.files)
        if args.json:
            print_json({"files": [str(p) for p in written]})
        else:
            print(f"wrote {len(written)} example files to {args.files}: "
                  + ", ".join(p.name for p in written))
        return 0
    check_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    sim = lab_session(random_sensor(args.units, rng=rng), n_poses=24, rng=rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        res = worded(calibrate(sim.recording))
    if not args.json:
        print(format_demo(sim, res))
        return 0
    r = sim.recording
    print_json({"session": {"poses": len(sim.still), "samples": len(r), "fs": r.fs,
                            "raw_units": r.units, "seed": args.seed},
                "truth": sim.truth.to_dict(),
                "canonical": [{"name": n, "true": t, "estimated": e, "sigma": s}
                              for n, t, e, s in demo_parameters(sim, res)],
                "result": res.to_dict()})
    return 0
