"""Fault injection on the whole crane graph (issue 5): bad inputs on every topic, message loss and delay.

All five nodes run in one process on one executor (ros_harness), crane_sim is the /clock source in lockstep and
the others use sim time: deterministic and about 4 ms of wall time per 10 ms period on 2 cores. ``CraneGraph``
wires them, optionally through a ``Relay`` (between crane_sim and swing_estimator, or on the command link) that
drops, delays or corrupts messages with a seed. Recovery (e-stop, killed nodes, parameter storm):
test_faults_recovery.py; the 10-minute soak: test_soak.py.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from crane_sc.core.feedforward import FeedforwardSample
from crane_sc.core.records import ReferenceSample
from crane_sc.core.model import output
from crane_sc.core.params import Limits
from crane_sc.interfaces import ESTIMATE_JOINTS, MEASURED_JOINTS, NODE_NAMES
from crane_sc.nodes.base import CraneNode
from crane_sc.nodes.conversions import (estimate_from_msg, feedforward_msg, joint_state_msg,
                                        point_msg, reference_msg, stamp_ns, wrench_msg)
from crane_sc.nodes.qos import publisher_qos, subscription_qos
from ros_harness import node_classes

DT_NS = 10_000_000
DT = DT_NS * 1e-9
S_NS = 1_000_000_000
LIM = Limits()   # the shipped operating limits (config/crane_sc.yaml): |u_s| <= 3, |u_l| <= 2 m/s, 3 m/s^2
#: CraneGraph attribute -> node name, in the order the graph creates them (crane_sim first: the clock source)
GRAPH = {"sim": "crane_sim", "gen": "trajectory_generator", "ff": "sc_feedforward", "ctl": "feedback_controller",
         "est": "swing_estimator"}
assert sorted(GRAPH.values()) == sorted(NODE_NAMES)
RELIABLE = subscription_qos("commands")   # reliable, depth 10: the test's own recorders lose nothing


class Relay(CraneNode):
    """Sits on a link of the graph: forwards ``topics`` {in: out} (same type), dropping each message with
    probability ``drop`` (seeded), delaying by ``delay`` messages, or replacing the next message with ``corrupt``
    (a callable msg -> msg). ``delay`` and ``drop`` may change at run time (a delay change releases nothing at
    once: the queue fills up or drains over the following messages)."""

    def __init__(self, context, topics: dict, msg_type, seed: int = 0, name: str = "fault_relay"):
        super().__init__(name, context=context)
        self.drop, self.delay, self.rng = 0.0, 0, np.random.default_rng(seed)
        self.corrupt = deque()
        self.forwarded = self.dropped = self.corrupted = 0
        self.run = self.longest_run = 0   # consecutive drops
        self._links = []
        for src, dst in topics.items():
            pub = self.create_publisher(msg_type, dst, RELIABLE)
            queue = deque()
            sub = self.create_subscription(msg_type, src, lambda m, p=pub, q=queue: self._on(m, p, q), RELIABLE)
            self._links.append((sub, pub, queue))

    def _on(self, msg, pub, queue):
        if self.drop and self.rng.random() < self.drop:
            self.dropped += 1
            self.run += 1
            self.longest_run = max(self.longest_run, self.run)
            return
        self.run = 0
        queue.append(msg)
        while len(queue) > self.delay:
            out = queue.popleft()
            if self.corrupt:
                out = self.corrupt.popleft()(out)
                self.corrupted += 1
            pub.publish(out)
            self.forwarded += 1

    def endpoints(self):
        return [e for sub, pub, _ in self._links for e in (sub, pub)]


class CraneGraph:
    """The five nodes in the harness ``ros``; ``sim``, ``gen``, ``ff``, ``ctl``, ``est`` are the node objects.

    ``relay``: "estimator" puts a Relay between crane_sim and swing_estimator (/joint_states, /rope_force),
    "rope_force" one on /rope_force only, "commands" one between feedback_controller and crane_sim +
    swing_estimator. ``params``: per-node overrides.
    Recorded: the true state and the reference (point 0) by stamp, every command the controller published and
    the latest /diagnostics status of each node.
    ``restart(name)`` creates a node again after ``kill`` (its references are re-tapped).
    """

    def __init__(self, ros, relay: str | None = None, seed: int = 0, **params):
        self.ros, self.relay = ros, None
        p = {n: {"diagnostics.period": 0.2, **params.get(n, {})} for n in NODE_NAMES}
        p["crane_sim"].setdefault("sim_time.publish_clock", True)
        p["feedback_controller"].setdefault("autostart", True)
        p["feedback_controller"].setdefault("supervision.coast", False)   # crane_sim's lockstep waits for answers
        cmd_topic = "/velocity_controller/commands"
        if relay == "estimator":
            p["swing_estimator"].update({"topics.joint_states": "/relay/joint_states",
                                         "topics.rope_force": "/relay/rope_force"})
            self.relay_js = Relay(ros.context, {"/joint_states": "/relay/joint_states"}, JointState, seed,
                                  "relay_joint_states")
            self.relay_force = Relay(ros.context, {"/rope_force": "/relay/rope_force"}, WrenchStamped, seed + 1,
                                     "relay_rope_force")
            self.relays = (self.relay_js, self.relay_force)
        elif relay == "rope_force":   # one relay hop on the load cell only: its samples come after the joint states
            p["swing_estimator"].update({"topics.rope_force": "/relay/rope_force"})
            self.relay_force = Relay(ros.context, {"/rope_force": "/relay/rope_force"}, WrenchStamped, seed,
                                     "relay_rope_force")
            self.relays = (self.relay_force,)
        elif relay == "commands":
            cmd_topic = "/relay/commands"
            self.relay = Relay(ros.context, {"/relay/commands": "/velocity_controller/commands"},
                               Float64MultiArray, seed, "relay_commands")
            self.relays = (self.relay,)
        else:
            self.relays = ()
        p["feedback_controller"]["topics.commands"] = cmd_topic
        for r in self.relays:
            ros.adopt(r)
        self.node_params = {attr: p[name] for attr, name in GRAPH.items()}   #: attribute -> parameters
        self.truth, self.ref, self.cmd_times, self.diag = {}, {}, [], {}
        self.latest = None   # (t_ns, y, v) of the newest true state (a predicate evaluated at every spin reads it)
        for attr in GRAPH:
            self._create(attr)
        h = ros.helper
        self._subs = [
            h.create_subscription(JointState, "/crane_sim/true_state", self._on_truth, RELIABLE),
            h.create_subscription(Float64MultiArray, cmd_topic, self._on_cmd, RELIABLE),   # the controller's
            h.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, RELIABLE)]
        self.status = ros.recorder(String, "/crane/plan_status", subscription_qos("plan_status"))
        self.pub_request = ros.publisher(String, "/crane/trajectory_request", publisher_qos("trajectory_request"))
        self.pub_goal = ros.publisher(PointStamped, "/crane/goal", publisher_qos("goal"))
        self.clients = {"stop": h.create_client(Trigger, "/feedback_controller/stop"),
                        "enable": h.create_client(SetBool, "/feedback_controller/enable"),
                        "damp": h.create_client(Trigger, "/feedback_controller/damp"),
                        "resync": h.create_client(Trigger, "/trajectory_generator/resync")}
        for ep in (self.pub_request, self.pub_goal, self.status.subscription, *self._subs,
                   *(e for r in self.relays for e in r.endpoints())):
            assert ros.wait_matched(ep), "discovery timed out"

    # ------------------------------------------------------------------------------------------ recording
    @staticmethod
    def _tap(pub, record):
        publish = pub.publish

        def tapped(msg):
            record(msg)
            publish(msg)
        pub.publish = tapped

    def _on_truth(self, msg):
        est = estimate_from_msg(msg)
        self.truth[est.t_ns] = (est.y, est.v)
        if self.latest is None or est.t_ns >= self.latest[0]:
            self.latest = (est.t_ns, est.y, est.v)

    def _on_ref(self, msg):
        self.ref[stamp_ns(msg.header.stamp)] = tuple(msg.points[0].positions)

    def _on_cmd(self, msg):
        self.cmd_times.append((self.sim.t_ns, tuple(msg.data)))   # (sim time it arrived at, command)

    @property
    def cmds(self) -> list:
        return [u for _, u in self.cmd_times]

    def _on_diag(self, msg):
        for st in msg.status:
            self.diag[st.name.split("/")[-1]] = st

    def diag_values(self, node: str) -> dict:
        st = self.diag.get(node)
        return {} if st is None else {kv.key: kv.value for kv in st.values}

    def wait_diag(self, node: str, predicate, timeout: float = 5.0) -> dict:
        """The next /diagnostics values of ``node`` for which ``predicate(values)`` holds (the graph runs on)."""
        assert self.ros.wait_for(lambda: predicate(self.diag_values(node)), timeout), (node,
                                                                                       self.diag_values(node))
        return self.diag_values(node)

    # ------------------------------------------------------------------------------------------ running
    @property
    def t_ns(self) -> int:
        return self.sim.t_ns

    def run(self, seconds: float, timeout: float = 60.0) -> None:
        """Let the graph run ``seconds`` of sim time."""
        end = self.sim.t_ns + int(round(seconds * S_NS))
        assert self.ros.wait_for(lambda: self.sim.t_ns >= end, timeout), (self.sim.t_ns, end)

    def run_until(self, predicate, timeout: float = 60.0) -> None:
        assert self.ros.wait_for(predicate, timeout), "condition not reached"

    def events(self, event: str, n0: int = 0) -> list:
        return [m.data for m in self.status.msgs[n0:] if m.data.startswith(event)]

    def wait_event(self, event: str, n0: int = 0, timeout: float = 60.0) -> str:
        assert self.ros.wait_for(lambda: self.events(event, n0) or self.events("refused", n0), timeout), \
            [m.data for m in self.status.msgs[n0:]]
        assert self.events(event, n0), [m.data for m in self.status.msgs[n0:]]
        return self.events(event, n0)[0]

    def start(self, request: str = "paper1") -> int:
        """Wait until the controller tracks, send ``request``; returns the sim time the plan was accepted at."""
        self.run_until(lambda: self.ctl.supervisor.state == "tracking", 20.0)
        n0 = len(self.status.msgs)
        self.pub_request.publish(String(data=request))
        self.wait_event("accepted", n0, 20.0)
        return self.t_ns

    def goal(self, x: float, z: float) -> int:
        """Send a load goal; returns the status index to wait on."""
        n0 = len(self.status.msgs)
        self.pub_goal.publish(point_msg(0, x, z))
        return n0

    def call(self, name: str, request):
        return self.ros.call(self.clients[name], request)

    def kill(self, node) -> None:
        """Destroy ``node`` (a crash of its process, as far as the others can tell)."""
        self.ros.remove(node)

    def _create(self, attr: str, **overrides):
        """Node ``attr`` (GRAPH) with its parameters and ``overrides``; crane_sim is the clock source, the others
        run on sim time. The generator's own references are recorded (tests inject others)."""
        clock = {} if attr == "sim" else {"use_sim_time": True}
        node = self.ros.add(node_classes()[GRAPH[attr]], **clock, **{**self.node_params[attr], **overrides})
        setattr(self, attr, node)
        if attr == "gen":
            self._tap(node.pub_ref, self._on_ref)
        return node

    def restart(self, attr: str, **overrides):
        """Create node ``attr`` ('gen', 'ff', 'ctl', 'est' or 'sim') again with its parameters (a respawn)."""
        return self._create(attr, **overrides)

    # ------------------------------------------------------------------------------------------ evaluation
    def load_errors(self, t_from: int = 0, t_to: int | None = None) -> np.ndarray:
        """|true load position - reference| in m at every recorded stamp in [t_from, t_to]."""
        out = []
        for t, (y, _) in sorted(self.truth.items()):
            if t >= t_from and (t_to is None or t <= t_to) and t in self.ref:
                x2, z2 = output(y)
                out.append(math.hypot(x2 - self.ref[t][0], z2 - self.ref[t][1]))
        return np.array(out)

    def states(self, t_from: int = 0, t_to: int | None = None):
        """(t_ns, y, v) arrays of the true state in [t_from, t_to]."""
        items = [(t, y, v) for t, (y, v) in sorted(self.truth.items()) if t >= t_from and (t_to is None
                                                                                            or t <= t_to)]
        return (np.array([i[0] for i in items]), np.array([i[1] for i in items]), np.array([i[2] for i in items]))


