"""trajectory_generator node, in process: rate, goals, re-plans, refusals (sim time driven tick by tick)."""
import math
import os
import threading
import time

import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from crane_sc.core.trajectory import paper_trajectory
from crane_sc.nodes.conversions import point_msg, reference_from_msg, stamp_ns
from crane_sc.nodes.qos import publisher_qos, subscription_qos
from crane_sc.nodes.trajectory_generator import TrajectoryGenerator
from ros_harness import SimClock, diag_statuses

DT = 10_000_000          # ns, 100 Hz
T0 = 100 * 1_000_000_000  # ns, sim start time (on the dt grid)


class Rig:
    def __init__(self, ros, **params):
        self.ros = ros
        self.gen = ros.add(TrajectoryGenerator, use_sim_time=True, **{"diagnostics.period": 0.1, **params})
        self.refs = ros.recorder(JointTrajectory, "/crane/reference", subscription_qos("reference"))
        self.status = ros.recorder(String, "/crane/plan_status", subscription_qos("plan_status"))
        self.diag = ros.recorder(DiagnosticArray, "/diagnostics", subscription_qos("diagnostics"))
        self.goal_pub = ros.publisher(PointStamped, "/crane/goal", publisher_qos("goal"))
        self.req_pub = ros.publisher(String, "/crane/trajectory_request", publisher_qos("trajectory_request"))
        self.clock = SimClock(ros, T0)
        for ep in (self.refs.subscription, self.status.subscription, self.goal_pub, self.req_pub):
            assert ros.wait_matched(ep), "discovery timed out"
        assert self.clock.wait_ready(self.gen)

    def tick(self, n=1):
        """Advance sim time by n dt, waiting for each reference message."""
        for _ in range(n):
            self.clock.set(self.clock.now_ns + DT)
            want = self.clock.now_ns
            assert self.ros.wait_for(lambda: self.refs.last is not None and stamp_ns(self.refs.last.header.stamp)
                                     == want), f"no reference for t = {want}"

    def run_until(self, pred, max_ticks):
        for _ in range(max_ticks):
            if pred():
                return True
            self.tick()
        return pred()

    def wait_status(self, event: str, timeout=10.0) -> str:
        """Spin (sim time frozen) until a plan status with ``event`` arrives; returns its text."""
        found = lambda: [m.data for m in self.status.msgs if m.data.startswith(event)]  # noqa: E731
        assert self.ros.wait_for(lambda: bool(found()), timeout), f"no '{event}' status: " \
            f"{[m.data for m in self.status.msgs]}"
        return found()[-1]

    def goal(self, x, z):
        self.goal_pub.publish(point_msg(0, x, z))

    def request(self, text):
        self.req_pub.publish(String(data=text))


@pytest.fixture
def rig(ros):  # noqa: F811
    return Rig(ros)


# (no crane in these tests: without a state estimate every plan ends "failed": the end of the reference is what is
# tested here; test_plan_outcome_is_judged_from_the_estimated_load tests the outcome)


def points(msg):
    return reference_from_msg(msg, DT).points


def assert_at_rest(msg, x, z):
    p = points(msg)
    assert np.allclose(p[:, 0, :], [x, z], atol=1e-12), p[:, 0, :]
    assert not np.any(p[:, 1:, :]), "rest reference must have zero velocity and acceleration"


