"""Issue 10 on the whole graph (in process, sim time: test_faults.py's CraneGraph): stops that swing, a recovery
that could not finish, and supervision.

- a stop at 2 m/s: the plain ramp swings the load far beyond phi_max (reproduced), the swing-aware stop keeps it
  within; after the swinging stop ~/damp brings the load to rest so that ~/resync succeeds (cases 6, 7);
- limits that differ between nodes are refused (plans, tracking and run-time changes), and a crane that cannot
  follow its plan (drives much slower than modelled) is stopped by the tracking-error supervision (case 8).
"""
from __future__ import annotations

import math

import numpy as np
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool, Trigger

from test_faults import LIM, S_NS, CraneGraph, assert_commands_safe, check_stop
from test_faults_recovery import FAST_TIMEOUT, swing_amplitude


def _stop_at_full_speed(g, goal):
    """Send ``goal``, ~/stop at the trolley's peak speed (once it has fallen 1 cm/s below its maximum); returns (sim
    time of the stop, trolley speed then)."""
    n0 = g.goal(*goal)
    g.wait_event("accepted", n0, 30.0)
    peak = [0.0]

    def past_peak():
        v = abs(g.latest[2][0]) if g.latest else 0.0
        peak[0] = max(peak[0], v)
        return peak[0] > 0.5 and v < peak[0] - 0.01
    g.run_until(past_peak, 30.0)
    speed = abs(g.latest[2][0])
    res = g.call("stop", Trigger.Request())
    assert res.success, res.message
    return g.t_ns, speed


def _peak_swing(g, t_from, seconds):
    g.run(seconds)
    _, y, _ = g.states(t_from)
    return float(np.abs(y[:, 2]).max())


def test_a_stop_at_full_speed_is_swing_aware_and_a_swinging_stop_is_damped_to_rest(ros):  # noqa: F811
    """Cases 7 and 6. A stop at 2.05 m/s (goal (6, 6), the trolley's peak speed) with the plain ramp: at rest in
    0.8 s but the swing reached 21-25 deg, beyond phi_max (11.5 deg), and the documented recovery could not finish:
    ~/resync refused for ever ("the load still moves"). Now the swing-aware stop keeps the swing within the limits
    and leaves the load at rest; the ramp is only the fallback (stop.swing_aware false, reproduced here on the same
    move), and ~/damp brings its swinging load to rest so that ~/resync succeeds."""
    g = CraneGraph(ros, crane_sim=FAST_TIMEOUT)
    sup = g.ctl.supervisor
    g.run_until(lambda: sup.state == "tracking", 20.0)
    t_sa, v_sa = _stop_at_full_speed(g, (6.0, 6.0))
    assert sup.state == "stopping" and "swing-aware stop" in sup.reason, sup.reason
    _, t_zero1, _ = check_stop(g, t_sa, 1.0)
    phi_sa = _peak_swing(g, t_sa, 1.0)
    residual = swing_amplitude(g, g.t_ns - S_NS)
    _, y, _ = g.states(t_sa)
    assert "stopped swing-aware" in sup.reason and not sup.faulted
    assert g.call("resync", Trigger.Request()).success       # at rest: nothing to wait for
    g.run(0.05)
    assert g.call("enable", SetBool.Request(data=True)).success
    n0 = g.goal(15.0, 4.0)                                   # back to the start, then the same stop with the ramp
    g.wait_event("finished", n0, 60.0)
    (res,) = g.ctl.set_parameters([Parameter("stop.swing_aware", value=False)])
    assert res.successful, res.reason
    t_ramp, v_ramp = _stop_at_full_speed(g, (6.0, 6.0))
    _, t_zero, _ = check_stop(g, t_ramp, 1.0)
    phi_ramp = _peak_swing(g, t_ramp, 4.0)
    res = g.call("resync", Trigger.Request())
    assert not res.success and ("moves" in res.message or "swings" in res.message), res.message
    # ~/damp: the damping law brings the load to rest around where the trolley stands
    t_damp = g.t_ns
    res = g.call("damp", Trigger.Request())
    assert res.success, res.message
    g.run_until(lambda: "damped: the load is at rest" in sup.reason, 120.0)
    damp_s = (g.t_ns - t_damp) * 1e-9
    _, y_d, _ = g.states(t_damp)
    print(f"\nswing-aware stop at {v_sa:.2f} m/s: at zero in {(t_zero1 - t_sa) * 1e-9:.2f} s, peak swing "
          f"{math.degrees(phi_sa):.1f} deg, residual {math.degrees(residual):.2f} deg, trolley travelled "
          f"{abs(y[-1, 0] - y[0, 0]):.2f} m\nramp stop at {v_ramp:.2f} m/s: at zero in {(t_zero - t_ramp) * 1e-9:.2f} s, "
          f"peak swing {math.degrees(phi_ramp):.1f} deg; ~/damp: at rest after {damp_s:.1f} s, trolley within "
          f"{np.ptp(y_d[:, 0]):.2f} m")
    assert v_ramp > 2.0 and v_sa > 2.0, (v_ramp, v_sa)
    assert phi_sa < LIM.phi[1] and residual < math.radians(0.5), (phi_sa, residual)
    assert np.all((y[:, 0] > LIM.s[0]) & (y[:, 0] < LIM.s[1]))
    assert phi_ramp > LIM.phi[1], phi_ramp                  # reproduced: the ramp swings beyond phi_max
    assert damp_s < 30.0, damp_s                            # (the tracking LQR took 63 s)
    res = g.call("resync", Trigger.Request())
    assert res.success, res.message
    g.run(0.05)
    assert g.call("enable", SetBool.Request(data=True)).success
    assert_commands_safe(g.cmds)