def assert_commands_safe(cmds, lim: Limits = LIM) -> None:
    """Every command finite, within the velocity limits and within the rate limit accel * dt of the one before."""
    u = np.array(cmds)
    assert u.ndim == 2 and u.shape[1] == 2 and np.all(np.isfinite(u)), "non-finite or malformed command"
    assert np.all(np.abs(u[:, 0]) <= lim.ds[1] + 1e-12) and np.all(np.abs(u[:, 1]) <= lim.dl[1] + 1e-12)
    du = np.abs(np.diff(u, axis=0))
    assert np.all(du <= np.array(lim.accel) * DT + 1e-9), du.max(axis=0)


def assert_state_within_limits(y, v, lim: Limits = LIM) -> None:
    assert np.all((y[:, 0] >= lim.s[0]) & (y[:, 0] <= lim.s[1])), "trolley beyond the rail"
    assert np.all((y[:, 1] >= lim.l[0]) & (y[:, 1] <= lim.l[1])), "rope beyond its range"
    assert np.all(np.abs(y[:, 2]) <= lim.phi[1]), np.abs(y[:, 2]).max()
    assert np.all(np.abs(v[:, 0]) <= lim.ds[1] + 1e-9) and np.all(np.abs(v[:, 1]) <= lim.dl[1] + 1e-9)


