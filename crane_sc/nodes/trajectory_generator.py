"""trajectory_generator node: goals and trajectory requests in, the desired load trajectory out at ``rate_hz``.

Publishes /crane/reference (crane_sc.interfaces: 3 samples z_d(t_k), z_d(t_k + dt), z_d(t_k + 2 dt)) on an exact
grid t_k = origin + k dt of the node clock (so under use_sim_time the timer and the stamps follow /clock), and
/crane/plan_status. At rest it streams the rest reference at the current position.

Planning (crane_sc.nodes.reference_planner) runs in a process of its own (crane_sc.nodes.planning_worker) at
low priority, so that a min-time search never delays the 100 Hz stream (in a thread it held the GIL and starved
the tick). A tick that is late anyway (a busy machine) publishes the samples of the periods it missed first, up
to ``max_catch_up``, so that the stream has no gap in its stamps. While the reference is at rest, a new plan starts at the first tick after planning is done.
While moving, the plan starts at a fixed grid time t_s = next tick + ``planning.lead_time``, from the desired
state z_d(t_s) of the running plan, so the reference stays C4; if planning takes longer than the lead time the
goal is refused (raise the lead time). A newer goal supersedes a plan still being computed.

Outcome: when the reference reaches the end of a plan, the load position of the latest state estimate (Eq. 50)
decides the event on /crane/plan_status: ``finished`` within ``planning.goal_tolerance`` of the goal, else
``failed`` with where the load is (the crane stood still, stopped short or was stopped). Goals closer to a rail
or rope end than the controller's travel margin (crane_sc.core.params.TRAVEL_MARGIN) are refused: the trolley
cannot reach them. Plans are refused while another node's ``limits.*`` are tighter than this node's
(crane_sc.nodes.limits_sync).

Re-synchronisation (std_srvs/Trigger ``~/resync``): after a stop the crane is at rest somewhere off the plan.
The service drops every plan and holds the reference at rest where the crane's load is now (from
/crane/state_estimate, Eq. 50), so that tracking resumes from the current state and a new goal is planned from
there - never by jumping back onto the old reference. Refused with a reason when the estimate is stale or the
load is still moving or swinging (a turning point of the swing is no rest), or the estimate's swing is unknown
(its std above ``resync.max_swing_std``: feedback_controller ``~/damp`` resolves it). Estimates stamped more than
``resync.estimate_timeout`` away from the clock are dropped (counted as invalid messages).
"""
from __future__ import annotations

import math
import sys
import threading
import time

from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ..core.model import load_state, output
from .base import CraneNode
from .conversions import MessageError, estimate_from_msg, estimate_std_from_msg, point_from_msg, reference_msg
from .diagnostics import ERROR, NodeDiagnostics
from .limits_sync import LimitsBoard, limit_values
from .generator_params import SPECS, planning_options, validate
from .parameters import NodeParameters, crane_params, dt_ns, limits
from .planning_worker import PlannerCrashed, PlanningWorker
from .qos import publisher_qos, subscription_qos
from .reference_planner import ReferencePlanner, goal_range_reason, is_at_rest, plan_job
from .runner import run_node

__all__ = ["TrajectoryGenerator", "SPECS", "main"]

_COUNTERS = ("published", "goals", "requests", "invalid_messages", "accepted", "refused", "superseded", "finished",
             "failed",
             "duplicate_ticks", "missed_ticks", "caught_up_ticks", "clock_jumps", "resyncs", "planner_crashes")


