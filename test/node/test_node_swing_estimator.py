"""swing_estimator node, in process: equals the core SwingEstimator on a simulated run of paper trajectory 1;
lost, invalid, future and off-grid measurements; missing rope force; divergence and stream restarts; and the node
on crane_sim in sim time.

The estimator runs with use_sim_time on a clock frozen after the end of the run, so that every stamp of the run
lies in the past and a stamp beyond the clock is "in the future".
"""
import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from crane_estimator import EstimatorDivergedError, ProcessNoise, SwingEstimator
from crane_estimator.node import NODE_TAU_RATE, SPECS, SwingEstimatorNode
from crane_sc.analysis.closed_loop import estimator_noise, lab_plant_config
from crane_sc.core.params import CraneParams, Limits
from crane_sc.core.solvers import make_solver
from crane_sc.core.trajectory import paper_trajectory
from crane_sc.interfaces import MEASURED_JOINTS, QOS_SENSOR_PUB
from crane_sc.nodes.conversions import (command_msg, estimate_from_msg, joint_state_msg, stamp_ns,
                                        wrench_msg)
from crane_sc.nodes.qos import publisher_qos, qos_profile, subscription_qos
from crane_sim.node import CraneSimNode
from crane_sim.plant import CranePlant, PlantConfig
from ros_harness import diag_statuses, shipped_config_diff, SimClock

P, L = CraneParams(), Limits()
DT_NS = 10_000_000
DT = DT_NS * 1e-9
T0_NS = 1_000 * 1_000_000_000
T_CLOCK = T0_NS + 100 * 1_000_000_000
RELIABLE = qos_profile(QOS_SENSOR_PUB)


class Rig:
    def __init__(self, ros, **params):
        self.ros = ros
        self.node = ros.add(SwingEstimatorNode, use_sim_time=True, **{"diagnostics.period": 0.1, **params})
        self.clock = SimClock(ros, T_CLOCK)
        self.js_pub = ros.publisher(JointState, "/joint_states", publisher_qos("joint_states"))
        self.force_pub = ros.publisher(WrenchStamped, "/rope_force", publisher_qos("rope_force"))
        self.cmd_pub = ros.publisher(Float64MultiArray, "/velocity_controller/commands", publisher_qos("commands"))
        self.est = ros.recorder(JointState, "/crane/state_estimate", RELIABLE)
        self.load = ros.recorder(PointStamped, "/crane/load_estimate", RELIABLE)
        self.diag = ros.recorder(DiagnosticArray, "/diagnostics", subscription_qos("diagnostics"))
        for ep in (self.js_pub, self.force_pub, self.cmd_pub, self.est.subscription, self.load.subscription):
            assert ros.wait_matched(ep), "discovery timed out"
        assert self.clock.wait_ready(self.node)

    def _sent(self, pub, msg, *counters):
        c = self.node.diag.counters
        before = sum(c[k] for k in counters)
        pub.publish(msg)
        assert self.ros.wait_for(lambda: sum(c[k] for k in counters) > before, 5.0)

    def command(self, data):
        self._sent(self.cmd_pub, Float64MultiArray(data=list(data)), "commands", "commands_invalid")

    def force(self, t_ns, f):
        self._sent(self.force_pub, wrench_msg(t_ns, f), "rope_forces", "rope_force_invalid")

    def measure(self, t_ns, m=None, msg=None, expect=True):
        """Send /joint_states (from Measurement ``m`` or a ready ``msg``); returns the estimate (y, v) or None."""
        if msg is None:
            msg = joint_state_msg(t_ns, MEASURED_JOINTS, (m.s, m.l), (m.ds, m.dl))
        n_est = len(self.est)
        self._sent(self.js_pub, msg, "received")
        if not expect:
            assert len(self.est) == n_est, "no estimate expected for this measurement"
            return None
        assert self.ros.wait_for(lambda: len(self.est) > n_est and len(self.load) > n_est, 5.0)
        est = estimate_from_msg(self.est.last)
        y, v = np.asarray(est.y), np.asarray(est.v)
        assert est.t_ns == t_ns and stamp_ns(self.load.last.header.stamp) == t_ns
        return y, v

    def statuses(self):
        return diag_statuses(self.diag, "swing_estimator")


