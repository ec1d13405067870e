"""feedback_controller node, in process (sim time, tick by tick): equals FeedbackLaw, watchdog, services, drops."""
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from crane_sc.analysis.closed_loop import lab_plant_config
from crane_sc.core.control import FeedbackLaw
from crane_sc.core.feedforward import FeedforwardSample, FeedforwardStream
from crane_sc.core.flatness import flat_state
from crane_sc.core.params import CraneParams, Limits
from crane_sc.core.solvers import make_solver
from crane_sc.core.trajectory import paper_trajectory
from crane_sc.interfaces import ESTIMATE_JOINTS
from crane_sc.nodes.conversions import feedforward_from_msg, feedforward_msg, joint_state_msg
from crane_sc.nodes.feedback_controller import FeedbackController
from crane_sc.nodes.qos import publisher_qos, subscription_qos
from crane_sim.plant import CranePlant
from ros_harness import SimClock, last_status

DT_NS = 10_000_000
DT = DT_NS * 1e-9
T0_NS = 500 * 1_000_000_000   # sim time of step 0
K0 = 20                       # steps at rest before the trajectory starts
LIM = Limits()


def offline_run(mode, n_steps, offset_ns=0, trolley_error=0.02, seed=1):
    """The closed loop of one process with the core objects: messages to feed the node and the commands it
    must produce. Estimates are the true plant state plus deterministic noise (so the feedback acts) and are
    stamped ``offset_ns`` after the feedforward grid (the desired state is then advanced by the test itself)."""
    p, traj = CraneParams(), paper_trajectory("paper1")
    stream = FeedforwardStream(make_solver("gc3", p, DT))
    ref = lambda k: traj.sample((k - K0) * DT)  # noqa: E731
    stream.start(0.0, ref(0))
    law = FeedbackLaw(mode, p, LIM, DT, schedule=True)
    law.reset((0.0, 0.0))
    plant = CranePlant(lab_plant_config(p, LIM, DT, noise=False))
    y0 = flat_state(ref(0), p).y
    plant.reset((y0[0] + trolley_error, y0[1], 0.0))
    rng = np.random.default_rng(seed)
    steps, ff_prev = [], None
    for k in range(n_steps):
        ff = stream.advance(ref(k + 1))
        _, y, v = plant.true_state
        y = np.asarray(y) + rng.normal(0.0, [5e-4, 5e-4, 2e-4])
        v = np.asarray(v) + rng.normal(0.0, [2e-3, 2e-3, 1e-3])
        # desired state at the estimate time: constant acceleration over the interval; u_d and dv (for
        # [t_k, t_k+1)) shifted by tau with the backward difference to the previous sample
        tau, r = offset_ns * 1e-9, offset_ns / DT_NS
        shift = lambda a, b: [x + r * (x - w) for x, w in zip(a, b)] if ff_prev else list(a)  # noqa: E731
        desired = type("D", (), dict(y=[a + tau * (b + 0.5 * tau * c) for a, b, c in zip(ff.y, ff.v, ff.dv)],
                                     v=[b + tau * c for b, c in zip(ff.v, ff.dv)],
                                     dv=shift(ff.dv, ff_prev.dv if ff_prev else ()),
                                     u=shift(ff.u, ff_prev.u if ff_prev else ())))
        u = law.command(y, v, desired)
        ff_prev = ff if offset_ns else None
        t_ns = T0_NS + k * DT_NS
        steps.append((feedforward_msg(FeedforwardSample(t_ns, ff.u, ff.y, ff.v, ff.dv, ff.rope_force)),
                      joint_state_msg(t_ns + offset_ns, ESTIMATE_JOINTS, y, v), np.array(u)))
        plant.step(u)
    return steps


