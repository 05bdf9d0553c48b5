"""The report's guidance: the poses to take next (`accelcal.guide.plan`), or that the
target is met.

The plan is made for the report's model from the still periods at hand (with the fit
when there is one), against the default target `accelcal.guide.Target()`; the coverage
figure marks the suggested directions and the section lists them with the 1-sigma
uncertainties expected after each.

Poses are suggested for sessions only (`is_session`): a recording that lasts longer than
`SESSION_HOURS` is free-living wear (a wrist over hours or days), whose orientations nobody
chooses, and its report says so instead of listing poses.
"""

from __future__ import annotations

import warnings
from html import escape
from typing import Any

import numpy as np

from .._errors import AccelcalError, AccelcalWarning
from ..guide import Plan, Target, plan, sigma_text
from ..still import StillPeriods

__all__ = ["POSES", "SESSION_HOURS", "guidance_html", "is_session", "next_poses",
           "no_guidance_html", "sigma_text", "target_text"]

POSES = 3  # poses the report suggests
SESSION_HOURS = 2.0  # longer recordings are free-living wear (as `calibrate` tells them apart)
_PLAN_MODELS = ("sphere", "gain", "triangular", "full")


def next_poses(still: StillPeriods, model: str, fitted: Any = None,
               target: Target | None = None) -> Plan | None:
    """`plan(still, poses=3, model=model, target=target or Target(), fitted=fitted)`.

    The fit is handed on only when it has no temperature terms (the plan calibrates the
    periods' means without temperatures); a model the plan does not know (a reduced
    method's) is planned as ``triangular``. None when no plan can be made.
    """
    if fitted is not None and getattr(fitted.calibration, "temperature", None) is not None:
        fitted = None
    if model not in _PLAN_MODELS:
        model, fitted = "triangular", None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", AccelcalWarning)
            return plan(still, poses=POSES, model=model, target=target or Target(),
                        fitted=fitted)
    except (AccelcalError, np.linalg.LinAlgError):
        return None


def is_session(hours: float | None) -> bool:
    """Whether a recording of `hours` is a session of poses, for which the report suggests
    the next ones: up to `SESSION_HOURS`, or of unknown length (still periods given
    alone). Longer recordings are free-living wear, and the next poses make no sense there.
    """
    return hours is None or not np.isfinite(hours) or hours <= SESSION_HOURS


def no_guidance_html(hours: float) -> str:
    """Why no poses are suggested for a free-living recording of `hours`."""
    return ('<div class="guide"><p class="muted">No poses are suggested: this recording lasts '
            f"{hours:.1f} h, so it is free-living wear, whose orientations nobody chooses (the "
            f"next poses are suggested for sessions of up to {SESSION_HOURS:g} h).</p></div>")


def target_text(target: Target) -> str:
    """The goals of `target` in words: "0.5 mg, 200 ppm, 0.02 deg"."""
    parts = []
    for key, unit in (("offset_mg", "mg"), ("gain_ppm", "ppm"), ("angle_deg", "deg")):
        v = getattr(target, key)
        if v is not None:
            parts.append(f"{v:g} {unit}")
    return ", ".join(parts)


def guidance_html(p: Plan | None) -> str:
    """What to do next: the target met, or the numbered next poses with the uncertainties
    expected after each (a paragraph and a list; empty without a plan)."""
    if p is None or p.target is None:
        return ""
    goal = target_text(p.target)
    now = (f"With the {p.now['periods']} still periods so far ({p.model} model), 1 σ: "
           f"{sigma_text(p.now)}.")
    if p.met:
        return (f'<div class="guide"><p class="met"><b>The target ({escape(goal)}) is '
                f"met.</b> {escape(now)}</p></div>")
    more = (f"about {p.needed} more poses reach it" if p.needed
            else "more than 60 more poses would be needed: hold the poses longer or quieter")
    items = "".join(f"<li><b>{escape(s.description)}</b> — expected 1 σ after it: "
                    f"{escape(sigma_text(s.expected))}</li>" for s in p.next)
    return ('<div class="guide">'
            f"<p>The target ({escape(goal)}) is not met: {escape(more)}. {escape(now)}</p>"
            f"<p><b>Next poses</b> (numbered stars on the figure; hold each about "
            f"{p.hold_seconds:.0f} s):</p><ol class=\"next-poses\">{items}</ol>"
            '<p class="muted">A pose is named by the sensor axis that points up (against '
            "gravity) and its tilt.</p></div>")
