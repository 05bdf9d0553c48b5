"""Python keywords in library messages, shown to command-line users as flags.

The library's hints name its own parameters (``model='triangular'``, ``fs=...``); a person
at the command line gives flags instead. `as_flags` rewrites exactly the keyword notation
the library writes, for the parameters that have a flag, and leaves every other word alone.

>>> as_flags("or use model='sphere'; give fs=... or drop temperature=True")
'or use --model sphere; give --fs HZ or drop --temperature'
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any

from .._errors import Notice

__all__ = ["FLAGS", "as_flags", "worded"]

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
    "rostopic": ("--rostopic", "TOPIC"),
    "mag_topic": ("--mag-topic", "TOPIC"),
    "gyro": ("--gyro", "FILE"),
    "sections": ("--sections", "FILE.json"),
    "ggir_coefficients": ("--ggir-coefficients", "FILE.csv"),
    "instance": ("--instance", "N"),
    "timezone": ("--timezone", ""),  # "timezone=...: why" reads "--timezone: why"
    "skip_refused": ("--skip-refused", ""),
    "apply": ("--apply", ""),
    "timeout": ("--timeout", "SECONDS"),
    "field": ("--field", "48uT"),
    "frame": ("--mag-frame", "FRAME"),
    "location": ("--location", "LAT,LON"),
    "date": ("--date", "YYYY-MM-DD"),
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


# the fields and keys whose text is the library's words for a person (messages, warnings,
# reasons, notes, fixes): everything under them is worded
_TEXT_KEYS = frozenset({"message", "warnings", "reason", "reasons", "why", "notes", "note",
                        "fix", "refusal", "hint"})
# results within results
_PARTS = frozenset({"accelerometer", "gyroscope", "magnetometer", "result", "plan"})


def worded(obj: Any, text: bool = False) -> Any:
    """`obj` with the library's text in it written in flags (`as_flags`), all else as it is.

    `obj` is a text (worded when `text`; a `Notice` keeps its kind, its fix is worded too),
    a JSON document (the texts under its keys ``message``, ``warnings``, ``reason``,
    ``why``, ``notes``, ... are worded) or a result (a frozen dataclass: the fields of those
    names, and those of the results it holds, such as an IMU's two sensors).

    >>> worded({"input": "a model=1.csv", "fit": {"warnings": ["or use model='gain'"]}})
    {'input': 'a model=1.csv', 'fit': {'warnings': ['or use --model gain']}}
    """
    if isinstance(obj, Notice):
        return Notice(as_flags(obj), obj.kind, as_flags(obj.fix)) if text else obj
    if isinstance(obj, str):
        return as_flags(obj) if text else obj
    if isinstance(obj, dict):
        return {k: worded(v, text or k in _TEXT_KEYS) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(worded(v, text) for v in obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        changes = {f.name: worded(getattr(obj, f.name), f.name in _TEXT_KEYS)
                   for f in dataclasses.fields(obj) if f.name in _TEXT_KEYS | _PARTS}
        return dataclasses.replace(obj, **changes) if changes else obj
    return obj
