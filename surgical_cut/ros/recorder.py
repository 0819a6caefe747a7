"""surgical_cut_record: records topics into a rosbag2 folder (MCAP), as they travelled, and
counts per topic and per publisher what it received and what it knows was lost.

Parameters (``--ros-args -p name:=value``): ``topics`` (string array; default the session's
tool poses, surface, mesh, wrench and diagnostics), ``output`` (the bag folder, which must
not exist; default ``session_<date>_<time>`` in the working directory), ``depth`` (each
subscription's queue, keep last, default 5000: five seconds of a 1 kHz stream; rmw_fastrtps
keeps no more, whatever the depth, and a warning says so),
``flush_period`` [s] (0.5: the longest a written message waits in memory before it is in
the file, so what a kill may lose).

A topic is subscribed once a publisher of it appears, raw (the CDR bytes are written as they
came, never deserialised), with the QoS its publishers offer: reliable when all of them are,
transient local when all of them are (so a latched surface published before the recorder
started is still recorded). A publisher that appears later offering less than the
subscription asks (best effort on a reliable subscription) cannot match: it is named in a
warning. The history is keep last ``depth``, never keep all: a reliable reader that keeps
all would hold its publishers back when it falls behind.

Two threads do the work, so that nothing the middleware delivers waits on the disk: a take
thread only waits on the subscriptions (an rcl wait set) and takes every message with its
full message info (``take.SerializedTaker``: the publisher's GID, its sequence number), and
hands the bytes through a queue to a writer thread, which writes them (logged at their
reception time) and flushes the file every ``flush_period``. Per topic and per publisher
(GID) it counts the messages received, the ones lost (gaps in the publisher's sequence
numbers), the ones sent before its first one taken, and the ones out of order (by the
publisher's source timestamps); ``<output>/record_counts.yaml`` holds them, rewritten at
every flush and at the end (``complete: true``), and they are logged at exit.

Ctrl-C or SIGTERM takes what is still queued, closes the bag (MCAP summary,
``metadata.yaml``) and exits 0. A write that fails (a full disk) is logged as an error and
ends the recording with exit status 1; ``surgical_cut_bag_repair <output>`` finishes what
was flushed, as it does for a recorder that was killed. docs/recording.md says more.
"""

from __future__ import annotations

import contextlib
import os
import queue
import sys
import threading
import time
from pathlib import Path
from typing import Callable

import yaml
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import get_rmw_implementation_identifier

from msg_adapters.poses import LossCounter, PublisherCounts

from .bag import FLUSH_PERIOD_S, BagWriter, message_class
from .console import run_node
from .take import NeverExecuted, SerializedTaker, gid_text

DEFAULT_TOPICS = ["tool/measured_cp", "tissue/surface", "tissue/mesh", "tool/servo_cf",
                  "/diagnostics"]
DISCOVERY_PERIOD_S = 0.1
#: Longest wait of the take thread between two looks at its subscriptions [s] (a new
#: subscription or the end wakes it at once).
TAKE_WAIT_S = 0.5
#: The counts file in the bag folder.
COUNTS_FILE = "record_counts.yaml"
#: Spin period of the recorder's main thread [s] (discovery, signals).
SPIN_S = 0.05
#: Most messages a subscription of rmw_fastrtps holds (Fast DDS's default resource limits:
#: ``max_samples``), whatever its depth; a deeper keep-last queue keeps the oldest 5000.
FASTRTPS_MAX_SAMPLES = 5000


def subscription_qos(offered: list[QoSProfile], depth: int) -> QoSProfile:
    """The QoS that receives everything the publishers offer (as ``ros2 bag record`` picks),
    keeping the last ``depth`` messages."""
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


class TopicRecording:
    """One recorded topic: its subscription, the taker that takes from it, and its counts
    (written by the take thread, read by others through :meth:`publishers` and
    :attr:`take_lag_max_ns`)."""

    def __init__(self, topic: str, msgtype: str, subscription, qos: QoSProfile):
        self.topic, self.msgtype, self.qos = topic, msgtype, qos
        self.subscription = subscription
        self.taker = SerializedTaker(subscription)
        self._counter = LossCounter()
        #: longest time from a message's reception by the middleware to its take [ns]
        self.take_lag_max_ns = 0
        self._lock = threading.Lock()

    def take_all(self, hand_off: Callable[[str, int, bytes], None]) -> int:
        """Takes every message waiting, counts it and hands ``(topic, received_ns, bytes)``
        on; returns how many."""
        n = 0
        while (taken := self.taker.take()) is not None:
            data, info = taken
            now = time.time_ns()
            received = info["received_timestamp"] or now
            self.take_lag_max_ns = max(self.take_lag_max_ns, now - received)
            with self._lock:
                self._counter.receive(info["publication_sequence_number"],
                                      info["publisher_gid"], info["source_timestamp"],
                                      received)
            hand_off(self.topic, received, data)
            n += 1
        return n

    def publishers(self) -> list[PublisherCounts]:
        """Each publisher's counts so far."""
        with self._lock:
            return self._counter.publishers()


