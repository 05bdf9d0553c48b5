"""The `accelcal` command line: parse, call the library, print. Nothing else lives here."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import signal
import sys
import threading
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._cli_flags import as_flags
from ._cli_options import (
    _check_paths,
    _columns,
    _fit_options,
    _gravity,
    _progress,
    _read_options,
    _still_options,
)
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
    with _sigterm_raises(), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AccelcalWarning)
        try:
            _check_flags(args)
            code = int(args.func(args) or 0)
        except AccelcalError as exc:
            _say_warnings(caught)
            print(f"accelcal: error: {as_flags(str(exc))}", file=sys.stderr)
            return exc.exit_code
        except KeyboardInterrupt:
            print("accelcal: interrupted", file=sys.stderr)
            return 130
        except _Terminated:  # the with blocks on the way out removed their temporaries
            print("accelcal: terminated", file=sys.stderr)
            return 128 + signal.SIGTERM
        except BrokenPipeError:  # `accelcal still x.csv | head`: the reader left, fine
            _silence_stdout()
            return 0
    _say_warnings(caught)
    return code


class _Terminated(BaseException):
    """SIGTERM, raised where the main thread is, so that cleanups run as for Ctrl-C."""


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """Turn SIGTERM into `_Terminated` while a command runs (main thread only), so that a
    killed run leaves no temporary file; the previous handler comes back afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one must not cut the cleanup
        raise _Terminated

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


# Ranges of the flags the library's front doors do not check themselves (they refuse NaN,
# zero and negative values of --fs, --window, --threshold): dest -> (flag, low, high, unit).
# Beyond these the arrays or the formulas behind the flags break down.
_FLAG_RANGES: dict[str, tuple[str, float, float, str]] = {
    "fs": ("--fs", -math.inf, 1e6, "Hz"),
    "window": ("--window", -math.inf, 3600.0, "s"),
    "threshold": ("--threshold", -math.inf, 1e6, "raw units"),
    "height": ("--height", -1000.0, 20000.0, "m above the ellipsoid"),
}


def _check_flags(args: argparse.Namespace) -> None:
    """Refuse a flag outside its range, naming the flag, before any work starts."""
    if args.func is _cmd_simulate:  # its numbers have ranges of their own
        return
    for dest, (flag, low, high, unit) in _FLAG_RANGES.items():
        value = getattr(args, dest, None)
        if not isinstance(value, float):
            continue
        if low == -math.inf and value > high:  # NaN and <= 0: the library's own message
            raise InputError(f"{flag} must be at most {high:g} {unit}, got {value:g}")
        if low > -math.inf and not low <= value <= high:
            raise InputError(f"{flag} must be within {low:g}..{high:g} {unit}, got {value:g}")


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
            print(f"accelcal: warning: {as_flags(text)}", file=sys.stderr)


# ---------------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    from ._version import __version__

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
    a.add_argument("--json", action="store_true", help="print what was written as JSON")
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
    m.add_argument("scenario", choices=list(_SIM_OPTIONS),
                   help="lab (poses), tumble (six faces, pose labels), free-living (a day of "
                        "wrist wear), rest (a sensor lying still: known noise, for `noise`)")
    m.add_argument("-o", "--output", required=True, help="recording to write (.csv, .parquet)")
    m.add_argument("--truth", help="write the truth here (JSON): the true calibration; for "
                                   "rest, the true noise")
    m.add_argument("--units", choices=["g", "m/s^2", "counts"], default="g",
                   help="raw units of the simulated sensor (default g; rest: g or m/s^2)")
    m.add_argument("--fs", type=float, help="sample rate, Hz (default 100)")
    m.add_argument("--hours", type=float,
                   help="free-living and rest only: length, hours (default 24 and 1)")
    m.add_argument("--poses", type=int, help="lab only: number of poses (default 24)")
    m.add_argument("--noise-mg", type=float,
                   help="white noise per sample, mg (default 4; rest: 100 ug/sqrt(Hz))")
    m.add_argument("--seed", type=int, default=None, help="random seed (default: fresh)")
    m.add_argument("--json", action="store_true", help="print what was written as JSON")
    m.set_defaults(func=_cmd_simulate)
    _optional_commands(sub)
    return p


