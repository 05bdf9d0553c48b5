"""What a magnetometer session can support: coverage of the sphere, plausibility of the
result, a field that changes with time; each refusal a typed reason.

Coverage is counted on 100 sections of equal area (MotionCal's regions; Leopardi's
recursive zonal equal-area partition of the sphere: a polar cap, a ring of 15, a ring of 34
in each hemisphere). They are exactly equal in area (ArduPilot's 80 triangles of a
subdivided icosahedron are only nearly so) and their count reads directly as percent.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from .._errors import InsufficientDataError
from .._hints import Hint, hinted
from .model import MagCoverage, per_ut

__all__ = [
    "COVERAGE_MIN",
    "FIELD_RANGE_UT",
    "INTERFERENCE_SIGMA",
    "MIN_PER_SECTION",
    "SOFT_IRON_RANGE",
    "coverage_of",
    "refusal",
    "section_of",
]

SECTIONS = 100
MIN_PER_SECTION = 1  # samples that cover a section (as ArduPilot's mask and MotionCal count)
COVERAGE_MIN = 0.5  # sections covered, below it the fit is refused
INTERFERENCE_SIGMA = 5.0  # |m| residuals beyond this many noise sigma are interference
FIELD_RANGE_UT = (15.0, 80.0)  # the Earth's field strength anywhere, with margin
SOFT_IRON_RANGE = (0.2, 5.0)  # ArduPilot's limits on the soft-iron scale factors
OFFSET_MAX_MG = 1800.0  # ArduPilot's COMPASS_OFFS_MAX default, mG
OFFSET_MAX_COUNTS = 32768.0  # a 16-bit magnetometer's full scale
FIELD_VARIATION_PCT = 3.0  # a field strength that moves more over the session: flagged
_POLAR = math.asin(1.0 - 2.0 / SECTIONS)  # latitude of the polar caps' edge, 78.52 deg
_TEMPERATE = math.asin(1.0 - 2.0 * 16.0 / SECTIONS)  # of the rings of 15, 42.84 deg
_AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
_AXIS_DIRECTIONS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1],
                             [0, 0, -1]], dtype=float)


def section_of(u: np.ndarray) -> np.ndarray:
    """The equal-area section (0..99) of each unit direction ((n, 3) -> (n,) int).

    0 is the cap around +z, 1..15 the ring below it, 16..49 and 50..83 the rings of 34 on
    either side of the equator, 84..98 the ring of 15 and 99 the cap around -z; within a
    ring, sections go round in longitude from -x.

    >>> section_of(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])).tolist()
    [0, 33, 99]
    """
    x, y, z = np.asarray(u, dtype=float).T
    lon = np.arctan2(y, x) + math.pi  # 0 .. 2 pi
    lat = math.pi / 2 - np.arctan2(np.hypot(x, y), z)
    ring15 = np.minimum((lon * 15 / (2 * math.pi)).astype(int), 14)
    ring34 = np.minimum((lon * 34 / (2 * math.pi)).astype(int), 33)
    return np.select(
        [lat > _POLAR, lat < -_POLAR, lat > _TEMPERATE, lat < -_TEMPERATE, lat >= 0],
        [0, 99, 1 + ring15, 84 + ring15, 16 + ring34], 50 + ring34).astype(np.int64)


def _centres() -> np.ndarray:
    """A direction inside each section ((100, 3)): its middle in latitude and longitude."""
    out = np.zeros((SECTIONS, 3))
    out[0], out[99] = (0, 0, 1), (0, 0, -1)
    bands = ((1, 15, (_TEMPERATE + _POLAR) / 2), (84, 15, -(_TEMPERATE + _POLAR) / 2),
             (16, 34, _TEMPERATE / 2), (50, 34, -_TEMPERATE / 2))
    for first, n, lat in bands:
        lon = (np.arange(n) + 0.5) * 2 * math.pi / n - math.pi
        out[first:first + n] = np.column_stack([np.cos(lat) * np.cos(lon),
                                                np.cos(lat) * np.sin(lon),
                                                np.full(n, np.sin(lat))])
    return out


_CENTRES = _centres()


def coverage_of(u: np.ndarray, keep: np.ndarray | None = None) -> MagCoverage:
    """Coverage of unit directions `u` ((n, 3), the calibrated sensor's axes); `keep`
    ((n,) bool) leaves interference out."""
    if keep is not None:
        u = u[keep]
    counts = np.bincount(section_of(u), minlength=SECTIONS) if len(u) else np.zeros(
        SECTIONS, dtype=np.int64)
    covered = counts >= MIN_PER_SECTION
    near = _CENTRES[covered] @ _AXIS_DIRECTIONS.T
    seen = (near > math.cos(math.radians(45.0))).any(axis=0) if covered.any() else np.zeros(
        6, dtype=bool)
    missing = tuple(a for a, s in zip(_AXES, seen, strict=True) if not s)
    spread = 0.0
    if len(u):
        mean = u.mean(axis=0)
        norm = np.linalg.norm(mean)
        if norm > 1e-9:
            spread = float(np.degrees(np.arccos(np.clip(u @ (mean / norm), -1, 1))).max())
        else:
            spread = 180.0
    return MagCoverage(int(covered.sum()), SECTIONS, counts, missing, spread)


def insufficient(reason: str, text: str) -> InsufficientDataError:
    """A refusal with a machine-readable `reason` and ``sensor = "magnetometer"``."""
    return InsufficientDataError(text, reason=reason, sensor="magnetometer")


def _and(items: list[str] | tuple[str, ...]) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} and {items[-1]}"


def refusal(cov: MagCoverage, worst: tuple[str, float] | None, dop_max: float,
            about: str) -> InsufficientDataError:
    """The refusal of a session whose directions or conditioning cannot fix the ellipsoid:
    the sections covered, the axes the field never pointed along, how far it turned.
    `worst` is the least determined parameter and its dilution of precision (None when the
    coverage alone refuses); `about` says what the directions are measured from."""
    seen = [a for a in _AXES if a not in cov.missing]
    lacks = (f"the sensor's {_and(cov.missing)} never pointed along the field (north-ish)"
             + (f"; only {_and(seen)} did" if seen else "")) if cov.missing else (
        "the field was seen along every axis, but too sparsely between them")
    dop = "unbounded" if worst is not None and not math.isfinite(worst[1]) else (
        f"{worst[1]:.0f}" if worst is not None else "")
    why = (f"the directions do not determine the hard and soft iron ({worst[0]}'s dilution "
           f"of precision {dop}, above {dop_max:.0f})" if worst is not None else
           f"the field's direction covers {cov.sections} of {cov.total} equal-area sections "
           f"of the sphere (at least {COVERAGE_MIN * cov.total:.0f} needed)")
    turned = (f"it turned only {cov.spread_deg:.0f} degrees in the sensor (every direction "
              f"within {cov.spread_deg:.0f} degrees of one)" if cov.spread_deg < 90 else
              "its directions lie on part of the sphere only")
    exc = insufficient(
        "coverage" if worst is None else "conditioning",
        f"magnetometer: {why}; {turned}, {cov.sections} of {cov.total} sections {about}: "
        f"{lacks}. An ellipsoid through a cap of the sphere can put the centre anywhere with "
        "a small residual: turn the sensor through every orientation (each axis up, down and "
        "level, pointing north and south) and record again")
    exc.coverage = cov  # the sections seen: `accelcal.mag.plan_mag` names those to add
    return exc


def check_plausible(field: float, units: str, raw_units: str, axes: np.ndarray,
                    centre: np.ndarray, max_offset: float | None) -> None:
    """Refuse a field outside the Earth's (known units), a hard iron beyond the sensor's
    range, or soft-iron scale factors outside ArduPilot's limits.

    `axes` are the soft iron's scale factors (output units per raw unit), `centre` the hard
    iron (raw units), `max_offset` the largest hard iron the sensor can hold (raw units;
    None: ArduPilot's 1800 mG in field units, a 16-bit full scale in counts)."""
    lo, hi = FIELD_RANGE_UT
    if units in ("uT", "nT", "G", "mG"):
        f_ut = field / per_ut(units)
        if not lo <= f_ut <= hi:
            raise insufficient(
                "field_implausible",
                f"magnetometer: a field of {field:.4g} {units} ({f_ut:.3g} uT) is outside the "
                + hinted(f"Earth's ({lo:.0f}-{hi:.0f} uT): check ", Hint("field"), " and "
                         "the raw units, or calibrate away from magnets and steel"))
    if max_offset is None:
        max_offset = (OFFSET_MAX_MG * per_ut(raw_units) / per_ut("mG")
                      if raw_units in ("uT", "nT", "G", "mG") else
                      OFFSET_MAX_COUNTS if raw_units == "counts" else None)
    if max_offset is not None and np.max(np.abs(centre)) > max_offset:
        j = int(np.argmax(np.abs(centre)))
        raise insufficient(
            "offset_implausible",
            f"magnetometer: the hard iron on {'xyz'[j]} is {centre[j]:.4g} {raw_units}, "
            f"beyond what the sensor can hold ({max_offset:.4g} {raw_units}): a magnet or a "
            "wrong fit; move the sensor away from magnets and record again")
    rel = axes
    if units == "raw" or raw_units not in ("uT", "nT", "G", "mG"):
        rel = axes / float(np.prod(axes) ** (1.0 / 3.0))  # counts: relative to each other
    else:
        rel = axes * per_ut(raw_units) / per_ut(units)  # dimensionless, output per raw
    s_lo, s_hi = SOFT_IRON_RANGE
    if np.any(rel < s_lo) or np.any(rel > s_hi):
        raise insufficient(
            "soft_iron_implausible",
            f"magnetometer: soft-iron scale factors {', '.join(f'{a:.3g}' for a in rel)} lie "
            f"outside {s_lo:g}-{s_hi:g} (ArduPilot's limits): the sensor sits in steel or "
            "beside a magnet, or the field strength or raw units are wrong")


def field_variation(norms: np.ndarray, time: np.ndarray | None, field: float) -> float:
    """The range of the |m| medians over time windows (10 s, or a twentieth of the samples
    without time), percent of `field`: how much the field strength changes over the
    session."""
    n = len(norms)
    if n < 40:
        return 0.0
    if time is not None and time[-1] - time[0] > 20.0:
        edges = np.searchsorted(time, np.arange(time[0], time[-1], 10.0))
    else:
        edges = np.linspace(0, n, 21).astype(int)
    parts = [norms[a:b] for a, b in itertools.pairwise(edges) if b - a >= 10]
    if len(parts) < 2:
        return 0.0
    med = np.array([np.median(p) for p in parts])
    return float(100.0 * (med.max() - med.min()) / field)
