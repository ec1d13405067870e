"""Fault injection on the whole crane graph (issue 5), part 2: e-stop, killed and restarted nodes, parameter storm.

The graph of test_faults.py (five nodes in one process, crane_sim the /clock source in lockstep). A killed node is
destroyed (to the others exactly a crashed process: its topics and services go away) and created again with the
same parameters. Recovery is always the same operator sequence: wait until the load is at rest, ~/resync
(trajectory_generator: the reference holds where the load is), ~/enable (feedback_controller), a new goal.

A restarted swing_estimator cannot tell the swing a stop at speed left under the standing trolley (the rope force
is even in phi: README, limits): it starts from "at rest" (initial.at_rest) and may stay there, or lock onto the
mirrored swing. So the controller never damps on estimates after a stale spell, and the graph stays stopped with
the swing it had; it recovers from an estimator restart only with the load at rest (tested both ways below).
A restarted feedback_controller has not tracked since its start, so it holds without damping either: after a kill
at speed the swing stays, and the graph takes a new goal once the load is at rest (tested both ways).

crane_sim is the clock source: killed, sim time stands still for every node. Restarted 1 s of sim time later (at
rest, as a simulator restarts), the estimator re-initialises and the controller's ramp must not move the crane.
"""
from __future__ import annotations

import math

import numpy as np
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_srvs.srv import SetBool, Trigger

from crane_sc.core.model import output
from test_faults import DT_NS, GRAPH, LIM, S_NS, CraneGraph, assert_commands_safe, assert_state_within_limits, check_stop

#: lockstep timeout (wall s) while a node is dead: its missing answers cost this much each, 10x the answer time
FAST_TIMEOUT = {"sim_time.command_timeout": 0.05}


def swing_amplitude(g, t_from: int, t_to: int | None = None) -> float:
    """Largest swing amplitude in rad of the true state in [t_from, t_to]: sqrt(phi^2 + phi'^2 l / g), the
    pendulum's energy as an angle (a window shorter than a swing period, 4.6 s, still sees the amplitude)."""
    _, y, v = g.states(t_from, t_to)
    return float(np.max(np.sqrt(y[:, 2] ** 2 + v[:, 2] ** 2 * y[:, 1] / g.sim.plant.config.params.g)))


def residual_bounds(g) -> tuple:
    """(max, final) load error bounds in m for a goal after a recovery from a swinging stop. ~/resync accepts a
    swing whose peak speed is below resync.max_speed: amplitude up to a = max_speed / omega (omega = sqrt(g / l),
    l = 5.3 m after paper1's first seconds: 14.7 mm at 0.02 m/s). The goal starts with that swing and from a
    reference held where the swinging load was (up to a off its rest): 2 a + 5 mm (the clean-start bound of
    test_graph) for the maximum; the swing decays slowly (LQR: about 0.13 / s), so a + 3 mm at the end."""
    a = g.gen.params["resync.max_speed"] / math.sqrt(g.gen.crane.g / 5.3)
    return 2.0 * a + 5e-3, a + 3e-3


def recover(g, goal=(14.0, 5.0), timeout_s: float = 60.0):
    """The operator's recovery (README, safety): ~/resync as soon as the generator accepts it (polled every 0.25 s
    of sim time); while it refuses because the load swings or its swing is unknown, ~/damp (once), which probes
    and damps until the load is at rest; then ~/enable and a new goal to the end. Returns (sim s from the call of
    this function to the accepted resync, load error array while the goal runs, final |load - goal| in m, swing
    amplitude in rad at the resync)."""
    t0, damped = g.t_ns, False
    while True:
        res = g.call("resync", Trigger.Request())
        if res.success:
            break
        assert "moves" in res.message or "swings" in res.message or "swing is unknown" in res.message, res.message
        if not damped and g.ctl.supervisor.rest is None:   # no damped hold running: ask for one
            d = g.call("damp", Trigger.Request())
            assert d.success, d.message
            damped = True
        assert g.t_ns - t0 < timeout_s * S_NS, (f"the load did not come to rest: {res.message}",
                                                g.est.diag.counters, g.ctl.supervisor.counts, g.states(t0)[1][-1])
        g.run(0.25)
    t_resync = g.t_ns
    g.run(0.05)   # the feedforward restarts from the held reference (a discontinuity for sc_feedforward)
    res = g.call("enable", SetBool.Request(data=True))
    assert res.success and res.message in ("tracking", "already tracking"), res.message
    n0 = g.goal(*goal)
    g.wait_event("accepted", n0, 30.0)
    t_goal = g.t_ns
    g.wait_event("finished", n0, 60.0)
    g.run(0.5)
    err = g.load_errors(t_goal)
    _, y, _ = g.states(g.t_ns - DT_NS)
    final = math.hypot(y[-1, 0] + y[-1, 1] * math.sin(y[-1, 2]) - goal[0], y[-1, 1] * math.cos(y[-1, 2]) - goal[1])
    return (t_resync - t0) * 1e-9, err, final, swing_amplitude(g, t_resync, t_resync)