def test_limits_that_differ_between_nodes_are_refused(ros):  # noqa: F811
    """Case 8: with the controller's limits.ds_max at 0.3 m/s and the generator's at 3 m/s, 239 commands
    saturated and the load ended 7.75 m off with no fault. Now the generator refuses the plan and the controller
    refuses to track while they differ; a run-time change that would make them differ is refused."""
    g = CraneGraph(ros, crane_sim=FAST_TIMEOUT, feedback_controller={"limits.ds_max": 0.3})
    g.run_until(lambda: "feedback_controller" in g.gen.board.others and "crane_sim" in g.ctl.board.others, 10.0)
    g.run(0.3)
    n0 = g.goal(13.0, 5.0)
    text = g.wait_event("refused", n0, 20.0)
    assert "limits inconsistent across nodes" in text and "limits.ds_max = 3 > feedback_controller's 0.3" in text
    # not tracking: its autostart was refused, or (autostarted before it knew the generator's limits) it stopped
    # as soon as it knew them (feedback_supervisor.set_limits_conflict)
    sup = g.ctl.supervisor
    assert sup.state == "stopped" and sup.counts["limits_conflict_stops"] in (0, 1), (sup.state, sup.reason)
    res = g.call("enable", SetBool.Request(data=True))
    assert not res.success and "limits inconsistent" in res.message, res.message
    # the generator may narrow its limits to the controller's; widening them again beyond is refused
    (res,) = g.gen.set_parameters([Parameter("limits.ds_max", value=0.3)])
    assert res.successful, res.reason
    (res,) = g.gen.set_parameters([Parameter("limits.ds_max", value=1.0)])
    assert not res.successful and "wider than another node's" in res.reason, res.reason
    (res,) = g.ctl.set_parameters([Parameter("limits.ds_max", value=0.2)])   # narrower than the generator's
    assert not res.successful and "inconsistent" in res.reason, res.reason
    g.run(0.3)
    assert g.call("enable", SetBool.Request(data=True)).success
    n0 = g.goal(13.0, 5.0)
    g.wait_event("accepted", n0, 20.0)
    g.wait_event("finished", n0, 60.0)
    peak = max(abs(u[0]) for u in g.cmds)
    print(f"\nlimits: {text}; with both at 0.3 m/s the goal ran, peak trolley command {peak:.3f} m/s")
    assert peak <= 0.3 + 1e-9 and g.ctl.supervisor.counts["saturation_stops"] == 0