class TrajectoryGenerator(CraneNode):
    """/crane/goal, /crane/trajectory_request -> /crane/reference (``rate_hz``), /crane/plan_status."""

    def __init__(self, **node_kwargs):
        super().__init__("trajectory_generator", **node_kwargs)
        self.board = None
        self.params = NodeParameters(self, SPECS, validate=self._check, on_change=self._on_params)
        v = self.params.values
        self.dt_ns = dt_ns(v)
        self.dt = self.dt_ns * 1e-9
        # first: the planning process starts at normal priority, before run_node may raise this one's
        self.worker = PlanningWorker()
        self._closing = False
        self._on_params(v)
        self.planner = ReferencePlanner((v["initial_load.x"], v["initial_load.z"]))
        self._lock = threading.RLock()     # k_last, generation, planner installs, counters, status publishing
        self._k_last = None
        self._generation = 0
        self._plan_id = 0
        self.last_status = ""

        self.pub_ref = self.create_publisher(JointTrajectory, v["topics.reference"], publisher_qos("reference"))
        self.pub_status = self.create_publisher(String, v["topics.plan_status"], publisher_qos("plan_status"))
        self.create_subscription(PointStamped, v["topics.goal"], self._on_goal, subscription_qos("goal"))
        self.create_subscription(String, v["topics.trajectory_request"], self._on_request,
                                 subscription_qos("trajectory_request"))
        self._latest_estimate = None   # (arrival clock ns, y, v, std) of the latest valid state estimate
        self.board = LimitsBoard(self, v["topics.limits"], limit_values(v))
        self.create_subscription(JointState, v["topics.state_estimate"], self._on_estimate,
                                 subscription_qos("state_estimate"))
        self.create_service(Trigger, "~/resync", self._on_resync)
        self.diag = NodeDiagnostics(self, v["topics.diagnostics"], _COUNTERS, v["diagnostics.period"],
                                    extra=self._diag_extra)
        self.tick_monitor = self.diag.loop("tick", self.dt)
        self.planning_time = self.diag.stats("planning time [s]", size=64)
        self._origin_ns = self.get_clock().now().nanoseconds
        self.timer = self.create_timer(self.dt, self._tick)
        self.get_logger().info(f"streaming {v['topics.reference']} every {self.dt * 1e3:g} ms, at rest at "
                               f"({v['initial_load.x']:g}, {v['initial_load.z']:g}) m")

    def _check(self, v: dict) -> None:
        validate(v)
        if self.board is not None:
            wider = self.board.wider_than_others(limit_values(v))
            if wider and wider != self.board.wider_than_others(limit_values(self.params.values)):
                raise ValueError("limits wider than another node's (plans would not be feasible there): "
                                 + "; ".join(wider))

    def _on_params(self, changed: dict) -> None:
        v = self.params.values
        self.crane, self.limits, self.options = crane_params(v), limits(v), planning_options(v)
        self.lead_ticks = max(2, math.ceil(v["planning.lead_time"] / self.dt - 1e-9))
        if self.board is not None and any(k.startswith("limits.") for k in changed):
            self.board.publish(limit_values(v))

    # ------------------------------------------------------------------------------------------ loop
    def _tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        if now == 0:
            return   # use_sim_time and no /clock yet
        with self.tick_monitor.at(now):
            k = (now - self._origin_ns) // self.dt_ns
            with self._lock:
                if self._k_last is not None:
                    if k == self._k_last:
                        self.diag.count("duplicate_ticks")
                        return
                    if k < self._k_last:   # clock went back (sim restarted): keep z_d continuous in plan time
                        self.planner.shift((k - self._k_last - 1) * self.dt_ns)
                        self._generation += 1   # a plan being computed refers to the old time line
                        self.diag.count("clock_jumps")
                        self.get_logger().warn("clock jumped back; plan shifted to continue smoothly",
                                               throttle_duration_sec=1.0)
                    elif k > self._k_last + 1:
                        missed = k - self._k_last - 1
                        caught = min(missed, self.params["max_catch_up"])
                        self.diag.count("missed_ticks", missed - caught)
                        self.diag.count("caught_up_ticks", caught)
                        for j in range(k - caught, k):   # late: the periods missed first, in order
                            self._publish_tick(j)
                self._k_last = k
                self._publish_tick(k)

    def _publish_tick(self, k: int) -> None:
        """Publish the reference of grid period k (under the lock)."""
        t_ns = self._origin_ns + k * self.dt_ns
        finished = self.planner.advance(t_ns)
        samples = self.planner.samples(t_ns, self.dt_ns, 3)
        for pid in finished:
            self._outcome(pid, samples[0][0], t_ns)
        self.pub_ref.publish(reference_msg(t_ns, self.dt_ns, samples))
        self.diag.count("published")

    def _outcome(self, pid: int, goal, t_ns: int) -> None:
        """The reference reached the end of plan ``pid``: finished if the estimated load is at the goal, else
        failed (issue 10, case 13: a plan used to be reported finished while the crane stood still)."""
        goal_text = "({:.3f}, {:.3f}) m".format(*goal)
        est = self._latest_estimate
        if est is None or t_ns - est[0] > self.params["resync.estimate_timeout"] * 1e9:
            self.diag.count("failed")
            self._status("failed", pid, f"the reference is at rest at {goal_text}, but there is no recent state "
                                        "estimate to tell where the load is")
            return
        x2, z2 = output(est[1])
        off = math.hypot(x2 - goal[0], z2 - goal[1])
        where = f"load at ({x2:.3f}, {z2:.3f}) m, {1e3 * off:.0f} mm from the goal {goal_text} (estimate)"
        if off <= self.params["planning.goal_tolerance"]:
            self.diag.count("finished")
            self._status("finished", pid, f"at rest at {goal_text}; {where}")
        else:
            self.diag.count("failed")
            self._status("failed", pid, f"the reference reached {goal_text} but the crane did not follow: {where}")

    # ----------------------------------------------------------------------------------- goals, requests
    def _on_goal(self, msg: PointStamped) -> None:
        self.diag.count("goals")
        if self._no_clock():
            return
        try:
            _, goal = point_from_msg(msg)
        except MessageError as exc:
            self.diag.count("invalid_messages")
            self._refuse(self._new_id(), f"invalid goal dropped: {exc}")
            return
        pid = self._new_id()
        reason = goal_range_reason(goal, self.limits)
        if reason:
            self._refuse(pid, reason)
            return
        self._schedule(pid, f"goal ({goal[0]:.3f}, {goal[1]:.3f}) m", ("goal", goal), need_rest=False)

    def _on_request(self, msg: String) -> None:
        self.diag.count("requests")
        if self._no_clock():
            return
        text = str(msg.data)
        self._schedule(self._new_id(), f"request {text.strip()!r}", ("request", text), need_rest=True)

    def _on_estimate(self, msg: JointState) -> None:
        now = self.get_clock().now().nanoseconds
        try:
            t, y, v = estimate_from_msg(msg)
            std = estimate_std_from_msg(msg)
            if abs(now - t) > self.params["resync.estimate_timeout"] * 1e9:
                raise MessageError("timing", "stamp too far from the clock")
            if not y[1] > 0.0:   # the resync's load position and swing need a rope
                raise MessageError("range", f"rope length {y[1]!r} m is not positive")
        except MessageError:   # a stale or future estimate must not decide where to resync
            self.diag.count("invalid_messages")
            return
        self._latest_estimate = (min(now, t), y, v, std)   # derived only when ~/resync asks (_estimate)

    @property
    def _estimate(self):
        """(arrival clock ns, load (x, z) in m (Eq. 50), load speed in m/s, peak load speed of the swing in m/s)
        of the latest valid state estimate, or None; derived on demand (~/resync is rare, estimates are not)."""
        if self._latest_estimate is None:
            return None
        arrival, y, v, _ = self._latest_estimate
        x2, z2, dx2, dz2 = load_state(y, v)
        # peak load speed of the swing (pendulum of length l, omega = sqrt(g / l)): at a turning point of the
        # swing the load stands still for an instant, far from where it will hang at rest
        omega = math.sqrt(self.crane.g / y[1])
        swing = y[1] * math.hypot(omega * y[2], v[2])
        return arrival, (x2, z2), math.hypot(dx2, dz2), swing

    def _on_resync(self, _request, response):
        v = self.params.values
        est, now = self._estimate, self.get_clock().now().nanoseconds
        outside = None if est is None else goal_range_reason(est[1], self.limits)
        if est is None or now - est[0] > v["resync.estimate_timeout"] * 1e9:
            response.success, response.message = False, "no recent state estimate: cannot tell where the load is"
        elif est[2] > v["resync.max_speed"]:
            response.success = False
            response.message = f"the load still moves at {est[2]:.3f} m/s; stop the crane first"
        elif est[3] > v["resync.max_speed"]:
            response.success = False
            response.message = (f"the load swings (peak speed {est[3]:.3f} m/s); wait until the swing is damped "
                                "(feedback_controller stop.damp_swing)")
        elif self._latest_estimate[3] is not None and self._latest_estimate[3][2] > v["resync.max_swing_std"]:
            response.success = False
            response.message = (f"the swing is unknown (estimate std {self._latest_estimate[3][2]:.3g} rad): "
                                "feedback_controller ~/damp resolves it with a small trolley motion")
        elif outside:
            response.success, response.message = False, "load outside the workspace: " + outside
        else:
            with self._lock:
                self._generation += 1   # plans being computed refer to the old reference
                self.planner.hold(est[1])
                self.diag.count("resyncs")
                pid = self._new_id()
                self._status("accepted", pid, "resync: at rest at ({:.3f}, {:.3f}) m".format(*est[1]))
            response.success, response.message = True, "holding at ({:.3f}, {:.3f}) m".format(*est[1])
        if not response.success:
            self._refuse(self._new_id(), "resync: " + response.message)
        return response

    def _no_clock(self) -> bool:
        if self.get_clock().now().nanoseconds != 0:
            return False
        self._refuse(self._new_id(), "no time yet (use_sim_time is set and no /clock was received)")
        return True

    def _new_id(self) -> int:
        self._plan_id += 1
        return self._plan_id

    def _schedule(self, pid: int, what: str, job: tuple, need_rest: bool) -> None:
        """Plan ``job`` = (kind, goal or request text) of plan_job in the planning process."""
        wider = self.board.wider_than_others(limit_values(self.params.values))
        if wider:
            self._refuse(pid, f"{what}: limits inconsistent across nodes (set limits.* equal on every node, "
                              "the /** section of the parameters file): " + "; ".join(wider))
            return
        with self._lock:
            k_next = self._next_tick()
            t_probe = self._origin_ns + k_next * self.dt_ns
            idle = not self.planner.busy(t_probe) and is_at_rest(self.planner.sample(t_probe))
            if need_rest and not idle:
                self._refuse(pid, f"{what}: a plan is running; wait until it finishes or send a /crane/goal")
                return
            # at rest the plan does not depend on its start time (start when ready); moving, it must start
            # at a fixed time from the state there
            t_start = None if idle else self._origin_ns + (k_next + self.lead_ticks) * self.dt_ns
            initial = self.planner.sample(t_probe if idle else t_start)
            self._generation += 1
            self._status("planning", pid, what)
            generation, t_submit = self._generation, time.perf_counter()
            fut = self.worker.submit(plan_job, job[0], job[1], initial, self.crane, self.limits, self.options,
                                     self.dt)
            fut.add_done_callback(lambda f: self._finish_plan(generation, pid, what, f, t_start, t_submit))

    def _next_tick(self) -> int:
        if self._k_last is not None:
            return self._k_last + 1
        return (self.get_clock().now().nanoseconds - self._origin_ns) // self.dt_ns + 1

    def _finish_plan(self, generation, pid, what, fut, t_start, t_submit) -> None:
        """The planning process answered (runs in the worker pool's thread): install the plan if it is still
        wanted and still in time."""
        elapsed = time.perf_counter() - t_submit   # wall time: what the lead time must cover
        if self._closing:
            return
        try:
            plan, error, _ = fut.result()
        except PlannerCrashed as exc:
            plan, error = None, str(exc)
            self.diag.count("planner_crashes")
        except Exception as exc:  # noqa: BLE001 - a transport failure must refuse the goal, not kill the thread
            plan, error = None, f"planner error: {exc!r}"
        with self._lock:
            self.planning_time.add(elapsed)
            if generation != self._generation:
                self.diag.count("superseded")
                self._status("superseded", pid, f"{what}: a newer goal arrived first")
                return
            if error is not None:
                self._refuse(pid, f"{what}: {error}")
                return
            k_next = self._next_tick()
            if t_start is None:
                t_start = self._origin_ns + (k_next + 1) * self.dt_ns
            elif self._origin_ns + (k_next + 1) * self.dt_ns > t_start:
                late = (self._origin_ns + (k_next + 1) * self.dt_ns - t_start) * 1e-9
                self._refuse(pid, f"{what}: planning took {elapsed:.3f} s of wall time and missed the planned "
                                  f"start by {late:.3f} s of node time (raise planning.lead_time)")
                return
            plan.plan_id = pid
            self.planner.install(plan, t_start)
            self.diag.count("accepted")
            self._status("accepted", pid, f"{plan.description}; starts at t = {t_start * 1e-9:.3f} s "
                                          f"(planned in {elapsed * 1e3:.0f} ms)")

    def _refuse(self, pid: int, reason: str) -> None:
        with self._lock:
            self.diag.count("refused")
            self._status("refused", pid, reason)
        self.get_logger().warn(f"refused {pid}: {reason}", throttle_duration_sec=1.0)

    def _status(self, event: str, pid: int, text: str) -> None:
        with self._lock:
            self.last_status = f"{event} {pid}: {text}"
            self.pub_status.publish(String(data=self.last_status))
        if event in ("accepted", "finished"):
            self.get_logger().info(self.last_status)

    def _diag_extra(self):
        now = self.get_clock().now().nanoseconds
        ref = self.planner.sample(now)
        moving = self.planner.busy(now)
        self.diag.status(self.diag.level, ("moving" if moving else "at rest") +
                         " at ({:.3f}, {:.3f}) m".format(*ref[0]))
        wider = self.board.wider_than_others(limit_values(self.params.values))
        if wider:
            self.diag.status(ERROR, "limits inconsistent across nodes: " + "; ".join(wider))
        return [("last plan status", self.last_status), ("dt [s]", f"{self.dt:g}"),
                ("nodes compared for limits", ", ".join(sorted(self.board.others)) or "none")]

    def destroy_node(self):
        self._closing = True
        self.worker.shutdown()
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(TrajectoryGenerator, args)


if __name__ == "__main__":
    sys.exit(main())
