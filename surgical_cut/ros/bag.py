"""rosbag2 folders with MCAP storage, written and read with ``rosbags`` (no rosbag2_py).

The bags are what ``ros2 bag record -s mcap`` writes: ``metadata.yaml`` (version 9) beside
one ``.mcap`` file, every topic with its type, message definition, RIHS01 type hash and the
QoS its publishers offered, and the messages as the CDR bytes that travelled (nothing is
deserialised on the way in). ``ros2 bag info|play`` and Foxglove read them.

A writer killed mid-session leaves the MCAP chunks it had flushed: :class:`BagWriter` closes
a chunk and flushes the file every ``flush_period`` (and whenever a chunk passes rosbags'
1 MiB), so a kill loses at most the messages of the last ``flush_period``.
``surgical_cut_bag_repair`` (``bag_repair.py``) finishes such a bag. A write that fails (a
full disk, a file that became unwritable) stops the recording: the error is kept
(:attr:`BagWriter.error`) and reported once, later messages are counted as dropped, and the
file keeps its complete chunks for the repair.
"""

from __future__ import annotations

import importlib
import threading
import time
from pathlib import Path
from typing import Callable, Iterable, Iterator

from rclpy.duration import Duration
from rclpy.qos import QoSProfile
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

__all__ = ["BagWriter", "read_messages", "message_class", "bag_qos", "TYPESTORE",
           "FLUSH_PERIOD_S"]

