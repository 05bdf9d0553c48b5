"""Bags read front to back without their index: what `accelcal.io.rosbag` falls back on
when rosbags cannot open a damaged bag (a recorder killed before it wrote the index, a copy
cut short).

A ROS 1 bag is a sequence of records (connection, message data, chunks of both, then the
index); an MCAP file a sequence of opcode-tagged records (schema, channel, message, chunks of
these, then the summary). Both are read record by record up to the first that is incomplete
or malformed; a chunk cut short gives the records it holds whole. `scan` yields

- ``("topic", key, topic, msgtype, definition)`` for each connection / channel (msgtype as
  rosbags names it, ``sensor_msgs/msg/Imu``; the ROS 1 message definition text, "" for
  MCAP), before its first message;
- ``("message", key, log_time_ns, raw_bytes)`` for each message;

and finally ``("end", bytes_read, file_size, index_pos)``, where `index_pos` is the size the
ROS 1 bag header announced for its data (0 when unknown).
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

ROS1_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"

Event = tuple[Any, ...]

#: A record longer than this is taken for damage (a length field gone wrong), not read.
MAX_RECORD = 1 << 30

_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")


def kind_of(path: Path) -> str | None:
    """``"ros1"``, ``"mcap"`` or None from the file's first bytes."""
    with path.open("rb") as f:
        head = f.read(13)
    if head.startswith(ROS1_MAGIC):
        return "ros1"
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    return None


def scan(path: Path) -> Iterator[Event]:
    """The events of `path` (a ROS 1 bag or an MCAP file) up to the first damage."""
    kind = kind_of(path)
    size = path.stat().st_size
    with path.open("rb") as f:
        if kind == "ros1":
            yield from _ros1(f, size)
        elif kind == "mcap":
            yield from _mcap(f, size)
        else:
            yield ("end", 0, size, 0)


# --------------------------------------------------------------------------------------
# partial decompression (a chunk cut short still gives its first records)


def _partial(compression: str) -> Callable[[bytes], bytes] | None:
    if compression in ("", "none"):
        return lambda data: data
    if compression == "bz2":
        return bz2.BZ2Decompressor().decompress
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.LZ4FrameDecompressor().decompress
    if compression == "zstd":
        try:
            from compression import zstd  # type: ignore[import-not-found]
        except ImportError:
            from backports import zstd  # type: ignore[import-not-found,no-redef]
        return zstd.ZstdDecompressor().decompress
    return None


def _inflate(compression: str, data: bytes) -> bytes:
    decompress = _partial(compression)
    if decompress is None:
        return b""
    try:
        return decompress(data)
    except Exception:  # damaged compressed data: nothing of this chunk is usable
        return b""


# --------------------------------------------------------------------------------------
# ROS 1


def _ros1_fields(header: bytes) -> dict[str, bytes] | None:
    fields: dict[str, bytes] = {}
    pos = 0
    while pos + 4 <= len(header):
        (n,) = _U32.unpack_from(header, pos)
        item = header[pos + 4 : pos + 4 + n]
        if len(item) < n or b"=" not in item:
            return None
        name, _, value = item.partition(b"=")
        fields[name.decode("latin-1")] = value
        pos += 4 + n
    return fields if pos == len(header) else None


def _ros1_records(buf: bytes, used: list[int]) -> Iterator[tuple[dict[str, bytes], bytes]]:
    """The whole records in `buf` (a chunk's records), stopping at an incomplete one;
    ``used[0]`` follows the bytes of `buf` consumed."""
    pos = 0
    while pos + 4 <= len(buf):
        (hlen,) = _U32.unpack_from(buf, pos)
        if pos + 8 + hlen > len(buf):
            return
        fields = _ros1_fields(buf[pos + 4 : pos + 4 + hlen])
        (dlen,) = _U32.unpack_from(buf, pos + 4 + hlen)
        start = pos + 8 + hlen
        if fields is None or start + dlen > len(buf):
            return
        yield fields, buf[start : start + dlen]
        pos = used[0] = start + dlen


