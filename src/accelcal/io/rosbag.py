"""ROS bags as recordings: ``sensor_msgs/msg/Imu`` topics of ROS 1 ``.bag`` files and ROS 2
bags (a folder with ``metadata.yaml`` and ``.db3`` or ``.mcap`` storage), with rosbags.

What is read
------------
``sensor_msgs/msg/Imu``
    ``linear_acceleration`` -> ``acc`` (m/s^2), ``angular_velocity`` -> ``gyro`` (rad/s), as
    the message definition fixes them. A topic whose first message says it carries no
    angular rate (``angular_velocity_covariance[0] == -1``, the ROS convention) is read
    without ``gyro``. Orientation and the covariances are not kept.
``sensor_msgs/msg/MagneticField``
    Listed by `info_rosbag` and in ``metadata["magnetometer_topics"]``; read by
    `read_rosbag_mag` (``accelcal.io.read_mag``): ``magnetic_field`` (tesla, as the message
    definition fixes it) -> ``acc`` in uT, with the same times as an Imu topic's.

Time: ``header.stamp`` of each message where it is set (nonzero), else the time the message
was logged; seconds since 1970 (ROS time). ``metadata["time_source"]`` says which:
``"header.stamp"``, ``"log time"`` or ``"mixed"`` (counted on the first messages). ``fs`` is
one over the median spacing of the first `RATE_MESSAGES` messages' times.

Selection: a bag with one Imu topic is read without asking; with several, ``topic=`` names
one (the error lists them). A ROS 2 bag may be given as its folder, its ``metadata.yaml`` or
its storage file.

Reading and memory: messages are streamed and decoded into `Recording` chunks of
`chunk_size` samples, so memory does not grow with the bag's length. ROS 2 bags are read by
rosbags' AnyReader (messages in log-time order). ROS 1 bags are read record by record in file
order (the order they were recorded in), with the topics and counts from the bag's index:
rosbags' ROS 1 reader keeps an entry per message in memory (about 150 bytes each, 0.5 GB for
an hour of a 1 kHz IMU). Imu messages are read straight from their bytes once the first
message of each pass gives the same values as rosbags' own decoding (else every message is
decoded by rosbags).

Damage: a bag that cannot be opened by its index (a ROS 1 bag or an MCAP file without it:
the recorder was killed, or the copy is cut short) is read front to back up to the damage,
with a warning giving how much is lost; damage met inside an indexed bag ends the reading
there, with a warning giving how many of the messages the index lists were read. Nothing
readable is an `InputError`. A damaged sqlite3 database cannot be read in part: an
`InputError` says how to repair it.
"""

from __future__ import annotations

import contextlib
import itertools
import struct
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import AccelcalWarning, InputError, Notice
from .._hints import Hint, hinted, message_of
from ..recording import Recording, RecordingStream, concat
from . import _bagscan
from ._robotics import check_chunk_size, choices, library_version, need, rate_of

__all__ = [
    "IMU_TYPE",
    "MAG_TYPE",
    "RATE_MESSAGES",
    "info_rosbag",
    "is_rosbag",
    "read_rosbag",
    "read_rosbag_mag",
    "scan_rosbag",
]

IMU_TYPE = "sensor_msgs/msg/Imu"
MAG_TYPE = "sensor_msgs/msg/MagneticField"
#: The sample rate and the time source are taken from this many first messages.
RATE_MESSAGES = 2000

_KINDS = {IMU_TYPE: ("imu", "m/s^2, rad/s"), MAG_TYPE: ("magnetometer", "T")}
_HINT = "reading ROS bags"


@dataclass
class _Topic:
    name: str
    msgtype: str
    count: int | None  # messages (None when unknown)


@dataclass
class _Bag:
    """An opened bag: its topics, how it is read, and what damage was found."""

    path: Path  # what the user gave
    target: Path  # what is opened (a .bag file, a ROS 2 folder, an .mcap file)
    format: str
    topics: dict[str, _Topic] = field(default_factory=dict)
    sequential: bool = False  # read front to back by `_bagscan` (else by rosbags' AnyReader)
    span: tuple[int, int] | None = None  # first and last log time (ns), when the index says
    damage: str | None = None
    expected: dict[str, int] = field(default_factory=dict)  # metadata.yaml's counts

    def messages(self, topic: str, cut: list[str]) -> Iterator[tuple[int, bytes, Any]]:
        """(log time ns, raw message, its rosbags decoder ``f(raw, msgtype)``) of `topic`, in
        log order; a sentence about damage met on the way is appended to `cut`."""
        source = _scanned_messages if self.sequential else _indexed_messages
        return source(self, topic, cut)


