"""crane_sim node, in process: sim-time lockstep equals the core CranePlant, driver watchdog in both time bases,
invalid commands ignored, gusts from the service, real-time-factor pacing, configuration refusals.

The test helper plays the feedback controller: it waits for /joint_states at t_k and answers with a command.
Readers are reliable here so that no sample can be lost (the node's publishers are reliable, QOS_SENSOR_PUB).
"""
import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.exceptions import InvalidParameterValueException
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from crane_sc.core.params import CraneParams
from crane_sc.core.solvers import make_solver
from crane_sc.core.trajectory import paper_trajectory
from crane_sc.interfaces import MEASURED_JOINTS, QOS_CLOCK, QOS_SENSOR_PUB
from crane_sc.nodes.conversions import estimate_from_msg, joint_state_from_msg, stamp_ns
from crane_sc.nodes.parameters import ConfigurationError
from crane_sc.nodes.qos import publisher_qos, qos_profile, subscription_qos
from crane_sim.node import SPECS, CraneSimNode, initial_state, plant_config_from_params
from crane_sim.plant import CranePlant, Gust
from ros_harness import last_status, shipped_config_diff, SimClock

DT_NS = 10_000_000
DT = DT_NS * 1e-9
START_NS = 1_000_000_000          # sim_time.start default, 1 s
RELIABLE = qos_profile(QOS_SENSOR_PUB)
SIM = {"sim_time.publish_clock": True, "diagnostics.period": 0.1}


class Rig:
    def __init__(self, ros, **params):
        self.ros = ros
        self.clock = ros.recorder(Clock, "/clock", qos_profile(QOS_CLOCK))
        self.node = ros.add(CraneSimNode, **params)
        self.truth = ros.recorder(JointState, "/crane_sim/true_state", RELIABLE)
        self.force = ros.recorder(WrenchStamped, "/rope_force", RELIABLE)
        self.js = ros.recorder(JointState, "/joint_states", RELIABLE)
        self.diag = ros.recorder(DiagnosticArray, "/diagnostics", subscription_qos("diagnostics"))
        self.cmd = ros.publisher(Float64MultiArray, "/velocity_controller/commands", publisher_qos("commands"))
        for ep in (self.truth.subscription, self.force.subscription, self.js.subscription, self.cmd):
            assert ros.wait_matched(ep), "discovery timed out"
        v = self.node.params.values
        self.core_gust = None
        self.core = CranePlant(plant_config_from_params(v, lambda t: 0.0 if self.core_gust is None
                                                        else self.core_gust(t)))
        self.core_meas = self.core.reset(*initial_state(v))

    def wait_js(self, t_ns, timeout=5.0):
        """Wait for /joint_states and /crane_sim/true_state at t_ns; returns (measurement, (y, v) truth)."""
        ok = self.ros.wait_for(lambda: self.js.last is not None and stamp_ns(self.js.last.header.stamp) == t_ns
                               and self.truth.last is not None
                               and stamp_ns(self.truth.last.header.stamp) == t_ns, timeout)
        assert ok, f"no measurement at t = {t_ns * 1e-9:.3f} s"
        _, pos, vel = joint_state_from_msg(self.js.last, MEASURED_JOINTS)
        truth = estimate_from_msg(self.truth.last)
        return np.r_[pos, vel], np.asarray(truth.y), np.asarray(truth.v)

    def answer(self, u):
        self.cmd.publish(Float64MultiArray(data=[float(c) for c in u]))

    def check_core(self, meas, y, v):
        """The node's state equals the core plant's exactly (same config, same commands, same noise seed)."""
        _, yc, vc = self.core.true_state
        m = self.core_meas
        assert np.array_equal(y, yc) and np.array_equal(v, vc), (y, yc, v, vc)
        assert np.array_equal(meas, [m.s, m.l, m.ds, m.dl])

    def status(self):
        return last_status(self.diag, "crane_sim")


