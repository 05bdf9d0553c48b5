"""Time zones of clocks: the zone a device file states, the zone a user gives, and the
text of a time in its zone.

Wearables keep a wall clock: ActiGraph, GENEActiv and Axivity devices stamp their samples
with the local time of the computer that configured them, and the readers deliver those
clock readings as float seconds "since the epoch" as if they were UTC (nothing is shifted).
Where the file states the clock's zone it goes into ``metadata["zone"]``, normalised to
``"+HH:MM"`` / ``"-HH:MM"`` (the file's own text stays in ``metadata["timezone"]``), and
``metadata["time_is_local"]`` says the times are clock readings in that zone.

`Clock` tells a writer how to turn float times into instants. A device's clock is set once,
when the device is configured, and then runs uniformly: it does not follow summer time. Its
readings in zone ``Z`` are the instants ``t - offset(Z, t0)``, with the offset of ``Z`` at
the recording's first reading ``t0`` for the whole recording (GGIR's configtz), and each
instant is shown in ``Z``'s local time of that instant (summer time included, GGIR's
desiredtz). Float times that are already UTC (tables of epoch seconds) are only shown in
``Z``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from ._errors import InputError
from ._hints import Hint, hinted, message_of

__all__ = ["Clock", "check_zone", "clock_of", "clock_text", "instant_text", "local_offset",
           "mark_local", "reading_of", "with_zone", "zone_keyword", "zone_of_minutes",
           "zone_of_text"]

# "-05:00:00" (ActiGraph info.txt), "GMT +01:00" (GENEActiv), "+0100", "UTC-5"
_OFFSET = re.compile(r"^(?:GMT|UTC)?\s*([+-])\s*(\d{1,2})(?::?(\d{2}))?(?::00)?$", re.IGNORECASE)
# "02:00:00": ActiGraph's info.txt writes a zone east of UTC as a .NET TimeSpan, unsigned
_UNSIGNED = re.compile(r"^(?:(?:GMT|UTC)\s*)?()(\d{1,2}):(\d{2})(?::00)?$", re.IGNORECASE)
_UTC_NAMES = {"utc", "gmt", "z"}
_MAX_OFFSET_MIN = 14 * 60


@dataclass(frozen=True)
class Clock:
    """How a writer turns float ``time`` into time-zone-aware timestamps.

    Attributes
    ----------
    zone : str
        ``"+HH:MM"``, ``"-HH:MM"`` or an IANA name (``"Europe/London"``).
    local : bool
        True when the float times are readings of a device's clock set in `zone` (device
        files); False when they are UTC seconds since the epoch, shown in `zone`.
    offset_s : float, optional
        For a local clock: its offset from UTC, s east, for the whole recording; None until
        the writer fixes it from the first reading (`local_offset`).
    """

    zone: str
    local: bool = False
    offset_s: float | None = None


def _offset_text(sign: str, minutes: int) -> str:
    return f"{sign}{minutes // 60:02d}:{minutes % 60:02d}"


def zone_of_text(text: Any) -> str | None:
    """The zone a device file states, as ``"+HH:MM"``, or None when it states none.

    An offset without a sign is east of UTC only in the colon form ``HH:MM[:00]`` (how
    ActiGraph's info.txt writes a positive TimeSpan: ``02:00:00`` is UTC+2, ``-04:00:00``
    UTC-4); a bare number without a sign is no zone.

    Examples
    --------
    >>> zone_of_text("-05:00:00"), zone_of_text("GMT +01:00"), zone_of_text("")
    ('-05:00', '+01:00', None)
    >>> zone_of_text("02:00:00"), zone_of_text("05:30"), zone_of_text("2")
    ('+02:00', '+05:30', None)
    """
    if text is None:
        return None
    s = str(text).strip()
    if s.lower() in _UTC_NAMES:
        return "+00:00"
    m = _OFFSET.match(s) or _UNSIGNED.match(s)
    if m is None:
        return None
    minutes = int(m.group(2)) * 60 + int(m.group(3) or 0)
    if minutes > _MAX_OFFSET_MIN or int(m.group(3) or 0) >= 60:
        return None
    return _offset_text("-" if m.group(1) == "-" and minutes else "+", minutes)


def zone_of_minutes(minutes: int) -> str | None:
    """``"+HH:MM"`` for an offset from UTC in minutes; None for -1 (unknown) or beyond 14 h."""
    if minutes == -1 or abs(minutes) > _MAX_OFFSET_MIN:
        return None
    return _offset_text("-" if minutes < 0 else "+", abs(minutes))


def check_zone(text: str) -> str:
    """A zone a user gives: an IANA name (checked with `zoneinfo`) or an offset ``+HH:MM``.

    Returns the offset normalised to ``"+HH:MM"``, or the IANA name as given; an unknown
    name is an `InputError` naming it.

    Examples
    --------
    >>> check_zone("Europe/London"), check_zone("+1:00"), check_zone("UTC")
    ('Europe/London', '+01:00', '+00:00')
    """
    s = str(text).strip()
    offset = zone_of_text(s)
    if offset is not None:
        return offset
    import zoneinfo

    try:
        zoneinfo.ZoneInfo(s)
    except (zoneinfo.ZoneInfoNotFoundError, ValueError, OSError):
        raise InputError(
            f"unknown time zone {s!r}: give an IANA name such as Europe/London or an "
            "offset from UTC such as +01:00"
        ) from None
    return s


def clock_of(metadata: Any) -> Clock | None:
    """The `Clock` a recording's `metadata` states (its ``zone``, ``time_is_local``), or None
    when it names no zone (its float times are written as they are)."""
    meta = metadata or {}
    zone = meta.get("zone")
    return Clock(str(zone), local=bool(meta.get("time_is_local"))) if zone else None


def zone_keyword(timezone: str | None) -> str | None:
    """The `timezone` keyword checked (`check_zone`; the message names the keyword), or None."""
    if timezone is None:
        return None
    try:
        return check_zone(timezone)
    except InputError as exc:
        raise InputError(hinted(Hint("timezone"), ": ", message_of(exc))) from None


def with_zone(data: Any, zone: str | None) -> Any:
    """`data` (a Recording or RecordingStream) with its clock's zone `zone` in its metadata
    (``metadata["zone"]``; the times are not changed); `data` itself when `zone` is None."""
    if zone is None:
        return data
    import dataclasses

    return dataclasses.replace(data, metadata={**dict(data.metadata or {}), "zone": zone})


def mark_local(meta: dict[str, Any], zone: str | None) -> dict[str, Any]:
    """Record in `meta` that its times are device-clock readings, in `zone` when known."""
    meta["time_is_local"] = True
    if zone is not None:
        meta["zone"] = zone
    return meta


_EPOCH_MIN = 1e8  # s: float times above this are a date (seconds since 1970)


def local_offset(zone: str, reading: float) -> float:
    """Seconds east of UTC of `zone` when a clock in it read `reading` (float seconds of a
    wall clock): for an hour the clock went back, the earlier (summer) offset; for an hour
    it skipped, the offset before the change.

    >>> local_offset("-05:00", 0.0), local_offset("Europe/London", 1_600_000_000.0)
    (-18000.0, 3600.0)
    """
    import datetime as dt

    wall = dt.datetime.fromtimestamp(reading, dt.timezone.utc).replace(tzinfo=None)
    off = wall.replace(tzinfo=_tzinfo(zone)).utcoffset()
    return 0.0 if off is None else off.total_seconds()


def instant_text(t: float | None, *, local: bool = False, zone: str | None = None,
                 sep: str = "T", timespec: str = "milliseconds",
                 first: float | None = None) -> str | None:
    """ISO 8601 text of the float time `t` as its clock tells it; None for a time that is
    not a date (seconds since the start or since boot, below 1e8) or not finite.

    - UTC epoch seconds (`local` False): in `zone` with its offset, else UTC with ``Z``.
    - A device's clock reading (`local`, as its readers state), in zone `zone`
      (``+HH:MM`` or an IANA name): the instant ``t - local_offset(zone, first)`` (`first`:
      the recording's first reading, default `t`), in `zone`'s local time of that instant;
      without a zone, the reading as it is, without any offset (the file does not say
      which zone the clock kept).

    Examples
    --------
    >>> instant_text(1557142718.0, local=True, zone="-05:00", sep=" ", timespec="seconds")
    '2019-05-06 11:38:38-05:00'
    >>> instant_text(1557142718.0, zone="Europe/London", timespec="seconds")
    '2019-05-06T12:38:38+01:00'
    >>> instant_text(1557142718.0), instant_text(12.5)
    ('2019-05-06T11:38:38.000Z', None)

    A device set in London on winter time and read after the clocks went forward:

    >>> instant_text(1616932800.0, local=True, zone="Europe/London", first=1616850000.0,
    ...              timespec="seconds")
    '2021-03-28T13:00:00+01:00'
    """
    import datetime as dt
    import math

    if t is None or not math.isfinite(t) or t < _EPOCH_MIN:
        return None
    if local and zone is not None:
        known = first is not None and math.isfinite(first)
        t = t - local_offset(zone, first if known else t)
    instant = dt.datetime.fromtimestamp(round(t, 3), dt.timezone.utc)
    if local and zone is None:
        return instant.replace(tzinfo=None).isoformat(sep, timespec)
    if zone is None:
        return instant.isoformat(sep, timespec).replace("+00:00", "Z")
    return instant.astimezone(_tzinfo(zone)).isoformat(sep, timespec)


def _tzinfo(zone: str) -> Any:
    """The tzinfo of ``"+HH:MM"`` or an IANA name (a local time's offset: the earlier one
    where the clock went back, `fold` 0)."""
    import datetime as dt

    m = re.match(r"^([+-])(\d\d):(\d\d)$", zone)
    if m is not None:
        minutes = int(m.group(2)) * 60 + int(m.group(3))
        return dt.timezone(dt.timedelta(minutes=-minutes if m.group(1) == "-" else minutes))
    import zoneinfo

    return zoneinfo.ZoneInfo(zone)


def clock_text(iso: str | None) -> str:
    """An `instant_text` ISO string as a person reads it: a space for the ``T``, seconds,
    ``UTC`` for ``Z``, the offset after a space, and a note where the zone is unknown.

    >>> clock_text("2019-05-06T11:38:38.250-05:00"), clock_text("2019-05-06T11:38:38.000Z")
    ('2019-05-06 11:38:38 -05:00', '2019-05-06 11:38:38 UTC')
    >>> clock_text("2019-05-06T11:38:38.000")
    '2019-05-06 11:38:38 (device clock, zone not stated)'
    """
    if not iso:
        return "-"
    m = re.match(r"^(\d{4}-\d\d-\d\d)[T ](\d\d:\d\d:\d\d)(?:\.\d+)?(Z|[+-]\d\d:\d\d)?$", iso)
    if m is None:
        return iso
    date, clock, zone = m.groups()
    if zone is None:
        return f"{date} {clock} (device clock, zone not stated)"
    return f"{date} {clock} {'UTC' if zone == 'Z' else zone}"


def reading_of(text: str, *, local: bool = False, zone: str | None = None,
               first: float | None = None) -> float | None:
    """The float time of a clock that an ISO 8601 date-time `text` names (the inverse of
    `instant_text`); None when `text` is not a date-time.

    A date-time with an offset (or ``Z``) is an instant: for a device's clock in `zone`
    its reading ``instant + local_offset(zone, first)``, else its epoch seconds. One
    without an offset is read as the clock shows it: a device's reading as it is, epoch
    seconds in `zone` (else UTC).

    >>> reading_of("2019-05-06 11:41:03.600-05:00", local=True, zone="-05:00")
    1557142863.6
    >>> reading_of("2019-05-06T16:41:03.6Z"), reading_of("45.5")
    (1557160863.6, None)
    """
    import datetime as dt

    s = str(text).strip()
    if not re.match(r"^\d{4}-\d\d-\d\d([T ]\d\d:\d\d(:\d\d(\.\d+)?)?)?", s):
        return None
    try:
        when = dt.datetime.fromisoformat(s.replace("Z", "+00:00").replace("z", "+00:00"))
    except ValueError:
        return None
    if when.tzinfo is None:
        if local or zone is None:
            return when.replace(tzinfo=dt.timezone.utc).timestamp()
        return when.replace(tzinfo=_tzinfo(zone)).timestamp()
    instant = when.timestamp()
    if not local:
        return instant
    if zone is None:
        raise InputError(f"{s} is an instant, but the device's clock has no stated zone: "
                         + hinted("give the date-time as the clock shows it (without an "
                                  "offset), or ", Hint("timezone")))
    return instant + local_offset(zone, instant if first is None else first)
