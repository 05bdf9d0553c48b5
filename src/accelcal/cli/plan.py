"""`accelcal plan`: which poses to take next in a calibration session, and when to stop."""

from __future__ import annotations

import argparse
import re
from typing import Any

import numpy as np

from .._errors import InputError, InsufficientDataError
from ._flags import worded
from ._options import (
    json_flag,
    print_json,
    progress,
    read_flags,
    read_keywords,
    still_flags,
    still_keywords,
)

__all__ = ["register", "target_of"]

_TARGET_PART = re.compile(r"^\s*(\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?\s*(mg|ppm|deg)\s*$")
_TARGET_KEYS = {"mg": "offset_mg", "ppm": "gain_ppm", "deg": "angle_deg"}


def register(sub: Any) -> None:
    """Add `plan` to the `accelcal` sub-parsers `sub`."""
    p = sub.add_parser(
        "plan", help="which poses to take next to reach a calibration target",
        description="From the still periods of a (partial) session, the orientations that "
                    "would shrink the calibration's 1-sigma uncertainty most (D-optimal, one "
                    "pose at a time), each held as long as the median still period so far; "
                    "and whether the target is met.")
    p.add_argument("input", help="the session so far (any format `calibrate` reads)")
    p.add_argument("--poses", type=int, default=3, help="poses to suggest (default 3)")
    p.add_argument("--model", choices=["sphere", "gain", "triangular", "full"],
                   default="triangular", help="the model to plan for (default triangular)")
    p.add_argument("--target", default="0.5mg,200ppm,0.02deg",
                   help="1-sigma goals: offsets in mg, gains in ppm, angles in deg "
                        "(default 0.5mg,200ppm,0.02deg; any subset)")
    json_flag(p, "the plan")
    read_flags(p)
    still_flags(p)
    p.set_defaults(func=_cmd_plan)


def target_of(text: str) -> Any:
    """The `Target` of a --target value such as "0.5mg,200ppm,0.02deg"."""
    from ..guide import Target

    goals: dict[str, float | None] = dict.fromkeys(_TARGET_KEYS.values())
    for part in text.split(","):
        m = _TARGET_PART.match(part)
        if m is None:
            raise InputError(f"--target takes goals like 0.5mg,200ppm,0.02deg (offsets, gains, "
                             f"angles at 1 sigma); got {part.strip()!r}")
        goals[_TARGET_KEYS[m[2]]] = float(part.strip()[: -len(m[2])])
    return Target(**goals)


def _cmd_plan(args: argparse.Namespace) -> int:
    from ..guide import plan
    from ..pipeline import to_stream
    from ..still import find_still, still_from_points

    target = target_of(args.target)
    if not 1 <= args.poses <= 100:
        raise InputError(f"--poses must be from 1 to 100, got {args.poses}")
    stream = to_stream(args.input, **read_keywords(args))
    update, close = progress(stream.n_samples or stream.n_estimate, "still periods")
    try:
        periods = find_still(stream, **still_keywords(args), progress=update)
    except InsufficientDataError:  # nothing still yet: plan the session from its start
        periods = still_from_points(np.zeros((0, 3)), units=stream.units)
    finally:
        close()
    result = plan(periods, poses=args.poses, model=args.model, target=target)
    if args.json:
        print_json(result.to_dict())
    else:
        print(worded(result))
    return 0
