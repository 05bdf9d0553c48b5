"""What a file is, from its first bytes: a recording, a calibration or a GGIR table.

A command given one file where it expects another (``accelcal apply rec.gt3x cal.json``,
``accelcal calibrate cal.json``) should say what was given, not what the wrong parser
stumbled on ("not a UTF-8 text file", "CSV parse error"). `sniff` recognises the files
accelcal reads and writes by content, whatever their names.
"""

from __future__ import annotations

import csv
import zipfile
from dataclasses import dataclass
from pathlib import Path

from ._columns import column_role
from ._formats import INPUT_FORMATS
from ._source import is_number
from .devices import FORMATS

__all__ = ["Sniffed", "sniff", "sniff_text"]

_HEAD = 1 << 16  # bytes looked at
_BINARY = (  # magic bytes -> what the file is: the input formats' signatures, and gzip
    *((s.magic, "recording", s.label) for f in INPUT_FORMATS for s in f.signatures),
    (b"\x1f\x8b", "compressed", "a gzip-compressed file"),
)


@dataclass(frozen=True)
class Sniffed:
    """What a file holds: `kind` ``"recording"``, ``"calibration"``, ``"ggir"`` (GGIR's
    coefficient table), ``"json"`` (another JSON document), ``"compressed"`` or
    ``"unknown"``, and a `label` for messages ("an accelcal calibration")."""

    kind: str
    label: str


UNKNOWN = Sniffed("unknown", "a file of unknown content")


def sniff(path: str | Path) -> Sniffed:
    """What the file at `path` holds, judged from its first 64 kB (`UNKNOWN` when it
    cannot be read or told).

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = Path(d) / "cal.csv"
    ...     _ = p.write_text('{"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}')
    ...     sniff(p).label
    'an accelcal calibration'
    """
    p = Path(path)
    try:
        with p.open("rb") as f:
            head = f.read(_HEAD)
    except OSError:
        return UNKNOWN
    for fmt in FORMATS:
        if fmt.magic(head[:1024]):
            return _device(p, fmt.name, fmt.label)
    for magic, kind, label in _BINARY:
        if head.startswith(magic):
            return Sniffed(kind, label)
    if b"\x00" in head:
        return Sniffed("unknown", "a binary file")
    return sniff_text(head)


def _device(p: Path, name: str, label: str) -> Sniffed:
    if name != "actigraph":
        article = "an" if label[0] in "AEIOU" else "a"
        return Sniffed("recording", f"a recording ({article} {label} file)")
    try:  # a zip: ActiGraph's when it holds info.txt
        with zipfile.ZipFile(p) as z:
            names = set(z.namelist())
    except (zipfile.BadZipFile, OSError, ValueError):
        return Sniffed("recording", "a recording (an ActiGraph file, damaged)")
    if "info.txt" in names:
        return Sniffed("recording", "a recording (an ActiGraph .gt3x/.agdc file)")
    return Sniffed("unknown", "a zip archive")


def sniff_text(head: bytes) -> Sniffed:
    """What a text file holds, from its first bytes `head`.

    >>> sniff_text(b'filename,scale.x,scale.y,scale.z,offset.x\\n').kind
    'ggir'
    >>> sniff_text(b'time,x (g),y (g),z (g)\\n0,0,0,1\\n').label
    'a recording (a table with x, y, z columns)'
    """
    text = head.decode("utf-8", errors="replace").lstrip("\ufeff \t\r\n")
    if text.startswith("{"):
        if '"accelcal-calibration"' in text or '"matrix"' in text:
            return Sniffed("calibration", "an accelcal calibration")
        return Sniffed("json", "a JSON file")
    if text.startswith("["):
        return Sniffed("json", "a JSON file")
    lines = [ln for ln in text.splitlines()[:50] if ln.strip() and not ln.startswith("#")]
    if not lines:
        return UNKNOWN
    names = _fields(lines[0])
    if {"filename", "scale.x", "offset.x"} <= {n.strip() for n in names}:
        return Sniffed("ggir", "a GGIR coefficient table")
    roles = {column_role(n) for n in names}
    if {"x", "y", "z"} <= roles:
        return Sniffed("recording", "a recording (a table with x, y, z columns)")
    if len(lines) > 1 and len(names) >= 3 and all(is_number(n) for n in names):
        return Sniffed("recording", "a recording (a table of numbers)")
    return UNKNOWN


def _fields(line: str) -> list[str]:
    sep = next((c for c in (",", "\t", ";") if c in line), None)
    if sep is None:
        return line.split()
    return next(csv.reader([line], delimiter=sep), [])
