"""The fake tool's ``device:=hand``: a haptic device in a hand, moved by the node's wrenches.

Its ticks (``HandLoop``) without ROS; the node's parameters and its wrench subscription in
this process; and the closed loop over DDS, fake tool and node as processes.
"""

import math
import re

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from shape_msgs.msg import Mesh

from surgical_cut import default_scene_path, load_scene
from surgical_cut.haptics import HapticDevice, press_cut_withdraw
from msg_adapters import decode_wrench_force
from surgical_cut.ros.fake_tool import CUT_START_OFFSET, FakeToolNode, HandLoop
from surgical_cut.ros.qos import SURFACE_QOS, WRENCH_QOS

STARTUP_S = 90.0
RATE = 1000.0
SLOW_CUT = 0.005  # [m/s] the hand test's cut
TOP = np.array([0.0, -0.01, 0.01])  # the default block's top face, 10 mm before its middle


def _loop(lead_ticks=5, **device):
    script = press_cut_withdraw(TOP)
    steps = round(script.duration * RATE)
    return HandLoop(HapticDevice(script, rate=RATE, **device), lead_ticks, steps), script


def test_without_force_the_device_holds_its_start_then_follows_the_hand():
    loop, script = _loop(lead_ticks=5)
    assert loop.total == 5 + 1 + 2750
    held = loop.advance(np.zeros(3), 6)
    np.testing.assert_array_equal(held, np.tile(script.target(0.0), (6, 1)))
    assert loop.device.time == 0.0  # the lead-in does not step the device
    rest = loop.advance(np.zeros(3), 10 ** 9)  # far past the end: capped at the script's
    assert len(rest) == 2750 and loop.done and loop.ticks == loop.total
    assert len(loop.advance(np.zeros(3), 10 ** 9)) == 0
    # the hand's spring leads the device along the press, the cut and the withdrawal
    t = np.arange(1, 2751) / RATE
    lag = np.linalg.norm(rest - np.array([script.target(s) for s in t]), axis=1)
    assert lag.max() < 1e-3  # [m]: the hand's lag; the device ends near the script's end
    assert loop.peak_force == 0.0 and loop.work == 0.0


def test_ticks_caught_up_at_once_are_the_ticks_stepped_one_by_one():
    force = np.array([0.0, -0.05, 0.3])
    one, _ = _loop(lead_ticks=3)
    many, _ = _loop(lead_ticks=3)
    stepped = np.concatenate([one.advance(force, k) for k in range(1, 404)])
    caught_up = np.concatenate([many.advance(force, 100), many.advance(force, 403)])
    np.testing.assert_array_equal(stepped, caught_up)
    assert one.peak_force == many.peak_force == pytest.approx(np.linalg.norm(force))
    assert one.work == many.work


def test_a_tissue_that_pushes_back_stops_the_press_and_takes_the_work():
    """The loop closed on a stiff floor at the top face, one tick late (as the node's answer
    to the last pose): the device stops above the pressed target, the floor felt; stable."""
    stiffness = 2000.0  # [N/m]
    loop, script = _loop(lead_ticks=0)
    force, lowest = np.zeros(3), np.inf
    while not loop.done:
        (position,) = loop.advance(force, loop.ticks + 1)
        depth = TOP[2] - position[2]
        force = np.array([0.0, 0.0, stiffness * depth if depth > 0 else 0.0])
        lowest = min(lowest, position[2])
    pressed = TOP[2] - 0.004
    # the hand's 300 N/m against the floor's 2000 N/m: the device stops 4 mm * 300 / 2300
    # below the face, pressing with about 1 N
    assert lowest > pressed + 0.003 and lowest < TOP[2]
    assert loop.peak_force == pytest.approx(stiffness * 0.004 * 300 / 2300, rel=0.2)
    assert math.isfinite(loop.work) and abs(loop.work) < 1e-3  # an elastic floor gives back
    assert np.isfinite(loop.device.position).all()


@pytest.mark.parametrize("frame", ["", "tissue", "a_longer_frame_name"])
def test_wrench_bytes_give_stamp_frame_and_force(frame):
    msg = WrenchStamped()
    msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec = frame, 12, 345
    msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = 0.5, -1.25, 3.0
    msg.wrench.torque.x = 7.0
    data = serialize_message(msg)
    stamp, got_frame, force = decode_wrench_force(data)
    assert (stamp, got_frame) == (12_000_000_345, frame)
    np.testing.assert_array_equal(force, [0.5, -1.25, 3.0])
    for bad in (data[:-1], data + bytes(8), b"\x00\x07" + data[2:], b""):
        with pytest.raises(ValueError):
            decode_wrench_force(bad)


def _tool(context, **params):
    return FakeToolNode(context=context, parameter_overrides=[
        Parameter(name, value=value) for name, value in params.items()])


