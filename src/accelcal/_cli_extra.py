"""The commands built on the optional parts: noise, export, report."""

from __future__ import annotations

import argparse
import contextlib
import json
import re
import sys
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ._cli_flags import as_flags
from ._cli_options import _columns, _fit_options, _gravity, _read_options, _still_options
from ._errors import AccelcalWarning, ConvergenceError, InputError, InsufficientDataError
from ._format import raw_name
from ._units import STANDARD_GRAVITY, convert

__all__ = ["register"]

_KALIBR_DOC = """\
# accelerometer noise from `accelcal noise` (IEEE Std 952 readings of the Allan deviation):
#   accelerometer_noise_density: white noise N, m/s^2/sqrt(Hz) (the -1/2 line at tau = 1 s);
#     the per-sample sigma at rate fs is N * sqrt(fs)
#   accelerometer_random_walk:   bias random walk K, m/s^3/sqrt(Hz) (the +1/2 line at 3 s)
# worst axis of x, y, z; kalibr takes one value for all three
"""


_NOISE_EPILOG = """\
The span analysed must be one still stretch: its still periods are found as `accelcal still`
finds them (--window, --threshold, --min-duration). It is refused (exit 3) when no still
period is found, when more than 10 % of its samples lie outside every still period, or when
two consecutive still periods differ in mean by more than 10 thresholds on an axis (the sensor
was turned); the message names the still periods and suggests --start/--stop. When more than
one window (--window, 1 s) of it is not still, a warning says how much and where.
--start/--stop: seconds from the first sample (45, 45.5, 45.5s; the nearest sample), or a
sample index with the suffix "samples" (4500samples); --stop is exclusive.
Units: g and m/s^2 are recognised from the norms (like `calibrate`); other data stay in raw
units: give --calibration (a fit of this sensor) for readings in g or m/s^2.
"""


