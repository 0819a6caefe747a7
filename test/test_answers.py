"""A scripted publisher waits for the node's answer to a pose: a wrench with its stamp."""

import time

from geometry_msgs.msg import WrenchStamped

from surgical_cut.ros.answers import Answers
from surgical_cut.ros.qos import WRENCH_QOS


def test_answers_wait_until_a_pose_stamp_is_answered_and_time_out_otherwise(
        rclpy_context, spin_until):
    import rclpy

    tool = rclpy.create_node("tool", context=rclpy_context)
    node = rclpy.create_node("node", context=rclpy_context)
    try:
        answers = Answers(tool, "tool/servo_cf")
        pub = node.create_publisher(WrenchStamped, "tool/servo_cf", WRENCH_QOS)
        assert spin_until(tool, lambda: answers.answerers() == 1 and
                          pub.get_subscription_count() == 1, 10.0)
        assert not answers.wait_for(0, 0.1)  # nothing answered yet
        msg = WrenchStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = 7, 500
        deadline = time.monotonic() + 10.0
        while not answers.wait_for(7_000_000_500, 0.1) and time.monotonic() < deadline:
            pub.publish(msg)  # best effort: until one arrives
        assert answers.latest_ns == 7_000_000_500
        assert answers.wait_for(7_000_000_000, 0.0)  # an earlier pose is answered too
        started = time.monotonic()
        assert not answers.wait_for(7_000_000_501, 0.2)
        assert time.monotonic() - started >= 0.2  # it waited its timeout out
        assert not answers.wait_for(8_000_000_000, 10.0, stopped=lambda: True)
    finally:
        node.destroy_node()
        tool.destroy_node()