def test_stop_mid_trajectory_is_swing_aware_holds_until_enable_and_recovers(ros):  # noqa: F811
    # smc: the stop plan is followed with the sliding-mode law (lqr: the kill tests below)
    g = CraneGraph(ros, feedback_controller={"mode": "smc"})
    t_start = g.start("paper1")
    g.run(4.5)                                       # mid-trajectory: trolley and hoist near full speed
    res = g.call("stop", Trigger.Request())
    t_stop, sup = g.t_ns, g.ctl.supervisor
    assert res.success and sup.state == "stopping" and not sup.faulted and "swing-aware stop" in res.message
    tracked = sup.counts["tracking_commands"]
    u0, t_zero, excursion = check_stop(g, t_stop, 1.0)
    # the plan goes on without the crane: the reference moves away, the crane does not follow it
    res = g.call("enable", SetBool.Request(data=True))
    assert not res.success and "inconsistent state" in res.message and "off the desired state" in res.message
    phi_stop = swing_amplitude(g, t_zero)
    assert sup.state == "stopped" and sup.counts["tracking_commands"] == tracked, "tracked while stopped"
    t_hold = g.t_ns
    ref_far = g.load_errors(t_zero + 20 * DT_NS, t_hold)   # stopped while the plan went on
    waited, err, final, phi_resync = recover(g)
    print(f"\n~/stop at {(t_stop - t_start) * 1e-9:.1f} s of paper1: swing-aware stop from {np.round(u0, 3)} m/s "
          f"to zero in {(t_zero - t_stop) * 1e-9:.2f} s; then hoist within {1e3 * excursion[1]:.2f} mm, trolley "
          f"within {1e3 * excursion[0]:.1f} mm, swing {phi_stop:.4f} rad after the stop, resync accepted "
          f"{waited:.2f} s later; the new goal: load error max {1e3 * err.max():.2f} mm, final {1e3 * final:.2f} mm")
    assert excursion[1] < 0.01 and excursion[0] < 0.05, excursion   # at rest: the stop left next to no swing
    assert ref_far.min() > 0.3, "the crane followed the plan while stopped"
    assert phi_stop < 0.01                                          # a ramp leaves 0.087 rad here (measured)
    assert waited < 2.0
    # the new goal: SMC tracks worse than SC+LQR (paper, Sect. 6; a clean start on a similar goal: 5.9 mm max,
    # 1.8 mm final), and it starts with the swing resync accepts
    e_max, e_final = residual_bounds(g)
    assert err.max() < e_max and final < e_final, (err.max(), final, e_max, e_final)
    assert_commands_safe(g.cmds)
    _, y, v = g.states(t_start)
    assert_state_within_limits(y, v)


def _kill_at_speed(g, attr: str, after_s: float):
    """Start paper1, kill node ``attr`` ``after_s`` into it and run until the controller stops tracking;
    returns (t_start, t_kill, supervisor)."""
    t_start = g.start("paper1")
    g.run(after_s)
    sup = g.ctl.supervisor
    g.kill(getattr(g, attr))
    t_kill = g.t_ns
    g.run_until(lambda: sup.state != "tracking", 10.0)
    return t_start, t_kill, sup


