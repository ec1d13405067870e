"""feedback_controller node: feedforward + state estimate -> velocity command (Sect. 5, Eq. 37-49).

Subscribes /crane/feedforward (u_d, y_d, v_d, v_d' per period, sc_feedforward) and /crane/state_estimate
(swing_estimator, with the estimate's standard deviations in effort); publishes /velocity_controller/commands
[u_s, u_l] in m/s, one command per period, computed by crane_sc.core.control.FeedbackLaw (``mode`` sc: u = u_d;
lqr: u = u_d - K [y~; v~], K scheduled on the desired rope length; smc: Eq. 42), velocity-, rate- and
travel-limited. The state machine (matching, tracking / stopping / stopped, watchdog, supervision, swing-aware
stops, damping) is crane_sc.nodes.feedback_supervisor; this module is its ROS surface.

State: /crane/controller_state (std_msgs/String, latched) ``<state>: <reason>`` (crane_sc.interfaces
CONTROLLER_STATES), at start and on every change; the trajectory generator holds plans while it is not tracking.

Services: ``~/enable`` (std_srvs/SetBool; true starts tracking, refused with the reason when an input is stale,
the estimate is far from the desired state, its swing is unknown or another node publishes commands; false =
stop), ``~/stop`` (std_srvs/Trigger: a controlled stop, swing-aware where the inputs allow it, else the ramp; the
crane's emergency stop is hardwired and not this), ``~/damp`` (std_srvs/Trigger: damp the swing of a stopped
crane, probing first if its side is unknown, and report when the load is at rest). A timer at the control rate
runs the watchdog, coasts through late estimates and checks the command topic for other publishers. Every stop
is logged once with its reason. Invalid messages are dropped and counted. ``mode``, the tuning and the limits
change only while stopped; a bad tuning is refused with the reason.

Wind (``disturbance.compensate``): /crane/disturbance_estimate (swing_estimator with a disturbance state) gives the
horizontal force on the load; the law then holds the leaned load, not the trolley, on the path, with optional
integral action on the load position (``integral.*``; FeedbackLaw). An estimate older than
``disturbance.timeout`` is not used (a_d = 0, counted, a warning on /diagnostics).

Lifecycle (lifecycle_msgs services ~/change_state, ~/get_state, ...; the ros2_control convention): a managed node.
It builds everything in its constructor and brings itself to ``lifecycle.start`` (default active, so that `ros2
run` alone gives a working controller; unconfigured leaves it to a lifecycle manager). The crane is moved only by
an active controller: ``activate`` allows ~/enable, ~/damp and ``autostart`` (re-armed); ``deactivate`` (also
``shutdown`` and an error) stops the crane as ~/stop does - swing-aware where the inputs allow it - and once the
command reached an exact zero nothing more is published, not even the held zero (a JointGroupVelocityController
keeps its last command; in sim time crane_sim then steps at its lockstep timeout). ``configure`` checks the limits
against the other nodes'; ``cleanup`` leaves it unconfigured. The services stay the operator's short cut: ~/enable
true and ~/damp activate an inactive controller first; ~/stop and ~/enable false stop the crane and leave the
controller active (its damped hold may still move the crane to damp the swing). The command publisher is a plain
one, not a lifecycle publisher, which would drop the end of the stop ramp.

Drives (``drives.use_estimate``): /crane/drive_estimate gives the time constants the estimator identified; the SMC's
drive inverse takes them (FeedbackLaw.set_drive_time_constants), the model's when none is fresh.
"""
from __future__ import annotations

import sys
import time

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNodeMixin, TransitionCallbackReturn
from trajectory_msgs.msg import JointTrajectory

from ..core.control import FeedbackLaw
from ..interfaces import controller_state_text, rejection_kinds
from .base import CraneNode
from .conversions import (MessageError, command_msg, disturbance_from_msg, drive_from_msg, estimate_from_msg,
                          feedforward_from_msg, seconds_ns)
