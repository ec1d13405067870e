"""FeedbackSupervisor (crane_sc.nodes.feedback_supervisor) without ROS: the watchdog and the stop ramp after a gap,
whichever input arrives first (a restarted driver or sim-time clock source: the clock jumps forward)."""
import pytest

from crane_sc.core.control import FeedbackLaw
from crane_sc.core.params import CraneParams, Limits
from crane_sc.nodes.conversions import FeedforwardMessage
from crane_sc.nodes.feedback_supervisor import TRACKING, FeedbackSupervisor

DT_NS, TIMEOUT_NS = 10_000_000, 30_000_000
T0 = 1_000_000_000
U0 = (0.8, -0.4)   # m/s, the command while tracking


def ff(t_ns, s):
    return FeedforwardMessage(t_ns, (s, 5.0, 0.0), (U0[0], U0[1], 0.0), (0.0, 0.0, 0.0), U0, 123.0)


def tracking_at_speed(n=40):
    """A supervisor tracking a reference that moves at U0, the estimate on it; returns (sup, t of the last)."""
    law = FeedbackLaw("lqr", CraneParams(), Limits(), DT_NS * 1e-9, schedule=True)
    law.reset(U0)
    sup = FeedbackSupervisor(law, DT_NS, 1000, TIMEOUT_NS, 50_000_000, autostart=True)
    for k in range(n):
        t = T0 + k * DT_NS
        s = 10.0 + U0[0] * k * DT_NS * 1e-9
        sup.on_feedforward(t, ff(t, s))
        cmd = sup.on_estimate(t, t, (s, 5.0, 0.0), (U0[0], U0[1], 0.0))
        sup.tick(t + DT_NS // 2)
    assert sup.state == TRACKING and cmd.kind == "track" and cmd.u == pytest.approx(U0, abs=0.05)
    return sup, t


@pytest.mark.parametrize("first", ["estimate", "feedforward", "tick"])
def test_after_a_clock_jump_the_watchdog_trips_and_the_ramp_starts_from_zero(first):
    sup, t = tracking_at_speed()
    t2 = t + 1_000_000_000   # 1 s later: the restarted crane stands at s = 12 m
    calls = {"estimate": lambda: sup.on_estimate(t2, t2, (12.0, 5.0, 0.0), (0.0, 0.0, 0.0)),
             "feedforward": lambda: sup.on_feedforward(t2, ff(t2, 30.0)),
             "tick": lambda: sup.tick(t2)}
    cmds = [calls[first]()] + [calls[k]() for k in calls if k != first]
    assert sup.state != TRACKING and "watchdog" in sup.reason and sup.faulted
    assert sup.counts["ramp_restarts"] == 1
    # every command from now on is zero: nothing sets the stopped drives moving again
    for k in range(1, 20):
        tk = t2 + k * DT_NS
        cmds += [sup.on_feedforward(tk, ff(tk, 30.0)), sup.on_estimate(tk, tk, (12.0, 5.0, 0.0), (0.0,) * 3),
                 sup.tick(tk + DT_NS // 2)]
    emitted = [c.u for c in cmds if c is not None]
    assert emitted and all(u == (0.0, 0.0) for u in emitted), emitted[:3]


def test_a_gap_shorter_than_the_driver_watchdog_keeps_the_ramp_within_the_rate_limit():
    sup, t = tracking_at_speed()
    sup.stop()
    t2 = t + 20_000_000     # 20 ms without a command: less than the driver's 30 ms, the drives still hold U0
    sup.on_feedforward(t2, ff(t2, 10.33))
    cmd = sup.on_estimate(t2, t2, (10.33, 5.0, 0.0), (U0[0], U0[1], 0.0))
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