# --------------------------------------------------------------------------------------
# public API


def is_rosbag(path: str | Path) -> bool:
    """True when `path` looks like a ROS bag: a ``.bag`` file, a ROS 2 bag folder (with a
    ``metadata.yaml``), or a ``.db3`` / ``.mcap`` file or ``metadata.yaml`` of one.

    >>> is_rosbag("flight.bag"), is_rosbag("flight.mcap"), is_rosbag("notes.csv")
    (True, True, False)
    """
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    if p.name == "metadata.yaml":
        return True
    return p.suffix.lower() in (".bag", ".mcap", ".db3")


def read_rosbag(path: str | Path, *, topic: str | None = None) -> Recording:
    """Read one Imu topic of a ROS bag into one `Recording`.

    Parameters
    ----------
    path : str or Path
        A ROS 1 ``.bag`` file or a ROS 2 bag (its folder, ``metadata.yaml`` or storage file).
    topic : str, optional
        The ``sensor_msgs/msg/Imu`` topic to read (``topic='/imu'``); needed only when the
        bag has more than one.

    Returns
    -------
    Recording
        ``acc`` (n, 3) float64 in m/s^2, ``gyro`` (n, 3) float64 in rad/s (None when the
        topic carries none), ``time`` (n,) float64 s since 1970.

    Raises
    ------
    InputError
        Not a bag, no such topic, a topic of another type, several Imu topics and no
        `topic`, or nothing readable.
    """
    parts = list(scan_rosbag(path, topic=topic, chunk_size=1 << 62))  # one chunk: no copy
    return parts[0] if len(parts) == 1 else concat(parts)


def scan_rosbag(
    path: str | Path, *, topic: str | None = None, chunk_size: int | None = None
) -> RecordingStream:
    """Open one Imu topic of a ROS bag as a `RecordingStream` (bounded memory).

    Parameters are those of `read_rosbag`, and `chunk_size` (samples per chunk, default
    250 000). The bag's index and its first `RATE_MESSAGES` messages are read here (for the
    rate); each pass over the stream reads the messages anew.
    """
    size = check_chunk_size(chunk_size)
    bag = _open(path)
    name = _choose(bag, topic)
    _warn_scanned(bag, name)
    fs, source, has_gyro = _first_messages(bag, name)
    meta = _metadata(bag, name, fs, source)
    if not has_gyro:
        meta["gyro_units"] = None

    def open_chunks() -> Iterator[Recording]:
        return _chunks(bag, name, size, fs, meta, has_gyro)

    return RecordingStream(open_chunks, fs=fs, units="m/s^2", metadata=meta,
                           n_samples=bag.topics[name].count)


_UT_PER_TESLA = 1e6


def read_rosbag_mag(path: str | Path, *, topic: str | None = None) -> Recording:
    """Read one ``sensor_msgs/msg/MagneticField`` topic of a ROS bag as a recording of
    the magnetometer alone.

    Parameters
    ----------
    path : str or Path
        A ROS 1 ``.bag`` file or a ROS 2 bag (its folder, ``metadata.yaml`` or storage file).
    topic : str, optional
        The MagneticField topic; needed only when the bag has more than one.

    Returns
    -------
    Recording
        ``acc`` (n, 3) float64 the field in uT (the messages' tesla times 10^6), ``time``
        (n,) s since 1970 (on the Imu topics' clock), ``metadata`` with ``sensor``
        "magnetometer", ``mag_units`` "uT", ``topic`` and ``time_source``.

    Raises
    ------
    InputError
        Not a bag, no MagneticField topic (or several and no `topic`), a topic of another
        type, or fewer than two messages with distinct times.
    """
    bag = _open(path)
    name = _choose(bag, topic, MAG_TYPE)
    _warn_scanned(bag, name)
    cut: list[str] = []
    rows = [(f[0] or log_ns, f[0] == 0, f[1], f[2], f[3])
            for log_ns, f in _fields(bag, name, cut, _MAG)]
    _warn_short(bag, name, len(rows), cut)
    data = np.array(rows, dtype=np.float64).reshape(-1, 5)
    time = np.array([r[0] for r in rows], dtype=np.int64) / 1e9
    fs = rate_of(time[:RATE_MESSAGES])
    if fs is None:
        raise InputError(hinted(f"{bag.path}: ", Hint("topic", name), ": cannot tell the "
                                "sample rate: fewer than two messages with distinct times "
                                f"({len(rows)} read)"))
    logged = data[:RATE_MESSAGES, 1].astype(bool)
    source = "log time" if logged.all() else "header.stamp" if not logged.any() else "mixed"
    meta = {**_metadata(bag, name, fs, source), "msgtype": MAG_TYPE, "sensor": "magnetometer",
            "mag_units": "uT"}
    meta.pop("gyro_units")
    return Recording(acc=data[:, 2:] * _UT_PER_TESLA, fs=fs, units="unknown", time=time,
                     metadata=meta)