@pytest.fixture(scope="module")
def gc3_paper1():
    return make_solver("gc3", CraneParams(), DT).solve(paper_trajectory("paper1"))


def test_lockstep_follows_core_plant_exactly(ros, gc3_paper1):  # noqa: F811
    rig = Rig(ros, **SIM, noise_seed=7, **{"sim_time.command_timeout": 5.0})
    n, held = 600, (0.0, 0.0)
    max_clock = 0
    for k in range(n):
        t_k = START_NS + k * DT_NS
        meas, y, v = rig.wait_js(t_k)
        assert ros.wait_for(lambda: rig.clock.last is not None and stamp_ns(rig.clock.last.clock) == t_k)
        max_clock = max(max_clock, *(stamp_ns(c.clock) for c in rig.clock.msgs[-3:]))
        assert max_clock == t_k, "the clock must not run ahead of the measurements the graph has not answered"
        assert stamp_ns(rig.force.last.header.stamp) == t_k
        assert rig.force.last.wrench.force.z == rig.core_meas.rope_force
        rig.check_core(meas, y, v)
        u = gc3_paper1.zoh_input(k * DT)
        if k == 100:
            rig.answer([math.nan, 0.0])     # ignored like JointGroupVelocityController: the drives hold
        elif k == 101:
            rig.answer([0.1])               # wrong size: ignored
        else:
            rig.answer(u)
            held = u
        rig.core_meas = rig.core.step(held)
    rig.wait_js(START_NS + n * DT_NS)
    c = rig.node.diag.counters
    assert c["steps"] == n and c["invalid_commands"] == 2 and c["invalid_commands_nonfinite"] == 1
    assert c["missed_steps"] == 0 and c["watchdog_stops"] == 0
    clocks = sorted({stamp_ns(m.clock) for m in rig.clock.msgs})
    assert clocks == [START_NS + k * DT_NS for k in range(n + 1)], "one /clock value per step, on the dt grid"
    dur = rig.node.monitor.duration
    print(f"\ncrane_sim step + publish: {1e3 * dur.summary(reset=False)['mean']:.3f} ms mean, "
          f"{1e3 * dur.max_ever:.3f} ms max over {dur.total} steps; answer time "
          f"{rig.node.answer_time.summary(reset=False)['mean']:.3f} ms mean")


def test_lockstep_answer_is_the_controllers_next_command_not_any_command(ros, gc3_paper1):  # noqa: F811
    """A second command publisher (a teleop, a test tool) and a late duplicate used to answer the lockstep: the
    plant stepped early with the held command and every later answer was taken one period late (12 mm on
    trajectory 1). Now the answer continues the answering writer's publication sequence and is published after
    the measurements; the plant equals the core plant stepped with each answer, before and after the strays."""
    rig = Rig(ros, **SIM, sensor_noise=False, **{"sim_time.command_timeout": 5.0})
    foreign = ros.publisher(Float64MultiArray, "/velocity_controller/commands", publisher_qos("commands"))
    assert ros.wait_for(lambda: rig.node.sub_cmd.get_publisher_count() == 2, 10.0)
    n = 300
    for k in range(n):
        meas, y, v = rig.wait_js(START_NS + k * DT_NS)
        rig.check_core(meas, y, v)
        u = gc3_paper1.zoh_input(k * DT)
        if k in (50, 51, 150):
            foreign.publish(Float64MultiArray(data=[0.5, -0.5]))   # before the controller answers
        rig.answer(u)
        rig.core_meas = rig.core.step(u)
    rig.wait_js(START_NS + n * DT_NS)
    c = rig.node.diag.counters
    assert c["steps"] == n and c["foreign_commands"] == 3 and c["missed_steps"] == 0, c
    assert c["commands_received"] == n + 3
    # the next command of the answering writer, but published before the measurements it would answer (a
    # second command of the previous period, delivered late): ignored, not an answer
    # (the rule is crane_sim.runtime.PlantRuntime.answers; the node passes DDS's sequence number and source
    # timestamp, None where the RMW has none)
    rt = rig.node.runtime
    sent = rt._publish_sys
    assert not rt.answers(rt._expect_seq, sent - 1) and c["stale_commands"] == 1 and not rt.answered
    seq = rt._expect_seq
    assert rt.answers(seq, sent + 1) and rt._expect_seq == seq + 1
    rt.on_command(0, (0.0, 0.0), True)
    assert rt.answered
    assert not rt.answers(rt._expect_seq + 2, sent + 2) and c["extra_commands"] == 1   # a gap is still ours
    # an RMW without sequence numbers and source timestamps (UINT64_MAX, 0 -> None): the first command answers
    rt.published(0, sent)
    assert rt.answers(None, None)
    rt.on_command(0, None, True)   # an invalid answer answers too
    assert rt.answered and not rt.answers(None, None) and c["extra_commands"] == 2


