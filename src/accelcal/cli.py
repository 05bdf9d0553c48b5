"""The `accelcal` command line: parse, call the library, print. Nothing else lives here."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import AccelcalError, AccelcalWarning, InputError

__all__ = ["main", "run"]


def main(argv: Sequence[str] | None = None) -> None:
    """Console entry point: run and exit with its code."""
    sys.exit(run(argv))


def run(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit code (0 ok, 2 bad input, 3 unsupported data)."""
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse's own usage errors
        return int(exc.code or 0)
    if not hasattr(args, "func"):
        parser.print_help(sys.stderr)
        return 2
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AccelcalWarning)
        try:
            code = int(args.func(args) or 0)
        except AccelcalError as exc:
            _say_warnings(caught)
            print(f"accelcal: error: {exc}", file=sys.stderr)
            return exc.exit_code
        except KeyboardInterrupt:
            print("accelcal: interrupted", file=sys.stderr)
            return 130
        except BrokenPipeError:  # `accelcal still x.csv | head`: the reader left, fine
            _silence_stdout()
            return 0
    _say_warnings(caught)
    return code


def _silence_stdout() -> None:
    import os

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())


def _say_warnings(caught: list[warnings.WarningMessage]) -> None:
    seen = set()
    for w in caught:
        text = str(w.message)
        if issubclass(w.category, AccelcalWarning) and text not in seen:
            seen.add(text)
            print(f"accelcal: warning: {text}", file=sys.stderr)


# ---------------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    from . import __version__

    p = argparse.ArgumentParser(
        prog="accelcal",
        description="Calibrate MEMS accelerometers from still periods.",
    )
    p.add_argument("--version", action="version", version=f"accelcal {__version__}")
    sub = p.add_subparsers(title="commands", metavar="COMMAND")

    d = sub.add_parser("demo", help="simulate a lab session, calibrate it, show the result")
    d.add_argument("--units", choices=["g", "m/s^2", "counts"], default="g",
                   help="raw units of the simulated sensor (default: g)")
    d.add_argument("--seed", type=int, default=2020, help="random seed")
    d.set_defaults(func=_cmd_demo)

    c = sub.add_parser("calibrate", help="fit a calibration to a recording")
    c.add_argument("input", help="CSV/TSV/Parquet/NPY/imu_tk text or device file")
    c.add_argument("-o", "--output", help="calibration JSON to write")
    _fit_options(c)
    _read_options(c)
    _still_options(c)
    c.add_argument("--ggir", action="store_true",
                   help="GGIR's method: 10-s windows, 13 mg, sphere criterion, offset+gain")
    c.add_argument("--points", action="store_true",
                   help="every row of the input is one static pose (averaged readings)")
    c.add_argument("--json", action="store_true", help="print the result as JSON")
    c.add_argument("--report", help="also write an HTML report here")
    c.set_defaults(func=_cmd_calibrate)

    a = sub.add_parser("apply", help="calibrate a recording with a calibration file")
    a.add_argument("calibration", help="calibration JSON (at least `matrix` and `offset`)")
    a.add_argument("input")
    a.add_argument("-o", "--output", required=True, help="output file (.csv, .parquet, .npy)")
    _read_options(a)
    a.set_defaults(func=_cmd_apply)

    s = sub.add_parser("still", help="list the still periods of a recording")
    s.add_argument("input")
    s.add_argument("-o", "--output", help="write the periods as a table (.csv, .parquet)")
    s.add_argument("--json", action="store_true", help="print the periods as JSON")
    _read_options(s)
    _still_options(s)
    s.set_defaults(func=_cmd_still)

    m = sub.add_parser("simulate", help="write a simulated recording and its truth")
    m.add_argument("scenario", choices=["lab", "tumble", "free-living"])
    m.add_argument("-o", "--output", required=True, help="recording to write (.csv, .parquet)")
    m.add_argument("--truth", help="write the true calibration here (JSON)")
    m.add_argument("--units", choices=["g", "m/s^2", "counts"], default="g")
    m.add_argument("--fs", type=float, default=100.0, help="sample rate, Hz")
    m.add_argument("--hours", type=float, default=24.0, help="free-living length, hours")
    m.add_argument("--poses", type=int, default=24, help="lab poses")
    m.add_argument("--noise-mg", type=float, default=4.0)
    m.add_argument("--seed", type=int, default=None)
    m.set_defaults(func=_cmd_simulate)
    _optional_commands(sub)
    return p


def _optional_commands(sub: Any) -> None:
    """Commands whose modules register themselves (noise, export, report, batch)."""
    from . import _cli_extra

    _cli_extra.register(sub)