def assert_smooth(msgs):
    """z, z', z'' of consecutive messages are consistent with a C4 trajectory: no jump anywhere.

    Trapezoid rule between t_k and t_k+1: its error is dt^3/12 max|z'''| (position) and dt^3/12 max|z''''|
    (velocity); the planned motions have |z'''| < 10 m/s^3, |z''''| < 100 m/s^4, so 1e-5 is a safe bound, while a
    re-plan from a wrong state would leave a jump of order v dt ~ 1e-3 m or a ~ 1e-1 m/s^2. The change of z''
    over one step is bounded by the local jerk (central differences of the messages' own points) times dt.
    """
    dt = DT * 1e-9
    p0 = np.array([points(m)[0] for m in msgs])        # (N, 3, 2): z, z', z'' at t_k
    jerk = np.array([(points(m)[2, 2] - points(m)[0, 2]) / (2 * dt) for m in msgs])
    stamps = np.array([stamp_ns(m.header.stamp) for m in msgs])
    assert np.all(np.diff(stamps) == DT), "stamps must be on the exact dt grid"
    pos_err = p0[1:, 0] - p0[:-1, 0] - 0.5 * dt * (p0[1:, 1] + p0[:-1, 1])
    vel_err = p0[1:, 1] - p0[:-1, 1] - 0.5 * dt * (p0[1:, 2] + p0[:-1, 2])
    assert np.max(np.abs(pos_err)) < 1e-5, np.max(np.abs(pos_err))
    assert np.max(np.abs(vel_err)) < 1e-5, np.max(np.abs(vel_err))
    dacc = np.abs(p0[1:, 2] - p0[:-1, 2])
    # jerk[k] is the central estimate at t_k+1: jerk[k-1..k+1] brackets the interval [t_k, t_k+1]
    aj = np.abs(np.vstack([jerk[:1], jerk, jerk[-1:]]))
    jmax = np.maximum(np.maximum(aj[:-3], aj[1:-2]), aj[2:-1])
    assert np.all(dacc <= 1.5 * jmax * dt + 1e-9), np.max(dacc - 1.5 * jmax * dt)
    # each message's point 1 is the next message's point 0 (same instant of the same plan)
    for a, b in zip(msgs[:-1], msgs[1:]):
        assert np.allclose(points(a)[1], points(b)[0], rtol=0, atol=1e-9)


def test_rate_in_sim_time_is_one_message_per_dt(rig):
    rig.tick()
    n0 = len(rig.refs)
    rig.tick(100)  # 1 s of sim time
    msgs = rig.refs.msgs[n0 - 1:]
    assert len(msgs) == 101   # exactly one per tick: the stamp grid is exact under sim time
    assert_at_rest(msgs[-1], 15.0, 4.0)


def test_rate_in_wall_time(ros):  # noqa: F811
    ros.add(TrajectoryGenerator)
    refs = ros.recorder(JointTrajectory, "/crane/reference", subscription_qos("reference"))
    assert ros.wait_matched(refs.subscription)
    assert ros.wait_for(lambda: len(refs) > 0)
    n0 = len(refs)
    ros.spin_for(1.0)
    # 100 Hz over 1 s; the 2-core machine delays single ticks (p99 12-14 ms) but the timer keeps its schedule:
    # +-15 % covers skipped periods under load while still failing for a wrong rate (50 or 200 Hz).
    assert 85 <= len(refs) - n0 <= 115, len(refs) - n0
    stamps = np.array([stamp_ns(m.header.stamp) for m in refs.msgs])
    assert np.all(np.diff(stamps) % DT == 0), "stamps stay on the dt grid even when a tick is late"


def test_goal_starts_at_old_position_and_ends_at_goal(rig):
    rig.tick(2)
    n0 = len(rig.refs)
    rig.goal(14.6, 4.3)
    text = rig.wait_status("accepted")
    assert "line from (15.000, 4.000) to (14.600, 4.300)" in text, text
    assert rig.run_until(lambda: any(m.data.startswith(("finished", "failed")) for m in rig.status.msgs), 2000)
    rig.tick(2)
    msgs = rig.refs.msgs[n0 - 1:]
    assert_at_rest(msgs[0], 15.0, 4.0)
    assert_at_rest(msgs[-1], 14.6, 4.3)
    assert max(np.max(np.abs(points(m)[0, 1])) for m in msgs) > 0.1   # it did move
    assert_smooth(msgs)


