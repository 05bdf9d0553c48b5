"""`accelcal live`: calibrate while the samples arrive, and say which pose to take next.

Sources: ``-`` (lines on stdin), ``serial:///dev/ttyUSB0?baud=115200`` (pyserial) or
``udp://HOST:PORT`` (datagrams of lines). A line is one sample: ``x,y,z`` or ``t,x,y,z``
(commas, tabs, semicolons or spaces), or any columns named by a first header line, found by
name as `calibrate` finds them in a CSV file (``--columns`` names them otherwise).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, urlparse

import numpy as np

from .._errors import InputError
from ._flags import worded
from ._options import (
    check_paths,
    fit_flags,
    fit_keywords,
    json_flag,
    output_flag,
    print_json,
    still_flags,
    still_keywords,
)

__all__ = ["lines_of", "register", "source_of"]

_WHITESPACE = re.compile(r"\s+")
_CHUNK_LINES = 50  # samples parsed together
_SPHERE_ROWS, _SPHERE_COLS = 5, 24
_UDP_IDLE_SECONDS = 10.0  # a UDP source silent this long has ended
_UDP_BUFFER = 1 << 22  # bytes the kernel keeps while a fit runs


def register(sub: Any) -> None:
    """Add `live` to the `accelcal` sub-parsers `sub`."""
    v = sub.add_parser(
        "live", help="calibrate while samples arrive; say which pose to take next",
        description="Read samples as they arrive, find still periods as they end, refit, "
                    "and show the uncertainties against the target and the next pose. When "
                    "the target is met, write the calibration (-o) and stop. It calibrates "
                    "the accelerometer, and the magnetometer when the header names mx, my, "
                    "mz columns (gyro columns are read past; calibrate the recorded session "
                    "for the gyroscope).")
    v.add_argument("source", help="- (stdin), serial:///dev/ttyUSB0?baud=115200, or "
                                  "udp://HOST:PORT")
    output_flag(v, "-o", "--output", help="calibration JSON to write when done")
    v.add_argument("--fs", type=float, help="sample rate, Hz (required without a time column)")
    v.add_argument("--raw-units", choices=["g", "m/s^2", "counts"], default="unknown",
                   help="units of the samples (default: judged from the norms by the fit)")
    v.add_argument("--columns", help="x,y,z (optionally ,time) column names of the header")
    v.add_argument("--target", default="0.5mg,200ppm,0.02deg",
                   help="1-sigma goals: offsets mg, gains ppm, angles deg")
    output_flag(v, "--report", help="also write the HTML report when done")
    v.add_argument("--save-on-interrupt", action="store_true",
                   help="on Ctrl-C, write what has been fitted so far (-o)")
    v.add_argument("--until-end", action="store_true",
                   help="read the whole stream even after the target is met")
    v.add_argument("--quiet", action="store_true", help="print only the final result")
    from .._units import MAG_RAW_UNITS, MAG_TARGET_SECTIONS  # not accelcal.mag: light

    g = v.add_argument_group("magnetometer (when the header names mx, my, mz columns: its "
                             "coverage is shown as it grows, and is part of the target)")
    g.add_argument("--mag-target", type=int, default=MAG_TARGET_SECTIONS, metavar="N",
                   help="equal-area sections of the sphere (of 100) the field should be seen "
                        f"in, every axis direction among them (default {MAG_TARGET_SECTIONS})")
    g.add_argument("--field", help="the local field strength with its units (48uT)")
    g.add_argument("--mag-raw-units", choices=[u for u in MAG_RAW_UNITS if u != "unknown"],
                   default="unknown", help="what the magnetometer reports")
    json_flag(v, "the final result")
    fit_flags(v)
    still_flags(v)
    v.set_defaults(func=_cmd_live)


# ---------------------------------------------------------------------------------------
_SOURCES = "- (stdin), serial:///dev/ttyUSB0?baud=115200 or udp://HOST:PORT (IPv6: udp://[::1]:5005)"
_DEFAULT_BAUD = 115200


@dataclass(frozen=True)
class _Source:
    """A live source as given: ``stdin``, a ``serial`` port (`path`, `baud`) or a ``udp``
    port (`host`, `port`)."""

    kind: str
    path: str = ""
    baud: int = _DEFAULT_BAUD
    host: str = ""
    port: int = 0


def source_of(text: str) -> _Source:
    """The live source `text` names, checked before anything is opened.

    >>> source_of("serial:///dev/ttyUSB0?baud=9600")
    _Source(kind='serial', path='/dev/ttyUSB0', baud=9600, host='', port=0)
    >>> source_of("udp://[::1]:5005").host
    '::1'
    """
    if text == "-":
        return _Source("stdin")
    try:
        url = urlparse(text)
        port = url.port if url.scheme == "udp" else None
    except ValueError as exc:  # an unclosed [ of an IPv6 host, a port out of range
        raise InputError(f"{text}: not a valid source ({exc}); give {_SOURCES}") from None
    if url.scheme == "serial":
        return _Source("serial", path=_serial_path(text, url), baud=_baud(text, url.query))
    if url.scheme == "udp":
        if port is None or port == 0:
            raise InputError(f"{text}: give the port to listen on, e.g. udp://0.0.0.0:5005")
        return _Source("udp", host=url.hostname or "0.0.0.0", port=port)
    raise InputError(f"{text}: not a live source; give {_SOURCES}")


def _serial_path(text: str, url: Any) -> str:
    if not url.path or url.netloc:  # serial://dev/x: the first name read as a host
        raise InputError(f"{text}: give the port's path after serial://, e.g. "
                         "serial:///dev/ttyUSB0?baud=115200 (three slashes)")
    return url.path


def _baud(text: str, query: str) -> int:
    """The ``baud=`` of a serial source: a positive whole number (default 115200)."""
    try:
        fields = parse_qs(query, keep_blank_values=True, strict_parsing=bool(query))
    except ValueError:
        fields = {"": [query]}
    if set(fields) - {"baud"}:
        raise InputError(f"{text}: a serial source takes only baud=N after the ?, got "
                         f"{query!r}; e.g. serial:///dev/ttyUSB0?baud=115200")
    values = fields.get("baud", [str(_DEFAULT_BAUD)])
    value = values[-1].strip()
    if len(values) > 1 or not value.isdigit() or int(value) == 0 or not value.isascii():
        raise InputError(f"{text}: baud must be one positive whole number of bits per "
                         f"second, got {','.join(values)!r}; e.g. "
                         "serial:///dev/ttyUSB0?baud=115200")
    return int(value)


def lines_of(source: str) -> Iterator[str]:
    """The text lines of a live source (see the module docstring)."""
    return _lines(source_of(source))


def _lines(src: _Source) -> Iterator[str]:
    if src.kind == "stdin":
        yield from sys.stdin
    elif src.kind == "serial":
        yield from _serial_lines(src)
    else:
        yield from _udp_lines(src)


def _serial_lines(src: _Source) -> Iterator[str]:
    try:
        import serial
    except ImportError:
        raise InputError("reading a serial port needs pyserial: pip install pyserial") from None
    try:
        port = serial.Serial(src.path, baudrate=src.baud, timeout=5)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise InputError(f"{src.path}: cannot open the serial port at {src.baud} baud "
                         f"({exc})") from None
    with port:
        while True:
            raw = port.readline()
            if not raw:
                return
            yield raw.decode("ascii", errors="replace")


def _udp_lines(src: _Source) -> Iterator[str]:
    """Lines of the datagrams sent to the port; a port silent for 10 s has ended."""
    import socket

    where = f"udp://{f'[{src.host}]' if ':' in src.host else src.host}:{src.port}"
    family = socket.AF_INET6 if ":" in src.host else socket.AF_INET
    with socket.socket(family, socket.SOCK_DGRAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _UDP_BUFFER)
        try:
            s.bind((src.host, src.port))
        except OSError as exc:  # gaierror (an unknown host) included
            raise InputError(f"{where}: cannot listen there ({exc})") from None
        s.settimeout(_UDP_IDLE_SECONDS)
        while True:
            try:
                data, _ = s.recvfrom(65536)
            except TimeoutError:
                return
            yield from data.decode("ascii", errors="replace").splitlines()


class _Layout:
    """Which fields of a line are time and x, y, z; from a header or the field count."""

    def __init__(self, columns: str | None) -> None:
        self.names = None if columns is None else [c.strip() for c in columns.split(",")]
        self.index: tuple[int | None, list[int]] | None = None
        self.mag: list[int] | None = None  # the magnetometer's columns, from the header
        self.time_divisor = 1.0  # "time_ms" -> 1000: seconds are what the session takes

    def header(self, fields: list[str]) -> bool:
        """Take a header line (True) or not (False: the line is a sample)."""
        from ..io.inputs import is_number  # here: io brings pyarrow, --help stays light

        if all(is_number(f) for f in fields):
            return False
        self.index = _roles(fields, self.names)
        self.mag = _mag_roles(fields)
        if self.index[0] is not None:
            from ..io.inputs import time_hint

            self.time_divisor = time_hint(fields[self.index[0]]) or 1.0
        return True

    def fields(self, fields: list[str]) -> tuple[int | None, list[int]]:
        if self.index is None:
            n = len(fields)
            if n not in (3, 4):
                raise InputError(f"a line of {n} fields: give a header line naming x,y,z "
                                 "(and time), or send x,y,z or t,x,y,z")
            self.index = (0, [1, 2, 3]) if n == 4 else (None, [0, 1, 2])
        return self.index


def _roles(fields: list[str], names: list[str] | None) -> tuple[int | None, list[int]]:
    """Indices of time and x, y, z in a header: the given names, else found by name."""
    if names is not None:
        missing = [n for n in names if n not in fields]
        if missing:
            raise InputError(f"--columns names {', '.join(missing)}, not in the header "
                             f"{','.join(fields)}")
        idx = [fields.index(n) for n in names]
        return (idx[3] if len(idx) > 3 else None), idx[:3]
    from ..io.inputs import column_role

    roles: dict[str, int] = {}
    for i, name in enumerate(fields):
        role = column_role(name)
        if role is not None:
            roles.setdefault(role, i)
    if not all(a in roles for a in "xyz"):
        raise InputError(f"the header {','.join(fields)} names no x, y and z columns; "
                         "give --columns x,y,z[,time]")
    return roles.get("time"), [roles[a] for a in "xyz"]


def _mag_roles(fields: list[str]) -> list[int] | None:
    """Indices of a header's magnetometer columns (mx, my, mz, found by name), or None."""
    from ..io.inputs import column_role

    roles: dict[str, int] = {}
    for i, name in enumerate(fields):
        role = column_role(name)
        if role in ("mx", "my", "mz"):
            roles.setdefault(role, i)
    return [roles[a] for a in ("mx", "my", "mz")] if len(roles) == 3 else None