# ------------------------------------------------------------------------------------- invalid inputs
def _js(t, names=MEASURED_JOINTS, pos=(15.0, 4.0), vel=(0.0, 0.0)):
    return joint_state_msg(t, names, pos, vel)


def _est(t, names=ESTIMATE_JOINTS, pos=(15.0, 4.0, 0.0), vel=(0.0, 0.0, 0.0)):
    return joint_state_msg(t, names, pos, vel)


def _ff(t, names=("trolley", "hoist", "swing"), y=(15.0, 4.0, 0.0), u=(0.0, 0.0), tfs_ns=0):
    msg = feedforward_msg(FeedforwardSample(t, u, y, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 126.5))
    msg.joint_names = list(names)
    msg.points[0].time_from_start.nanosec = tfs_ns
    return msg


def _ref(t, names=("load_x", "load_z"), z=(15.0, 4.0), points=3, dt_ns=DT_NS):
    msg = reference_msg(ReferenceSample(t, [((z[0], z[1]), (0.0, 0.0), (0.0, 0.0))] * 3), dt_ns)
    msg.joint_names = list(names)
    del msg.points[points:]
    return msg


def _sized_js(t):
    msg = _js(t)
    msg.position = [15.0]
    return msg


def _sized_ff(t):
    msg = _ff(t)
    msg.points[0].velocities = [0.0, 0.0]
    return msg


