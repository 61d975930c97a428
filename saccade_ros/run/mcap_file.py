"""MCAP files the way the bags need them: a writer that closes a CRC-checked chunk at least every
second, and a reader that reads whatever is intact in a damaged or unfinished file (no ROS).

The writer is a storage plugin for ``rosbags``' rosbag2 ``Writer`` (its ``StorageWriter``
protocol) built on the ``mcap`` package's writer: every chunk carries the CRC32 of its records,
and a chunk is closed and handed to the operating system once it holds
:data:`CHUNK_BYTES` or is :data:`CHUNK_SECONDS` old. A recorder that is killed therefore
leaves a file that is complete up to its last closed chunk; only the summary (the index at the
end) and the footer are missing.

The reader takes the summary's chunk index when the footer and the summary are intact, and
otherwise walks the file record by record from the start. Damage never raises: each place that
cannot be read is reported once as a :class:`Damage` (one sentence, the byte offset), a chunk
whose CRC does not match is skipped, and a file that ends in the middle of a record is read
up to that record.
"""

from __future__ import annotations

import heapq
import struct
import time
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

MAGIC = b"\x89MCAP0\r\n"

#: A chunk is closed once its records hold this many bytes ...
CHUNK_BYTES = 1 << 20
#: ... or once its first message is this many seconds old (what a crash can lose at most).
CHUNK_SECONDS = 1.0

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_DATA_END = 0x0F
#: Opcodes the MCAP specification defines (0x01..0x0F); 0x80.. are for private records.
_KNOWN_OPS = frozenset(range(0x01, 0x10))

_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_FOOTER_LEN = 9 + 20 + len(MAGIC)


class McapError(ValueError):
    """The file is not an MCAP file at all (empty, wrong magic, wrong profile)."""


@dataclass(frozen=True)
class Damage:
    """One place in a file that could not be read.

    Attributes
    ----------
    offset : int
        Byte offset in the file where the damage starts.
    what : str
        One sentence: what is wrong there and what was lost.
    fatal : bool
        Nothing after ``offset`` could be read (the file ends early or its records no longer
        line up); the messages before it were read.
    """

    offset: int
    what: str
    fatal: bool = False


@dataclass(frozen=True)
class Channel:
    """A topic as the file declares it (schema name = ROS type, ``pkg/msg/Type``)."""

    id: int
    topic: str
    msgtype: str
    encoding: str
    metadata: dict[str, str] = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class RawMessage:
    """One message record: its channel, log time (ns), the payload and where it is.

    ``offset`` is the byte offset of the record in the file; for a message inside a
    compressed chunk it is the chunk's offset.
    """

    channel: Channel
    log_time: int
    data: bytes
    offset: int


# --- writing ----------------------------------------------------------------------------------


