"""The node's haptic process on its own: it answers poses over DDS from the latest model it
was sent, hands its reports to the node as they come and its last ones at close, and is
gone after close."""

import os
import subprocess
import sys

import numpy as np
from geometry_msgs.msg import PoseStamped

from msg_adapters import decode_wrench_force
from surgical_cut.haptics import LocalModel
from surgical_cut.ros.haptic_process import HapticEndpoints, HapticProcess
from surgical_cut.ros.qos import FAKE_TOOL_QOS
from surgical_cut.ros.wrench_server import WrenchConfig

UP = np.array([0.0, 0.0, 1.0])


def _process(domain_id, priority=0):
    config = WrenchConfig("PoseStamped", "tissue", (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0), 0.01,
                          "local", 1.0 / 60.0, 1000.0, (0.0, 0.0, 0.0), 2.0)
    endpoints = HapticEndpoints("haptic_test", "/", "/tool/measured_cp", "/tool/servo_cf",
                                domain_id, 0.0, priority)
    return HapticProcess(config, endpoints)


def test_the_haptic_process_answers_from_its_model_and_hands_over_every_report(
        rclpy_context, domain_id, spin_until):
    import rclpy

    haptics = _process(domain_id)
    node = rclpy.create_node("pose_source", context=rclpy_context)
    try:
        # pressed 1 mm into a contact of 0.2 N and 100 N/m: 0.3 N up
        haptics.update(LocalModel(position=np.zeros(3), force=0.2 * UP, normal=UP,
                                  stiffness=100.0))
        pub = node.create_publisher(PoseStamped, "/tool/measured_cp", FAKE_TOOL_QOS)
        assert spin_until(node, lambda: pub.get_subscription_count() > 0, 30.0)
        msg = PoseStamped()
        msg.header.frame_id = "tissue"
        msg.pose.position.z, msg.pose.orientation.w = -0.001, 1.0
        sent, answers = [], []

        def answered() -> bool:  # a pose a turn until the child has answered ten
            msg.header.stamp.nanosec = 1000 * (len(sent) + 1)
            sent.append(msg.header.stamp.nanosec)
            pub.publish(msg)
            answers.extend(haptics.take_answers())
            return len(answers) >= 10

        assert spin_until(node, answered, 30.0)
        haptics.close()
        answers.extend(haptics.take_answers())  # the last reports, after the child is gone
        assert not haptics.alive
        stamps = [stamp for stamp, _, _ in answers]
        assert stamps == sorted(stamps) and set(stamps) <= set(sent)
        for stamp, data, late in answers:
            got_stamp, frame, force = decode_wrench_force(data)
            assert (got_stamp, frame) == (stamp, "tissue")
            np.testing.assert_allclose(force, 0.3 * UP, rtol=1e-9)
            assert late is None or late >= 0.0
    finally:
        haptics.close()
        node.destroy_node()


def test_a_closed_haptic_process_is_gone_and_closing_again_does_nothing(domain_id):
    haptics = _process(domain_id)
    assert haptics.alive
    haptics.close()
    haptics.close()
    assert not haptics.alive and haptics.take_answers() == []


def _may_take_fifo() -> bool:
    """Whether this machine lets a process of this user take SCHED_FIFO (tried on a child
    so that the test process keeps its own policy)."""
    pid = os.fork()
    if pid == 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except OSError:
            os._exit(1)
        os._exit(0)
    return os.waitpid(pid, 0)[1] == 0


def test_a_haptic_priority_makes_the_child_real_time_or_says_why_not(domain_id):
    haptics = _process(domain_id, priority=10)
    try:
        if _may_take_fifo():
            assert haptics.warning is None
            assert os.sched_getscheduler(haptics.pid) == os.SCHED_FIFO
            assert os.sched_getparam(haptics.pid).sched_priority == 10
        else:
            assert "real-time priority 10" in haptics.warning
            assert os.sched_getscheduler(haptics.pid) == os.SCHED_OTHER
    finally:
        haptics.close()


def test_what_the_haptic_process_imports_leaves_warp_and_the_simulation_out():
    # the spawned child imports this module (and what its arguments' classes need) afresh
    code = ("import sys, surgical_cut.ros.haptic_process; "
            "print(sorted(m for m in ('warp', 'surgical_cut.simulation', 'trimesh') "
            "if m in sys.modules))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True).stdout.strip()
    assert loaded == "[]"


def test_reports_wait_in_the_child_while_the_pipe_is_full_and_arrive_in_order():
    import multiprocessing
    from collections import deque

    from surgical_cut.ros.haptic_process import send_what_fits

    node_end, child_end = multiprocessing.Pipe(duplex=False)  # as the child's reports go
    reports = [(stamp, bytes(120), 0.001) for stamp in range(5000)]  # ~700 kB: many pipes full
    pending = deque(reports)
    send_what_fits(child_end, pending)  # returns with the pipe full: the node is not reading
    assert 0 < len(pending) < len(reports)
    received = []
    while pending or node_end.poll():
        while node_end.poll():
            received.extend(node_end.recv())
        send_what_fits(child_end, pending)
    assert received == reports
