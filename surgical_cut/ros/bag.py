"""rosbag2 folders with MCAP storage, written and read with ``rosbags`` (no rosbag2_py).

The bags are what ``ros2 bag record -s mcap`` writes: ``metadata.yaml`` (version 9) beside
one ``.mcap`` file, every topic with its type, message definition, RIHS01 type hash and the
QoS its publishers offered, and the messages as the CDR bytes that travelled (nothing is
deserialised on the way in). ``ros2 bag info|play`` and Foxglove read them.
"""

from __future__ import annotations

import importlib
import threading
from pathlib import Path
from typing import Iterable, Iterator

from rclpy.duration import Duration
from rclpy.qos import QoSProfile
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

__all__ = ["BagWriter", "read_messages", "message_class", "bag_qos", "TYPESTORE"]

#: Message definitions and type hashes of ROS 2 Jazzy, as ``ros2 bag`` stores them.
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def message_class(msgtype: str):
    """The rclpy message class of ``pkg/msg/Name``; ValueError when it is not installed."""
    try:
        package, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        raise ValueError(f"message type {msgtype!r} is not installed here") from None


def _time(duration: Duration) -> QosTime:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return QosTime(sec, nsec)


def bag_qos(profile: QoSProfile) -> Qos:
    """An rclpy QoS profile as rosbag2 records it (``offered_qos_profiles``)."""
    return Qos(history=QosHistory(int(profile.history)), depth=int(profile.depth),
               reliability=QosReliability(int(profile.reliability)),
               durability=QosDurability(int(profile.durability)),
               deadline=_time(profile.deadline), lifespan=_time(profile.lifespan),
               liveliness=QosLiveliness(int(profile.liveliness)),
               liveliness_lease_duration=_time(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


class BagWriter:
    """Writes serialized messages into a new rosbag2 folder (MCAP storage).

    Args:
        path: the bag folder; it must not exist yet.

    Raises:
        ValueError: the folder exists, or cannot be made.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if self.path.exists():
            raise ValueError(f"bag folder {self.path} exists already; give a new one")
        try:
            self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
            self._writer.open()
        except Exception as exc:  # OSError, or rosbags' own WriterError
            raise ValueError(f"cannot write a bag at {self.path}: {exc}") from None
        self._connections = {}
        self.counts: dict[str, int] = {}
        self._lock = threading.Lock()  # the node writes from its executor and output threads

    def add_topic(self, topic: str, msgtype: str, offered: Iterable[QoSProfile]) -> None:
        """Registers a topic of ``pkg/msg/Name`` with its publishers' QoS profiles."""
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=TYPESTORE,
            offered_qos_profiles=[bag_qos(q) for q in offered])
        self.counts[topic] = 0

    def write(self, topic: str, stamp_ns: int, data: bytes) -> None:
        """One message: its CDR bytes, logged at ``stamp_ns`` [ns] (receive or send time)."""
        with self._lock:
            self._writer.write(self._connections[topic], int(stamp_ns), data)
            self.counts[topic] += 1

    def close(self) -> None:
        """Finishes the MCAP file (summary, index) and writes ``metadata.yaml``."""
        with self._lock:
            if self._writer is not None:
                self._writer.close()
                self._writer = None


def read_messages(path: str | Path, topics: Iterable[str] | None = None) -> \
        Iterator[tuple[str, str, int, bytes]]:
    """``(topic, msgtype, log_time_ns, cdr_bytes)`` of a bag in log-time order.

    Raises:
        ValueError: not a readable rosbag2 folder.
    """
    try:
        reader = Reader(Path(path))
        reader.open()
    except Exception as exc:  # rosbags raises its own ReaderError
        raise ValueError(f"cannot read a bag at {path}: {exc}") from None
    try:
        names = None if topics is None else set(topics)
        wanted = [c for c in reader.connections if names is None or c.topic in names]
        if not wanted:
            return
        for connection, stamp, data in reader.messages(connections=wanted):
            yield connection.topic, connection.msgtype, stamp, bytes(data)
    finally:
        reader.close()
