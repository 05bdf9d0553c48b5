"""`accelcal noise`: the Allan deviation and noise readings of a still recording."""

from __future__ import annotations

import argparse
import math
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import AccelcalWarning, InputError, InsufficientDataError, Notice
from .._format import raw_name
from .._hints import message_of
from .._units import STANDARD_GRAVITY, convert
from ._flags import worded
from ._options import (
    gyro_file_flag,
    gyro_of,
    json_flag,
    opened,
    output_flag,
    print_json,
    read_flags,
    read_keywords,
    rostopic_flag,
    still_flags,
    warnings_seen,
)

__all__ = ["register"]

_NOISE_EPILOG = """\
The span analysed must be one still stretch: its still periods are found as `accelcal still`
finds them (--window, --threshold, --min-duration). It is refused (exit 3) when no still
period is found, when more than 10 % of its samples lie outside every still period, or when
two consecutive still periods differ in mean by more than 10 thresholds on an axis (the sensor
was turned); the message names the still periods and suggests --start/--stop. When more than
one window (--window, 1 s) of it is not still, a warning says how much and where.
--start/--stop: a time in seconds on the recording's clock, as `accelcal still` and `info`
print it (143.3, 143.3s; the nearest sample: since boot for a PX4 log, the time column's
seconds for a table, from 0 without one), a sample index with the suffix "samples"
(4500samples, from the first sample), or, for a recording whose times are dates, a
date-time as `accelcal still` and `info` print it (2019-05-06T11:41:03-05:00, or without
the offset as the clock shows it; there, plain seconds count from the first sample);
--stop is exclusive.
Units: g and m/s^2 are recognised from the norms (like `calibrate`); other data stay in raw
units: give --calibration (a fit of this sensor) for readings in g or m/s^2.
"""