def _fit_options(c: argparse.ArgumentParser) -> None:
    from .fit import FIT_MODELS, LOSSES, SOLVERS

    c.add_argument("--model", choices=FIT_MODELS, default="triangular",
                   help="sphere (4), gain (6), triangular (9, default), full (12, needs poses)")
    c.add_argument("--solver", choices=SOLVERS, default="lm")
    c.add_argument("--loss", choices=LOSSES, default="huber")
    c.add_argument("--units", choices=["g", "m/s^2"], default="g", help="output units")
    c.add_argument("--gravity", type=float, help="local gravity in output units")
    c.add_argument("--latitude", type=float,
                   help="latitude, degrees: local gravity from the WGS-84 normal gravity")
    c.add_argument("--height", type=float, default=0.0, help="height above the ellipsoid, m")
    c.add_argument("--temperature", action=argparse.BooleanOptionalAction, default=None,
                   help="fit temperature drift terms, or not (--no-temperature); default: "
                        "when 3/4 of the still periods have a temperature, they span 3+ "
                        "degC and the terms lower the held-out error by 15 %% or more")


def _read_options(c: argparse.ArgumentParser) -> None:
    c.add_argument("--fs", type=float, help="sample rate, Hz (when the input has no time)")
    c.add_argument("--columns", help="x,y,z column names (optionally ,time[,temperature])")
    c.add_argument("--raw-units", choices=["g", "m/s^2", "counts"],
                   help="units of the input, when the file cannot tell")


def _still_options(c: argparse.ArgumentParser) -> None:
    c.add_argument("--window", type=float, default=1.0, help="window length, s (default 1)")
    c.add_argument("--threshold", type=float,
                   help="std threshold, raw units (default: 4 x the noise floor)")
    c.add_argument("--min-duration", type=float, default=2.0,
                   help="shortest still period kept, s (default 2)")


def _columns(text: str | None) -> dict[str, str] | None:
    if not text:
        return None
    names = [t.strip() for t in text.split(",")]
    if len(names) < 3 or any(not n for n in names):
        raise InputError(f"--columns needs at least three names x,y,z; got {text!r}")
    keys = ["x", "y", "z", "time", "temperature"]
    if len(names) > len(keys):
        raise InputError(f"--columns takes at most five names (x,y,z,time,temperature); "
                         f"got {len(names)}")
    return dict(zip(keys, names, strict=False))  # fewer names than roles is fine


def _progress(total: int | None, label: str) -> Any:
    """A tqdm bar on a terminal, nothing in pipes (`total`: exact or estimated samples; the
    bar's rate and ETA follow from it)."""
    if not sys.stderr.isatty():
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=total, unit="sample", unit_scale=True, desc=label, file=sys.stderr,
               leave=False)
    return bar.update, bar.close


# ---------------------------------------------------------------------------------------
def _gravity(args: argparse.Namespace) -> float | None:
    if args.gravity is not None and args.latitude is not None:
        raise InputError("give --gravity or --latitude, not both")
    if args.latitude is not None:
        from .gravity import normal_gravity

        g = normal_gravity(args.latitude, args.height)
        return g if args.units == "m/s^2" else g / 9.80665
    return args.gravity


def _check_outputs(*paths: str | None) -> None:
    """Refuse unwritable outputs before any long work starts."""
    from .io.files import check_output_path

    for p in paths:
        if p:
            check_output_path(p)


_GGIR_FIXED = {"model": "triangular", "solver": "lm", "loss": "huber", "temperature": None,
               "threshold": None, "window": 1.0, "min_duration": 2.0, "points": False}


def _check_ggir(args: argparse.Namespace) -> None:
    """--ggir fixes the method: refuse options it would silently ignore."""
    if not args.ggir:
        return
    clash = [f"--{k.replace('_', '-')}" for k, v in _GGIR_FIXED.items()
             if getattr(args, k) != v and not (k == "temperature" and args.temperature is False)]
    if clash:
        raise InputError(f"--ggir fixes the method (10-s windows, 13 mg, offset + gain model); "
                         f"drop {', '.join(clash)}")


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from .pipeline import sha256_soon, to_stream

    _check_ggir(args)
    _check_outputs(args.output, args.report)
    columns = _columns(args.columns)
    data: Any = args.input
    update, close = None, (lambda: None)
    if not args.points:
        data = to_stream(args.input, fs=args.fs, units=args.raw_units, columns=columns)
        digest = sha256_soon(args.input)
        update, close = _progress(data.n_samples or data.n_estimate, "still periods")
    try:
        res = _calibrate_or_report_refusal(args, data, columns, update)
    except BaseException:
        if not args.points:
            digest.cancel()
        raise
    finally:
        close()
    if not args.points:
        res.provenance["input"] = args.input
        res.provenance["sha256"] = digest.result()
    if args.output:
        from .io.files import atomic_write_text

        atomic_write_text(args.output, json.dumps(res.to_dict(), indent=2) + "\n")
    _after_calibrate(args, res)
    if args.json:
        print(json.dumps(res.to_dict(), indent=2))
    else:
        from .summary import format_result

        print(format_result(res))
    return 0