def _ros1_event(fields: dict[str, bytes], data: bytes) -> Event | None:
    try:
        return _ros1_event_of(fields, data)
    except (KeyError, struct.error):  # a record without its fields: skipped
        return None


def _ros1_event_of(fields: dict[str, bytes], data: bytes) -> Event | None:
    op = fields.get("op", b"\xff")[:1]
    if op == b"\x07":  # connection
        info = _ros1_fields(data) or {}
        msgtype = info.get("type", b"").decode("utf-8", "replace")
        if "/" in msgtype and "/msg/" not in msgtype:
            pkg, _, name = msgtype.partition("/")
            msgtype = f"{pkg}/msg/{name}"
        return ("topic", _U32.unpack(fields["conn"])[0],
                fields.get("topic", b"").decode("utf-8", "replace"), msgtype,
                info.get("message_definition", b"").decode("utf-8", "replace"))
    if op == b"\x02":  # message data
        return ("message", _U32.unpack(fields["conn"])[0], _ns(fields["time"]), data)
    return None


def _ros1_record(f: BinaryIO) -> tuple[dict[str, bytes], bytes, int, int] | None:
    """The next record of a ROS 1 bag: (fields, data, data length announced, header
    length); `data` is shorter than announced when the file ends inside it. None at the end
    of the file or at a malformed record."""
    head = f.read(4)
    if len(head) < 4:
        return None
    (hlen,) = _U32.unpack(head)
    if hlen > MAX_RECORD:
        return None
    header = f.read(hlen)
    fields = _ros1_fields(header) if len(header) == hlen else None
    dhead = f.read(4)
    if fields is None or len(dhead) < 4:
        return None
    (dlen,) = _U32.unpack(dhead)
    if dlen > MAX_RECORD:
        return None
    return fields, f.read(dlen), dlen, hlen


def _ros1(f: BinaryIO, size: int) -> Iterator[Event]:
    f.seek(len(ROS1_MAGIC))
    good = f.tell()
    index_pos = 0
    while (record := _ros1_record(f)) is not None:
        fields, data, dlen, hlen = record
        op = fields.get("op", b"")[:1]
        if op == b"\x03" and "index_pos" in fields:  # the bag header
            (index_pos,) = _U64.unpack(fields["index_pos"])
        if op == b"\x05":  # a chunk: its records (those whole, when it is cut)
            compression = fields.get("compression", b"none").decode("latin-1")
            inflated, used = _inflate(compression, data), [0]
            for inner in _ros1_records(inflated, used):
                event = _ros1_event(*inner)
                if event is not None:
                    yield event
            if len(data) < dlen and inflated:  # the part of the cut chunk that was read
                good += 8 + hlen + round(len(data) * used[0] / len(inflated))
        elif len(data) == dlen:
            event = _ros1_event(fields, data)
            if event is not None:
                yield event
        if len(data) < dlen:
            break
        good = f.tell()
    yield ("end", good, size, index_pos)


@dataclass
class Ros1Index:
    """What the index at the end of a ROS 1 bag lists: per connection its (topic, msgtype,
    definition) and message count, and the log time span (ns) of its chunks."""

    topics: dict[int, tuple[str, str, str]]
    counts: dict[int, int]
    start: int | None
    end: int | None


