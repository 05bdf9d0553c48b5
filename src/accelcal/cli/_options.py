"""The option groups the commands share, and the maps from parsed flags to the library's
keywords. Below every command module: it imports none of them.

A flag is declared once here (`fit_flags`, `read_flags`, `still_flags`) and turned into the
keywords of `accelcal.calibrate`, `accelcal.find_still` and `accelcal.batch.batch` once here
(`fit_keywords`, `read_keywords`, `still_keywords`)."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import warnings
from collections.abc import Callable, Iterator
from typing import Any

from .._errors import AccelcalError, AccelcalWarning, InputError, InsufficientDataError
from .._hints import message_of, renamed
from .._units import STANDARD_GRAVITY
from ._flags import flagged, worded


def output_flag(parser: argparse.ArgumentParser, *names: str, **kw: Any) -> argparse.Action:
    """Add an option (or positional argument) that names a file or folder the command
    writes; `output_flags` lists them. Each command refuses, before any work, an output
    that is one of its inputs (`check_paths`); the tests give every one an input's path."""
    action = parser.add_argument(*names, **kw)
    action.writes = True  # type: ignore[attr-defined]
    return action


def output_flags(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    """The actions of `parser` added with `output_flag`."""
    return [a for a in parser._actions if getattr(a, "writes", False)]


def fit_flags(c: argparse.ArgumentParser) -> None:
    from ..options import FIT_MODELS, LOSSES, SOLVERS

    c.add_argument("--model", choices=FIT_MODELS, default="triangular",
                   help="sphere (4), gain (6), triangular (9, default), full (12, needs poses)")
    c.add_argument("--solver", choices=SOLVERS, default="lm")
    c.add_argument("--loss", choices=LOSSES, default="huber")
    c.add_argument("--units", choices=["g", "m/s^2"], default="g", help="output units")
    c.add_argument("--gravity", type=float, help="local gravity in output units")
    c.add_argument("--latitude", type=float,
                   help="latitude, degrees: local gravity from the WGS-84 normal gravity")
    c.add_argument("--height", type=float,
                   help="with --latitude: height above the ellipsoid, m (default 0)")
    c.add_argument("--temperature", action=argparse.BooleanOptionalAction, default=None,
                   help="fit temperature drift terms, or not (--no-temperature); default: "
                        "when 3/4 of the still periods have a temperature, they span 3+ "
                        "degC and the terms lower the held-out error by 15 %% or more")


def read_flags(c: argparse.ArgumentParser) -> None:
    c.add_argument("--fs", type=float, help="sample rate, Hz (when the input has no time)")
    c.add_argument("--columns", help="x,y,z column names (optionally ,time[,temperature])")
    c.add_argument("--raw-units", choices=["g", "m/s^2", "counts"],
                   help="units of the input, when the file cannot tell")
    c.add_argument("--topic", help="ROS bag: the Imu topic; PX4 ULog: the message "
                                   "(sensor_accel, sensor_combined); default: the only one")
    c.add_argument("--instance", type=int,
                   help="PX4 ULog: which of several physical sensors (default 0)")
    c.add_argument("--timezone", metavar="ZONE",
                   help="the zone of the recording's clock (an IANA name such as "
                        "Europe/London, or +HH:MM), over the zone the file states: for a "
                        "device file the zone its clock kept, for epoch seconds the zone to "
                        "show them in. Times are printed, and written by apply, in it")


def gyro_file_flag(c: Any) -> None:
    """--gyro FILE, for every command that reads a recording's gyroscope (`calibrate`,
    `apply`, `report`, `noise`): one file of rates with its own time."""
    c.add_argument("--gyro", metavar="FILE",
                   help="the gyroscope's samples in a file of their own, with its own time "
                        "on the recording's clock (imu_tk's pair of files), joined by time: "
                        "interpolated onto the accelerometer's samples (noise reads the "
                        "file's own samples over the span)")


def read_rates(path: str, fs: float | None) -> Any:
    """A gyroscope's own file as a Recording whose `acc` holds the rates: its gyro columns
    (gx, gyro_x, ...; beside a time column) found by name, their units in
    ``metadata["gyro_units"]`` where the names say them, else its three axis columns
    (imu_tk's headerless ``t x y z``)."""
    import dataclasses

    from ..io import read
    from ..io.files import check_input_file
    from ..io.inputs import gyro_units

    check_input_file(path)
    roles = _gyro_columns(path)  # named gyro columns first: gx, gyro_x, ...
    if roles is not None:
        rec = read(path, fs=fs, columns=roles)
        told = gyro_units({f"g{a}": roles[a] for a in "xyz"})
        return dataclasses.replace(rec, metadata={**rec.metadata, "gyro_units": told})
    rec = read(path, fs=fs)
    named = [str(n) for r, n in (rec.metadata.get("columns") or {}).items() if r in "xyz"]
    if named and not all(n.strip().lower() in ("x", "y", "z") or n.isdigit() for n in named):
        raise InputError(f"{path}: --gyro takes the gyroscope's file, and its columns "
                         f"{', '.join(named)} are an accelerometer's; name the rates gx, gy, "
                         "gz (or gyro_x ...), or give the file of rates")
    return rec


def _gyro_columns(path: str) -> dict[str, str] | None:
    """x, y, z (and time) mapped onto a table's gyro columns, from its header."""
    from pathlib import Path

    from ..io.inputs import column_role

    p = Path(path)
    if p.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        names = pq.read_schema(p).names
    else:
        with p.open("r", encoding="utf-8", errors="replace") as f:
            head = next((ln for ln in f if ln.strip() and not ln.startswith("#")), "")
        sep = next((c for c in (",", "\t", ";") if c in head), None)
        names = [n.strip() for n in (head.split(sep) if sep else head.split())]
    roles = {column_role(n): n for n in names if column_role(n) is not None}
    if not all(r in roles for r in ("gx", "gy", "gz")):
        return None
    out = {"x": roles["gx"], "y": roles["gy"], "z": roles["gz"]}
    if "time" in roles:
        out["time"] = roles["time"]
    return out


def gyro_of(args: argparse.Namespace) -> Any:
    """The --gyro file's rates as a Recording (`read_rates`), or None without --gyro."""
    return None if getattr(args, "gyro", None) is None else read_rates(args.gyro, args.fs)


def with_gyro_file(args: argparse.Namespace, rec: Any) -> Any:
    """`rec` with the --gyro file's rates joined onto its samples
    (`accelcal.imu.join_gyro`), or `rec` itself without --gyro."""
    gyro = gyro_of(args)
    if gyro is None:
        return rec
    from ..imu import join_gyro

    return join_gyro(rec, gyro)


def rostopic_flag(c: argparse.ArgumentParser) -> None:
    """--rostopic, for the commands that write kalibr's imu.yaml (`noise`, `export`)."""
    c.add_argument("--rostopic", metavar="TOPIC",
                   help="kalibr's imu.yaml: the ROS topic kalibr reads the IMU from "
                        "(default: the bag's Imu topic, else /imu0 with a warning)")


def still_flags(c: argparse.ArgumentParser) -> None:
    c.add_argument("--window", type=float, default=1.0, help="window length, s (default 1)")
    c.add_argument("--threshold", type=float,
                   help="std threshold, raw units (default: 4 x the noise floor)")
    c.add_argument("--min-duration", type=float, default=2.0,
                   help="shortest still period kept, s (default 2)")


def ggir_flag(c: argparse.ArgumentParser) -> None:
    c.add_argument("--ggir", action="store_true",
                   help="GGIR's method: 10-s windows, 13 mg, sphere criterion, offset+gain")


# what --ggir fixes: the flags it would silently ignore, at their defaults
_GGIR_FIXED = {"model": "triangular", "solver": "lm", "loss": "huber", "temperature": None,
               "threshold": None, "window": 1.0, "min_duration": 2.0, "points": False}


def check_ggir(args: argparse.Namespace) -> None:
    """--ggir fixes the method: refuse the options it would silently ignore."""
    if not args.ggir:
        return
    clash = [f"--{k.replace('_', '-')}" for k, v in _GGIR_FIXED.items()
             if getattr(args, k, v) != v and not (k == "temperature" and args.temperature is False)]
    if clash:
        raise InputError(f"--ggir fixes the method (10-s windows, 13 mg, offset + gain model); "
                         f"drop {', '.join(clash)}")


def method(args: argparse.Namespace) -> str:
    """The `method` keyword of `accelcal.calibrate` and `accelcal.batch.batch`."""
    return "ggir" if args.ggir else "accelcal"


def columns(text: str | None) -> dict[str, str] | None:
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


def progress(total: int | None, label: str) -> Any:
    """A tqdm bar on a terminal, nothing in pipes (`total`: exact or estimated samples; the
    bar's rate and ETA follow from it)."""
    if not sys.stderr.isatty():
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=total, unit="sample", unit_scale=True, desc=label, file=sys.stderr,
               leave=False)
    return bar.update, bar.close


