"""`accelcal export`: a calibration in another tool's format."""

from __future__ import annotations

import json
import sys
from typing import Any

from .._errors import InputError
from .._format import raw_name
from ._flags import as_flags

__all__ = ["register"]


def register(sub: Any) -> None:
    """Add `export` to the `accelcal` sub-parsers `sub`."""
    e = sub.add_parser("export", help="write a calibration in another tool's format")
    e.add_argument("calibration", help="calibration JSON")
    from ..export import FORMATS

    e.add_argument("--format", required=True, choices=FORMATS)
    e.add_argument("-o", "--output", help="file to write (default: print)")
    e.add_argument("--noise", help="noise JSON from `accelcal noise --json` (for kalibr)")
    e.add_argument("--json", action="store_true",
                   help="print what was written as JSON (output, format, warnings)")
    e.set_defaults(func=_cmd_export)


def _cmd_export(args: Any) -> int:
    from ..export import export, still_means
    from ..io.files import atomic_write_text, check_paths, read_text
    from ..model import Calibration, calibration_document

    check_paths({"the calibration": args.calibration, "--noise": args.noise},
                {"-o": args.output})
    text = read_text(args.calibration)  # its errors name the file already
    try:
        doc = calibration_document(text)
        cal = Calibration.from_dict(doc)
        means = still_means(doc)
    except InputError as exc:
        raise InputError(f"{args.calibration}: {exc}") from None
    noise = _noise_arg(args.noise) if args.noise else None
    res = export(cal, args.format, noise=noise, still_means=means)
    for w in res.warnings:
        print(f"accelcal: warning: {as_flags(w)}", file=sys.stderr)
    if args.output:
        atomic_write_text(args.output, res.text)
        if not args.json:
            print(f"wrote {args.format} export -> {args.output}", file=sys.stderr)
    elif not args.json:
        sys.stdout.write(res.text if res.text.endswith("\n") else res.text + "\n")
    if args.json:
        out = {"output": args.output, "format": res.format, "lossy": res.lossy,
               "loss_mg": res.loss_mg, "warnings": list(res.warnings)}
        if not args.output:
            out["text"] = res.text
        print(json.dumps(out, indent=2))
    return 0


def _noise_arg(path: str) -> dict[str, Any]:
    """The kalibr fields of a noise file: the worst axis of each reading, None (with the
    reason) where no axis determined it."""
    from ..export import kalibr_noise
    from ..io.files import read_text

    try:
        d = json.loads(read_text(path))
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(d, dict) or not isinstance(d.get("axes"), dict) or not d["axes"]:
        raise InputError(f"{path}: not a noise file; make one with `accelcal noise --json`")
    units = d.get("units")
    if units not in ("g", "m/s^2"):
        raise InputError(f"{path}: the noise readings are in {raw_name(str(units))}; kalibr needs "
                         "g or m/s^2: run `accelcal noise --calibration CAL.json --json` on the "
                         "still recording")
    return kalibr_noise(d)