class TakeLoop:
    """The take thread: waits on every recording's subscription and a guard condition, and
    takes what waits in all of them each time it wakes. It never blocks on anything but the
    wait: the messages go to ``hand_off`` (a queue's put)."""

    def __init__(self, context, hand_off: Callable[[str, int, bytes], None]):
        self._context = context
        self._hand_off = hand_off
        self._recordings: list[TopicRecording] = []
        self._stopping = False
        self._lock = threading.Lock()
        self._wake = GuardCondition(None, None, context)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="record_take", daemon=True)
        self._thread.start()

    def add(self, recording: TopicRecording) -> None:
        """Starts taking from ``recording``'s subscription."""
        with self._lock:
            self._recordings.append(recording)
        self._wake.trigger()

    def stop(self) -> None:
        """Takes what still waits, then ends the thread.

        Raises:
            RuntimeError: the thread had failed (the cause is chained).
        """
        with self._lock:
            self._stopping = True
        self._wake.trigger()
        self._thread.join()
        if self._error is not None:
            raise RuntimeError(f"the take thread failed: {self._error!r}") from self._error

    @property
    def error(self) -> BaseException | None:
        """What ended the thread early, or None."""
        return self._error

    def _run(self) -> None:
        try:
            while True:
                with self._lock:
                    recordings, stopping = list(self._recordings), self._stopping
                for recording in recordings:
                    recording.take_all(self._hand_off)
                if stopping:
                    return
                self._wait(recordings)
        except BaseException as exc:  # noqa: BLE001 - kept for stop() to raise
            self._error = exc

    def _wait(self, recordings: list[TopicRecording]) -> None:
        """Until a subscription has a message, the guard condition is triggered, or
        ``TAKE_WAIT_S``."""
        with contextlib.ExitStack() as handles:
            handles.enter_context(self._context.handle)
            handles.enter_context(self._wake.handle)
            for recording in recordings:
                handles.enter_context(recording.subscription.handle)
            wait_set = _rclpy.WaitSet(len(recordings), 1, 0, 0, 0, 0, self._context.handle)
            wait_set.clear_entities()
            for recording in recordings:
                wait_set.add_subscription(recording.subscription.handle)
            wait_set.add_guard_condition(self._wake.handle)
            wait_set.wait(int(TAKE_WAIT_S * 1e9))


_STOP = object()


class WriteLoop:
    """The writer thread: writes what the take thread handed on into the bag, and flushes
    it when the queue has been empty for the bag's flush period. An exception other than
    the bag's own failed write (which the bag handles) stops the recording as one does
    (``BagWriter.fail``): it is kept (:attr:`error`), and the messages still coming are
    counted as dropped, never left in the queue."""

    def __init__(self, bag: BagWriter):
        self._bag = bag
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self.backlog_max = 0  # most messages waiting for the writer at once
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="record_write", daemon=True)
        self._thread.start()

    def put(self, topic: str, stamp_ns: int, data: bytes) -> None:
        """Hands one message on (never blocks)."""
        self._queue.put((topic, stamp_ns, data))

    def stop(self) -> None:
        """Writes what is queued, then ends the thread."""
        self._queue.put(_STOP)
        self._thread.join()

    @property
    def error(self) -> BaseException | None:
        """What stopped the recording from the writer thread, or None."""
        return self._error

    def _run(self) -> None:
        while True:
            self.backlog_max = max(self.backlog_max, self._queue.qsize())
            try:
                item = self._queue.get(timeout=self._bag.flush_period)
            except queue.Empty:
                item = None
            if item is _STOP:
                return
            try:
                if item is None:
                    self._bag.flush()
                else:
                    self._bag.write(*item)
            except Exception as exc:  # noqa: BLE001 - the recording stops, the thread goes on
                self._error = exc
                self._bag.fail(f"the recorder's writer failed: {exc!r}",
                               dropped=int(item is not None))


