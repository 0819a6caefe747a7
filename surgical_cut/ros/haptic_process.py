"""The node's haptic process (``HapticProcess``): the wrench answers in a process of their
own, beside the node's.

A haptic device waits for each pose's wrench, and the answer must go out at once whatever
a frame is doing. In the node's own process it cannot: a frame launches hundreds of short
kernels, each releasing the interpreter lock and taking it back at once, and a thread
waiting for the lock loses that race for tens of milliseconds (the convoy effect; see
docs/haptics.md). So the answers run in a child process with their own interpreter: it
subscribes to the pose topic itself (DDS delivers each pose to the node and to it), answers
each pose with ``WrenchServer`` (the renderer and the latest frame's local model), publishes
the wrench, and reports each answer to the node (its stamp, its bytes and how long after
the pose's reception it went out). A thread of the node reads those reports as they come,
so the child never waits on a full pipe, whatever the frames do; the frames then count
them, time them and record them in the bag. The node sends each frame's ``LocalModel`` and
its resets down a pipe of their own.

The child never waits for the node: a report goes down its pipe only in writes the pipe takes
at once (an OS pipe that polls writable has room for ``PIPE_BUF`` bytes, and a write of at most
that many is never split; a frame can keep the node's reader from its turn for a long time on
a loaded machine), and waits in the child until then.

The child exits when the node says so, or when the pipe breaks (the node is gone, even
killed); it ignores Ctrl-C, which the node handles.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import select
import signal
import threading
import time
from collections import deque
from dataclasses import dataclass

from .wrench_server import WrenchConfig, WrenchServer

__all__ = ["HapticProcess", "HapticEndpoints", "WrenchAnswer"]

#: [s] how long the node waits for the child to be ready (its imports, its DDS node).
READY_TIMEOUT_S = 60.0
#: [ns] the child's longest wait for a pose before it looks at the pipe again.
_WAIT_NS = 20_000_000
#: [ns] ... while reports wait for room in the pipe.
_RETRY_NS = 1_000_000
#: [bytes] the largest write a pipe that polls writable takes at once, whole (POSIX:
#: PIPE_BUF; Linux: one page), less the length header ``Connection.send_bytes`` puts before it.
_ATOMIC_WRITE = select.PIPE_BUF - 4
#: Reports tried in one write (about 25 fit in ``_ATOMIC_WRITE``).
_REPORTS_PER_WRITE = 32

#: One answer as the child reports it: the pose's stamp [ns], the WrenchStamped CDR bytes
#: and the seconds from the pose's reception by the middleware to the wrench's publication
#: (None when the middleware gave no reception stamp).
WrenchAnswer = tuple[int, bytes, "float | None"]


@dataclass(frozen=True)
class HapticEndpoints:
    """Where the child sits in the ROS graph: its node's ``name`` and ``namespace``, the
    resolved ``pose_topic`` and ``wrench_topic``, the ``domain_id``, ``wrench_rate``
    [Hz] (0: one wrench per pose, else the newest pose's at that rate) and ``priority``:
    the child's real-time priority (``SCHED_FIFO``, 1 to 99; 0 leaves it a normal
    process)."""

    name: str
    namespace: str
    pose_topic: str
    wrench_topic: str
    domain_id: int
    wrench_rate: float
    priority: int = 0


class HapticProcess:
    """The child process that answers poses with wrenches, seen from the node.

    Args:
        config: the answers' settings.
        endpoints: the child's place in the ROS graph.

    Raises:
        RuntimeError: the child did not come up (with its reason).

    ``warning`` says why the child runs without the real-time priority it was asked for
    (None when it has it, or none was asked for).
    """

    def __init__(self, config: WrenchConfig, endpoints: HapticEndpoints):
        context = multiprocessing.get_context("spawn")
        # two one-way OS pipes (a duplex Pipe is a socket, which has no PIPE_BUF guarantee)
        self._reports, child_out = context.Pipe(duplex=False)
        child_in, self._orders = context.Pipe(duplex=False)
        self._process = context.Process(target=serve,
                                        args=(config, endpoints, child_in, child_out),
                                        name="surgical_cut haptics", daemon=True)
        self._process.start()
        child_in.close()
        child_out.close()
        self._closed = False
        self._answers: deque[WrenchAnswer] = deque()
        self._reader: threading.Thread | None = None
        try:
            reply = self._reports.recv() if self._reports.poll(READY_TIMEOUT_S) else \
                ("error", f"not ready in {READY_TIMEOUT_S:g} s")
        except (EOFError, OSError):
            reply = ("error", f"it exited with status {self._process.exitcode}")
        if reply[0] != "ready":
            self.close()
            raise RuntimeError(f"the haptic process failed: {reply[1]}")
        self.warning: str | None = reply[1]
        self._reader = threading.Thread(target=self._read, name="haptic answers",
                                        daemon=True)
        self._reader.start()

    @property
    def pid(self) -> int | None:
        """The child's process id."""
        return self._process.pid

    @property
    def alive(self) -> bool:
        """Whether the child is running."""
        return self._process.is_alive()

    def update(self, model) -> None:
        """Sends a frame's ``LocalModel``."""
        self._send(("model", model))

    def reset(self) -> None:
        """The simulation was reset (the child forgets the model and the last stamp)."""
        self._send(("reset",))

    def take_answers(self) -> list[WrenchAnswer]:
        """The answers the child reported since the last call, oldest first (after
        ``close``, the last of them)."""
        answers = []
        while self._answers:
            answers.append(self._answers.popleft())
        return answers

    def close(self) -> None:
        """Stops the child (it finishes the answer it is on), waits for it and for its last
        reports (``take_answers`` still gives them)."""
        if self._closed:
            return
        self._closed = True
        self._send(("stop",))
        self._process.join(5.0)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join()
        if self._reader is not None:
            self._reader.join()  # the pipe's end: the child is gone
        self._reports.close()
        self._orders.close()

    def _read(self) -> None:
        """The reader thread: the child's reports into ``_answers`` until the pipe ends."""
        try:
            while True:
                self._answers.extend(self._reports.recv())
        except (EOFError, OSError):
            return

    def _send(self, message) -> None:
        try:
            self._orders.send(message)
        except (BrokenPipeError, OSError):  # the child died: the node reports it (alive)
            pass