def gravity(args: argparse.Namespace) -> float | None:
    if args.gravity is not None and args.latitude is not None:
        raise InputError("give --gravity or --latitude, not both")
    if args.height is not None and args.latitude is None:
        raise InputError("--height only sets the height for --latitude's normal gravity; "
                         "add --latitude, or drop --height")
    if args.latitude is not None:
        from ..gravity import normal_gravity

        g = normal_gravity(args.latitude, 0.0 if args.height is None else args.height)
        return g if args.units == "m/s^2" else g / STANDARD_GRAVITY
    return args.gravity


def check_paths(inputs: dict[str, Any], outputs: dict[str, Any]) -> None:
    """Refuse, before any long work starts, outputs that are unwritable, empty names, one of
    the inputs (links included) or one another."""
    from ..io.files import check_paths

    check_paths(inputs, outputs)


def fit_keywords(args: argparse.Namespace) -> dict[str, Any]:
    """The keywords of `accelcal.fit.fit` (and `calibrate`) from the `fit_flags` given."""
    return {"model": args.model, "solver": args.solver, "units": args.units,
            "gravity": gravity(args), "loss": args.loss, "temperature": args.temperature}


def read_keywords(args: argparse.Namespace) -> dict[str, Any]:
    """The keywords of `accelcal.io.read` and `accelcal.pipeline.to_stream` from the
    `read_flags` given (`calibrate` takes the raw units as `raw_units`)."""
    out = {"fs": args.fs, "columns": columns(args.columns), "units": args.raw_units}
    for key in ("topic", "instance", "timezone"):  # only where given
        if getattr(args, key, None) is not None:
            out[key] = getattr(args, key)
    return out