def core_estimator():
    """The filter of the offline closed loop (crane_sc.analysis.closed_loop): lab noise, drive limits, and the
    node's default tracking of the drives' time constants (crane_estimator.ukf.NODE_TAU_RATE)."""
    return SwingEstimator(P, DT, ProcessNoise(tau_rate=NODE_TAU_RATE), measurement_noise=estimator_noise(P),
                          accel_limits=L.accel)


@pytest.fixture(scope="module")
def gc3_paper1():
    return make_solver("gc3", P, DT).solve(paper_trajectory("paper1"))


def _bad_messages(t_next, t_prev):
    nan = joint_state_msg(t_next, MEASURED_JOINTS, (math.nan, 4.0), (0.0, 0.0))
    names = joint_state_msg(t_next, ("trolley", "winch"), (15.0, 4.0), (0.0, 0.0))
    size = joint_state_msg(t_next, MEASURED_JOINTS, (15.0, 4.0), (0.0,))
    future = joint_state_msg(T_CLOCK + 1_000_000_000, MEASURED_JOINTS, (15.0, 4.0), (0.0, 0.0))
    off_grid = joint_state_msg(t_next - DT_NS // 2, MEASURED_JOINTS, (15.0, 4.0), (0.0, 0.0))
    backwards = joint_state_msg(t_prev - DT_NS, MEASURED_JOINTS, (15.0, 4.0), (0.0, 0.0))
    duplicate = joint_state_msg(t_prev, MEASURED_JOINTS, (15.0, 4.0), (0.0, 0.0))
    return dict(nonfinite=nan, names=names, size=size, stamp_future=future, stamp_off_grid=off_grid,
                stamp_backwards=backwards, stamp_duplicate=duplicate)


def test_node_equals_core_estimator_on_paper1(ros, gc3_paper1):  # noqa: F811
    rig = Rig(ros)
    plant = CranePlant(lab_plant_config(P, L, DT, noise=True, seed=1))
    m = plant.reset(gc3_paper1.y[0])
    core = core_estimator()
    core.reset((m.s, m.l, 0.0), (m.ds, m.dl, 0.0))      # the node starts from the first measurement, load at rest
    rig.force(T0_NS, m.rope_force)
    y, v = rig.measure(T0_NS, m)
    assert y.tolist() == list(core.y) and v.tolist() == list(core.v)
    n, err, held, true_phi, est_phi = 1100, 0.0, (0.0, 0.0), [], []
    for k in range(n):
        t_next = T0_NS + (k + 1) * DT_NS
        if k == 300:
            pass                                    # measurement t_300 was lost: no new command, the drives hold
        elif k == 600:
            rig.command([math.nan, 0.0])            # ignored by the drives and by the estimator
        else:
            held = tuple(gc3_paper1.zoh_input(k * DT))
            rig.command(held)
        m = plant.step(held)
        core.predict(held)
        if k == 299:
            continue                                # the measurement t_300 is lost in transport
        if k == 500:
            for kind, msg in _bad_messages(t_next, t_next - DT_NS).items():
                rig.measure(t_next, msg=msg, expect=False)
                assert rig.node.diag.counters["dropped_" + kind] == 1, kind
        if k == 400:
            core.update({"s": m.s, "l": m.l})       # no load-cell sample for this stamp: partial update
        else:
            rig.force(t_next, m.rope_force)
            core.update(m)
        y, v = rig.measure(t_next, m)
        err = max(err, float(np.max(np.abs(y - core.y))), float(np.max(np.abs(v - core.v))))
        true_phi.append(plant.true_state[1][2])
        est_phi.append(y[2])
    # same data, same filter code: only float64 message round trips separate them (measured: exactly equal)
    assert err <= 1e-12, err
    rms = math.degrees(math.sqrt(np.mean((np.array(est_phi) - true_phi) ** 2)))
    assert rms < 0.1, rms     # test_ukf.py measures 0.03-0.05 deg on this run with similar noise
    c = rig.node.diag.counters
    assert c["bridged_predicts"] == 1 and c["predicts"] == n
    assert c["updates_without_force"] == 1 and c["commands_invalid"] == 1 and c["dropped"] == 7
    assert c["resets"] == 0 and rig.node.initialised == 1
    dur = rig.node.monitor.duration
    # (the callback's cost is a benchmark, make bench: not asserted on this shared machine)
    print(f"\nswing_estimator callback: {1e3 * dur.max_ever:.3f} ms max over {dur.total} messages; "
          f"|node - core| = {err:.1e}, phi RMS error {rms:.3f} deg")

    def reported():
        st = rig.statuses()
        kv = {} if not st else {x.key: x.value for x in st[-1].values}
        return kv.get("dropped") == "7" and kv.get("updates_without_force") == "1" and "NIS expected mean" in kv
    assert ros.wait_for(reported, 5.0), "diagnostics must carry the counters"
    assert any("NIS min/mean/max/p99" in {x.key for x in s.values} for s in rig.statuses())


def test_predicts_with_zero_once_the_driver_watchdog_stops_the_drives(ros):  # noqa: F811
    """Commands stop after t_9: the drives hold the last one while its age at the start of a period is within
    driver.command_timeout (10 dt, as crane_sim judges it), then zero; the estimator predicts with the same
    inputs."""
    rig = Rig(ros)
    plant = CranePlant(lab_plant_config(P, L, DT, noise=True, seed=2))
    m = plant.reset((12.0, 5.0, 0.0))
    core = core_estimator()
    core.reset((m.s, m.l, 0.0), (m.ds, m.dl, 0.0))
    rig.clock.set(T0_NS)
    rig.force(T0_NS, m.rope_force)
    rig.measure(T0_NS, m)
    err, u, k_last = 0.0, (0.4, -0.1), 9
    for k in range(40):
        if k <= k_last:
            rig.command(u)
        held = u if k <= k_last + 10 else (0.0, 0.0)
        m = plant.step(held)
        core.predict(held)
        core.update(m)
        rig.clock.set(T0_NS + (k + 1) * DT_NS)
        assert ros.wait_for(lambda: rig.node.get_clock().now().nanoseconds == rig.clock.now_ns)
        rig.force(rig.clock.now_ns, m.rope_force)
        y, v = rig.measure(rig.clock.now_ns, m)
        err = max(err, float(np.max(np.abs(y - core.y))), float(np.max(np.abs(v - core.v))))
    assert err <= 1e-12, err
    assert rig.node.diag.counters["command_timeouts"] == 1


def test_divergence_resets_and_reinitialises(ros, monkeypatch):  # noqa: F811
    rig = Rig(ros)
    for k in range(20):
        rig.force(T0_NS + k * DT_NS, P.load_mass * P.g)
        rig.measure(T0_NS + k * DT_NS, msg=joint_state_msg(T0_NS + k * DT_NS, MEASURED_JOINTS, (12.0, 5.0),
                                                            (0.0, 0.0)))

    def diverge(_z, **_kw):
        raise EstimatorDivergedError("test: covariance not finite")
    monkeypatch.setattr(rig.node.estimator, "update", diverge)
    t = T0_NS + 20 * DT_NS
    rig.measure(t, msg=joint_state_msg(t, MEASURED_JOINTS, (12.0, 5.0), (0.0, 0.0)), expect=False)
    assert rig.node.diag.counters["resets"] == 1 and not rig.node.ready
    monkeypatch.undo()
    # the next measurement re-initialises at (s, l, 0) with an unknown swing
    y, v = rig.measure(t + DT_NS, msg=joint_state_msg(t + DT_NS, MEASURED_JOINTS, (12.01, 5.0), (0.1, 0.0)))
    assert y.tolist() == [12.01, 5.0, 0.0] and v.tolist() == [0.1, 0.0, 0.0]
    assert rig.node.estimator.std[2] == pytest.approx(0.05) and rig.node.initialised == 2
    assert ros.wait_for(lambda: any(s.level == DiagnosticStatus.ERROR and "diverged" in s.message
                                    for s in rig.statuses()), 5.0)


def test_restarted_stream_and_long_gap_reinitialise(ros):  # noqa: F811
    rig = Rig(ros)
    js = lambda t: joint_state_msg(t, MEASURED_JOINTS, (12.0, 5.0), (0.0, 0.0))  # noqa: E731

    def measure(t, expect=True):
        rig.clock.set(t)
        assert ros.wait_for(lambda: rig.node.get_clock().now().nanoseconds == t)
        return rig.measure(t, msg=js(t), expect=expect)
    for k in range(10):
        measure(T0_NS + k * DT_NS)
    # a driver restarted with another phase: only off-grid stamps; resync_time (0.1 s) after the first of them
    # the next one re-initialises the filter on the new grid
    t = T0_NS + 10 * DT_NS + DT_NS // 3
    for j in range(10):
        measure(t + j * DT_NS, expect=False)
    measure(t + 10 * DT_NS)
    c = rig.node.diag.counters
    assert c["dropped_stamp_off_grid"] == 10 and c["resyncs"] == 1 and rig.node.initialised == 2
    measure(t + 11 * DT_NS)                                       # on the new grid
    measure(t + 11 * DT_NS + 2 * 10 ** 9)                         # 2 s gap > max_gap
    assert c["reinit_gap"] == 1 and rig.node.initialised == 3


def test_a_flood_of_off_grid_joint_states_is_dropped_without_restarting_the_filter(ros):  # noqa: F811
    """Issue 10, case 10: a 1 kHz /joint_states flood of off-grid messages used to re-initialise the filter 3-4
    times a second (10 drops in a row) and then stop the crane. Off-grid messages between on-grid ones are only
    dropped and counted: the filter runs on and publishes one estimate per period."""
    rig = Rig(ros)
    js = lambda t, s=12.0: joint_state_msg(t, MEASURED_JOINTS, (s, 5.0), (0.0, 0.0))  # noqa: E731
    n_est = len(rig.est)
    for k in range(30):
        t = T0_NS + k * DT_NS
        rig.clock.set(t)
        rig.force(t, P.load_mass * P.g)
        rig._sent(rig.js_pub, js(t), "received")
        for j in range(1, 10):            # nine more per period, 1 ms apart, off the grid
            rig._sent(rig.js_pub, js(t + j * 1_000_000 + 300_000, 12.3), "received")
    assert ros.wait_for(lambda: len(rig.est) - n_est >= 30, 5.0)
    c = rig.node.diag.counters
    # the ninth of each period lies 0.7 ms before the next grid point, within stamp_tolerance (1 ms): it is taken
    # for that period, its s (0.3 m off) fails the outlier gate, so its estimate is withheld, and the real sample
    # of the period is fused after it and publishes the period's estimate (the last period's gated sample has no
    # real one after it: its estimate would come as a prediction at the deadline, which this test's clock never
    # reaches). One estimate per period: the first (initialisation) and 29 more.
    assert rig.node.initialised == 1 and c["resyncs"] == 0
    assert c["dropped_stamp_off_grid"] == 240 and c["gated_s"] == 30 and c["withheld_estimates"] == 30
    ros.spin_for(0.2)
    assert len(rig.est) - n_est == 30 and rig.node.runtime.t_ns == T0_NS + 30 * DT_NS
    assert abs(rig.node.estimator.y[0] - 12.0) < 2e-3   # the off-grid values were not fused


def test_estimator_on_crane_sim_in_sim_time(ros, gc3_paper1):  # noqa: F811
    """crane_sim is the clock source; the helper answers each /joint_states with the feedforward command, as the
    feedback controller would; the estimate follows the true swing."""
    est = ros.add(SwingEstimatorNode, use_sim_time=True)
    sim = ros.add(CraneSimNode, **{"sim_time.publish_clock": True})
    truth = ros.recorder(JointState, "/crane_sim/true_state", RELIABLE)
    estimate = ros.recorder(JointState, "/crane/state_estimate", RELIABLE)
    t_start, cmd = sim.t_ns, []

    def answer(msg):
        k = (stamp_ns(msg.header.stamp) - t_start) // DT_NS
        cmd[0].publish(command_msg(gc3_paper1.zoh_input(k * DT)))
    answers = ros.helper.create_subscription(JointState, "/joint_states", answer, RELIABLE)
    # everything connected before the command publisher exists: crane_sim starts its lockstep only then
    inputs = [sub for sub in est.subscriptions if sub.topic_name != "/velocity_controller/commands"]
    for ep in (truth.subscription, estimate.subscription, answers, *inputs):
        assert ros.wait_matched(ep), ep.topic_name
    cmd.append(ros.publisher(Float64MultiArray, "/velocity_controller/commands", publisher_qos("commands")))
    n = 1100
    assert ros.wait_for(lambda: len(estimate) > n, 30.0), (len(estimate), sim.k)
    phi_true = {stamp_ns(m.header.stamp): estimate_from_msg(m).y[2] for m in truth.msgs}
    err = [estimate_from_msg(m).y[2] - phi_true[stamp_ns(m.header.stamp)] for m in estimate.msgs[:n]]
    rms = math.degrees(math.sqrt(np.mean(np.square(err))))
    print(f"\nestimator on crane_sim (sim time): phi RMS error {rms:.3f} deg over {n} steps")
    # the offline loop's estimator on this run (lab noise): 0.03-0.05 deg; bound 0.1 deg
    assert rms < 0.1, rms
    c = est.diag.counters
    assert c["dropped"] == 0 and c["updates_without_force"] == 0 and c["bridged_predicts"] == 0
    assert sim.diag.counters["missed_steps"] == 0


def test_shipped_config_section_equals_the_defaults():
    """config/crane_sc.yaml (/** and the node's section) loads and states exactly the SPECS defaults."""
    assert shipped_config_diff(SwingEstimatorNode, SPECS) == {}


def test_a_configured_swing_sensor_that_does_not_read_is_reported(ros):  # noqa: F811
    """swing_sensor set, /joint_states without joint swing: the samples are fused without it and counted, and
    /diagnostics warns (the disturbance estimate is blind meanwhile); a sample with it is fused."""
    rig = Rig(ros, swing_sensor=True, **{"disturbance.lean_std": 0.02})
    plant = CranePlant(PlantConfig.for_crane(P, L, DT, swing_sensor=True))
    m = plant.reset((10.0, 5.0, 0.0))
    t = T0_NS
    for k in range(5):
        rig.force(t, m.rope_force)
        rig.measure(t, m)                                    # no swing joint
        m, t = plant.step((0.0, 0.0)), t + DT_NS
    assert rig.node.diag.counters["swing_missing"] == 5
    assert rig.ros.wait_for(lambda: any("no valid swing joint" in s.message for s in rig.statuses()), 5.0)
    rig.force(t, m.rope_force)
    rig.measure(t, msg=joint_state_msg(t, MEASURED_JOINTS + ("swing",), (m.s, m.l, m.swing), (m.ds, m.dl, 0.0)))
    assert rig.node.diag.counters["swing_readings"] == 1


@pytest.mark.parametrize("offset_ms, says", [(0.0, None), (30.0, "ahead of this host's clock"),
                                             (-40.0, "ms or more after its stamp")])
def test_a_clock_offset_between_the_hosts_shows_on_diagnostics(ros, offset_ms, says):  # noqa: F811
    """Real time, the driver's stamps off this host's clock by ``offset_ms`` (a driver on another computer whose
    clock is off): the samples are still fused (30 ms is inside future_tolerance), and /diagnostics says which way
    the clocks disagree before anything is dropped; the ages at arrival are there to read."""
    node = ros.add(SwingEstimatorNode, **{"diagnostics.period": 0.25})
    js = ros.publisher(JointState, "/joint_states", publisher_qos("joint_states"))
    force = ros.publisher(WrenchStamped, "/rope_force", publisher_qos("rope_force"))
    diag = ros.recorder(DiagnosticArray, "/diagnostics", subscription_qos("diagnostics"))
    for ep in (js, force, diag.subscription):
        assert ros.wait_matched(ep)
    start = time.time_ns()
    for k in range(80):   # 0.8 s at the driver's pace
        due = start + k * DT_NS
        assert ros.wait_for(lambda: time.time_ns() >= due, 2.0)
        t = due + int(offset_ms * 1e6)
        force.publish(wrench_msg(t, P.load_mass * P.g))
        js.publish(joint_state_msg(t, MEASURED_JOINTS, (15.0, 4.0), (0.0, 0.0)))
    ros.spin_for(0.3)
    messages = [s.message for s in diag_statuses(diag, "swing_estimator")]
    ages = [dict((kv.key, kv.value) for kv in s.values).get("joint_states age at arrival [ms] min/mean/max/p99")
            for s in diag_statuses(diag, "swing_estimator")]
    print(f"\nclock offset {offset_ms:g} ms: ages {[a for a in ages if a][:2]}; statuses {messages[-2:]}")
    assert node.runtime.counts["dropped"] == 0 and node.ready, node.runtime.counts
    if says is None:
        assert not any("clock" in m or "after its stamp" in m for m in messages), messages
    else:
        assert any(says in m for m in messages), messages
    lo, mean = (float(x) for x in next(a for a in ages if a).split("/")[:2])
    assert abs(mean + offset_ms) < 15.0, (mean, offset_ms)   # the age is the offset (loopback latency: < 1 ms)


def test_drives_that_do_not_follow_the_commands_show_as_an_error_on_diagnostics(ros):  # noqa: F811
    """A driver that does not receive the commands (the controller's publisher unmatched, a wrong topic): the
    drives stand while the commands ramp to 0.5 m/s; /diagnostics says so (ERROR) and the published swing std is
    that of an unverified swing (the controller does not move the crane on it)."""
    node = ros.add(SwingEstimatorNode, **{"diagnostics.period": 0.25})
    js = ros.publisher(JointState, "/joint_states", publisher_qos("joint_states"))
    force = ros.publisher(WrenchStamped, "/rope_force", publisher_qos("rope_force"))
    cmd = ros.publisher(Float64MultiArray, "/velocity_controller/commands", publisher_qos("commands"))
    diag = ros.recorder(DiagnosticArray, "/diagnostics", subscription_qos("diagnostics"))
    est = ros.recorder(JointState, "/crane/state_estimate", RELIABLE)
    for ep in (js, force, cmd, diag.subscription, est.subscription):
        assert ros.wait_matched(ep)
    start = time.time_ns()
    for k in range(100):   # 1 s at the driver's pace, the drives standing
        due = start + k * DT_NS
        assert ros.wait_for(lambda: time.time_ns() >= due, 2.0)
        cmd.publish(command_msg((min(0.01 * k, 0.5), 0.0)))
        force.publish(wrench_msg(due, P.load_mass * P.g))
        js.publish(joint_state_msg(due, MEASURED_JOINTS, (15.0, 4.0), (0.0, 0.0)))
    ros.spin_for(0.3)
    statuses = [(s.level, s.message) for s in diag_statuses(diag, "swing_estimator")]
    print(f"\ndrives standing under commands: {statuses[-1]}")
    assert any(lvl == DiagnosticStatus.ERROR and "do not follow the commands" in m for lvl, m in statuses), statuses
    assert node.runtime.counts["drives_not_following"] >= 1
    assert estimate_from_msg(est.msgs[-1]).std[2] >= 1.0