def _optional_commands(sub: Any) -> None:
    """Commands whose modules register themselves (noise, export, report, batch)."""
    from . import _cli_batch, _cli_extra

    _cli_extra.register(sub)
    _cli_batch.register(sub)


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
    _check_paths({"the input": args.input}, {"-o": args.output, "--report": args.report})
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
    if args.output is not None:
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
    """Calibrate; a refusal still leaves a report saying why (--report) and prints a JSON
    object (--json) before the error line."""
    from ._errors import ConvergenceError, InsufficientDataError
    from .pipeline import calibrate

    try:
        return calibrate(
            data, model=args.model, solver=args.solver, units=args.units,
            gravity=_gravity(args), loss=args.loss, temperature=args.temperature, fs=args.fs,
            raw_units=args.raw_units, columns=columns, points=args.points, window=args.window,
            threshold=args.threshold, min_duration=args.min_duration, progress=update,
            method="ggir" if args.ggir else "accelcal",
        )
    except (InsufficientDataError, ConvergenceError) as exc:
        still = None
        if not args.points and (args.report or args.json):
            from .still import find_still

            still = find_still(data, window=args.window, threshold=args.threshold,
                               min_duration=args.min_duration)
        if args.report and not args.points:
            from .report import write_refusal_report

            write_refusal_report(args.report, as_flags(str(exc)), still, recording=data)
        if args.json:
            print(json.dumps(_refusal(args, exc, still), indent=2))
        raise


def _refusal(args: argparse.Namespace, exc: Exception, still: Any) -> dict[str, Any]:
    """The JSON of a refused calibration: the reason, and what the search found."""
    from ._errors import InsufficientDataError

    periods = getattr(exc, "periods", None)
    if periods is None and still is not None:
        periods = len(still)
    return {
        "status": "refused" if isinstance(exc, InsufficientDataError) else "not converged",
        "reason": as_flags(str(exc)),
        "exit_code": getattr(exc, "exit_code", 3),
        "input": args.input,
        "model": "ggir" if args.ggir else args.model,
        "periods": periods,
        "threshold": None if still is None else _plain(still.threshold),
        "raw_units": None if still is None else still.units,
    }


def _after_calibrate(args: argparse.Namespace, res: Any) -> None:
    """Hooks for options added by optional commands (e.g. --report)."""
    report = getattr(args, "report", None)
    if report:
        from .report import write_report

        write_report(report, res)


# a rate for reading a table without time in `apply`, which uses none: the output has no
# time column then, and nothing reads the stream's `fs`
_RATE_UNUSED = 1.0
_KNOWN_UNITS = ("g", "m/s^2", "counts")


def _cmd_apply(args: argparse.Namespace) -> int:
    from .io.files import check_input_file
    from .io.writers import TableWriter, output_format
    from .model import Calibration
    from .pipeline import iter_calibrated

    cal = Calibration.load(args.calibration)
    check_input_file(args.input)
    _check_paths({"the calibration": args.calibration, "the input": args.input},
                 {"-o": args.output})
    out = Path(args.output)
    output_format(out)
    stream = _apply_stream(args)
    update, close = _progress(stream.n_samples or stream.n_estimate, "apply")
    n, facts = 0, {}
    try:
        with TableWriter.open(out) as writer:
            for chunk in iter_calibrated(cal, _units_checked(args, cal, stream, facts)):
                if n == 0:
                    _refuse_implausible(args, cal, chunk)
                    facts["units"] = _calibrated_units(cal, chunk)
                    facts["time"] = chunk.time is not None
                writer.write(chunk)
                n += len(chunk)
                if update:
                    update(len(chunk))
            if n == 0:  # inside the with block: no empty output is left
                raise InputError(f"{args.input}: no samples to calibrate")
    finally:
        close()
    units = facts["units"] or "units unknown: the calibration does not record them"
    if args.json:
        print(json.dumps({"output": str(out), "samples": n, "units": facts["units"],
                          "raw_units": facts["raw_units"], "time": facts["time"]}, indent=2))
    else:
        print(f"calibrated {n} samples -> {out} ({units})")
    return 0


