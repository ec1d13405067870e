"""DDS's watch of a peer (crane_sc.nodes.peers) on loopback: deadline misses counted, a lost writer reported and
found again, a writer that offers no deadline / liveliness (a ros2_control driver) still delivers.

Across two hosts (a cut link, a killed controller host) the same watch is exercised by test_two_hosts."""
from __future__ import annotations

from rclpy.duration import Duration
from rclpy.qos import LivelinessPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

from crane_sc.nodes.base import CraneNode
from crane_sc.nodes.peers import PeerBoard, watched_qos
from ros_harness import node_in_context

_PLAIN = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)   # as a ros2_control endpoint: no deadline
_DEADLINE, _LEASE = 0.05, 0.3


class _Peers:
    """A node with a PeerBoard watching ``topic``, what it was told and what it received."""

    def __init__(self, ros, topic: str):
        self.node = ros.adopt(CraneNode("peer_watcher", context=ros.context))
        self.changes, self.received = [], []
        self.board = PeerBoard(self.node, _DEADLINE, _LEASE, lambda w, level, text: self.changes.append((level, text)))
        self.watch = self.board.watch("test", "driver", Float64MultiArray, topic, self.received.append,
                                      QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))


def _publish(ros, pub, n: int) -> None:
    msg = Float64MultiArray(data=[0.0, 0.0])
    for _ in range(n):
        pub.publish(msg)
        ros.spin_for(0.01)


def test_a_stalled_writer_misses_deadlines_but_is_not_lost(ros):
    """The writer in a DDS participant of its own (another context: as another process), silent for 0.6 s: its
    participant's automatic liveliness keeps it alive. (In the reader's own participant a writer's liveliness
    follows its samples: in one process a writer silent for a lease is reported lost.)"""
    p = _Peers(ros, "/peer_stalled")
    with node_in_context(lambda context: CraneNode("peer_writer", context=context)) as other:
        pub = other.create_publisher(Float64MultiArray, "/peer_stalled", watched_qos(_PLAIN, _DEADLINE, _LEASE))
        assert ros.wait_for(lambda: pub.get_subscription_count() > 0, 10.0)
        _publish(ros, pub, 30)
        assert p.watch.watching and p.watch.alive == 1, p.watch
        before = p.watch.deadline_missed   # (the reader's deadline runs from its creation)
        _publish(ros, pub, 30)
        ros.spin_for(0.02)
        steady = p.watch.deadline_missed - before
        ros.spin_for(0.6)   # silent; its participant asserts its automatic liveliness meanwhile
        _publish(ros, pub, 5)
        ros.spin_for(0.2)
        w = p.watch
        # 0.6 s / 0.05 s: about 12 misses (the poll reads the total)
        assert steady == 0 and 8 <= w.deadline_missed - before <= 16, (steady, w)
        assert not w.peer_lost and w.lost == 0 and not p.changes, (w, p.changes)
        assert len(p.received) >= 30
        out = []
        p.board.report(out)
        assert dict(out)["test DDS deadline missed"] == str(w.deadline_missed), out


def test_a_writer_not_heard_of_for_a_lease_is_lost_and_found_again(ros):
    """A manual-by-topic writer asserts its liveliness only by publishing: silent for more than its lease, it is
    lost as a writer behind a cut link or on a killed host is (the automatic lease needs a real network cut:
    test_two_hosts)."""
    p = _Peers(ros, "/peer_lost")
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, liveliness=LivelinessPolicy.MANUAL_BY_TOPIC,
                     liveliness_lease_duration=Duration(seconds=0.2), deadline=Duration(seconds=_DEADLINE))
    pub = ros.publisher(Float64MultiArray, "/peer_lost", qos)
    assert ros.wait_matched(pub)
    _publish(ros, pub, 20)
    assert ros.wait_for(lambda: p.watch.alive == 1, 2.0), p.watch
    assert ros.wait_for(lambda: p.watch.peer_lost, 2.0), p.watch
    assert p.changes and p.changes[0][0] == "error" and "driver is lost" in p.changes[0][1], p.changes
    assert p.board.lost == [p.watch]
    _publish(ros, pub, 10)
    assert ros.wait_for(lambda: not p.watch.peer_lost, 2.0), p.watch
    assert [c[0] for c in p.changes] == ["error", "info"] and "back" in p.changes[1][1], p.changes
    assert p.watch.lost == 1 and p.board.lost == []


def test_a_writer_that_offers_no_deadline_still_delivers_and_the_watch_says_it_is_off(ros):
    """DDS refuses a reader that requests more than the writer offers: without the fallback the estimator would get
    no /joint_states at all from a real ros2_control driver."""
    p = _Peers(ros, "/peer_plain")
    pub = ros.publisher(Float64MultiArray, "/peer_plain", _PLAIN)
    assert ros.wait_for(lambda: p.watch.fell_back, 3.0), p.watch
    assert p.changes[0][0] == "warn" and "offers no DDS deadline" in p.changes[0][1], p.changes
    assert ros.wait_matched(pub)
    _publish(ros, pub, 20)
    assert ros.wait_for(lambda: len(p.received) >= 15, 2.0), len(p.received)
    assert not p.watch.watching and p.watch.incompatible >= 1
    out = []
    p.board.report(out)
    assert dict(out)["test DDS peer watch"].startswith("off (a publisher offers no"), out


def test_no_deadline_and_no_lease_means_no_watch_and_no_timer(ros):
    node = ros.adopt(CraneNode("peer_off", context=ros.context))
    board = PeerBoard(node, 0.0, 0.0, lambda *a: None)
    w = board.watch("test", "driver", Float64MultiArray, "/peer_off", lambda m: None, _PLAIN)
    assert not w.watching and not list(node.timers) and w.sub.qos_profile.deadline == _PLAIN.deadline
