"""The bringup's recorder node: every stream of the graph with stamps and arrival times, and its evaluation.

Recorded (callbacks only append tuples), each message with its DDS source timestamp (publish time, system clock,
so comparable across processes and independent of how late this process takes the message) and its arrival on
the node clock (sim time under use_sim_time):: /crane/reference (point 0: z_d, z_d', z_d'' at t_k), /crane/feedforward
(u_d, y_d at t_k), /crane_sim/true_state (y, v), /crane/state_estimate (y^, v^), /joint_states (stamps),
/velocity_controller/commands (u, no stamp), /diagnostics (latest status per node), /crane/plan_status. The
recorder subscribes reliable with deep queues (every publisher of the graph is reliable), so it loses nothing
when it lags.

``evaluate`` builds the run on the truth stamps (row k at t_k, u the command that answered the state estimate of
t_k: the controller publishes one command per estimate after receiving it, so by publish times a command belongs
to the last estimate published before it) and computes the offline simulator's metrics
(crane_sc.analysis.metrics.run_metrics: load error against the reference, swing, commands) plus the timing of the
graph: missed cycles, command period jitter and the latency from a /joint_states message to the command computed
from it (matched by stamp through the state estimate that answered it).
"""
from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from ..analysis.metrics import run_metrics
from ..core import model
from ..interfaces import ESTIMATE_JOINTS, MEASURED_JOINTS, topic
from ..nodes.base import CraneNode
from ..nodes.conversions import MessageError, feedforward_from_msg, joint_state_from_msg, stamp_ns
from ..nodes.qos import qos_profile, subscription_qos
from ..interfaces import QosIntent

#: the recorder wants every sample: reliable (matches every crane_sc publisher) and a deep queue
_RECORD_QOS = QosIntent("reliable", "volatile", 200, "recording")

__all__ = ["GraphRecorder", "evaluate", "evaluate_timing", "percentiles", "control_period", "source_ns",
           "reference_row", "feedforward_row", "state_row", "joint_states_row", "command_row", "CSV_COLUMNS",
           "TIMING_TOPICS"]

#: what ``--record timing`` subscribes (a light recorder for benchmarks at high rates)
TIMING_TOPICS = ("joint_states", "state_estimate", "commands", "diagnostics", "plan_status")

CSV_COLUMNS = ("t", "zd_x", "zd_z", "z_x", "z_z", "s", "l", "phi", "ds", "dl", "dphi", "s_hat", "l_hat", "phi_hat",
               "u_s", "u_l", "ud_s", "ud_l")


def source_ns(info) -> int:
    """The DDS source timestamp (publish time, system clock) of a message in ns from its rclpy message info; the
    received timestamp where the RMW gives no source timestamp (0)."""
    return info.get("source_timestamp") or info["received_timestamp"]


# Row builders shared by GraphRecorder and crane_sc.bringup.bag.recording_from_bag, so that a bag gives the rows of
# a live recording. ``stamp(t_ns)`` maps a message stamp to the recording's epoch (called only for a kept row);
# ``times`` is (node clock at arrival, source timestamp, received timestamp) in ns. None: the message is skipped.
def reference_row(msg, stamp):
    """/crane/reference: (stamp, z_d, z_d', z_d'') of point 0."""
    if not msg.points:
        return None
    p = msg.points[0]
    return (stamp(stamp_ns(msg.header.stamp)), *p.positions, *p.velocities, *p.accelerations)


def feedforward_row(msg, stamp):
    """/crane/feedforward: (stamp, u_d, y_d)."""
    try:
        f = feedforward_from_msg(msg)
    except MessageError:
        return None
    return (stamp(f.t_ns), *f.u, *f.y)


def _joint(msg, names):
    try:
        return joint_state_from_msg(msg, names, need_velocity=False)
    except MessageError:
        return None


def state_row(msg, stamp, times):
    """/crane_sim/true_state or /crane/state_estimate: (stamp, y, v, clock, source, received); needs velocities."""
    if (r := _joint(msg, ESTIMATE_JOINTS)) is None or r[2] is None:
        return None
    return (stamp(r[0]), *r[1], *r[2], *times)


def joint_states_row(msg, stamp, times):
    """/joint_states: (stamp, clock, source, received)."""
    if (r := _joint(msg, MEASURED_JOINTS)) is None:
        return None
    return (stamp(r[0]), *times)


def command_row(msg, times):
    """/velocity_controller/commands (no stamp): (clock, source, u_s, u_l, received)."""
    if len(msg.data) != 2:
        return None
    clock, src, rcv = times
    return (clock, src, float(msg.data[0]), float(msg.data[1]), rcv)