def test_lockstep_timeout_and_watchdog_stop_the_drives(ros):  # noqa: F811
    rig = Rig(ros, **SIM, sensor_noise=False, **{"sim_time.command_timeout": 0.02})
    u = (0.3, 0.1)
    k_last = 9                                  # last answered measurement
    for k in range(k_last + 61):
        meas, y, v = rig.wait_js(START_NS + k * DT_NS)
        rig.check_core(meas, y, v)
        if k <= k_last:
            rig.answer(u)
        # the held command is valid while its age at the start of the period is <= driver.command_timeout (10 dt)
        rig.core_meas = rig.core.step(u if k <= k_last + 10 else (0.0, 0.0))
    c = rig.node.diag.counters
    # the steps from t_10 .. t_68 timed out (the measurement at t_69 is the last one waited for)
    assert c["missed_steps"] == 59 and c["watchdog_stops"] == 1 and rig.node.stopped
    _, y, v = rig.core.true_state
    assert abs(v[0]) < 1e-4 and abs(v[1]) < 1e-4, "drives brought to rest by their rate limits"
    assert ros.wait_for(lambda: rig.status() is not None and rig.status().level == DiagnosticStatus.WARN
                        and "drives commanded to zero" in rig.status().message, 5.0)
    kv = {x.key: x.value for x in rig.status().values}
    assert kv["watchdog_stops"] == "1" and "step duration min/mean/max/p99 [ms]" in kv


def test_real_time_mode_on_external_clock_with_watchdog(ros):  # noqa: F811
    t0 = 100 * 1_000_000_000
    clock = SimClock(ros, t0)
    rig = Rig(ros, use_sim_time=True, sensor_noise=False, **{"diagnostics.period": 0.1})
    assert clock.wait_ready(rig.node)
    u, k_last, k_late = (0.5, 0.0), 29, 20
    for k in range(k_last + 41):
        if k == k_late + 1:
            continue                         # the tick at t_21 came one period late: no measurement at t_21
        meas, y, v = rig.wait_js(t0 + k * DT_NS)
        rig.check_core(meas, y, v)
        if k <= k_last:
            n = rig.node.diag.counters["commands_received"]
            rig.answer(u)
            assert ros.wait_for(lambda: rig.node.diag.counters["commands_received"] > n)
        rig.core_meas = rig.core.step(u if k <= k_last + 10 else (0.0, 0.0))
        if k == k_late:
            rig.core_meas = rig.core.step(u)  # caught up: two periods with the held command
        # the tick at t_k+1 steps the plant over [t_k, t_k+1); once, the timer fires a period late
        clock.set(clock.now_ns + (2 if k == k_late else 1) * DT_NS)
    rig.check_core(*rig.wait_js(t0 + (k_last + 41) * DT_NS))
    c = rig.node.diag.counters
    assert c["watchdog_stops"] == 1 and c["catch_up_steps"] == 1 and c["steps"] == k_last + 41
    assert abs(rig.core.true_state[2][0]) < 1e-3