def _fields(text: str) -> list[str]:
    """The fields of a line: split at commas, else tabs, else semicolons, else spaces."""
    for sep in (",", "\t", ";"):
        if sep in text:
            return [f.strip() for f in text.split(sep)]
    return _WHITESPACE.split(text)


def _samples(lines: Iterator[str], layout: _Layout
             ) -> Iterator[tuple[np.ndarray, Any, np.ndarray | None]]:
    """Blocks of (n, 3) samples, their times (or None) and the magnetometer's (n, 3)
    samples (or None) parsed from the lines."""
    rows: list[list[str]] = []
    first = True
    for line in lines:
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        fields = _fields(text)
        if first:
            first = False
            if layout.header(fields):
                continue
        rows.append(fields)
        if len(rows) >= _CHUNK_LINES:
            yield _parse(rows, layout)
            rows = []
    if rows:
        yield _parse(rows, layout)


def _parse(rows: list[list[str]], layout: _Layout) -> tuple[np.ndarray, Any, Any]:
    t_col, xyz = layout.fields(rows[0])
    used = xyz + (layout.mag or [])
    try:
        acc = np.array([[float(r[i]) for i in xyz] for r in rows])
        t = None if t_col is None else (
            np.array([float(r[t_col]) for r in rows]) / layout.time_divisor)
        mag = None if layout.mag is None else np.array([[float(r[i]) for i in layout.mag]
                                                        for r in rows])
    except (ValueError, IndexError):
        from ..io.inputs import is_number

        bad = next(r for r in rows if len(r) <= max(used) or not all(map(is_number, r)))
        raise InputError(f"a sample line is not numbers in the layout of the first: "
                         f"{','.join(bad)!r}") from None
    return acc, t, mag


