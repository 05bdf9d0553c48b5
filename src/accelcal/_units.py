"""Units and named constants shared by every layer: gravity, milli-g, pose names, the
magnetometer's units.

The bottom of the package: imports nothing from accelcal but the error classes.

>>> convert("g", "m/s^2")
9.80665
>>> to_mg("g")
1000.0
>>> POSE_NAMES[4]
'+z'
"""

from __future__ import annotations

import numpy as np

from ._errors import InputError

__all__ = [
    "FIELD_UNITS",
    "MAG_RAW_UNITS",
    "MAG_TARGET_SECTIONS",
    "MAX_RAW",
    "POSE_NAMES",
    "POSE_VECTORS",
    "STANDARD_GRAVITY",
    "convert",
    "gravity_for_units",
    "pose_name",
    "to_mg",
]

STANDARD_GRAVITY = 9.80665  # m/s^2, by definition (CGPM 1901)

MAX_RAW = 2.0**32
"""The largest magnitude a sensor's raw reading can have, in any units: a 32-bit count,
signed or not (no accelerometer or gyroscope reads more in g, m/s^2, deg/s or rad/s). A larger value
is damage or a wrong scale; refused before any sums are formed (its squares overflow)."""

POSE_NAMES: tuple[str, ...] = ("+x", "-x", "+y", "-y", "+z", "-z")
"""Reference orientations by code: the axis pointing up (code -1: unknown)."""

POSE_VECTORS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float
)
"""(6, 3) array: the unit vector an ideal sensor reads at rest in each pose of `POSE_NAMES`."""
POSE_VECTORS.setflags(write=False)

FIELD_UNITS: tuple[str, ...] = ("uT", "nT", "G", "mG")
"""Units of a magnetic field strength (`accelcal.mag`)."""

MAG_RAW_UNITS: tuple[str, ...] = (*FIELD_UNITS, "counts", "unknown")
"""What a magnetometer may report."""

MAG_TARGET_SECTIONS = 70
"""Equal-area sections of the sphere (of 100) a magnetometer session should cover: a margin
above the refusal's 50 (`accelcal.mag.plan_mag`). This and the units are here, not in
`accelcal.mag`, so that the command line's choices and defaults need not load it."""

_SI = {"g": STANDARD_GRAVITY, "m/s^2": 1.0}  # m/s^2 per unit


def gravity_for_units(units: str) -> float:
    """Standard gravity in `units` ("g" gives 1, "m/s^2" gives 9.80665)."""
    if units == "g":
        return 1.0
    if units == "m/s^2":
        return STANDARD_GRAVITY
    raise InputError(f"`units` must be 'g' or 'm/s^2', got {units!r}")


def convert(src: str, dst: str) -> float | None:
    """The factor that turns a value in `src` units into `dst` units (g or m/s^2).

    None when either is not a unit of acceleration (raw counts, unknown): no factor exists.
    """
    if src not in _SI or dst not in _SI:
        return None
    return _SI[src] / _SI[dst]


def to_mg(units: str) -> float:
    """Milli-g per unit of acceleration: 1000 for g, 1000 / 9.80665 for m/s^2 and others."""
    return 1000.0 if units == "g" else 1000.0 / STANDARD_GRAVITY


def pose_name(code: int) -> str:
    """The name of a pose code ("+x" ... "-z"), or "" for an unknown pose (-1)."""
    return POSE_NAMES[code] if code >= 0 else ""