def serve(config: WrenchConfig, endpoints: HapticEndpoints, orders, reports) -> None:
    """The child's body: a DDS node that answers poses until told to stop; ``orders`` is the
    pipe it reads the node's messages from, ``reports`` the one it writes its answers to."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the node stops the child
    warning = _take_priority(endpoints.priority)  # first: DDS's threads inherit it
    context = None
    try:
        import rclpy
        from geometry_msgs.msg import PoseStamped, TransformStamped, WrenchStamped
        from rclpy.context import Context
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions

        from .qos import POSE_QOS, WRENCH_QOS

        context = Context()
        rclpy.init(context=context, domain_id=endpoints.domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        node = Node(endpoints.name, namespace=endpoints.namespace, context=context,
                    start_parameter_services=False)
        types = {"PoseStamped": PoseStamped, "TransformStamped": TransformStamped}
        sub = node.create_subscription(types[config.pose_type], endpoints.pose_topic,
                                       lambda _: None, POSE_QOS, raw=True)
        pub = node.create_publisher(WrenchStamped, endpoints.wrench_topic, WRENCH_QOS)
        server = WrenchServer(config)
    except Exception as exc:  # noqa: BLE001 - whatever it is, the node reports it
        reports.send(("error", repr(exc)))
        if context is not None:
            context.try_shutdown()
        return
    reports.send(("ready", warning))
    try:
        _answer_poses(server, sub, pub, orders, reports, context, endpoints.wrench_rate,
                      _rclpy)
    finally:
        node.destroy_node()
        context.try_shutdown()


def _take_priority(priority: int) -> str | None:
    """Makes this process real-time (``SCHED_FIFO`` at ``priority``; 0: nothing). Returns
    why it could not (the user lacks the right: an ``rtprio`` limit, or CAP_SYS_NICE), or
    None."""
    if priority <= 0:
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return (f"the haptic process runs without real-time priority {priority} "
                f"(SCHED_FIFO refused: {exc}); see docs/haptics.md")
    return None


def _answer_poses(server: WrenchServer, sub, pub, orders, reports, context, rate: float,
                  _rclpy) -> None:
    """The child's loop: the node's messages, then every pose that came, each answered at
    once (or, with a ``rate``, the newest pose's wrench at that rate)."""
    wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, context.handle)
    period_ns = int(1e9 / rate) if rate > 0 else 0
    next_ns = time.monotonic_ns() + period_ns
    pending: deque[WrenchAnswer] = deque()  # reports the pipe has not taken yet
    while context.ok():
        try:
            while orders.poll():
                message = orders.recv()
                if message[0] == "stop":
                    if pending:  # the node reads until the pipe's end
                        reports.send(list(pending))
                    return
                if message[0] == "model":
                    server.update(message[1])
                elif message[0] == "reset":
                    server.reset()
        except (EOFError, OSError):  # the node is gone
            return
        wait_ns = _WAIT_NS if not period_ns else max(0, next_ns - time.monotonic_ns())
        wait_set.clear_entities()
        with sub.handle:
            wait_set.add_subscription(sub.handle)
            wait_set.wait(min(wait_ns, _RETRY_NS if pending else _WAIT_NS))
        with sub.handle:
            while (taken := sub.handle.take_message(sub.msg_type, True)) is not None:
                data, info = taken
                answer = server.answer(data)
                if answer is not None and not period_ns:
                    pub.publish(answer[1])
                    pending.append(_report(answer, info.get("received_timestamp")))
        if period_ns and time.monotonic_ns() >= next_ns:
            next_ns = max(next_ns + period_ns, time.monotonic_ns())  # no burst after a stall
            if (answer := server.latest()) is not None:
                pub.publish(answer[1])
                pending.append((answer[0], answer[1], None))
        try:
            send_what_fits(reports, pending)
        except (BrokenPipeError, OSError):
            return


def send_what_fits(conn, pending: deque) -> None:
    """Sends the oldest reports down ``conn`` (the write end of a one-way OS pipe) in writes
    it takes without blocking (each at most ``_ATOMIC_WRITE`` bytes, while it polls
    writable), and leaves the rest in ``pending``."""
    room = select.poll()  # poll, not select: any descriptor number
    room.register(conn.fileno(), select.POLLOUT)
    while pending:
        if not room.poll(0):
            return
        count = min(len(pending), _REPORTS_PER_WRITE)
        while True:
            data = pickle.dumps([pending[i] for i in range(count)],
                                protocol=pickle.HIGHEST_PROTOCOL)
            if len(data) <= _ATOMIC_WRITE or count == 1:
                break
            count = max(1, count * _ATOMIC_WRITE // len(data))
        conn.send_bytes(data)
        for _ in range(count):
            pending.popleft()


def _report(answer: tuple[int, bytes], received_ns: int | None) -> WrenchAnswer:
    """An answer as the node gets it, timed from the pose's reception (system clock)."""
    late = (time.time_ns() - received_ns) * 1e-9 if received_ns else None
    return answer[0], answer[1], late