def control_period(rec) -> float:
    """The control period in s from the message stamps of a recording (reference, else estimates)."""
    stamps = np.array([r[0] for r in (rec.reference or rec.estimate)], dtype=float)
    if len(stamps) < 2:
        raise ValueError("too few messages to find the control period")
    return float(np.median(np.diff(stamps))) / 1e9


class GraphRecorder(CraneNode):
    """Subscribes the graph's topics (default names of crane_sc.interfaces) and keeps everything in lists; with
    ``bag`` (crane_sc.bringup.bag.BagRecorder) the same subscriptions also write every message into the bag."""

    def __init__(self, topics=None, bag=None, **kw):
        super().__init__("crane_bringup_recorder", **kw)
        self.reference, self.feedforward, self.truth, self.estimate = [], [], [], []
        self.joint_states, self.commands, self.plan_status = [], [], []
        self.diagnostics: dict = {}     # latest DiagnosticStatus per name as a dict
        self.diag_seq: dict = {}        # how many statuses of each name arrived
        self.diag_base: dict = {}       # the statuses when the plan was accepted
        self.recording = False
        # epochs keep the ns values small enough for exact float64 arrays (1.8e18 ns would round to 256 ns)
        self.stamp0 = None                       # first message stamp (node clock of the publishers)
        self.sys0 = time.time_ns()               # system clock (DDS source / received timestamps)
        self.subs = {}
        for key, typ, cb in (("reference", JointTrajectory, self._on_reference),
                             ("feedforward", JointTrajectory, self._on_feedforward),
                             ("true_state", JointState, self._state_callback(self.truth)),
                             ("state_estimate", JointState, self._state_callback(self.estimate)),
                             ("joint_states", JointState, self._on_joint_states),
                             ("commands", Float64MultiArray, self._on_command),
                             ("diagnostics", DiagnosticArray, self._on_diagnostics),
                             ("plan_status", String, self._on_status)):
            if topics is not None and key not in topics:
                continue
            qos = subscription_qos(key) if key == "plan_status" else qos_profile(_RECORD_QOS)
            if bag is not None:   # --bag: one raw reader feeds the bag and this callback (crane_sc.bringup.bag)
                self.subs[key] = bag.subscribe(self, topic(key), cb, qos)
            else:
                self.subs[key] = self.create_subscription(typ, topic(key).name, cb, qos)
        self.controller_state = None   # the controller's latest /crane/controller_state (not a readiness stream)
        if topics is None or "controller_state" in topics:
            self.create_subscription(String, topic("controller_state").name,
                                     lambda m: setattr(self, "controller_state", m.data),
                                     subscription_qos("controller_state"))
        if bag is not None:
            bag.attach(self)      # the topics the evaluation does not need, for the bag only

    def _now(self, info):
        """(node clock at arrival, source timestamp, received timestamp) in ns (the latter two since sys0)."""
        return (self.get_clock().now().nanoseconds, source_ns(info) - self.sys0,
                info["received_timestamp"] - self.sys0)

    def _stamp(self, t_ns: int) -> int:
        if self.stamp0 is None:
            self.stamp0 = t_ns
        return t_ns - self.stamp0

    def _on_reference(self, msg):
        if self.recording and (row := reference_row(msg, self._stamp)) is not None:
            self.reference.append(row)

    def _on_feedforward(self, msg):
        if self.recording and (row := feedforward_row(msg, self._stamp)) is not None:
            self.feedforward.append(row)

    def _state_callback(self, rows: list):
        """The callback of /crane_sim/true_state or /crane/state_estimate: its state_row into ``rows``."""
        def on_state(msg, info):
            if self.recording and (row := state_row(msg, self._stamp, self._now(info))) is not None:
                rows.append(row)
        return on_state

    def _on_joint_states(self, msg, info):
        if self.recording and (row := joint_states_row(msg, self._stamp, self._now(info))) is not None:
            self.joint_states.append(row)

    def _on_command(self, msg, info):
        if self.recording and (row := command_row(msg, self._now(info))) is not None:
            self.commands.append(row)

    def _on_diagnostics(self, msg):
        for st in msg.status:
            self.diag_seq[st.name] = self.diag_seq.get(st.name, 0) + 1
            self.diagnostics[st.name] = dict(level=int.from_bytes(st.level, "little") if isinstance(
                st.level, bytes) else int(st.level), message=st.message, values={v.key: v.value for v in st.values})

    def _on_status(self, msg):
        self.plan_status.append((self.get_clock().now().nanoseconds, msg.data))

    def counts(self) -> dict:
        return {k: s.get_publisher_count() for k, s in self.subs.items()}