def test_killed_estimator_stops_the_crane_within_the_timeout_and_a_restarted_one_cannot_excite_the_swing(
        ros):  # noqa: F811
    g = CraneGraph(ros, crane_sim=FAST_TIMEOUT)
    t_start, t_kill, sup = _kill_at_speed(g, "est", 2.0)
    t_stop, reason = g.t_ns, sup.reason
    u0, t_zero, excursion = check_stop(g, t_stop, 1.0)
    phi_dead = swing_amplitude(g, t_zero)
    print(f"\nestimator killed at {(t_kill - t_start) * 1e-9:.1f} s of paper1: stopped {(t_stop - t_kill) * 1e-9:.2f} s "
          f"later ({reason}); from {np.round(u0, 3)} m/s to zero in {(t_zero - t_stop) * 1e-9:.2f} s; drives "
          f"within {np.round(1e3 * excursion, 2)} mm after; swing {phi_dead:.4f} rad after the stop")
    # the watchdog: no estimate for more than input_timeout = 0.1 s, i.e. at the 11th period without one; the
    # stop plan runs open loop (no estimate) and leaves the load at rest; then the drives stand still
    assert "watchdog: state estimate" in reason and t_stop - t_kill <= 11 * DT_NS
    assert "stopped swing-aware" in sup.reason and phi_dead < 0.01
    assert np.all(excursion < 1e-3) and sup.counts["damp_commands"] == 0
    assert_commands_safe(g.cmds)


def test_a_restarted_estimator_finds_the_swing_a_ramp_stop_left_and_nothing_acts_on_it(ros):  # noqa: F811
    """Without the swing-aware stop (stop.swing_aware false: the ramp) a kill at speed leaves the load swinging. The
    restarted estimator starts 'at rest' (initial.at_rest, the operator's word at a first start), sees the swing in
    the rope force and reports it unknown (crane_estimator.runtime.RestCheck); nothing acts on it: enable is
    refused for the swing, the controller does not damp it, the swing never grows."""
    g = CraneGraph(ros, crane_sim=FAST_TIMEOUT, feedback_controller={"stop.swing_aware": False})
    t_start, t_kill, sup = _kill_at_speed(g, "est", 4.5)
    check_stop(g, g.t_ns, 0.5)
    phi_dead = swing_amplitude(g, g.t_ns - 10 * DT_NS)   # the swing the ramp left
    g.restart("est")                     # a respawn, same parameters
    t_restart = g.t_ns
    g.run(13.0)                          # 2.5 swing periods at l = 5.9 m: the rest check decides
    phi_after = swing_amplitude(g, t_restart)
    res = g.call("enable", SetBool.Request(data=True))
    c = g.est.diag.counters
    print(f"\nestimator killed at {(t_kill - t_start) * 1e-9:.1f} s of paper1, ramp stop: swing {phi_dead:.4f} rad; "
          f"restarted: rest check failed {c['rest_checks_failed']}x; swing {phi_after:.4f} rad in the 13 s after; "
          f"enable: {res.message}")
    assert phi_dead > 0.06                                    # (a ramp from 0.8 m/s: 0.087 rad measured)
    assert c["rest_checks_failed"] == 1 and g.est.runtime.ambiguous
    assert not res.success and "the swing is unknown" in res.message and c["published"] > 1000
    assert sup.counts["damp_commands"] == 0 and phi_after <= phi_dead + 2e-3, (phi_dead, phi_after)
    assert_commands_safe(g.cmds)


def test_estimator_killed_and_restarted_at_rest_rejoins_and_the_graph_takes_a_new_goal(ros):  # noqa: F811
    g = CraneGraph(ros, crane_sim=FAST_TIMEOUT)
    g.run_until(lambda: g.ctl.supervisor.state == "tracking", 20.0)
    g.run(0.5)
    g.kill(g.est)
    g.run_until(lambda: g.ctl.supervisor.state != "tracking", 10.0)
    g.run(0.5)
    g.restart("est")
    g.run(0.5)
    waited, err, final, phi_resync = recover(g)
    print(f"\nestimator killed and restarted at rest: resync after {waited:.2f} s; new goal: load error max "
          f"{1e3 * err.max():.2f} mm, final {1e3 * final:.2f} mm")
    # no swing to start with: as after a clean start (measured 2.3 mm max, 0.6 mm final on this goal)
    assert err.max() < 5e-3 and final < 3e-3, (err.max(), final)
    assert_commands_safe(g.cmds)


