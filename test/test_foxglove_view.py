"""The Foxglove view against the SDK's real WebSocket server, read by a real WebSocket client
speaking the Foxglove protocol: the channels it advertises, scene messages decoded with the
schema the server advertised, the JSON channels; the SDK kept out of the core's imports; the
shipped layout naming what the view serves.

Every wait is on a condition with a deadline; a test that needs a subscription to be live
either waits for a latched message (sent once the subscription is) or repeats its message
until one arrives.
"""

from __future__ import annotations

import base64
import json
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.sync.client import connect

from surgical_cut import Simulation, default_scene_path, load_scene
from surgical_cut.quaternions import quat_to_matrix
from surgical_cut.shapes import box_surface
from surgical_cut.viewers import TOPICS, FoxgloveView
from surgical_cut.viewers.scene_proto import surface_update
from surgical_cut.viewers.style import (CUT_RGBA, FORCE_ARROW_M_PER_N, STATE_RGBA,
                                        TISSUE_RGBA, vertex_colors)

#: The protocol the SDK's server speaks (the Foxglove WebSocket protocol, as the SDK names
#: it since it took it over from foxglove.websocket.v1).
SUBPROTOCOL = "foxglove.sdk.v1"
DEADLINE_S = 20.0
#: How long one receive waits while a test repeats a message until a subscription is live.
POLL_S = 0.05
LAYOUT = Path(__file__).resolve().parents[1] / "config" / "foxglove_layout.json"
SCENE_TOPICS = (TOPICS["tissue"], TOPICS["tool"], TOPICS["force_arrow"])
JSON_TOPICS = (TOPICS["force"], TOPICS["timings"])