def test_replan_mid_motion_is_continuous(rig):
    rig.tick(2)
    n0 = len(rig.refs)
    rig.goal(11.0, 7.0)
    rig.wait_status("accepted")
    rig.tick(150)   # 1.5 s into the motion
    assert np.max(np.abs(points(rig.refs.last)[0, 1])) > 0.1, "should be moving when re-planning"
    rig.goal(13.5, 5.0)
    text = rig.wait_status("accepted 2")
    assert "re-plan while moving" in text, text
    assert rig.run_until(lambda: any(m.data.startswith(("finished 2", "failed 2")) for m in rig.status.msgs), 3000)
    rig.tick(2)
    msgs = rig.refs.msgs[n0 - 1:]
    assert_at_rest(msgs[-1], 13.5, 5.0)
    assert_smooth(msgs)
    assert not any(m.data.startswith(("finished 1", "failed 1")) for m in rig.status.msgs), "plan 1 was superseded"


def test_replan_that_misses_its_start_is_refused_and_the_plan_goes_on(ros):  # noqa: F811
    # lead_time 0 -> the minimum of 2 ticks (20 ms of sim time) ahead; the planner is held until sim time has
    # moved 5 ticks on, so the planned start has passed when it is done
    rig = Rig(ros, **{"planning.lead_time": 0.0})
    rig.tick(2)
    rig.goal(11.0, 7.0)
    rig.wait_status("accepted")
    rig.tick(150)
    release, finish = threading.Event(), rig.gen._finish_plan
    rig.gen._finish_plan = lambda *a: (release.wait(10.0), finish(*a))
    rig.goal(13.5, 5.0)
    assert rig.ros.wait_for(lambda: any(m.data.startswith("planning 2") for m in rig.status.msgs), 10.0)
    rig.tick(5)
    release.set()
    text = rig.wait_status("refused 2")
    assert "missed the planned start by" in text and "raise planning.lead_time" in text, text
    assert rig.run_until(lambda: any(m.data.startswith(("finished 1", "failed 1")) for m in rig.status.msgs), 3000)


def test_out_of_range_goals_are_refused_and_reference_stays_at_rest(rig):
    rig.tick()
    rig.goal(15.0, 20.0)   # rope range is [3, 12] m
    assert "outside the rope range" in rig.wait_status("refused 1")
    rig.goal(25.0, 4.0)    # rail range is [0, 20] m
    assert "outside the rail range" in rig.wait_status("refused 2")
    n0 = len(rig.refs)
    rig.tick(20)
    for m in rig.refs.msgs[n0:]:
        assert_at_rest(m, 15.0, 4.0)


def test_infeasible_goal_and_requests_are_refused_with_reasons(ros):  # noqa: F811
    # mean_speed mode, 5 m/s: a 5 m move in 1 s swings far beyond phi_max = 0.2 rad
    rig = Rig(ros, **{"planning.mode": "mean_speed", "planning.mean_speed": 5.0})
    rig.tick()
    rig.goal(11.0, 7.0)
    text = rig.wait_status("refused 1")
    assert "infeasible" in text and "phi" in text, text
    rig.request("semicircle 0.95 0.5")          # far too fast for the swing limit
    assert "infeasible" in rig.wait_status("refused 2")
    rig.request("semicircle abc 9")
    assert "R must be a number" in rig.wait_status("refused 3")
    rig.request("paper7")
    assert "unknown request" in rig.wait_status("refused 4")
    n0 = len(rig.refs)
    rig.tick(10)
    for m in rig.refs.msgs[n0:]:
        assert_at_rest(m, 15.0, 4.0)


def test_nan_goal_is_dropped_and_counted(rig):
    rig.tick()
    rig.goal(math.nan, 5.0)
    assert "invalid goal dropped" in rig.wait_status("refused 1")
    rig.tick(5)
    assert_at_rest(rig.refs.last, 15.0, 4.0)

    def counted():
        return any({v.key: v.value for v in st.values}.get("invalid_messages") == "1"
                   for st in diag_statuses(rig.diag, "trajectory_generator"))
    assert rig.ros.wait_for(counted, 5.0)