def opened(reader: Callable[..., Any], path: Any, **keywords: Any) -> Any:
    """``reader(path, **keywords)`` (`to_stream`, `read`) with `read_keywords`: a refusal
    names the reader's ``units`` as this command line gives it, ``--raw-units`` (the
    command's ``--units`` are the output's)."""
    try:
        return reader(path, **keywords)
    except InputError as exc:
        text = message_of(exc)
        if not any(getattr(h, "name", None) == "units" for h in getattr(text, "hints", ())):
            raise
        raise InputError(renamed(text, {"units": "raw_units"})) from None


def still_keywords(args: argparse.Namespace) -> dict[str, Any]:
    """The keywords of `accelcal.find_still` (and `calibrate`) from the `still_flags` given."""
    return {"window": args.window, "threshold": args.threshold,
            "min_duration": args.min_duration}


def plain(v: Any) -> Any:
    """A numpy scalar as a JSON value (non-finite floats as None)."""
    import numpy as np

    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


def json_flag(c: argparse.ArgumentParser, what: str) -> None:
    c.add_argument("--json", action="store_true",
                   help=f"print {what} as JSON (a refusal too: its reason and exit code)")


def print_json(doc: Any) -> None:
    """A JSON document on stdout, its texts (messages, warnings, reasons) in flags."""
    print(json.dumps(worded(doc), indent=2, default=plain))


def refusal_doc(args: argparse.Namespace, exc: AccelcalError, **facts: Any) -> dict[str, Any]:
    """The JSON object of a refusal (data that cannot support the request): its status,
    reason and exit code, the command and its input, what the refusal counted, and `facts`."""
    doc: dict[str, Any] = {
        "status": "refused" if isinstance(exc, InsufficientDataError) else "not converged",
        "reason": message_of(exc), "exit_code": exc.exit_code,
        "command": getattr(args, "command", None),
        "input": next((getattr(args, k) for k in ("input", "source", "calibration")
                       if getattr(args, k, None) is not None), None)}
    periods = getattr(exc, "periods", None)
    if isinstance(periods, int) and not isinstance(periods, bool):
        doc["periods"] = periods
    return {**doc, **facts}


def print_refusal(args: argparse.Namespace, exc: AccelcalError, **facts: Any) -> None:
    """Under --json, the JSON object of a refusal on stdout (`refusal_doc`), once: a command
    that knows more of its refusal prints it so, `cli.run` prints it for the others."""
    if getattr(args, "json", False) and not getattr(args, "refusal_shown", False):
        args.refusal_shown = True
        print_json(refusal_doc(args, exc, **facts))


def plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


@contextlib.contextmanager
def warnings_seen() -> Iterator[Callable[[], list[str]]]:
    """Record accelcal's warnings (yielding a function that lists their texts so far) and
    pass them on at the end, so that `cli.run` still prints them."""
    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", AccelcalWarning)
            yield lambda: list(dict.fromkeys(  # as the command line says them (flags)
                flagged(message_of(w.message)) for w in caught
                if issubclass(w.category, AccelcalWarning)))
    finally:
        for w in caught:
            warnings.warn(w.message, stacklevel=2)
