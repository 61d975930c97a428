"""Write and read rosbag2 MCAP bags of raw CDR messages with ``rosbags`` (no ROS needed).

Bags are written with CRC-checked chunks closed at least every second
(:mod:`saccade_ros.run.mcap_file`), so a recording whose recorder was killed is readable up to
its last second, and read by a reader that skips what is damaged and reports it
(:class:`BagDamage`) instead of raising; :func:`recover_bag` copies what is readable into a
complete bag.
"""

from __future__ import annotations

import functools
import logging
import threading
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, ClassVar

import yaml
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from saccade_ros.run.mcap_file import ChunkedMcapStorage, Damage, McapError, McapFile

_log = logging.getLogger(__name__)

#: One place in a bag that could not be read (offset, one sentence, fatal or not).
BagDamage = Damage


class _RosbagWriter(Writer):
    """``rosbags``' rosbag2 writer with the crash-tolerant, CRC-checked MCAP storage."""

    STORAGE_PLUGINS: ClassVar[Mapping[StoragePlugin, Any]] = MappingProxyType(
        {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: ChunkedMcapStorage}
    )


@dataclass(frozen=True)
class BagMessage:
    """One recorded message.

    Attributes
    ----------
    topic : str
        Absolute topic name (``/saccade/image_raw``).
    msgtype : str
        ROS 2 type name, ``pkg/msg/Type``.
    timestamp_ns : int
        Receive time (nanoseconds since the epoch), which replay uses for its timing.
    data : bytes
        The CDR-serialised message, exactly as it went over the wire.
    offset : int
        Where it was read from: the byte offset of its record in the file (of its chunk,
        when compressed); -1 for a message not read from a file. Not compared.
    """

    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes
    offset: int = field(default=-1, compare=False)


@dataclass(frozen=True)
class OfferedQos:
    """The QoS a publisher offered, stored with its topic so ``ros2 bag play`` can match it.

    Policy names are those of ``rclpy.qos`` in lower case (``reliable``, ``best_effort``,
    ``volatile``, ``transient_local``, ``keep_last``, ``keep_all``). Deadline, lifespan and
    liveliness lease are stored as 0 (the system default).
    """

    reliability: str = "reliable"
    durability: str = "volatile"
    history: str = "keep_last"
    depth: int = 10

    @classmethod
    def of(cls, profile: Any) -> OfferedQos:
        """From an ``rclpy.qos.QoSProfile`` (read by policy names, so no ROS import here)."""
        return cls(
            profile.reliability.name.lower(),
            profile.durability.name.lower(),
            profile.history.name.lower(),
            int(profile.depth),
        )

    def to_rosbags(self) -> Qos:
        """The ``rosbags`` form (raises ValueError naming an unknown policy)."""
        try:
            zero = QosTime(0, 0)
            return Qos(
                QosHistory[self.history.upper()],
                int(self.depth),
                QosReliability[self.reliability.upper()],
                QosDurability[self.durability.upper()],
                zero,
                zero,
                QosLiveliness.AUTOMATIC,
                zero,
                False,
            )
        except KeyError as exc:
            raise ValueError(f"unknown QoS policy {exc} in {self}") from exc


def bag_paths(path: str | Path) -> tuple[Path, Path]:
    """Where a recording requested at ``path`` goes.

    rosbag2 bags are folders (``metadata.yaml`` + the storage file). A path ending in
    ``.mcap`` names the MCAP file the user wants: the bag folder is that path without the
    suffix and the file keeps its name inside it (``run.mcap`` -> ``run/run.mcap``), so both
    ``ros2 bag info run`` and ``ros2 bag info run/run.mcap`` work.

    Returns
    -------
    bag_dir, mcap_file : Path
    """
    p = Path(path)
    bag_dir = p.with_suffix("") if p.suffix == ".mcap" else p
    return bag_dir, bag_dir / f"{bag_dir.name}.mcap"