def test_a_crane_that_cannot_follow_its_plan_is_stopped_by_the_tracking_error_supervision(ros):  # noqa: F811
    """Case 8: drives that differ from their data sheet (the trolley's time constant 0.6 s instead of 30 ms). The
    estimate, predicted with the modelled drive, and the plan part; beyond supervision.max_tracking_error (0.25 m)
    the controller stops, with the reason, instead of tracking on. Measured: the stop 1.3 s into paper1, the true
    load then 9 mm off its plan - the 0.25 m are the estimate's error (its swing is predicted with a drive 20x faster
    than the real one), which the controller cannot tell from a load that falls behind; a stop is the safe answer to
    both. Since the estimator trusts its drive model (issue 11: small white drive accelerations), its s, l
    innovations can leave the outlier gate first: it re-initialises with the swing unknown and the controller stops
    for the unverified swing instead - as safe, with that reason. (The supervisor's own tests drive a true tracking
    error and a saturation into it.) The estimator here uses the modelled time constants (process_noise.tau_rate 0);
    the default tracks them and then follows this crane (the next test)."""
    g = CraneGraph(ros, crane_sim={**FAST_TIMEOUT, "plant.tau_s": 0.6}, swing_estimator={"process_noise.tau_rate": 0.0})
    t0 = g.start("paper1")
    sup = g.ctl.supervisor
    g.run_until(lambda: sup.state != "tracking", 60.0)
    t_stop = g.t_ns
    err_stop = g.load_errors(t0, t_stop)
    check_stop(g, t_stop, 1.0)
    print(f"\ntrolley 20x slower than modelled: stopped at {(t_stop - t0) * 1e-9:.2f} s of paper1 ({sup.reason}); true "
          f"load error {1e3 * err_stop.max():.0f} mm when it stopped")
    stops = sup.counts["tracking_error_stops"] + sup.counts["swing_unknown_stops"]
    assert sup.reason.startswith("supervision: the ") and stops == 1 and sup.faulted, sup.reason
    if sup.counts["swing_unknown_stops"]:
        assert g.est.runtime.counts["outlier_reinits"] >= 1   # the estimator said why
    assert (t_stop - t0) * 1e-9 < 10.0 and err_stop.max() < 0.25, err_stop.max()   # stopped before the true error
    assert_commands_safe(g.cmds)


def test_the_estimator_learns_a_drive_that_differs_from_its_data_sheet_and_the_crane_follows_its_plan(ros):  # noqa: F811
    """Issue 11: the same trolley, 20 times slower than modelled, with the estimator's default tracking of the drives'
    time constants (process_noise.tau_rate): it identifies the drive during the motion, the estimate stays with the
    load, and paper1 runs to its end without a stop. Offline the same case: true load error at most 97 mm, the
    trolley's time constant estimated 0.578 s (0.6 s true; with the modelled one the loop went 0.52 m off)."""
    g = CraneGraph(ros, crane_sim={**FAST_TIMEOUT, "plant.tau_s": 0.6})
    t0 = g.start("paper1")
    sup = g.ctl.supervisor
    g.run_until(lambda: g.t_ns - t0 > 11_000_000_000 or sup.state != "tracking", 60.0)
    err = g.load_errors(t0, g.t_ns)
    tau_s = g.est.estimator.time_constants[0]
    print(f"\ntrolley 20x slower, tracked: {sup.state} after {(g.t_ns - t0) * 1e-9:.1f} s, true load error at most "
          f"{1e3 * err.max():.0f} mm, estimated tau_s {tau_s:.3f} s")
    assert sup.state == "tracking" and not sup.faulted, sup.reason
    assert err.max() < 0.2 and abs(tau_s / 0.6 - 1.0) < 0.2, (err.max(), tau_s)
    assert_commands_safe(g.cmds)