NAN, INF = math.nan, math.inf
#: (topic key, fault, message of the injection time t, [(node attribute, counter), ...] that must count it)
INJECTIONS = [
    ("joint_states", "nan", lambda t: _js(t, pos=(NAN, 4.0)), [("est", "dropped_nonfinite")]),
    ("joint_states", "inf", lambda t: _js(t, vel=(INF, 0.0)), [("est", "dropped_nonfinite")]),
    ("joint_states", "size", _sized_js, [("est", "dropped_size")]),
    ("joint_states", "names", lambda t: _js(t, names=("cart", "winch")), [("est", "dropped_names")]),
    ("joint_states", "stale", lambda t: _js(t - S_NS), [("est", "dropped_stamp_backwards")]),
    ("joint_states", "future", lambda t: _js(t + S_NS), [("est", "dropped_stamp_future")]),
    ("rope_force", "nan", lambda t: wrench_msg(t, NAN), [("est", "rope_force_invalid")]),
    ("rope_force", "inf", lambda t: wrench_msg(t, INF), [("est", "rope_force_invalid")]),
    ("rope_force", "stale", lambda t: wrench_msg(t - S_NS, 126.5), [("est", "rope_force_invalid")]),
    ("rope_force", "future", lambda t: wrench_msg(t + S_NS, 126.5), [("est", "rope_force_invalid")]),
    ("state_estimate", "nan", lambda t: _est(t, pos=(15.0, NAN, 0.0)),
     [("ctl", "dropped_nonfinite"), ("gen", "invalid_messages")]),
    ("state_estimate", "inf", lambda t: _est(t, vel=(0.0, 0.0, -INF)),
     [("ctl", "dropped_nonfinite"), ("gen", "invalid_messages")]),
    ("state_estimate", "size", lambda t: _est(t, pos=(15.0, 4.0)), [("ctl", "dropped_size"),
                                                                    ("gen", "invalid_messages")]),
    ("state_estimate", "names", lambda t: _est(t, names=("s", "l", "phi")),
     [("ctl", "dropped_names"), ("gen", "invalid_messages")]),
    ("state_estimate", "stale", lambda t: _est(t - S_NS), [("ctl", "dropped_stamp_backwards"),
                                                           ("gen", "invalid_messages")]),
    ("state_estimate", "future", lambda t: _est(t + S_NS), [("ctl", "dropped_stamp_future"),
                                                            ("gen", "invalid_messages")]),
    ("feedforward", "nan", lambda t: _ff(t, y=(NAN, 4.0, 0.0)), [("ctl", "dropped_nonfinite")]),
    ("feedforward", "inf", lambda t: _ff(t, u=(INF, 0.0)), [("ctl", "dropped_nonfinite")]),
    ("feedforward", "size", _sized_ff, [("ctl", "dropped_size")]),
    ("feedforward", "names", lambda t: _ff(t, names=("load_x", "load_z", "swing")), [("ctl", "dropped_names")]),
    ("feedforward", "timing", lambda t: _ff(t, tfs_ns=DT_NS), [("ctl", "dropped_timing")]),
    ("feedforward", "stale", lambda t: _ff(t - S_NS), [("ctl", "dropped_stamp_backwards")]),
    ("feedforward", "future", lambda t: _ff(t + S_NS), [("ctl", "dropped_stamp_future")]),
    ("reference", "nan", lambda t: _ref(t, z=(NAN, 4.0)), [("ff", "dropped_nonfinite")]),
    ("reference", "inf", lambda t: _ref(t, z=(15.0, INF)), [("ff", "dropped_nonfinite")]),
    ("reference", "size", lambda t: _ref(t, points=2), [("ff", "dropped_size")]),
    ("reference", "names", lambda t: _ref(t, names=("trolley", "hoist")), [("ff", "dropped_names")]),
    ("reference", "timing", lambda t: _ref(t, dt_ns=2 * DT_NS), [("ff", "dropped_timing")]),
    ("reference", "stale", lambda t: _ref(t - S_NS), [("ff", "dropped_stamp_backwards")]),
    ("reference", "future", lambda t: _ref(t + S_NS), [("ff", "dropped_stamp_jump")]),
    ("goal", "nan", lambda t: point_msg(t, NAN, 5.0), [("gen", "invalid_messages"), ("gen", "refused")]),
    ("goal", "inf", lambda t: point_msg(t, 14.0, INF), [("gen", "invalid_messages"), ("gen", "refused")]),
    ("goal", "outside rail", lambda t: point_msg(t, 30.0, 5.0), [("gen", "refused")]),
    ("goal", "rope too short", lambda t: point_msg(t, 14.0, 1.0), [("gen", "refused")]),
    ("trajectory_request", "garbage", lambda t: String(data="paper9 x"), [("gen", "refused")]),
    ("trajectory_request", "empty", lambda t: String(data=""), [("gen", "refused")]),
]
#: the command link: the relay replaces the controller's command of one period (the driver ignores it)
CORRUPTIONS = [("nan", [NAN, 0.0], "invalid_commands_nonfinite"), ("inf", [0.0, -INF], "invalid_commands_nonfinite"),
               ("size 1", [0.1], "invalid_commands_size"), ("size 3", [0.0, 0.0, 0.0], "invalid_commands_size")]