def info_rosbag(path: str | Path) -> dict[str, Any]:
    """What a ROS bag holds for accelcal, as a JSON-ready dict.

    Keys: ``path``, ``format``, ``reader``, ``start`` (s since 1970) and ``span_s`` of the
    bag, ``topics`` (one entry per topic: ``name``, ``type``, ``kind`` ("imu",
    "magnetometer" or "other"), ``messages``, and for Imu and magnetometer topics
    ``rate_hz`` (from the first messages' log times) and ``units``), ``damage`` (text or
    None), ``default`` (the topic `read_rosbag` reads when given none, or None and why) and
    ``magnetometer`` (the same for `read_rosbag_mag`; None without a MagneticField topic).
    """
    bag = _open(path)
    rows = [_info_row(bag, t) for t in sorted(bag.topics.values(), key=lambda t: t.name)]
    try:
        default: dict[str, Any] = {"topic": _choose(bag, None), "why": "the only Imu topic"}
    except InputError as exc:
        default = {"topic": None, "why": message_of(exc)}
    mag: dict[str, Any] | None = None
    if any(t.msgtype == MAG_TYPE for t in bag.topics.values()):
        try:
            mag = {"topic": _choose(bag, None, MAG_TYPE), "why": "the only MagneticField "
                                                                 "topic"}
        except InputError as exc:
            mag = {"topic": None, "why": message_of(exc)}
    start, end = _span(bag)
    return {
        "path": str(bag.path),
        "format": bag.format,
        "reader": library_version("rosbags"),
        "start": start,
        "span_s": None if start is None or end is None else end - start,
        "topics": rows,
        "damage": bag.damage,
        "default": default,
        "magnetometer": mag,
    }


# --------------------------------------------------------------------------------------
# opening


def _target(p: Path) -> Path:
    """The path rosbags opens for what the user gave."""
    if not p.exists():
        raise InputError(f"{p}: no such file or folder")
    if p.is_dir():
        if not (p / "metadata.yaml").is_file():
            raise InputError(f"{p}: is a folder without metadata.yaml, not a ROS 2 bag; give "
                             "a ROS 2 bag folder or a ROS 1 .bag file")
        return p
    if p.name == "metadata.yaml" or (
        p.suffix.lower() in (".db3", ".mcap") and (p.parent / "metadata.yaml").is_file()
    ):
        return p.parent
    return p


def _storage_files(target: Path) -> list[Path]:
    if target.is_dir():
        return sorted(f for f in target.iterdir() if f.suffix.lower() in (".db3", ".mcap"))
    return [target]


def _format(target: Path) -> str:
    if target.is_file() and target.suffix.lower() == ".bag":
        return "ROS 1 bag"
    kinds = {f.suffix.lower() for f in _storage_files(target)}
    storage = "mcap" if ".mcap" in kinds else "sqlite3" if ".db3" in kinds else "unknown"
    return f"ROS 2 bag ({storage})"


