"""The tool in the picture: blade and capsule coloured by what the tool does, the contact force
as an arrow, and the node publishing both as it runs."""

import numpy as np
import pytest
from visualization_msgs.msg import Marker, MarkerArray

from surgical_cut.quaternions import quat_to_matrix
from surgical_cut.ros.qos import TOOL_QOS
from surgical_cut.ros.tool_markers import force_marker, tool_markers
from surgical_cut.viewers.style import FORCE_ARROW_M_PER_N, STATE_RGBA

MS = 1_000_000


def _rgba(marker):
    return (marker.color.r, marker.color.g, marker.color.b)


def test_the_capsule_lies_along_the_blade_and_takes_the_state_colour():
    blade = np.array([[0.01, 0.0, 0.0], [0.01, 0.03, 0.04]])
    line, capsule = tool_markers(blade, 0.0015, "cutting", stamp_ns=5 * MS,
                                 frame_id="tissue").markers
    assert line.type == Marker.LINE_LIST and [p.y for p in line.points] == [0.0, 0.03]
    assert capsule.type == Marker.CYLINDER and capsule.header.frame_id == "tissue"
    o, c = capsule.pose.orientation, capsule.pose.position
    axis = quat_to_matrix(np.array([o.x, o.y, o.z, o.w])) @ [0.0, 0.0, 1.0]
    np.testing.assert_allclose(axis, [0.0, 0.6, 0.8], atol=1e-12)  # the cylinder's z
    np.testing.assert_allclose([c.x, c.y, c.z], blade.mean(axis=0))
    assert (capsule.scale.x, capsule.scale.z) == pytest.approx((0.003, 0.05))
    assert _rgba(line) == pytest.approx(STATE_RGBA["cutting"][:3])
    assert capsule.header.stamp.nanosec == 5 * MS
    with pytest.raises(ValueError, match="free, pushing, cutting"):
        tool_markers(blade, 0.0015, "dancing", stamp_ns=0, frame_id="tissue")


def test_the_force_arrow_grows_with_the_force_and_goes_without_one():
    arrow = force_marker(np.array([0.0, 0.0, 0.01]), np.array([0.0, 0.0, 0.2]), stamp_ns=0,
                         frame_id="tissue")
    assert arrow.type == Marker.ARROW and arrow.action == Marker.ADD
    assert arrow.points[1].z - arrow.points[0].z == pytest.approx(0.2 * FORCE_ARROW_M_PER_N)
    none = force_marker(np.zeros(3), np.zeros(3), stamp_ns=0, frame_id="tissue")
    assert none.action == Marker.DELETE


def test_the_node_shows_the_tool_free_pushing_and_cutting(make_node, rclpy_context,
                                                        spin_until):
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message

    node = make_node(device="cpu", frame_rate=10.0)  # the default scene
    checker = __import__("rclpy").create_node("checker", context=rclpy_context)
    got = {"tool": [], "force": []}
    checker.create_subscription(MarkerArray, "tool/markers", got["tool"].append, TOOL_QOS)
    checker.create_subscription(Marker, "tool/force", got["force"].append, TOOL_QOS)
    stamp = iter(range(1, 10_000))

    def frame(*positions):
        for p in positions:
            m = PoseStamped()
            m.header.frame_id = "tissue"
            m.header.stamp.nanosec = next(stamp) * MS
            (m.pose.position.x, m.pose.position.y, m.pose.position.z), m.pose.orientation.w = \
                p, 1.0
            node.take_pose(serialize_message(m), {})
        before = len(got["tool"])
        node.run_frames()
        assert spin_until(checker, lambda: len(got["tool"]) > before, 10.0)
        return tuple(got["tool"][-1].markers[0].color.__getattribute__(c) for c in "rgb")

    try:
        assert spin_until(checker, lambda: node.tool_pub.get_subscription_count() > 0 and
                          node.force_pub.get_subscription_count() > 0, 10.0)
        top = node.scene.bounds[1, 2]
        assert frame((0.0, 0.0, top + 0.01)) == pytest.approx(STATE_RGBA["free"][:3])
        # the upright blade pressed tip first 2.4 mm into the top: along its axis it pushes
        states = [frame((0.0, 0.0, top + 0.0024 - 0.0002 * k)) for k in range(25)]
        assert STATE_RGBA["pushing"][:3] == pytest.approx(states[-1])
        assert spin_until(checker, lambda: got["force"] and
                          got["force"][-1].action == Marker.ADD, 10.0)
        sideways = [(0.0, y, 0.0) for y in np.linspace(-0.03, 0.0, 40)]  # in from the side
        assert frame(*sideways) == pytest.approx(STATE_RGBA["cutting"][:3])
        status = got["tool"][-1].markers[2]  # what RViz shows of the diagnostics
        assert status.type == Marker.TEXT_VIEW_FACING and "frames/s, tool cutting" in status.text
    finally:
        checker.destroy_node()


def test_the_shipped_rviz_config_shows_the_nodes_topics_in_the_tissue_frame():
    from pathlib import Path

    import yaml

    config = yaml.safe_load((Path(__file__).parents[1] / "config" / "surgical_cut.rviz")
                            .read_text())
    manager = config["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "tissue"
    topics = {d["Topic"]["Value"]: d for d in manager["Displays"] if "Topic" in d}
    assert set(topics) == {"/tissue/surface", "/tool/markers", "/tool/force"}
    # the surface is latched (transient local): a display must ask for it so to get it
    assert topics["/tissue/surface"]["Topic"]["Durability Policy"] == "Transient Local"
    assert all(t["Topic"]["Reliability Policy"] == "Reliable" for t in topics.values())
