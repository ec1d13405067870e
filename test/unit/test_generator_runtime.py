"""crane_sc.nodes.generator_runtime.GeneratorRuntime without ROS: the reference grid, plans in and out, outcomes."""
from crane_sc.core.records import Estimate
from crane_sc.nodes.generator_params import SPECS
from crane_sc.nodes.generator_runtime import GeneratorRuntime
from crane_sc.nodes.parameters import spec_values
from crane_sc.nodes.reference_planner import is_at_rest, plan_job

DT = 10_000_000
MS = 1_000_000
T0 = 5_000_000_000


def _runtime(**values):
    return GeneratorRuntime(spec_values(SPECS, values, "trajectory_generator"), DT, T0)


def _plan(rt, now, kind, what, need_rest=True):
    pid = rt.new_id()
    prepared = rt.schedule(now, pid, what if kind == "request" else str(what), need_rest)
    if prepared is None:
        return pid, None
    initial, t_start, gen = prepared
    plan, error, _ = plan_job(kind, what, initial, rt.crane, rt.limits, rt.options, DT * 1e-9)
    return pid, rt.install(now, pid, str(what), plan, error, t_start, gen)


def test_grid_catch_up_duplicates_and_a_clock_that_goes_back():
    rt = _runtime(max_catch_up=2)
    assert [r.t_ns for r in rt.on_tick(T0 + 3 * MS)] == [T0]
    assert rt.on_tick(T0 + 5 * MS) == [] and rt.counts["duplicate_ticks"] == 1
    assert [r.t_ns for r in rt.on_tick(T0 + 50 * MS)] == [T0 + 30 * MS, T0 + 40 * MS, T0 + 50 * MS]
    assert rt.counts["missed_ticks"] == 2 and rt.counts["caught_up_ticks"] == 2
    samples = rt.on_tick(T0 + 60 * MS)[0].points
    assert samples.shape == (3, 5, 2) and is_at_rest(samples[0]) and tuple(samples[0][0]) == (15.0, 4.0)
    assert [r.t_ns for r in rt.on_tick(T0 + 20 * MS)] == [T0 + 20 * MS] and rt.counts["clock_jumps"] == 1



def test_a_plan_at_rest_starts_the_period_after_the_next_and_a_request_needs_rest():
    rt = _runtime()
    rt.on_tick(T0)
    pid, start = _plan(rt, T0 + 1 * MS, "request", "paper1")
    assert start == T0 + 2 * DT and rt.planner.busy(T0 + 3 * DT)
    assert rt.drain_statuses()[-1][0] == "accepted" and rt.counts["accepted"] == 1
    for k in range(1, 40):
        rt.on_tick(T0 + k * DT)
    pid2, start2 = _plan(rt, T0 + 39 * DT, "request", "paper1")
    assert start2 is None and "a plan is running" in rt.last_status and rt.counts["refused"] == 1
    # a goal while moving re-plans a planning budget ahead (planning.lead_time 0.3 s: 30 periods)
    pid3, start3 = _plan(rt, T0 + 39 * DT, "goal", (12.0, 6.0), need_rest=False)
    assert start3 == T0 + (40 + 30) * DT, rt.last_status