_TYPES = {"joint_states": JointState, "rope_force": WrenchStamped, "state_estimate": JointState,
          "feedforward": JointTrajectory, "reference": JointTrajectory, "goal": PointStamped,
          "trajectory_request": String}
_TOPICS = {"joint_states": "/joint_states", "rope_force": "/rope_force", "state_estimate": "/crane/state_estimate",
           "feedforward": "/crane/feedforward", "reference": "/crane/reference", "goal": "/crane/goal",
           "trajectory_request": "/crane/trajectory_request"}


def test_invalid_messages_on_every_input_are_dropped_counted_and_never_reach_the_command(ros):  # noqa: F811
    g = CraneGraph(ros, relay="commands")
    pubs = {k: ros.publisher(_TYPES[k], _TOPICS[k], publisher_qos(k)) for k in _TYPES}
    for p in pubs.values():
        assert ros.wait_matched(p)
    t_start = g.start("paper1")
    g.run(0.5)
    expected = {}
    for key, fault, make, counters in INJECTIONS:
        node_counts = [(getattr(g, attr).diag.counters, c) for attr, c in counters]
        before = [n[c] for n, c in node_counts]
        pubs[key].publish(make(g.t_ns))
        assert ros.wait_for(lambda: all(n[c] > b for (n, c), b in zip(node_counts, before)), 5.0), (key, fault)
        for attr, c in counters:
            expected[(attr, c)] = getattr(g, attr).diag.counters[c]
        g.run(0.1)
    for fault, data, counter in CORRUPTIONS:
        before = g.sim.diag.counters[counter], g.est.diag.counters["commands_invalid"]
        g.relay.corrupt.append(lambda m, d=data: Float64MultiArray(data=d))
        assert ros.wait_for(lambda: (g.sim.diag.counters[counter], g.est.diag.counters["commands_invalid"])
                            > before and g.est.diag.counters["commands_invalid"] > before[1], 5.0), fault
        expected[("sim", counter)] = g.sim.diag.counters[counter]
        expected[("est", "commands_invalid")] = g.est.diag.counters["commands_invalid"]
        g.run(0.1)
    t_end = g.t_ns
    g.wait_event("finished", len(g.status.msgs), 60.0)
    g.run(0.5)
    err = g.load_errors(t_start)
    sup = g.ctl.supervisor
    print(f"\n{len(INJECTIONS)} injections + {len(CORRUPTIONS)} corrupted commands during paper1 "
          f"({(t_end - t_start) * 1e-9:.1f} s): load error max {1e3 * err.max():.2f} mm, RMS "
          f"{1e3 * np.sqrt(np.mean(err ** 2)):.2f} mm; sc_feedforward restarts {g.ff.diag.counters['restarts']}; "
          f"controller {sup.counts}")
    assert_commands_safe(g.cmds)
    _, y, v = g.states(t_start)
    assert_state_within_limits(y, v)
    # nothing invalid got through: the controller tracked throughout (no watchdog trip, no stop), one command
    # per period, and the tracking error stays within the bound of the clean graph run (test_graph: 5 mm; the
    # clean in-process run measures 1.5-2.9 mm): the four periods with an ignored (corrupted) command and the
    # two solver restarts after the stale / future references cost less than that.
    assert sup.state == "tracking" and sup.counts["watchdog_trips"] == 0 and sup.counts["controller_errors"] == 0
    assert g.sim.diag.counters["missed_steps"] == 0 and g.sim.diag.counters["watchdog_stops"] == 0
    assert err.max() < 5e-3, err.max()
    assert g.ff.diag.counters["restarts"] == 3 and g.ff.diag.counters["solver_errors"] == 0
    # every drop is on /diagnostics, under the counter of its kind
    for (attr, c), n in expected.items():
        g.wait_diag(GRAPH[attr], lambda kv, c=c, n=n: int(kv.get(c, -1)) >= n)
    assert len(g.events("refused")) == sum(1 for i in INJECTIONS if ("gen", "refused") in i[3])


