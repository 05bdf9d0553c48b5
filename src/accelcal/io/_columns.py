"""Column roles of a table: which column is x, y, z, time, temperature, pose, a gyroscope
axis (gx, gy, gz) or a magnetometer axis (mx, my, mz), and what the names say about units.

Columns are found by name, case-insensitively, with an optional units suffix (``"x (g)"``,
``"acc_x_mps2"``, ``"time_ms"``), or given explicitly (``columns='ax,ay,az'`` or a mapping of
roles to names); see `accelcal.io.tables`.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .._errors import InputError
from .._hints import Hint, hinted
from ..recording import RAW_UNITS

__all__ = ["GYRO_ROLES", "MAG_ROLES", "ROLES", "Columns", "check_units", "column_role",
           "gyro_units", "resolve_columns", "time_hint"]

ROLES = ("x", "y", "z", "time", "temperature", "pose", "gx", "gy", "gz", "mx", "my", "mz")
GYRO_ROLES = ("gx", "gy", "gz")
MAG_ROLES = ("mx", "my", "mz")

_ACC_RE = re.compile(
    r"^(?:(?:a|acc|accel|acceleration|accelerometer|linear_acceleration)_?)?"
    r"(?:axis_?)?([xyz])(?:_?axis)?$"
)
_TIME_RE = re.compile(
    r"^(?:t|time|times|timestamp|timestamps|time_stamp|seconds|sec|secs|datetime|date_time"
    r"|unix_time|unixtime|epoch|elapsed|elapsed_time)$"
)
_TEMP_RE = re.compile(r"^(?:temperature|temp|temperature_sensor)$")
_GYRO_RE = re.compile(
    r"^(?:g|gyr|gyro|gyroscope|w|omega|angular_velocity|angular_rate)_?"
    r"(?:axis_?)?([xyz])(?:_?axis)?$"
)
_MAG_RE = re.compile(
    r"^(?:m|mag|magn|magnetometer|magnetic|magnetic_field|compass|field)_?"
    r"(?:axis_?)?([xyz])(?:_?axis)?$"
)
_MAG_UNITS = {
    "ut": "uT", "microtesla": "uT", "nt": "nT", "nanotesla": "nT", "g": "G", "gauss": "G",
    "ga": "G", "mg": "mG", "mgauss": "mG", "milligauss": "mG", "counts": "counts",
    "count": "counts", "lsb": "counts", "raw": "counts", "adc": "counts",
}  # fmt: skip
_GYRO_UNITS = {
    "rad_s": "rad/s", "rads": "rad/s", "rad_s_1": "rad/s", "deg_s": "deg/s", "degs": "deg/s",
    "dps": "deg/s", "deg_s_1": "deg/s", "counts": "counts", "count": "counts",
    "lsb": "counts", "raw": "counts", "adc": "counts",
}  # fmt: skip
_ACC_UNITS = {
    "g": "g", "mg": "unknown", "mps2": "m/s^2", "m_s2": "m/s^2", "m_s_2": "m/s^2",
    "ms2": "m/s^2", "ms_2": "m/s^2", "counts": "counts", "count": "counts", "lsb": "counts",
    "raw": "counts", "adc": "counts",
}  # fmt: skip
_TIME_UNITS = {"s": 1.0, "sec": 1.0, "secs": 1.0, "ms": 1e3, "msec": 1e3, "us": 1e6, "ns": 1e9}
_TEMP_UNITS = {"c", "degc", "deg_c", "celsius", "degrees_c"}
_UNIT_ALIASES = {"m/s2": "m/s^2", "m/s²": "m/s^2", "mps2": "m/s^2", "count": "counts"}


@dataclass(frozen=True)
class Columns:
    """Which source column plays which role, and what the names say about units."""

    roles: dict[str, str]  # role -> source column name
    units: str = "unknown"
    time_divisor: float | None = None  # from a header suffix such as "time_ms"
    gyro_units: str = "unknown"  # of gx, gy, gz, from their names' suffixes
    mag_units: str = "unknown"  # of mx, my, mz, from their names' suffixes
    sensor: str | None = None  # "magnetometer": x, y, z are a magnetometer's (no accelerometer)


def check_units(units: str | None) -> str | None:
    """`units` as one of `RAW_UNITS` (aliases such as "m/s2" accepted), or None."""
    if units is None:
        return None
    u = _UNIT_ALIASES.get(units, units)
    if u not in RAW_UNITS:
        raise InputError(f"`units` must be one of {', '.join(RAW_UNITS)}, got {units!r}")
    return u


def _norm(text: str) -> str:
    s = text.strip().lower().replace("²", "2").replace("^", "").replace("µ", "u")
    s = s.replace("°", "deg")
    return re.sub(r"[^a-z0-9]+", "_", s).strip("_")


def _classify(name: str) -> tuple[str, str | None] | None:
    """``(role, unit token)`` for a column name, or None if it plays no role."""
    m = re.match(r"^(.*?)\s*[\(\[\{](.*)[\)\]\}]\s*$", name)
    base, unit = (_norm(m[1]), _norm(m[2])) if m else (_norm(name), None)
    candidates = [(base, unit)]
    if unit is None and "_" in base:  # a suffix of one to three words: "_ms", "_rad_s"
        parts = base.split("_")
        candidates += [("_".join(parts[:-k]), "_".join(parts[-k:]))
                       for k in range(1, min(3, len(parts) - 1) + 1)]
    for stem, token in candidates:
        role = _role(stem, token)
        if role is not None:
            return role, token
    return None


def column_role(name: str) -> str | None:
    """The role a column name plays ("x" ... "gz", "time", ...), or None.

    >>> [column_role(n) for n in ("acc_x", "time (s)", "gyro_z_dps", "light")]
    ['x', 'time', 'gz', None]
    """
    found = _classify(name)
    return None if found is None else found[0]


def _role(stem: str, token: str | None) -> str | None:
    m = _ACC_RE.match(stem)
    if m and (token is None or token in _ACC_UNITS):
        return m[1]
    if _TIME_RE.match(stem) and (token is None or token in _TIME_UNITS):
        return "time"
    if _TEMP_RE.match(stem) and (token is None or token in _TEMP_UNITS):
        return "temperature"
    if stem == "pose" and token is None:
        return "pose"
    m = _GYRO_RE.match(stem)
    if m and (token is None or token in _GYRO_UNITS):
        return "g" + m[1]
    m = _MAG_RE.match(stem)
    if m and (token is None or token in _MAG_UNITS):
        return "m" + m[1]
    return None


def resolve_columns(p: Path, names: list[str], columns: Any, headerless: bool) -> Columns:
    explicit = _explicit_columns(p, names, columns)
    found = _find_by_name(p, [n for n in names if n not in explicit.values()])
    if headerless and not any(r in explicit or r in found for r in "xyz"):
        found = _positional(p, names)
    roles = {r: found[r] for r in ROLES if r in found and r not in explicit}
    roles.update({r: n for r, n in explicit.items() if n is not None})
    sensor = None
    if not any(r in roles for r in "xyz") and all(r in roles for r in MAG_ROLES):
        # a file of the magnetometer alone: its axes take the x, y, z roles
        mag_units = _sensor_units({a: roles[a] for a in MAG_ROLES}, MAG_ROLES, _MAG_UNITS)
        roles = {("xyz"[MAG_ROLES.index(r)] if r in MAG_ROLES else r): n
                 for r, n in roles.items()}
        ordered = {r: roles[r] for r in ROLES if r in roles}
        return Columns(ordered, "unknown", time_hint(ordered.get("time")), "unknown",
                       mag_units, "magnetometer")
    missing = [r for r in "xyz" if r not in roles]
    if missing:
        raise _missing_columns(p, names, missing)
    if not all(r in roles for r in GYRO_ROLES):  # a gyroscope is three axes, or none
        roles = {r: n for r, n in roles.items() if r not in GYRO_ROLES}
    if not all(r in roles for r in MAG_ROLES):  # and so is a magnetometer
        roles = {r: n for r, n in roles.items() if r not in MAG_ROLES}
    ordered = {r: roles[r] for r in ROLES if r in roles}
    return Columns(ordered, _guess_units(ordered), time_hint(ordered.get("time")),
                   gyro_units(ordered), _sensor_units(ordered, MAG_ROLES, _MAG_UNITS),
                   sensor)


def _missing_columns(p: Path, names: list[str], missing: list[str]) -> InputError:
    shown = ", ".join(repr(n) for n in names[:20]) + (", ..." if len(names) > 20 else "")
    if len(names) < 3:
        return InputError(
            f"{p}: found only {len(names)} column(s) ({shown}); need three acceleration "
            "columns x, y, z"
        )
    return InputError(
        f"{p}: cannot find acceleration column(s) {', '.join(missing)} among {shown}; "
        + hinted("name them with ", Hint("columns", "x,y,z"), " (e.g. ",
                 Hint("columns", "ax,ay,az"), ")")
    )


def _explicit_columns(p: Path, names: list[str], columns: Any) -> dict[str, str | None]:
    if columns is None:
        return {}
    if isinstance(columns, str):
        columns = [c.strip() for c in columns.split(",")]
    if isinstance(columns, Mapping):
        spec = dict(columns)
        bad = [k for k in spec if k not in ROLES]
        if bad or not all(k in spec for k in "xyz"):
            raise InputError(
                f"`columns` mapping needs keys x, y, z (and optionally time, temperature, "
                f"pose), got {sorted(map(str, spec))}"
            )
    elif isinstance(columns, Sequence) and len(columns) == 3:
        spec = dict(zip("xyz", columns, strict=True))
    else:
        raise InputError(
            f"`columns` must name three columns x,y,z or map roles to columns, got {columns!r}"
        )
    lookup: dict[str, str] = {}
    for n in names:
        lookup.setdefault(n.strip().lower(), n)
    out: dict[str, str | None] = {}
    for role, want in spec.items():
        if want is None:
            out[role] = None
            continue
        if str(want).strip().lower() not in lookup:
            shown = ", ".join(repr(n) for n in names[:20])
            raise InputError(
                hinted(f"{p}: no column {want!r} for {role}; the file has {shown}; fix ",
                       Hint("columns"))
            )
        out[role] = lookup[str(want).strip().lower()]
    chosen = [n for n in out.values() if n is not None]
    if len(set(chosen)) != len(chosen):
        raise InputError(f"`columns` uses the same column for two roles: {spec}")
    return out


def _find_by_name(p: Path, names: list[str]) -> dict[str, str]:
    hits: dict[str, list[str]] = {}
    for name in names:
        c = _classify(name)
        if c is not None:
            hits.setdefault(c[0], []).append(name)
    for axis in "xyz":
        if len(hits.get(axis, [])) > 1:
            raise InputError(
                hinted(f"{p}: several columns could be {axis}: {', '.join(hits[axis])}; "
                       "choose with ", Hint("columns", "x,y,z"))
            )
    return {role: found[0] for role, found in hits.items()}


def _positional(p: Path, names: list[str]) -> dict[str, str]:
    if len(names) < 3:
        raise _missing_columns(p, names, ["x", "y", "z"])
    if len(names) == 3:
        return dict(zip("xyz", names, strict=True))
    return dict(zip(("time", "x", "y", "z"), names[:4], strict=True))


def _guess_units(roles: Mapping[str, str]) -> str:
    found = set()
    for axis in "xyz":
        c = _classify(roles[axis])
        found.add(_ACC_UNITS.get(c[1] or "", "unknown") if c else "unknown")
    return found.pop() if len(found) == 1 else "unknown"


def gyro_units(roles: Mapping[str, str]) -> str:
    """The gyroscope's units when all three names say the same ("deg/s", "rad/s", ...)."""
    if "gx" not in roles:
        return "unknown"
    found = set()
    for axis in GYRO_ROLES:
        c = _classify(roles[axis])
        found.add(_GYRO_UNITS.get(c[1] or "", "unknown") if c else "unknown")
    return found.pop() if len(found) == 1 else "unknown"


def _sensor_units(roles: Mapping[str, str], axes: tuple[str, ...],
                  table: Mapping[str, str]) -> str:
    """A sensor's units when the names of its three axes all say the same ("uT", ...)."""
    if axes[0] not in roles:
        return "unknown"
    found = set()
    for axis in axes:
        c = _classify(roles[axis])
        found.add(table.get(c[1] or "", "unknown") if c else "unknown")
    return found.pop() if len(found) == 1 else "unknown"


def time_hint(name: str | None) -> float | None:
    c = _classify(name) if name is not None else None
    return _TIME_UNITS.get(c[1] or "") if c else None