def percentiles(x, scale: float = 1.0) -> dict:
    """{n, p50, p99, max} of ``x`` times ``scale`` (NaN when empty)."""
    x = np.asarray(x, dtype=float) * scale
    if x.size == 0:
        return {"n": 0, "p50": math.nan, "p99": math.nan, "max": math.nan}
    return {"n": int(x.size), "p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)),
            "max": float(x.max())}


def _interp_reference(ref: np.ndarray, t: np.ndarray) -> np.ndarray:
    """z_d at times t from the reference samples (t_k, z, z', z''): Taylor from the last sample at or before t."""
    idx = np.clip(np.searchsorted(ref[:, 0], t, side="right") - 1, 0, len(ref) - 1)
    tau = ((t - ref[idx, 0]) * 1e-9)[:, None]
    return ref[idx, 1:3] + tau * ref[idx, 3:5] + 0.5 * tau ** 2 * ref[idx, 5:7]


def evaluate(rec: GraphRecorder, dt: float, limits, settle_s: float) -> tuple:
    """(run, metrics) of a recording; ``run`` has t (s from the motion start), z_d, z, y, v, y_hat, u, u_d."""
    if not (rec.reference and rec.truth and rec.commands):
        raise ValueError(f"nothing to evaluate: {len(rec.reference)} references, {len(rec.truth)} truth samples, "
                         f"{len(rec.commands)} commands recorded")
    ref, tru = np.array(rec.reference, dtype=float), np.array(rec.truth, dtype=float)
    cmd = np.array(rec.commands, dtype=float)
    moving = np.any(np.abs(ref[:, 3:7]) > 0.0, axis=1)
    if not moving.any():
        raise ValueError("the reference never moved: no plan was executed while recording")
    t_start, t_end = ref[moving, 0].min(), ref[moving, 0].max() + dt * 1e9
    dt_ns = dt * 1e9
    est = np.array(rec.estimate, dtype=float) if rec.estimate else np.zeros((0, 10))
    # truth samples from 1 s before the motion to the end of the settle time, where every stream was recorded
    # (the recorder matches the publishers one after the other at start-up)
    lo = max(t_start - 1e9, ref[0, 0], est[0, 0] if len(est) else -np.inf)
    hi = min(t_end + settle_s * 1e9, ref[-1, 0], est[-1, 0] if len(est) else np.inf)
    keep = (tru[:, 0] >= lo) & (tru[:, 0] <= hi)
    tru = tru[keep]
    t_ns = tru[:, 0]
    y, v = tru[:, 1:4], tru[:, 4:7]
    z = np.array([model.output(row) for row in y])
    z_d = _interp_reference(ref, t_ns)
    answer = _answers(est, cmd)
    y_hat, u = np.full_like(y, np.nan), np.zeros((len(t_ns), 2))
    pos = {int(s): i for i, s in enumerate(est[:, 0])}
    for i, s in enumerate(t_ns):
        j = pos.get(int(s))
        if j is not None:
            y_hat[i] = est[j, 1:4]
        c = answer.get(j, ())
        # u_k: the command that answered the estimate of t_k (held from the previous one if none did)
        u[i] = cmd[c[0], 2:4] if c else (u[i - 1] if i else 0.0)
    ff = np.array(rec.feedforward, dtype=float) if rec.feedforward else np.zeros((0, 6))
    u_d = np.full((len(t_ns), 2), np.nan)
    if len(ff):
        fi = np.clip(np.searchsorted(ff[:, 0], t_ns, side="right") - 1, 0, len(ff) - 1)
        u_d = ff[fi, 1:3]
    t = (t_ns - t_start) * 1e-9
    run = SimpleNamespace(t=t, z_d=z_d, z=z, y=y, v=v, y_hat=y_hat, u=u, u_d=u_d)
    m = run_metrics(t, z_d, z, y[:, 2], u, y, tf=(t_end - t_start) * 1e-9, limits=limits)
    m["motion_time_s"] = float((t_end - t_start) * 1e-9)
    m["timing"] = _timing(rec, est, cmd, answer, t_ns[0], t_ns[-1], int(round((t_ns[-1] - t_ns[0]) / dt_ns)) + 1,
                          dt_ns)
    return run, m


