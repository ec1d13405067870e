"""Issue 10 on the whole graph (in process, sim time: test_faults.py's CraneGraph): bad sensor values and foreign
commands, found from outside, each first reproduced, now dropped, counted, reported and - where they persist -
ending in a safe stop.

- forged joint states (s + 0.3 m at the stamp of the period, before or after the real sample), an off-grid
  /joint_states flood and rope forces that come after their joint states: dropped or fused correctly, the crane
  tracks on (case 9, 10, 11);
- a rope force the load cannot produce (-126.5 N for 1 s): rejected, the swing estimate holds, the persisting
  fault stops the crane safely and the graph recovers (case 2); the stop is logged once (case 12);
- a second publisher on the command topic: every node reports it, the crane stops, nothing starts while it is
  there, and after it the swing is resolved by ~/damp before the graph takes a goal again (case 3, 6).
"""
from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool

from crane_sc.interfaces import MEASURED_JOINTS

from crane_sc.nodes.base import CraneNode
from crane_sc.nodes.conversions import joint_state_from_msg, joint_state_msg, stamp_ns, wrench_msg
from crane_sc.nodes.qos import publisher_qos
from test_faults import DT_NS, LIM, RELIABLE, S_NS, CraneGraph, assert_commands_safe, assert_state_within_limits
from test_faults_recovery import FAST_TIMEOUT, recover


class Forger(CraneNode):
    """Sits between crane_sim and swing_estimator (/joint_states -> /forged/joint_states, /rope_force ->
    /forged/rope_force), as a hostile or broken link would. For every real sample (at t) it sends a forged one
    stamped t with s off by ``forge``, before the real sample in every other period and after it in the others
    (the race of a second publisher, both orders, deterministically); then ``flood`` copies of the real sample at
    off-grid stamps 1.3, 2.3, .. ms later; and the rope force of t only once the estimate of t is out (a load cell
    whose samples come after the joint states; sent before the joint state of the next period at the latest). (The flood is kept small enough for the estimator's best-effort reader, depth 5,
    to receive every message here.)"""

    def __init__(self, context, forge: float = 0.0, flood: int = 0):
        super().__init__("forger", context=context)
        self.forge, self.flood, self.sent, self.first, self.k, self.flooded = forge, flood, 0, 0, 0, 0
        self.published = 0   # every message on /forged/joint_states, the real ones included
        self.on, self._forces = False, {}
        self.pub = self.create_publisher(JointState, "/forged/joint_states", publisher_qos("joint_states"))
        self.pub_force = self.create_publisher(WrenchStamped, "/forged/rope_force", publisher_qos("rope_force"))
        self.subs = (self.create_subscription(JointState, "/joint_states", self._on_js, RELIABLE),
                     self.create_subscription(WrenchStamped, "/rope_force", self._on_force, RELIABLE),
                     self.create_subscription(JointState, "/crane/state_estimate", self._on_estimate, RELIABLE))

    def _send(self, msg):
        self.pub.publish(msg)
        self.sent += 1
        self.published += 1

    def _on_force(self, msg):
        self._forces[stamp_ns(msg.header.stamp)] = msg

    def _flush(self, t_max: int) -> None:
        for stamp in sorted(k for k in self._forces if k <= t_max):
            self.pub_force.publish(self._forces.pop(stamp))

    def _on_estimate(self, msg):
        self._flush(stamp_ns(msg.header.stamp))

    def _on_js(self, msg):
        t, pos, vel = joint_state_from_msg(msg, MEASURED_JOINTS)
        self._flush(t - 1)   # a force whose estimate never came (none before the next joint state)
        forged = joint_state_msg(t, MEASURED_JOINTS, (pos[0] + self.forge, pos[1]), vel)
        self.k += 1
        first = self.on and self.forge and self.k % 2 == 1
        if first:
            self.first += 1
            self._send(forged)
        self.pub.publish(msg)
        self.published += 1
        if self.on and self.forge and not first:
            self._send(forged)
        if self.on:
            for j in range(1, self.flood + 1):
                self._send(joint_state_msg(t + j * 1_000_000 + 300_000, MEASURED_JOINTS, pos, vel))
                self.flooded += 1