def test_the_smc_takes_the_drive_the_estimator_learnt(ros):  # noqa: F811
    """Issue 11: the SMC's law holds a drive model; with the trolley and hoist 1.5 times slower than modelled the
    estimator publishes the time constants it identified (/crane/drive_estimate) and the controller's SMC uses
    them with drives.use_estimate (offline: 15.5 -> 3.7 mm RMS on paper1). The graph runs paper1 to its end and the
    law's drive model ends within 10 % of the true trolley's (0.0451 s for 0.045 s). True load error measured:
    7.7-10.3 mm in 60 runs, quiet and under CPU load (with the model's drives 150 mm). The 85-107 mm it sometimes
    had on a busy machine were the lockstep's, not the SMC's (test_a_busy_graph_does_not_put_the_lockstep_a_period_
    behind)."""
    g = CraneGraph(ros, crane_sim={**FAST_TIMEOUT, "plant.tau_s": 0.045, "plant.tau_l": 0.03},
                   feedback_controller={"mode": "smc", "drives.use_estimate": True})
    t0 = g.start("paper1")
    sup = g.ctl.supervisor
    g.run_until(lambda: g.t_ns - t0 > 11_000_000_000 or sup.state != "tracking", 60.0)
    err = g.load_errors(t0, g.t_ns)
    model = sup.law.drive_time_constants
    print(f"\nSMC, drives x1.5: {sup.state}, true load error at most {1e3 * err.max():.1f} mm, drive model "
          f"{model[0]:.4f} / {model[1]:.4f} s, {g.ctl.diag.counters['drive_estimates']} drive estimates, "
          f"{g.sim.runtime.counts['missed_steps']} missed steps")
    assert sup.state == "tracking" and not sup.faulted, sup.reason
    assert abs(model[0] / 0.045 - 1.0) < 0.1 and g.ctl.diag.counters["drive_estimates"] > 1000
    assert err.max() < 0.025, err.max()
    assert_commands_safe(g.cmds)


def test_a_busy_graph_does_not_put_the_lockstep_a_period_behind(ros):  # noqa: F811
    """Sim time, the whole process stalled 60 ms now and then (as on a busy machine; seeded): crane_sim's lockstep
    times out, steps with the held command, and the late answer to the state it stepped past arrives after the new
    state. Taken for the new state's answer it put the loop a period behind for the rest of the run: the SMC (its
    drive inverse assumes its command holds from the state it saw) ended 117-140 mm off trajectory 1 in four runs,
    against 3-5 mm unstalled; the LQR barely noticed (2.6 mm). crane_sim now resyncs after a missed step (the newer
    answer replaces the late one, crane_sim.runtime): 10.7-11.5 mm with 36-47 missed steps, the rest the held
    commands' cost."""
    import random
    import time
    rng = random.Random(7)
    g = CraneGraph(ros, crane_sim=FAST_TIMEOUT, feedback_controller={"mode": "smc"})
    t0 = g.start("paper1")
    sup, counts = g.ctl.supervisor, g.sim.runtime.counts

    def done() -> bool:
        if rng.random() < 0.002:
            time.sleep(0.06)   # the test thread spins the graph: every node stalls, the lockstep's wall clock runs
        return g.t_ns - t0 > 11_000_000_000 or sup.state != "tracking"
    g.run_until(done, 90.0)
    err = g.load_errors(t0, g.t_ns)
    print(f"\nstalled SMC graph: {counts['missed_steps']} missed steps, {counts.get('resync_steps')} resync steps, "
          f"{counts.get('replaced_answers')} late answers replaced; true load error at most {1e3 * err.max():.1f} mm")
    assert sup.state == "tracking" and not sup.faulted, sup.reason
    assert counts["missed_steps"] >= 5, counts   # the stalls did time the lockstep out
    assert err.max() < 0.03, err.max()
    assert counts["replaced_answers"] >= 1, counts   # ... and late answers came after the new state
    assert_commands_safe(g.cmds)