def _swing_at_rest(rig, n, k_event, event):
    """n periods at rest (zero command), each checked against the core plant; ``event()`` after the measurement of
    period k_event. Returns the swing angle of each period."""
    phis = []
    for k in range(n):
        meas, y, v = rig.wait_js(START_NS + k * DT_NS)
        rig.check_core(meas, y, v)
        phis.append(y[2])
        if k == k_event:
            event()
        rig.answer((0.0, 0.0))
        rig.core_meas = rig.core.step((0.0, 0.0))
    return phis


def test_after_a_watchdog_stop_only_a_zero_command_rearms_the_drives(ros):  # noqa: F811
    """driver.rearm_on_zero: a command from before a lost link (delivered when it came back) must not move the crane
    the watchdog stopped; the controller's exact zero re-arms it. (The re-arm's log line after the watchdog's
    warning also raised inside the callback once: rclpy refuses two severities at one call site.)"""
    t0 = 100 * 1_000_000_000
    clock = SimClock(ros, t0)
    rig = Rig(ros, use_sim_time=True, sensor_noise=False, **{"driver.rearm_on_zero": True})
    assert clock.wait_ready(rig.node)
    sent = {k: (0.5, 0.0) for k in range(10)}           # then silence: the watchdog stops the drives
    sent.update({30: (0.5, 0.0), 35: (0.0, 0.0), 36: (0.2, 0.0)})   # a stale command, the zero, a new one
    held = (0.0, 0.0)
    for k in range(45):
        meas, y, v = rig.wait_js(t0 + k * DT_NS)
        rig.check_core(meas, y, v)
        if k in sent:
            n = rig.node.diag.counters["commands_received"]
            rig.answer(sent[k])
            assert ros.wait_for(lambda: rig.node.diag.counters["commands_received"] > n)
        if k <= 19:   # the held command is valid while its age is <= driver.command_timeout (10 dt)
            held = (0.5, 0.0)
        elif k < 36:
            held = (0.0, 0.0)   # stopped, and the stale command at t_30 is ignored; the zero re-arms
        else:
            held = (0.2, 0.0)
        rig.core_meas = rig.core.step(held)
        clock.set(clock.now_ns + DT_NS)
    rig.check_core(*rig.wait_js(t0 + 45 * DT_NS))
    c = rig.node.diag.counters
    assert c["watchdog_stops"] == 1 and c["unarmed_commands"] == 1 and not rig.node.stopped, c
    assert rig.core.true_state[2][0] > 0.1   # moving again on the new command


def test_gust_service_changes_the_swing(ros):  # noqa: F811
    rig = Rig(ros, **SIM, sensor_noise=False, **{"gust.duration": 0.5})
    cli = ros.helper.create_client(Trigger, "/crane_sim/apply_gust")
    assert ros.wait_for(cli.service_is_ready, 10.0)

    def call():
        return ros.call(cli, Trigger.Request(), 5.0)

    def gust():
        assert not call().success, "amplitude 0: refused"
        assert rig.node.set_parameters([Parameter("gust.amplitude", value=5.0)])[0].successful
        res = call()
        assert res.success and "5 N" in res.message
        rig.core_gust = Gust(rig.core.t, 0.5, 5.0)   # the same gust from the same plant time on

    phis = np.abs(_swing_at_rest(rig, 200, 20, gust))
    # 5 N on 12.9 kg for 0.5 s at l = 4 m: phi'' ~ F/(m l) ~ 0.1 rad/s^2 -> about 0.01 rad of swing
    assert np.all(phis[:21] == 0.0) and phis.max() > 5e-3, phis.max()
    assert rig.node.diag.counters["gusts"] == 1


def test_real_time_factor_caps_the_speed(ros):  # noqa: F811
    rig = Rig(ros, **SIM, sensor_noise=False, **{"sim_time.real_time_factor": 2.0})
    rig.wait_js(START_NS)
    w0 = time.monotonic()
    n = 40
    for k in range(n):
        rig.answer((0.0, 0.0))
        rig.wait_js(START_NS + (k + 1) * DT_NS)
    wall = time.monotonic() - w0
    # 40 steps of 10 ms at 2x real time take >= 0.2 s wall (timer granularity: allow 10 % early)
    assert 0.18 < wall < 2.0, wall