def test_a_late_plan_a_superseded_one_and_the_outcomes():
    rt = _runtime()
    rt.on_tick(T0)
    for k in range(1, 3):
        rt.on_tick(T0 + k * DT)
    pid = rt.new_id()
    initial, t_start, gen = rt.schedule(T0 + 2 * DT, pid, "goal", need_rest=False)
    newer = rt.new_id()
    rt.schedule(T0 + 2 * DT, newer, "goal 2", need_rest=False)   # a newer goal supersedes the first
    plan, error, _ = plan_job("goal", (14.0, 4.5), initial, rt.crane, rt.limits, rt.options, DT * 1e-9)
    assert rt.install(T0 + 2 * DT, pid, "goal", plan, error, t_start, gen) is None
    assert rt.counts["superseded"] == 1
    # the reference reaches the end of a plan: failed without an estimate, finished with one at the goal
    pid, start = _plan(rt, T0 + 2 * DT, "goal", (14.0, 4.5), need_rest=False)
    end = start + int(round(rt.planner._segments[-1].traj.tf * 1e9))
    k_end = (end - T0) // DT
    for k in range(3, k_end + 2):
        rt.on_tick(T0 + k * DT)
    events = [(e, p) for e, p, _ in rt.drain_statuses()]
    assert ("failed", pid) in events and "no recent state estimate" in rt.last_status
    pid, start = _plan(rt, T0 + (k_end + 1) * DT, "goal", (13.0, 4.5), need_rest=False)
    end = start + int(round(rt.planner._segments[-1].traj.tf * 1e9))
    for k in range(k_end + 2, (end - T0) // DT + 2):
        now = T0 + k * DT
        rt.on_estimate(now, Estimate(now, (13.0, 4.5, 0.0), (0.0, 0.0, 0.0), (1e-4, 1e-4, 1e-3)))
        rt.on_tick(now)
    assert rt.drain_statuses()[-1][:2] == ("finished", pid) and rt.counts["finished"] == 1


def test_resync_only_at_rest_with_a_known_swing():
    rt = _runtime()
    rt.on_tick(T0)
    assert rt.resync(T0) == (False, "no recent state estimate: cannot tell where the load is")
    rt.on_estimate(T0, Estimate(T0, (12.0, 5.0, 0.0), (0.1, 0.0, 0.0), (1e-4, 1e-4, 1e-3)))
    assert "still moves" in rt.resync(T0)[1]
    rt.on_estimate(T0, Estimate(T0, (12.0, 5.0, 0.0), (0.0, 0.0, 0.0), (1e-4, 1e-4, 0.05)))
    assert "swing is unknown" in rt.resync(T0)[1]
    rt.on_estimate(T0, Estimate(T0, (12.0, 5.0, 0.0), (0.0, 0.0, 0.0), (1e-4, 1e-4, 1e-3)))
    assert rt.resync(T0) == (True, "holding at (12.000, 5.000) m") and rt.counts["resyncs"] == 1
    assert rt.counts["accepted"] == 0   # (a resync is no plan)
    stale = Estimate(T0, (12.0, 5.0, 0.0), (0.0,) * 3, None)
    assert rt.on_estimate(T0 + 10**9, stale) == "stamp too far from the clock"


def test_a_plan_waits_for_a_controller_that_does_not_track_and_is_refused_if_it_never_does():
    """Issue 14: a plan sent before ~/enable was accepted, streamed and reported while the crane stood still. With
    the controller's state known (/crane/controller_state) a goal or request waits while the controller does not
    track - up to planning.hold_time, for an ~/enable whose state is still on its way - then is refused with the
    reason; a newer one supersedes a waiting one; an armed controller (autostart) or an unknown one (none of
    crane_sc's) does not hold anything."""
    rt = _runtime(**{"planning.hold_time": 1.0})
    rt.on_tick(T0)
    assert rt.admit(T0, 1, "request 'paper1'", ("request", "paper1"), True)          # no controller state yet
    rt.on_controller_state(T0, "stopped: disabled (waiting for ~/enable)")
    assert not rt.admit(T0, 2, "request 'paper1'", ("request", "paper1"), True)
    assert rt.drain_statuses()[-1] == ("waiting", 2, "request 'paper1': the controller does not track (stopped: "
                                       "disabled (waiting for ~/enable)); it is planned once it tracks "
                                       "(~/enable), refused after 1 s")
    assert rt.release(T0 + 500 * MS) is None
    assert not rt.admit(T0 + 500 * MS, 3, "goal (12.000, 6.000) m", ("goal", (12.0, 6.0)), False)
    assert ("superseded", 2, "request 'paper1': a newer goal or request arrived first") in rt.drain_statuses()
    rt.on_controller_state(T0 + 600 * MS, "tracking: ~/enable")
    assert rt.release(T0 + 610 * MS) == (3, "goal (12.000, 6.000) m", ("goal", (12.0, 6.0)), False)
    assert rt.release(T0 + 620 * MS) is None
    # never tracking: refused when the hold time is over, with the controller's reason
    rt.on_controller_state(T0 + 700 * MS, "stopped: watchdog: state estimate older than 0.1 s")
    assert not rt.admit(T0 + 700 * MS, 4, "request 'paper2'", ("request", "paper2"), True)
    assert rt.release(T0 + 1600 * MS) is None and rt.release(T0 + 1800 * MS) is None
    event, pid, text = rt.drain_statuses()[-1]
    assert (event, pid) == ("refused", 4) and "the controller did not track within 1 s" in text \
        and "watchdog" in text and rt.counts["refused"] == 1
    rt.on_controller_state(T0 + 2000 * MS, "armed: autostart")
    assert rt.admit(T0 + 2000 * MS, 5, "request 'paper1'", ("request", "paper1"), True)


def test_a_plan_the_controller_stops_in_fails_at_once_and_only_once():
    """The controller stops while a plan runs (a fault, ~/stop): the plan is reported failed at once with the
    controller's reason (it used to be reported at its end, from where the estimate put the load)."""
    rt = _runtime()
    rt.on_controller_state(T0, "tracking: ~/enable")
    rt.on_tick(T0)
    pid, start = _plan(rt, T0 + MS, "request", "paper1")
    for k in range(1, 200):
        rt.on_tick(T0 + k * DT)
    rt.drain_statuses()
    rt.on_controller_state(T0 + 200 * DT, "stopping: watchdog: state estimate older than 0.1 s; swing-aware stop")
    assert rt.drain_statuses() == [("failed", pid, "the controller stopped while the plan ran (stopping: watchdog: "
                                                    "state estimate older than 0.1 s; swing-aware stop)")]
    rt.on_controller_state(T0 + 201 * DT, "stopped: watchdog: state estimate older than 0.1 s")
    for k in range(200, 1200):   # to the plan's end (10 s): no second outcome
        rt.on_tick(T0 + k * DT)
    assert not any(e in ("finished", "failed") for e, _, _ in rt.drain_statuses()) and rt.counts["failed"] == 1