# ---------------------------------------------------------------------------------------
def _cmd_live(args: argparse.Namespace) -> int:
    from ..live import LiveSession
    from ..options import FitOptions, StillOptions
    from .plan import target_of

    src = source_of(args.source)
    check_paths({"the serial port": src.path or None, "the standard input": _stdin_file()},
                {"-o": args.output, "--report": args.report})
    if args.save_on_interrupt and not args.output:
        raise InputError("--save-on-interrupt writes the calibration to -o: give -o FILE")
    target = target_of(args.target)
    fit_kw = fit_keywords(args)
    session = None
    layout = _Layout(args.columns)
    pending: list[tuple[np.ndarray, Any, Any]] = []
    if not 1 <= args.mag_target <= 100:
        raise InputError(f"--mag-target must be from 1 to 100 sections, got {args.mag_target}")
    if args.field is not None:
        from ..mag import parse_field

        parse_field(args.field)  # a bad field strength is refused before any sample
    try:
        for acc, t, mag in _samples(_lines(src), layout):
            if session is None:
                pending.append((acc, t, mag))
                fs = _rate(args.fs, [(a, tt) for a, tt, _ in pending])
                if fs is None:
                    continue
                session = LiveSession(fs, args.raw_units, target=target,
                                      fit_options=FitOptions(**fit_kw),
                                      still_options=StillOptions(**still_keywords(args)),
                                      mag_target=args.mag_target, mag_field=args.field,
                                      mag_units=args.mag_raw_units)
                chunks, pending = pending, []
            else:
                chunks = [(acc, t, mag)]
            for a, tt, m in chunks:
                if _feed(session, a, tt, m, args) and not args.until_end:
                    return _finish(session, args)
    except KeyboardInterrupt:
        if session is not None and args.save_on_interrupt and args.output:
            _finish(session, args)
        raise
    if session is None and (args.fs is not None or not pending):
        idle = f" (a UDP port silent for {_UDP_IDLE_SECONDS:g} s has ended)" \
            if src.kind == "udp" else ""
        raise InputError(f"{args.source}: the stream ended before any sample arrived{idle}; "
                         "send x,y,z or t,x,y,z lines")
    if session is None:
        raise InputError(f"{args.source}: the stream ended before a sample rate was known; "
                         "give --fs or a time column")
    return _finish(session, args)


