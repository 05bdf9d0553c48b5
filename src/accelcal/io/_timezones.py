"""Time zones of device clocks: the zone a file states, the zone a user gives.

Wearables keep a wall clock: ActiGraph, GENEActiv and Axivity devices stamp their samples
with the local time of the computer that configured them, and the readers deliver those
clock readings as float seconds "since the epoch" as if they were UTC (nothing is shifted).
Where the file states the clock's zone it goes into ``metadata["zone"]``, normalised to
``"+HH:MM"`` / ``"-HH:MM"`` (the file's own text stays in ``metadata["timezone"]``), and
``metadata["time_is_local"]`` says the times are clock readings in that zone.

`Clock` tells a writer how to turn float times into instants: a local clock reading ``t``
in zone ``Z`` is the instant ``t - offset(Z, t)``; float times that are already UTC (tables
of epoch seconds) are only shown in ``Z``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from .._errors import InputError

__all__ = ["Clock", "check_zone", "mark_local", "zone_of_minutes", "zone_of_text"]

# "-05:00:00" (ActiGraph info.txt), "GMT +01:00" (GENEActiv), "+0100", "UTC-5"
_OFFSET = re.compile(r"^(?:GMT|UTC)?\s*([+-])\s*(\d{1,2})(?::?(\d{2}))?(?::00)?$", re.IGNORECASE)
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
        True when the float times are wall-clock readings in `zone` (device files);
        False when they are UTC seconds since the epoch, shown in `zone`.
    """

    zone: str
    local: bool = False


def _offset_text(sign: str, minutes: int) -> str:
    return f"{sign}{minutes // 60:02d}:{minutes % 60:02d}"


def zone_of_text(text: Any) -> str | None:
    """The zone a device file states, as ``"+HH:MM"``, or None when it states none.

    Examples
    --------
    >>> zone_of_text("-05:00:00"), zone_of_text("GMT +01:00"), zone_of_text("")
    ('-05:00', '+01:00', None)
    """
    if text is None:
        return None
    s = str(text).strip()
    if s.lower() in _UTC_NAMES:
        return "+00:00"
    m = _OFFSET.match(s)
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


def mark_local(meta: dict[str, Any], zone: str | None) -> dict[str, Any]:
    """Record in `meta` that its times are device-clock readings, in `zone` when known."""
    meta["time_is_local"] = True
    if zone is not None:
        meta["zone"] = zone
    return meta