def _open(path: str | Path) -> _Bag:
    p = Path(path)
    target = _target(p)
    highlevel = need("rosbags.highlevel", _HINT)
    _check_metadata(target)
    bag = _Bag(p, target, _format(target), expected=_expected_counts(target))
    if target.is_file() and _bagscan.kind_of(target) == "ros1":
        return _open_ros1(bag)
    try:
        with highlevel.AnyReader([target]) as reader:
            for name, info in reader.topics.items():
                bag.topics[name] = _Topic(name, info.msgtype or "", int(info.msgcount))
        return bag
    except Exception as exc:  # AnyReaderError, and what a damaged bag makes rosbags raise
        reason = str(exc).rstrip(".") or type(exc).__name__
    return _open_scanned(bag, reason)


def _open_ros1(bag: _Bag) -> _Bag:
    """A ROS 1 bag: topics and counts from its index, messages read front to back (rosbags'
    ROS 1 reader holds an entry per message in memory, about 150 bytes each)."""
    index = _bagscan.ros1_index(bag.target)
    if index is None:
        return _open_scanned(bag, "its index is missing or damaged: the recorder was stopped "
                                  "before writing it, or the copy is cut short")
    bag.sequential = True
    for conn, (name, msgtype, _) in index.topics.items():
        known = bag.topics.get(name)
        count = index.counts.get(conn, 0) + (known.count or 0 if known else 0)
        bag.topics[name] = _Topic(name, known.msgtype if known else msgtype, count)
    if index.start is not None and index.end is not None:
        bag.span = (index.start, index.end)
    return bag


def _open_scanned(bag: _Bag, reason: str) -> _Bag:
    """The bag read front to back (`_bagscan`), when rosbags cannot open it."""
    files = [f for f in _storage_files(bag.target) if f.is_file()]
    kinds = [_bagscan.kind_of(f) for f in files]
    if len(files) != 1 or kinds[0] is None:
        hint = (" (a damaged sqlite3 database: `sqlite3 FILE.db3 .recover | sqlite3 "
                "fixed.db3` may repair it)" if any(f.suffix == ".db3" for f in files) else "")
        raise InputError(f"{bag.path}: cannot read the bag: {' '.join(reason.split())}{hint}")
    bag.sequential, bag.target = True, files[0]
    counts: dict[str, int] = {}
    types: dict[Any, tuple[str, str]] = {}
    end: tuple[Any, ...] = ("end", 0, 0, 0)
    for event in _bagscan.scan(bag.target):
        if event[0] == "topic":
            types[event[1]] = (event[2], event[3])
        elif event[0] == "message" and event[1] in types:
            counts[types[event[1]][0]] = counts.get(types[event[1]][0], 0) + 1
        else:
            end = event
    for name, msgtype in types.values():
        bag.topics[name] = _Topic(name, msgtype, counts.get(name, 0))
    if not any(counts.values()):
        raise InputError(f"{bag.path}: cannot read the bag ({reason}) and no whole message "
                         "was found reading it from the start: nothing is readable")
    bag.damage = _scan_damage(reason, *end[1:])
    return bag


def _scan_damage(reason: str, good: int, size: int, index_pos: int) -> str:
    text = f"rosbags cannot open it ({reason}); it was read from the start"
    if index_pos > good:
        lost = index_pos - good
        return text + (f" up to byte {good}: about {lost} bytes ({lost / index_pos:.0%}) of "
                       "its data are lost")
    if size > good:
        return text + (f" up to byte {good} of {size} (and the whole messages of the record "
                       "cut there): the rest is damaged or cut short")
    return text + " (all of it: only its index is missing)"