def evaluate_timing(rec: GraphRecorder, dt: float) -> dict:
    """Timing of a recording of /joint_states, /crane/state_estimate and the commands only (``TIMING_TOPICS``):
    every estimate recorded; a period is missed when its stamp has no estimate or no command."""
    if not (rec.estimate and rec.commands):
        raise ValueError(f"nothing to evaluate: {len(rec.estimate)} estimates, {len(rec.commands)} commands")
    est, cmd, dt_ns = np.array(rec.estimate, dtype=float), np.array(rec.commands, dtype=float), dt * 1e9
    lo, hi = est[0, 0], est[-1, 0]
    return _timing(rec, est, cmd, _answers(est, cmd), lo, hi, int(round((hi - lo) / dt_ns)) + 1, dt_ns)


def _answers(est, cmd) -> dict:
    """estimate row -> command rows that answered it: each command belongs to the last estimate published before
    it (source timestamps; the controller publishes exactly one command per estimate, after receiving it)."""
    out: dict = {}
    if len(est) == 0 or len(cmd) == 0:
        return out
    k = np.searchsorted(est[:, 8], cmd[:, 1], side="right") - 1
    for ci, ki in enumerate(k):
        if ki >= 0:
            out.setdefault(int(ki), []).append(ci)
    return out


def _timing(rec, est, cmd, answer, lo, hi, n_periods, dt_ns) -> dict:
    """Missed cycles, command periods and joint_states -> command latency over the stamps [lo, hi] that hold
    ``n_periods`` periods.

    Under load the recorder can lose samples (a reliable keep-last writer drops what a slow reader has not taken).
    A period is therefore judged only when the next recorded estimate is exactly one period later: then the
    commands published between the two are the answers to it. The nodes' own counters (``node_counters``) are
    the authoritative count."""
    rows = [i for i, s in enumerate(est[:, 0]) if lo <= s <= hi]
    ver = [i for i in rows if i + 1 < len(est) and abs(est[i + 1, 0] - est[i, 0] - dt_ns) < 0.5 * dt_ns]
    n_cmd = [len(answer.get(i, ())) for i in ver]
    out = {"periods": int(n_periods), "estimates_recorded": len(rows),
           "recorder_lost": int(max(n_periods - len(rows), 0)), "periods_judged": len(ver),
           "commands": int(sum(n_cmd)), "missed_cycles": int(sum(1 for n in n_cmd if n == 0)),
           "extra_commands": int(sum(max(n - 1, 0) for n in n_cmd))}
    rows = ver
    # periods between the answers of consecutive periods (both judged and answered)
    judged = set(rows)
    pairs = [(answer[i][0], answer[i + 1][0]) for i in rows if answer.get(i) and answer.get(i + 1)
             and i + 1 in judged]
    a, b = (np.array([p[0] for p in pairs], dtype=int), np.array([p[1] for p in pairs], dtype=int))
    clock_period = cmd[b, 0] - cmd[a, 0] if len(pairs) else np.zeros(0)
    pub_period = cmd[b, 1] - cmd[a, 1] if len(pairs) else np.zeros(0)
    out["command_period_node_clock_ms"] = percentiles(clock_period, 1e-6)
    out["command_period_ms"] = percentiles(pub_period, 1e-6)
    out["command_jitter_node_clock_ms"] = percentiles(np.abs(clock_period - dt_ns), 1e-6)
    out["command_jitter_ms"] = percentiles(np.abs(pub_period - dt_ns), 1e-6)
    # latency: publish time of the command - publish time of the /joint_states message of the answered estimate
    js = {int(r[0]): r[2] for r in rec.joint_states}
    lat = [cmd[answer[i][0], 1] - js[int(est[i, 0])] for i in rows if answer.get(i) and int(est[i, 0]) in js]
    out["latency_joint_states_to_command_ms"] = percentiles(lat, 1e-6)
    # its two hops: driver -> estimator (publish of the estimate), estimator -> controller (publish of the command)
    out["latency_joint_states_to_estimate_ms"] = percentiles(
        [est[i, 8] - js[int(est[i, 0])] for i in rows if int(est[i, 0]) in js], 1e-6)
    out["latency_estimate_to_command_ms"] = percentiles([cmd[answer[i][0], 1] - est[i, 8] for i in rows
                                                         if answer.get(i)], 1e-6)
    # the driver's own period jitter (/joint_states publish times, consecutive stamps): the floor of the above;
    # like the command jitter, meaningful in real time only (in sim time a period lasts what the graph needs)
    stamps = sorted(s for s in js if lo <= s <= hi)
    js_period = [js[b] - js[a] for a, b in zip(stamps, stamps[1:]) if abs(b - a - dt_ns) < 0.5 * dt_ns]
    out["joint_states_jitter_ms"] = percentiles(np.abs(np.array(js_period) - dt_ns), 1e-6)
    return out