class Rig:
    def __init__(self, ros, **params):
        self.ros = ros
        self.node = ros.add(FeedbackController, use_sim_time=True, **{"diagnostics.period": 0.1, **params})
        self.ff_pub = ros.publisher(JointTrajectory, "/crane/feedforward", publisher_qos("feedforward"))
        self.est_pub = ros.publisher(JointState, "/crane/state_estimate", publisher_qos("state_estimate"))
        self.cmd = ros.recorder(Float64MultiArray, "/velocity_controller/commands", subscription_qos("commands"))
        self.diag = ros.recorder(DiagnosticArray, "/diagnostics", subscription_qos("diagnostics"))
        self.clock = SimClock(ros, T0_NS - DT_NS)
        for ep in (self.ff_pub, self.est_pub, self.cmd.subscription):
            assert ros.wait_matched(ep), "discovery timed out"
        assert self.clock.wait_ready(self.node)
        self.stop_cli = ros.helper.create_client(Trigger, "/feedback_controller/stop")
        self.enable_cli = ros.helper.create_client(SetBool, "/feedback_controller/enable")

    def set_time(self, t_ns):
        self.clock.set(t_ns)
        assert self.ros.wait_for(lambda: self.node.get_clock().now().nanoseconds == t_ns)

    def counter(self, key):
        return self.node.diag.counters[key]

    def send(self, msg, kind):
        """Publish one input and wait until the node took it (counted, valid or dropped)."""
        key = "estimates" if kind == "est" else "feedforwards"
        n = self.counter(key)
        (self.est_pub if kind == "est" else self.ff_pub).publish(msg)
        assert self.ros.wait_for(lambda: self.counter(key) > n), f"{kind} not received"

    def step(self, ff_msg, est_msg, order=("ff", "est"), t_ns=None, expect=True):
        """One period: clock to the stamp, both inputs in ``order``; returns the command (or None)."""
        self.set_time(t_ns if t_ns is not None else ff_msg.header.stamp.sec * 10**9 + ff_msg.header.stamp.nanosec)
        n = len(self.cmd)
        for kind in order:
            self.send(ff_msg if kind == "ff" else est_msg, kind)
        if not expect:
            return None
        assert self.ros.wait_for(lambda: len(self.cmd) > n), "no command"
        assert len(self.cmd) == n + 1, "exactly one command per estimate"
        return np.array(self.cmd.last.data)

    def call(self, client, request):
        return self.ros.call(client, request)

    def status(self):
        return last_status(self.diag, "feedback_controller")


def within_limits(u):
    return abs(u[0]) <= LIM.ds[1] + 1e-12 and abs(u[1]) <= LIM.dl[1] + 1e-12 and np.all(np.isfinite(u))


@pytest.mark.parametrize("mode", ["sc", "lqr", "smc"])
def test_commands_equal_feedback_law_with_random_arrival_order(ros, mode):  # noqa: F811
    n = K0 + 700   # rest, then 7 s of trajectory 1 (all of its acceleration phase and most of the motion)
    steps = offline_run(mode, n)
    rig = Rig(ros, mode=mode, autostart=True)
    rng = np.random.default_rng(7)
    err = 0.0
    for k, (ff, est, u_ref) in enumerate(steps):
        # the very first estimate before any feedforward would be answered by the (zero) stopped command
        order = ("ff", "est") if k == 0 or rng.random() < 0.5 else ("est", "ff")
        u = rig.step(ff, est, order)
        assert within_limits(u)
        err = max(err, float(np.max(np.abs(u - u_ref))))
    # same law code, same inputs; only the float64 message round trip separates them (exact in practice)
    assert err <= 1e-12, err
    sup = rig.node.supervisor
    assert sup.state == "tracking" and sup.counts["tracking_commands"] == n and sup.counts["waited"] > 0
    assert rig.counter("dropped") == 0 and sup.counts["unanswered"] == 0
    # the feedback really acted: commands differ from the plain feedforward somewhere (sc: identical)
    d = max(float(np.max(np.abs(np.array(e.data) - np.array(f.points[0].effort[:2])))) for (f, _, _), e in
            zip(steps, rig.cmd.msgs[-n:]))
    assert (d < 1e-12) if mode == "sc" else (d > 1e-3), d


def test_offset_grids_advance_the_desired_state(ros):  # noqa: F811
    # real time: the driver's stamps lie 4 ms after the generator's grid; the sample of t_k covers t_k + 4 ms
    steps = offline_run("lqr", K0 + 300, offset_ns=4_000_000)
    rig = Rig(ros, mode="lqr", autostart=True)
    err = 0.0
    for ff, est, u_ref in steps:
        u = rig.step(ff, est, t_ns=est.header.stamp.sec * 10**9 + est.header.stamp.nanosec)
        err = max(err, float(np.max(np.abs(u - u_ref))))
    assert err <= 1e-12, err
    assert rig.node.supervisor.counts["advanced"] == len(steps)


