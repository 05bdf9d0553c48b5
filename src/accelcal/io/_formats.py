"""The input formats: one record per format, how it is recognised and what reads it.

`accelcal.io.read`, `accelcal.io.scan` and `accelcal.io.fileinfo.file_info` pick the
`InputFormat` of a path with `input_format` and call its functions; `accelcal.io.tables`
picks the source of a table (NPY, Parquet, text) with `table_format`; `accelcal.io._sniff`
names a file from the formats' signatures. Adding a format is adding one record to
`INPUT_FORMATS` (its device formats, to `accelcal.io.devices.FORMATS`), not a branch.

The functions are named as ``"module:function"`` entry points and imported when a file of
the format is read: the registry itself imports no reader but the device formats' suffixes
(``accelcal --help`` stays fast, pyulog and rosbags load only for a log), and no reader
module imports another's.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._errors import InputError
from .._hints import Hint, hinted
from .devices import DEVICE_SUFFIXES

ULOG_MAGIC = b"ULog\x01\x12\x35"

# the front door's keywords that pick or describe the samples, in the order they are checked
KEYWORDS: tuple[str, ...] = ("topic", "instance", "columns", "fs", "units")
_NOT_TAKEN = {  # why a keyword is refused by a format that takes none of it
    "topic": hinted(Hint("topic"), " applies to ROS bags and ULog logs, and this file is "
                    "neither: leave it out"),
    "instance": hinted(Hint("instance"), " applies to ULog logs (one of several sensors), "
                       "and this file is not one: leave it out"),
}


@dataclass(frozen=True)
class Signature:
    """The first bytes of a file of a format, and what `sniff` calls such a file."""

    magic: bytes
    label: str


@dataclass(frozen=True)
class InputFormat:
    """One input format: how a file is recognised as one, and the functions that read it.

    Attributes
    ----------
    name : str
        The format ("ulog", "ros bag", "device", "npy", "parquet", "text").
    kind : str
        The reader family `accelcal.io.fileinfo.file_info` states as ``input``
        ("ulog", "ros bag", "device", "table"): the formats of one kind share their
        functions.
    noun : str
        What a file of the format is called in messages ("ULog log").
    suffixes : tuple of str
        File name suffixes of the format (lower case).
    signatures : tuple of Signature
        First bytes that tell the format's files, with `sniff`'s label for each.
    by_name : bool
        A file with one of `suffixes` is this format whatever its first bytes (the reader
        judges its content: a device file's format, a damaged log); otherwise the
        signatures decide, and a file named as the format that does not start with one of
        them is refused.
    claims : callable, optional
        A recognition of its own, ``claims(path) -> bool``, which replaces `suffixes` and
        `signatures` for the choice of the format (a ROS 2 bag is a folder); the
        signatures still name the files for `sniff`.
    read, scan : str
        Entry points (``"module:function"``) of the whole-file reader and the chunked
        reader: ``read(path, **keywords)`` and ``scan(path, **keywords, chunk_size=...)``.
    info : str, optional
        Entry point of ``info(path) -> dict``, for formats that describe themselves
        (bags, logs); None: `file_info` describes the file from `scan`.
    source : str, optional
        For tables: entry point of ``source(path, columns) -> Source``, the table's layout.
    mag : str, optional
        Entry point of the magnetometer's reader, ``mag(path, **keywords) -> Recording``
        (`accelcal.io.read_mag`); None: the format's files are refused as magnetometers.
    takes : tuple of str
        The keywords of `KEYWORDS` the readers take (and ``chunk_size`` when `read` takes
        it; `scan` always does).
    allows : mapping of str to tuple
        Keywords not taken but accepted, unused, at these values (a log's units are m/s^2).
    refusals : mapping of str to str
        Why each keyword not taken is refused (default: `_NOT_TAKEN`'s reason, else that
        it does not apply to the format).
    chunk : int, optional
        The chunk size `scan` asks for when none is given (None: the reader's default).
    extra : str, optional
        The optional dependency group (``pip install 'accelcal[extra]'``) the readers need.
    """

    name: str
    kind: str
    noun: str
    read: str
    scan: str
    suffixes: tuple[str, ...] = ()
    signatures: tuple[Signature, ...] = ()
    by_name: bool = False
    claims: Callable[[Path], bool] | None = None
    info: str | None = None
    source: str | None = None
    mag: str | None = None
    takes: tuple[str, ...] = ()
    allows: Mapping[str, tuple[Any, ...]] = field(default_factory=dict)
    refusals: Mapping[str, str] = field(default_factory=dict)
    chunk: int | None = None
    extra: str | None = None

    def recognises(self, path: Path, head: Callable[[], bytes | None]) -> bool:
        """Whether `path` is of this format; `head()` gives its first bytes (None for what
        is not a regular file), read only when the signatures are needed."""
        if self.claims is not None:
            return self.claims(path)
        if self.by_name and path.suffix.lower() in self.suffixes:
            return True
        first = head() if self.signatures else None
        return first is not None and any(first.startswith(s.magic) for s in self.signatures)

    def keywords(self, path: Any, given: Mapping[str, Any]) -> dict[str, Any]:
        """The keywords of `given` (of `KEYWORDS`) this format's readers take, those given
        (not None: the readers' defaults stand for the others); the others refused with
        their reason when given, in the order of `KEYWORDS`."""
        out: dict[str, Any] = {}
        for key in KEYWORDS:
            value = given.get(key)
            if value is None:
                continue
            if key in self.takes:
                out[key] = value
            elif value not in self.allows.get(key, ()):
                why = self.refusals.get(key) or _NOT_TAKEN.get(key) or hinted(
                    Hint(key), f" does not apply to a {self.noun}: leave it out")
                raise InputError(f"{path}: " + why)
        return out

    def reader(self, *, whole: bool) -> Callable[..., Any]:
        """The whole-file reader (`whole`) or the chunked one, imported now."""
        return entry(self.read if whole else self.scan)


def entry(ref: str) -> Callable[..., Any]:
    """The function an entry point ``"module:function"`` names, imported now.

    >>> entry("accelcal.io.tables:read_table").__name__
    'read_table'
    """
    module, _, name = ref.partition(":")
    return getattr(importlib.import_module(module), name)  # type: ignore[no-any-return]


def _is_rosbag(path: Path) -> bool:
    from .rosbag import is_rosbag

    return is_rosbag(path)


_LOG_REFUSALS = {
    "columns": hinted(Hint("columns"), " applies to tables; a log names its topics (",
                      Hint("topic"), ")"),
    "fs": hinted("the log's timestamps give the sample rate; leave ", Hint("fs"), " out"),
    "units": "a log's accelerations are in m/s^2 by definition; give no raw units for it",
}
_TABLE = ("columns", "fs", "units", "chunk_size")
_TABLE_MAG = "accelcal.io:_read_table_mag"

INPUT_FORMATS: tuple[InputFormat, ...] = (
    InputFormat(
        "ulog", "ulog", "ULog log", "accelcal.io.ulog:read_ulog", "accelcal.io.ulog:scan_ulog",
        suffixes=(".ulg",), signatures=(Signature(ULOG_MAGIC, "a PX4 ULog log"),),
        by_name=True, info="accelcal.io.ulog:info_ulog", mag="accelcal.io.ulog:read_ulog_mag",
        takes=("topic", "instance"),
        allows={"units": ("m/s^2",)}, refusals=_LOG_REFUSALS, extra="robotics"),
    InputFormat(
        "ros bag", "ros bag", "ROS bag", "accelcal.io.rosbag:read_rosbag",
        "accelcal.io.rosbag:scan_rosbag", suffixes=(".bag", ".mcap", ".db3"),
        signatures=(Signature(b"#ROSBAG", "a ROS 1 bag"),
                    Signature(b"\x89MCAP", "a ROS 2 bag's MCAP file"),
                    Signature(b"SQLite format 3\x00",
                              "an SQLite database (a ROS 2 bag's .db3?)")),
        claims=_is_rosbag, info="accelcal.io.rosbag:info_rosbag",
        mag="accelcal.io.rosbag:read_rosbag_mag", takes=("topic",),
        allows={"units": ("m/s^2",)}, refusals=_LOG_REFUSALS, extra="robotics"),
    InputFormat(  # the suffixes of `accelcal.io.devices.FORMATS`, each told by its content
        "device", "device", "device file", "accelcal.io.devices:read_device",
        "accelcal.io.devices:scan_device", claims=lambda p: p.suffix.lower() in
        DEVICE_SUFFIXES, takes=("fs", "units", "chunk_size"),
        refusals={"columns": hinted(Hint("columns"), " applies to tables (CSV, Parquet), "
                                    "not to device files; leave it out")},
        extra="devices"),
    InputFormat(
        "npy", "table", "NPY array", "accelcal.io.tables:read_table",
        "accelcal.io.tables:scan_table", suffixes=(".npy",),
        signatures=(Signature(b"\x93NUMPY", "an NPY array"),),
        source="accelcal.io._npy:open_npy", mag=_TABLE_MAG, takes=_TABLE, chunk=250_000),
    InputFormat(
        "parquet", "table", "Parquet table", "accelcal.io.tables:read_table",
        "accelcal.io.tables:scan_table", suffixes=(".parquet", ".pq"),
        signatures=(Signature(b"PAR1", "a Parquet table"),),
        source="accelcal.io._parquet:open_parquet", mag=_TABLE_MAG, takes=_TABLE,
        chunk=250_000),
    InputFormat(  # the last: whatever no other format recognises is read as text
        "text", "table", "text table", "accelcal.io.tables:read_table",
        "accelcal.io.tables:scan_table", claims=lambda p: True,
        source="accelcal.io._text:open_text_file", mag=_TABLE_MAG, takes=_TABLE,
        chunk=250_000),
)
TEXT = INPUT_FORMATS[-1]
_TABLES = tuple(f for f in INPUT_FORMATS if f.kind == "table")


def input_format(path: str | Path) -> InputFormat:
    """The format of `path`: the first of `INPUT_FORMATS` that recognises it.

    At most the first bytes of a regular file are read; one that cannot be opened is
    refused as `accelcal.io.files.check_input_file` refuses it (one line naming the file).
    """
    p = Path(path)
    read: list[bytes | None] = []

    def head() -> bytes | None:
        if not read:
            read.append(_head(p))
        return read[0]

    return next(f for f in INPUT_FORMATS if f.recognises(p, head))


def _head(p: Path) -> bytes | None:
    """The first 16 bytes of `p` when it is a regular file, else None."""
    try:
        if not p.is_file():
            return None
        with p.open("rb") as f:
            return f.read(16)
    except (OSError, RuntimeError):  # a name too long, no permission: say which, in one line
        from .files import check_input_file

        check_input_file(p)
        raise


def table_format(path: Path, head: bytes) -> InputFormat:
    """The table format of `path` from its first bytes `head`: NPY or Parquet by their
    signature, else text; a file named as NPY or Parquet without its signature is refused."""
    for fmt in _TABLES:
        if fmt is not TEXT and fmt.recognises(path, lambda: head):
            return fmt
    if any(path.suffix.lower() in f.suffixes for f in _TABLES):
        raise InputError(f"{path}: not a valid {path.suffix} file (bad magic bytes); "
                         "re-export it")
    return TEXT