#: Message definitions and type hashes of ROS 2 Jazzy, as ``ros2 bag`` stores them.
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
#: Default longest time between two flushes of a bag's file [s]: what a kill may lose.
FLUSH_PERIOD_S = 0.5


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
        flush_period: longest time between two flushes [s], > 0: the MCAP chunk being
            filled is closed and the file flushed at the first write after it, or at
            :meth:`flush`.
        on_error: called once, with the reason, when a write fails (the recording then
            stops); from the thread that wrote.
        on_flush: called after each flush, from the thread that flushed (the recorder
            writes its counts then).

    Raises:
        ValueError: the folder exists, cannot be made, or ``flush_period`` is not > 0.

    The methods may be called from several threads (a lock orders them).
    """

    def __init__(self, path: str | Path, flush_period: float = FLUSH_PERIOD_S,
                 on_error: Callable[[str], None] | None = None,
                 on_flush: Callable[[], None] | None = None):
        self.path = Path(path)
        if not flush_period > 0:
            raise ValueError(f"flush_period must be > 0 s, got {flush_period!r}")
        if self.path.exists():
            raise ValueError(f"bag folder {self.path} exists already; give a new one")
        try:
            self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
            self._writer.open()
            self._storage().bio.flush()  # the MCAP header: a file that is one from the start
        except Exception as exc:  # OSError, or rosbags' own WriterError
            raise ValueError(f"cannot write a bag at {self.path}: {exc}") from None
        self.flush_period = float(flush_period)
        self._on_error, self._on_flush = on_error, on_flush
        self._connections = {}
        self._counts: dict[str, int] = {}
        self._flushed: dict[str, int] = {}
        self._dropped = 0
        self._error: str | None = None
        self._last_flush = time.monotonic()
        self._flush_pending = False  # a flush whose on_flush has not been called yet
        self._lock = threading.Lock()  # the node writes from its executor and output threads

    def _storage(self):
        """rosbags' MCAP storage writer: the chunk being filled (``chunk``, its ``msgs``),
        ``close_chunk()`` and the file (``bio``). These are public attributes of rosbags'
        ``McapWriter`` (rosbags is pinned in constraints.txt; test_faults.py covers them)."""
        return self._writer.storage

    def add_topic(self, topic: str, msgtype: str, offered: Iterable[QoSProfile | Qos]) -> None:
        """Registers a topic of ``pkg/msg/Name`` with its publishers' QoS profiles (rclpy's,
        or rosbags' as a bag holds them)."""
        with self._lock:
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=TYPESTORE,
                offered_qos_profiles=[q if isinstance(q, Qos) else bag_qos(q)
                                      for q in offered])
            self._counts[topic] = self._flushed[topic] = 0

    def write(self, topic: str, stamp_ns: int, data: bytes) -> None:
        """One message: its CDR bytes, logged at ``stamp_ns`` [ns] (receive or send time).
        After a failed write it is only counted (:attr:`dropped`).

        Raises:
            RuntimeError: the bag is closed.
        """
        with self._lock:
            if self._writer is None:
                raise RuntimeError(f"write to the closed bag {self.path}")
            if self._error is not None:
                self._dropped += 1
                return
            try:
                self._writer.write(self._connections[topic], int(stamp_ns), data)
                self._counts[topic] += 1
                if time.monotonic() - self._last_flush >= self.flush_period:
                    self._flush()
            except OSError as exc:
                self._fail(exc)
                self._dropped += 1
        self._flushed_callback()

    def flush(self) -> None:
        """Closes the chunk being filled (when it holds messages) and flushes the file: every
        message written so far survives a kill."""
        with self._lock:
            if self._error is None and self._writer is not None:
                try:
                    self._flush()
                except OSError as exc:
                    self._fail(exc)
        self._flushed_callback()

    def _flush(self) -> None:
        storage = self._storage()
        if storage.chunk.msgs:
            storage.close_chunk()
        storage.bio.flush()
        self._flushed = dict(self._counts)
        self._last_flush = time.monotonic()
        self._flush_pending = True

    def _flushed_callback(self) -> None:
        """``on_flush`` after a flush, outside the lock (it may read the counts)."""
        with self._lock:
            pending, self._flush_pending = self._flush_pending, False
        if pending and self._on_flush is not None:
            self._on_flush()

    def fail(self, reason: str, dropped: int = 0) -> None:
        """Stops the recording for a ``reason`` outside the bag (the recorder's writer thread
        failed), as a failed write does: ``dropped`` messages the failure lost and every
        later one are counted as dropped, and the file stays as the last flush left it, for
        the repair."""
        with self._lock:
            self._dropped += dropped
            if self._error is None and self._writer is not None:
                self._stop(f"{reason}; recording stopped")

    def _fail(self, exc: OSError) -> None:
        """The first failed write: the recording stops (see ``_stop``)."""
        self._stop(f"writing the bag {self.path} failed: {exc}; recording stopped")

    def _stop(self, why: str) -> None:
        """The recording stops: the file is let go as it is (its complete chunks stay
        readable to the repair); the lock is held."""
        self._error = f"{why} (surgical_cut_bag_repair {self.path} recovers what was flushed)"
        try:
            self._writer.abort()  # closes the file, whose buffer may fail to flush too
        except OSError:
            pass
        if self._on_error is not None:
            self._on_error(self._error)

    @property
    def error(self) -> str | None:
        """Why the recording stopped (a failed write), or None while it goes on."""
        return self._error

    @property
    def dropped(self) -> int:
        """Messages not written because an earlier write failed."""
        return self._dropped

    @property
    def counts(self) -> dict[str, int]:
        """Messages written, by topic (a copy)."""
        with self._lock:
            return dict(self._counts)

    @property
    def flushed_counts(self) -> dict[str, int]:
        """Messages in the file's complete chunks as of the last flush, by topic: what a
        kill now would leave (a copy)."""
        with self._lock:
            return dict(self._flushed)

    def close(self) -> None:
        """Finishes the MCAP file (summary, index) and writes ``metadata.yaml``; after a failed
        write, or when finishing fails, the file stays as the last flush left it."""
        with self._lock:
            if self._writer is not None and self._error is None:
                try:
                    self._writer.close()
                except OSError as exc:
                    self._fail(exc)
                else:
                    self._flushed = dict(self._counts)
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