def test_feedforward_after_estimate_gives_one_command_when_it_arrives(ros):  # noqa: F811
    steps = offline_run("lqr", K0 + 100)
    rig = Rig(ros, mode="lqr", autostart=True)
    for ff, est, u_ref in steps[:K0 + 50]:
        rig.step(ff, est)
    ff, est, u_ref = steps[K0 + 50]
    rig.set_time(T0_NS + (K0 + 50) * DT_NS)
    n = len(rig.cmd)
    rig.send(est, "est")             # the sample of t_k - dt is on the window's edge: the estimate waits
    assert len(rig.cmd) == n and rig.node.supervisor.pending is not None
    rig.send(ff, "ff")
    assert ros.wait_for(lambda: len(rig.cmd) == n + 1)
    assert np.max(np.abs(np.array(rig.cmd.last.data) - u_ref)) <= 1e-12
    rig.send(est, "est")             # the same stamp again: dropped, no second command
    assert rig.counter("dropped_stamp_duplicate") == 1 and len(rig.cmd) == n + 1


def _estimates_stop(rig, steps, periods):
    """Feed ``steps``, then only the feedforward (estimates stop); returns (u before, [(supervisor state, command
    or None)] for each further period)."""
    for ff, est, _ in steps:
        rig.step(ff, est)
    u0 = np.array(rig.cmd.last.data)
    assert abs(u0[0]) > 0.3, "mid-motion: the trolley command is large"
    t, counts, out = T0_NS + (len(steps) - 1) * DT_NS, rig.node.supervisor.counts, []
    for j in range(1, periods):
        t += DT_NS
        ticks, n, c0 = counts["ticks"], len(rig.cmd), counts["commands"]
        rig.set_time(t)
        assert rig.ros.wait_for(lambda: counts["ticks"] > ticks), "watchdog timer did not fire"
        # every command the tick emitted has arrived
        assert rig.ros.wait_for(lambda: len(rig.cmd) - n == counts["commands"] - c0)
        assert len(rig.cmd) - n <= 1, "at most one command per period"
        out.append((rig.node.supervisor.state, np.array(rig.cmd.last.data) if len(rig.cmd) > n else None))
    return u0, out


def test_the_tick_coasts_through_missing_estimates_then_the_watchdog_ramps_to_zero(ros):  # noqa: F811
    """Issue 10, case 1: a late or lost estimate must not stop a moving crane; a real loss still does within
    input_timeout (0.1 s). Estimates stop: the tick coasts on the feedforward each period (the driver never
    waits for a command), the watchdog trips when the last estimate is older than 0.1 s, and the ramp (here: not
    swing-aware) ends on an exact zero that is held."""
    steps = offline_run("lqr", K0 + 400)
    rig = Rig(ros, mode="lqr", autostart=True, **{"stop.swing_aware": False})
    u0, out = _estimates_stop(rig, steps, 70)
    states = [s for s, _ in out]
    trip = states.index("stopped")
    # the first tick (10 ms after the last command) waits for the estimate's grace, each one after coasts, and the
    # tick 110 ms after the last estimate finds it older than 100 ms
    assert trip == 10 and states[:trip] == ["tracking"] * trip, states[:12]
    cmds = [u for _, u in out]
    assert cmds[0] is None and all(u is not None for u in cmds[1:]), ["-" if u is None else "u" for u in cmds]
    sup = rig.node.supervisor
    assert sup.counts["coast_commands"] == 9 and sup.faulted and "watchdog: state estimate" in sup.reason
    u = np.vstack([u0] + cmds[1:])
    assert np.all(np.abs(np.diff(u, axis=0)) <= 3.0 * DT + 1e-12) and all(within_limits(c) for c in u)
    zero = int(np.flatnonzero(np.all(u == 0.0, axis=1))[0])
    assert np.all(u[zero:] == 0.0) and zero > trip, (zero, trip)
    assert ros.wait_for(lambda: rig.status() is not None and rig.status().level == DiagnosticStatus.ERROR
                        and "watchdog" in rig.status().message, 5.0)
    kv = {v.key: v.value for v in rig.status().values}
    assert kv["enabled"] == "False" and kv["watchdog_trips"] == "1" and kv["mode"] == "lqr"


def test_when_estimates_stop_the_crane_stops_swing_aware_open_loop(ros):  # noqa: F811
    """Issue 10, case 7: with the estimator gone the stop follows the stop plan open loop (the feedforward alone
    keeps a crane on its plan to millimetres), one command per tick, and ends on an exact zero."""
    steps = offline_run("lqr", K0 + 400)
    rig = Rig(ros, mode="lqr", autostart=True)
    u0, out = _estimates_stop(rig, steps, 400)
    states = [s for s, _ in out]
    assert states[10] == "stopping" and states[-1] == "stopped", (states[8:13], states[-1])
    sup = rig.node.supervisor
    assert "swing-aware stop" in sup.reason and "stopped swing-aware at" in sup.reason, sup.reason
    u = np.vstack([u0] + [c for _, c in out if c is not None])
    assert np.all(np.abs(np.diff(u, axis=0)) <= 3.0 * DT + 1e-12) and all(within_limits(c) for c in u)
    assert np.all(u[-20:] == 0.0) and sup.counts["stop_commands"] > 50