def register(sub: Any) -> None:
    """Add the optional commands to the `accelcal` sub-parser `sub`."""
    n = sub.add_parser("noise", help="Allan deviation and noise readings of a still recording",
                       epilog=_NOISE_EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    n.add_argument("input")
    n.add_argument("--calibration", help="calibrate with this JSON first (output units)")
    n.add_argument("--units", choices=["g", "m/s^2"],
                   help="units of the readings (raw g data can be given in m/s^2 and back)")
    _read_options(n)
    n.add_argument("--start", help="first sample analysed: seconds from the first sample "
                                   "(45.5) or a sample index (4500samples); default the first")
    n.add_argument("--stop", help="end of the span analysed (exclusive), like --start; "
                                  "default the end of the recording")
    _still_options(n)
    n.add_argument("--json", action="store_true", help="print the readings as JSON")
    n.add_argument("--plot", help="write the Allan deviation plot (PNG, SVG or PDF)")
    n.add_argument("--kalibr", help="write a kalibr imu.yaml accelerometer block")
    n.set_defaults(func=_cmd_noise)

    e = sub.add_parser("export", help="write a calibration in another tool's format")
    e.add_argument("calibration", help="calibration JSON")
    from .export import FORMATS

    e.add_argument("--format", required=True, choices=FORMATS)
    e.add_argument("-o", "--output", help="file to write (default: print)")
    e.add_argument("--noise", help="noise JSON from `accelcal noise --json` (for kalibr)")
    e.add_argument("--json", action="store_true",
                   help="print what was written as JSON (output, format, warnings)")
    e.set_defaults(func=_cmd_export)

    r = sub.add_parser("report", help="calibrate a recording and write an HTML report")
    r.add_argument("input")
    r.add_argument("-o", "--output", required=True, help="report file (.html)")
    r.add_argument("--calibration-out", help="also write the calibration JSON here")
    _fit_options(r)
    _read_options(r)
    _still_options(r)
    r.add_argument("--noise", action="store_true",
                   help="also analyse noise on the longest still period")
    r.add_argument("--json", action="store_true",
                   help="print what was written as JSON (output, format, status, warnings)")
    r.set_defaults(func=_cmd_report)


@contextlib.contextmanager
def _warnings_seen() -> Iterator[Callable[[], list[str]]]:
    """Record accelcal's warnings (yielding a function that lists their texts so far) and
    pass them on at the end, so that `cli.run` still prints them."""
    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", AccelcalWarning)
            yield lambda: list(dict.fromkeys(
                str(w.message) for w in caught if issubclass(w.category, AccelcalWarning)))
    finally:
        for w in caught:
            warnings.warn(w.message, stacklevel=2)


def _noise_units(args: argparse.Namespace, rec_units: str) -> tuple[float, str]:
    """Factor from the data's units to the requested ones."""
    table = {("g", "m/s^2"): STANDARD_GRAVITY, ("m/s^2", "g"): 1 / STANDARD_GRAVITY}
    if args.units is None or args.units == rec_units:
        return 1.0, rec_units
    if (rec_units, args.units) not in table:
        raise InputError(f"cannot convert {raw_name(rec_units)} to {args.units}: give "
                         "--calibration (a fit of this sensor) to calibrate them first")
    return table[(rec_units, args.units)], args.units


def _cmd_noise(args: argparse.Namespace) -> int:
    from .io import read
    from .io.files import check_paths
    from .noise import characterise, check_still

    check_paths({"the input": args.input, "--calibration": args.calibration},
                {"--plot": args.plot, "--kalibr": args.kalibr})
    _plot_format(args.plot)
    with _warnings_seen() as seen:
        rec = read(args.input, columns=_columns(args.columns), fs=args.fs,
                   units=args.raw_units)
        span, times, (i, j) = _span(rec, args.start, args.stop)
        try:
            check_still(span, window=args.window, threshold=args.threshold,
                        min_duration=args.min_duration, times=times)
        except InsufficientDataError as exc:
            raise InsufficientDataError(f"{args.input}: {exc}") from None
        acc, units, guessed = _noise_samples(args, span)
        factor, units = _noise_units(args, units)
        d = characterise(acc * factor, rec.fs, units=raw_name(units)).to_dict()
        d["span"] = {"start": i, "stop": j, "t_start": float(times[0]),
                     "t_stop": float(times[-1] + 1.0 / rec.fs)}
        d["units_guessed"] = guessed
        kalibr = _kalibr_text(d) if args.kalibr else None
        if args.plot:
            from .report import write_allan_plot

            write_allan_plot(args.plot, d)
        if kalibr is not None:
            from .io.files import atomic_write_text

            atomic_write_text(args.kalibr, kalibr)
        d["warnings"] = seen()
    print(json.dumps(d, indent=2) if args.json else _format_noise(d))
    return 0


def _plot_format(path: str | None) -> None:
    """Refuse a plot name the writer cannot serve before any work starts."""
    if path and Path(path).suffix.lower() not in (".png", ".svg", ".pdf"):
        raise InputError(f"{path}: --plot is written as .png, .svg or .pdf; give such a name")


def _noise_samples(args: argparse.Namespace, span: Any) -> tuple[np.ndarray, str, bool]:
    """The samples to analyse, their units and whether those were guessed from the norms."""
    from .still import guess_units

    raw, guessed = span.units, False
    if raw == "unknown":
        raw = guess_units(span.acc)
        guessed = raw != "unknown"
    if not args.calibration:
        return span.acc, raw, guessed
    from .model import Calibration

    cal = Calibration.load(args.calibration)
    known = ("g", "m/s^2", "counts")
    if cal.raw_units in known and raw in known and cal.raw_units != raw:
        raise InputError(
            f"{args.input}: holds {raw}{' (from the norms)' if guessed else ''} but "
            f"{args.calibration} was fitted to {cal.raw_units}; give the calibration of this "
            "sensor, or --raw-units if the file's units are wrong")
    return cal.apply(span.acc, span.temperature), cal.units, False


_POINT = re.compile(r"(?P<samples>\d+)\s*samples?|(?P<seconds>(\d+\.?\d*|\.\d+)"
                    r"([eE][-+]?\d+)?)\s*s?")


def _span(rec: Any, start: str | None, stop: str | None
          ) -> tuple[Any, np.ndarray, tuple[int, int]]:
    """The samples [--start, --stop) of `rec`, their times (s from the first sample) and
    their index range."""
    n = len(rec)
    if n == 0:
        raise InputError("the recording holds no samples")
    t = np.arange(n) / rec.fs if rec.time is None else np.asarray(rec.time, float) - rec.time[0]
    end = float(t[-1]) + 1.0 / rec.fs
    i = 0 if start is None else _index("--start", start, t, end, rec.fs)
    j = n if stop is None else _index("--stop", stop, t, end, rec.fs)
    if i >= n:
        raise InputError(f"--start {start} lies at the end of the recording ({n} samples, "
                         f"{end:.2f} s): give an earlier start")
    if j <= i:
        raise InputError(f"--stop {stop} must come after --start {start or 0} (samples {j} "
                         f"and {i}): give a later --stop")
    return rec.slice(i, j), t[i:j], (i, j)


def _index(flag: str, text: str, t: np.ndarray, end: float, fs: float) -> int:
    """Sample index of a --start/--stop value (see _NOISE_EPILOG)."""
    m = _POINT.fullmatch(text.strip())
    if m is None:
        hint = " (0 is the first sample)" if text.strip().startswith("-") else ""
        raise InputError(f"{flag} takes seconds from the first sample (45, 45.5s) or a sample "
                         f"index (4500samples){hint}; got {text!r}")
    if m["samples"] is not None:
        k = int(m["samples"])
        if k > len(t):
            raise InputError(f"{flag} {text} lies beyond the end of the recording ({len(t)} "
                             f"samples, {end:.2f} s)")
        return k
    x = float(m["seconds"])
    if x > end + 0.5 / fs:
        raise InputError(f"{flag} {text} lies beyond the end of the recording ({end:.2f} s, "
                         f"{len(t)} samples)")
    return int(np.searchsorted(t, x - 0.5 / fs, side="left"))


def _format_noise(d: dict[str, Any]) -> str:
    u = d["units"]
    note = (", guessed from the norms; --raw-units to override" if d.get("units_guessed") else
            "; give --calibration for g or m/s^2" if u not in ("g", "m/s^2") else "")
    sp = d.get("span", {})
    where = f" ({sp['t_start']:.2f}-{sp['t_stop']:.2f} s)" if sp else ""
    lines = [f"noise of {d.get('n_samples', '?')} samples{where} at {d['fs']:g} Hz ({u}{note})",
             f"{'axis':>4}  {'N (/sqrt(Hz))':>14}  {'sigma/sample':>12}  "
             f"{'bias instab.':>12}  {'at tau (s)':>10}  {'K (/sqrt(s))':>12}"]
    for name, ax in d["axes"].items():
        lines.append(f"{name:>4}  {_v(ax['noise_density']):>14}  {_v(ax['white_sigma']):>12}  "
                     f"{_v(ax['bias_instability']):>12}  {_v(ax['bias_instability_tau']):>10}  "
                     f"{_v(ax['random_walk']):>12}")
    for name, ax in d["axes"].items():
        for key, r in ax.get("readings", {}).items():
            if r.get("value") is None and r.get("reason"):
                lines.append(f"{name} {key}: not determined - {r['reason']}")
    return "\n".join(lines)


def _v(x: Any) -> str:
    return "-" if x is None else f"{x:.4g}"


def _worst(d: dict[str, Any], key: str) -> tuple[float | None, list[str]]:
    """The largest reading `key` over the axes, and the axes where it is not determined."""
    axes = d.get("axes") or {}
    vals = [ax[key] for ax in axes.values() if ax.get(key) is not None]
    missing = [name for name, ax in axes.items() if ax.get(key) is None]
    return (max(vals) if vals else None), missing


_KALIBR_FIELDS = (("noise_density", "accelerometer_noise_density", "m/s^2/sqrt(Hz)"),
                  ("random_walk", "accelerometer_random_walk", "m/s^3/sqrt(Hz)"))


def _kalibr_text(d: dict[str, Any]) -> str:
    """The imu.yaml accelerometer block; a reading no axis determines is left out with a
    warning (kalibr reads neither null nor a guess)."""
    si = convert(d["units"], "m/s^2")
    if si is None:
        raise InputError(f"--kalibr needs readings in g or m/s^2, these are in {d['units']}: "
                         "give --calibration (a fit of this sensor) or --raw-units")
    lines = []
    for key, name, unit in _KALIBR_FIELDS:
        value, missing = _worst(d, key)
        if value is None:
            why = _reason(d, key)
            warnings.warn(f"--kalibr: {name} left out: not determined on any axis ({why}); "
                          "kalibr needs it: add it by hand", AccelcalWarning, stacklevel=2)
            continue
        if missing:
            warnings.warn(f"--kalibr: {name} is the largest of the other axes: not determined "
                          f"on {', '.join(missing)}", AccelcalWarning, stacklevel=2)
        lines.append(f"{name}: {value * si!r}  # {unit}, worst axis\n")
    if not lines:
        raise InsufficientDataError("--kalibr: neither the noise density nor the random walk "
                                    "could be read off the Allan deviation: nothing to write; "
                                    "record a longer still stretch")
    return _KALIBR_DOC + "".join(lines)


def _cmd_export(args: argparse.Namespace) -> int:
    from .export import export, still_means
    from .io.files import atomic_write_text, check_paths, read_text
    from .model import Calibration, calibration_document

    check_paths({"the calibration": args.calibration, "--noise": args.noise},
                {"-o": args.output})
    text = read_text(args.calibration)  # its errors name the file already
    try:
        doc = calibration_document(text)
        cal = Calibration.from_dict(doc)
        means = still_means(doc)
    except InputError as exc:
        raise InputError(f"{args.calibration}: {exc}") from None
    noise = _noise_arg(args.noise) if args.noise else None
    res = export(cal, args.format, noise=noise, still_means=means)
    for w in res.warnings:
        print(f"accelcal: warning: {as_flags(w)}", file=sys.stderr)
    if args.output:
        atomic_write_text(args.output, res.text)
        if not args.json:
            print(f"wrote {args.format} export -> {args.output}", file=sys.stderr)
    elif not args.json:
        sys.stdout.write(res.text if res.text.endswith("\n") else res.text + "\n")
    if args.json:
        out = {"output": args.output, "format": res.format, "lossy": res.lossy,
               "loss_mg": res.loss_mg, "warnings": list(res.warnings)}
        if not args.output:
            out["text"] = res.text
        print(json.dumps(out, indent=2))
    return 0


def _noise_arg(path: str) -> dict[str, Any]:
    """The kalibr fields of a noise file: the worst axis of each reading, None (with the
    reason) where no axis determined it."""
    from .io.files import read_text

    try:
        d = json.loads(read_text(path))
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(d, dict) or not isinstance(d.get("axes"), dict) or not d["axes"]:
        raise InputError(f"{path}: not a noise file; make one with `accelcal noise --json`")
    units = d.get("units")
    if units not in ("g", "m/s^2"):
        raise InputError(f"{path}: the noise readings are in {raw_name(str(units))}; kalibr needs "
                         "g or m/s^2: run `accelcal noise --calibration CAL.json --json` on the "
                         "still recording")
    out: dict[str, Any] = {"units": units, "reasons": {}}
    for key in ("noise_density", "random_walk"):
        try:
            out[key], _ = _worst(d, key)
        except (TypeError, AttributeError):
            raise InputError(f"{path}: `{key}` of an axis is not a number; make the file with "
                             "`accelcal noise --json`") from None
        if out[key] is None:
            out["reasons"][key] = _reason(d, key)
    return out


def _reason(d: dict[str, Any], key: str) -> str:
    """Why reading `key` is not determined, from the first axis that says."""
    for ax in d["axes"].values():
        why = ((ax.get("readings") or {}).get(key) or {}).get("reason")
        if isinstance(why, str) and why:
            return why
    return "not determined on any axis"


def _cmd_report(args: argparse.Namespace) -> int:
    from .io.files import check_paths

    check_paths({"the input": args.input},
                {"-o": args.output, "--calibration-out": args.calibration_out})
    with _warnings_seen() as seen:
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
    from .io import read
    from .pipeline import calibrate, sha256_of
    from .report import write_refusal_report, write_report
    from .still import find_still

    rec = read(args.input, columns=_columns(args.columns), fs=args.fs, units=args.raw_units)
    try:
        res = calibrate(rec, model=args.model, solver=args.solver, units=args.units,
                        gravity=_gravity(args), loss=args.loss, temperature=args.temperature,
                        raw_units=args.raw_units, window=args.window,
                        threshold=args.threshold, min_duration=args.min_duration)
    except (InsufficientDataError, ConvergenceError) as exc:
        still = find_still(rec, window=args.window, threshold=args.threshold,
                           min_duration=args.min_duration)
        write_refusal_report(args.output, as_flags(str(exc)), still, recording=rec)
        raise
    res.provenance["input"] = args.input
    res.provenance["sha256"] = sha256_of(Path(args.input))
    noise = _longest_still_noise(rec, res) if args.noise else None
    write_report(args.output, res, recording=rec, noise=noise)
    if args.calibration_out:
        from .io.files import atomic_write_text

        atomic_write_text(args.calibration_out, json.dumps(res.to_dict(), indent=2) + "\n")
    return res, rec


def _longest_still_noise(rec: Any, res: Any) -> Any:
    from .noise import characterise

    p = res.still
    k = int(np.argmax(p.n))
    acc = res.calibration.apply(rec.acc[p.start[k]: p.stop[k]],
                                None if rec.temperature is None else
                                rec.temperature[p.start[k]: p.stop[k]])
    return characterise(acc, rec.fs, units=res.calibration.units)