def _kill_mid_trajectory_and_recover(g, attr: str, expected_reason: str):
    """Kill node ``attr`` 2 s into paper1, check the stop, restart it, recover; returns the numbers."""
    t_start, t_kill, sup = _kill_at_speed(g, attr, 2.0)
    t_stop, reason = g.t_ns, sup.reason
    u0, t_zero, excursion = check_stop(g, t_stop, 0.5)
    g.restart(attr)
    g.run(0.5)
    res = g.call("enable", SetBool.Request(data=True))
    assert not res.success and "inconsistent state" in res.message, res.message
    phi_stop = swing_amplitude(g, t_kill)
    waited, err, final, phi_resync = recover(g)
    print(f"\n{attr} killed at {(t_kill - t_start) * 1e-9:.1f} s of paper1: stopped {(t_stop - t_kill) * 1e-9:.2f} s "
          f"later ({reason}); ramp from {np.round(u0, 3)} m/s to zero in {(t_zero - t_stop) * 1e-9:.2f} s; "
          f"swing {phi_stop:.4f} rad, damped to {phi_resync:.4f} rad when resync accepted {waited:.1f} s after the "
          f"restart; new goal: load error max {1e3 * err.max():.2f} mm, final {1e3 * final:.2f} mm, swing left "
          f"{swing_amplitude(g, g.t_ns - DT_NS):.4f} rad")
    assert expected_reason in reason and t_stop - t_kill <= 12 * DT_NS
    assert sup.counts["holds"] >= 1 and phi_stop < LIM.phi[1]
    e_max, e_final = residual_bounds(g)   # measured about 17 / 10 mm: the swing resync accepts (0.0036 rad)
    assert err.max() < e_max and final < e_final, (err.max(), final, e_max, e_final)
    assert_commands_safe(g.cmds)
    _, y, v = g.states(t_start)
    assert_state_within_limits(y, v)


def test_killed_feedforward_stops_the_crane_and_a_restarted_one_rejoins(ros):  # noqa: F811
    # the feedforward stream ends: watchdog; the estimate still flows, so the hold damps the swing
    g = CraneGraph(ros, crane_sim=FAST_TIMEOUT)
    _kill_mid_trajectory_and_recover(g, "ff", "watchdog: feedforward older than")


def test_killed_trajectory_generator_stops_the_crane_and_a_restarted_one_rejoins(ros):  # noqa: F811
    # no reference -> no feedforward -> watchdog; the restarted generator holds its initial_load, far from the
    # crane (enable refused) until ~/resync moves its reference to where the load is
    g = CraneGraph(ros, crane_sim=FAST_TIMEOUT)
    _kill_mid_trajectory_and_recover(g, "gen", "watchdog: feedforward older than")



def _until_answered(g) -> None:
    """Run until crane_sim steps on commands again (a restarted node is discovered), then 0.2 s more."""
    c = g.sim.diag.counters
    n = c["commands_received"]
    g.run_until(lambda: c["commands_received"] > n + 2, 30.0)
    g.run(0.2)