def _check_metadata(target: Path) -> None:
    """A ROS 2 bag's metadata.yaml that is not YAML is named as the damage (rosbags would
    blame the database beside it, in many lines of the YAML parser's)."""
    meta = target / "metadata.yaml"
    if not (target.is_dir() and meta.is_file()):
        return
    from ruamel.yaml import YAML

    try:
        YAML(typ="safe").load(meta.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        where = "is not UTF-8 text"
    except Exception as exc:  # ruamel's YAMLError and what a parser can raise on junk
        mark = getattr(exc, "problem_mark", None)
        problem = " ".join(str(getattr(exc, "problem", None) or exc).split())[:80]
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        where = f"is not valid YAML ({problem}{at})"
    else:
        return
    raise InputError(f"{meta}: {where}; the ROS 2 bag {target} cannot be opened without "
                     "it: restore it from the bag's original, or rebuild it from the storage "
                     f"file with `ros2 bag reindex {target}`")


def _expected_counts(target: Path) -> dict[str, int]:
    """Messages per topic that a ROS 2 bag's metadata.yaml lists (empty when unreadable)."""
    meta = target / "metadata.yaml" if target.is_dir() else None
    if meta is None or not meta.is_file():
        return {}
    try:
        from ruamel.yaml import YAML

        doc = YAML(typ="safe").load(meta.read_text(encoding="utf-8"))
        rows = doc["rosbag2_bagfile_information"]["topics_with_message_count"]
        return {r["topic_metadata"]["name"]: int(r["message_count"]) for r in rows}
    except Exception:  # an unreadable metadata.yaml only loses the comparison
        return {}


# --------------------------------------------------------------------------------------
# selection


def _listing(bag: _Bag) -> str:
    if not bag.topics:
        return "no topics"
    return ", ".join(f"{t.name!r} ({t.msgtype})" for t in sorted(bag.topics.values(),
                                                                   key=lambda t: t.name))


def _choose(bag: _Bag, topic: str | None, want: str = IMU_TYPE) -> str:
    """The topic of type `want` (Imu, or MagneticField) to read, or an `InputError` naming
    what the bag holds."""
    imu = sorted(t.name for t in bag.topics.values() if t.msgtype == want)
    if topic is None:
        if len(imu) == 1:
            return imu[0]
        if not imu:
            raise InputError(f"{bag.path}: no {want} topic in the bag; it holds "
                             f"{_listing(bag)}; accelcal reads {want} topics")
        raise InputError(hinted(f"{bag.path}: {len(imu)} {want} topics: {choices(imu)}; "
                                "choose one with ", Hint("topic", imu[0])))
    if topic not in bag.topics and "/" + topic.lstrip("/") in bag.topics:
        topic = "/" + topic.lstrip("/")
    if topic not in bag.topics:
        raise InputError(hinted(f"{bag.path}: no topic ", Hint("topic", topic),
                                f" in the bag; it holds {_listing(bag)}"))
    msgtype = bag.topics[topic].msgtype
    if msgtype != want:
        there = f"this bag's: {choices(imu)}" if imu else "this bag has none"
        raise InputError(hinted(f"{bag.path}: ", Hint("topic", topic), f" holds {msgtype}; "
                                f"accelcal reads {want} topics ({there})"))
    if bag.topics[topic].count == 0:
        raise InputError(hinted(f"{bag.path}: ", Hint("topic", topic), " has no messages"))
    return topic


# --------------------------------------------------------------------------------------
# messages: (log time, raw bytes, the rosbags decoder), then the fields accelcal keeps

#: The fields of one Imu message accelcal keeps, in this order: header stamp (ns, 0 when
#: unset), angular_velocity x, y, z, angular_velocity_covariance[0], linear_acceleration
#: x, y, z, linear_acceleration_covariance[0].
Fields = tuple[int, float, float, float, float, float, float, float, float]

# After the header, an Imu is orientation (4 doubles), its covariance (9), angular_velocity
# (3), its covariance (9), linear_acceleration (3), its covariance (9): the same layout in
# ROS 1 (packed) and CDR (doubles aligned to 8 from the start of the payload).
_TAIL = struct.Struct("<3dd64x3dd")
_TAIL_AT = 4 * 8 + 9 * 8  # bytes from the end of the header to angular_velocity
_ROS1_HEAD = struct.Struct("<IIII")  # seq, stamp sec, nsec, frame_id length
_CDR_HEAD = struct.Struct("<iII")  # stamp sec, nanosec, frame_id length (with its NUL)


def _fast_ros1(raw: bytes) -> Fields:
    _, sec, nsec, n = _ROS1_HEAD.unpack_from(raw, 0)
    return (sec * 1_000_000_000 + nsec, *_TAIL.unpack_from(raw, 16 + n + _TAIL_AT))


def _fast_cdr(raw: bytes) -> Fields:
    sec, nsec, n = _CDR_HEAD.unpack_from(raw, 4)
    body = (12 + n + 7) & ~7  # offsets count from the end of the 4-byte encapsulation
    return (sec * 1_000_000_000 + nsec, *_TAIL.unpack_from(raw, 4 + body + _TAIL_AT))


def _fields_of(msg: Any) -> Fields:
    stamp = msg.header.stamp
    w, a = msg.angular_velocity, msg.linear_acceleration
    return (int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec), float(w.x), float(w.y),
            float(w.z), float(msg.angular_velocity_covariance[0]), float(a.x), float(a.y),
            float(a.z), float(msg.linear_acceleration_covariance[0]))


