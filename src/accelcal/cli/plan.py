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
    opened,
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
    _mag_flags(p)
    p.set_defaults(func=_cmd_plan)


def _mag_flags(p: argparse.ArgumentParser) -> None:
    """The magnetometer's options of `plan` (planned whenever the input has one)."""
    from .._units import MAG_RAW_UNITS, MAG_TARGET_SECTIONS  # not accelcal.mag: light

    g = p.add_argument_group("magnetometer (planned whenever the input has mx, my, mz "
                             "columns, or a log its magnetometer)")
    g.add_argument("--mag-target", type=int, default=MAG_TARGET_SECTIONS, metavar="N",
                   help="equal-area sections of the sphere (of 100) the field should be seen "
                        f"in, every axis direction among them (default {MAG_TARGET_SECTIONS})")
    g.add_argument("--field", help="the local field strength with its units (48uT): places "
                                   "the centre of a partial session's sphere better")
    g.add_argument("--mag-raw-units", choices=[u for u in MAG_RAW_UNITS if u != "unknown"],
                   help="what the magnetometer reports, when the file cannot tell")
    g.add_argument("--mag-topic", metavar="TOPIC",
                   help="ROS bag: the sensor_msgs/MagneticField topic; PX4 ULog: sensor_mag "
                        "or vehicle_magnetometer")
    g.add_argument("--sensor", choices=["accelerometer", "magnetometer"], default=None,
                   help="magnetometer: the input's x, y, z are a magnetometer's (plan it "
                        "alone); accelerometer: plan the accelerometer only")
    g.add_argument("--no-mag", action="store_true", help="leave the magnetometer out")
    p.set_defaults(location=None, date=None, mag_frame="auto")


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
    from .calibrate import _mag_only, _magnetometer

    target = target_of(args.target)
    if not 1 <= args.poses <= 100:
        raise InputError(f"--poses must be from 1 to 100, got {args.poses}")
    if not 1 <= args.mag_target <= 100:
        raise InputError(f"--mag-target must be from 1 to 100 sections, got {args.mag_target}")
    alone = _mag_only(args)
    if alone is not None:
        doc, text = {}, []
    else:
        mag = None if args.sensor == "accelerometer" else _magnetometer(args)
        result = _accelerometer_plan(args, target)
        doc, text = result.to_dict(), [str(worded(result))]
    found = alone if alone is not None else mag
    if found is not None:
        mp = _mag_plan(args, found)
        doc["magnetometer"] = mp.to_dict()
        text.append(str(mp))
    if args.json:
        print_json(doc)
    else:
        print("\n".join(text))
    return 0


def _mag_plan(args: argparse.Namespace, mag: Any) -> Any:
    """The magnetometer's plan from its recording (fitted alone, in its own axes)."""
    from ..mag import plan_mag

    told = (mag.metadata or {}).get("mag_units", "unknown")
    return plan_mag(mag.acc, field=args.field, raw_units=args.mag_raw_units or told,
                    poses=args.poses, target_sections=args.mag_target)


def _accelerometer_plan(args: argparse.Namespace, target: Any) -> Any:
    """The accelerometer's plan from the still periods so far."""
    from ..guide import plan
    from ..pipeline import to_stream
    from ..still import find_still, still_from_points

    stream = opened(to_stream, args.input, **read_keywords(args))
    update, close = progress(stream.n_samples or stream.n_estimate, "still periods")
    try:
        periods = find_still(stream, **still_keywords(args), progress=update)
    except InsufficientDataError:  # nothing still yet: plan the session from its start
        periods = still_from_points(np.zeros((0, 3)), units=stream.units)
    finally:
        close()
    return plan(periods, poses=args.poses, model=args.model, target=target)