def test_paper1_request_reproduces_the_core_trajectory(rig):
    rig.tick()
    rig.request("paper1")   # starts at (15, 4) = the initial load position: no approach line
    text = rig.wait_status("accepted 1")
    t_start = round(float(text.split("starts at t = ")[1].split(" s")[0]) * 1e9)
    assert rig.run_until(lambda: any(m.data.startswith(("finished 1", "failed 1")) for m in rig.status.msgs), 1200)
    traj = paper_trajectory("paper1")
    by_stamp = {stamp_ns(m.header.stamp): m for m in rig.refs.msgs}
    for t in (1.0, 5.0, 9.0):
        p = points(by_stamp[t_start + round(t * 1e9)])[0]
        # same trajectory object evaluated at the same time (up to the ns -> s conversion): rounding only
        assert np.allclose(p, traj.sample(t)[:3], rtol=0, atol=1e-9)
    rig.request("paper1")   # now at (11, 7): an approach line to (15, 4) is planned first
    assert "after an approach line" in rig.wait_status("accepted 2")
    rig.tick(2)
    rig.request("paper2")   # refused while moving
    assert "a plan is running" in rig.wait_status("refused 3")


def test_goal_before_the_first_clock_is_refused(ros):  # noqa: F811
    # use_sim_time without /clock: time reads 0; a plan scheduled then would be in the past once time starts
    ros.add(TrajectoryGenerator, use_sim_time=True)
    status = ros.recorder(String, "/crane/plan_status", subscription_qos("plan_status"))
    goal_pub = ros.publisher(PointStamped, "/crane/goal", publisher_qos("goal"))
    assert ros.wait_matched(goal_pub) and ros.wait_matched(status.subscription)
    goal_pub.publish(point_msg(0, 14.0, 5.0))
    assert ros.wait_for(lambda: any("no time yet" in m.data for m in status.msgs), 5.0)


def test_resync_holds_where_the_crane_stopped_and_refuses_when_unsafe(rig):
    """~/resync: after a stop the reference holds at the estimated load position (not the old plan)."""
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    from crane_sc.nodes.conversions import estimate_msg

    est_pub = rig.ros.publisher(JointState, "/crane/state_estimate", publisher_qos("state_estimate"))
    assert rig.ros.wait_matched(est_pub)
    client = rig.ros.helper.create_client(Trigger, "/trajectory_generator/resync")
    assert client.wait_for_service(timeout_sec=5.0)

    def call():
        return rig.ros.call(client, Trigger.Request(), 5.0)

    assert not call().success                                  # no estimate yet
    rig.request("paper1")
    rig.wait_status("accepted")
    rig.tick(300)                                              # moving
    y, v = (14.2, 4.3, 0.01), (-0.3, 0.2, 0.0)
    est_pub.publish(estimate_msg(rig.clock.now_ns, y, v))
    assert rig.ros.wait_for(lambda: rig.gen.runtime.load_estimate() is not None, 5.0)
    r = call()
    assert not r.success and "moves" in r.message               # the load still moves
    y, v = (14.2, 4.3, 0.001), (0.0, 0.0, 0.0)
    est_pub.publish(estimate_msg(rig.clock.now_ns, y, v))
    assert rig.ros.wait_for(lambda: rig.gen.runtime.load_estimate()[2] == 0.0, 5.0)
    r = call()
    assert r.success, r.message
    rig.tick(2)
    x, z = 14.2 + 4.3 * math.sin(0.001), 4.3 * math.cos(0.001)    # Eq. 50
    assert_at_rest(rig.refs.last, x, z)
    assert rig.gen.diag.counters["resyncs"] == 1
    # an estimate without a rope (l <= 0) is dropped and counted; the resync keeps the last valid one
    invalid = rig.gen.diag.counters["invalid_messages"]
    for bad_l in (0.0, -1.0):
        est_pub.publish(estimate_msg(rig.clock.now_ns, (14.2, bad_l, 0.0), (0.0, 0.0, 0.0)))
    assert rig.ros.wait_for(lambda: rig.gen.diag.counters["invalid_messages"] == invalid + 2, 5.0)
    assert rig.gen.runtime.load_estimate()[1] == pytest.approx((x, z)) and call().success


