"""Node and fake tool as separate processes over real DDS, checked by a third client."""

import json
import signal

import numpy as np
import pytest
import trimesh
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from shape_msgs.msg import Mesh
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker

from surgical_cut import default_scene_path, load_scene
from surgical_cut.viewers.style import CUT_RGBA
from surgical_cut.ros.qos import DIAGNOSTICS_QOS, SURFACE_QOS
from surgical_cut.trajectories import make_trajectory

STARTUP_S = 90.0


def _call(node, spin_until, client, request):
    assert client.wait_for_service(timeout_sec=30.0)
    future = client.call_async(request)
    assert spin_until(node, future.done, 30.0)
    return future.result()


def _double(name, value):
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                     double_value=value))


def test_fake_tool_drives_node_and_a_client_receives_the_surface(
        rclpy_context, ros_env, processes, spin_until, tmp_path, still_scene):
    import rclpy

    summary = tmp_path / "timing.json"
    # the body comes to rest soon after the tool leaves: the last Marker and Mesh show the
    # same surface
    node_proc = processes("surgical_cut.ros.node", {"device": "cpu", "diagnostics_period": 0.5,
                                                   "summary_file": summary,
                                                   "scene": still_scene}, env=ros_env)
    client = rclpy.create_node("checker", context=rclpy_context)
    got = {"surface": None, "mesh": None, "diagnostics": []}
    client.create_subscription(Marker, "tissue/surface",
                               lambda m: got.__setitem__("surface", m), SURFACE_QOS)
    client.create_subscription(Mesh, "tissue/mesh", lambda m: got.__setitem__("mesh", m),
                               SURFACE_QOS)
    client.create_subscription(DiagnosticArray, "/diagnostics",
                               lambda m: got["diagnostics"].append(m), DIAGNOSTICS_QOS)
    try:
        assert spin_until(client, lambda: got["surface"] is not None and got["mesh"] is not None
                          or node_proc.poll() is not None, STARTUP_S), "no surface published"
        assert node_proc.poll() is None, node_proc.stderr.read()

        tool = processes("surgical_cut.ros.fake_tool", {"trajectory": "circle", "speed": 0.1,
                                                        "rate": 1000.0}, env=ros_env)
        assert spin_until(client, lambda: tool.poll() is not None, 60.0)
        assert tool.returncode == 0, tool.stderr.read()

        def last_status():
            return dict((kv.key, kv.value) for kv in got["diagnostics"][-1].status[0].values)

        # the pose thread queues poses between frames: once the stream is over, the frames
        # take them all
        assert spin_until(client, lambda: last_status()["stream"] == "stale" and
                          last_status()["poses_queued"] == "0", 30.0), last_status()
        # the last Marker, Mesh and status of one frame (they travel on three topics)

        def settled():
            last = dict((kv.key, kv.value) for kv in got["diagnostics"][-1].status[0].values)
            n = len(got["mesh"].triangles)
            return 3 * n == len(got["surface"].points) and last["triangles"] == str(n)

        assert spin_until(client, settled, 10.0)

        # the surface: a triangle list inside the scene, the mesh closed
        bounds = load_scene(default_scene_path()).bounds

        found = []

        def pair():
            marker, mesh = got["surface"], got["mesh"]
            points = np.array([(p.x, p.y, p.z) for p in marker.points])
            v = np.array([(p.x, p.y, p.z) for p in mesh.vertices])
            t = np.array([list(tri.vertex_indices) for tri in mesh.triangles])
            if len(t) == len(points) // 3 and np.array_equal(v[t].reshape(-1, 3), points):
                found[:] = [marker, points, v, t]
            return bool(found)

        assert spin_until(client, pair, 20.0), "the last Marker and Mesh differ"
        marker, points, v, t = found
        assert marker.type == Marker.TRIANGLE_LIST and marker.header.frame_id == "tissue"
        assert len(points) > 0 and len(points) % 3 == 0
        assert np.isfinite(points).all()
        push = 0.01  # the tool pushes the tissue aside as it cuts
        assert (points >= bounds[0] - push).all() and (points <= bounds[1] + push).all()
        closed = trimesh.Trimesh(v, t, process=False)
        assert closed.is_watertight and closed.is_winding_consistent and closed.volume > 0
        # the blade's circle cut a cylinder out: two pieces, its walls coloured as cut
        assert len(closed.split(only_watertight=False)) == 2
        colors = np.array([(c.r, c.g, c.b) for c in marker.colors])
        assert len(colors) == len(points)
        assert np.isclose(colors, CUT_RGBA[:3], atol=1e-6).all(axis=1).sum() > 100

        # the diagnostics saw the fake tool's 1 kHz stream
        values = [dict((kv.key, kv.value) for kv in s.values)
                  for d in got["diagnostics"] for s in d.status]
        assert all(v["device"] == "cpu" for v in values)
        assert values[-1]["triangles"] == str(len(t))
        tool_shape = load_scene(default_scene_path()).tool  # the fake tool's scene
        blade = np.linalg.norm(np.subtract(tool_shape.blade_end, tool_shape.blade_start))
        circle = make_trajectory("circle", bounds, speed=0.1, blade_length=blade)
        moving = int(circle.duration * 1000) + 1  # after a 1 s lead-in at the start pose
        # every moving pose is taken (DDS discovery may eat into the lead-in), none lost
        assert moving <= int(values[-1]["poses_accepted"]) <= 1000 + moving, values[-1]
        assert values[-1]["poses_lost"] == "0" and values[-1]["poses_queued"] == "0"
        assert {"frame_ms_median", "frame_ms_p95", "frame_ms_max", "frame_rate_hz",
                "phyxels"} <= set(values[-1])

        # ~/reset answers, and the surface is published again (same rest shape)
        got["surface"] = None
        reply = _call(client, spin_until, client.create_client(Trigger, "/surgical_cut/reset"),
                      Trigger.Request())
        assert reply.success
        assert spin_until(client, lambda: got["surface"] is not None, 10.0)

        # parameters: a bad frame rate and a read-only one are refused with a reason
        params = client.create_client(SetParameters, "/surgical_cut/set_parameters")
        results = _call(client, spin_until, params, SetParameters.Request(parameters=[
            _double("frame_rate", -5.0)])).results
        assert not results[0].successful and "frame_rate" in results[0].reason
        results = _call(client, spin_until, params, SetParameters.Request(parameters=[
            _double("frame_rate", 30.0)])).results
        assert results[0].successful
        scene = Parameter(name="scene", value=ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value="/tmp/other.yaml"))
        results = _call(client, spin_until, params, SetParameters.Request(parameters=[scene])).results
        assert not results[0].successful and "read-only" in results[0].reason
    finally:
        client.destroy_node()

    # SIGTERM: a clean exit with the timing summary written
    node_proc.send_signal(signal.SIGTERM)
    assert node_proc.wait(30) == 0, node_proc.stderr.read()
    stats = json.loads(summary.read_text())
    assert stats["frames"] > 0 and stats["poses_accepted"] > 1000
    assert stats["stages"]["frame"]["count"] == stats["frames"]
    assert "Traceback" not in node_proc.stderr.read()