class ChunkedMcapStorage:
    """The MCAP storage of a rosbag2 bag, for ``rosbags.rosbag2.Writer.STORAGE_PLUGINS``.

    Unlike ``rosbags``' own MCAP storage (chunk CRC 0, a chunk closed only at 1 MiB, the file
    unreadable until ``close``), chunks carry their CRC32 and are written out when they reach
    :data:`CHUNK_BYTES` or :data:`CHUNK_SECONDS`, so that a killed recorder loses at most
    that much. ``close`` adds the ``rosbag2`` metadata record, the summary and the footer.

    Parameters
    ----------
    path : Path
        The bag folder (created by the rosbag2 writer); the file is ``<folder>/<name>.mcap``.
    compression : rosbags CompressionMode
        ``STORAGE`` compresses each chunk with zstd; anything else writes plain chunks.
    """

    def __init__(self, path: Path, compression: Any) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = path / f"{path.name}.mcap"
        self._file: BinaryIO = self.path.open("xb")
        mode = "zstd" if getattr(compression, "name", "") == "STORAGE" else "none"
        self._mcap = Writer(
            self._file,
            chunk_size=2**62,  # chunks are closed here, by size and by age
            compression=CompressionType.ZSTD if mode == "zstd" else CompressionType.NONE,
            enable_crcs=True,
        )
        self._mcap.start(profile="ros2", library="saccade_ros (mcap-python)")
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}
        self._pending_bytes = 0
        self._chunk_started: float | None = None

    def add_msgtype(self, connection: Any) -> None:
        """Register the connection's type as a schema (``ros2msg`` or ``ros2idl``)."""
        fmt = "ros2idl" if connection.msgdef.format.name == "IDL" else "ros2msg"
        self._schemas[connection.msgtype] = self._mcap.register_schema(
            connection.msgtype, fmt, connection.msgdef.data.encode()
        )

    def add_connection(self, connection: Any, offered_qos_profiles: str) -> None:
        """Register a topic; its offered QoS go into the channel metadata, as rosbag2 does."""
        self._channels[connection.id] = self._mcap.register_channel(
            connection.topic,
            connection.ext.serialization_format,
            self._schemas[connection.msgtype],
            {"offered_qos_profiles": offered_qos_profiles},
        )

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        """Append one message; close the chunk when it is full or old enough."""
        now = time.monotonic()
        if self._chunk_started is None:
            self._chunk_started = now
        self._mcap.add_message(self._channels[connection.id], timestamp, bytes(data), timestamp)
        self._pending_bytes += len(data) + 31
        if self._pending_bytes >= CHUNK_BYTES or now - self._chunk_started >= CHUNK_SECONDS:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress (if any) and hand everything to the operating system."""
        self._mcap.flush()
        self._pending_bytes = 0
        self._chunk_started = None

    def close(self, version: int, metadata: str) -> None:
        """Finish the file: last chunk, ``rosbag2`` metadata record, summary, footer."""
        self.flush()
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": metadata})
        self._mcap.finish()
        self._file.close()

    def abort(self) -> None:
        """Close without the summary (what a crash leaves: readable up to the last chunk)."""
        self._file.close()


# --- reading ----------------------------------------------------------------------------------


class _BrokenRecordError(Exception):
    """Internal: a record that cannot be read (the message is the reason)."""


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise _BrokenRecordError("a string runs past its record")
    return buf[pos + 4 : end].decode("utf-8", errors="replace"), end


def _string_map(buf: bytes, pos: int) -> tuple[dict[str, str], int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise _BrokenRecordError("a map runs past its record")
    out: dict[str, str] = {}
    p = pos + 4
    while p < end:
        key, p = _string(buf, p)
        value, p = _string(buf, p)
        out[key] = value
    return out, end


@dataclass(frozen=True)
class _ChunkIndex:
    start_time: int
    offset: int
    length: int
    index_offsets: dict[int, int]


@dataclass
class _Records:
    """What one chunk (or the top level) declares and holds."""

    schemas: dict[int, str] = field(default_factory=dict)
    channels: list[tuple[int, int, str, str, dict[str, str]]] = field(default_factory=list)
    messages: list[tuple[int, int, int, bytes]] = field(default_factory=list)  # time, off, ch, data


def _parse_records(buf: bytes, base: int, out: _Records, messages: bool = True) -> str:
    """Parse the records in ``buf`` (a chunk's records or one top-level record) into ``out``.

    ``base`` is the file offset of ``buf[0]`` (-1: unknown, compressed). Returns "" or why
    the rest of ``buf`` could not be read (what was parsed before that stays in ``out``).
    """
    pos = 0
    while pos < len(buf):
        if pos + 9 > len(buf):
            return f"{len(buf) - pos} stray bytes at its end"
        op, length = _RECORD_HEAD.unpack_from(buf, pos)
        end = pos + 9 + length
        if op not in _KNOWN_OPS or end > len(buf):
            return f"its record at offset {pos} has a broken length or type"
        body = buf[pos + 9 : end]
        try:
            if op == OP_SCHEMA:
                (sid,) = struct.unpack_from("<H", body, 0)
                name, _ = _string(body, 2)
                out.schemas[sid] = name
            elif op == OP_CHANNEL:
                cid, sid = struct.unpack_from("<HH", body, 0)
                topic, p = _string(body, 4)
                encoding, p = _string(body, p)
                meta, _ = _string_map(body, p)
                out.channels.append((cid, sid, topic, encoding, meta))
            elif op == OP_MESSAGE and messages:
                if length < 22:
                    return f"its message record at offset {pos} is too short ({length} bytes)"
                cid, _, log_time, _ = struct.unpack_from("<HIQQ", body, 0)
                where = base + pos if base >= 0 else -1
                out.messages.append((log_time, where, cid, body[22:]))
        except (struct.error, _BrokenRecordError) as exc:
            return f"its record at offset {pos} is unreadable ({exc})"
        pos = end
    return ""


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise _BrokenRecordError(f"unknown compression {compression!r}")


class McapFile:
    """Read an MCAP file (profile ``ros2``), damaged or not.

    Parameters
    ----------
    path : path
        The ``.mcap`` file.

    Raises
    ------
    McapError
        When the file is not an MCAP file at all (empty, wrong magic or profile).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._f: BinaryIO = self.path.open("rb")
        try:
            self.size = self.path.stat().st_size
            self.data_start = self._read_header()
            self.summary_problem: Damage | None = None
            self._footer_ok = False
            self._summary = self._read_summary()
        except BaseException:
            self._f.close()
            raise
        self._channels: dict[int, Channel] | None = None

    # -- structure --------------------------------------------------------------------------
    def _read_at(self, offset: int, n: int) -> bytes:
        self._f.seek(offset)
        return self._f.read(n)

    def _read_header(self) -> int:
        head = self._read_at(0, 8 + 9)
        if not head:
            raise McapError(f"{self.path} is empty")
        if head[:8] != MAGIC or len(head) < 17:
            raise McapError(f"{self.path} is not an MCAP file (its first bytes are not MCAP's)")
        op, length = _RECORD_HEAD.unpack_from(head, 8)
        if op != OP_HEADER or 17 + length > self.size:
            raise McapError(f"{self.path} is not an MCAP file (no header record)")
        profile, _ = _string(self._read_at(17, length), 0)
        if profile != "ros2":
            raise McapError(f"{self.path} is an MCAP file of profile {profile!r}, not a ROS 2 bag")
        return 17 + length

    @property
    def complete(self) -> bool:
        """True when the file has an intact footer and summary (it was closed properly)."""
        return self._summary is not None

    def _read_summary(self) -> tuple[dict[int, Channel], list[_ChunkIndex]] | None:
        """Schemas, channels and chunk index from the summary; None when there is none."""
        if self.size < self.data_start + _FOOTER_LEN:
            return None
        footer_at = self.size - _FOOTER_LEN
        tail = self._read_at(footer_at, _FOOTER_LEN)
        op, length = _RECORD_HEAD.unpack_from(tail, 0)
        if tail[-8:] != MAGIC or op != OP_FOOTER or length != 20:
            return None
        summary_start, _, summary_crc = struct.unpack_from("<QQI", tail, 9)
        self._footer_ok = True
        if not summary_start:
            return None  # a file without summary: walk it
        if not self.data_start <= summary_start <= footer_at:
            self.summary_problem = Damage(footer_at, "the footer points outside the file")
            return None
        summary = self._read_at(summary_start, footer_at - summary_start)
        if summary_crc and zlib.crc32(tail[:25], zlib.crc32(summary)) != summary_crc:
            self.summary_problem = Damage(summary_start, "the index at the end fails its CRC")
            return None
        rec = _Records()
        chunks: list[_ChunkIndex] = []
        pos = 0
        try:
            while pos < len(summary):
                op, length = _RECORD_HEAD.unpack_from(summary, pos)
                end = pos + 9 + length
                if end > len(summary):
                    raise _BrokenRecordError("a record runs past the summary")
                if op == OP_CHUNK_INDEX:
                    body = summary[pos + 9 : end]
                    start_time, _, offset, clen, n = struct.unpack_from("<QQQQI", body, 0)
                    idx = dict(struct.iter_unpack("<HQ", body[36 : 36 + n]))
                    chunks.append(_ChunkIndex(start_time, offset, clen, idx))
                elif op in (OP_SCHEMA, OP_CHANNEL):
                    problem = _parse_records(summary[pos:end], -1, rec, messages=False)
                    if problem:
                        raise _BrokenRecordError(problem)
                pos = end
        except (struct.error, _BrokenRecordError) as exc:
            self.summary_problem = Damage(summary_start, f"the index at the end is damaged ({exc})")
            return None
        return self._channel_table(rec), chunks

    @staticmethod
    def _channel_table(rec: _Records) -> dict[int, Channel]:
        return {
            cid: Channel(cid, topic, rec.schemas.get(sid, ""), enc, meta)
            for cid, sid, topic, enc, meta in rec.channels
        }

    def channels(self) -> dict[int, Channel]:
        """Channel id -> :class:`Channel` (walks the whole file when there is no summary)."""
        if self._channels is None:
            if self._summary is not None:
                self._channels = self._summary[0]
            else:
                rec = _Records()
                for _ in self._walk(rec, lambda d: None, messages=False):
                    pass
                self._channels = self._channel_table(rec)
        return self._channels

    # -- messages ---------------------------------------------------------------------------
    def messages(
        self,
        channel_ids: Iterable[int] | None = None,
        on_damage: Callable[[Damage], None] = lambda d: None,
    ) -> Iterator[RawMessage]:
        """Yield the messages (of ``channel_ids``, default all) in log-time order.

        Each place that cannot be read is passed to ``on_damage`` once and skipped; a fatal
        one ends the iteration after everything before it.
        """
        channels = self.channels()
        wanted = set(channels) if channel_ids is None else set(channel_ids)
        if self._summary is not None and self._summary[1]:
            yield from self._indexed(self._summary[1], channels, wanted, on_damage)
            return
        if self.summary_problem is not None:
            on_damage(self.summary_problem)
        rec = _Records()
        ended: list[Damage] = []

        def seen(d: Damage) -> None:
            ended.extend([d] if d.fatal else [])
            on_damage(d)

        for time_sorted in self._walk(rec, seen, messages=True):
            for log_time, offset, cid, data in time_sorted:
                if cid in wanted and cid in channels:
                    yield RawMessage(channels[cid], log_time, data, offset)
        if not ended and not self._footer_ok:
            on_damage(
                Damage(
                    self.size,
                    f"{self.path.name} has lost its footer (the end of the file is cut off or "
                    "overwritten); every message was read",
                )
            )

    def _indexed(
        self,
        chunks: list[_ChunkIndex],
        channels: dict[int, Channel],
        wanted: set[int],
        on_damage: Callable[[Damage], None],
    ) -> Iterator[RawMessage]:
        def source(i: int, ci: _ChunkIndex) -> Iterator[tuple]:
            # the chunk is read only once the merge reaches its start time
            yield (ci.start_time, -1, i, None)
            if not wanted & set(ci.index_offsets) and ci.index_offsets:
                return
            rec = _Records()
            problem = self._chunk_at(ci.offset, ci.length, rec)
            if problem:
                on_damage(Damage(ci.offset, self._lost(ci, channels, problem)))
            for log_time, offset, cid, data in sorted(rec.messages, key=lambda m: m[0]):
                if cid in wanted and cid in channels:
                    yield (log_time, offset, i, RawMessage(channels[cid], log_time, data, offset))

        ordered = sorted(enumerate(chunks), key=lambda x: (x[1].start_time, x[1].offset))
        for *_, msg in heapq.merge(*(source(i, ci) for i, ci in ordered)):
            if msg is not None:
                yield msg

    def _lost(self, ci: _ChunkIndex, channels: dict[int, Channel], problem: str) -> str:
        """The sentence for a chunk that was skipped: why, and which messages it held."""
        counts = []
        for cid, offset in sorted(ci.index_offsets.items()):
            head = self._read_at(offset, 15)
            if len(head) == 15 and head[0] == OP_MESSAGE_INDEX:
                n = struct.unpack_from("<I", head, 11)[0] // 16
                topic = channels[cid].topic if cid in channels else f"channel {cid}"
                counts.append(f"{n} on {topic}")
        held = f" its messages ({', '.join(counts)})" if counts else " its messages"
        return f"chunk at byte {ci.offset} {problem}: skipped{held}"

    def _chunk_at(self, offset: int, length: int, rec: _Records) -> str:
        """Read the chunk record at ``offset`` into ``rec``; return "" or what is wrong."""
        buf = self._read_at(offset, length)
        if len(buf) < 9 + 40:
            return "is cut off by the end of the file"
        op, body_len = _RECORD_HEAD.unpack_from(buf, 0)
        if op != OP_CHUNK or 9 + body_len != length:
            return "is not where the index says"
        return self._chunk(buf[9:], offset, rec)

    def _chunk(self, body: bytes, offset: int, rec: _Records, messages: bool = True) -> str:
        """Check and parse one chunk record's body; return "" or what is wrong with it.

        Without ``messages`` (listing the channels) a chunk that fails its CRC is still
        searched for channel records, so that the intact chunks' topics keep their names."""
        try:
            _, _, size, crc = struct.unpack_from("<QQQI", body, 0)
            compression, p = _string(body, 28)
            (n,) = struct.unpack_from("<Q", body, p)
            if p + 8 + n > len(body):
                return "has records running past its end"
            data = _decompress(compression, body[p + 8 : p + 8 + n], size)
        except (struct.error, _BrokenRecordError, ValueError, RuntimeError) as exc:
            return f"cannot be read ({exc})"
        if len(data) != size:
            return f"holds {len(data)} bytes where its header says {size}"
        base = offset + 9 + p + 8 if compression == "" else -1
        if crc and zlib.crc32(data) != crc:
            if not messages:
                _parse_records(data, base, rec, messages=False)
            return "fails its CRC (its bytes were changed after writing)"
        problem = _parse_records(data, base, rec, messages)
        return f"is damaged: {problem}; the rest of it was skipped" if problem else ""

    def _walk(
        self, rec: _Records, on_damage: Callable[[Damage], None], messages: bool
    ) -> Iterator[list[tuple[int, int, int, bytes]]]:
        """Walk the records from the start; yield each chunk's (or top-level) messages
        sorted by time. Stops at the data end, the footer, or the first unreadable record."""
        pos = self.data_start
        while True:
            if pos >= self.size:
                on_damage(
                    Damage(
                        pos,
                        f"{self.path.name} ends at byte {self.size} without its index and "
                        "footer (the recorder did not close it: killed, crashed, or the file was "
                        "cut short); everything before that was read",
                        fatal=True,
                    )
                )
                return
            head = self._read_at(pos, 9)
            if len(head) < 9:
                on_damage(self._cut(pos))
                return
            op, length = _RECORD_HEAD.unpack_from(head, 0)
            if op not in _KNOWN_OPS:
                on_damage(
                    Damage(
                        pos,
                        f"{self.path.name} has an unreadable record at byte {pos} (type "
                        f"0x{op:02x}); nothing after it can be read, everything before was read",
                        fatal=True,
                    )
                )
                return
            if pos + 9 + length > self.size:
                on_damage(self._cut(pos))
                return
            if op in (OP_DATA_END, OP_FOOTER):
                return
            before = len(rec.messages)
            if op == OP_CHUNK:
                problem = self._chunk(self._read_at(pos + 9, length), pos, rec, messages)
                if problem:
                    on_damage(Damage(pos, f"chunk at byte {pos} {problem}: skipped"))
            elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                problem = _parse_records(self._read_at(pos, 9 + length), pos, rec, messages)
                if problem:
                    on_damage(Damage(pos, f"record at byte {pos} skipped: {problem}"))
            if messages and len(rec.messages) > before:
                batch = sorted(rec.messages[before:], key=lambda m: m[0])
                del rec.messages[before:]
                yield batch
            pos += 9 + length

    def _cut(self, pos: int) -> Damage:
        return Damage(
            pos,
            f"{self.path.name} ends in the middle of the record at byte {pos} (the file is "
            f"{self.size} bytes: cut short, or the recorder was killed while writing); "
            "everything before it was read",
            fatal=True,
        )

    def close(self) -> None:
        """Close the file."""
        self._f.close()

    def __enter__(self) -> McapFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