def ros1_index(path: Path) -> Ros1Index | None:
    """The index of a ROS 1 bag (its connection and chunk-info records), read without the
    messages; None when the bag has no whole index (then read it with `scan`)."""
    size = path.stat().st_size
    with path.open("rb") as f:
        if f.read(len(ROS1_MAGIC)) != ROS1_MAGIC:
            return None
        record = _ros1_record(f)
        if record is None or record[0].get("op", b"")[:1] != b"\x03":
            return None
        try:
            fields = record[0]
            (index_pos,) = _U64.unpack(fields["index_pos"])
            (n_conns,) = _U32.unpack(fields["conn_count"])
            (n_chunks,) = _U32.unpack(fields["chunk_count"])
        except (KeyError, struct.error):
            return None
        if not len(ROS1_MAGIC) < index_pos < size:
            return None
        f.seek(index_pos)
        index = Ros1Index({}, {}, None, None)
        for _ in range(n_conns):
            record = _ros1_record(f)
            event = None if record is None else _ros1_event(record[0], record[1])
            if event is None or event[0] != "topic":
                return None
            index.topics[event[1]] = (event[2], event[3], event[4])
        for _ in range(n_chunks):
            record = _ros1_record(f)
            if record is None or not _add_chunk_info(index, record[0], record[1]):
                return None
    return index


def _add_chunk_info(index: Ros1Index, fields: dict[str, bytes], data: bytes) -> bool:
    if fields.get("op", b"")[:1] != b"\x06" or len(data) % 8:
        return False
    try:
        start, end = (_ns(fields[k]) for k in ("start_time", "end_time"))
    except (KeyError, struct.error):
        return False
    index.start = start if index.start is None else min(index.start, start)
    index.end = end if index.end is None else max(index.end, end)
    for conn, count in struct.iter_unpack("<II", data):
        index.counts[conn] = index.counts.get(conn, 0) + count
    return True


def _ns(value: bytes) -> int:
    sec, nsec = struct.unpack("<II", value)
    return sec * 1_000_000_000 + nsec


# --------------------------------------------------------------------------------------
# MCAP


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    return buf[pos + 4 : pos + 4 + n].decode("utf-8", "replace"), pos + 4 + n


def _mcap_records(buf: bytes) -> Iterator[tuple[int, bytes]]:
    pos = 0
    while pos + 9 <= len(buf):
        op = buf[pos]
        (n,) = _U64.unpack_from(buf, pos + 1)
        if pos + 9 + n > len(buf):
            return
        yield op, buf[pos + 9 : pos + 9 + n]
        pos += 9 + n


class _Mcap:
    """Schemas and channels seen so far, and the events of one record."""

    def __init__(self) -> None:
        self.schemas: dict[int, str] = {}

    def events(self, op: int, body: bytes) -> Iterator[Event]:
        if op == 0x03:  # schema: id, name, encoding, data
            (sid,) = struct.unpack_from("<H", body)
            self.schemas[sid] = _string(body, 2)[0]
        elif op == 0x04:  # channel: id, schema id, topic, encoding, metadata
            cid, sid = struct.unpack_from("<HH", body)
            yield ("topic", cid, _string(body, 4)[0], self.schemas.get(sid, ""), "")
        elif op == 0x05:  # message: channel, sequence, log time, publish time, data
            cid, _, log_time, _ = struct.unpack_from("<HIQQ", body)
            yield ("message", cid, log_time, body[22:])
        elif op == 0x06:  # chunk: start, end, size, crc, compression, records
            compression, pos = _string(body, 28)
            (n,) = _U64.unpack_from(body, pos)
            records = _inflate(compression, body[pos + 8 : pos + 8 + n])
            for inner in _mcap_records(records):
                yield from self.events(*inner)


def _mcap(f: BinaryIO, size: int) -> Iterator[Event]:
    f.seek(len(MCAP_MAGIC))
    good = f.tell()
    state = _Mcap()
    while True:
        head = f.read(9)
        if len(head) < 9:
            break
        op, n = head[0], _U64.unpack_from(head, 1)[0]
        if n > MAX_RECORD:
            break
        body = f.read(n)
        if op == 0x02:  # footer: the end, the file is whole
            good = size
            break
        try:
            yield from state.events(op, body)
        except struct.error:  # a record cut inside its fixed fields
            break
        if len(body) < n:
            break
        good = f.tell()
    yield ("end", good, size, 0)
