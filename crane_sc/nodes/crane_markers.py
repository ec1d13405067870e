"""crane_markers node: the crane as a visualization_msgs/MarkerArray on /crane/markers for RViz and Foxglove.

A viewer, not part of the control loop (crane_sc.registry.VIEWERS): it only subscribes to what the graph
publishes anyway - /joint_states, /crane/state_estimate, /crane_sim/true_state (when a simulator runs),
/crane/reference and the latched /crane/planned_path - and publishes the scene of crane_sc.viz.scene
``publish_rate`` times a second (5 Hz), latched, in frame crane_sc.interfaces.VIEW_FRAME (x along the rail, z up,
m; RViz's fixed frame). An input older than ``stale_after`` is not drawn, and a shape that is not drawn is
deleted, so the picture never shows an old state as the current one. The markers carry a lifetime of a few
periods for the same reason when the node itself stops. Invalid messages are dropped and counted.

A viewer at 5 Hz needs one sample of a 100 Hz stream in twenty: its process wakes every PACE_S instead of on every
message (crane_sc.nodes.runner, paced loop; depth-1 subscriptions keep only the newest sample), and a callback only
keeps the serialized message, deserialized when the scene is built. Woken by every message it cost about a fifth of
a core. The markers are built once and updated in place.
"""
from __future__ import annotations

import sys

from builtin_interfaces.msg import Duration
from rclpy.serialization import deserialize_message
from geometry_msgs.msg import Point
from nav_msgs.msg import Path
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from ..interfaces import MEASURED_JOINTS, VIEW_FRAME
from ..viz.scene import NAMES, SceneInput, Shape, scene
from .base import CraneNode
from .conversions import MessageError, estimate_from_msg, joint_state_from_msg, path_from_msg, reference_position
from .diagnostics import OK, WARN, NodeDiagnostics
from .markers_params import SPECS, scene_settings, validate
from .parameters import NodeParameters, seconds_ns
from .qos import publisher_qos, subscription_qos
from .runner import run_node

__all__ = ["CraneMarkers", "SPECS", "to_markers", "from_markers", "main"]

_KIND = {"line": Marker.LINE_STRIP, "sphere": Marker.SPHERE, "cube": Marker.CUBE, "text": Marker.TEXT_VIEW_FACING}
_SHAPE_KIND = {v: k for k, v in _KIND.items()}
_INPUTS = ("measured", "estimate", "true", "desired")
_COUNTERS = ("published", *(f"{k}_received" for k in (*_INPUTS, "path")), "dropped")


def _update(m: Marker, shape, frame: str, stamp, lifetime: Duration) -> None:
    """Marker ``m`` (namespace and id set) drawn as ``shape`` (crane_sc.viz.scene.Shape), in place."""
    m.header.frame_id, m.header.stamp = frame, stamp
    m.action, m.type, m.lifetime = Marker.ADD, _KIND[shape.kind], lifetime
    m.pose.orientation.w = 1.0
    size = float(shape.size)
    if shape.kind == "line":
        m.pose.position.x = m.pose.position.z = 0.0
        m.points = [Point(x=float(x), y=0.0, z=float(z)) for x, z in shape.points]
        m.scale.x, m.scale.y, m.scale.z = size, 0.0, 0.0
    else:
        (x, z), = shape.points[:1]
        m.pose.position.x, m.pose.position.y, m.pose.position.z = float(x), 0.0, float(z)
        m.points = []
        m.scale.x = m.scale.y = m.scale.z = size
    m.color.r, m.color.g, m.color.b, m.color.a = (float(c) for c in shape.color)
    m.text = shape.text


def to_markers(shapes, frame: str = VIEW_FRAME, stamp=None, lifetime: Duration | None = None,
               pool: dict | None = None) -> MarkerArray:
    """The MarkerArray of ``shapes``: one marker per (name, index) of a name; every marker of ``pool`` (the
    markers of earlier calls, kept and reused) that is not drawn now becomes a DELETE."""
    pool = {} if pool is None else pool
    lifetime = Duration() if lifetime is None else lifetime
    drawn, counts = set(), {}
    for shape in shapes:
        i = counts.get(shape.name, 0)
        counts[shape.name] = i + 1
        key = (shape.name, i)
        m = pool.get(key)
        if m is None:
            m = pool[key] = Marker(ns=shape.name, id=i)
        _update(m, shape, frame, stamp if stamp is not None else m.header.stamp, lifetime)
        drawn.add(key)
    for key, m in pool.items():
        if key not in drawn:
            m.action = Marker.DELETE
    return MarkerArray(markers=sorted(pool.values(), key=lambda m: (NAMES.index(m.ns), m.id)))


def from_markers(markers) -> list:
    """The shapes of a MarkerArray's markers that are drawn (ADD), back in the view frame's x-z plane: what a
    recorded /crane/markers showed (crane_sc.viz.render draws them)."""
    out = []
    for m in markers:
        if m.action != Marker.ADD or m.type not in _SHAPE_KIND:
            continue
        kind = _SHAPE_KIND[m.type]
        pts = tuple((p.x, p.z) for p in m.points) if kind == "line" else ((m.pose.position.x, m.pose.position.z),)
        out.append(Shape(m.ns, kind, pts, m.scale.x if kind != "text" else m.scale.z,
                         (m.color.r, m.color.g, m.color.b, m.color.a), m.text))
    return out


