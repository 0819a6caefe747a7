"""A live view of the simulation in Foxglove, through the Foxglove SDK's WebSocket server: no
ROS needed, so it serves a GPU server's Python-API session as well as the node.

    view = FoxgloveView(port=8765)          # ws://127.0.0.1:8765; needs `pip install foxglove-sdk`
    while running:
        stats = sim.step(dt)
        view.show_simulation(sim, stats)
    view.close()

Channels (all in ``frame_id``, metres, newtons; see ``TOPICS``):

- ``/tissue/scene``: foxglove.SceneUpdate, protobuf. Entity ``tissue``: the surface as one
  indexed triangle list with per-vertex colours (``TISSUE_RGBA``, cut walls ``CUT_RGBA``).
- ``/tool/scene``: foxglove.SceneUpdate, protobuf. Entity ``tool``: the blade (a line) and
  the shaft's capsule (a translucent cylinder), coloured free / pushing / cutting.
- ``/tool/force_arrow``: foxglove.SceneUpdate, protobuf. Entity ``force``: the contact force
  as an arrow from the blade tip, ``FORCE_ARROW_M_PER_N`` long per newton; deleted while
  there is none.
- ``/tool/contact_force``: JSON (JSON Schema ``surgical_cut.Force``): ``force`` {x, y, z} [N]
  and ``magnitude`` [N], to plot.
- ``/timings``: JSON (JSON Schema ``surgical_cut.FrameTimings``): ``<stage>_ms`` [ms] for each
  stage that ran in the frame, to plot.

The names differ from the ROS node's topics (``tissue/surface``, ``tool/markers``,
``tool/force``), whose schemas differ.

The three scene channels are latched: a client that subscribes gets the latest message at
once (as ROS's transient-local surface), so a view opened on a tissue at rest is not empty.
Nothing is encoded for a channel no client subscribes to.

The SDK is imported when a view is made, never by ``import surgical_cut``.
"""

from __future__ import annotations

import math
import threading
import time
from typing import TYPE_CHECKING, Callable, Mapping

import numpy as np

from surgical_cut.quaternions import shortest_arc
from surgical_cut.simulation import STAGES

from .scene_proto import surface_update
from .style import (CAPSULE_ALPHA, FORCE_ARROW_M_PER_N, FORCE_RGBA, LINE_WIDTH, STATE_RGBA,
                    TOOL_STATES, blade_segment, tool_state, vertex_colors)

if TYPE_CHECKING:
    from surgical_cut.simulation import FrameStats, Simulation

__all__ = ["FoxgloveView", "TOPICS", "INSTALL_HINT"]

#: The view's topics by role.
TOPICS = {"tissue": "/tissue/scene", "tool": "/tool/scene", "force_arrow": "/tool/force_arrow",
          "force": "/tool/contact_force", "timings": "/timings"}
INSTALL_HINT = "pip install foxglove-sdk (or the package's extra: pip install '.[viewers]')"
#: Stages a frame may report: the simulation's, the node's output thread's, the whole frame.
TIMING_STAGES = STAGES + ("encode", "publish", "frame")
#: At most this many messages wait for a slow client; then the oldest are dropped (a cutting
#: frame's surface is about 0.8 MB).
BACKLOG = 64

_TIME_SCHEMA = {"type": "object", "properties": {"sec": {"type": "integer"},
                                                 "nsec": {"type": "integer"}}}
_FORCE_SCHEMA = {
    "title": "surgical_cut.Force", "type": "object",
    "description": "What the tissue exerts on the tool [N], tissue frame",
    "properties": {
        "timestamp": _TIME_SCHEMA,
        "force": {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}},
        "magnitude": {"type": "number"},
    },
}
_TIMINGS_SCHEMA = {
    "title": "surgical_cut.FrameTimings", "type": "object",
    "description": "Host time per stage that ran in a frame [ms]; stages that did not run "
                   "are left out",
    "properties": {"timestamp": _TIME_SCHEMA,
                   **{f"{stage}_ms": {"type": "number"} for stage in TIMING_STAGES}},
}


def _time(stamp_ns: int) -> dict:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