def test_killed_feedback_controller_the_driver_watchdog_stops_the_crane_and_a_restarted_one_rejoins(
        ros):  # noqa: F811
    g = CraneGraph(ros, crane_sim=FAST_TIMEOUT)
    t_start = g.start("paper1")
    g.run(2.0)
    c = g.sim.diag.counters
    stops0 = c["watchdog_stops"]
    _, _, v = g.states(g.t_ns - DT_NS)
    v_kill = np.abs(v[-1, :2])
    g.kill(g.ctl)
    t_kill = g.t_ns
    g.run(1.0)          # without commands every step is a lockstep timeout (FAST_TIMEOUT), sim time goes on
    t, y, v = g.states(t_kill)
    # the driver's watchdog: zero after command_timeout (30 ms of sim time), then the drives' acceleration
    # limits (3 m/s^2) bring them to rest, plus 0.2 s for the exponential tail of their time constants (20 / 30 ms)
    t_rest = t_kill + int((0.03 + float(np.max(v_kill / np.array(LIM.accel))) + 0.2) * S_NS)
    moving = np.abs(v[t >= t_rest, :2]).max()
    phi_dead = swing_amplitude(g, t_kill)
    g.restart("ctl")
    _until_answered(g)
    n_cmd, missed0, t_back = len(g.cmd_times), c["missed_steps"], g.t_ns
    g.run(2.0)
    phi_after = swing_amplitude(g, t_back)
    _, y2, _ = g.states(t_back)
    res = g.call("enable", SetBool.Request(data=True))
    print(f"\nfeedback_controller killed at {(t_kill - t_start) * 1e-9:.1f} s of paper1 at {np.round(v_kill, 3)} m/s: "
          f"driver watchdog stops {c['watchdog_stops'] - stops0}, drives below {moving:.1e} m/s from "
          f"{(t_rest - t_kill) * 1e-9:.2f} s on; swing {phi_dead:.4f} rad, {phi_after:.4f} rad after the restart; "
          f"enable: {res.message}")
    assert c["watchdog_stops"] == stops0 + 1 and moving < 1e-3, moving
    assert phi_dead < LIM.phi[1]
    # the restarted controller answers every step again, holds the crane at zero (it has not tracked since its
    # start, so it does not damp: feedback_supervisor), and refuses to track from there. (A lockstep timeout or
    # two in the 200 steps: an answer that took longer than 50 ms while the whole suite loads the machine; a
    # controller that did not answer would miss all 200.)
    sup = g.ctl.supervisor
    n_steps = int(2.0 * S_NS / DT_NS)
    assert c["missed_steps"] - missed0 <= 2 and len(g.cmd_times) - n_cmd >= n_steps - 2, (
        c["missed_steps"] - missed0, len(g.cmd_times) - n_cmd)
    assert all(u == (0.0, 0.0) for _, u in g.cmd_times[n_cmd:])
    assert np.max(np.abs(y2[:, :2] - y2[0, :2])) < 1e-6 and sup.state == "stopped"
    assert not res.success and "inconsistent state" in res.message, res.message
    assert phi_after <= phi_dead + 2e-3, (phi_dead, phi_after)   # held, never excited
    _, y, v = g.states(t_start)
    assert_state_within_limits(y, v)


def test_feedback_controller_killed_and_restarted_at_rest_rejoins_and_the_graph_takes_a_new_goal(
        ros):  # noqa: F811
    g = CraneGraph(ros, crane_sim=FAST_TIMEOUT)
    g.run_until(lambda: g.ctl.supervisor.state == "tracking", 20.0)
    g.run(0.5)
    g.kill(g.ctl)
    g.run(0.5)
    assert g.sim.stopped, "the driver watchdog did not take over"
    g.restart("ctl")
    _until_answered(g)
    waited, err, final, _ = recover(g)
    print(f"\nfeedback_controller killed and restarted at rest: resync after {waited:.2f} s; new goal: load error "
          f"max {1e3 * err.max():.2f} mm, final {1e3 * final:.2f} mm")
    assert err.max() < 5e-3 and final < 3e-3, (err.max(), final)   # as after a clean start (test_graph)
    assert_commands_safe(g.cmds)