def _stdin_file() -> str | None:
    """The file standard input reads when it is a regular file (``live - < FILE``), as a
    path that stands for it (``/dev/fd/0``), else None."""
    import os
    import stat
    from pathlib import Path

    try:
        fd = sys.stdin.fileno()
        regular = stat.S_ISREG(os.fstat(fd).st_mode)
    except (AttributeError, OSError, ValueError):  # replaced or closed: no file
        return None
    link = Path(f"/dev/fd/{fd}")
    return str(link) if regular and link.exists() else None


def _rate(fs: float | None, pending: list[tuple[np.ndarray, Any]]) -> float | None:
    """The sample rate: --fs, else from the times of the first 200 samples."""
    if fs is not None:
        return fs
    t = [tt for _, tt in pending if tt is not None]
    if not t:
        raise InputError("the stream has no time column: give --fs")
    times = np.concatenate(t)
    if len(times) < 200:
        return None
    dt = np.median(np.diff(times))
    if not dt > 0:
        raise InputError("the stream's times do not increase: give --fs")
    return float(1.0 / dt)


def _feed(session: Any, acc: np.ndarray, t: Any, mag: Any, args: argparse.Namespace) -> bool:
    """Add samples; print what changed; True once the target is met."""
    from ..recording import Recording

    up = session.add(Recording(acc=acc, fs=session.fs, units=args.raw_units, time=t,
                               mag=mag))
    if up is None or not up.new_periods:
        return False
    if not args.quiet:
        print(_status(worded(up)), file=sys.stderr, flush=True)
    return up.done


