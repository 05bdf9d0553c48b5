"""Python keywords in library messages, shown to command-line users as flags.

The library's hints name its own parameters (``model='triangular'``, ``fs=...``); a person
at the command line gives flags instead. `as_flags` rewrites exactly the keyword notation
the library writes, for the parameters that have a flag, and leaves every other word alone.

>>> as_flags("or use model='sphere'; give fs=... or drop temperature=True")
'or use --model sphere; give --fs HZ or drop --temperature'
"""

from __future__ import annotations

import re

__all__ = ["FLAGS", "as_flags"]

FLAGS: dict[str, tuple[str, str]] = {  # keyword -> (flag, metavar for `keyword=...`)
    "model": ("--model", "MODEL"),
    "solver": ("--solver", "SOLVER"),
    "loss": ("--loss", "LOSS"),
    "units": ("--units", "UNITS"),
    "raw_units": ("--raw-units", "UNITS"),
    "gravity": ("--gravity", "G"),
    "temperature": ("--temperature", ""),
    "columns": ("--columns", "x,y,z"),
    "fs": ("--fs", "HZ"),
    "window": ("--window", "SECONDS"),
    "threshold": ("--threshold", "RAW"),
    "min_duration": ("--min-duration", "SECONDS"),
    "points": ("--points", ""),
    "start": ("--start", "SECONDS"),
    "stop": ("--stop", "SECONDS"),
    "noise": ("--noise", "NOISE.json"),
    "out_dir": ("--out", "FOLDER"),
    "ggir": ("--ggir", ""),
    "topic": ("--topic", "NAME"),
    "gyro": ("--gyro", "FILE"),
    "sections": ("--sections", "FILE.json"),
    "ggir_coefficients": ("--ggir-coefficients", "FILE.csv"),
    "instance": ("--instance", "N"),
    "timezone": ("--timezone", ""),  # "timezone=...: why" reads "--timezone: why"
    "skip_refused": ("--skip-refused", ""),
    "apply": ("--apply", ""),
    "timeout": ("--timeout", "SECONDS"),
}

_KEYWORD = re.compile(
    r"(?<![\w.-])(" + "|".join(FLAGS) + r")=('[^']*'|[-+]?[0-9][0-9.eE+-]*|True|\.\.\.)")


def _flag(m: re.Match[str]) -> str:
    flag, metavar = FLAGS[m.group(1)]
    value = m.group(2)
    if value == "True":
        return flag
    if value == "...":
        return f"{flag} {metavar}" if metavar else flag
    return f"{flag} {value.strip(chr(39))}"


def as_flags(text: str) -> str:
    """`text` with each ``keyword=value`` of a flagged parameter written as its flag."""
    return _KEYWORD.sub(_flag, text)
