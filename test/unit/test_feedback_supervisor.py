"""FeedbackSupervisor (crane_sc.nodes.feedback_supervisor) without ROS: the watchdog and the stop ramp after a gap,
whichever input arrives first (a restarted driver or sim-time clock source: the clock jumps forward)."""
import dataclasses
import math

import pytest

from crane_sc.core.control import FeedbackLaw
from crane_sc.core.params import CraneParams, Limits
from crane_sc.core.feedforward import FeedforwardSample
from crane_sc.core.records import Estimate
from crane_sc.nodes.feedback_supervisor import STOPPED, STOPPING, TRACKING, FeedbackSupervisor, Supervision

DT_NS, TIMEOUT_NS = 10_000_000, 30_000_000
T0 = 1_000_000_000
U0 = (0.8, -0.4)   # m/s, the command while tracking


def ff(t_ns, s):
    return FeedforwardSample(t_ns, U0, (s, 5.0, 0.0), (U0[0], U0[1], 0.0), (0.0, 0.0, 0.0), 123.0)


def tracking_at_speed(n=40, swing_aware=False):
    """A supervisor tracking a reference that moves at U0, the estimate on it; returns (sup, t of the last).
    The driver's watchdog is 30 ms here; ``swing_aware`` off: these tests are about the ramp."""
    law = FeedbackLaw("lqr", CraneParams(), Limits(), DT_NS * 1e-9, schedule=True)
    law.reset(U0)
    sup = FeedbackSupervisor(law, DT_NS, 1000, TIMEOUT_NS, 50_000_000, autostart=True, driver_timeout_ns=30_000_000,
                             supervision=Supervision(swing_aware_stop=swing_aware))
    for k in range(n):
        t = T0 + k * DT_NS
        s = 10.0 + U0[0] * k * DT_NS * 1e-9
        sup.on_feedforward(t, ff(t, s))
        cmd = sup.on_estimate(t, Estimate(t, (s, 5.0, 0.0), (U0[0], U0[1], 0.0)))
        sup.tick(t + DT_NS // 2)
    assert sup.state == TRACKING and cmd.kind == "track" and cmd.u == pytest.approx(U0, abs=0.05)
    return sup, t


@pytest.mark.parametrize("first", ["estimate", "feedforward", "tick"])
def test_after_a_clock_jump_the_watchdog_trips_and_the_ramp_starts_from_zero(first):
    sup, t = tracking_at_speed()
    t2 = t + 1_000_000_000   # 1 s later: the restarted crane stands at s = 12 m
    calls = {"estimate": lambda: sup.on_estimate(t2, Estimate(t2, (12.0, 5.0, 0.0), (0.0, 0.0, 0.0))),
             "feedforward": lambda: sup.on_feedforward(t2, ff(t2, 30.0)),
             "tick": lambda: sup.tick(t2)}
    cmds = [calls[first]()] + [calls[k]() for k in calls if k != first]
    assert sup.state != TRACKING and "watchdog" in sup.reason and sup.faulted
    assert sup.counts["ramp_restarts"] == 1
    # every command from now on is zero: nothing sets the stopped drives moving again
    for k in range(1, 20):
        tk = t2 + k * DT_NS
        cmds += [sup.on_feedforward(tk, ff(tk, 30.0)), sup.on_estimate(tk, Estimate(tk, (12.0, 5.0, 0.0), (0.0,) * 3)),
                 sup.tick(tk + DT_NS // 2)]
    emitted = [c.u for c in cmds if c is not None]
    assert emitted and all(u == (0.0, 0.0) for u in emitted), emitted[:3]


def test_a_gap_shorter_than_the_driver_watchdog_keeps_the_ramp_within_the_rate_limit():
    sup, t = tracking_at_speed()
    sup.stop()
    t2 = t + 20_000_000     # 20 ms without a command: less than the driver's 30 ms, the drives still hold U0
    sup.on_feedforward(t2, ff(t2, 10.33))
    cmd = sup.on_estimate(t2, Estimate(t2, (10.33, 5.0, 0.0), (U0[0], U0[1], 0.0)))
    assert sup.counts["ramp_restarts"] == 0
    assert cmd.kind in ("ramp", "damp") and abs(cmd.u[0] - U0[0]) <= 3.0 * DT_NS * 1e-9 + 1e-12


def test_after_a_stall_the_ramp_continues_where_the_drives_are():
    # 100 ms without a command: the driver's watchdog zeroed the drives after 30 ms and they have slowed at the
    # acceleration limit (3 m/s^2) for 70 ms since, to 0.8 - 0.21 m/s; the ramp goes on from there, one step on
    sup, t = tracking_at_speed()
    cmd = sup.tick(t + 100_000_000)
    assert sup.state != TRACKING and sup.counts["ramp_restarts"] == 1
    assert cmd.kind == "ramp" and cmd.u[0] == pytest.approx(U0[0] - 3.0 * 0.07 - 0.03, abs=1e-9)
    assert cmd.u[1] == pytest.approx(U0[1] + 3.0 * 0.07 + 0.03, abs=1e-9)


@pytest.mark.parametrize("drives", ["stopped by the driver", "following"])
def test_estimates_back_after_a_lost_link_never_speed_up_drives_the_driver_stopped(drives):
    """Issue 13: the link to the driver is lost for 100 ms (more than its 30 ms watchdog): no estimates, while this
    controller's ticks go on ramping blind. When the estimates come back with the drives at rest (the driver stopped
    them), the next command is an exact zero, not the ramp from 0.8 - 0.3 m/s that would set them moving again; if
    they followed the commands (only the estimates were lost), the ramp goes on within its rate limit."""
    sup, t = tracking_at_speed()
    s = 10.0 + U0[0] * 39 * DT_NS * 1e-9
    for k in range(1, 11):
        tk = t + k * DT_NS
        sup.on_feedforward(tk, ff(tk, s + U0[0] * k * DT_NS * 1e-9))
        sup.tick(tk + DT_NS // 2)
    assert sup.state == STOPPED and "watchdog: state estimate" in sup.reason
    prev, restarts = sup.law.limiter.previous, sup.counts["ramp_restarts"]
    assert abs(prev[0]) > 0.3, prev   # the blind ramp is still at speed
    t2 = t + 11 * DT_NS
    sup.on_feedforward(t2, ff(t2, s + 0.09))
    v = (0.0, 0.0, 0.0) if drives != "following" else (prev[0], prev[1], 0.0)
    cmd = sup.on_estimate(t2, Estimate(t2, (s + 0.05, 5.0, 0.0), v))
    if drives == "following":
        assert sup.counts["ramp_restarts"] == restarts and cmd.kind == "ramp"
        assert abs(cmd.u[0] - prev[0]) <= 3.0 * DT_NS * 1e-9 + 1e-12 and abs(cmd.u[0]) < abs(prev[0])
    else:
        assert sup.counts["ramp_restarts"] == restarts + 1 and cmd.u == (0.0, 0.0), cmd


# ------------------------------------------------------------------------------------ issue 10: the new policy
def test_a_late_estimate_is_bridged_by_a_coast_command_and_answered_once():
    """Case 1: one late or lost estimate must not stop a moving crane. The tick finding no command for dt + a
    grace coasts on the feedforward (plus the last feedback correction); only an input older than input_timeout
    trips the watchdog."""
    sup, t = tracking_at_speed()                 # (a tick 5 ms after each estimate: the last at t + 5 ms)
    t1 = t + DT_NS
    s1 = 10.0 + U0[0] * (t1 - T0) * 1e-9
    sup.on_feedforward(t1, ff(t1, s1))
    cmd = sup.tick(t1 + 6_000_000)               # the estimate of t1 is 6 ms late: coast
    assert cmd is not None and cmd.kind == "coast" and cmd.u == pytest.approx(U0, abs=0.05)
    # the late estimate still gets its command (real time: the driver takes the newer one; in sim time, where the
    # lockstep steps on the first, it gets none: answered_by_watchdog)
    assert sup.on_estimate(t1 + 7_000_000, Estimate(t1, (s1, 5.0, 0.0), (U0[0], U0[1], 0.0))).kind == "track"
    assert sup.counts["answered_by_watchdog"] == 0 and sup.state == TRACKING
    t2 = t1 + DT_NS
    s2 = s1 + U0[0] * DT_NS * 1e-9
    sup.on_feedforward(t2, ff(t2, s2))
    cmd = sup.on_estimate(t2, Estimate(t2, (s2, 5.0, 0.0), (U0[0], U0[1], 0.0)))
    assert cmd.kind == "track" and sup.counts["watchdog_trips"] == 0
    # estimates stop for good: the tick coasts each period, and input_timeout (30 ms here) after the last one
    # the watchdog trips
    kinds = []
    for k in range(1, 6):
        tk = t2 + k * DT_NS
        sup.on_feedforward(tk, ff(tk, s2 + U0[0] * k * DT_NS * 1e-9))
        c = sup.tick(tk + 6_000_000)
        kinds.append((c.kind if c else None, sup.state))
    # the tick 16 ms after the last estimate still saw its command in its interval, the one at 26 ms coasts, the one
    # at 36 ms finds the estimate older than 30 ms
    assert kinds[:3] == [(None, TRACKING), ("coast", TRACKING), ("ramp", STOPPED)], kinds
    assert "watchdog: state estimate" in sup.reason and sup.counts["coast_commands"] == 2


def test_stop_from_speed_follows_a_swing_aware_stop_plan_and_ends_on_an_exact_zero():
    """Case 7: ~/stop while moving plans a stop of the load and follows it; the crane ends at rest, the command
    on an exact zero."""
    sup, t = tracking_at_speed(swing_aware=True)
    sup.stop()
    assert sup.state == STOPPING and "swing-aware stop to" in sup.reason and sup.counts["planned_stops"] == 1
    ps = sup.planned
    cmds, k = [], 1
    while sup.state == STOPPING and k < 2000:
        tk = t + k * DT_NS
        d = ps.desired(tk) if not ps.done(tk) else None
        y, v = (d.y, d.v) if d is not None else (cmds and (sup.last_estimate[1], (0.0, 0.0, 0.0)))
        cmds.append(sup.on_estimate(tk, Estimate(tk, y, v)))   # the estimate on the stop plan (a perfect crane)
        k += 1
    assert sup.state == STOPPED and "stopped swing-aware at" in sup.reason and not sup.faulted
    for j in range(5):
        tk = t + (k + j) * DT_NS
        cmds.append(sup.on_estimate(tk, Estimate(tk, sup.last_estimate[1], (0.0, 0.0, 0.0))))
    u = [c.u for c in cmds if c is not None]
    du = [max(abs(a[0] - b[0]), abs(a[1] - b[1])) for a, b in zip(u, u[1:])]
    assert max(du) <= 3.0 * DT_NS * 1e-9 + 1e-9                       # within the rate limit
    assert u[-1] == (0.0, 0.0) and all(c.kind in ("stop", "ramp", "damp") for c in cmds if c)
    assert abs(k * DT_NS * 1e-9 - ps.duration_s) < 0.05


def test_supervision_stops_on_tracking_error_foreign_limits_and_an_unknown_swing():
    """Case 8 (and 3): tracking error, a feedforward beyond this controller's limits, another command publisher
    and a swing estimate that became unknown stop the crane with the reason; enable is refused while they last."""
    def one(make):
        sup, t = tracking_at_speed(swing_aware=True)
        t1 = t + DT_NS
        s1 = 10.0 + U0[0] * (t1 - T0) * 1e-9
        return sup, make(sup, t1, s1)
    sup, cmd = one(lambda sup, t1, s1: (sup.on_feedforward(t1, ff(t1, s1)),
                                        sup.on_estimate(t1, Estimate(t1, (s1 + 0.3, 5.0, 0.0),
                                                                     (U0[0], U0[1], 0.0))))[1])
    assert sup.state == STOPPED and "0.300 m off the desired" in sup.reason and cmd.kind == "ramp"
    assert sup.counts["tracking_error_stops"] == 1 and sup.faulted

    def fast(sup, t1, s1):
        msg = dataclasses.replace(ff(t1, s1), u=(3.5, U0[1]))   # more than this controller's limits.ds_max = 3 m/s
        sup.on_feedforward(t1, msg)
        return sup.on_estimate(t1, Estimate(t1, (s1, 5.0, 0.0), (U0[0], U0[1], 0.0)))
    sup, cmd = one(fast)
    assert sup.state == STOPPING and "beyond this controller's limits.ds_max" in sup.reason
    sup, cmd = one(lambda sup, t1, s1: (sup.set_foreign(["/rogue"]), sup.tick(t1))[1])
    assert sup.state == STOPPED and "/rogue" in sup.reason and sup.counts["foreign_stops"] == 1
    ok, why = sup.enable(t + 3 * DT_NS if (t := sup.last_estimate[0]) else 0)
    assert not ok
    sup, cmd = one(lambda sup, t1, s1: (sup.on_feedforward(t1, ff(t1, s1)),
                                        sup.on_estimate(t1, Estimate(t1, (s1, 5.0, 0.0), (U0[0], U0[1], 0.0),
                                                        std=(1e-4, 1e-4, 1.0))))[1])
    assert sup.state == STOPPING and "swing estimate is unverified" in sup.reason
    # limits that conflict across nodes (a node restarted with others): a swing-aware stop while moving, no start
    sup, cmd = one(lambda sup, t1, s1: (sup.set_limits_conflict("limits inconsistent: x"), sup.tick(t1))[1])
    assert sup.state == STOPPING and "limits inconsistent: x" in sup.reason and sup.faulted
    assert sup.counts["limits_conflict_stops"] == 1
    sup.set_limits_conflict("limits inconsistent: x")   # the same conflict again: one stop
    assert sup.counts["limits_conflict_stops"] == 1 and not sup.enable(sup.last_estimate[0] + DT_NS)[0]


def test_saturated_commands_for_longer_than_max_saturation_stop_the_crane():
    law = FeedbackLaw("sc", CraneParams(), Limits(), DT_NS * 1e-9, schedule=True)
    sup = FeedbackSupervisor(law, DT_NS, 1000, TIMEOUT_NS, 50_000_000, autostart=True,
                             supervision=Supervision(swing_aware_stop=False))
    kinds = []
    for k in range(80):     # u_d jumps to 2.5 m/s: the rate limit (0.03 m/s per period) saturates for 0.83 s
        t = T0 + k * DT_NS
        msg = FeedforwardSample(t, (0.0, 0.0) if k < 2 else (2.5, 0.0), (10.0, 5.0, 0.0), (0.0, 0.0, 0.0),
                                (0.0,) * 3, 126.0)
        sup.on_feedforward(t, msg)
        kinds.append(sup.on_estimate(t, Estimate(t, (10.0, 5.0, 0.0), (0.0, 0.0, 0.0))).kind)
    assert sup.state == STOPPED and "saturated for 0.50 s" in sup.reason and sup.counts["saturation_stops"] == 1
    assert kinds.index("ramp") == 52       # saturated from k = 2 on: 0.5 s later


def test_damp_request_probes_an_unknown_swing_then_damps_and_reports_rest():
    """Case 6: after a stop the recovery waited forever for a swinging load. ~/damp probes while the swing is
    unknown (a small smooth trolley motion), damps with the law once it is known, and reports the load at rest."""
    law = FeedbackLaw("lqr", CraneParams(), Limits(), DT_NS * 1e-9, schedule=True)
    sup = FeedbackSupervisor(law, DT_NS, 1000, TIMEOUT_NS, 50_000_000)
    unknown, known = (1e-4, 1e-4, 0.05), (1e-4, 1e-4, 0.002)
    t = T0
    sup.on_feedforward(t, ff(t, 10.0))
    sup.on_estimate(t, Estimate(t, (10.0, 5.0, 0.0), (0.0, 0.0, 0.0), unknown))
    ok, msg = sup.damp(t)
    assert ok and "a probe comes first" in msg
    kinds, u_s, s = [], [], 10.0
    for k in range(1, 700):
        t = T0 + k * DT_NS
        sup.on_feedforward(t, ff(t, 10.0))
        std = unknown if k < 150 else known            # the estimator resolves the swing after 1.5 s
        cmd = sup.on_estimate(t, Estimate(t, (s, 5.0, 0.0), (0.0, 0.0, 0.0), std))
        s += cmd.u[0] * DT_NS * 1e-9                    # (a drive without lag, enough to follow the probe)
        kinds.append(cmd.kind)
        u_s.append(cmd.u[0])
    n_probe = kinds.count("probe")
    # the probe: a swing-free move of the load by 10 cm (2 s) and back (2 s), open loop, then the damped hold
    assert kinds[:n_probe] == ["probe"] * n_probe and 390 <= n_probe <= 410, n_probe
    assert 0.2 < max(u_s) < 0.5 and -0.5 < min(u_s) < -0.2 and abs(s - 10.0) < 0.01, (max(u_s), min(u_s), s)
    assert kinds[n_probe:] == ["damp"] * len(kinds[n_probe:])
    assert "damped: the load is at rest" in sup.reason and sup.counts["damped_to_rest"] == 1


def test_damp_request_reports_rest_for_a_swing_left_between_the_hold_and_the_rest_threshold():
    """Seen in CI (issue 10, case 6): ~/damp took 40 s instead of 10 s at random. The damped hold held an exact zero
    once the swing's peak speed fell below damp.rest_speed and resumed damping only above twice that, while the
    request reports rest only below it: a swing whose estimate settled between the two (estimator noise, 0.1-0.2
    deg at 5 m) was neither damped nor reported at rest until noise happened to hold it below for 1 s."""
    law = FeedbackLaw("lqr", CraneParams(), Limits(), DT_NS * 1e-9, schedule=True)
    sup = FeedbackSupervisor(law, DT_NS, 1000, TIMEOUT_NS, 50_000_000)
    known, l, g = (1e-4, 1e-4, 0.002), 5.0, 9.81
    omega = (g / l) ** 0.5
    t = T0
    sup.on_feedforward(t, ff(t, 10.0))
    sup.on_estimate(t, Estimate(t, (10.0, l, 0.0), (0.0, 0.0, 0.0), known))
    ok, msg = sup.damp(t)
    assert ok, msg
    cmds = []
    for k in range(1, 3000):                            # 30 s
        t = T0 + k * DT_NS
        # a free swing of peak load speed 8 mm/s for 0.5 s (the hold's zero), then, the estimate corrected, 15 mm/s
        peak = 0.008 if k < 50 else 0.015
        phi0 = peak / (l * omega)
        phase = omega * k * DT_NS * 1e-9
        y, v = (10.0, l, phi0 * math.cos(phase)), (0.0, 0.0, -phi0 * omega * math.sin(phase))
        sup.on_feedforward(t, ff(t, 10.0))
        cmds.append(sup.on_estimate(t, Estimate(t, y, v, known)))
        if "damped: the load is at rest" in sup.reason:
            break
    moved = [c for c in cmds if c.u != (0.0, 0.0)]
    # the request must end: reported at rest, or (the swing above the rest speed) the swing damped again
    assert "damped: the load is at rest" in sup.reason or moved, (sup.reason, len(cmds))