def _status(up: Any) -> str:
    """Periods, coverage map, uncertainties against the target, the next pose."""
    lines = [f"-- {len(up.periods)} still periods"]
    if up.plan is not None:
        lines.append(_sphere(up.plan, up))
        from ..guide import sigma_text

        p = up.plan
        lines.append(f"1-sigma: {sigma_text(p.now)}" + (" (target met)" if p.met else ""))
        if up.refusal:
            lines.append(f"not yet: {up.refusal.split(';')[0]}")
        if p.next and not p.met:
            lines.append(f"next pose: {p.next[0].description}")
    m = getattr(up, "mag_plan", None)
    if m is not None:
        cov = m.coverage
        lines.append(f"magnetometer: {cov.sections} of {cov.total} sections of the sphere "
                     f"(target {m.target_sections})" + (" (target met)" if m.met else ""))
        if m.next and not m.met:
            lines.append(f"next orientation: {m.next[0].description}")
    return "\n".join(lines)


def _sphere(p: Any, up: Any) -> str:
    """A small map of the sphere of reading directions: o periods so far, * the next pose."""
    grid = [["."] * _SPHERE_COLS for _ in range(_SPHERE_ROWS)]

    def mark(u: np.ndarray, ch: str) -> None:
        u = u / np.linalg.norm(u)
        lat = np.arcsin(np.clip(u[2], -1, 1))
        lon = np.arctan2(u[1], u[0])
        r = int(np.clip((np.pi / 2 - lat) / np.pi * _SPHERE_ROWS, 0, _SPHERE_ROWS - 1))
        c = int(np.clip((lon + np.pi) / (2 * np.pi) * _SPHERE_COLS, 0, _SPHERE_COLS - 1))
        grid[r][c] = ch

    res = up.result
    means = up.periods.mean if res is None else res.calibration.apply(res.still.mean)
    centre = 0 if res is not None or up.periods.units in ("g", "m/s^2") else means.mean(axis=0)
    for m in np.atleast_2d(means - centre):
        if np.linalg.norm(m) > 0:
            mark(m, "o")
    if p.next and not p.met:
        mark(p.next[0].direction, "*")
    rows = ["".join(r) for r in grid]
    labels = ["+z", "  ", "eq", "  ", "-z"]
    return "\n".join(f"  {labels[i]} |{row}|" for i, row in enumerate(rows))


def _finish(session: Any, args: argparse.Namespace) -> int:
    """The calibration of every sample so far, as `calibrate` gives it; written with -o."""
    res = worded(session.finish())
    if args.output:
        from ..io.files import atomic_write_text

        atomic_write_text(args.output, json.dumps(res.to_dict(), indent=2) + "\n")
    if args.report:
        from ..report import write_report

        rec = session.recording()
        write_report(args.report, res, mag_recording=rec if rec.mag is not None else None)
    if args.json:
        print_json(res.to_dict())
        return 0
    from ..imu import ImuResult
    from ..summary import format_result

    print(str(res) if isinstance(res, ImuResult) else format_result(res))
    return 0
