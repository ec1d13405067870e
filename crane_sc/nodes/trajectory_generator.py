"""trajectory_generator node: goals and trajectory requests in, the desired load trajectory out at ``rate_hz``.

Publishes /crane/reference (crane_sc.interfaces: 3 samples z_d(t_k), z_d(t_k + dt), z_d(t_k + 2 dt)) on an exact
grid t_k = origin + k dt of the node clock (so under use_sim_time the timer and the stamps follow /clock), and
/crane/plan_status. At rest it streams the rest reference at the current position. Each plan it installs is also
published once, latched, as the load path /crane/planned_path (nav_msgs/Path, for RViz and crane_markers).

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

Controller: /crane/controller_state (feedback_controller, latched). While the controller is known not to track, a
goal or request waits (status ``waiting``) up to ``planning.hold_time`` for it to track (``~/enable``), then it is
planned, or refused with the controller's state; a stop while a plan runs fails that plan at once. A plan sent
before ``~/enable`` used to be accepted, streamed and reported while the crane stood still.

Re-synchronisation (std_srvs/Trigger ``~/resync``): after a stop the crane is at rest somewhere off the plan.
The service drops every plan and holds the reference at rest where the crane's load is now (from
/crane/state_estimate, Eq. 50), so that tracking resumes from the current state and a new goal is planned from
there - never by jumping back onto the old reference. Refused with a reason when the estimate is stale or the
load is still moving or swinging (a turning point of the swing is no rest), or the estimate's swing is unknown
(its std above ``resync.max_swing_std``: feedback_controller ``~/damp`` resolves it). Estimates stamped more than
``resync.estimate_timeout`` away from the clock are dropped (counted as invalid messages).

A thin adapter: the grid, plan scheduling and installation, outcomes and resync are
crane_sc.nodes.generator_runtime.GeneratorRuntime (the planning itself runs in the worker process); this module
declares the parameters, converts messages and publishes.
"""
from __future__ import annotations

import sys
import threading
import time

from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Path
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from .base import CraneNode
from .conversions import MessageError, estimate_from_msg, path_msg, point_from_msg, reference_msg
from .diagnostics import ERROR, NodeDiagnostics
from .generator_params import SPECS, validate
from .generator_runtime import COUNTERS, GeneratorRuntime
from .limits_sync import LimitsBoard, limit_values
from .parameters import NodeParameters, dt_ns
from .planning_worker import PlannerCrashed, PlanningWorker
from .qos import publisher_qos, subscription_qos
from .reference_planner import plan_job
from .runner import run_node

__all__ = ["TrajectoryGenerator", "SPECS", "main"]

_COUNTERS = ("goals", "requests", "invalid_messages", "planner_crashes", *COUNTERS)