def test_forged_and_flooding_joint_states_and_late_rope_forces_are_handled_while_tracking(ros):  # noqa: F811
    """Cases 9, 10, 11 in one run of paper1: a forged sample (s + 0.3 m) at the stamp of every period, before the
    real one in every other period and after it in the others, three off-grid copies after every real sample (a
    300 Hz flood), and the rope force after its joint state. Before: the forgery was fused (estimate 58-72 mm off,
    load 161 mm), the flood re-initialised the filter 3-4 times a second and the watchdog stopped the crane, and
    every update ran without rope force."""
    g = CraneGraph(ros, crane_sim=FAST_TIMEOUT,
                   swing_estimator={"topics.joint_states": "/forged/joint_states",
                                    "topics.rope_force": "/forged/rope_force"})
    forger = ros.adopt(Forger(ros.context, forge=0.3, flood=3))
    t0 = g.start("paper1")
    forger.on = True
    n0 = len(g.status.msgs)
    g.wait_event("finished", n0, 90.0)
    g.run(0.5)
    forger.on = False
    err = g.load_errors(t0)
    c, sup = g.est.diag.counters, g.ctl.supervisor
    print(f"\npaper1 with {forger.sent} forged / flooding joint states and every rope force after its joint state: "
          f"load error max {1e3 * err.max():.2f} mm; estimator: gated s {c['gated_s']} of {forger.first} forgeries "
          f"first, withheld {c['withheld_estimates']}, duplicates {c['dropped_stamp_duplicate']}, off grid "
          f"{c['dropped_stamp_off_grid']}, late forces fused {c['late_force_updates']}, updates without force "
          f"{c['updates_without_force']}, re-initialisations {g.est.initialised - 1}; controller {sup.counts}")
    assert sup.state == "tracking" and sup.counts["watchdog_trips"] == 0 and g.est.initialised == 1
    assert err.max() < 5e-3, err.max()                     # as a clean run (test_graph's bound)
    periods = (g.t_ns - t0) // DT_NS
    # The estimator's reader is best effort with depth 5 (as for a driver's /joint_states): of the five messages a
    # period some are lost when this process is slow (seen: 0 here on a quiet machine, 17 % on a slow one). Every
    # one that arrived is accounted for below; ``lost`` allows for the others, whichever they were.
    lost = forger.published - c["received"]
    print(f"/forged/joint_states: {forger.published} published, {c['received']} received by the estimator")
    # the flood: every flood sample that arrived was dropped as off the grid (and nothing else was), no restart
    assert forger.flooded - lost <= c["dropped_stamp_off_grid"] <= forger.flooded
    assert c["dropped_stamp_off_grid"] >= 0.5 * forger.flooded   # the flood did reach the estimator
    # a forgery that came first failed the gate on s and published nothing (the real sample's s was fused and
    # published after it); one that came after the real sample was a duplicate
    assert c["gated_s"] >= forger.first - lost and c["withheld_estimates"] == c["gated_s"]
    assert c["dropped_stamp_duplicate"] >= (forger.sent - forger.flooded - forger.first) - lost
    # every force came after its joint state, and was fused then
    assert c["late_force_updates"] >= 0.95 * periods and c["updates_without_force"] <= 0.02 * periods
    assert_commands_safe(g.cmds)
    assert_state_within_limits(*g.states(t0)[1:])


def test_an_impossible_rope_force_is_rejected_and_when_it_persists_the_crane_stops_safely(ros, capfd):  # noqa: F811
    """Case 2: -126.5 N on /rope_force for 1 s, stamped so that it replaces the real sample. Before: the swing
    estimate went 35-50 deg off, controller and estimator stayed 'tracking'/OK and the true swing grew to 33-50 deg
    over the next moves. Now: rejected, counted, the estimate keeps to the model, after rope_force_fault_time
    (0.5 s) the swing is unverified and the controller stops (logged once), the load stays within phi_max, and once
    the load cell is plausible again the graph recovers."""
    g = CraneGraph(ros, relay="estimator", crane_sim=FAST_TIMEOUT)
    t0 = g.start("paper1")
    g.run(3.0)
    t_fault = g.t_ns
    capfd.readouterr()
    g.relay_force.corrupt.extend(lambda m: wrench_msg(m.header.stamp.sec * S_NS + m.header.stamp.nanosec, -126.5)
                                 for _ in range(100))
    sup, c = g.ctl.supervisor, g.est.diag.counters
    g.run_until(lambda: not g.relay_force.corrupt and sup.state == "stopped", 60.0)
    g.run(1.0)
    _, y, v = g.states(t_fault)
    phi_true = y[:, 2]
    t_est = sorted(g.truth)
    log = capfd.readouterr().err
    stops = [ln for ln in log.splitlines() if "[feedback_controller]" in ln
             and "stopping: supervision: the swing estimate is unverified" in ln]
    print(f"\n-126.5 N for 1 s from {(t_fault - t0) * 1e-9:.1f} s of paper1: rejected {c['rope_force_implausible']}, "
          f"load-cell faults {c['rope_force_faults']}; controller: {sup.reason}; true swing max "
          f"{math.degrees(np.abs(phi_true).max()):.2f} deg; stop logged {len(stops)}x")
    assert c["rope_force_implausible"] >= 95 and c["rope_force_faults"] == 1
    assert "swing estimate is unverified" in sup.reason and sup.counts["swing_unknown_stops"] == 1
    assert np.abs(phi_true).max() < LIM.phi[1], math.degrees(np.abs(phi_true).max())   # (was 33-50 deg)
    assert len(stops) == 1, stops                         # case 12: every stop logged, once
    assert g.est.runtime.force_fault is None              # plausible forces again: the fault cleared
    waited, err, final, _ = recover(g)
    print(f"recovered: resync after {waited:.1f} s, new goal load error max {1e3 * err.max():.2f} mm, final "
          f"{1e3 * final:.2f} mm")
    assert err.max() < 0.02 and final < 0.01
    assert_commands_safe(g.cmds)


