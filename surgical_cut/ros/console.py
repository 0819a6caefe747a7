"""The shared body of the console scripts: init, build the node, run it, shut down cleanly."""

from __future__ import annotations

import signal
import sys
from typing import Callable

import rclpy
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from surgical_cut import SceneError

#: What a node's constructor raises for settings it cannot use (ParameterValueError and
#: the trajectory checks are ValueErrors).
USAGE_ERRORS = (SceneError, ValueError, ParameterException, NameValidationException)
#: How long a spinning script may take to notice Ctrl-C or SIGTERM [s].
SIGNAL_POLL_S = 0.05


def spin(node: Node, stopped: Callable[[], bool]) -> None:
    """Runs the node's callbacks until ``stopped()``."""
    while not stopped() and rclpy.ok(context=node.context):
        rclpy.spin_once(node, timeout_sec=SIGNAL_POLL_S)


def run_node(prog: str, make_node: Callable[[], Node],
             work: Callable[[Node, Callable[[], bool]], object] = spin, args=None,
             finish: Callable[[Node], object] | None = None) -> int:
    """Runs a node as a console script.

    Settings the node refuses are printed as ``<prog>: error: <reason>`` (no traceback) with
    exit status 2. Ctrl-C and SIGTERM only set a flag that ``work(node, stopped)`` polls
    (by default it spins), so they never cut a callback short: a bag being written gets
    its last message whole. ``finish`` runs before the node is destroyed, however it ended;
    the status is then 0.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signals: list[int] = []
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, lambda received, _frame: signals.append(received))
    try:
        node = make_node()
    except USAGE_ERRORS as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        work(node, lambda: bool(signals))
    except ExternalShutdownException:
        pass
    finally:
        if finish is not None:
            finish(node)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
