"""feedback_controller as a managed node (issue 14), in process and in sim time: the standard lifecycle services
move it between unconfigured, inactive and active; only an active controller moves the crane, and deactivating a
moving crane ramps it to an exact zero command, after which nothing more is published."""
import numpy as np
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from std_srvs.srv import SetBool

from crane_sc.interfaces import ESTIMATE_JOINTS
from crane_sc.nodes.conversions import joint_state_msg

from test_node_feedback_controller import DT, DT_NS, K0, T0_NS, Rig, offline_run


class Lifecycle:
    """The node's lifecycle services, as a lifecycle manager (or `ros2 lifecycle set`) calls them."""

    def __init__(self, rig):
        self.rig = rig
        self.change = rig.ros.helper.create_client(ChangeState, "/feedback_controller/change_state")
        self.get = rig.ros.helper.create_client(GetState, "/feedback_controller/get_state")

    def state(self) -> int:
        return self.rig.call(self.get, GetState.Request()).current_state.id

    def set(self, transition_id: int) -> bool:
        return self.rig.call(self.change, ChangeState.Request(transition=Transition(id=transition_id))).success


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def test_inactive_is_silent_enable_activates_and_deactivate_ramps_to_zero_then_silence(ros):  # noqa: F811
    steps = offline_run("lqr", K0 + 300)
    rig = Rig(ros, mode="lqr", **{"lifecycle.start": "inactive", "stop.swing_aware": False})
    lc = Lifecycle(rig)
    assert lc.state() == State.PRIMARY_STATE_INACTIVE and rig.node.lifecycle_state == "inactive"
    n = len(rig.cmd)
    for ff, est, _ in steps[:5]:                  # inactive: not even the held zero
        rig.step(ff, est, expect=False)
    rig.ros.spin_for(0.1)
    assert len(rig.cmd) == n
    # the operator's short cut: ~/enable activates the controller, then starts tracking
    res = rig.call(rig.enable_cli, SetBool.Request(data=True))
    assert res.success and res.message == "tracking", res.message
    assert lc.state() == State.PRIMARY_STATE_ACTIVE
    for ff, est, _ in steps[5:K0 + 250]:
        u = rig.step(ff, est)
    assert abs(u[0]) > 0.3
    assert lc.set(Transition.TRANSITION_DEACTIVATE) and lc.state() == State.PRIMARY_STATE_INACTIVE
    assert "deactivated (lifecycle)" in rig.node.supervisor.reason
    # the crane stops where it is, its load swinging: ramp to an exact zero, then nothing - no damped hold
    last, n0 = steps[K0 + 249][1], len(rig.cmd)
    for ff, _, _ in steps[K0 + 250:K0 + 300]:
        est = joint_state_msg(_stamp_ns(ff), ESTIMATE_JOINTS, [*last.position[:2], 0.03], [0.0, 0.0, 0.1])
        n = len(rig.cmd)
        rig.step(ff, est, expect=False)
        rig.ros.wait_for(lambda: len(rig.cmd) > n, 0.05)   # (a late one still counts below)
    rig.ros.spin_for(0.3)
    sent = [np.array(m.data) for m in rig.cmd.msgs[n0:]]
    for prev, u in zip([u] + sent, sent):   # the ramp: within the rate limit, never faster
        assert np.all(np.abs(u - prev) <= 3.0 * DT + 1e-12) and np.all(np.abs(u) <= np.abs(prev) + 1e-12)
    assert 5 < len(sent) < 30 and np.all(sent[-1] == 0.0) and np.any(sent[-2] != 0.0), sent
    # an inactive supervisor refuses to damp (the node's ~/damp activates it first, as ~/enable does)
    assert rig.node.supervisor.damp(T0_NS + (K0 + 300) * DT_NS)[0] is False


def test_unconfigured_refuses_enable_until_configured_and_activated(ros):  # noqa: F811
    steps = offline_run("lqr", K0 + 10)
    rig = Rig(ros, mode="lqr", **{"lifecycle.start": "unconfigured"})
    lc = Lifecycle(rig)
    assert lc.state() == State.PRIMARY_STATE_UNCONFIGURED
    for ff, est, _ in steps[:3]:
        rig.step(ff, est, expect=False)
    res = rig.call(rig.enable_cli, SetBool.Request(data=True))
    assert not res.success and "unconfigured (lifecycle)" in res.message, res.message
    assert not lc.set(Transition.TRANSITION_ACTIVATE)          # not a transition of an unconfigured node
    assert lc.set(Transition.TRANSITION_CONFIGURE) and lc.state() == State.PRIMARY_STATE_INACTIVE
    assert lc.set(Transition.TRANSITION_ACTIVATE) and lc.state() == State.PRIMARY_STATE_ACTIVE
    for ff, est, _ in steps[3:6]:                              # active and stopped: the held zero again
        assert np.all(rig.step(ff, est) == 0.0)
    res = rig.call(rig.enable_cli, SetBool.Request(data=True))
    assert res.success, res.message
    assert lc.set(Transition.TRANSITION_DEACTIVATE) and lc.set(Transition.TRANSITION_CLEANUP)
    assert lc.state() == State.PRIMARY_STATE_UNCONFIGURED