@dataclass(frozen=True)
class _Codec:
    """How the fields accelcal keeps of one message type are read: straight from a ROS 1
    message's bytes, from a CDR message's, and from rosbags' decoded message."""

    msgtype: str
    ros1: Any
    cdr: Any
    decoded: Any


_IMU = _Codec(IMU_TYPE, _fast_ros1, _fast_cdr, _fields_of)

#: The fields of one MagneticField message accelcal keeps: header stamp (ns, 0 when unset),
#: magnetic_field x, y, z (tesla). After the header: magnetic_field (3 doubles), then its
#: covariance (9).
MagFields = tuple[int, float, float, float]
_FIELD = struct.Struct("<3d")


def _mag_ros1(raw: bytes) -> MagFields:
    _, sec, nsec, n = _ROS1_HEAD.unpack_from(raw, 0)
    return (sec * 1_000_000_000 + nsec, *_FIELD.unpack_from(raw, 16 + n))


def _mag_cdr(raw: bytes) -> MagFields:
    sec, nsec, n = _CDR_HEAD.unpack_from(raw, 4)
    return (sec * 1_000_000_000 + nsec, *_FIELD.unpack_from(raw, 4 + ((12 + n + 7) & ~7)))


def _mag_fields_of(msg: Any) -> MagFields:
    stamp, b = msg.header.stamp, msg.magnetic_field
    return (int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec), float(b.x), float(b.y),
            float(b.z))


_MAG = _Codec(MAG_TYPE, _mag_ros1, _mag_cdr, _mag_fields_of)


def _decoded(messages: Iterator[tuple[int, bytes, Any]], ros1: bool, codec: _Codec = _IMU
             ) -> Iterator[tuple[int, Any]]:
    """(log time, fields) of raw messages: read straight from the bytes (fast) once the
    first message's bytes give what rosbags decodes from them, else by rosbags."""
    fast = codec.ros1 if ros1 else codec.cdr
    use_fast = False
    for i, (log_ns, raw, decode) in enumerate(messages):
        if use_fast:
            try:
                yield log_ns, fast(raw)
                continue
            except struct.error:  # a message of another layout: rosbags decodes it
                pass
        fields = codec.decoded(decode(raw, codec.msgtype))
        if i == 0 and (ros1 or raw[:2] == b"\x00\x01"):  # ROS 1, or little-endian CDR
            with contextlib.suppress(struct.error):
                use_fast = fast(raw) == fields
        yield log_ns, fields


