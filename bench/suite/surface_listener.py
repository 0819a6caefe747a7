"""A second process for the suite's publish cost: prints the arrival time [ns since the
epoch] of each tissue/mesh it receives, raw (never deserialised), until SIGTERM."""

import signal
import sys
import time

import rclpy
from rclpy.signals import SignalHandlerOptions
from shape_msgs.msg import Mesh

from surgical_cut.ros.qos import SURFACE_QOS


def main() -> int:
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("surface_listener")
    node.create_subscription(Mesh, "tissue/mesh", lambda _: print(time.time_ns(), flush=True),
                             SURFACE_QOS, raw=True)
    while not stop:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
