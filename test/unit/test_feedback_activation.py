"""FeedbackSupervisor's activation (the feedback controller's lifecycle) without ROS: deactivating a moving crane
stops it, the command ends on an exact zero and then nothing is sent - no held zero, no damped hold, no arming -
until it is activated again."""
import pytest

from crane_sc.core.feedforward import FeedforwardSample
from crane_sc.core.records import Estimate
from crane_sc.nodes.feedback_supervisor import STOPPED, STOPPING, TRACKING

from test_feedback_supervisor import DT_NS, tracking_at_speed

SWING = (0.05, 0.0)   # rad, rad/s: the load still swings after the stop


def _at_rest(t_ns, s):
    """The feedforward of a load at rest at trolley position s (m)."""
    return FeedforwardSample(t_ns, (0.0, 0.0), (s, 5.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 123.0)


def _run_stop(sup, t, n=600):
    """Estimates on the stop plan while it runs, then a swinging load at rest where the trolley stopped; the
    commands of every call (None: nothing sent)."""
    cmds, k = [], 1
    while k < n:
        tk = t + k * DT_NS
        ps = sup.planned
        if ps is not None and not ps.done(tk):
            d = ps.desired(tk)
            y, v = d.y, d.v
        else:
            y = (sup.last_estimate[1][0], sup.last_estimate[1][1], SWING[0])
            v = (0.0, 0.0, SWING[1])
        cmds.append(sup.on_estimate(tk, Estimate(tk, y, v)))
        cmds.append(sup.tick(tk + DT_NS // 2))
        k += 1
    return cmds


@pytest.mark.parametrize("how", ["deactivate", "stop"])
def test_deactivate_stops_to_an_exact_zero_then_sends_nothing(how):
    sup, t = tracking_at_speed(swing_aware=True)
    sup.deactivate("deactivated") if how == "deactivate" else sup.stop()
    assert sup.state == STOPPING and "swing-aware stop to" in sup.reason
    cmds = _run_stop(sup, t)
    assert sup.state == STOPPED
    sent = [i for i, c in enumerate(cmds) if c is not None]
    if how == "deactivate":
        # the stop ran to its end and the last command is an exact zero, sent once: silence after it
        assert cmds[sent[-1]].u == (0.0, 0.0) and cmds[sent[-2]].u != (0.0, 0.0)
        assert sent[-1] < len(cmds) - 100 and "deactivated" in sup.reason and not sup.active
        assert all(c.kind in ("stop", "ramp") for c in cmds if c is not None)
        assert sup.enable(t + len(cmds) * DT_NS)[1].startswith("the controller is not active")
        assert sup.damp(t + len(cmds) * DT_NS)[0] is False
    else:
        # the operator's ~/stop keeps the controller in charge: the held zero and the damped hold go on
        assert sent[-1] >= len(cmds) - 2 and sup.counts["holds"] == 1


def test_an_inactive_armed_supervisor_does_not_start_and_activate_rearms_it():
    sup, t = tracking_at_speed()          # autostart: armed at start
    sup.deactivate("deactivated")
    _run_stop(sup, t, n=300)
    t1 = t + 400 * DT_NS
    s = sup.last_estimate[1][0]
    for k in range(20):                   # consistent inputs at rest: an armed supervisor would start
        tk = t1 + k * DT_NS
        sup.on_feedforward(tk, _at_rest(tk, s))
        assert sup.on_estimate(tk, Estimate(tk, (s, 5.0, 0.0), (0.0, 0.0, 0.0))) is None
    assert sup.state == STOPPED and not sup.armed
    ok, text = sup.activate()
    assert ok and sup.active and sup.armed and "armed" in text
    for k in range(20, 25):
        tk = t1 + k * DT_NS
        sup.on_feedforward(tk, _at_rest(tk, s))
        sup.on_estimate(tk, Estimate(tk, (s, 5.0, 0.0), (0.0, 0.0, 0.0)))
    assert sup.state == TRACKING


def test_a_halted_supervisor_cannot_be_activated():
    sup, t = tracking_at_speed()
    sup.halt("the estimator died")
    sup.deactivate("deactivated")
    ok, text = sup.activate()
    assert not ok and "halted for good" in text and not sup.active