def _indexed_messages(bag: _Bag, topic: str, cut: list[str]
                      ) -> Iterator[tuple[int, bytes, Any]]:
    highlevel = need("rosbags.highlevel", _HINT)
    n = 0
    with highlevel.AnyReader([bag.target]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        try:
            for _, log_ns, raw in reader.messages(connections=conns):
                n += 1
                yield log_ns, raw, reader.deserialize
        except Exception as exc:  # damage inside the indexed data: `_chunks` says how much
            cut.append(f"the bag is damaged ({str(exc).rstrip('.') or type(exc).__name__})")


def _scanned_messages(bag: _Bag, topic: str, cut: list[str]
                      ) -> Iterator[tuple[int, bytes, Any]]:
    keys: set[Any] = set()
    decode: Any = None
    for event in _bagscan.scan(bag.target):
        if event[0] == "topic" and event[2] == topic:
            keys.add(event[1])
            decode = decode or _decoder(bag.target, event[4], bag.topics[topic].msgtype)
        elif event[0] == "message" and event[1] in keys:
            yield event[2], event[3], decode


def _decoder(target: Path, definition: str, msgtype: str = IMU_TYPE) -> Any:
    """The deserializer of a bag read front to back: a ROS 1 bag's own message definition
    (as rosbags' AnyReader uses it), the standard ROS 2 types for MCAP."""
    typesys = need("rosbags.typesys", _HINT)
    if _bagscan.kind_of(target) != "ros1":
        return typesys.get_typestore(typesys.Stores.LATEST).deserialize_cdr
    store = typesys.get_typestore(typesys.Stores.EMPTY)
    try:
        store.register(typesys.get_types_from_msg(definition, msgtype))
    except Exception:  # no usable definition in the bag: ROS 1's standard one
        store = typesys.get_typestore(typesys.Stores.ROS1_NOETIC)
    return store.deserialize_ros1


def _fields(bag: _Bag, topic: str, cut: list[str], codec: _Codec = _IMU
            ) -> Iterator[tuple[int, Any]]:
    """(log time ns, `Fields`, or `MagFields` with `_MAG`) of each message of `topic`;
    messages that do not decode are skipped and counted in `cut`."""
    ros1 = bag.format == "ROS 1 bag"
    bad = 0
    messages = bag.messages(topic, cut)
    while True:
        try:
            yield from _decoded(messages, ros1, codec)
            break
        except Exception:  # one message that does not decode: skipped, the rest read on
            bad += 1
    if bad:
        cut.append(f"{bad} messages on {topic!r} did not decode as {codec.msgtype} and were "
                   "skipped")


def _first_messages(bag: _Bag, topic: str) -> tuple[float, str, bool]:
    """(fs, time source, has gyro) from the first `RATE_MESSAGES` messages of `topic`."""
    stamps, logged = [], []
    has_gyro = True
    cut: list[str] = []
    with contextlib.closing(_fields(bag, topic, cut)) as messages:
        for i, (log_ns, f) in enumerate(itertools.islice(messages, RATE_MESSAGES)):
            if i == 0:
                _check_first(bag, topic, f)
                has_gyro = f[4] != -1.0
            stamps.append(f[0] or log_ns)
            logged.append(f[0] == 0)
    fs = rate_of(np.asarray(stamps, dtype=np.int64) / 1e9)
    if fs is None:
        raise InputError(hinted(f"{bag.path}: ", Hint("topic", topic), ": cannot tell the "
                                "sample rate: fewer than two messages with distinct times "
                                f"({len(stamps)} read)"))
    source = "log time" if all(logged) else "header.stamp" if not any(logged) else "mixed"
    return fs, source, has_gyro


def _check_first(bag: _Bag, topic: str, f: Fields) -> None:
    if f[8] == -1.0:
        raise InputError(hinted(f"{bag.path}: ", Hint("topic", topic), " says its messages "
                                "carry no linear acceleration "
                                "(linear_acceleration_covariance[0] is -1); choose the "
                                "accelerometer's topic"))


def _chunks(
    bag: _Bag, topic: str, size: int, fs: float, meta: dict[str, Any], has_gyro: bool
) -> Iterator[Recording]:
    """The messages of `topic` decoded into recordings of `size` samples, each filled into
    arrays allocated once per chunk (sized by the messages the index counts)."""
    # an Imu message takes 300 bytes or more (64 when compressed): a count from a damaged
    # index cannot make the first chunk larger than the bag could hold
    held = sum(f.stat().st_size for f in _storage_files(bag.target) if f.is_file()) // 64
    expected = min(bag.topics[topic].count or size, held + 1)
    start, k = 0, 0
    cut: list[str] = []

    def buffers(n: int) -> tuple[np.ndarray, np.ndarray]:
        return np.empty(n, dtype=np.int64), np.empty((n, 9))

    def emit() -> Recording:
        return Recording(
            acc=values[:k, 5:8].copy(),
            fs=fs,
            units="m/s^2",
            time=times[:k] / 1e9,
            metadata={**meta, "chunk_start": start},
            gyro=values[:k, 1:4].copy() if has_gyro else None,
        )

    times, values = buffers(max(1, min(size, expected)))
    for log_ns, f in _fields(bag, topic, cut):
        if k == len(times):  # more messages than the index counted
            more = buffers(min(size, 2 * k) - k)
            times, values = np.concatenate([times, more[0]]), np.concatenate([values, more[1]])
        times[k] = f[0] or log_ns
        values[k] = f
        k += 1
        if k == size:
            yield emit()
            start, k = start + k, 0
            times, values = buffers(max(1, min(size, expected - start)))
    if k:
        yield emit()
    _warn_short(bag, topic, start + k, cut)


def _warn_short(bag: _Bag, topic: str, n: int, cut: list[str]) -> None:
    """One warning for damage met while reading (`cut`) and messages the index lists that
    could not be read."""
    count = bag.topics[topic].count or 0
    if n < count:
        lost = count - n
        cut.append(f"{n} of the {count} messages on {topic!r} were read; the last {lost} "
                   f"({lost / count:.0%}) could not be (the bag is damaged there)")
    if cut:
        warnings.warn(Notice(f"{bag.path}: {'; '.join(cut)}", kind="damaged",
                             fix="copy the bag again, or reindex it (rosbag reindex, "
                                 "ros2 bag reindex)"), AccelcalWarning, stacklevel=3)


def _warn_scanned(bag: _Bag, topic: str) -> None:
    if bag.damage is None:
        return
    read = bag.topics[topic].count or 0
    expected = bag.expected.get(topic)
    tail = ""
    if expected is not None and expected > read:
        tail = (f"; metadata.yaml lists {expected} messages on {topic!r}: {expected - read} "
                f"({(expected - read) / expected:.0%}) are lost")
    warnings.warn(Notice(f"{bag.path}: {bag.damage}; {read} messages on {topic!r} read{tail}",
                         kind="damaged", fix="copy the bag again, or reindex it"),
                  AccelcalWarning, stacklevel=3)


# --------------------------------------------------------------------------------------
# metadata and info


def _metadata(bag: _Bag, topic: str, fs: float, source: str) -> dict[str, Any]:
    return {
        "path": str(bag.path),
        "format": bag.format,
        "reader": library_version("rosbags"),
        "topic": topic,
        "msgtype": IMU_TYPE,
        "gyro_units": "rad/s",
        "time_source": source,
        "time_reference": "s since 1970 (ROS time)",
        "sample_rate": fs,
        "magnetometer_topics": sorted(t.name for t in bag.topics.values()
                                      if t.msgtype == MAG_TYPE),
        "damage": bag.damage,
    }


def _log_rate(bag: _Bag, topic: str) -> float | None:
    cut: list[str] = []
    with contextlib.closing(_raw_times(bag, topic, cut)) as times:
        first = np.fromiter(itertools.islice(times, RATE_MESSAGES), dtype=np.int64)
    return rate_of(first / 1e9)


def _raw_times(bag: _Bag, topic: str, cut: list[str]) -> Iterator[int]:
    """Log times (ns) of `topic`'s messages, without decoding them."""
    if bag.sequential:
        keys: set[Any] = set()
        for event in _bagscan.scan(bag.target):
            if event[0] == "topic" and event[2] == topic:
                keys.add(event[1])
            elif event[0] == "message" and event[1] in keys:
                yield event[2]
        return
    highlevel = need("rosbags.highlevel", _HINT)
    with highlevel.AnyReader([bag.target]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        with contextlib.suppress(Exception):  # damage: the times up to it
            for _, log_ns, _ in reader.messages(connections=conns):
                yield log_ns


def _info_row(bag: _Bag, t: _Topic) -> dict[str, Any]:
    kind, units = _KINDS.get(t.msgtype, ("other", None))
    row: dict[str, Any] = {"name": t.name, "type": t.msgtype, "kind": kind, "messages": t.count}
    if kind != "other":
        row["rate_hz"] = _log_rate(bag, t.name) if t.count else None
        row["units"] = units
    return row


def _span(bag: _Bag) -> tuple[float | None, float | None]:
    """(first, last) log time of the bag, s since 1970 (None when it has no messages)."""
    if bag.span is not None:
        return bag.span[0] / 1e9, bag.span[1] / 1e9
    if not bag.sequential:
        highlevel = need("rosbags.highlevel", _HINT)
        with highlevel.AnyReader([bag.target]) as reader:
            if not reader.message_count:
                return None, None
            return reader.start_time / 1e9, (reader.end_time - 1) / 1e9
    low, high = None, None
    for e in _bagscan.scan(bag.target):
        if e[0] == "message":
            low = e[2] if low is None else min(low, e[2])
            high = e[2] if high is None else max(high, e[2])
    return (None, None) if low is None or high is None else (low / 1e9, high / 1e9)