# ---------------------------------------------------------------------------------------- loss, delay
def check_stop(g, t_stop: int, seconds: float):
    """Run ``seconds`` after a stop at sim time ``t_stop`` (longer while a swing-aware stop is in progress: until
    it ended, plus 0.3 s) and check it: the commands stay within the velocity and rate limits and end on an exact
    zero; a ramp stop decreases monotonically in exactly ceil(|u| / (accel dt)) commands (the drives are never
    asked to brake harder than the limits allow, nor softer). Returns (|u| at the stop in m/s, sim time of the
    first zero command, largest distance in m of trolley and hoist from where they were 10 periods later)."""
    i0 = max(i for i, (t, _) in enumerate(g.cmd_times) if t <= t_stop)
    g.run(seconds)
    sup = g.ctl.supervisor
    planned = sup.counts["planned_stops"] > 0 and "swing-aware stop" in sup.reason
    if sup.state == "stopping":
        g.run_until(lambda: sup.state != "stopping", 60.0)
        g.run(0.3)
    u = np.array([c for _, c in g.cmd_times[i0:]])
    assert_commands_safe(u)
    zero = np.flatnonzero(np.all(u == 0.0, axis=1))
    assert zero.size, "the command never reached zero"
    j = int(zero[0])
    mag = np.abs(u[:j + 1])
    if not planned:
        assert np.all(np.diff(mag, axis=0) <= 1e-12), "the ramp is not monotone"
        assert j == math.ceil(float(np.max(mag[0] / (np.array(LIM.accel) * DT))) - 1e-9), j
    t_zero = g.cmd_times[i0 + j][0]
    t, y, v = g.states(t_zero + 10 * DT_NS)   # 10 periods: the drives (time constants 20, 30 ms) follow
    excursion = np.max(np.abs(y[:, :2] - y[0, :2]), axis=0)
    return mag[0], t_zero, excursion