class CraneMarkers(CraneNode):
    """The graph's topics -> /crane/markers (module docstring)."""

    def __init__(self, **node_kwargs):
        super().__init__("crane_markers", **node_kwargs)
        self.params = NodeParameters(self, SPECS, validate=validate)
        v = self.params.values
        self.limits, self.end_stops, self.size = scene_settings(v)
        self._latest = dict.fromkeys(_INPUTS)   # name -> (arrival ns, value)
        self._raw = dict.fromkeys(_INPUTS)      # name -> (arrival ns, serialized message) not yet read
        self._path = None
        self._pool: dict = {}
        period = 1.0 / v["publish_rate"]
        self._lifetime = Duration(sec=int(3 * period), nanosec=int((3 * period % 1.0) * 1e9))
        self.pub = self.create_publisher(MarkerArray, v["topics.markers"], publisher_qos("markers"))
        self._parse = {"measured": (JointState, self._joints), "estimate": (JointState, self._state),
                       "true": (JointState, self._state), "desired": (JointTrajectory, reference_position)}
        for name, key in (("measured", "joint_states"), ("estimate", "state_estimate"), ("true", "true_state"),
                          ("desired", "reference")):
            qos = subscription_qos(key)
            qos.depth = 1   # only the newest sample is drawn (with the paced loop of main: one per wake-up)
            self.create_subscription(self._parse[name][0], v[f"topics.{key}"], self._keeper(name), qos, raw=True)
        self.create_subscription(Path, v["topics.planned_path"], self._on_path, subscription_qos("planned_path"))
        self.diag = NodeDiagnostics(self, v["topics.diagnostics"], _COUNTERS, v["diagnostics.period"],
                                    extra=self._diag_extra)
        self.timer = self.create_timer(period, self._publish)
        self.get_logger().info(f"{v['topics.markers']} at {v['publish_rate']:g} Hz in frame {VIEW_FRAME}")

    # ------------------------------------------------------------------------------------- inputs
    def _keeper(self, name: str):
        def keep(data: bytes) -> None:
            self._raw[name] = (self.get_clock().now().nanoseconds, data)
        return keep

    def _read(self) -> None:
        """Deserialize and check the newest message of each stream that came since the last scene; an invalid one
        is dropped and counted (the one before stays until it is stale)."""
        for name, got in self._raw.items():
            if got is not None:
                self._raw[name] = None
                msg_type, parse = self._parse[name]
                try:
                    self._latest[name] = (got[0], parse(deserialize_message(got[1], msg_type)))
                    self.diag.count(f"{name}_received")
                except MessageError as exc:
                    self._drop(name, exc)

    def _drop(self, what: str, exc: MessageError) -> None:
        self.diag.count("dropped")
        self.get_logger().warn(f"{what} dropped: {exc}", throttle_duration_sec=5.0)

    @staticmethod
    def _joints(msg: JointState) -> tuple:
        _, pos, vel = joint_state_from_msg(msg, MEASURED_JOINTS, need_velocity=False)
        return tuple(pos), tuple(vel) if vel is not None else (0.0, 0.0)

    @staticmethod
    def _state(msg: JointState) -> tuple:
        return tuple(estimate_from_msg(msg).y)

    def _on_path(self, msg: Path) -> None:
        try:
            self._path = path_from_msg(msg)
            self.diag.count("path_received")
        except MessageError as exc:
            self._drop("planned_path", exc)

    # ------------------------------------------------------------------------------------- output
    def _fresh(self, now: int) -> dict:
        stale = seconds_ns(self.params["stale_after"])
        return {k: (None if got is None or now - got[0] > stale else got[1]) for k, got in self._latest.items()}

    def _publish(self) -> None:
        self._read()
        now = self.get_clock().now()
        fresh = self._fresh(now.nanoseconds)
        inp = SceneInput(path=self._path or None, **fresh)
        arr = to_markers(scene(self.limits, self.end_stops, inp, self.size), VIEW_FRAME, now.to_msg(),
                         self._lifetime, self._pool)
        self.pub.publish(arr)
        self.diag.count("published")

    def _diag_extra(self):
        fresh = self._fresh(self.get_clock().now().nanoseconds)
        missing = [k for k in ("measured", "estimate") if fresh[k] is None]
        if missing:
            self.diag.status(WARN, "not drawn (nothing fresh): " + ", ".join(missing))
        else:
            self.diag.status(OK, "drawing")
        return [("planned path poses", str(len(self._path or ())))]


#: the process wakes this often (run_nodes' paced loop): the scene is a few Hz, its inputs 100 Hz
PACE_S = 0.05


def main(args=None) -> int:
    return run_node(CraneMarkers, args, pace_s=PACE_S)


if __name__ == "__main__":
    sys.exit(main())