# ---------------------------------------------------------------------------------- planning off the tick
def test_planning_runs_in_a_process_of_its_own_at_background_priority(rig):
    from crane_sc.nodes.planning_worker import NICE

    w = rig.gen.worker
    assert w.wait_ready(30.0)
    assert w.pid is not None and w.pid != os.getpid()
    assert os.sched_getscheduler(w.pid) == os.SCHED_OTHER
    assert os.getpriority(os.PRIO_PROCESS, w.pid) == min(19, os.getpriority(os.PRIO_PROCESS, 0) + NICE)
    # a crashed planner refuses the goal with the reason, and the next goal gets a new planner
    os.kill(w.pid, 9)
    assert rig.ros.wait_for(lambda: w._proc is None, 10.0)
    rig.tick()
    rig.goal(14.0, 4.5)
    text = rig.wait_status("accepted 1", 30.0)
    assert "line from (15.000, 4.000) to (14.000, 4.500)" in text and w.restarts == 1


def test_reference_stamps_stay_contiguous_while_goals_are_planned(ros):  # noqa: F811
    """Issue 10, case 1: planning in a thread of the generator starved its 100 Hz tick (stamps skipped: the
    feedforward restarted and the controller's watchdog stopped the crane at the start of a plan). Real time,
    four goals planned back to back (min-time searches while moving): every period has its reference."""
    gen = ros.add(TrajectoryGenerator)
    arrivals = []
    # a deep reliable queue: what is judged is the generator's stamps, not whether this test's reader kept up (on a
    # loaded CI machine its 10-deep queue once lost two samples while the test process stalled)
    ros.helper.create_subscription(JointTrajectory, "/crane/reference",
                                   lambda m: arrivals.append((time.monotonic(), stamp_ns(m.header.stamp))),
                                   QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    status = ros.recorder(String, "/crane/plan_status", subscription_qos("plan_status"))
    pub = ros.publisher(PointStamped, "/crane/goal", publisher_qos("goal"))
    assert ros.wait_matched(pub) and gen.worker.wait_ready(30.0)
    ros.spin_for(0.5)
    n0, missed0 = len(arrivals), gen.diag.counters["missed_ticks"]   # (waiting for the worker spins nothing)
    for goal in ((13.0, 5.0), (15.0, 4.0), (13.0, 5.0), (15.0, 4.0)):
        pub.publish(point_msg(0, *goal))
        ros.spin_for(1.5)
    seg = arrivals[n0:]
    gaps = np.diff([s for _, s in seg])
    wall = np.diff([a for a, _ in seg])
    planned = [m.data for m in status.msgs if m.data.startswith(("accepted", "refused"))]
    print(f"\n{len(seg)} references while planning {planned}: stamp gaps {sorted(set(gaps.tolist()))} ns, largest "
          f"arrival gap {1e3 * wall.max():.1f} ms; generator caught up {gen.diag.counters.get('caught_up_ticks')} "
          f"late ticks")
    assert len(planned) == 4 and any(p.startswith("accepted") for p in planned), planned
    assert np.all(gaps == DT), sorted(set(gaps.tolist()))
    assert gen.diag.counters["missed_ticks"] == missed0


def test_a_late_tick_publishes_the_periods_it_missed(rig):
    rig.tick()
    n0 = len(rig.refs)
    t0 = rig.clock.now_ns
    rig.clock.set(t0 + 5 * DT)   # the timer is four periods late (a busy machine)
    want = t0 + 5 * DT
    assert rig.ros.wait_for(lambda: stamp_ns(rig.refs.last.header.stamp) == want, 5.0)
    stamps = [stamp_ns(m.header.stamp) for m in rig.refs.msgs[n0:]]
    assert stamps == [t0 + j * DT for j in range(1, 6)], stamps
    assert rig.gen.diag.counters["caught_up_ticks"] == 4 and rig.gen.diag.counters["missed_ticks"] == 0
    rig.clock.set(want + 31 * DT)   # longer than max_catch_up (10): the rest is a gap, counted
    assert rig.ros.wait_for(lambda: stamp_ns(rig.refs.last.header.stamp) == want + 31 * DT, 5.0)
    assert rig.gen.diag.counters["caught_up_ticks"] == 14 and rig.gen.diag.counters["missed_ticks"] == 20


def test_plan_outcome_is_judged_from_the_estimated_load(rig):
    """Issue 10, case 13: a plan was reported "finished at rest at the goal" while the crane stood still or
    stopped short. The outcome is the estimated load position at the end: finished within goal_tolerance, else
    failed with where the load is."""
    from sensor_msgs.msg import JointState

    from crane_sc.nodes.conversions import estimate_msg

    est_pub = rig.ros.publisher(JointState, "/crane/state_estimate", publisher_qos("state_estimate"))
    assert rig.ros.wait_matched(est_pub)
    rig.tick()
    for goal, load, event in (((14.0, 4.5), (15.0, 4.0), "failed 1"), ((13.0, 5.0), (12.99, 5.0), "finished 2")):
        rig.goal(*goal)
        rig.wait_status("accepted")

        def ended():
            # the crane "stands" at ``load`` (an estimate each period)
            est_pub.publish(estimate_msg(rig.clock.now_ns, (load[0], load[1], 0.0), (0.0, 0.0, 0.0),
                                         (1e-4, 1e-4, 1e-3)))
            return any(m.data.startswith(event) for m in rig.status.msgs)
        assert rig.run_until(ended, 2000), [m.data for m in rig.status.msgs]
    texts = [m.data for m in rig.status.msgs]
    assert any(t.startswith("failed 1") and "the crane did not follow: load at (15.000, 4.000) m, 1118 mm" in t
               for t in texts), texts
    assert any(t.startswith("finished 2") and "10 mm from the goal" in t for t in texts), texts
    assert rig.gen.diag.counters["failed"] == 1 and rig.gen.diag.counters["finished"] == 1


def test_goals_the_travel_guard_cannot_reach_are_refused(rig):
    """Issue 10, case 13: goal (20, 4) was accepted and reported finished while the trolley stopped 5 cm short
    (the controller's travel guard keeps 5 cm from the rail end)."""
    rig.tick()
    rig.goal(20.0, 4.0)
    assert "within 0.05 m of a rail end" in rig.wait_status("refused 1")
    rig.goal(19.95, 11.95)
    assert "accepted 2" in rig.wait_status("accepted 2")


def test_a_plan_waits_for_the_controller_to_track_and_is_refused_if_it_does_not(ros):  # noqa: F811
    """Issue 14: a plan sent before ~/enable was accepted, streamed and reported while the crane stood still. With
    the controller's latched state on /crane/controller_state: a request waits while it is stopped, is refused
    after planning.hold_time (sim time) with the controller's reason, and one that waits while the controller
    comes to track is planned then; a stop while the plan runs fails it at once."""
    rig = Rig(ros, **{"planning.hold_time": 0.5})
    state = ros.publisher(String, "/crane/controller_state", publisher_qos("controller_state"))
    assert ros.wait_matched(state)
    state.publish(String(data="stopped: disabled (waiting for ~/enable)"))
    rig.tick()
    assert ros.wait_for(lambda: rig.gen.runtime.controller is not None)
    rig.request("paper1")
    assert "the controller does not track" in rig.wait_status("waiting 1")
    rig.run_until(lambda: any(m.data.startswith("refused 1") for m in rig.status.msgs), 60)
    refused = rig.wait_status("refused 1")
    assert "did not track within 0.5 s" in refused and "waiting for ~/enable" in refused, refused
    rig.request("paper1")
    rig.wait_status("waiting 2")
    state.publish(String(data="tracking: ~/enable"))
    assert ros.wait_for(lambda: rig.gen.runtime.controller[0] == "tracking")
    rig.run_until(lambda: any(m.data.startswith("accepted 2") for m in rig.status.msgs), 30)
    rig.wait_status("accepted 2")
    rig.tick(50)
    state.publish(String(data="stopping: ~/stop; swing-aware stop"))
    assert "the controller stopped while the plan ran (stopping: ~/stop" in rig.wait_status("failed 2")