def _calibrate_or_report_refusal(args: argparse.Namespace, data: Any, columns: Any,
                                 update: Any) -> Any:
    """Calibrate; with --report, a refusal still leaves a report saying why."""
    from ._errors import InsufficientDataError
    from .pipeline import calibrate

    try:
        return calibrate(
            data, model=args.model, solver=args.solver, units=args.units,
            gravity=_gravity(args), loss=args.loss, temperature=args.temperature, fs=args.fs,
            raw_units=args.raw_units, columns=columns, points=args.points, window=args.window,
            threshold=args.threshold, min_duration=args.min_duration, progress=update,
            method="ggir" if args.ggir else "accelcal",
        )
    except InsufficientDataError as exc:
        if getattr(args, "report", None) and not args.points:
            from .report import write_refusal_report
            from .still import find_still

            still = find_still(data, window=args.window, threshold=args.threshold,
                               min_duration=args.min_duration)
            write_refusal_report(args.report, str(exc), still, recording=data)
        raise


def _after_calibrate(args: argparse.Namespace, res: Any) -> None:
    """Hooks for options added by optional commands (e.g. --report)."""
    report = getattr(args, "report", None)
    if report:
        from .report import write_report

        write_report(report, res)


def _cmd_apply(args: argparse.Namespace) -> int:
    from .io.files import check_input_file
    from .io.writers import TableWriter
    from .model import Calibration
    from .pipeline import iter_calibrated, to_stream

    cal = Calibration.load(args.calibration)
    src = check_input_file(args.input)
    out = Path(args.output)
    _check_outputs(args.output)
    from .io.writers import output_format

    output_format(out)
    if out.resolve() == src.resolve():
        raise InputError(f"{out}: output would overwrite the input; choose another name")
    stream = to_stream(args.input, fs=args.fs, units=args.raw_units,
                       columns=_columns(args.columns))
    known = ("g", "m/s^2", "counts")
    if cal.raw_units in known and stream.units in known and cal.raw_units != stream.units:
        raise InputError(
            f"{args.input}: holds {stream.units} but the calibration was fitted to "
            f"{cal.raw_units}; calibrate this sensor's {stream.units} data, or give "
            f"--raw-units if the file's units are wrong")
    update, close = _progress(stream.n_samples or stream.n_estimate, "apply")
    n = 0
    try:
        with TableWriter.open(out) as writer:
            for chunk in iter_calibrated(cal, stream):
                writer.write(chunk)
                n += len(chunk)
                if update:
                    update(len(chunk))
    finally:
        close()
    if n == 0:
        raise InputError(f"{args.input}: no samples to calibrate")
    print(f"calibrated {n} samples -> {out} ({cal.units})")
    return 0


def _cmd_still(args: argparse.Namespace) -> int:
    from .pipeline import to_stream
    from .still import find_still

    _check_outputs(args.output)
    if args.output:
        from .io.writers import output_format

        output_format(args.output)
    stream = to_stream(args.input, fs=args.fs, units=args.raw_units,
                       columns=_columns(args.columns))
    update, close = _progress(stream.n_samples or stream.n_estimate, "still periods")
    try:
        periods = find_still(stream, window=args.window, threshold=args.threshold,
                             min_duration=args.min_duration, progress=update)
    finally:
        close()
    cols = periods.to_columns()
    if args.output:
        from .io.writers import write_columns

        write_columns(args.output, cols)
    if args.json:
        rows = [{k: _plain(v[i]) for k, v in cols.items()} for i in range(len(periods))]
        print(json.dumps({"threshold": periods.threshold, "units": periods.units,
                          "periods": rows}, indent=2))
        return 0
    from .summary import format_still

    print(format_still(periods))
    return 0


def _plain(v: Any) -> Any:
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


def _cmd_simulate(args: argparse.Namespace) -> int:
    from . import simulate as sim
    from .io.files import atomic_write_text
    from .io.writers import write_table

    rng = np.random.default_rng(args.seed)
    sensor = sim.random_sensor(args.units, rng=rng, noise_mg=args.noise_mg)
    if args.scenario == "lab":
        s = sim.lab_session(sensor, n_poses=args.poses, fs=args.fs, rng=rng)
    elif args.scenario == "tumble":
        s = sim.tumble(sensor, fs=args.fs, rng=rng)
    else:
        s = sim.free_living(sensor, hours=args.hours, fs=args.fs, rng=rng)
    # unit-suffixed names ("x (g)") keep the raw units through CSV
    write_table(args.output, s.recording, names=tuple(f"{a} ({args.units})" for a in "xyz"))
    if args.truth:
        atomic_write_text(args.truth, s.truth.to_json())
    print(f"wrote {len(s.recording)} samples ({s.recording.duration:.0f} s, "
          f"{len(s.still)} still intervals) -> {args.output}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from .summary import demo_text

    print(demo_text(args.units, args.seed))
    return 0