def _apply_stream(args: argparse.Namespace) -> Any:
    """The input as a stream; a table without time is read without --fs (`apply` needs no
    rate: time passes through when present, and is absent from the output otherwise)."""
    from .pipeline import to_stream

    columns = _columns(args.columns)
    try:
        return to_stream(args.input, fs=args.fs, units=args.raw_units, columns=columns)
    except InputError as exc:
        if args.fs is not None:
            raise
        first = exc
    try:  # only a rate could fail that a given rate fixes
        return to_stream(args.input, fs=_RATE_UNUSED, units=args.raw_units, columns=columns)
    except InputError:
        raise first from None


def _units_checked(args: argparse.Namespace, cal: Any, stream: Any,
                   facts: dict[str, Any]) -> Iterator[Any]:
    """The chunks of `stream`, after the first was checked to be in the calibration's raw
    units (the file's units when it tells, else as judged from the norms); the data's raw
    units go into `facts`."""
    from .still import guess_units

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
    raise InputError(
        f"{args.input}: the readings {looks} (median norm {med:.4g}) but the calibration "
        f"was fitted to {fitted}; {fix}, or give --raw-units {fitted} if the file holds "
        f"{fitted}")


def _refuse_implausible(args: argparse.Namespace, cal: Any, chunk: Any) -> None:
    """A calibration that does not record its raw units (fitted to unlabelled counts, or a
    bare matrix) is judged by its result: calibrated readings have a median norm near the
    calibration's gravity, in any recording where gravity dominates."""
    from .still import guess_units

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
    from .still import guess_units

    guess = guess_units(chunk.acc)
    return f"{guess}, judged from the norms" if guess != "unknown" else None


def _cmd_still(args: argparse.Namespace) -> int:
    from .pipeline import to_stream
    from .still import find_still

    _check_paths({"the input": args.input}, {"-o": args.output})
    if args.output is not None:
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
    if args.output is not None:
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


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


# simulate: the options each scenario takes with their defaults (None: the simulator's
# own), and the ranges of the numbers
_SIM_OPTIONS: dict[str, dict[str, float | None]] = {
    "lab": {"fs": 100.0, "poses": 24, "noise_mg": 4.0},
    "tumble": {"fs": 100.0, "noise_mg": 4.0},
    "free-living": {"fs": 100.0, "hours": 24.0, "noise_mg": 4.0},
    "rest": {"fs": 100.0, "hours": 1.0, "noise_mg": None},  # 100 ug/sqrt(Hz), 50 ug
}
_SIM_RANGES: dict[str, tuple[str, float, float, str]] = {
    "fs": ("--fs", 1.0, 10_000.0, "Hz"),
    "hours": ("--hours", 0.01, 168.0, "hours"),
    "poses": ("--poses", 1, 10_000, "poses"),
    "noise_mg": ("--noise-mg", 0.0, 1000.0, "mg"),
}
_SIM_MAX_SAMPLES = 32_000_000  # about a week at 50 Hz: some 5 GB while simulating


