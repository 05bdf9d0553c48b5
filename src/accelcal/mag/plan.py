"""Which orientations a magnetometer session still needs: the equal-area sections of the
sphere its field has not been seen in, gathered into a few orientations to add, in words.

The coverage is that of the fit (`accelcal.mag.calibrate_mag`, the calibrated field's
directions) or, when the fit is refused for its coverage, that of the refusal (the
directions about the centre of a sphere of the field's radius, or about the raw zero).
Each orientation to add is the direction of an uncovered section; it is chosen greedily,
as the one with the most uncovered sections within `REACH_DEG` of it (turning the sensor
about an orientation sweeps its neighbourhood), and those sections are then counted as
claimed. The field points north and down by the dip (up in the southern hemisphere), so
"+x along the field" reads: turn the sensor so that its x axis points north, tilted down
by the dip.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._errors import AccelcalWarning, InputError, InsufficientDataError
from .._units import MAG_TARGET_SECTIONS
from . import checks
from .model import MagCoverage, MagResult

__all__ = ["MAG_TARGET_SECTIONS", "REACH_DEG", "MagPlan", "MagSuggestion", "describe_field",
           "plan_mag"]

REACH_DEG = 45.0  # the neighbourhood an orientation to add stands for
_AXES = "xyz"


@dataclass(frozen=True)
class MagSuggestion:
    """One orientation to add: the field's direction in the sensor's axes, in words, and
    the uncovered sections within `REACH_DEG` of it."""

    direction: np.ndarray
    description: str
    sections: int

    def to_dict(self) -> dict[str, Any]:
        return {"direction": [round(float(x), 4) for x in self.direction],
                "description": self.description, "sections": self.sections}


@dataclass(frozen=True)
class MagPlan:
    """Where a magnetometer session stands, and which orientations to add.

    Attributes
    ----------
    coverage : MagCoverage
        The sections covered so far.
    target_sections : int
        Sections to cover (with every axis direction seen) before the target is met.
    met : bool
    next : tuple of MagSuggestion
        The orientations to add, most sections first.
    fitted : bool
        Whether the coverage is the accepted fit's (else the refusal's).
    notes : tuple of str
    """

    coverage: MagCoverage
    target_sections: int
    met: bool
    next: tuple[MagSuggestion, ...]
    fitted: bool
    notes: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        cov = self.coverage
        return {"sections": cov.sections, "total": cov.total,
                "target_sections": self.target_sections, "met": self.met,
                "missing": list(cov.missing), "fitted": self.fitted,
                "next": [s.to_dict() for s in self.next], "notes": list(self.notes)}

    def __str__(self) -> str:
        cov = self.coverage
        whose = "the fit's" if self.fitted else "the fit is refused: the refusal's"
        lines = [f"magnetometer: {cov.sections} of {cov.total} equal-area sections of the "
                 f"sphere covered ({whose}); target {self.target_sections}"
                 + (": met: you can stop" if self.met else ": not met")]
        if cov.missing:
            lines.append(f"  the field was never seen along {', '.join(cov.missing)}")
        if self.next:
            lines.append("  orientations to add (turn the sensor slowly about each):")
            for k, s in enumerate(self.next, start=1):
                d = s.direction
                lines.append(f"  {k}. {s.description}  [{d[0]:+.2f} {d[1]:+.2f} {d[2]:+.2f}]"
                             f" -> {s.sections} sections")
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)


def describe_field(u: Any) -> str:
    """The orientation of a sensor whose field reads along unit direction `u`: the axis
    to point along the field (north, tilted down by the dip), and its tilt.

    >>> describe_field([0, 0, 1])
    '+z axis along the field'
    >>> describe_field([0.5, 0, -0.866])
    '-z axis along the field, tilted 30 degrees towards +x'
    """
    v = np.asarray(u, dtype=float)
    v = v / np.linalg.norm(v)
    a = int(np.argmax(np.abs(v)))
    main = f"{'+' if v[a] > 0 else '-'}{_AXES[a]} axis along the field"
    tilt = math.degrees(math.acos(min(1.0, abs(float(v[a])))))
    if tilt < 5:
        return main
    rest = [(i, float(v[i])) for i in range(3) if i != a]
    big = [(i, w) for i, w in rest if abs(w) > 0.2 * max(abs(x) for _, x in rest)]
    names = [f"{'+' if w > 0 else '-'}{_AXES[i]}" for i, w in big]
    return f"{main}, tilted {tilt:.0f} degrees towards {' and '.join(names)}"


def _suggestions(counts: np.ndarray, poses: int) -> tuple[MagSuggestion, ...]:
    """Up to `poses` directions of uncovered sections, each with the most uncovered
    sections not yet claimed within `REACH_DEG` of it."""
    open_ = np.asarray(counts) < checks.MIN_PER_SECTION
    centres = checks._CENTRES
    near = centres @ centres.T > math.cos(math.radians(REACH_DEG))
    out = []
    while len(out) < poses and open_.any():
        gain = (near & open_[None, :]).sum(axis=1) * open_  # candidates: open sections
        k = int(np.argmax(gain))
        u = centres[k]
        out.append(MagSuggestion(u.copy(), describe_field(u), int(gain[k])))
        open_ &= ~near[k]
    return tuple(out)


def plan_mag(raw: Any = None, *, fitted: MagResult | None = None, field: Any = None,
             raw_units: str = "unknown", poses: int = 3,
             target_sections: int = MAG_TARGET_SECTIONS) -> MagPlan:
    """Which orientations a magnetometer session still needs.

    Parameters
    ----------
    raw : (n, 3) array, raw units, optional
        The readings so far (fitted here, in the magnetometer's own axes: symmetric).
    fitted : MagResult, optional
        Their fit, when already done (then `raw` is not needed).
    field, raw_units
        As for `calibrate_mag` (a known field and raw units place a cap's centre better).
    poses : int
        Orientations to suggest at most.
    target_sections : int
        Sections (of 100) to cover, with every axis direction seen (default 70).

    Returns
    -------
    MagPlan

    Examples
    --------
    >>> from accelcal.mag import mag_session
    >>> p = plan_mag(mag_session(rng=1, cap_deg=60).raw, field="48uT", raw_units="uT")
    >>> p.met, p.fitted, len(p.next)
    (False, False, 3)
    """
    if not (isinstance(poses, (int, np.integer)) and 1 <= poses <= 100):
        raise InputError(f"`poses` must be a whole number from 1 to 100, got {poses!r}")
    if not (isinstance(target_sections, (int, np.integer))
            and 1 <= target_sections <= checks.SECTIONS):
        raise InputError(f"`target_sections` must be a whole number from 1 to "
                         f"{checks.SECTIONS}, got {target_sections!r}")
    notes: list[str] = []
    if fitted is None:
        if raw is None:
            raise InputError("give the readings (raw=...) or their fit (fitted=...)")
        from .fit import calibrate_mag

        try:
            with warnings.catch_warnings():  # the fit's warnings are not the plan's
                warnings.simplefilter("ignore", AccelcalWarning)
                fitted = calibrate_mag(raw, field=field, raw_units=raw_units)
        except InsufficientDataError as exc:
            cov = getattr(exc, "coverage", None)
            if cov is None:  # refused for its values, not its directions
                raise
            notes.append(str(exc).split(";")[0])
    if fitted is not None:
        cov = fitted.diagnostics.coverage
    met = cov.sections >= target_sections and not cov.missing
    nxt = () if met else _suggestions(cov.counts, poses)
    if nxt:
        notes.append("the field points north and down by the dip (up in the southern "
                     "hemisphere): point the axis named that way, then turn the sensor "
                     f"about {REACH_DEG:.0f} degrees around it")
    return MagPlan(cov, target_sections, met, nxt, fitted is not None, tuple(notes))