class RecorderNode(Node):
    """Records ``topics`` into ``output``; :meth:`close` finishes the bag."""

    def __init__(self, **kwargs):
        super().__init__("surgical_cut_record", **kwargs)
        self.declare_parameter("topics", DEFAULT_TOPICS, ParameterDescriptor(
            read_only=True, type=ParameterType.PARAMETER_STRING_ARRAY,
            description="Topics to record"))
        self.declare_parameter("output", "", ParameterDescriptor(
            read_only=True, type=ParameterType.PARAMETER_STRING,
            description="Bag folder to create (default session_<date>_<time>)"))
        self.declare_parameter("depth", FASTRTPS_MAX_SAMPLES, ParameterDescriptor(
            read_only=True, type=ParameterType.PARAMETER_INTEGER,
            description="Queue depth of each subscription (keep last)"))
        self.declare_parameter("flush_period", FLUSH_PERIOD_S, ParameterDescriptor(
            read_only=True, type=ParameterType.PARAMETER_NOT_SET, dynamic_typing=True,
            description="Longest time a message waits in memory before it is in the file [s]"))
        topics = list(self.get_parameter("topics").value)
        output = self.get_parameter("output").value or \
            time.strftime("session_%Y%m%d_%H%M%S")
        self.depth = int(self.get_parameter("depth").value)
        flush_period = self.get_parameter("flush_period").value
        if not topics or not all(isinstance(t, str) and t.strip() for t in topics):
            raise ValueError(f"topics must be a non-empty list of topic names, got {topics!r}")
        if self.depth < 1:
            raise ValueError(f"depth must be at least 1, got {self.depth}")
        if self.depth > FASTRTPS_MAX_SAMPLES and \
                get_rmw_implementation_identifier().startswith("rmw_fastrtps"):
            self.get_logger().warning(
                f"depth {self.depth}: rmw_fastrtps keeps at most {FASTRTPS_MAX_SAMPLES} "
                "messages per subscription (its default resource limits), and past them "
                "drops the newest")
        if isinstance(flush_period, bool) or not isinstance(flush_period, (int, float)) or \
                not 0 < flush_period <= 60:
            raise ValueError(f"flush_period must be in (0, 60] s, got {flush_period!r}")
        self.wanted = [self.resolve_topic_name(t) for t in topics]
        self.bag = BagWriter(Path(output), flush_period, on_error=self._on_bag_error,
                             on_flush=lambda: self._write_counts(complete=False))
        self._recordings: dict[str, TopicRecording | None] = {}
        self._unmatched: set[tuple[str, bytes]] = set()  # (topic, GID) warned about
        self._never_executed = NeverExecuted()
        self._writer = WriteLoop(self.bag)
        self._taker = TakeLoop(self.context, self._writer.put)
        self.create_timer(DISCOVERY_PERIOD_S, self._discover)
        self._discover()
        self.get_logger().info(f"recording {', '.join(self.wanted)} into {self.bag.path}")

    def _discover(self) -> None:
        for topic in self.wanted:
            publishers = self.get_publishers_info_by_topic(topic)
            if topic in self._recordings:
                self._check_matching(topic, publishers)
                continue
            if not publishers:
                continue
            msgtype = publishers[0].topic_type
            offered = [p.qos_profile for p in publishers if p.topic_type == msgtype]
            try:
                cls = message_class(msgtype)
            except ValueError as exc:
                self.get_logger().error(f"{topic}: {exc}; not recorded")
                self._recordings[topic] = None
                continue
            self.bag.add_topic(topic, msgtype, offered)
            qos = subscription_qos(offered, self.depth)
            sub = self.create_subscription(cls, topic, lambda _msg: None, qos, raw=True,
                                           callback_group=self._never_executed)
            self._recordings[topic] = TopicRecording(topic, msgtype, sub, qos)
            self._taker.add(self._recordings[topic])
            self.get_logger().info(
                f"recording {topic} ({msgtype}, "
                f"{'reliable' if qos.reliability == ReliabilityPolicy.RELIABLE else 'best effort'}"
                f", keep last {self.depth})")

    def _check_matching(self, topic: str, publishers) -> None:
        """Warns, once per publisher, of one that cannot match the topic's subscription: best
        effort where it is reliable, or another type."""
        recording = self._recordings[topic]
        if recording is None:
            return
        for p in publishers:
            key = (topic, bytes(p.endpoint_gid))
            if key in self._unmatched:
                continue
            if p.topic_type != recording.msgtype:
                why = f"publishes {p.topic_type}, recorded as {recording.msgtype}"
            elif recording.qos.reliability == ReliabilityPolicy.RELIABLE and \
                    p.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
                why = "offers best effort, and the recording subscribed reliable (its " \
                      "publishers when it started all were; restart the recorder with it up)"
            else:
                continue
            self._unmatched.add(key)
            self.get_logger().warning(f"{topic}: publisher {gid_text(key[1])} of node "
                                      f"{p.node_namespace.rstrip('/')}/{p.node_name} is not "
                                      f"recorded: it {why}")

    def _on_bag_error(self, message: str) -> None:
        self.get_logger().error(message)

    @property
    def failed(self) -> bool:
        """Whether the recording stopped on a failed write (or its take or writer thread
        failed)."""
        return self.bag.error is not None or self._taker.error is not None or \
            self._writer.error is not None

    def counts(self, complete: bool) -> dict:
        """What ``record_counts.yaml`` holds: per topic, its type, the messages received,
        written, lost (sequence gaps), sent before the first one received and out of order,
        each publisher's counts, and the bag's state. ``written`` counts what is in the
        file's complete chunks (after a failed write, what the repair recovers)."""
        written = self.bag.flushed_counts
        topics = {}
        for topic, recording in list(self._recordings.items()):  # the main thread adds
            if recording is None:
                continue
            publishers = recording.publishers()
            topics[topic] = {
                "type": recording.msgtype,
                "received": sum(p.received for p in publishers),
                "written": written.get(topic, 0),
                "lost": sum(p.lost for p in publishers),
                "before_first": sum(p.before_first for p in publishers),
                "out_of_order": sum(p.out_of_order for p in publishers),
                "take_lag_max_ms": round(recording.take_lag_max_ns * 1e-6, 3),
                "publishers": [{"gid": gid_text(p.publisher), "received": p.received,
                                "lost": p.lost, "before_first": p.before_first,
                                "out_of_order": p.out_of_order,
                                "rate_hz": round(p.rate_hz, 3)} for p in publishers],
            }
        error = self.bag.error or (None if self._taker.error is None else
                                   f"the take thread failed: {self._taker.error!r}")
        return {"complete": complete and error is None,
                "error": error, "dropped_after_error": self.bag.dropped,
                "writer_backlog_max": self._writer.backlog_max, "topics": topics}

    def _write_counts(self, complete: bool) -> None:
        """``record_counts.yaml``, replaced whole (a kill leaves the previous one)."""
        path = self.bag.path / COUNTS_FILE
        tmp = path.with_suffix(".yaml.tmp")
        try:
            tmp.write_text(yaml.safe_dump(self.counts(complete), sort_keys=False))
            os.replace(tmp, path)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            self.get_logger().error(f"cannot write {path}: {exc}")

    def close(self) -> None:
        """Takes what the subscriptions still hold, writes it, finishes the bag and the
        counts, and logs them."""
        try:
            self._taker.stop()
        except RuntimeError as exc:
            self.get_logger().error(str(exc))
        self._writer.stop()
        self.bag.close()
        for recording in self._recordings.values():
            if recording is not None:
                recording.taker.close()
        self._write_counts(complete=True)
        counts = self.counts(complete=True)
        for topic, c in counts["topics"].items():
            each = "; ".join(f"{p['gid']}: {p['received']} received, {p['lost']} lost, "
                             f"{p['before_first']} before its first, {p['rate_hz']:g} Hz"
                             for p in c["publishers"])
            self.get_logger().info(
                f"{topic}: {c['received']} received, {c['written']} written, {c['lost']} "
                f"lost, {c['before_first']} sent before the first received, "
                f"{c['out_of_order']} out of order ({len(c['publishers'])} publishers: "
                f"{each})")
        if not counts["topics"]:
            self.get_logger().info("nothing recorded")
        self.get_logger().info(f"wrote {self.bag.path}" if counts["error"] is None else
                               f"{self.bag.path} is not finished: {counts['error']}")


def _record(node: RecorderNode, stopped: Callable[[], bool]) -> None:
    """Spins discovery until ``stopped()``, or until the recording failed."""
    import rclpy

    while not stopped() and not node.failed and rclpy.ok(context=node.context):
        rclpy.spin_once(node, timeout_sec=SPIN_S)


def main(args=None) -> int:
    """Console script: records until Ctrl-C or SIGTERM (exit 0); exits 1 when a write failed,
    2 for unusable parameters."""
    made: list[RecorderNode] = []

    def make() -> RecorderNode:
        made.append(RecorderNode())
        return made[-1]

    status = run_node("surgical_cut_record", make, _record, args, finish=RecorderNode.close)
    return 1 if status == 0 and made and made[0].failed else status


if __name__ == "__main__":
    sys.exit(main())
