"""Write and read rosbag2 MCAP bags of raw CDR messages with ``rosbags`` (no ROS needed)."""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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

_log = logging.getLogger(__name__)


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
    """

    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes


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
    call :meth:`write` concurrently.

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
        self._writer = Writer(self.bag_dir, version=9, storage_plugin=StoragePlugin.MCAP)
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


def bag_topics(path: str | Path) -> dict[str, str]:
    """Topic -> type name of the bag at ``path`` (a bag folder or an ``.mcap`` file)."""
    with Reader(_resolve(path)) as reader:
        return {c.topic: c.msgtype for c in reader.connections}


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Yield the bag's messages in timestamp order.

    Parameters
    ----------
    path : path
        A bag folder, an ``.mcap`` file, or the path given to :class:`BagWriter`.
    topics : iterable of str, optional
        Only these topics (default: all).
    """
    with Reader(_resolve(path)) as reader:
        conns = reader.connections
        if topics is not None:
            wanted = set(topics)
            conns = [c for c in conns if c.topic in wanted]
        if not conns:
            return
        for conn, timestamp, data in reader.messages(connections=conns):
            yield BagMessage(conn.topic, conn.msgtype, int(timestamp), bytes(data))


def deserialize(msg: BagMessage) -> object:
    """Decode a message into a ``rosbags`` dataclass (for tools and tests; no rclpy)."""
    return get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(msg.data, msg.msgtype)
