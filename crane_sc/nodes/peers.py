"""DDS's own view of the peer on the command and measurement topics: QoS deadline and liveliness (issue 13).

Across two computers the node at one end of a topic learns of a lost peer twice: from its own timers (the
driver's command watchdog, the estimator's deadline and stale inputs) and from DDS. For the second, crane_sc's
publishers of the command and measurement topics offer a deadline (``network.deadline``: the longest normal gap
between two samples) and an automatic liveliness lease (``network.lease``: DDS sends liveliness at 2/3 of it);
the subscriptions that watch them request the same and read DDS's status: every requested-deadline miss (a gap
longer than the deadline: a lost packet burst, a stalled peer) is counted, and the writer's liveliness is lost
when nothing of it was heard for a lease (a cut link, a killed host) and back when it is heard again. A writer
that is shut down in order is no loss: it is unmatched (``publishers``), not lost.

Why polled, not waited on: the statuses are read by a 10 Hz steady-clock timer (``rcl_take_event`` returns the
status and resets its changes: a few microseconds) instead of QoS event handlers in the wait set, which cost every
wake-up of the executor (crane_sc.nodes.base) and which crane_sc's executor does not wait on.

Why a fallback: DDS connects a reader to a writer only if the writer offers at least what the reader requests
(deadline and lease no longer than requested). A ros2_control broadcaster or controller offers neither, so a
reader requesting them would get no data from a real driver at all. A watched subscription that meets such a
writer (DDS reports the incompatible request) is made again without the request, with a warning, and says so on
/diagnostics ("DDS peer watch: off"); its node's own timers are then its only watch, as before.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import QoSSubscriptionEventType
# the handle rclpy's own QoS event handlers wrap (rclpy.event_handler): read here without a Waitable
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import LivelinessPolicy, QoSProfile

__all__ = ["watched_qos", "PeerWatch", "PeerBoard", "POLL_S", "SIM_TIME_OFF"]

#: how often the DDS statuses are read, s
POLL_S = 0.1
#: why a node on sim time watches nothing: deadline and lease are wall-clock, and the lockstep paces the graph by
#: its slowest node (a pause is not a lost peer)
SIM_TIME_OFF = "sim time: the lockstep paces the graph"

_EVENTS = {"deadline": QoSSubscriptionEventType.RCL_SUBSCRIPTION_REQUESTED_DEADLINE_MISSED,
           "liveliness": QoSSubscriptionEventType.RCL_SUBSCRIPTION_LIVELINESS_CHANGED,
           "incompatible": QoSSubscriptionEventType.RCL_SUBSCRIPTION_REQUESTED_INCOMPATIBLE_QOS}


def watched_qos(profile: QoSProfile, deadline_s: float, lease_s: float) -> QoSProfile:
    """``profile`` with the deadline and the automatic liveliness lease (each only if > 0): what a publisher offers
    and a watching subscription requests."""
    q = QoSProfile(history=profile.history, depth=profile.depth, reliability=profile.reliability,
                   durability=profile.durability)
    if deadline_s > 0.0:
        q.deadline = Duration(nanoseconds=int(round(deadline_s * 1e9)))
    if lease_s > 0.0:
        q.liveliness = LivelinessPolicy.AUTOMATIC
        q.liveliness_lease_duration = Duration(nanoseconds=int(round(lease_s * 1e9)))
    return q


@dataclass
class PeerWatch:
    """One watched subscription: ``sub`` (the current one: it is made again on a fallback) and what DDS said."""

    name: str                 #: the input's name on /diagnostics (e.g. "joint_states")
    peer: str                 #: who publishes it, for the messages (e.g. "driver")
    sub: object = field(default=None, repr=False)
    watching: bool = False    #: the deadline / lease are requested (False: off, or fell back)
    fell_back: bool = False   #: a writer offered less than requested: re-created without the request
    deadline_missed: int = 0  #: requested-deadline misses, total
    lost: int = 0             #: times the writers' liveliness was lost (alive -> not alive)
    alive: int = 0            #: writers DDS holds alive now
    not_alive: int = 0        #: writers DDS holds lost now
    incompatible: int = 0     #: writers met that offered less than requested, total
    off: str = ""             #: why it is not watched from the start
    peer_lost: bool = False   #: a writer was lost and none is alive since (a writer gone in order is not lost)
    _handles: dict = field(default=None, repr=False)

    def report(self, out: list) -> None:
        """Key-values for /diagnostics."""
        p = f"{self.name} DDS"
        if not self.watching:
            out.append((f"{p} peer watch", "off (a publisher offers no deadline / liveliness)" if self.fell_back
                        else f"off ({self.off})"))
            return
        out += [(f"{p} deadline missed", str(self.deadline_missed)), (f"{p} liveliness lost", str(self.lost)),
                (f"{p} publishers alive / lost", f"{self.alive}/{self.not_alive}")]


class PeerBoard:
    """The watched subscriptions of one node and the timer that reads their statuses.

    ``watch(...)`` creates a subscription (as ``node.create_subscription``) and returns its PeerWatch;
    ``on_change(watch, level, text)`` (the node's) is called on each loss, return and fallback, in the executor's
    thread: the node logs it (one call site per severity) and publishes /diagnostics at once."""

    def __init__(self, node, deadline_s: float, lease_s: float, on_change, off: str | None = None):
        self._node = node
        self.deadline_s, self.lease_s = float(deadline_s), float(lease_s)
        self._on_change = on_change
        self.watches: list = []
        self._args: dict = {}
        self._timer = None
        if off is None and self.deadline_s <= 0.0 and self.lease_s <= 0.0:
            off = "network.deadline and network.lease are 0"
        self.off = off   #: why nothing is watched, or None
        if off is None:
            self._timer = node.create_timer(POLL_S, self.poll, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def watch(self, name: str, peer: str, msg_type, topic_name: str, callback, qos: QoSProfile) -> PeerWatch:
        w = PeerWatch(name, peer, off=self.off or "")
        self._args[name] = (msg_type, topic_name, callback, qos)
        self._make(w, self._timer is not None)
        self.watches.append(w)
        return w

    def _make(self, w: PeerWatch, watching: bool) -> None:
        msg_type, topic_name, callback, qos = self._args[w.name]
        w.watching = watching
        w.sub = self._node.create_subscription(
            msg_type, topic_name, callback, watched_qos(qos, self.deadline_s, self.lease_s) if watching else qos)
        w._handles = {}
        if watching:
            with w.sub.handle:
                w._handles = {k: _rclpy.EventHandle(w.sub.handle, t) for k, t in _EVENTS.items()}

    def _fall_back(self, w: PeerWatch) -> None:
        for h in w._handles.values():
            h.destroy_when_not_in_use()
        self._node.destroy_subscription(w.sub)
        w.fell_back = True
        self._make(w, False)

    def poll(self) -> None:
        """Read every watched subscription's DDS status (the timer's callback)."""
        for w in self.watches:
            if not w.watching:
                continue
            h = w._handles
            inc = h["incompatible"].take_event()
            if inc.total_count > 0:
                w.incompatible = inc.total_count
                self._fall_back(w)
                self._on_change(w, "warn", f"a publisher of {w.sub.topic_name} offers no DDS deadline / liveliness "
                                           f"(as a ros2_control {w.peer} does): subscribed again without them; the "
                                           f"node's own timers watch the {w.peer} alone")
                continue
            w.deadline_missed = h["deadline"].take_event().total_count
            live = h["liveliness"].take_event()
            w.alive, w.not_alive = live.alive_count, live.not_alive_count
            w.lost += max(0, live.not_alive_count_change)
            if not w.peer_lost and w.alive == 0 and live.not_alive_count_change > 0:
                w.peer_lost = True
                self._on_change(w, "error", f"DDS: the {w.peer} is lost (nothing of the publisher of "
                                            f"{w.sub.topic_name} heard for {self.lease_s:g} s)")
            elif w.peer_lost and w.alive > 0:
                w.peer_lost = False
                self._on_change(w, "info", f"DDS: the {w.peer} is back (the publisher of {w.sub.topic_name} is "
                                           "alive again)")

    def report(self, out: list) -> None:
        for w in self.watches:
            w.report(out)

    @property
    def lost(self) -> list:
        """The watches whose peer is lost now."""
        return [w for w in self.watches if w.peer_lost]