def message_class(channel: dict):
    """The protobuf class of an advertised channel, built from the FileDescriptorSet the
    server sent (files added after those they import)."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool, pending = descriptor_pool.DescriptorPool(), {f.name: f for f in fds.file}
    while pending:
        ready = [f for f in pending.values() if not set(f.dependency) & set(pending)]
        assert ready, f"the schema's files import what it lacks: {sorted(pending)}"
        for f in ready:
            pool.Add(f)
            del pending[f.name]
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


class Client:
    """A Foxglove WebSocket client: the channels the server advertised (by topic) and the
    messages of the client's subscriptions (by topic, decoded with the advertised schema)."""

    def __init__(self, ws):
        self.ws = ws
        self.channels: dict[str, dict] = {}
        self.messages: dict[str, list] = {}
        self._topics: dict[int, str] = {}  # subscription id -> topic
        self._decoders: dict[str, object] = {}

    def wait(self, condition, what: str, poll=None) -> None:
        """Receives until ``condition()`` holds; ``poll()``, if given, runs before each
        receive (which then waits at most POLL_S). Fails after DEADLINE_S."""
        deadline = time.monotonic() + DEADLINE_S
        while not condition():
            left = deadline - time.monotonic()
            assert left > 0, f"no {what} within {DEADLINE_S} s"
            if poll is not None:
                poll()
            try:
                self._take(self.ws.recv(timeout=min(left, POLL_S) if poll else left))
            except TimeoutError:
                pass

    def subscribe(self, *topics: str) -> None:
        subs = []
        for topic in topics:
            sub_id = len(self._topics) + 1
            self._topics[sub_id] = topic
            self.messages.setdefault(topic, [])
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def _take(self, raw) -> None:
        if isinstance(raw, str):
            msg = json.loads(raw)
            if msg["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in msg["channels"]})
            return
        if raw[0] != 1:  # not MessageData (time, service responses, ...)
            return
        sub_id, _log_time = struct.unpack_from("<IQ", raw, 1)
        topic = self._topics[sub_id]
        self.messages[topic].append(self._decode(topic, raw[13:]))

    def _decode(self, topic: str, payload: bytes):
        channel = self.channels[topic]
        if channel["encoding"] == "json":
            return json.loads(payload)
        assert channel["encoding"] == "protobuf"
        if topic not in self._decoders:
            self._decoders[topic] = message_class(channel)
        return self._decoders[topic].FromString(payload)


@pytest.fixture
def view():
    v = FoxgloveView(port=0)  # a free port, which the view reports
    yield v
    v.close()


@pytest.fixture
def client(view):
    with connect(view.url, subprotocols=[SUBPROTOCOL], max_size=None,
                 open_timeout=DEADLINE_S) as ws:
        c = Client(ws)
        c.wait(lambda: set(TOPICS.values()) <= set(c.channels), "advertisement of every channel")
        yield c


def _rgba(color) -> tuple:
    return (color.r, color.g, color.b, color.a)


def _box():
    v, t = box_surface(np.array([0.06, 0.04, 0.02]), 0.01)
    return v.astype(np.float32), t.astype(np.int32)


def test_importing_the_core_does_not_import_the_sdk():
    code = ("import sys, surgical_cut, surgical_cut.simulation, surgical_cut.viewers, "
            "surgical_cut.viewers.foxglove_view; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'foxglove'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)
    assert out.stdout.strip() == "[]"


def test_a_missing_sdk_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "foxglove", None)  # `import foxglove` now fails
    with pytest.raises(RuntimeError, match="pip install foxglove-sdk"):
        FoxgloveView(port=0)


def test_the_server_advertises_every_channel_with_its_schema(view, client):
    assert client.ws.subprotocol == SUBPROTOCOL
    for topic in SCENE_TOPICS:
        c = client.channels[topic]
        assert (c["schemaName"], c["encoding"], c["schemaEncoding"]) == \
            ("foxglove.SceneUpdate", "protobuf", "protobuf")
    for topic, name in zip(JSON_TOPICS, ("surgical_cut.Force", "surgical_cut.FrameTimings")):
        c = client.channels[topic]
        assert (c["schemaName"], c["encoding"], c["schemaEncoding"]) == \
            (name, "json", "jsonschema")
        assert json.loads(c["schema"])["type"] == "object"


def test_a_subscriber_gets_the_surface_as_indexed_coloured_triangles(view, client):
    vertices, triangles = _box()
    walls = np.zeros(len(triangles), bool)
    walls[:4] = True
    # Shown before anyone subscribes: the channel is latched, so the subscriber gets it.
    view.show_surface(vertices, triangles, walls, stamp_ns=3_000_000_005)
    client.subscribe(TOPICS["tissue"])
    got = client.messages[TOPICS["tissue"]]
    client.wait(lambda: got, "surface")
    (entity,) = got[0].entities
    assert (entity.frame_id, entity.id) == ("tissue", "tissue")
    assert (entity.timestamp.seconds, entity.timestamp.nanos) == (3, 5)
    (prim,) = entity.triangles
    assert len(prim.indices) == 3 * len(triangles)  # the surface's triangle count
    np.testing.assert_array_equal(np.reshape(prim.indices, (-1, 3)), triangles)
    np.testing.assert_array_equal([(p.x, p.y, p.z) for p in prim.points], vertices)
    colors = np.array([_rgba(c) for c in prim.colors])
    cut = np.zeros(len(vertices), bool)
    cut[triangles[walls].ravel()] = True
    np.testing.assert_allclose(colors[cut], np.broadcast_to(CUT_RGBA, (cut.sum(), 4)),
                               atol=1e-6)
    np.testing.assert_allclose(colors[~cut], np.broadcast_to(TISSUE_RGBA, ((~cut).sum(), 4)),
                               atol=1e-6)
    # The subscription is live now: a new surface goes straight out.
    smaller = triangles[: len(triangles) // 2]
    view.show_surface(vertices, smaller, np.zeros(len(smaller), bool))
    client.wait(lambda: any(len(m.entities[0].triangles[0].indices) == 3 * len(smaller)
                            for m in got), "the second surface")


def test_tool_force_and_timings(view, client):
    blade = np.array([[0.0, 0.0, 0.005], [0.0, 0.03, 0.045]])
    view.show_tool(blade, 0.0015, "cutting", stamp_ns=7)
    force = np.array([0.0, 0.1, 0.0])
    view.show_force(blade[0], force, stamp_ns=7)
    client.subscribe(*JSON_TOPICS, TOPICS["tool"], TOPICS["force_arrow"])
    tool, arrow = client.messages[TOPICS["tool"]], client.messages[TOPICS["force_arrow"]]
    client.wait(lambda: tool and arrow, "tool and force arrow")

    (entity,) = tool[0].entities
    (line,), (capsule,) = entity.lines, entity.cylinders
    np.testing.assert_allclose([(p.x, p.y, p.z) for p in line.points], blade)
    assert _rgba(line.color) == pytest.approx(STATE_RGBA["cutting"])
    assert (capsule.size.x, capsule.size.z) == pytest.approx((0.003, 0.05))
    o = capsule.pose.orientation
    np.testing.assert_allclose(quat_to_matrix(np.array([o.x, o.y, o.z, o.w])) @ [0, 0, 1],
                               [0.0, 0.6, 0.8], atol=1e-12)  # the cylinder's z: the blade

    (a,) = arrow[0].entities[0].arrows
    assert a.shaft_length + a.head_length == pytest.approx(FORCE_ARROW_M_PER_N * 0.1)
    o = a.pose.orientation
    np.testing.assert_allclose(quat_to_matrix(np.array([o.x, o.y, o.z, o.w])) @ [1, 0, 0],
                               [0.0, 1.0, 0.0], atol=1e-12)  # the arrow's x: the force
    assert (a.pose.position.x, a.pose.position.y, a.pose.position.z) == pytest.approx(blade[0])

    # The JSON channels are not latched: repeat until the subscription is live.
    forces, timings = client.messages[TOPICS["force"]], client.messages[TOPICS["timings"]]
    client.wait(lambda: forces, "force", poll=lambda: view.show_force(blade[0], force, 9))
    assert forces[0]["magnitude"] == pytest.approx(0.1)
    assert forces[0]["force"] == pytest.approx({"x": 0.0, "y": 0.1, "z": 0.0})
    client.wait(lambda: timings, "timings",
                poll=lambda: view.log_timings(2_000_000_001, {"cut": 0.002, "frame": 0.008}))
    assert timings[0]["timestamp"] == {"sec": 2, "nsec": 1}
    assert (timings[0]["cut_ms"], timings[0]["frame_ms"]) == pytest.approx((2.0, 8.0))

    # No force: the arrow goes.
    arrow.clear()
    view.show_force(blade[0], np.zeros(3))
    client.wait(lambda: any(m.deletions for m in arrow), "the arrow's deletion")
    assert [d.id for m in arrow for d in m.deletions] == ["force"]


def test_a_simulation_frame_shows_its_surface_walls_and_tool(view, client):
    sim = Simulation(load_scene(default_scene_path()), device="cpu")
    # A vertical cut into the block's top, then two poses of the blade above it.
    sim.cut(np.array([[[-0.02, 0.0, 0.02], [0.02, 0.0, 0.02], [0.0, 0.0, 0.0]]]))
    sim.push_tool_pose(0.0, [0.0, 0.0, 0.03], [0.0, 0.0, 0.0, 1.0])
    sim.push_tool_pose(0.01, [0.0, 0.0, 0.031], [0.0, 0.0, 0.0, 1.0])
    stats = sim.step(1.0 / 60.0)
    client.subscribe(TOPICS["tissue"], TOPICS["tool"], TOPICS["timings"])
    view.show_simulation(sim, stats, stamp_ns=10)
    got, tool = client.messages[TOPICS["tissue"]], client.messages[TOPICS["tool"]]
    client.wait(lambda: got and tool, "the simulation's surface and tool")

    vertices, triangles = sim.surface()
    walls = sim.cut_walls()
    assert walls.any()
    prim = got[-1].entities[0].triangles[0]
    assert len(prim.indices) == 3 * len(triangles)
    assert len(prim.points) == len(vertices)
    colors = np.array([_rgba(c) for c in prim.colors])
    assert np.isclose(colors, CUT_RGBA, atol=1e-6).all(axis=1).sum() == \
        len(np.unique(triangles[walls]))
    line = tool[-1].entities[0].lines[0]
    np.testing.assert_allclose([(p.x, p.y, p.z) for p in line.points],
                               [[0.0, 0.0, 0.031], [0.0, 0.0, 0.031 + 0.07]], atol=1e-9)
    timings = client.messages[TOPICS["timings"]]
    client.wait(lambda: timings, "timings",
                poll=lambda: view.show_simulation(sim, stats, stamp_ns=10))
    assert timings[0]["frame_ms"] == pytest.approx(1e3 * sum(stats.timings.values()))
    assert timings[0]["substeps_ms"] == pytest.approx(1e3 * stats.timings["substeps"])


def test_the_fast_encoding_decodes_as_the_sdks_own():
    """surface_update against the SDK's message classes, both decoded with the schema."""
    from foxglove import messages as m

    cls = message_class({"schema": base64.b64encode(m.SceneUpdate.get_schema().data),
                         "schemaName": "foxglove.SceneUpdate"})
    vertices, triangles = _box()
    walls = np.arange(len(triangles)) % 7 == 0
    for tri in (triangles, triangles[:0]):
        colors = vertex_colors(len(vertices), tri, walls[: len(tri)])
        ours = surface_update(vertices, tri, colors, frame_id="tissue", entity_id="tissue",
                              stamp_ns=12_000_000_345)
        prim = m.TriangleListPrimitive(
            pose=m.Pose(position=m.Vector3(), orientation=m.Quaternion(w=1.0)),
            points=[m.Point3(x=x, y=y, z=z) for x, y, z in
                    (vertices.tolist() if len(tri) else [])],
            colors=[m.Color(r=r, g=g, b=b, a=a) for r, g, b, a in
                    (colors.astype(np.float64).tolist() if len(tri) else [])],
            indices=tri.ravel().tolist())
        sdk = m.SceneUpdate(entities=[m.SceneEntity(
            timestamp=m.Timestamp(12, 345), frame_id="tissue", id="tissue",
            triangles=[prim])]).encode()
        assert cls.FromString(ours) == cls.FromString(sdk)


def test_bad_input_is_refused(view):
    vertices, triangles = _box()
    with pytest.raises(ValueError, match="wall_mask"):
        view.show_surface(vertices, triangles, np.zeros(3, bool))
    with pytest.raises(ValueError, match="indices"):
        view.show_surface(vertices, triangles + len(vertices), np.zeros(len(triangles), bool))
    with pytest.raises(ValueError, match="free, pushing, cutting"):
        view.show_tool(np.zeros((2, 3)), 0.001, "dancing")
    with pytest.raises(ValueError, match="port"):
        FoxgloveView(port=70000)


def test_a_taken_port_is_an_error_and_close_frees_it(view):
    with pytest.raises(RuntimeError, match="did not start"):
        FoxgloveView(port=view.port)
    view.close()
    view.close()  # a second close does nothing
    with pytest.raises(RuntimeError, match="closed"):
        view.log_timings(None, {"frame": 0.001})
    with socket.socket() as s, pytest.raises(ConnectionRefusedError):
        s.connect(("127.0.0.1", view.port))


def test_the_layout_shows_what_the_view_serves():
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    three_d = panels["3D!tissue"]
    assert three_d["followTf"] == "tissue" and three_d["fixedFrame"] == "tissue"
    assert set(three_d["topics"]) == set(SCENE_TOPICS)
    plotted = {p["value"] for key, cfg in panels.items() if key.startswith("Plot!")
               for p in cfg["paths"]}
    assert "/tool/contact_force.magnitude" in plotted and "/timings.frame_ms" in plotted
    assert {v.split(".")[0] for v in plotted} <= set(JSON_TOPICS)

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + \
            leaves(node["second"])
    assert sorted(leaves(layout["layout"])) == sorted(panels)


def test_the_node_serves_the_view_by_a_parameter_and_refuses_a_taken_port(
        make_node, coarse_scene, view, client):
    from surgical_cut.ros.node import ParameterValueError

    with socket.socket() as s:  # a port free now, for the node's own server
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    node = make_node(device="cpu", scene=str(coarse_scene), foxglove_port=port)
    assert node.foxglove is not None and node.foxglove.port == port
    with connect(node.foxglove.url, subprotocols=[SUBPROTOCOL], max_size=None,
                 open_timeout=DEADLINE_S) as ws:
        node_client = Client(ws)
        node_client.wait(lambda: {"/tissue/scene", "/timings"} <= set(node_client.channels),
                         "the node's channels")
        node_client.subscribe("/tissue/scene")
        node_client.wait(lambda: node_client.messages["/tissue/scene"],
                         "the node's rest surface")
        (prim,) = node_client.messages["/tissue/scene"][0].entities[0].triangles
        assert len(prim.indices) == 3 * len(node.sim.surface()[1])
    with pytest.raises(ParameterValueError, match="foxglove_port"):
        make_node(device="cpu", scene=str(coarse_scene), foxglove_port=view.port)  # taken
