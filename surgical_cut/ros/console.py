"""The shared body of the console scripts: init, build the node, run it, shut down cleanly."""

from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from surgical_cut import SceneError

#: What a node's constructor raises for settings it cannot use (ParameterValueError and
#: the trajectory checks are ValueErrors).
USAGE_ERRORS = (SceneError, ValueError, ParameterException, NameValidationException)


def run_node(prog: str, make_node: Callable[[], Node], work: Callable[[Node], object],
             args=None, finish: Callable[[Node], object] | None = None) -> int:
    """Runs a node as a console script.

    Settings the node refuses are printed as ``<prog>: error: <reason>`` (no traceback) with
    exit status 2; Ctrl-C and SIGTERM end ``work`` cleanly with status 0. ``finish`` runs
    before the node is destroyed, however it ended.
    """
    rclpy.init(args=args)
    try:
        node = make_node()
    except USAGE_ERRORS as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        work(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if finish is not None:
            finish(node)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