def test_stop_and_enable_services(ros):  # noqa: F811
    steps = offline_run("lqr", K0 + 500)
    # no autostart: starts disabled, commands held at zero; the plain stop (the damped hold: test_faults.py)
    rig = Rig(ros, mode="lqr", **{"stop.damp_swing": False, "stop.swing_aware": False})
    # /crane/controller_state, latched: a reader that comes later still gets the state (issue 14)
    states = ros.recorder(String, "/crane/controller_state", subscription_qos("controller_state"))
    assert ros.wait_for(lambda: len(states.msgs) == 1)
    assert states.msgs[0].data == "stopped: disabled (waiting for ~/enable)", states.msgs[0].data
    for ff, est, _ in steps[:5]:
        assert np.all(rig.step(ff, est) == 0.0)
    res = rig.call(rig.enable_cli, SetBool.Request(data=True))
    assert res.success, res.message
    assert ros.wait_for(lambda: states.msgs[-1].data == "tracking"), [m.data for m in states.msgs]
    for ff, est, u_ref in steps[5:K0 + 400]:
        u = rig.step(ff, est)
    assert abs(u[0]) > 0.3
    res = rig.call(rig.stop_cli, Trigger.Request())
    assert res.success and rig.node.supervisor.state == "stopped" and not rig.node.supervisor.faulted
    assert ros.wait_for(lambda: states.msgs[-1].data.startswith("stopped: stopped by ~/stop")), \
        [m.data for m in states.msgs]
    prev, last = u, steps[K0 + 399][1]
    for ff, _, _ in steps[K0 + 400:K0 + 460]:        # inputs keep coming: ramp to zero, stay stopped
        # the crane of this test stops where it is (an estimate frozen at the last position, at rest)
        est = joint_state_msg(ff.header.stamp.sec * 10**9 + ff.header.stamp.nanosec, ESTIMATE_JOINTS,
                              list(last.position), [0.0, 0.0, 0.0])
        u = rig.step(ff, est)
        assert np.all(np.abs(u - prev) <= 3.0 * DT + 1e-12) and np.all(np.abs(u) <= np.abs(prev) + 1e-12)
        prev = u
    assert np.all(u == 0.0)
    # mid-motion the crane stands still while the desired state moves on: enabling is refused with a reason
    res = rig.call(rig.enable_cli, SetBool.Request(data=True))
    assert not res.success and "inconsistent state" in res.message and "off the desired state" in res.message
    # stale inputs: refused too (the clock runs on without inputs)
    rig.set_time(T0_NS + (K0 + 470) * DT_NS)
    res = rig.call(rig.enable_cli, SetBool.Request(data=True))
    assert not res.success and "stale" in res.message
    assert ros.wait_for(lambda: rig.status() is not None and rig.status().level == DiagnosticStatus.WARN
                        and "~/stop" in rig.status().message, 5.0)


def test_parameters_change_only_while_stopped_and_bad_tuning_is_refused(ros):  # noqa: F811
    steps = offline_run("lqr", K0 + 10)
    rig = Rig(ros, mode="lqr", autostart=True)
    for ff, est, _ in steps:
        rig.step(ff, est)
    (res,) = rig.node.set_parameters([Parameter("mode", value="smc")])
    assert not res.successful and "only while stopped" in res.reason
    (res,) = rig.node.set_parameters([Parameter("input_timeout", value=0.05)])   # not a law parameter
    assert res.successful and rig.node.supervisor.timeout_ns == 50_000_000
    rig.call(rig.stop_cli, Trigger.Request())
    for param, reason in ((Parameter("lqr.r_diag", value=[0.0, 100.0]), "positive definite"),
                          (Parameter("lqr.q_diag", value=[1.0, 2.0]), "6 finite numbers"),
                          (Parameter("smc.kappa", value=[-1.0, 1.0]), "kappa must be positive"),
                          (Parameter("mode", value="pid"), "must be one of")):
        (res,) = rig.node.set_parameters([param])
        assert not res.successful and reason in res.reason, (param.name, res.reason)
    (res,) = rig.node.set_parameters([Parameter("mode", value="smc")])
    assert res.successful and rig.node.supervisor.law.mode == "smc"