from .diagnostics import ERROR, OK, WARN, NodeDiagnostics, rejection_counters
from .limits_sync import DRIVE_NODES, LimitsBoard, limit_values
from .feedback_params import LAW_KEYS, SPECS, build_law, damping_report, supervisor_settings
from .feedback_supervisor import STOPPED, STOPPING, TRACKING, FeedbackSupervisor, InputRejected
from .parameters import NodeParameters, dt_ns
from .peers import watched_qos
from .qos import publisher_qos, subscription_qos
from .runner import run_node

__all__ = ["FeedbackController", "SPECS", "build_law", "main"]

_DROP_KINDS = rejection_kinds(MessageError, InputRejected)
_COUNTERS = ("estimates", "feedforwards", "disturbance_estimates", "disturbance_stale", "drive_estimates",
             *rejection_counters("dropped", _DROP_KINDS), "disturbance_invalid", "drive_invalid")


class FeedbackController(LifecycleNodeMixin, CraneNode):
    """/crane/feedforward + /crane/state_estimate -> /velocity_controller/commands (one per estimate); a lifecycle
    node (module docstring)."""

    def __init__(self, **node_kwargs):
        CraneNode.__init__(self, "feedback_controller", **node_kwargs)
        self.supervisor = self.board = None
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self._candidate = None     # (law-key values, FeedbackLaw) built by the last successful validation
        self._damping = []         # /diagnostics rows of the law in force (damping_report)
        self.params = NodeParameters(self, SPECS, validate=self._validate, on_change=self._on_params)
        v = self.params.values
        self.dt_ns = dt_ns(v)
        self.supervisor = FeedbackSupervisor(self._take_law(v), self.dt_ns, seconds_ns(v["stamp_tolerance"]),
                                             autostart=v["autostart"], active=False,
                                             **supervisor_settings(v, self._sim_time))

        # offers DDS's deadline and liveliness, which the driver may watch (crane_sc.nodes.peers)
        self.pub = self.create_publisher(Float64MultiArray, v["topics.commands"],
                                         watched_qos(publisher_qos("commands"), v["network.deadline"],
                                                     v["network.lease"]))
        self.board = LimitsBoard(self, v["topics.limits"], limit_values(v))
        self.create_subscription(JointTrajectory, v["topics.feedforward"], self._on_feedforward,
                                 subscription_qos("feedforward"))
        self.create_subscription(JointState, v["topics.state_estimate"], self._on_estimate,
                                 subscription_qos("state_estimate"))
        self._disturbance = None   # (arrival ns, a_d m/s^2) of the last disturbance estimate
        self._disturbance_stale = False
        self.create_subscription(WrenchStamped, v["topics.disturbance_estimate"], self._on_disturbance,
                                 subscription_qos("disturbance_estimate"))
        self._drives = None        # (arrival ns, (tau_s, tau_l)) of the last drive estimate
        self._drive_applied = None  # (law, (tau_s, tau_l)) last handed to the law
        self.create_subscription(Vector3Stamped, v["topics.drive_estimate"], self._on_drive,
                                 subscription_qos("drive_estimate"))
        self.create_service(Trigger, "~/stop", self._srv_stop)
        self.create_service(SetBool, "~/enable", self._srv_enable)
        self.create_service(Trigger, "~/damp", self._srv_damp)
        self._reported = (self.supervisor.state, self.supervisor.reason)   # what was logged last (_report)
        self.pub_state = self.create_publisher(String, v["topics.controller_state"],
                                               publisher_qos("controller_state"))
        self._state_sent = None
        self._send_state()
        self.diag = NodeDiagnostics(self, v["topics.diagnostics"], _COUNTERS, v["diagnostics.period"],
                                    extra=self._diag_extra)
        self.monitor = self.diag.loop("estimate callback", self.dt_ns * 1e-9)
        self.command_period = self.diag.stats("command period [ms]")
        self.input_latency = self.diag.stats("estimate age at command [ms]")
        self.watch_est = self.diag.watch("state estimate", v["input_timeout"])
        self.watch_ff = self.diag.watch("feedforward", v["input_timeout"])
        self._last_pub_ns = None
        self._last_u = None        # the last command published (halted)
        self._window_start = (time.monotonic(), 0)   # (wall s, supervisor commands) at the window's start
        self.timer = self.create_timer(self.dt_ns * 1e-9, self._tick)
        LifecycleNodeMixin.__init__(self)
        self._service_change_state.callback = self._guarded(self._service_change_state.callback)
        for transition, reached in ((self.trigger_configure, "inactive"), (self.trigger_activate, "active")):
            if v["lifecycle.start"] == "unconfigured" or transition() != TransitionCallbackReturn.SUCCESS:
                break
            if v["lifecycle.start"] == reached:
                break
        self.get_logger().info(f"mode {v['mode']} at {v['rate_hz']:g} Hz: {v['topics.feedforward']} + "
                               f"{v['topics.state_estimate']} -> {v['topics.commands']}; {self.lifecycle_state}, "
                               f"{'autostart' if v['autostart'] else 'disabled until ~/enable'}")

    # ------------------------------------------------------------------------------------- lifecycle
    @property
    def lifecycle_state(self) -> str:
        """The primary lifecycle state: unconfigured, inactive, active or finalized (rclpy 7 has no public
        getter; its own trigger_shutdown reads the state machine the same way)."""
        return self._state_machine.current_state[1]

    def _guarded(self, change_state):
        """rclpy's ~/change_state handler, answering success = false to a transition the current state does not
        have: rclpy 7 raises out of the executor there, which would take the node down (and stop the crane)."""
        def handler(request, response):
            try:
                return change_state(request, response)
            except _rclpy.RCLError as exc:
                self.get_logger().warn(f"lifecycle transition {request.transition.id} "
                                       f"'{request.transition.label}' refused in state {self.lifecycle_state}: {exc}")
                response.success = False
                return response
        return handler

    def _transition(self, what: str, ok: bool, text: str) -> TransitionCallbackReturn:
        self._report()
        if ok:
            self.get_logger().info(f"lifecycle {what}: {text}")
            return TransitionCallbackReturn.SUCCESS
        self.get_logger().error(f"lifecycle {what} refused: {text}")
        return TransitionCallbackReturn.FAILURE

    def on_configure(self, state) -> TransitionCallbackReturn:
        conflicts = self._limit_conflicts(self.params.values)
        return self._transition("configure", not conflicts, "limits inconsistent with the other nodes': "
                                + "; ".join(conflicts) if conflicts else "parameters consistent")

    def on_activate(self, state) -> TransitionCallbackReturn:
        return self._transition("activate", *self.supervisor.activate())

    def _deactivate(self, what: str) -> TransitionCallbackReturn:
        moving = self.supervisor.moving
        self.supervisor.deactivate(f"{what} (lifecycle)")
        return self._transition(what, True, "stopping, then silent" if moving else "silent")

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        return self._deactivate("deactivated")

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        return self._deactivate("shut down")

    def on_error(self, state) -> TransitionCallbackReturn:
        return self._deactivate("lifecycle error")

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        return self._transition("cleanup", True, "unconfigured")

    def _activated(self) -> str | None:
        """Activate an inactive controller for an operator's ~/enable or ~/damp: None when active, else why not."""
        state = self.lifecycle_state
        if state == "active":
            return None
        if state != "inactive":
            return f"the controller is {state} (lifecycle): configure and activate it"
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            return f"halted for good: {self.supervisor.halted}" if self.supervisor.halted else \
                "lifecycle activate failed"
        return None

    # ------------------------------------------------------------------------------------- parameters
    def _law_values(self, v: dict) -> tuple:
        return tuple((k, tuple(v[k]) if not isinstance(v[k], (str, bool, int, float)) else v[k])
                     for k in LAW_KEYS)

    def _limit_conflicts(self, v: dict) -> list:
        """Why limits ``v`` conflict with the other nodes': the generator's wider (its plans would saturate here)
        or this node's wider than the drives' (crane_sim, swing_estimator)."""
        own = limit_values(v)
        return self.board.narrower_than(own, "trajectory_generator") + self.board.wider_than_others(own, DRIVE_NODES)

    def _validate(self, v: dict) -> None:
        key = self._law_values(v)
        if self._candidate is not None and self._candidate[0] == key:
            return
        if self.supervisor is not None and self.supervisor.state != STOPPED:
            raise ValueError("mode, tuning and limits change only while stopped (call ~/stop first)")
        if self.board is not None:
            now = self._limit_conflicts(v)
            if now and now != self._limit_conflicts(self.params.values):
                raise ValueError("limits inconsistent with the other nodes': " + "; ".join(now))
        self._candidate = (key, build_law(v))

    def _take_law(self, v: dict) -> FeedbackLaw:
        key = self._law_values(v)
        if self._candidate is None or self._candidate[0] != key:
            self._candidate = (key, build_law(v))
        law = self._candidate[1]
        self._damping = damping_report(law)
        return law

    def _on_params(self, changed: dict) -> None:
        v, sup = self.params.values, self.supervisor
        if any(k in LAW_KEYS for k in changed):
            sup.set_law(self._take_law(v))
            self.get_logger().info(f"feedback law rebuilt: mode {v['mode']}")
        sup.configure(**supervisor_settings(v, self._sim_time))
        self.watch_est.timeout_ns = self.watch_ff.timeout_ns = sup.timeout_ns
        if any(k.startswith("limits.") for k in changed):
            self.board.publish(limit_values(v))

    # ------------------------------------------------------------------------------------- callbacks
    def _on_estimate(self, msg: JointState) -> None:
        now = self.get_clock().now().nanoseconds
        with self.monitor.at(now):
            self.diag.count("estimates")
            try:
                est = estimate_from_msg(msg)
                self.supervisor.a_d = self._disturbance_now(now)
                self._drive_model(now)
                cmd = self.supervisor.on_estimate(now, est)
                self.watch_est.touch(now)
                self._publish(cmd, now)
            except (MessageError, InputRejected) as exc:
                self.diag.reject("dropped", exc.kind, f"state estimate dropped ({exc.kind}): {exc}")
            self._report()

    def _latest(self, msg, parse, what: str):
        """(arrival ns, value) of an estimator side stream (disturbance, drives), or None when the message is
        invalid (counted as ``<what>_invalid``, warned)."""
        try:
            _, value = parse(msg)
        except MessageError as exc:
            self.diag.count(f"{what}_invalid")
            self.get_logger().warn(f"{what} estimate dropped: {exc}", throttle_duration_sec=1.0)
            return None
        self.diag.count(f"{what}_estimates")
        return self.get_clock().now().nanoseconds, value

    def _on_disturbance(self, msg: WrenchStamped) -> None:
        got = self._latest(msg, lambda m: disturbance_from_msg(m, self.supervisor.law.params.g), "disturbance")
        self._disturbance = got or self._disturbance

    def _on_drive(self, msg: Vector3Stamped) -> None:
        self._drives = self._latest(msg, drive_from_msg, "drive") or self._drives

    def _drive_model(self, now: int) -> None:
        """The law's drive model for this period: the identified time constants while fresh, else the model's;
        the law is told only when that changes (no per-period recomputation)."""
        law, d = self.supervisor.law, self._drives
        if d is not None and self.params["drives.use_estimate"] and \
                now - d[0] <= seconds_ns(self.params["drives.timeout"]):
            tau = d[1]
        else:
            tau = (law.params.tau_s, law.params.tau_l)
        if (law, tau) != self._drive_applied:
            law.set_drive_time_constants(*tau)
            self._drive_applied = (law, tau)

    def _disturbance_now(self, now: int) -> float:
        """The disturbance acceleration the law compensates now: the last estimate's, 0 when off or stale."""
        d = self._disturbance
        if d is None or not self.params["disturbance.compensate"]:
            return 0.0
        stale = now - d[0] > seconds_ns(self.params["disturbance.timeout"])
        if stale and not self._disturbance_stale:
            self.diag.count("disturbance_stale")
        self._disturbance_stale = stale
        return 0.0 if stale else d[1]

    def _on_feedforward(self, msg: JointTrajectory) -> None:
        now = self.get_clock().now().nanoseconds
        self.diag.count("feedforwards")
        try:
            cmd = self.supervisor.on_feedforward(now, feedforward_from_msg(msg))
            self.watch_ff.touch(now)
            self._publish(cmd, now)
        except (MessageError, InputRejected) as exc:
            self.diag.reject("dropped", exc.kind, f"feedforward dropped ({exc.kind}): {exc}")
        self._report()

    def _tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        if now == 0:
            return   # use_sim_time and no /clock yet
        sup = self.supervisor
        if sup.counts["ticks"] % 10 == 0:   # 10 Hz: DDS discovery of a new writer takes longer anyway
            sup.set_foreign(self._foreign_publishers())
            conflicts = self._limit_conflicts(self.params.values)
            sup.set_limits_conflict(("limits inconsistent with the other nodes': " + "; ".join(conflicts))
                                    if conflicts else None)
        self._publish(sup.tick(now), now)
        self._report()

    def _foreign_publishers(self) -> tuple:
        """Node names of the other publishers on the command topic (the count is cheap; names only if needed)."""
        topic = self.pub.topic_name
        if self.count_publishers(topic) <= 1:
            return ()
        me = (self.get_name(), self.get_namespace())
        return tuple(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in self.get_publishers_info_by_topic(topic)
                     if (i.node_name, i.node_namespace) != me) or ("unknown",)

    def _send_state(self) -> None:
        """/crane/controller_state when the state, its reason or the arming changed (a tuple compare per call)."""
        sup = self.supervisor
        now = (sup.state, sup.reason, sup.armed)
        if now != self._state_sent:
            self._state_sent = now
            self.pub_state.publish(String(data=controller_state_text("armed" if sup.armed else sup.state,
                                                                     sup.reason)))

    def _report(self) -> None:
        """Log every change of state or reason once (a trip seen in any callback; issue 10, case 12)."""
        sup = self.supervisor
        self._send_state()
        now = (sup.state, sup.reason)
        if now == self._reported:
            return
        was = self._reported[0]
        self._reported = now
        text = sup.reason if sup.state == TRACKING else f"{sup.state}: {sup.reason}"
        if sup.faulted and was in (TRACKING, STOPPING):
            self.get_logger().error(text)
        elif sup.state == TRACKING:
            self.get_logger().info(text)
        else:
            self.get_logger().warn(text)

    def _publish(self, cmd, now: int) -> None:
        if cmd is None:
            return
        self.pub.publish(command_msg(cmd.u))   # finite and within the limits: CommandLimiter's guarantee
        self._last_u = cmd.u
        if self._last_pub_ns is not None and now > self._last_pub_ns:
            self.command_period.add((now - self._last_pub_ns) * 1e-6)
        self._last_pub_ns = now
        if cmd.t_ns is not None:
            self.input_latency.add((now - cmd.t_ns) * 1e-6)

    # ------------------------------------------------------------------------------------- graph failure
    def halt(self, reason: str) -> None:
        """Part of the graph failed (crane_sc.nodes.runner): stop the crane for good (FeedbackSupervisor.halt)."""
        self.supervisor.halt(reason)
        self._report()

    @property
    def last_command(self) -> tuple | None:
        """The last command published (m/s), None before the first."""
        return None if self._last_u is None else (float(self._last_u[0]), float(self._last_u[1]))

    def halted(self) -> bool:
        """Stopped after ``halt`` and the last command on the wire is an exact zero (or none was ever sent)."""
        return self.supervisor.state == STOPPED and self.last_command in (None, (0.0, 0.0))

    def command_zero(self) -> None:
        """Publish one exact zero command at once (the last resort when the stop cannot run to its end)."""
        self.pub.publish(command_msg((0.0, 0.0)))
        self._last_u = (0.0, 0.0)

    # ------------------------------------------------------------------------------------- services
    def _srv_stop(self, request, response):
        was = self.supervisor.state
        self.supervisor.stop()
        response.success = True
        response.message = self.supervisor.reason if was == TRACKING else f"already {was}"
        self._report()
        return response

    def _srv_damp(self, request, response):
        why = self._activated()
        response.success, response.message = (False, why) if why else \
            self.supervisor.damp(self.get_clock().now().nanoseconds)
        if response.success:   # (rclpy loggers refuse two severities from one call site)
            self.get_logger().info(f"~/damp: {response.message}")
        else:
            self.get_logger().warn(f"~/damp refused: {response.message}")
        self._reported = (self.supervisor.state, self.supervisor.reason)
        self._send_state()
        return response

    def _srv_enable(self, request, response):
        if not request.data:
            self.supervisor.stop("disabled by ~/enable false")
            response.success, response.message = True, self.supervisor.reason
        else:
            why = self._activated()
            response.success, response.message = (False, why) if why else \
                self.supervisor.enable(self.get_clock().now().nanoseconds)
        self._reported = (self.supervisor.state, self.supervisor.reason)
        self._send_state()
        if response.success:   # (rclpy loggers refuse two severities from one call site)
            self.get_logger().info(f"~/enable {request.data}: {response.message}")
        else:
            self.get_logger().warn(f"~/enable {request.data} refused: {response.message}")
        return response

    # ------------------------------------------------------------------------------------- diagnostics
    def _diag_extra(self):
        sup = self.supervisor
        if sup.state == TRACKING:
            self.diag.status(OK, f"tracking ({self.params['mode']})")
        elif sup.state == STOPPING:
            self.diag.status(ERROR if sup.faulted else WARN, f"stopping: {sup.reason}")
        elif sup.faulted:
            self.diag.status(ERROR, f"stopped: {sup.reason}" + self._hold_text())
        elif sup.reason.startswith("disabled (waiting"):
            self.diag.status(OK, sup.reason)
        else:
            self.diag.status(WARN, f"stopped: {sup.reason}" + self._hold_text())
        if self._disturbance_stale and self.diag.level == OK:
            self.diag.status(WARN, f"{self.diag.message}; the disturbance estimate is stale (not compensated)")
        # every command the supervisor emits is published (_publish)
        now, commands = time.monotonic(), sup.counts["commands"]
        rate = (commands - self._window_start[1]) / max(now - self._window_start[0], 1e-9)
        self._window_start = (now, commands)
        peak = sup.swing_peak_speed()
        return [("mode", self.params["mode"]), ("lifecycle", self.lifecycle_state), ("state", sup.state),
                ("enabled", str(sup.state == TRACKING)),
                ("reason", sup.reason), ("command rate [Hz]", f"{rate:.2f}"),
                ("last command [m/s]", "{:.4f}, {:.4f}".format(*sup.previous)),
                ("swing peak load speed [m/s]", "-" if peak is None else f"{peak:.4f}"),
                ("swing std [rad]", "-" if sup.last_std is None else f"{float(sup.last_std[2]):.3g}"),
                ("foreign command publishers", ", ".join(sup.foreign) or "none"),
                ("disturbance compensated [m/s^2]", f"{sup.a_d:.4g}"),
                ("integral shift [m]", f"{sup.law.integral_shift:.4f}"),
                ("drive model [s]", "{:.4g}, {:.4g}".format(*sup.law.drive_time_constants)), *self._damping] + \
            [(k, str(n)) for k, n in sup.counts.items()]

    def _hold_text(self) -> str:
        rest = self.supervisor.rest
        return "" if rest is None else " (damping the swing at s = {:.3f} m, l = {:.3f} m)".format(*rest.y[:2])


def main(args=None) -> int:
    return run_node(FeedbackController, args)


if __name__ == "__main__":
    sys.exit(main())