def test_killed_crane_sim_freezes_sim_time_and_a_restarted_one_is_taken_up_without_motion(ros):  # noqa: F811
    # crane_sim is the clock source here: killed, sim time stands still for everyone. It is restarted 1 s of sim
    # time later with the crane at rest under the load's last position (a simulator restarts from its initial
    # state): the estimator re-initialises (gap > max_gap), the controller's watchdog trips on the jumped clock,
    # and its ramp must not set the restarted crane in motion (where the rate limit brings it after 1 s: zero)
    g = CraneGraph(ros, crane_sim=FAST_TIMEOUT)
    t_start = g.start("paper1")
    g.run(4.5)                                       # near full speed
    sup = g.ctl.supervisor
    g.kill(g.sim)
    t_kill = g.t_ns
    g.ros.wait_for(lambda: False, 0.1)        # the last messages may still be on their way
    _, y, _ = g.states(t_kill - 5 * DT_NS)
    x2, z2 = output(y[-1])
    n, u_kill, counts = len(g.cmd_times), g.cmd_times[-1][1], dict(sup.counts)
    frozen = not g.ros.wait_for(lambda: len(g.cmd_times) > n or sup.counts != counts, 0.5)
    t_restart = t_kill + S_NS
    g.restart("sim", **{"sim_time.start": t_restart * 1e-9, "initial_load.x": x2, "initial_load.z": z2})
    g.run_until(lambda: sup.state == "stopped" and g.t_ns > t_restart + 5 * DT_NS, 30.0)
    g.run(1.0)
    t, y2, _ = g.states(t_restart)
    after = [u for t_cmd, u in g.cmd_times[n:] if t_cmd >= t_restart]
    excursion = np.max(np.abs(y2[:, :2] - y2[0, :2]))
    reinit, reason = g.est.diag.counters["reinit_gap"], sup.reason
    waited, err, final, _ = recover(g)
    print(f"\ncrane_sim killed at {(t_kill - t_start) * 1e-9:.1f} s of paper1 (command {np.round(u_kill, 3)} m/s), "
          f"restarted 1 s of sim time later: {reason}; {len(after)} commands, largest "
          f"{np.abs(after).max():.3f} m/s; crane moved {1e3 * excursion:.3f} mm; estimator re-initialised {reinit}x; "
          f"resync after {waited:.2f} s; new goal: max {1e3 * err.max():.2f} mm, final {1e3 * final:.2f} mm")
    assert frozen, "something moved on while the clock source was dead"
    assert "watchdog" in reason and sup.counts["ramp_restarts"] >= 1 and reinit >= 1
    assert max(abs(u_kill[0]), abs(u_kill[1])) > 0.5, "killed at speed"
    # the ramp continued where 1 s of the rate limit brings it: no command moved the restarted crane
    assert np.all(np.array(after) == 0.0) and excursion < 1e-6, (after[:3], excursion)
    # the re-initialised filter does not know the swing (initial.swing_std 0.05 rad; under a standing trolley its
    # sign is unobservable: README, limits) although this crane hangs still: the goal runs with that uncertainty
    # (measured 6.7-7.2 mm max and final), within the bounds of a recovery from a swinging stop
    e_max, e_final = residual_bounds(g)
    assert err.max() < e_max and final < e_final, (err.max(), final, e_max, e_final)
    assert_commands_safe([u for t_cmd, u in g.cmd_times if t_cmd >= t_restart])

#: node -> [(parameter, value, part of the reason)] that must be refused while the crane tracks paper1
STORM_INVALID = {
    "feedback_controller": [("mode", "smc", "only while stopped"), ("lqr.r_diag", [0.0, 100.0], "only while stopped"),
                            ("limits.ds_max", 5.0, "only while stopped"), ("input_timeout", -1.0, ""),
                            ("input_timeout", "fast", ""), ("rate_hz", 50.0, "read-only"),
                            ("enable.max_position_error", math.nan, "out of range")],
    "trajectory_generator": [("planning.tf_min", 200.0, "tf_min < planning.tf_max"),
                             ("planning.mode", "fast", "must be one of"),
                             ("limits.s_max", 25.0, "beyond the hardware limit"),
                             ("limits.ds_max", 5.0, "beyond the hardware limit"), ("crane.g", 9.0, "read-only"),
                             ("planning.mean_speed", 0.0, "")],
    "sc_feedforward": [("formulation", "rc3", "read-only"), ("tol", 0.1, ""), ("newton_max", 0, ""),
                       ("reference_timeout", math.inf, "")],
    "swing_estimator": [("stamp_tolerance", 0.01, "below dt/2"), ("process_noise.drive_accel_s", 1.0, "read-only"),
                        ("max_gap", -1.0, ""), ("limits.ds_max", 2.0, "read-only")],
    "crane_sim": [("driver.command_timeout", 0.0, ""), ("plant.tau_s", 0.05, "read-only"),
                  ("sim_time.publish_clock", False, "read-only"), ("limits.s_max", 19.0, "read-only")],
}
#: node -> [(parameter, value of odd rounds, value of even rounds)] that must be applied during the motion
STORM_VALID = {
    "feedback_controller": [("input_timeout", 0.12, 0.1), ("enable.max_position_error", 0.06, 0.05),
                            ("stamp_future_tolerance", 0.06, 0.05)],
    "trajectory_generator": [("planning.time_margin", 1.2, 1.1), ("planning.mean_speed", 0.4, 0.3),
                             ("limits.ds_max", 2.5, 3.0), ("resync.max_speed", 0.03, 0.02)],
    "sc_feedforward": [("newton_max", 2, 1), ("reference_timeout", 0.1, 0.05)],
    "swing_estimator": [("future_tolerance", 0.06, 0.05), ("driver.command_timeout", 0.12, 0.1),
                        ("stamp_tolerance", 0.002, 0.001)],
    "crane_sim": [("driver.command_timeout", 0.12, 0.1), ("sim_time.command_timeout", 0.6, 0.5)],
}