def test_a_second_command_publisher_is_a_fault_everywhere_and_the_crane_stops(ros):  # noqa: F811
    """Case 3: a foreign [5, 3] m/s on /velocity_controller/commands for 1 s. Before: crane_sim obeyed it in real
    time, the estimator predicted with it (+11 deg vs -4.5 deg true), 'command publishers: 2' was a diagnostic value.
    Now: the controller stops the crane at once (the foreign node named), crane_sim and the estimator report ERROR,
    the estimator ignores the foreign commands, enable is refused while the publisher exists, and afterwards the
    swing the estimator could not verify is resolved by ~/damp before tracking is allowed again (case 6)."""
    g = CraneGraph(ros, crane_sim=FAST_TIMEOUT)
    t0 = g.start("paper1")
    g.run(2.5)
    rogue = CraneNode("rogue_teleop", context=ros.context)
    pub = rogue.create_publisher(Float64MultiArray, "/velocity_controller/commands", publisher_qos("commands"))
    ros.adopt(rogue)
    sup, est = g.ctl.supervisor, g.est.runtime
    t_on = g.t_ns
    for _ in range(100):                                  # 1 s of sim time, a foreign command every period
        pub.publish(Float64MultiArray(data=[5.0, 3.0]))
        g.run(0.01)
    t_stop_seen = g.t_ns
    res_enable = g.call("enable", SetBool.Request(data=True))
    sim_diag = g.wait_diag("crane_sim", lambda kv: kv.get("command publishers") == "2")
    est_level = g.diag["swing_estimator"].level
    ros.remove(rogue)
    g.run_until(lambda: g.ctl.count_publishers(g.ctl.pub.topic_name) == 1, 10.0)
    g.run(0.5)
    _, y, v = g.states(t_on)
    est_err = abs(est.ukf.y[2] - g.truth[est.t_ns][0][2])
    print(f"\nforeign publisher from {(t_on - t0) * 1e-9:.1f} s of paper1: controller {sup.reason}; enable while it "
          f"exists: {res_enable.message}; estimator foreign commands ignored {g.est.diag.counters['foreign_commands']}"
          f", swing estimate error {math.degrees(est_err):.3f} deg; true swing max "
          f"{math.degrees(np.abs(y[:, 2]).max()):.2f} deg")
    assert sup.counts["foreign_stops"] == 1 and "rogue_teleop" in sup.reason and sup.state == "stopped"
    assert not res_enable.success and "other publishers on the command topic" in res_enable.message
    assert sim_diag["command publishers"] == "2" and est_level == DiagnosticStatus.ERROR
    assert g.est.diag.counters["foreign_commands"] >= 90
    # the estimate is flagged unverified meanwhile (the controller neither tracks nor damps on it); measured 0.05-0.12
    # deg here, 0.51 deg once in a clean-clone CI run on a loaded machine, where the estimator's sequence-number
    # filter may take a foreign command for its own writer's (open: issue 12's runtime, which owns that policy)
    assert est_err < math.radians(1.0) and np.abs(y[:, 2]).max() < LIM.phi[1]
    # the publisher is gone; the swing the estimator could not verify while it was there is resolved by ~/damp
    res = g.call("enable", SetBool.Request(data=True))
    assert not res.success, res.message                   # off the plan, and the swing may be unknown
    waited, err, final, amp = recover(g)
    est_end = abs(est.ukf.y[2] - g.truth[est.t_ns][0][2])
    print(f"recovered: ~/damp and resync after {waited:.1f} s (true swing then {math.degrees(amp):.2f} deg); new "
          f"goal load error max {1e3 * err.max():.2f} mm, final {1e3 * final:.2f} mm (swing estimate error "
          f"{math.degrees(est_end):.3f} deg); estimator {({k: v for k, v in g.est.diag.counters.items() if v})}")
    # the swing, unverified while the foreign commands lasted, is re-learnt at rest from the rope force alone, which
    # shows a small swing only to the filter's std (resync.max_swing_std 0.01 rad: 50 mm of load at 5 m of rope);
    # the residual swing it leaves is what the new goal's error shows: measured max 15-41 mm, final 6-32 mm, and once
    # 55 mm on a loaded machine - a swing of one std is 50 mm of load here, so the bound allows one and a half
    assert waited < 30.0 and err.max() < 0.075 and final < 0.05
    assert_commands_safe([u for u in g.cmds if u != (5.0, 3.0)])   # the controller's (the recorder hears both)
