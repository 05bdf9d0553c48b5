"""The library's hints, shown to command-line users as flags.

The library's messages name its own parameters as `accelcal._hints.Hint` records
(``model='triangular'``, ``fs=...`` when read as words); a person at the command line gives
flags instead. `flagged` writes each hint of a text as its flag (`flag`, from `FLAGS`) and
leaves every word alone: nothing is parsed out of prose.

>>> from accelcal._hints import hinted
>>> flagged(hinted("or use ", Hint("model", "sphere"), "; give ", Hint("fs"), " or drop ",
...                 Hint("temperature", True)))
'or use --model sphere; give --fs HZ or drop --temperature'
>>> flagged("a plain model='sphere' stays as written")
"a plain model='sphere' stays as written"
"""

from __future__ import annotations

import dataclasses
from typing import Any

from .._errors import Notice
from .._hints import Hint, Hinted, renamed

__all__ = ["FLAGS", "flag", "flagged", "worded"]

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

def flag(hint: Hint) -> str:
    """A hint as the command line's flag (its keyword where the parameter has no flag).

    >>> [flag(Hint(*a)) for a in (("fs",), ("model", "gain"), ("temperature", True),
    ...                           ("window", 0.25), ("accel",))]
    ['--fs HZ', '--model gain', '--temperature', '--window 0.25', 'accel=...']
    """
    if hint.name not in FLAGS:
        return hint.keyword()
    name, metavar = FLAGS[hint.name]
    if hint.text is not None:
        return f"{name} {hint.text}"
    return f"{name} {metavar}" if hint.value is ... and metavar else name


def flagged(text: str, rename: dict[str, str] | None = None) -> str:
    """`text` with the parameters it names (its `Hint` parts) written as flags; a plain
    text is returned as it is (no words are rewritten). `rename` maps a hint's parameter
    to the one the command line gives instead (the magnetometer's ``topic`` is
    ``--mag-topic``)."""
    if not isinstance(text, Hinted):
        return text
    return (renamed(text, rename) if rename else text).render(flag)


# the fields of a result that hold the library's words, or results within it
_FIELDS = frozenset({"message", "verdict", "warnings", "reason", "reasons", "why", "notes", "note",
                     "fix", "refusal", "hint", "accelerometer", "gyroscope", "magnetometer",
                     "result", "plan"})


def worded(obj: Any) -> Any:
    """`obj` with every hint in its texts written as a flag (`flagged`), all else as it is.

    `obj` is a text (a `Notice` keeps its kind; its fix is worded too), a JSON document
    (its values, at any depth) or a result (a frozen dataclass: the fields that hold texts,
    and the results it holds, such as an IMU's two sensors).

    >>> from accelcal._hints import hinted
    >>> worded({"input": "a model=1.csv", "fit": {"warnings": [
    ...     hinted("or use ", Hint("model", "gain"))]}})
    {'input': 'a model=1.csv', 'fit': {'warnings': ['or use --model gain']}}
    """
    if isinstance(obj, Notice):
        return Notice(flagged(obj), obj.kind, flagged(obj.fix))
    if isinstance(obj, str):
        return flagged(obj)
    if isinstance(obj, dict):
        return {k: worded(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(worded(v) for v in obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        changes = {f.name: worded(getattr(obj, f.name))
                   for f in dataclasses.fields(obj) if f.name in _FIELDS}
        return dataclasses.replace(obj, **changes) if changes else obj
    return obj