def test_lost_estimator_inputs_degrade_gracefully_then_the_watchdog_stops_the_crane(ros):  # noqa: F811
    # a lost measurement costs a lockstep timeout (the drives hold the previous command for that period, as a
    # real driver does); 50 ms instead of 500 keeps the test short and is still 10x the in-process answer time
    g = CraneGraph(ros, relay="estimator", seed=4, crane_sim={"sim_time.command_timeout": 0.05})
    t0 = g.start("paper1")
    for r in g.relays:
        r.drop = 0.1
    g.run(5.0)
    err = g.load_errors(t0)
    js, c, sup = g.relay_js, g.est.diag.counters, g.ctl.supervisor
    print(f"\n10 % loss over 5 s of paper1: {js.dropped} joint states and {g.relay_force.dropped} rope forces lost "
          f"(longest run {js.longest_run}); load error max {1e3 * err.max():.2f} mm, RMS "
          f"{1e3 * np.sqrt(np.mean(err ** 2)):.2f} mm; bridged predicts {c['bridged_predicts']}, updates without "
          f"force {c['updates_without_force']}, late force updates {c['late_force_updates']}, gated s/l "
          f"{c['gated_s']}/{c['gated_l']}, re-initialisations {g.est.initialised - 1}; feedforward restarts "
          f"{g.ff.diag.counters['restarts']}, generator caught up {g.gen.diag.counters['caught_up_ticks']}; "
          f"controller {sup.counts}")
    # Every lost measurement is bridged: the estimator predicts over the gap, the drives hold the last command
    # for the lost period (a lockstep timeout). Measured 1.4-1.8 mm max (clean run 1.5 mm); bound: test_graph's.
    assert sup.state == "tracking" and sup.counts["watchdog_trips"] == 0
    assert err.max() < 5e-3, err.max()
    # (a lost measurement costs the lockstep a timeout, or none when the controller's tick coasts first)
    # (and a few more where an answer took longer than the 50 ms lockstep timeout on a busy machine)
    assert c["bridged_predicts"] == js.dropped and g.sim.diag.counters["missed_steps"] <= js.dropped + 5
    assert c["updates_without_force"] >= g.relay_force.dropped - js.dropped
    # half of the measurements lost (runs of up to 9 in a row): still no stop (issue 10, case 1: late or lost
    # samples never stop a moving crane; input_timeout 0.1 s); 2 s of it
    for r in g.relays:
        r.drop, r.longest_run = 0.5, 0
    t_half = g.t_ns
    g.run(2.0)
    err = g.load_errors(t_half)
    print(f"50 % loss over 2 s: {js.dropped} joint states lost in all (longest run {js.longest_run}); load error max "
          f"{1e3 * err.max():.2f} mm")
    assert sup.state == "tracking" and sup.counts["watchdog_trips"] == 0 and js.longest_run < 10
    assert err.max() < 10e-3, err.max()
    # every measurement lost: a real loss stops the crane within input_timeout, open loop along a stop plan
    # (no estimate to feed back), and it ends at rest
    for r in g.relays:
        r.drop = 1.0
    t_loss = g.t_ns
    g.run_until(lambda: sup.state != "tracking", 20.0)
    t_stop = g.t_ns
    u0, t_zero, excursion = check_stop(g, t_stop, 0.8)
    print(f"all lost: watchdog after {(t_stop - t_loss) * 1e-9:.2f} s ({sup.reason}); from |u| = "
          f"{np.round(u0, 3)} m/s to zero in {(t_zero - t_stop) * 1e-9:.2f} s; then trolley, hoist within "
          f"{np.round(1e3 * excursion, 2)} mm")
    assert "watchdog: state estimate" in sup.reason and t_stop - t_loss <= 12 * DT_NS
    assert "stopped swing-aware" in sup.reason and sup.counts["stop_commands"] > 0
    # the drives are at rest 20 periods (> 6 time constants) after the stop ended and stay there (no damping
    # without estimates)
    _, _, v = g.states(t_zero + 20 * DT_NS)
    assert np.all(np.abs(v[:, :2]) < 1e-3) and np.all(excursion < 1e-3), (np.abs(v[:, :2]).max(), excursion)
    assert sup.state == "stopped" and sup.counts["damp_commands"] == 0