class BagWriter:
    """Record raw CDR messages into a rosbag2 (version 9, Jazzy) MCAP bag.

    Each topic's connection carries the ROS 2 message definition and its RIHS01 type hash
    from the ``rosbags`` Jazzy type store, which is what ``ros2 bag info/play`` and MCAP
    viewers use to decode. Thread-safe: subscriptions on a multi-threaded executor may
    call :meth:`write` concurrently. Chunks carry a CRC32 and are written out once they
    hold 1 MiB or are 1 s old: a recorder killed before :meth:`close` leaves a file that
    :func:`read_bag` reads up to its last chunk and :func:`recover_bag` can complete.

    Parameters
    ----------
    path : path
        See :func:`bag_paths`. The bag folder must not exist yet.
    """

    def __init__(self, path: str | Path) -> None:
        self.bag_dir, self.mcap_path = bag_paths(path)
        if self.bag_dir.exists():
            raise FileExistsError(
                f"bag folder {self.bag_dir} already exists; choose another --record path or "
                "delete it"
            )
        self.bag_dir.parent.mkdir(parents=True, exist_ok=True)
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer = _RosbagWriter(self.bag_dir, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: dict[str, object] = {}
        self._types: dict[str, str] = {}
        self._lock = threading.Lock()
        self.count = 0
        self.closed = False

    def supports(self, msgtype: str) -> bool:
        """True when the type store knows ``msgtype`` (so its definition can be written)."""
        return msgtype in self._typestore.fielddefs

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[OfferedQos] = ()) -> None:
        """Register ``topic`` with its type (``sensor_msgs/msg/Image``); idempotent.

        ``offered_qos`` (one per publisher) goes into the bag's metadata.

        Raises
        ------
        ValueError
            When the type is unknown or the topic was registered with another type.
        """
        with self._lock:
            if topic in self._types:
                if self._types[topic] != msgtype:
                    raise ValueError(
                        f"topic {topic} is already recorded as {self._types[topic]}, "
                        f"cannot also record it as {msgtype}"
                    )
                return
            if not self.supports(msgtype):
                raise ValueError(
                    f"cannot record {topic}: type {msgtype} is not in the ROS 2 Jazzy type "
                    "store of rosbags"
                )
            conn = self._writer.add_connection(
                topic,
                msgtype,
                typestore=self._typestore,
                offered_qos_profiles=[q.to_rosbags() for q in offered_qos],
            )
            self._connections[topic] = conn
            self._types[topic] = msgtype

    def has_topic(self, topic: str) -> bool:
        """True when ``topic`` was registered with :meth:`add_topic`."""
        return topic in self._types

    @property
    def topics(self) -> dict[str, str]:
        """Registered topic -> type name."""
        return dict(self._types)

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Append one serialised message of a registered topic."""
        with self._lock:
            if self.closed:
                return
            conn = self._connections.get(topic)
            if conn is None:
                raise KeyError(f"topic {topic} was not registered with add_topic")
            self._writer.write(conn, int(timestamp_ns), bytes(data))
            self.count += 1

    def close(self) -> None:
        """Finish the file and write ``metadata.yaml``."""
        with self._lock:
            if not self.closed:
                self.closed = True
                self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_bag(path: str | Path, messages: Iterable[BagMessage]) -> Path:
    """Write ``messages`` into a new bag; return the bag folder."""
    with BagWriter(path) as w:
        for m in messages:
            w.add_topic(m.topic, m.msgtype)
            w.write(m.topic, m.timestamp_ns, m.data)
    return w.bag_dir


def _resolve(path: str | Path) -> Path:
    p = Path(path)
    if p.exists():
        return p
    bag_dir, mcap = bag_paths(p)
    for cand in (bag_dir, mcap):
        if cand.exists():
            return cand
    raise FileNotFoundError(f"no bag at {p} (nor {bag_dir}); pass a bag folder or a .mcap file")


def _storage(path: str | Path) -> tuple[Path, str]:
    """The bag's storage file and its kind (``mcap``, or ``sqlite3`` for other tools' bags).

    A bag folder without ``metadata.yaml`` (its recorder was killed) is read from its one
    ``.mcap`` file.

    Raises
    ------
    FileNotFoundError
        No bag there, or a folder without a storage file.
    ValueError
        A bag split over several files, or an MCAP file that is not a ROS 2 bag.
    """
    p = _resolve(path)
    if not p.is_dir():
        return p, "sqlite3" if p.suffix == ".db3" else "mcap"
    meta_path = p / "metadata.yaml"
    files: list[str] = []
    kind = "mcap"
    if meta_path.exists():
        try:
            info = yaml.safe_load(meta_path.read_text())["rosbag2_bagfile_information"]
            files = [str(f) for f in info.get("relative_file_paths") or []]
            kind = str(info.get("storage_identifier") or "mcap")
        except (yaml.YAMLError, KeyError, TypeError, AttributeError):
            files = []  # a damaged metadata.yaml: the storage file alone is enough
    if not files:
        files = sorted(f.name for f in p.iterdir() if f.suffix in (".mcap", ".db3"))
    if len(files) > 1:
        raise ValueError(f"bag {p} is split over {len(files)} files {files}; not supported")
    if not files or not (p / files[0]).exists():
        raise FileNotFoundError(f"bag folder {p} has no .mcap file")
    return p / files[0], "sqlite3" if files[0].endswith(".db3") else kind


def _open_mcap(file: Path) -> McapFile:
    try:
        return McapFile(file)
    except McapError as exc:
        raise ValueError(str(exc)) from None


def bag_topics(path: str | Path) -> dict[str, str]:
    """Topic -> type name of the bag at ``path`` (a bag folder or an ``.mcap`` file)."""
    file, kind = _storage(path)
    if kind != "mcap":
        with Reader(file.parent) as reader:
            return {c.topic: c.msgtype for c in reader.connections}
    with _open_mcap(file) as f:
        return {c.topic: c.msgtype for c in f.channels().values()}


def read_bag(
    path: str | Path,
    topics: Iterable[str] | None = None,
    on_damage: Callable[[BagDamage], None] | None = None,
) -> Iterator[BagMessage]:
    """Yield the bag's messages in timestamp order, skipping what is damaged.

    Parameters
    ----------
    path : path
        A bag folder, an ``.mcap`` file, or the path given to :class:`BagWriter`.
    topics : iterable of str, optional
        Only these topics (default: all).
    on_damage : callable, optional
        Called once per place that cannot be read (a chunk that fails its CRC, records that
        no longer line up, a file that ends early) with a :class:`BagDamage`; the reading
        goes on after a non-fatal one and ends after a fatal one. Default: a logged warning.

    Raises
    ------
    FileNotFoundError
        No bag at ``path``.
    ValueError
        The file is not a ROS 2 MCAP file at all.
    """
    report = on_damage or (lambda d: _log.warning("%s", d.what))
    wanted = None if topics is None else set(topics)
    file, kind = _storage(path)
    if kind != "mcap":
        yield from _read_rosbags(file.parent, wanted)
        return
    with _open_mcap(file) as f:
        ids = [c.id for c in f.channels().values() if wanted is None or c.topic in wanted]
        if not ids:
            return
        for m in f.messages(ids, report):
            yield BagMessage(m.channel.topic, m.channel.msgtype, m.log_time, m.data, m.offset)


def _read_rosbags(bag_dir: Path, wanted: set[str] | None) -> Iterator[BagMessage]:
    """Another storage (sqlite3 bags of other tools), through ``rosbags``' reader."""
    with Reader(bag_dir) as reader:
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not conns:
            return
        for conn, timestamp, data in reader.messages(connections=conns):
            yield BagMessage(conn.topic, conn.msgtype, int(timestamp), bytes(data))


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover_bag` did.

    Attributes
    ----------
    bag_dir : Path
        The new, complete bag.
    messages : int
        Messages copied into it.
    topics : int
        Topics copied.
    damage : tuple of BagDamage
        What could not be read in the source.
    """

    bag_dir: Path
    messages: int
    topics: int
    damage: tuple[BagDamage, ...]


def recovered_path(path: str | Path) -> Path:
    """Where :func:`recover_bag` writes by default: ``<bag folder>-recovered``."""
    bag_dir, _ = bag_paths(path)
    if bag_dir.is_file():
        bag_dir = bag_dir.parent
    return bag_dir.with_name(f"{bag_dir.name}-recovered")


def _offered_qos(metadata: dict[str, str]) -> list[OfferedQos]:
    """The offered QoS a channel's metadata holds (rosbag2's YAML); [] when unreadable."""
    try:
        items = yaml.safe_load(metadata.get("offered_qos_profiles", "") or "[]") or []
        return [
            OfferedQos(
                str(q["reliability"]).lower(),
                str(q["durability"]).lower(),
                str(q["history"]).lower(),
                int(q["depth"]),
            )
            for q in items
        ]
    except (yaml.YAMLError, KeyError, TypeError, ValueError):
        return []


def recover_bag(path: str | Path, out: str | Path | None = None) -> Recovery:
    """Copy every readable message of a damaged or unfinished bag into a new, complete bag.

    What a killed recorder leaves (chunks, no index, no ``metadata.yaml``), a truncated file
    or one with damaged chunks: the messages that can be read go, in time order, into
    ``out`` (default :func:`recovered_path`) with their topics' types and offered QoS; the
    source is not touched.

    Raises
    ------
    FileNotFoundError
        No bag at ``path``.
    FileExistsError
        ``out`` exists already.
    ValueError
        ``path`` is not a ROS 2 MCAP bag.
    """
    file, kind = _storage(path)
    if kind != "mcap":
        raise ValueError(f"{file} is a {kind} bag; only MCAP bags can be recovered")
    damage: list[BagDamage] = []
    count = 0
    with _open_mcap(file) as f:
        channels = f.channels()
        with BagWriter(out if out is not None else recovered_path(path)) as w:
            kept = set()
            for c in channels.values():
                if w.has_topic(c.topic) or not w.supports(c.msgtype):
                    continue
                try:
                    w.add_topic(c.topic, c.msgtype, _offered_qos(c.metadata))
                except ValueError:  # QoS policy names this rosbags does not know
                    w.add_topic(c.topic, c.msgtype)
                kept.add(c.id)
            for m in f.messages(kept, damage.append):
                w.write(m.channel.topic, m.log_time, m.data)
                count += 1
    return Recovery(w.bag_dir, count, len(w.topics), tuple(damage))


def undecodable(msg: BagMessage) -> BagDamage | None:
    """None when ``msg``'s bytes deserialise as its type; else the damage to report.

    Checked with the ``rosbags`` Jazzy type store (types it does not know pass).
    """
    store = _typestore()
    if msg.msgtype not in store.fielddefs:
        return None
    try:
        store.deserialize_cdr(msg.data, msg.msgtype)
    except Exception as exc:  # any failure of the decoder means the bytes are not the type
        return undecodable_damage(msg, exc)
    return None


def undecodable_damage(msg: BagMessage, exc: BaseException) -> BagDamage:
    """The damage for a message whose bytes a decoder refused with ``exc``."""
    reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    where = f"at byte {msg.offset}" if msg.offset >= 0 else "(not from a file)"
    return BagDamage(
        msg.offset,
        f"skipped an undecodable {msg.msgtype} message on {msg.topic} {where}: {reason[:160]}",
    )


@functools.cache
def _typestore() -> Any:
    return get_typestore(Stores.ROS2_JAZZY)


def deserialize(msg: BagMessage) -> object:
    """Decode a message into a ``rosbags`` dataclass (for tools and tests; no rclpy)."""
    return _typestore().deserialize_cdr(msg.data, msg.msgtype)
