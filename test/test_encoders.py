"""CDR encoders vs rclpy.serialization.serialize_message on random input.

Fast CDR leaves alignment padding uninitialised, so "identical" means: the same length and
every byte equal outside the padding, which is located by encoding twice with different pad
bytes. Our bytes must also deserialize (through rclpy) to the reference message.
"""

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, KeyValue
from diagnostic_msgs.msg import DiagnosticStatus as RosStatus
from geometry_msgs.msg import Point, WrenchStamped
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from shape_msgs.msg import Mesh, MeshTriangle
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker

from msg_adapters import (DiagnosticStatus, encode_diagnostics, encode_marker_triangles,
                          encode_mesh, encode_wrench_stamped)
from msg_adapters.cdr import CdrWriter


def assert_same_cdr(reference: bytes, encode, monkeypatch):
    ours = encode()
    monkeypatch.setattr(CdrWriter, "pad_byte", b"\xa5")
    marked = encode()
    monkeypatch.setattr(CdrWriter, "pad_byte", b"\x00")
    assert len(ours) == len(reference)
    a, r = np.frombuffer(ours, np.uint8), np.frombuffer(reference, np.uint8)
    data = a == np.frombuffer(marked, np.uint8)
    mismatch = np.flatnonzero(data & (a != r))
    assert mismatch.size == 0, f"bytes differ at {mismatch[:8]}"
    assert (a[~data] == 0).all()


def _mesh_input(rng, n_vertices, n_triangles):
    v = rng.normal(scale=0.05, size=(n_vertices, 3))
    t = rng.integers(0, max(n_vertices, 1), size=(n_triangles, 3)) if n_vertices else \
        np.zeros((0, 3), int)
    return v, t


def _ros_points(xyz):
    return [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in xyz]


texts = st.text(alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"),
                max_size=12)
stamps = st.integers(0, (2**31 - 1) * 10**9)  # builtin_interfaces/Time: int32 seconds
sizes = st.sampled_from([(0, 0), (3, 1), (4, 2), (5, 3), (7, 5), (13, 11), (31, 64)])


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), size=sizes, frame_id=texts, ns=texts,
       marker_id=st.integers(-2**31, 2**31 - 1), stamp_ns=stamps,
       with_colors=st.booleans())
def test_marker_bytes_match_rclpy(seed, size, frame_id, ns, marker_id, stamp_ns, with_colors):
    rng = np.random.default_rng(seed)
    v, t = _mesh_input(rng, *size)
    colors = rng.random((len(v), 4)).astype(np.float32) if with_colors else None
    color = tuple(float(c) for c in rng.random(4).astype(np.float32))
    m = Marker(type=Marker.TRIANGLE_LIST, action=Marker.ADD, ns=ns, id=marker_id)
    m.header.frame_id = frame_id
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = 1.0
    m.color = ColorRGBA(r=color[0], g=color[1], b=color[2], a=color[3])
    m.points = _ros_points(v[t.ravel()])
    if with_colors:
        m.colors = [ColorRGBA(r=float(a), g=float(b), b=float(c), a=float(d))
                    for a, b, c, d in colors[t.ravel()]]

    def encode():
        return encode_marker_triangles(v, t, stamp_ns=stamp_ns, frame_id=frame_id, ns=ns,
                                       marker_id=marker_id, color_rgba=color,
                                       vertex_colors=colors)

    with pytest.MonkeyPatch.context() as mp:
        assert_same_cdr(serialize_message(m), encode, mp)
    assert deserialize_message(encode(), Marker) == m


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), size=sizes)
def test_mesh_bytes_match_rclpy(seed, size):
    rng = np.random.default_rng(seed)
    v, t = _mesh_input(rng, *size)
    m = Mesh(triangles=[MeshTriangle(vertex_indices=np.asarray(x, np.uint32)) for x in t],
             vertices=_ros_points(v))
    with pytest.MonkeyPatch.context() as mp:
        assert_same_cdr(serialize_message(m), lambda: encode_mesh(v, t), mp)
    back = deserialize_message(encode_mesh(v, t), Mesh)
    assert [list(x.vertex_indices) for x in back.triangles] == t.tolist()


def test_large_mesh_and_marker_match_rclpy(monkeypatch):
    rng = np.random.default_rng(7)
    v, t = _mesh_input(rng, 20_001, 30_000)
    m = Mesh(triangles=[MeshTriangle(vertex_indices=np.asarray(x, np.uint32)) for x in t],
             vertices=_ros_points(v))
    assert_same_cdr(serialize_message(m), lambda: encode_mesh(v, t), monkeypatch)
    marker = Marker(type=Marker.TRIANGLE_LIST, points=_ros_points(v[t.ravel()]))
    marker.pose.orientation.w = 1.0
    marker.scale.x = marker.scale.y = marker.scale.z = 1.0
    marker.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
    assert_same_cdr(serialize_message(marker),
                    lambda: encode_marker_triangles(v, t, stamp_ns=0, frame_id=""), monkeypatch)


statuses = st.lists(st.tuples(st.integers(0, 3), texts, texts, texts,
                              st.lists(st.tuples(texts, texts), max_size=4)), max_size=4)


@settings(max_examples=40, deadline=None)
@given(items=statuses, frame_id=texts, stamp_ns=stamps)
def test_diagnostics_bytes_match_rclpy(items, frame_id, stamp_ns):
    ref = DiagnosticArray(status=[
        RosStatus(level=bytes([lvl]), name=n, message=msg, hardware_id=hw,
                  values=[KeyValue(key=k, value=val) for k, val in kv])
        for lvl, n, msg, hw, kv in items])
    ref.header.frame_id = frame_id
    ref.header.stamp.sec, ref.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    ours = [DiagnosticStatus(lvl, n, msg, hw, tuple(kv)) for lvl, n, msg, hw, kv in items]
    with pytest.MonkeyPatch.context() as mp:
        assert_same_cdr(serialize_message(ref),
                        lambda: encode_diagnostics(ours, stamp_ns=stamp_ns, frame_id=frame_id), mp)


@settings(max_examples=40, deadline=None)
@given(values=st.lists(st.floats(allow_nan=False, width=64), min_size=6, max_size=6),
       frame_id=texts, stamp_ns=stamps)
def test_wrench_stamped_bytes_match_rclpy(values, frame_id, stamp_ns):
    ref = WrenchStamped()
    ref.header.frame_id = frame_id
    ref.header.stamp.sec, ref.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    f, t = ref.wrench.force, ref.wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = values
    with pytest.MonkeyPatch.context() as mp:
        assert_same_cdr(serialize_message(ref), lambda: encode_wrench_stamped(
            values[:3], values[3:], stamp_ns=stamp_ns, frame_id=frame_id), mp)
    assert deserialize_message(encode_wrench_stamped(values[:3], values[3:], stamp_ns=stamp_ns,
                                                     frame_id=frame_id), WrenchStamped) == ref