class _Latched:
    """A channel whose latest message is kept and sent again to each new subscriber.

    The message is made (encoded) only when some client subscribes: ``set`` takes a maker,
    and bytes are made at most once per ``set``. One lock orders ``set`` against the SDK's
    subscribe callback, so a new subscriber never ends on an older message than the rest.
    """

    def __init__(self, channel):
        self.channel = channel
        self._lock = threading.Lock()
        self._make: Callable[[], bytes] | None = None
        self._data: bytes | None = None

    def set(self, make: Callable[[], bytes]) -> None:
        with self._lock:
            self._make, self._data = make, None
            if self.channel.has_sinks():
                self._send()

    def replay(self) -> None:
        with self._lock:
            if self._make is not None:
                self._send()

    def _send(self) -> None:
        if self._data is None:
            self._data = self._make()
        self.channel.log(self._data)


class FoxgloveView:
    """A Foxglove WebSocket server that shows the tissue, the tool, the contact force and the
    frame timings (the channels are listed in the module's docstring).

    Args:
        port: TCP port to listen on; 0 picks a free one (``port`` tells which).
        host: address to bind; ``"0.0.0.0"`` serves other machines too.
        frame_id: the frame of everything shown (the tissue frame).
        name: the server's name, as the Foxglove app shows it.

    Raises:
        RuntimeError: the Foxglove SDK is not installed, or the server could not start (the
            port is taken).
        ValueError: a port outside [0, 65535] or an empty ``frame_id``.
    """

    def __init__(self, port: int = 8765, host: str = "127.0.0.1", frame_id: str = "tissue",
                 name: str = "surgical_cut"):
        if isinstance(port, bool) or not (isinstance(port, int) and 0 <= port <= 65535):
            raise ValueError(f"port must be an integer in [0, 65535], got {port!r}")
        if not frame_id:
            raise ValueError("frame_id must not be empty")
        try:  # here, not at the top: the SDK is an optional dependency
            import foxglove
            from foxglove import messages
            from foxglove.websocket import ServerListener
        except ImportError as exc:
            raise RuntimeError(f"FoxgloveView needs the Foxglove SDK: {INSTALL_HINT}") from exc
        self._fm = messages
        self.frame_id = frame_id
        self._context = foxglove.Context()  # this view's own channels and server only
        scene_schema = messages.SceneUpdate.get_schema()

        def scene_channel(topic: str) -> _Latched:
            return _Latched(foxglove.Channel(topic, schema=scene_schema,
                                             message_encoding="protobuf",
                                             context=self._context))

        self._tissue = scene_channel(TOPICS["tissue"])
        self._tool = scene_channel(TOPICS["tool"])
        self._force_arrow = scene_channel(TOPICS["force_arrow"])
        self._latched = {c.channel.id(): c for c in (self._tissue, self._tool, self._force_arrow)}
        self._force = foxglove.Channel(TOPICS["force"], schema=_FORCE_SCHEMA,
                                       context=self._context)
        self._timings = foxglove.Channel(TOPICS["timings"], schema=_TIMINGS_SCHEMA,
                                         context=self._context)
        self._surface_shown = False
        latched = self._latched

        class Listener(ServerListener):
            def on_subscribe(self, client, channel) -> None:  # on the SDK's thread
                if (target := latched.get(channel.id)) is not None:
                    target.replay()

        try:
            self._server = foxglove.start_server(name=name, host=host, port=port,
                                                 context=self._context,
                                                 server_listener=Listener(),
                                                 message_backlog_size=BACKLOG)
        except Exception as exc:  # the SDK raises its own error types
            self._close_channels()
            raise RuntimeError(f"Foxglove server on {host}:{port} did not start: {exc}") from exc
        self.host = host
        self._closed = False

    # -- the server --------------------------------------------------------------------------

    @property
    def port(self) -> int:
        """The port the server listens on (the chosen one when made with port 0)."""
        return self._server.port

    @property
    def url(self) -> str:
        """The WebSocket address to open in Foxglove (Open connection, Foxglove WebSocket)."""
        return f"ws://{self.host}:{self.port}"

    def close(self) -> None:
        """Stops the server and closes the channels; a second call does nothing."""
        if self._closed:
            return
        self._closed = True
        self._server.stop()
        self._close_channels()

    def _close_channels(self) -> None:
        for channel in (self._tissue.channel, self._tool.channel, self._force_arrow.channel,
                        self._force, self._timings):
            channel.close()

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("the Foxglove view is closed")

    def __enter__(self) -> FoxgloveView:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- what it shows -----------------------------------------------------------------------

    def show_surface(self, vertices: np.ndarray, triangles: np.ndarray, wall_mask: np.ndarray,
                     stamp_ns: int | None = None) -> None:
        """The tissue's surface on ``/tissue/scene``.

        Args:
            vertices: [m] (V, 3), ``frame_id``.
            triangles: (T, 3) int, indices into ``vertices``.
            wall_mask: (T,) bool, the triangles of cut walls (drawn in ``CUT_RGBA``).
            stamp_ns: the surface's time [ns] (default: now).

        Raises:
            ValueError: wrong shapes, non-finite vertices or indices out of range.
            RuntimeError: the view is closed (so do the other ``show_`` methods).
        """
        self._check_open()
        v = np.array(vertices, np.float32)  # copies: encoded later, maybe on another thread
        tri = np.array(triangles, np.int64)
        walls = np.array(wall_mask, bool)
        if v.ndim != 2 or v.shape[1] != 3 or tri.ndim != 2 or tri.shape[1] != 3 \
                or walls.shape != (len(tri),):
            raise ValueError(f"need vertices (V, 3), triangles (T, 3) and wall_mask (T,), got "
                             f"{v.shape}, {tri.shape} and {walls.shape}")
        if not np.isfinite(v).all():
            raise ValueError("vertices contain non-finite coordinates")
        if len(tri) and (tri.min() < 0 or tri.max() >= len(v)):
            raise ValueError(f"triangle indices must be in [0, {len(v)})")
        stamp = time.time_ns() if stamp_ns is None else int(stamp_ns)
        self._tissue.set(lambda: surface_update(
            v, tri, vertex_colors(len(v), tri, walls), frame_id=self.frame_id,
            entity_id="tissue", stamp_ns=stamp))
        self._surface_shown = True

    def show_tool(self, blade: np.ndarray, shaft_radius: float, state: str,
                  stamp_ns: int | None = None) -> None:
        """The tool on ``/tool/scene``: the blade as a line and the shaft's capsule around it
        as a translucent cylinder, both in ``STATE_RGBA[state]``.

        Args:
            blade: the blade's ends [m] (2, 3), ``frame_id`` (``style.blade_segment``).
            shaft_radius: [m] > 0.
            state: one of ``TOOL_STATES`` (``style.tool_state`` of a frame).
            stamp_ns: [ns] (default: now).
        """
        self._check_open()
        ends = np.asarray(blade, np.float64)
        if ends.shape != (2, 3) or not np.isfinite(ends).all():
            raise ValueError(f"blade must be finite (2, 3), got shape {ends.shape}")
        if not (math.isfinite(shaft_radius) and shaft_radius >= 0):
            raise ValueError(f"shaft_radius must be a finite length >= 0, got {shaft_radius!r}")
        if state not in STATE_RGBA:
            raise ValueError(f"tool state must be one of {', '.join(TOOL_STATES)}, got {state!r}")
        m, rgba = self._fm, STATE_RGBA[state]
        axis = ends[1] - ends[0]
        length = float(np.linalg.norm(axis))
        q = shortest_arc([0.0, 0.0, 1.0], axis) if length > 0 else (0.0, 0.0, 0.0, 1.0)
        line = m.LinePrimitive(type=m.LinePrimitiveLineType.LineStrip, pose=self._pose(),
                               thickness=LINE_WIDTH, points=[_point(m, p) for p in ends],
                               color=_color(m, rgba))
        capsule = m.CylinderPrimitive(
            pose=self._pose(0.5 * (ends[0] + ends[1]), q),
            size=m.Vector3(x=2.0 * shaft_radius, y=2.0 * shaft_radius, z=length),
            bottom_scale=1.0, top_scale=1.0, color=_color(m, rgba[:3] + (CAPSULE_ALPHA,)))
        entity = self._entity("tool", stamp_ns, lines=[line], cylinders=[capsule])
        self._tool.set(m.SceneUpdate(entities=[entity]).encode)

    def show_force(self, origin: np.ndarray, force: np.ndarray,
                   stamp_ns: int | None = None) -> None:
        """The contact force [N] (3,) on the tool: an arrow from ``origin`` [m] (3,) (the
        blade tip) on ``/tool/force_arrow``, ``FORCE_ARROW_M_PER_N`` long per newton and
        deleted while the force is zero, and its components and magnitude on
        ``/tool/contact_force``."""
        self._check_open()
        o, f = np.asarray(origin, np.float64), np.asarray(force, np.float64)
        if o.shape != (3,) or f.shape != (3,) or not (np.isfinite(o).all()
                                                       and np.isfinite(f).all()):
            raise ValueError(f"origin and force must be finite (3,), got {o.shape}, {f.shape}")
        m = self._fm
        stamp = time.time_ns() if stamp_ns is None else int(stamp_ns)
        magnitude = float(np.linalg.norm(f))
        if magnitude > 0:
            length = FORCE_ARROW_M_PER_N * magnitude
            head = min(0.3 * length, 8 * LINE_WIDTH)
            arrow = m.ArrowPrimitive(  # along the pose's +x
                pose=self._pose(o, shortest_arc([1.0, 0.0, 0.0], f)), shaft_length=length - head,
                shaft_diameter=LINE_WIDTH * 2, head_length=head, head_diameter=LINE_WIDTH * 4,
                color=_color(m, FORCE_RGBA))
            update = m.SceneUpdate(entities=[self._entity("force", stamp, arrows=[arrow])])
        else:
            update = m.SceneUpdate(deletions=[m.SceneEntityDeletion(
                timestamp=m.Timestamp(*divmod(stamp, 1_000_000_000)), id="force",
                type=m.SceneEntityDeletionType.MatchingId)])
        self._force_arrow.set(update.encode)
        self._force.log({"timestamp": _time(stamp), "magnitude": magnitude,
                         "force": dict(zip("xyz", map(float, f)))})

    def log_timings(self, stamp_ns: int | None, timings: Mapping[str, float]) -> None:
        """A frame's stage times on ``/timings``: ``timings`` {stage: seconds} (e.g.
        ``FrameStats.timings``) go out as ``<stage>_ms`` [ms]; non-finite values are left
        out. ``stamp_ns`` [ns] (None: now)."""
        self._check_open()
        stamp = time.time_ns() if stamp_ns is None else int(stamp_ns)
        msg = {"timestamp": _time(stamp)}
        msg.update({f"{stage}_ms": 1e3 * float(s) for stage, s in timings.items()
                    if math.isfinite(s)})
        self._timings.log(msg)

    def show_simulation(self, sim: Simulation, stats: FrameStats, stamp_ns: int | None = None,
                        timings: Mapping[str, float] | None = None,
                        force: np.ndarray | None = None) -> None:
        """Everything after a frame: the surface when it changed (and the first time), the
        tool and its force once a pose came, the frame's timings.

        Args:
            sim: the simulation (public API only).
            stats: what its last ``step`` returned.
            stamp_ns: the frame's time [ns] (default: now), e.g. the newest pose's stamp.
            timings: {stage: seconds} to plot (default: ``stats.timings`` with ``frame``,
                their sum; a caller that times its frames itself passes its own).
            force: the force [N] (3,) to draw at the tip (default: the frame's contact
                force; a node with a haptic loop passes what it last rendered).
        """
        stamp = time.time_ns() if stamp_ns is None else int(stamp_ns)
        if stats.surface_changed or not self._surface_shown:
            vertices, triangles = sim.surface()
            self.show_surface(vertices, triangles, sim.cut_walls(), stamp)
        pose, tool = sim.tool_pose, sim.scene.tool
        if pose is not None:
            blade = blade_segment(pose, tool.blade_start, tool.blade_end)
            self.show_tool(blade, tool.shaft_radius, tool_state(stats), stamp)
            self.show_force(pose.position, sim.contact_wrench()[0] if force is None else force,
                            stamp)
        if timings is None:
            timings = dict(stats.timings, frame=sum(stats.timings.values()))
        self.log_timings(stamp, timings)

    # -- messages ----------------------------------------------------------------------------

    def _pose(self, position=(0.0, 0.0, 0.0), q=(0.0, 0.0, 0.0, 1.0)):
        m = self._fm
        return m.Pose(position=m.Vector3(x=float(position[0]), y=float(position[1]),
                                         z=float(position[2])),
                      orientation=m.Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                               w=float(q[3])))

    def _entity(self, entity_id: str, stamp_ns: int | None, **primitives):
        m = self._fm
        stamp = time.time_ns() if stamp_ns is None else int(stamp_ns)
        return m.SceneEntity(timestamp=m.Timestamp(*divmod(stamp, 1_000_000_000)),
                             frame_id=self.frame_id, id=entity_id, **primitives)


def _point(m, p):
    return m.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _color(m, rgba):
    return m.Color(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))
