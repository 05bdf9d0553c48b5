"""The option groups and small argument helpers that the command modules share (`cli`,
`_cli_extra`, `_cli_batch`). Below every command module: it imports none of them."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from ._errors import InputError
from ._units import STANDARD_GRAVITY


def _fit_options(c: argparse.ArgumentParser) -> None:
    from .fit import FIT_MODELS, LOSSES, SOLVERS

    c.add_argument("--model", choices=FIT_MODELS, default="triangular",
                   help="sphere (4), gain (6), triangular (9, default), full (12, needs poses)")
    c.add_argument("--solver", choices=SOLVERS, default="lm")
    c.add_argument("--loss", choices=LOSSES, default="huber")
    c.add_argument("--units", choices=["g", "m/s^2"], default="g", help="output units")
    c.add_argument("--gravity", type=float, help="local gravity in output units")
    c.add_argument("--latitude", type=float,
                   help="latitude, degrees: local gravity from the WGS-84 normal gravity")
    c.add_argument("--height", type=float,
                   help="with --latitude: height above the ellipsoid, m (default 0)")
    c.add_argument("--temperature", action=argparse.BooleanOptionalAction, default=None,
                   help="fit temperature drift terms, or not (--no-temperature); default: "
                        "when 3/4 of the still periods have a temperature, they span 3+ "
                        "degC and the terms lower the held-out error by 15 %% or more")


def _read_options(c: argparse.ArgumentParser) -> None:
    c.add_argument("--fs", type=float, help="sample rate, Hz (when the input has no time)")
    c.add_argument("--columns", help="x,y,z column names (optionally ,time[,temperature])")
    c.add_argument("--raw-units", choices=["g", "m/s^2", "counts"],
                   help="units of the input, when the file cannot tell")


def _still_options(c: argparse.ArgumentParser) -> None:
    c.add_argument("--window", type=float, default=1.0, help="window length, s (default 1)")
    c.add_argument("--threshold", type=float,
                   help="std threshold, raw units (default: 4 x the noise floor)")
    c.add_argument("--min-duration", type=float, default=2.0,
                   help="shortest still period kept, s (default 2)")


def _columns(text: str | None) -> dict[str, str] | None:
    if not text:
        return None
    names = [t.strip() for t in text.split(",")]
    if len(names) < 3 or any(not n for n in names):
        raise InputError(f"--columns needs at least three names x,y,z; got {text!r}")
    keys = ["x", "y", "z", "time", "temperature"]
    if len(names) > len(keys):
        raise InputError(f"--columns takes at most five names (x,y,z,time,temperature); "
                         f"got {len(names)}")
    return dict(zip(keys, names, strict=False))  # fewer names than roles is fine


def _progress(total: int | None, label: str) -> Any:
    """A tqdm bar on a terminal, nothing in pipes (`total`: exact or estimated samples; the
    bar's rate and ETA follow from it)."""
    if not sys.stderr.isatty():
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=total, unit="sample", unit_scale=True, desc=label, file=sys.stderr,
               leave=False)
    return bar.update, bar.close


def _gravity(args: argparse.Namespace) -> float | None:
    if args.gravity is not None and args.latitude is not None:
        raise InputError("give --gravity or --latitude, not both")
    if args.height is not None and args.latitude is None:
        raise InputError("--height only sets the height for --latitude's normal gravity; "
                         "add --latitude, or drop --height")
    if args.latitude is not None:
        from .gravity import normal_gravity

        g = normal_gravity(args.latitude, 0.0 if args.height is None else args.height)
        return g if args.units == "m/s^2" else g / STANDARD_GRAVITY
    return args.gravity


def _check_paths(inputs: dict[str, Any], outputs: dict[str, Any]) -> None:
    """Refuse, before any long work starts, outputs that are unwritable, empty names, one of
    the inputs (links included) or one another."""
    from .io.files import check_paths

    check_paths(inputs, outputs)