@pytest.mark.parametrize("params, match", [
    (dict(use_sim_time=True, **{"sim_time.publish_clock": True}), "clock source"),
    ({"initial.trolley_error": 6.0}, "outside limits"),      # s0 = 21 m beyond the 20 m rail
    ({"plant.tau_s": 0.0, "crane.tau_s": 0.0}, None),        # type-ranged: refused by rclpy (below 1e-4)
])
def test_configuration_is_refused_with_a_reason(ros, params, match):  # noqa: F811
    with pytest.raises((ConfigurationError, InvalidParameterValueException)) as exc:
        ros.add(CraneSimNode, **params)
    if match:
        assert isinstance(exc.value, ConfigurationError) and match in str(exc.value)
    else:
        assert isinstance(exc.value, InvalidParameterValueException) and "tau_s" in str(exc.value), exc.value


def test_plant_parameters_default_to_the_shared_ones(ros):  # noqa: F811
    node = ros.add(CraneSimNode, **{"plant.tau_s": 0.05, "crane.load_mass": 20.0, "rate_hz": 30.0,
                                    "sim_time.publish_clock": True})
    p = node.plant.config.params
    assert (p.tau_s, p.tau_l, p.load_mass) == (0.05, 0.02, 20.0)
    assert node.t_ns == 31 * 33_333_333, "sim_time.start 1 s rounded up onto the 30 Hz grid"


def test_shipped_config_section_equals_the_defaults():
    """config/crane_sc.yaml (/** and the node's section) loads and states exactly the SPECS defaults."""
    assert shipped_config_diff(CraneSimNode, SPECS) == {}


def test_wind_switched_on_at_run_time_pushes_the_load(ros):  # noqa: F811
    """Issue 11: crane_sim's wind.* parameters switch the wind on while it runs (from the next step); the load,
    still before, swings downwind, and the core plant with the same wind from the same time agrees."""
    from crane_sim.wind import WindSettings

    rig = Rig(ros, **SIM, sensor_noise=False)

    def wind():
        res = rig.node.set_parameters([Parameter("wind.mean", value=10.0), Parameter("wind.drag_area", value=0.2),
                                       Parameter("wind.enabled", value=True)])
        assert all(r.successful for r in res), res
        rig.core.set_wind(WindSettings(mean=10.0, drag_area=0.2))

    phis = _swing_at_rest(rig, 150, 20, wind)
    assert np.all(np.array(phis[:21]) == 0.0) and max(phis) > 0.01, max(phis)   # downwind: phi > 0 (+x)
    (res,) = rig.node.set_parameters([Parameter("wind.turbulence", value=-1.0)])
    assert not res.successful


def test_a_late_first_tick_does_not_shift_the_stamp_grid(ros):  # noqa: F811
    """Seen in the benchmark (issue 12): on a busy machine crane_sim's first timer tick came 3 ms late; it stamped
    that state with the late time, then moved its grid back to the timer's phase, so the second stamp came 6.9 ms
    after the first. The estimator, which had taken the first stamp's grid, dropped every later sample as off the
    grid and re-initialised with the swing unknown, and the controller stopped at the start. The first state is
    stamped on the timer's phase: every stamp is one dt after the one before, however late the first tick."""
    ros.add(CraneSimNode)
    js = ros.recorder(JointState, "/joint_states", RELIABLE)
    time.sleep(0.025)                   # the executor does not spin: the first tick comes 15-25 ms late
    assert ros.wait_for(lambda: len(js) >= 10, 5.0)
    stamps = [stamp_ns(m.header.stamp) for m in js.msgs[:10]]
    gaps = np.diff(stamps)
    print(f"\ncrane_sim first stamps: gaps {gaps * 1e-6} ms")
    assert np.all(gaps % DT_NS == 0) and np.all(gaps > 0), gaps