def _simulate_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The simulation's settings: options of other scenarios refused, defaults filled in,
    every number checked against its range."""
    takes = _SIM_OPTIONS[args.scenario]
    for dest, (flag, *_) in _SIM_RANGES.items():
        if getattr(args, dest) is not None and dest not in takes:
            which = [k for k, v in _SIM_OPTIONS.items() if dest in v]
            raise InputError(f"{flag} applies to the {' and '.join(which)} scenario"
                             f"{'s' if len(which) > 1 else ''} only, not {args.scenario}; "
                             "drop it")
    got = {k: default if getattr(args, k) is None else getattr(args, k)
           for k, default in takes.items()}
    for dest, value in got.items():
        flag, low, high, unit = _SIM_RANGES[dest]
        if value is not None and not low <= value <= high:
            raise InputError(f"{flag} must be within {low:g}..{high:g} {unit}, got {value:g}")
    if args.scenario == "rest" and args.units == "counts":
        raise InputError("the rest scenario simulates g or m/s^2; give --units g or m/s^2")
    _check_seed(args.seed)
    _check_sim_size(args.scenario, got)
    return got


def _check_sim_size(scenario: str, got: dict[str, Any]) -> None:
    """Refuse a simulation too large for memory (the most samples it can have)."""
    what = "--poses" if scenario == "lab" else "--hours" if "hours" in got else None
    seconds = {"--poses": 11.0 * got.get("poses", 0),  # the longest poses and moves
               "--hours": 3600.0 * got.get("hours", 0), None: 6 * 13.0}[what]
    n = seconds * got["fs"]
    if what and n > _SIM_MAX_SAMPLES:
        raise InputError(f"{what} {got[what[2:]]:g} at --fs {got['fs']:g} Hz makes up to "
                         f"{n:.3g} samples, more than {_SIM_MAX_SAMPLES:.3g} (about a week at "
                         "50 Hz); lower either")


def _check_seed(seed: int | None) -> None:
    if seed is not None and seed < 0:
        raise InputError(f"--seed must be a whole number >= 0, got {seed}")


def _simulated(args: argparse.Namespace, got: dict[str, Any]) -> tuple[Any, int, str]:
    """The recording, its number of still intervals and its truth as JSON text."""
    from . import simulate as sim

    rng = np.random.default_rng(args.seed)
    if args.scenario == "rest":
        return _simulated_rest(args, got, rng)
    sensor = sim.random_sensor(args.units, rng=rng, noise_mg=got["noise_mg"])
    if args.scenario == "lab":
        s = sim.lab_session(sensor, n_poses=got["poses"], fs=got["fs"], rng=rng)
    elif args.scenario == "tumble":
        s = sim.tumble(sensor, fs=got["fs"], rng=rng)
    else:
        s = sim.free_living(sensor, hours=got["hours"], fs=got["fs"], rng=rng)
    return s.recording, len(s.still), s.truth.to_json()


def _simulated_rest(args: argparse.Namespace, got: dict[str, Any],
                    rng: np.random.Generator) -> tuple[Any, int, str]:
    """A sensor lying at rest (+z up) with noise of known N and B; its truth is that noise
    (in the samples' units), and the samples carry times so that no --fs is needed."""
    from dataclasses import replace

    from .noise import simulate_rest

    noise = {} if got["noise_mg"] is None else {"white": got["noise_mg"] / 1000.0
                                                / math.sqrt(got["fs"])}
    rec = simulate_rest(got["hours"], got["fs"], units=args.units, rng=rng, **noise)
    rec = replace(rec, time=np.arange(len(rec)) / rec.fs)
    truth = {k: rec.metadata[k] for k in ("noise_density", "bias_instability", "random_walk",
                                          "up")}
    return rec, 1, json.dumps({"units": args.units, "fs": rec.fs, **truth}, indent=2) + "\n"


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .io.files import atomic_write_text
    from .io.writers import output_format, write_table

    _check_paths({}, {"-o": args.output, "--truth": args.truth})
    output_format(args.output)
    rec, still, truth = _simulated(args, _simulate_settings(args))
    # unit-suffixed names ("x (g)") keep the raw units through CSV
    write_table(args.output, rec, names=tuple(f"{a} ({args.units})" for a in "xyz"))
    if args.truth is not None:
        atomic_write_text(args.truth, truth)
    if args.json:
        print(json.dumps({"output": args.output, "samples": len(rec), "units": args.units,
                          "fs": rec.fs, "duration_s": rec.duration, "still_intervals": still,
                          "truth": args.truth}, indent=2))
    else:
        print(f"wrote {len(rec)} samples ({rec.duration:.0f} s, "
              f"{_plural(still, 'still interval')}) -> {args.output}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from .summary import demo_text

    _check_seed(args.seed)
    print(demo_text(args.units, args.seed))
    return 0