class TrajectoryGenerator(CraneNode):
    """/crane/goal, /crane/trajectory_request -> /crane/reference (``rate_hz``), /crane/plan_status."""

    def __init__(self, **node_kwargs):
        super().__init__("trajectory_generator", **node_kwargs)
        self.board = self.runtime = None
        self.params = NodeParameters(self, SPECS, validate=self._check, on_change=self._on_params)
        v = self.params.values
        self.dt_ns = dt_ns(v)
        self.dt = self.dt_ns * 1e-9
        # first: the planning process starts at normal priority, before run_node may raise this one's
        self.worker = PlanningWorker()
        self._closing = False
        # the worker's answers come in its thread: the grid, the installs and the status publishing take turns
        self._lock = threading.RLock()

        self.pub_ref = self.create_publisher(JointTrajectory, v["topics.reference"], publisher_qos("reference"))
        self.pub_status = self.create_publisher(String, v["topics.plan_status"], publisher_qos("plan_status"))
        self.pub_path = self.create_publisher(Path, v["topics.planned_path"], publisher_qos("planned_path"))
        self.create_subscription(PointStamped, v["topics.goal"], self._on_goal, subscription_qos("goal"))
        self.create_subscription(String, v["topics.trajectory_request"], self._on_request,
                                 subscription_qos("trajectory_request"))
        self.board = LimitsBoard(self, v["topics.limits"], limit_values(v))
        self.create_subscription(JointState, v["topics.state_estimate"], self._on_estimate,
                                 subscription_qos("state_estimate"))
        self.create_subscription(String, v["topics.controller_state"], self._on_controller_state,
                                 subscription_qos("controller_state"))
        self.create_service(Trigger, "~/resync", self._on_resync)
        self.diag = NodeDiagnostics(self, v["topics.diagnostics"], _COUNTERS, v["diagnostics.period"],
                                    extra=self._diag_extra)
        self.runtime = GeneratorRuntime(v, self.dt_ns, self.get_clock().now().nanoseconds)
        self.diag.counters.update(self.runtime.counts)
        self.runtime.counts = self.diag.counters   # one dict: the runtime counts, diagnostics publishes
        self.tick_monitor = self.diag.loop("tick", self.dt)
        self.planning_time = self.diag.stats("planning time [s]", size=64)
        self.timer = self.create_timer(self.dt, self._tick)
        self.get_logger().info(f"streaming {v['topics.reference']} every {self.dt * 1e3:g} ms, at rest at "
                               f"({v['initial_load.x']:g}, {v['initial_load.z']:g}) m")

    @property
    def planner(self):
        return self.runtime.planner

    @property
    def last_status(self) -> str:
        return self.runtime.last_status

    # the model, limits and planning options in force (the runtime's; they follow run-time parameter changes)
    crane = property(lambda self: self.runtime.crane)
    limits = property(lambda self: self.runtime.limits)
    options = property(lambda self: self.runtime.options)

    def _check(self, v: dict) -> None:
        validate(v)
        if self.board is not None:
            wider = self.board.wider_than_others(limit_values(v))
            if wider and wider != self.board.wider_than_others(limit_values(self.params.values)):
                raise ValueError("limits wider than another node's (plans would not be feasible there): "
                                 + "; ".join(wider))

    def _on_params(self, changed: dict) -> None:
        if self.runtime is not None:
            self.runtime.configure(self.params.values)
        if self.board is not None and any(k.startswith("limits.") for k in changed):
            self.board.publish(limit_values(self.params.values))

    # ------------------------------------------------------------------------------------------ loop
    def _tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        if now == 0:
            return   # use_sim_time and no /clock yet
        with self.tick_monitor.at(now):
            with self._lock:
                jumps = self.runtime.counts["clock_jumps"]
                for ref in self.runtime.on_tick(now):
                    self.pub_ref.publish(reference_msg(ref, self.dt_ns))
                held = self.runtime.release(now) if self.runtime.held is not None else None
                if held is not None:
                    self._plan(*held)
                self._flush()
            if self.runtime.counts["clock_jumps"] != jumps:
                self.get_logger().warn("clock jumped back; plan shifted to continue smoothly",
                                       throttle_duration_sec=1.0)

    def _flush(self) -> None:
        """Publish the runtime's plan statuses (under the lock); refusals are logged (throttled), acceptances and
        outcomes once."""
        if self.runtime.path is not None:   # a plan installed or a resync: the viewers' path (once per plan)
            (times, loads), self.runtime.path = self.runtime.path, None
            self.pub_path.publish(path_msg(self.get_clock().now().nanoseconds, times, loads))
        for event, pid, text in self.runtime.drain_statuses():
            line = f"{event} {pid}: {text}"
            self.pub_status.publish(String(data=line))
            if event == "refused":
                self.get_logger().warn(f"refused {pid}: {text}", throttle_duration_sec=1.0)
            elif event in ("accepted", "finished"):
                self.get_logger().info(line)

    # ----------------------------------------------------------------------------------- goals, requests
    def _on_goal(self, msg: PointStamped) -> None:
        self.diag.count("goals")
        if self._no_clock():
            return
        try:
            _, goal = point_from_msg(msg)
        except MessageError as exc:
            self.diag.count("invalid_messages")
            self._refuse(None, f"invalid goal dropped: {exc}")
            return
        reason = self.runtime.goal_reason(goal)
        if reason:
            self._refuse(None, reason)
            return
        self._schedule(f"goal ({goal[0]:.3f}, {goal[1]:.3f}) m", ("goal", goal), need_rest=False)

    def _on_request(self, msg: String) -> None:
        self.diag.count("requests")
        if self._no_clock():
            return
        text = str(msg.data)
        self._schedule(f"request {text.strip()!r}", ("request", text), need_rest=True)

    def _on_estimate(self, msg: JointState) -> None:
        now = self.get_clock().now().nanoseconds
        try:
            est = estimate_from_msg(msg)
        except MessageError:
            self.diag.count("invalid_messages")
            return
        if self.runtime.on_estimate(now, est) is not None:   # a stale or future estimate must not
            self.diag.count("invalid_messages")                       # decide where to resync

    def _on_controller_state(self, msg: String) -> None:
        with self._lock:
            self.runtime.on_controller_state(self.get_clock().now().nanoseconds, str(msg.data))
            self._flush()

    def _on_resync(self, _request, response):
        with self._lock:
            response.success, response.message = self.runtime.resync(self.get_clock().now().nanoseconds)
            if not response.success:
                self.runtime.status("refused", self.runtime.new_id(), "resync: " + response.message)
            self._flush()
        return response

    def _no_clock(self) -> bool:
        if self.get_clock().now().nanoseconds != 0:
            return False
        self._refuse(None, "no time yet (use_sim_time is set and no /clock was received)")
        return True

    def _schedule(self, what: str, job: tuple, need_rest: bool) -> None:
        """Plan ``job`` = (kind, goal or request text) of plan_job in the planning process."""
        with self._lock:
            pid = self.runtime.new_id()
            wider = self.board.wider_than_others(limit_values(self.params.values))
            if wider:
                self._refuse(pid, f"{what}: limits inconsistent across nodes (set limits.* equal on every node, "
                                  "the /** section of the parameters file): " + "; ".join(wider))
                return
            if self.runtime.admit(self.get_clock().now().nanoseconds, pid, what, job, need_rest):
                self._plan(pid, what, job, need_rest)
            self._flush()

    def _plan(self, pid: int, what: str, job: tuple, need_rest: bool) -> None:
        """Start the planning of an admitted ``job`` (under the lock)."""
        rt = self.runtime
        prepared = rt.schedule(self.get_clock().now().nanoseconds, pid, what, need_rest)
        self._flush()
        if prepared is None:
            return
        initial, t_start, generation = prepared
        t_submit = time.perf_counter()
        fut = self.worker.submit(plan_job, job[0], job[1], initial, rt.crane, rt.limits, rt.options, self.dt)
        fut.add_done_callback(lambda f: self._finish_plan(generation, pid, what, f, t_start, t_submit))

    def _finish_plan(self, generation, pid, what, fut, t_start, t_submit) -> None:
        """The planning process answered (runs in the worker pool's thread): install the plan if it is still
        wanted and still in time (GeneratorRuntime.install)."""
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
            self.runtime.install(self.get_clock().now().nanoseconds, pid, what, plan, error, t_start, generation,
                                 elapsed)
            self._flush()

    def _refuse(self, pid, reason: str) -> None:
        with self._lock:
            self.runtime.status("refused", self.runtime.new_id() if pid is None else pid, reason)
            self._flush()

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