def register(sub: Any) -> None:
    """Add `noise` to the `accelcal` sub-parsers `sub`."""
    n = sub.add_parser("noise", help="Allan deviation and noise readings of a still recording",
                       epilog=_NOISE_EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    n.add_argument("input")
    n.add_argument("--calibration", help="calibrate with this JSON first (output units)")
    n.add_argument("--units", choices=["g", "m/s^2"],
                   help="units of the readings (raw g data can be given in m/s^2 and back)")
    read_flags(n)
    n.add_argument("--start", help="first sample analysed: a time in seconds as `accelcal "
                                   "still` prints it (143.3), a sample index (4500samples) or "
                                   "a date-time; default the first")
    n.add_argument("--stop", help="end of the span analysed (exclusive), like --start; "
                                  "default the end of the recording")
    still_flags(n)
    json_flag(n, "the readings")
    output_flag(n, "--plot", help="write the Allan deviation plot (PNG, SVG or PDF)")
    output_flag(n, "--kalibr", help="write kalibr's imu.yaml: rostopic, update_rate and both "
                                   "sensors' noise (the input needs the gyroscope's rates)")
    rostopic_flag(n)
    n.add_argument("--no-gyro", action="store_true",
                   help="analyse the accelerometer only, when the input has a gyroscope too")
    gyro_file_flag(n)
    n.set_defaults(func=_cmd_noise)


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
    from ..io import read
    from ..io.files import check_paths
    from ..noise import characterise, check_still

    check_paths({"the input": args.input, "--calibration": args.calibration,
                 "--gyro": args.gyro}, {"--plot": args.plot, "--kalibr": args.kalibr})
    _plot_format(args.plot)
    if args.gyro is not None and args.no_gyro:
        raise InputError("--no-gyro analyses the accelerometer only; drop --gyro or --no-gyro")
    with warnings_seen() as seen:
        rec = opened(read, args.input, **read_keywords(args))
        span, times, (i, j) = _span(rec, args.start, args.stop)
        try:
            check_still(span, window=args.window, threshold=args.threshold,
                        min_duration=args.min_duration, times=times)
        except InsufficientDataError as exc:
            raise InsufficientDataError(f"{args.input}: " + message_of(exc)) from None
        acc, units, guessed = _noise_samples(args, span)
        factor, units = _noise_units(args, units)
        d = characterise(acc * factor, rec.fs, units=raw_name(units)).to_dict()
        d["span"] = {"start": i, "stop": j, "t_start": float(times[0]),
                     "t_stop": float(times[-1] + 1.0 / rec.fs)}
        d["units_guessed"] = guessed
        d["rostopic"] = _ros_topic(rec.metadata)
        rates = None if args.no_gyro else _gyro_span(args, rec, span, (i, j))
        if rates is not None:
            d["gyroscope"] = _gyro_noise(args, rates)
        if args.rostopic is not None and not args.kalibr:
            raise InputError("--rostopic names the topic in kalibr's imu.yaml: use it with "
                             "--kalibr FILE")
        kalibr = _kalibr_text(d, args.rostopic) if args.kalibr else None
        if args.plot:
            from ..report import write_allan_plot

            write_allan_plot(args.plot, d)
        if kalibr is not None:
            from ..io.files import atomic_write_text

            atomic_write_text(args.kalibr, kalibr)
        d["warnings"] = seen()
    if args.json:
        print_json(d)
    else:
        print(_format_noise(worded(d)))
    return 0


_RAD_TO_DEG = 180.0 / math.pi


def _gyro_noise(args: argparse.Namespace, span: Any) -> dict[str, Any]:
    """The gyroscope's noise over the same still span: rad/s when the rates are known
    (calibrated by --calibration's gyroscope section, or told by the file), with the
    readings gyroscope users quote (angle random walk deg/sqrt(h), bias instability deg/h,
    rate random walk deg/h/sqrt(h))."""
    from ..noise import characterise

    rates, units = _gyro_rates(args, span)
    d = characterise(rates, span.fs, units=units).to_dict()
    if units == "rad/s":
        for ax in d["axes"].values():
            n, b, k = ax["noise_density"], ax["bias_instability"], ax["random_walk"]
            ax["angle_random_walk_deg_per_sqrt_h"] = _mul(n, _RAD_TO_DEG * 60.0)
            ax["bias_instability_deg_per_h"] = _mul(b, _RAD_TO_DEG * 3600.0)
            ax["rate_random_walk_deg_per_h_per_sqrt_h"] = _mul(k, _RAD_TO_DEG * 3600.0 * 60.0)
    return d


def _gyro_span(args: argparse.Namespace, rec: Any, span: Any, ij: tuple[int, int]) -> Any:
    """The gyroscope over the span analysed: the input's own rates, or the --gyro file's
    samples over the span's time (the file's own samples at its own rate: interpolated
    onto other times, white noise reads lower, by about 5 % half a sample off); None
    without either."""
    gyro = gyro_of(args)
    if gyro is None:
        return span if span.gyro is not None else None
    from dataclasses import replace

    from ..gyro import align
    from ..imu import join_gyro

    if rec.gyro is not None:
        join_gyro(rec, gyro)  # refuses: the input has its own gyro columns
    t = np.asarray(span.time, float) if span.time is not None else \
        (ij[0] + np.arange(len(span))) / rec.fs
    tg = np.asarray(gyro.time, float) if gyro.time is not None else \
        np.arange(len(gyro)) / gyro.fs
    step = 1.0 / gyro.fs
    if tg[0] > t[0] + step or tg[-1] < t[-1] - step:
        raise InputError(f"{args.gyro}: the gyroscope ({tg[0]:.6g} to {tg[-1]:.6g} s) does "
                         f"not cover the span analysed ({t[0]:.6g} to {t[-1]:.6g} s): give "
                         "both times on one clock, or a span both cover")
    keep = (tg >= t[0]) & (tg < t[-1] + 1.0 / rec.fs)  # the span [first, last + 1/fs)
    g_time = tg[keep]
    if abs(gyro.fs / rec.fs - 1.0) > 0.01:
        warnings.warn(AccelcalWarning(Notice(
            f"{args.gyro}: the gyroscope runs at {gyro.fs:.4g} Hz, the accelerometer at "
            f"{rec.fs:.4g} Hz: each sensor's noise is read at its own rate, and kalibr's "
            "update_rate is the accelerometer's", kind="gyro-rate")), stacklevel=2)
    return replace(gyro, acc=align(g_time, t, np.asarray(span.acc, float)), time=g_time,
                   gyro=np.asarray(gyro.acc, float)[keep], temperature=None,
                   metadata={**dict(gyro.metadata or {}), "gyro_units": gyro.metadata.get(
                       "gyro_units", "unknown")})


def _mul(x: float | None, factor: float) -> float | None:
    return None if x is None else x * factor


def _gyro_rates(args: argparse.Namespace, span: Any) -> tuple[np.ndarray, str]:
    """The span's rates and their units: calibrated, as the file tells, or raw."""
    told = (span.metadata or {}).get("gyro_units", "unknown")
    if args.calibration:
        from ..imu_calibration import ImuCalibration

        imu = ImuCalibration.load(args.calibration, accelerometer=True)
        gcal = imu.gyroscope
        if gcal is not None:
            force = None
            if gcal.g_sensitivity is not None:  # full+g: the bias follows the force
                force = imu.accelerometer.apply(span.acc, span.temperature)
            rad = ImuCalibration(imu.accelerometer, gcal.to_units("rad/s"))
            return rad.rates(span.gyro, force), "rad/s"
    rates = np.asarray(span.gyro, dtype=float)
    if told == "deg/s":
        return rates / _RAD_TO_DEG, "rad/s"
    return rates, told if told == "rad/s" else raw_name(told)


def _plot_format(path: str | None) -> None:
    """Refuse a plot name the writer cannot serve before any work starts."""
    if path and Path(path).suffix.lower() not in (".png", ".svg", ".pdf"):
        raise InputError(f"{path}: --plot is written as .png, .svg or .pdf; give such a name")


def _noise_samples(args: argparse.Namespace, span: Any) -> tuple[np.ndarray, str, bool]:
    """The samples to analyse, their units and whether those were guessed from the norms."""
    from ..still import guess_units

    raw, guessed = span.units, False
    if raw == "unknown":
        raw = guess_units(span.acc)
        guessed = raw != "unknown"
    if not args.calibration:
        return span.acc, raw, guessed
    from ..model import Calibration

    cal = Calibration.load(args.calibration)
    known = ("g", "m/s^2", "counts")
    if cal.raw_units in known and raw in known and cal.raw_units != raw:
        raise InputError(
            f"{args.input}: holds {raw}{' (from the norms)' if guessed else ''} but "
            f"{args.calibration} was fitted to {cal.raw_units}; give the calibration of this "
            "sensor, or --raw-units if the file's units are wrong")
    return cal.apply(span.acc, span.temperature), cal.units, False


_POINT = re.compile(r"(?P<samples>\d+)\s*samples?|(?P<seconds>[-+]?(\d+\.?\d*|\.\d+)"
                    r"([eE][-+]?\d+)?)\s*s?")
_EPOCH = 1e8  # s: times above this are dates (seconds since 1970)
_PRINTED = 0.01  # s: times are printed to 2 decimals; a time that close to either end is in


def _time_base(rec: Any) -> tuple[np.ndarray, bool]:
    """Each sample's time on the base `accelcal still` and `info` print, and whether the
    recording's times are dates: its own seconds (since boot for a PX4 log, as a table's
    time column has them, from 0 without one); for dates, seconds from the first sample
    (the date-times themselves are given as such)."""
    n = len(rec)
    if rec.time is None:
        return np.arange(n) / rec.fs, False
    t = np.asarray(rec.time, dtype=float)
    if float(t[0]) >= _EPOCH:
        return t - t[0], True
    return t, False


def _span(rec: Any, start: str | None, stop: str | None
          ) -> tuple[Any, np.ndarray, tuple[int, int]]:
    """The samples [--start, --stop) of `rec`, their times (on the recording's base,
    `_time_base`) and their index range."""
    n = len(rec)
    if n == 0:
        raise InputError("the recording holds no samples")
    t, dated = _time_base(rec)
    first, end = float(t[0]), float(t[-1]) + 1.0 / rec.fs
    i = 0 if start is None else _index("--start", _from_date(start, rec), t, end, rec.fs, dated)
    j = n if stop is None else _index("--stop", _from_date(stop, rec), t, end, rec.fs, dated)
    if i >= n:
        raise InputError(f"--start {start} lies at the end of the recording ({n} samples, "
                         f"{_range(first, end, dated)}): give an earlier start")
    if j <= i:
        raise InputError(f"--stop {stop} must come after --start {start or first} (samples {j} "
                         f"and {i}): give a later --stop")
    return rec.slice(i, j), t[i:j], (i, j)


def _range(first: float, end: float, dated: bool) -> str:
    """The recording's times as the messages give them."""
    return f"{end:.2f} s" if dated or abs(first) < 0.005 else f"{first:.2f}-{end:.2f} s"


def _from_date(text: str, rec: Any) -> str:
    """`text`, or the seconds from the first sample of the date-time it names (on the
    recording's clock: `accelcal._clock.reading_of`)."""
    from .._clock import reading_of

    meta = rec.metadata or {}
    first = None if rec.time is None or not len(rec.time) else float(rec.time[0])
    zone = None if not meta.get("zone") else str(meta["zone"])
    reading = reading_of(text, local=bool(meta.get("time_is_local")), zone=zone, first=first)
    if reading is None:
        return text
    if first is None or first < _EPOCH:
        raise InputError(f"{text} is a date-time, but the recording's times are not dates: "
                         "give its time in seconds as `accelcal still` prints it, or a "
                         "sample index")
    if reading < first:
        raise InputError(f"{text} comes before the recording's first sample; give a later "
                         "date-time")
    return f"{reading - first:.6f}"


def _index(flag: str, text: str, t: np.ndarray, end: float, fs: float, dated: bool) -> int:
    """Sample index of a --start/--stop value (see _NOISE_EPILOG)."""
    m = _POINT.fullmatch(text.strip())
    span = _range(float(t[0]), end, dated)
    if m is None:
        raise InputError(f"{flag} takes a time in seconds as `accelcal still` prints it "
                         f"({'from the first sample, ' if dated else ''}45, 45.5s), a sample "
                         f"index (4500samples) or a date-time; got {text!r}")
    if m["samples"] is not None:
        k = int(m["samples"])
        if k > len(t):
            raise InputError(f"{flag} {text} lies beyond the end of the recording ({len(t)} "
                             f"samples, {span})")
        return k
    x = float(m["seconds"])
    if x > end + 0.5 / fs + _PRINTED:
        raise InputError(f"{flag} {text} lies beyond the end of the recording ({span}, "
                         f"{len(t)} samples)")
    if x < float(t[0]) - 0.5 / fs - _PRINTED:
        where = "from the first sample" if dated else "on the recording's clock, as " \
                                                      "`accelcal still` and `info` print them"
        raise InputError(f"{flag} {text} lies before the first sample: the recording runs "
                         f"{float(t[0]):.2f}-{end:.2f} s ({where}); give a time within it")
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
    if d.get("gyroscope"):
        lines += ["", _format_gyro_noise(d["gyroscope"])]
    return "\n".join(lines)


def _format_gyro_noise(g: dict[str, Any]) -> str:
    """The gyroscope's readings: in deg/sqrt(h) and deg/h for rates in rad/s, else raw."""
    if g["units"] != "rad/s":
        head = f"gyroscope ({g['units']}; give --calibration with a gyroscope section for rad/s)"
        rows = [f"{n:>4}  N {_v(a['noise_density'])}  bias instab. {_v(a['bias_instability'])}"
                f"  K {_v(a['random_walk'])}" for n, a in g["axes"].items()]
        return "\n".join([head, *rows])
    lines = [f"gyroscope ({g['n_samples']} samples, rad/s)",
             f"{'axis':>4}  {'N (rad/s/rtHz)':>14}  {'ARW (deg/rt-h)':>14}  "
             f"{'bias inst. (deg/h)':>18}  {'RRW (deg/h/rt-h)':>16}"]
    for name, a in g["axes"].items():
        lines.append(f"{name:>4}  {_v(a['noise_density']):>14}  "
                     f"{_v(a['angle_random_walk_deg_per_sqrt_h']):>14}  "
                     f"{_v(a['bias_instability_deg_per_h']):>18}  "
                     f"{_v(a['rate_random_walk_deg_per_h_per_sqrt_h']):>16}")
    return "\n".join(lines)


def _v(x: Any) -> str:
    return "-" if x is None else f"{x:.4g}"


def _ros_topic(meta: Any) -> str | None:
    """The ROS topic the samples came from (a bag's Imu topic), else None."""
    meta = meta or {}
    if meta.get("msgtype") == "sensor_msgs/msg/Imu" and isinstance(meta.get("topic"), str):
        return str(meta["topic"])
    return None


def _kalibr_text(d: dict[str, Any], rostopic: str | None) -> str:
    """kalibr's imu.yaml (`accelcal.export.kalibr_noise_yaml`): its six keys, or a refusal
    naming the one that cannot be written (kalibr loads no file without all six)."""
    from ..export import kalibr_noise_yaml

    if convert(d["units"], "m/s^2") is None:
        raise InputError(f"--kalibr needs readings in g or m/s^2, these are in {d['units']}: "
                         "give --calibration (a fit of this sensor) or --raw-units")
    try:
        res = kalibr_noise_yaml(d, rostopic=rostopic)
    except InsufficientDataError as exc:
        raise InsufficientDataError("--kalibr: " + message_of(exc)) from None
    for w in res.warnings:
        warnings.warn(AccelcalWarning(Notice("--kalibr: " + w, kind=w.kind, fix=w.fix)),
                      stacklevel=2)
    return res.text
