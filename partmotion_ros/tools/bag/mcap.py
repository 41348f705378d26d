"""rosbag2 MCAP bags of rclpy messages, written and read with `rosbags` and the Jazzy typestore.

Messages are serialised to CDR by rclpy itself, so what we write is byte-for-byte what a live
publisher sends; the typestore supplies the message definitions that MCAP schemas and
`ros2 bag play` need. Reading needs rclpy's message classes but no running ROS graph.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from rclpy.serialization import deserialize_message, serialize_message
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

_INFINITE = QosTime(sec=0, nsec=0)


def _qos(reliable: bool, latched: bool = False) -> Qos:
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=10 if reliable else 5,
        reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        deadline=_INFINITE,
        lifespan=_INFINITE,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=_INFINITE,
        avoid_ros_namespace_conventions=False,
    )


# Offered QoS recorded per topic; players use it to publish with the recorder's profile.
QOS_PROFILES = {
    "sensor": _qos(reliable=False),  # like rclpy's qos_profile_sensor_data
    "reliable": _qos(reliable=True),
    "latched": _qos(reliable=True, latched=True),
}


class BagError(ValueError):
    """A bag cannot be opened, read or written; the message says why in one sentence."""


def msgtype_of(msg_class: type) -> str:
    """'sensor_msgs/msg/PointCloud2' for rclpy's sensor_msgs.msg.PointCloud2."""
    package = msg_class.__module__.split(".")[0]
    return f"{package}/msg/{msg_class.__name__}"


def message_class(msgtype: str) -> type:
    """The rclpy class for a ROS type name such as 'sensor_msgs/msg/JointState'."""
    try:
        package, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        raise BagError(f"message type '{msgtype}' is not available in this ROS environment") from None


@dataclass(frozen=True)
class BagMessage:
    topic: str
    stamp_ns: int  # receive (log) time recorded in the bag
    msg: object  # an rclpy message


@dataclass(frozen=True)
class TopicSummary:
    msgtype: str
    count: int
    qos: Qos | None = None  # the QoS the recorder offered, when the metadata has it


@dataclass(frozen=True)
class BagInfo:
    path: Path
    topics: dict[str, TopicSummary]
    start_ns: int
    end_ns: int

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())


class BagWriter:
    """Write a rosbag2 (version 9, MCAP storage) bag directory with its metadata.yaml.

    with BagWriter("bags/door") as bag:
        bag.add_topic("points", PointCloud2, qos="sensor")
        bag.write("points", stamp_ns, cloud_msg)
    """

    def __init__(self, path: str | Path, overwrite: bool = False):
        self.path = Path(path)
        if self.path.exists():
            if not overwrite:
                raise BagError(f"{self.path} already exists; pass overwrite=True to replace it")
            for child in sorted(self.path.rglob("*"), reverse=True):
                child.unlink() if child.is_file() else child.rmdir()
            self.path.rmdir()
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._connections: dict[str, object] = {}
        self._writer.open()

    def add_topic(self, topic: str, msg_class: type, qos: str = "reliable") -> None:
        if topic in self._connections:
            raise BagError(f"topic '{topic}' was already added")
        msgtype = msgtype_of(msg_class)
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=[QOS_PROFILES[qos]]
        )

    def write(self, topic: str, stamp_ns: int, msg: object) -> None:
        if topic not in self._connections:
            raise BagError(f"topic '{topic}' was not added before writing")
        self._writer.write(self._connections[topic], int(stamp_ns), serialize_message(msg))

    def close(self) -> None:
        self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_bag(
    path: str | Path,
    topics: dict[str, tuple[type, str]],
    messages: Iterable[BagMessage],
    overwrite: bool = False,
) -> Path:
    """Write `messages` to a new bag; `topics` maps each topic to (message class, qos name)."""
    with BagWriter(path, overwrite=overwrite) as bag:
        for topic, (msg_class, qos) in topics.items():
            bag.add_topic(topic, msg_class, qos)
        for m in messages:
            bag.write(m.topic, m.stamp_ns, m.msg)
    return Path(path)


def _open(path: str | Path) -> Reader:
    path = Path(path)
    if not (path / "metadata.yaml").is_file():
        raise BagError(f"{path} is not a rosbag2 directory (no metadata.yaml)")
    try:
        reader = Reader(path)
        reader.open()
    except (ReaderError, WriterError, OSError, KeyError, ValueError) as e:
        raise BagError(f"cannot open bag {path}: {e}") from None
    return reader


def bag_info(path: str | Path) -> BagInfo:
    """Topics, message counts and time span of a bag, from its metadata."""
    reader = _open(path)
    try:
        offered = {
            c.topic: (getattr(c.ext, "offered_qos_profiles", None) or [None])[0] for c in reader.connections
        }
        topics = {
            t: TopicSummary(i.msgtype or "", i.msgcount, offered.get(t)) for t, i in reader.topics.items()
        }
        return BagInfo(Path(path), topics, reader.start_time, reader.end_time)
    finally:
        reader.close()


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Messages of the given topics (all by default) in log-time order, as rclpy messages."""
    reader = _open(path)
    try:
        wanted = set(topics) if topics is not None else None
        connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if wanted is not None:
            missing = wanted - {c.topic for c in connections}
            if missing:
                raise BagError(f"bag {path} has no topic {', '.join(sorted(missing))}")
        classes = {c.id: message_class(c.msgtype) for c in connections}
        try:
            for conn, stamp, raw in reader.messages(connections=connections):
                yield BagMessage(conn.topic, stamp, deserialize_message(raw, classes[conn.id]))
        except (ReaderError, OSError, ValueError, EOFError) as e:
            raise BagError(f"bag {path} is damaged: {e}") from None
    finally:
        reader.close()