def test_delayed_estimator_inputs_degrade_gracefully_then_the_watchdog_stops_the_crane(ros):  # noqa: F811
    g = CraneGraph(ros, relay="estimator", crane_sim={"sim_time.command_timeout": 0.05})
    for r in g.relays:
        r.delay = 1
    t0 = g.start("paper1")
    g.run(3.5)
    t1 = g.t_ns
    for r in g.relays:   # one more period of delay: one period without an estimate, then every one 20 ms late
        r.delay = 2
    g.run(3.5)
    t2 = g.t_ns
    e1, e2 = g.load_errors(t0, t1), g.load_errors(t1, t2)
    sup, c = g.ctl.supervisor, g.ctl.diag.counters
    print(f"\nestimator inputs delayed 1 period: load error max {1e3 * e1.max():.2f} mm, RMS "
          f"{1e3 * np.sqrt(np.mean(e1 ** 2)):.2f} mm; 2 periods: max {1e3 * e2.max():.2f} mm, RMS "
          f"{1e3 * np.sqrt(np.mean(e2 ** 2)):.2f} mm; late estimates {sup.counts['late_estimates']}")
    # The estimator predicts each period with the command the drives held then, and the controller applies the
    # feedforward of now to the error of the estimate's time, so a delay costs only the feedback's lag.
    # Measured over paper1: 1.5 mm at 1 period (as undelayed), 3.2 mm at 2; without the two compensations
    # 27 and 52 mm. Bounds: 5 mm (test_graph's) and 8 mm.
    assert sup.state == "tracking" and sup.counts["watchdog_trips"] == 0
    assert e1.max() < 5e-3 and e2.max() < 8e-3, (e1.max(), e2.max())
    assert sup.counts["late_estimates"] >= (t2 - t0) // DT_NS - 5
    for r in g.relays:   # 120 ms: beyond input_timeout = 100 ms, every estimate is too old to act on
        r.delay = 12
    t_delay = g.t_ns
    g.run_until(lambda: sup.state != "tracking", 10.0)
    t_stop = g.t_ns
    u0, t_zero, _ = check_stop(g, t_stop, 0.5)
    print(f"12 periods: watchdog after {(t_stop - t_delay) * 1e-9:.2f} s ({sup.reason}); from "
          f"{np.round(u0, 3)} m/s to zero in {(t_zero - t_stop) * 1e-9:.2f} s; {c['dropped_stamp_stale']} "
          f"estimates dropped as too old")
    assert "watchdog: state estimate" in sup.reason and t_stop - t_delay <= 12 * DT_NS
    # no estimate to act on: the stop plan runs open loop, no damping afterwards
    assert c["dropped_stamp_stale"] >= 40 and sup.counts["damp_commands"] == 0