@pytest.mark.parametrize("params, words", [
    ({"device": "glove"}, "device must be '' (the scripted trajectory) or 'hand'"),
    ({"device": "hand", "device_mass": 0.0}, "device_mass must be a positive number"),
    ({"device": "hand", "hand_stiffness": -1.0}, "hand_stiffness must be a positive number"),
    ({"device": "hand", "hand_damping": -1.0}, "hand_damping must be a non-negative number"),
    ({"device": "hand", "press_depth": float("nan")}, "press_depth must be a non-negative"),
])
def test_bad_device_parameters_are_refused_with_the_reason(rclpy_context, params, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        _tool(rclpy_context, **params)


def test_hand_script_starts_before_the_middle_of_the_top_face(rclpy_context):
    tool = _tool(rclpy_context, device="hand", lead_in=0.5, rate=500.0, cut_length=0.01)
    try:
        lo, hi = load_scene(default_scene_path()).bounds
        top = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2]]) + CUT_START_OFFSET
        script = tool.device.script
        np.testing.assert_allclose(script.target(0.0), top + [0.0, 0.0, 0.005])
        np.testing.assert_allclose(script.target(1.0), top - [0.0, 0.0, 0.004])  # pressed
        np.testing.assert_allclose(script.target(script.duration),
                                   top + [0.0, 0.01, 0.005])  # cut 10 mm, withdrawn
        assert tool.trajectory is None and tool.device.dt == 1 / 500
        assert tool.duration == script.duration == 2.25
        assert tool.hand.total == 250 + 1 + 1125
    finally:
        tool.destroy_node()


def test_the_newest_wrench_in_the_tools_frame_becomes_the_force(rclpy_context, spin_until):
    import rclpy

    tool = _tool(rclpy_context, device="hand")
    node = rclpy.create_node("node", context=rclpy_context)
    try:
        pub = node.create_publisher(WrenchStamped, "tool/servo_cf", WRENCH_QOS)
        assert spin_until(tool, lambda: pub.get_subscription_count() == 2, 10.0)  # two: the
        # device's subscription and the answers'
        msg = WrenchStamped()

        def send_until_taken(stamp_s, frame, force):
            msg.header.frame_id, msg.header.stamp.sec = frame, stamp_s
            msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = force
            seen = tool.wrenches + tool.wrenches_ignored

            def taken():  # best effort: sent again until one is taken
                pub.publish(msg)
                tool.take_wrenches()
                return tool.wrenches + tool.wrenches_ignored > seen
            assert spin_until(node, taken, 10.0)

        send_until_taken(5, "tissue", (0.0, 0.0, 1.5))
        np.testing.assert_array_equal(tool.force, [0.0, 0.0, 1.5])
        assert tool.force_stamp_ns == 5_000_000_000
        send_until_taken(6, "elsewhere", (9.0, 0.0, 0.0))  # not the tool's frame: ignored
        send_until_taken(7, "tissue", (0.0, 0.0, float("nan")))  # not finite: ignored
        send_until_taken(4, "tissue", (0.0, 0.0, 3.0))  # answers an older pose: ignored
        np.testing.assert_array_equal(tool.force, [0.0, 0.0, 1.5])
        assert tool.wrenches_ignored >= 2
        send_until_taken(5, "tissue", (0.0, 0.0, 2.0))  # the same pose answered again
        np.testing.assert_array_equal(tool.force, [0.0, 0.0, 2.0])
    finally:
        node.destroy_node()
        tool.destroy_node()


def test_hand_on_the_fake_tool_feels_the_node_and_publishes_its_whole_script(
        rclpy_context, ros_env, processes, spin_until):
    import rclpy

    node_proc = processes("surgical_cut.ros.node", {"device": "cpu"}, env=ros_env)
    client = rclpy.create_node("checker", context=rclpy_context)
    meshes = []
    client.create_subscription(Mesh, "tissue/mesh", meshes.append, SURFACE_QOS)
    try:  # the node is ready once it publishes its rest shape
        assert spin_until(client, lambda: meshes or node_proc.poll() is not None, STARTUP_S)
        assert node_proc.poll() is None, node_proc.stderr.read()[-3000:]
        # a slow cut (4 s) so that frames run while the blade is in the tissue, even on a
        # machine whose other core is busy
        tool = processes("surgical_cut.ros.fake_tool", {"device": "hand", "rate": RATE,
                                                        "speed": SLOW_CUT}, env=ros_env)
        assert spin_until(client, lambda: tool.poll() is not None
                          or node_proc.poll() is not None, 120.0), "the fake tool hangs"
        assert node_proc.poll() is None, node_proc.stderr.read()[-3000:]
    finally:
        client.destroy_node()
    _, err = tool.communicate(timeout=30)
    assert tool.returncode == 0, err
    assert "Traceback" not in err
    done = re.search(r"hand done: (\d+) ticks \((\d+) device steps\), (\d+) wrenches.*, "
                     r"peak force (\S+) N, work on the device (\S+) J", err)
    assert done, err
    ticks, steps, wrenches = (int(done[i]) for i in (1, 2, 3))
    peak, work = float(done[4]), float(done[5])
    duration = press_cut_withdraw(TOP, speed=SLOW_CUT).duration  # 5.75 s
    lead_in = 1.0  # the fake tool's default
    # the whole script, after the held lead-in
    assert steps == round(duration * RATE)
    assert 0 < ticks - duration * RATE <= lead_in * RATE + 1
    assert wrenches > 0
    assert math.isfinite(peak) and peak > 0.0 and math.isfinite(work), err[-3000:]