def test_parameter_storm_during_motion_refuses_the_invalid_applies_the_valid_and_misses_no_cycle(ros):  # noqa: F811
    g = CraneGraph(ros)
    clients = {n: AsyncParameterClient(ros.helper, n) for n in STORM_INVALID}
    assert all(c.wait_for_services(timeout_sec=10.0) for c in clients.values())
    t_start = g.start("paper1")
    g.run(0.5)
    nodes = {name: getattr(g, attr) for attr, name in GRAPH.items()}
    steps0, received0 = g.sim.diag.counters["steps"], g.sim.diag.counters["commands_received"]
    refused, applied, rounds = [], 0, 7
    for r in range(rounds):
        calls = []   # (future, expect success, reason part, node, name, value); one parameter per call
        for node, rows in STORM_INVALID.items():
            calls += [(clients[node].set_parameters([Parameter(k, value=v)]), False, why, node, k, v)
                      for k, v, why in rows]
        for node, rows in STORM_VALID.items():
            calls += [(clients[node].set_parameters([Parameter(k, value=odd if r % 2 == 0 else even)]), True, "",
                       node, k, odd if r % 2 == 0 else even) for k, odd, even in rows]
        g.run_until(lambda: all(c[0].done() for c in calls), 20.0)   # the graph runs on meanwhile
        for fut, ok, why, node, k, v in calls:
            (res,) = fut.result().results
            assert res.successful == ok, (node, k, v, res.reason)
            if ok:
                applied += 1
                assert nodes[node].params[k] == v, (node, k)
            else:
                assert res.reason and why in res.reason, (node, k, v, res.reason)
                refused.append(res.reason)
        g.run(0.3)
    t_end = g.t_ns
    g.wait_event("finished", len(g.status.msgs), 60.0)
    sup, c = g.ctl.supervisor, g.sim.diag.counters
    err = g.load_errors(t_start)
    steps = c["steps"] - steps0
    print(f"\nparameter storm: {len(refused)} refused, {applied} applied in {rounds} rounds over "
          f"{(t_end - t_start) * 1e-9:.1f} s of paper1; {steps} steps, {c['commands_received'] - received0} commands, "
          f"{c['missed_steps']} lockstep timeouts; load error max {1e3 * err.max():.2f} mm; e.g. {refused[:3]}")
    assert len(refused) == rounds * sum(map(len, STORM_INVALID.values()))
    assert applied == rounds * sum(map(len, STORM_VALID.values()))
    # no missed control cycle: every step of the simulator was answered by exactly one command, none timed out
    # (0.5 s wall), the controller never left tracking, the generator never skipped a tick
    assert c["missed_steps"] == 0 and c["commands_received"] - received0 == steps
    assert sup.state == "tracking" and sup.counts["watchdog_trips"] == 0 and sup.counts["unanswered"] == 0
    assert g.gen.diag.counters["missed_ticks"] == 0 and g.ff.diag.counters["dropped"] == 0
    assert err.max() < 5e-3, err.max()   # as without the storm (clean run 1.5 mm; newton_max 2 differs 1e-4)