def test_invalid_inputs_are_dropped_and_counted(ros):  # noqa: F811
    steps = offline_run("lqr", K0 + 30)
    rig = Rig(ros, mode="lqr", autostart=True)
    for ff, est, _ in steps[:K0]:
        rig.step(ff, est)
    ff, est, u_ref = steps[K0]
    rig.set_time(T0_NS + K0 * DT_NS)
    n = len(rig.cmd)
    bad_est = joint_state_msg(T0_NS + K0 * DT_NS, ESTIMATE_JOINTS, [math.nan, 4.0, 0.0], [0.0, 0.0, 0.0])
    wrong = joint_state_msg(T0_NS + K0 * DT_NS, ("trolley", "hoist"), [15.0, 4.0], [0.0, 0.0])
    future = joint_state_msg(T0_NS + (K0 + 100) * DT_NS, ESTIMATE_JOINTS, list(est.position), list(est.velocity))
    bad_ff = feedforward_msg(FeedforwardSample(T0_NS + K0 * DT_NS, (0.0, 0.0), (15.0, 4.0, math.inf), (0.0,) * 3,
                                               (0.0,) * 3, 126.0))
    old = steps[K0 - 5][1]
    for msg, kind in ((bad_est, "est"), (wrong, "est"), (future, "est"), (old, "est"), (bad_ff, "ff")):
        rig.send(msg, kind)
    assert len(rig.cmd) == n, "nothing is published for invalid inputs"
    c = rig.node.diag.counters
    assert (c["dropped_nonfinite"], c["dropped_names"], c["dropped_stamp_future"], c["dropped_stamp_backwards"],
            c["dropped"]) == (2, 1, 1, 1, 5)
    u = rig.step(ff, est)                  # the valid pair still gives the law's command
    assert np.max(np.abs(u - u_ref)) <= 1e-12 and rig.node.supervisor.state == "tracking"


def test_a_lost_feedforward_sample_is_bridged_by_the_one_before(ros):  # noqa: F811
    steps = offline_run("lqr", K0 + 150)
    rig = Rig(ros, mode="lqr", autostart=True)
    law = FeedbackLaw("lqr", CraneParams(), LIM, DT, schedule=True)
    law.reset((0.0, 0.0))
    ffs = [feedforward_from_msg(f) for f, _, _ in steps]
    lost = K0 + 100                    # mid-motion; its feedforward never arrives
    err = 0.0
    for k, (ff, est, _) in enumerate(steps):
        if k == lost:
            rig.set_time(T0_NS + k * DT_NS)
            n = len(rig.cmd)
            rig.send(est, "est")      # waits: the sample of t_k - dt is on the window's edge
            assert len(rig.cmd) == n
            continue
        if k == lost + 1:
            # sample k + 1 shows that sample k is lost: the waiting estimate of t_k is answered with sample k - 1
            # advanced by dt (constant acceleration; u_d and dv shifted with the backward difference)
            rig.set_time(T0_NS + k * DT_NS)
            n = len(rig.cmd)
            rig.send(ff, "ff")
            assert ros.wait_for(lambda: len(rig.cmd) == n + 1)
            a, b, y, v = ffs[lost - 1], ffs[lost - 2], steps[lost][1].position, steps[lost][1].velocity
            desired = type("D", (), dict(y=[p + DT * (q + 0.5 * DT * c) for p, q, c in zip(a.y, a.v, a.dv)],
                                         v=[q + DT * c for q, c in zip(a.v, a.dv)],
                                         dv=[2 * c - d for c, d in zip(a.dv, b.dv)],
                                         u=[2 * c - d for c, d in zip(a.u, b.u)]))
            err = max(err, float(np.max(np.abs(np.array(rig.cmd.last.data) - law.command(y, v, desired)))))
            rig.send(est, "est")
            assert ros.wait_for(lambda: len(rig.cmd) == n + 2)
            u = np.array(rig.cmd.last.data)
        else:
            u = rig.step(ff, est)
        err = max(err, float(np.max(np.abs(u - law.command(est.position, est.velocity, ffs[k])))))
    assert err <= 1e-12, err
    sup = rig.node.supervisor
    assert sup.state == "tracking" and sup.counts["watchdog_trips"] == 0 and sup.counts["advanced"] == 1
