"""crane_markers node, in process (issue 14): the graph's topics in, a MarkerArray in the view frame out, garbage
dropped and counted, stale inputs no longer drawn, its topics exactly those of the contract."""
import math

from nav_msgs.msg import Path
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from crane_sc.interfaces import ESTIMATE_JOINTS, MEASURED_JOINTS, TOPICS, VIEW_FRAME
from crane_sc.nodes.conversions import joint_state_msg, path_msg
from crane_sc.nodes.crane_markers import CraneMarkers
from crane_sc.nodes.qos import publisher_qos, subscription_qos


def _latest(rec):
    """ns -> Marker of the last MarkerArray (the ones drawn: action ADD)."""
    return {(m.ns, m.id): m for m in rec.last.markers if m.action == Marker.ADD}


def test_markers_show_the_crane_drop_garbage_and_forget_stale_inputs(ros):  # noqa: F811
    node = ros.add(CraneMarkers, publish_rate=20.0, stale_after=0.3)
    js = ros.publisher(JointState, "/joint_states", publisher_qos("joint_states"))
    est = ros.publisher(JointState, "/crane/state_estimate", publisher_qos("state_estimate"))
    ref = ros.publisher(JointTrajectory, "/crane/reference", publisher_qos("reference"))
    path = ros.publisher(Path, "/crane/planned_path", publisher_qos("planned_path"))
    rec = ros.recorder(MarkerArray, "/crane/markers", subscription_qos("markers"))
    for ep in (js, est, ref, path, rec.subscription):
        assert ros.wait_matched(ep), "discovery timed out"
    path.publish(path_msg(0, (0, 10**9), ((10.0, 5.0), (12.0, 6.0))))
    y = (10.0, 5.0, 0.05)

    def send(swing=y[2]):
        js.publish(joint_state_msg(0, MEASURED_JOINTS, y[:2], (0.0, 0.0)))
        est.publish(joint_state_msg(0, ESTIMATE_JOINTS, (y[0], y[1], swing), (0.0, 0.0, 0.0)))
        ref.publish(JointTrajectory(joint_names=["load_x", "load_z"],
                                    points=[JointTrajectoryPoint(positions=[11.0, 6.0])]))

    def drawn(keys):
        def ok():
            send()
            ros.spin_for(0.05)
            return rec.msgs and keys <= set(_latest(rec))
        return ros.wait_for(ok, 5.0)

    assert drawn({("rail", 0), ("end_stops", 1), ("trolley", 0), ("rope", 0), ("load", 0), ("load_desired", 0),
                  ("planned_path", 0)}), [m.ns for m in rec.last.markers] if rec.msgs else "no markers"
    m = _latest(rec)
    assert all(mk.header.frame_id == VIEW_FRAME for mk in m.values())
    rope = m[("rope", 0)]
    assert rope.type == Marker.LINE_STRIP and rope.points[0].z == 0.0
    assert math.isclose(rope.points[1].x, 10.0 + 5.0 * math.sin(0.05)) and \
        math.isclose(rope.points[1].z, -5.0 * math.cos(0.05))
    assert m[("load_desired", 0)].pose.position.z == -6.0 and len(m[("planned_path", 0)].points) == 2
    assert ("load_true", 0) not in m and ("violations", 0) not in m
    # garbage: dropped and counted, the picture stays
    n = node.diag.counters["dropped"]
    est.publish(joint_state_msg(0, ESTIMATE_JOINTS, (math.nan, 5.0, 0.0), (0.0, 0.0, 0.0)))
    assert ros.wait_for(lambda: node.diag.counters["dropped"] > n, 5.0)
    # a swing beyond limits.phi_max: the violation in red
    assert ros.wait_for(lambda: (send(0.3), ros.spin_for(0.05), ("violations", 0) in _latest(rec))[-1], 5.0)
    assert "swing 0.300 rad outside" in _latest(rec)[("violations", 0)].text
    # nothing arrives any more: the crane's shapes are deleted, the rail and the plan stay
    ros.spin_for(0.6)
    keys = set(_latest(rec))
    assert ("rope", 0) not in keys and ("load", 0) not in keys and ("rail", 0) in keys, keys
    assert {(mk.ns, mk.action) for mk in rec.last.markers} >= {("rope", Marker.DELETE), ("load", Marker.DELETE)}


def test_the_markers_node_uses_exactly_the_topics_the_contract_lists(ros):  # noqa: F811
    node = ros.add(CraneMarkers)
    pubs = {p.topic_name for p in node.publishers}
    subs = {s.topic_name for s in node.subscriptions}
    for key, spec in TOPICS.items():
        if key == "clock":
            continue
        assert (spec.name in pubs) == ("crane_markers" in spec.publishers), (key, "publishes")
        assert (spec.name in subs) == ("crane_markers" in spec.subscribers), (key, "subscribes")