@pytest.mark.parametrize("params, words", [
    ({"frame_rate": 0.0}, "frame_rate must be a number in [0.001, 1000]"),
    ({"frame_rate": "fast"}, "frame_rate must be a number"),
    ({"device": "gpu"}, "device must be 'auto'"),
    ({"quaternion_tolerance": -1.0}, "quaternion_tolerance"),
    ({"scene": "/nonexistent/scene.yaml"}, "scene key 'scene'"),
    ({"pose_topic": "bad topic"}, "Invalid topic name"),
])
def test_bad_parameter_stops_the_node_with_the_reason(ros_env, processes, params, words):
    proc = processes("surgical_cut.ros.node", {"device": "cpu", **params}, env=ros_env)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert words in err and "Traceback" not in err


def test_bad_scene_file_stops_the_node_with_the_scene_error(ros_env, processes, tmp_path):
    bad = tmp_path / "scene.yaml"
    bad.write_text(default_scene_path().read_text().replace("poisson_ratio: 0.45",
                                                            "poisson_ratio: 0.7"))
    proc = processes("surgical_cut.ros.node", {"device": "cpu", "scene": bad}, env=ros_env)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert "scene key 'material.poisson_ratio': got 0.7; allowed range is (-1.0, 0.5)" in err
    assert "Traceback" not in err


def test_fake_tool_refuses_an_unknown_trajectory(ros_env, processes):
    proc = processes("surgical_cut.ros.fake_tool", {"trajectory": "zigzag"}, env=ros_env)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and "incision, circle, random" in err and "Traceback" not in err


def test_parameter_file_configures_the_node(rclpy_context, ros_env, processes, spin_until,
                                            tmp_path):
    import rclpy
    import yaml

    config = yaml.safe_load((default_scene_path().parent / "node.yaml").read_text())
    config["surgical_cut"]["ros__parameters"].update(
        {"device": "cpu", "frame_rate": 30, "summary_file": str(tmp_path / "t.json")})
    params = tmp_path / "node.yaml"
    params.write_text(yaml.safe_dump(config))
    proc = processes("surgical_cut.ros.node", env=ros_env, ros_args=["--params-file", params])
    client = rclpy.create_node("checker", context=rclpy_context)
    got = []
    client.create_subscription(Mesh, "tissue/mesh", got.append, SURFACE_QOS)
    try:
        assert spin_until(client, lambda: got or proc.poll() is not None, STARTUP_S)
    finally:
        client.destroy_node()
    proc.send_signal(signal.SIGINT)
    assert proc.wait(30) == 0, proc.stderr.read()
    stats = json.loads((tmp_path / "t.json").read_text())
    assert stats["frame_rate_target_hz"] == 30.0 and stats["device"] == "cpu"
