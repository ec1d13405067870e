"""crane_sim node: the simulated crane (crane_sim.plant.CranePlant) behind the interface of a ros2_control driver.

Subscribes the velocity command (/velocity_controller/commands, [u_s, u_l] in m/s, as JointGroupVelocityController:
a command with NaN / inf or of the wrong size is ignored and counted) and publishes /joint_states (trolley, hoist:
position and velocity), /rope_force (load cell, force.z in N), both with the broadcasters' QoS, and the truth
/crane_sim/true_state (trolley, hoist, swing: y and v) for evaluation. The plant holds the latest valid command
over each period dt (zero-order hold); a message at t_k carries the state at t_k.

Time bases
  real time (``sim_time.publish_clock: false``): a timer on the node clock (wall, or an external /clock with
    use_sim_time) steps the plant over [t_k-1, t_k), t_k = origin + k dt on the timer's phase, with the latest
    command; a timer late by whole periods catches up (at most ``max_catch_up`` steps) and publishes once.
  sim time (``sim_time.publish_clock: true``): this node is the clock source. It publishes /clock t_k and the
    measurements at t_k (t_k = sim_time.start + k dt), then waits, spinning, for the answer (the next command of
    the answering publisher, published after the measurements: ``_answers``; the plant holds it, other commands
    are ignored and counted as ``foreign_commands`` / ``stale_commands`` / ``extra_commands``) or ``sim_time.command_timeout`` of wall time (a missed step: the
    plant steps with the held command). With ``sim_time.real_time_factor`` 0 the step happens in the command callback
    (as fast as the graph answers), else a steady timer paces it to at most that factor. Nothing blocks the
    executor. Before the first step it waits (``sim_time.wait_for_graph``) for a /joint_states subscriber and a
    command publisher, publishing /clock t_0 so that the other nodes have a time.

Driver watchdog: without a valid command for ``driver.command_timeout`` (node time base: sim time in sim-time mode) the
drives are commanded to zero; the drive acceleration limits bring them to rest. Disturbance: a gust (constant
horizontal force on the load) scheduled by ``gust.*`` or started at once by the Trigger service ``~/apply_gust``.
"""
from __future__ import annotations

import sys
import time

from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from crane_sc.core.params import SWING_JOINT
from crane_sc.interfaces import MEASURED_JOINTS
from crane_sc.nodes.base import CraneNode
from crane_sc.nodes.conversions import (MessageError, clock_msg, command_from_msg, estimate_msg, joint_state_msg,
                                        seconds_ns, wrench_msg)
from crane_sc.nodes.diagnostics import ERROR, OK, WARN, NodeDiagnostics, rejection_counters
from crane_sc.nodes.limits_sync import LimitsBoard, limit_values
from crane_sc.nodes.parameters import ConfigurationError, NodeParameters, dt_ns
from crane_sc.nodes.qos import publisher_qos, subscription_qos
from crane_sc.nodes.runner import run_node

from .params import (SPECS, initial_state, plant_config_from_params, plant_params,  # noqa: F401 - re-exported
                     validate, wind_settings)
from .plant import CranePlant, Gust, PlantError

#: /joint_states of a crane with a swing sensor
_WITH_SWING = tuple(MEASURED_JOINTS) + (SWING_JOINT,)

__all__ = ["CraneSimNode", "SPECS", "main", "plant_params", "plant_config_from_params", "initial_state",
           "wind_settings"]

_COUNTERS = ("steps", "published", "commands_received",
             *rejection_counters("invalid_commands", MessageError.KINDS),
             "watchdog_stops", "missed_steps", "catch_up_steps", "skipped_periods", "duplicate_ticks",
             "clock_backwards", "gusts", "foreign_commands", "stale_commands", "extra_commands",
             "foreign_publisher_events")
_WAIT_GRAPH, _LOCKSTEP, _FAULT = "waiting for graph", "lockstep", "fault"
#: rmw_message_info_t's "sequence numbers unsupported" (UINT64_MAX); any value this large means the same
_SEQ_UNSUPPORTED = 2 ** 63
#: how far the answering writer's sequence may jump in one step (samples replaced before they were sent)
_SEQ_WINDOW = 16


class CraneSimNode(CraneNode):
    """Velocity command -> simulated crane -> /joint_states, /rope_force, /crane_sim/true_state (and /clock)."""

    def __init__(self, **node_kwargs):
        super().__init__("crane_sim", **node_kwargs)
        self.plant = None
        self.params = NodeParameters(self, SPECS, validate=validate, on_change=self._on_params)
        v = self.params.values
        self._on_params(v)
        self.sim_mode = v["sim_time.publish_clock"]
        if self.sim_mode and self.get_parameter("use_sim_time").value:
            raise ConfigurationError("crane_sim: sim_time.publish_clock and use_sim_time are both true; the clock "
                                     "source cannot follow /clock")
        self.dt_ns = dt_ns(v)
        a, g0 = v["gust.amplitude"], v["gust.start"]
        self.gust = Gust(g0, v["gust.duration"], a) if g0 >= 0.0 and a != 0.0 else None
        self.plant = CranePlant(plant_config_from_params(v, self._disturbance))
        self._swing_prev = None   # (stamp, angle) of the swing sensor's last reading (its rate by difference)
        self._m = self.plant.reset(*initial_state(v))
        self.k = 0
        self.t_ns = None                       # stamp of the state the plant is in
        self._cmd, self._cmd_ns, self.stopped = None, None, False
        self._answered, self._publish_wall, self._publish_sys = False, 0, 0
        self._expect_seq = None                # DDS publication sequence number of the next answer
        self._missed_window, self.fault = 0, ""
        self._foreign_writers = False
        self.rtf = v["sim_time.real_time_factor"]

        self.board = LimitsBoard(self, v["topics.limits"], limit_values(v), listen=False)   # the drives'
        self.pub_js = self.create_publisher(JointState, v["topics.joint_states"], publisher_qos("joint_states"))
        self.pub_force = self.create_publisher(WrenchStamped, v["topics.rope_force"], publisher_qos("rope_force"))
        self.pub_truth = self.create_publisher(JointState, v["topics.true_state"], publisher_qos("true_state"))
        self.sub_cmd = self.create_subscription(Float64MultiArray, v["topics.commands"], self._on_command,
                                                subscription_qos("commands"))
        self.create_service(Trigger, "~/apply_gust", self._on_apply_gust)
        self.diag = NodeDiagnostics(self, v["topics.diagnostics"], _COUNTERS, v["diagnostics.period"],
                                    extra=self._diag_extra)
        self.monitor = self.diag.loop("step", self.dt_ns * 1e-9)
        steady = RclClock(clock_type=ClockType.STEADY_TIME)
        if self.sim_mode:
            self.pub_clock = self.create_publisher(Clock, v["topics.clock"], publisher_qos("clock"))
            self.answer_time = self.diag.stats("lockstep answer time [ms]")
            self.t_ns = -(-seconds_ns(v["sim_time.start"]) // self.dt_ns) * self.dt_ns   # on the dt grid of the others
            self.state = _WAIT_GRAPH
            if not v["sim_time.wait_for_graph"]:
                self._begin_lockstep()
            period = self.dt_ns * 1e-9 / self.rtf if self.rtf > 0.0 else 0.01
            self.timer = self.create_timer(period, self._poll, clock=steady)
        else:
            self.state, self.origin = _LOCKSTEP, None
            self.timer = self.create_timer(self.dt_ns * 1e-9, self._tick)
        self.get_logger().info(f"simulated crane at dt = {self.dt_ns * 1e-6:g} ms, "
                               + (f"clock source from t = {self.t_ns * 1e-9:g} s (real-time factor "
                                  f"{self.rtf or 'unlimited'})" if self.sim_mode else "real time")
                               + f", start y0 = {tuple(round(c, 4) for c in initial_state(v)[0])}")

    def _on_params(self, changed: dict) -> None:
        v = self.params.values   # the timeouts in ns, read every step
        self.cmd_timeout_ns = seconds_ns(v["driver.command_timeout"])
        self.lockstep_timeout_ns = seconds_ns(v["sim_time.command_timeout"])
        if any(k.startswith("wind.") for k in changed) and self.plant is not None:
            self.plant.set_wind(wind_settings(v))
            self.get_logger().info("wind " + (f"on: {v['wind.mean']:g} m/s, turbulence {v['wind.turbulence']:g}"
                                              if v["wind.enabled"] else "off"))

    def _disturbance(self, t: float) -> float:
        gust = self.gust
        return 0.0 if gust is None else gust(t)

    # ------------------------------------------------------------------------------ command, watchdog
    def _now_ns(self) -> int:
        return self.t_ns if self.sim_mode else self.get_clock().now().nanoseconds

    def _on_command(self, msg: Float64MultiArray, info) -> None:
        self.diag.count("commands_received")
        writers = self.sub_cmd.get_publisher_count()
        if writers > 1 and not self._foreign_writers:
            # a ros2_control velocity controller obeys every writer; so does this driver in real time (the lockstep
            # ignores the others), but a second commander of the drives is a fault, reported at once
            self.diag.count("foreign_publisher_events")
            self.get_logger().error(f"{writers} publishers on {self.sub_cmd.topic_name}: "
                                    + ("their commands reach the drives" if not self.sim_mode else
                                       "the lockstep ignores all but the controller's"))
            self.diag.status(ERROR, f"{writers} publishers on the command topic")
            self.diag.publish()
        self._foreign_writers = writers > 1
        answers = self.sim_mode and self._answers(info)
        if answers:
            self.answer_time.add((time.monotonic_ns() - self._publish_wall) * 1e-6)
            self._answered = True   # an invalid answer answers too (the drives hold, as after a lost one)
        try:
            u = command_from_msg(msg)
        except MessageError as exc:
            self.diag.reject("invalid_commands", exc.kind, f"command ignored: {exc}")
        else:
            if answers or not self.sim_mode:   # in lockstep the plant holds the answer, nothing else
                self._cmd, self._cmd_ns = tuple(u.tolist()), self._now_ns()
        if answers and self.rtf == 0.0:
            self._lockstep_step()

    def _answers(self, info) -> bool:
        """Sim time: does this command answer the measurements published last? It must continue the DDS
        publication sequence of the previous answer (one writer, the controller; a gap of up to _SEQ_WINDOW is
        allowed: a keep-last writer may replace a sample it had not sent; a command of another publisher answers
        nothing) and be published after those measurements (a late second command of the previous period does
        not answer the next one). Without either, a stray command would step the plant early and every later
        answer would be taken one period late. The sequence is re-learnt from the next command after a lockstep
        timeout (a restarted controller is a new writer); an RMW without sequence numbers or source timestamps
        (reported as UINT64_MAX / 0) leaves only the rule "first command after the measurements".

        Not covered: after a lockstep timeout the controller's late answer to the previous measurements, if
        published after the next ones, is taken as their answer (the counters show the timeout); a publisher
        whose command comes first after a timeout takes the sequence over."""
        seq, src = info.get("publication_sequence_number"), info.get("source_timestamp")
        seq = None if seq is None or seq >= _SEQ_UNSUPPORTED else int(seq)
        src = src if src else None
        expect = self._expect_seq
        if not (expect is None or seq is None or expect <= seq < expect + _SEQ_WINDOW):
            self.diag.count("foreign_commands")
            return False
        if seq is not None:
            self._expect_seq = seq + 1
        if self.state != _LOCKSTEP:
            return False
        if self._answered:
            self.diag.count("extra_commands")   # a second command of the controller for one step
            return False
        if src is not None and src < self._publish_sys:
            self.diag.count("stale_commands")
            return False
        return True

    def _drive_command(self, now_ns: int) -> tuple:
        """The latest valid command, or zero once it is older than command_timeout (watchdog)."""
        if self._cmd is None:
            return (0.0, 0.0)
        if now_ns - self._cmd_ns > self.cmd_timeout_ns:
            if not self.stopped:
                self.stopped = True
                self.diag.count("watchdog_stops")
                self.get_logger().warn(f"no valid command for {(now_ns - self._cmd_ns) * 1e-9:.3f} s: drives "
                                       "commanded to zero")
            return (0.0, 0.0)
        self.stopped = False
        return self._cmd

    def _step(self, t_start_ns: int) -> bool:
        """Hold the command over [t_start, t_start + dt): the answer to the measurement at t_start (as in the
        offline loop); the watchdog judges its age at t_start in both time bases."""
        try:
            self._m = self.plant.step(self._drive_command(t_start_ns))
        except PlantError as exc:
            self.state, self.fault = _FAULT, str(exc)
            self.get_logger().error(f"plant fault, simulation stopped: {exc}")
            return False
        self.k += 1
        self.diag.count("steps")
        return True

    def _publish(self) -> None:
        t, m = self.t_ns, self._m
        if self.sim_mode:
            self._answered, self._publish_wall, self._publish_sys = False, time.monotonic_ns(), time.time_ns()
            self.pub_clock.publish(clock_msg(t))
        self.pub_force.publish(wrench_msg(t, m.rope_force))
        _, y, vel = self.plant.true_state
        self.pub_truth.publish(estimate_msg(t, y, vel))
        # joint states last: they trigger the estimator and the feedback, which answer with the next command
        if m.swing is None:
            self.pub_js.publish(joint_state_msg(t, MEASURED_JOINTS, (m.s, m.l), (m.ds, m.dl)))
        else:
            prev, self._swing_prev = self._swing_prev, (t, m.swing)
            rate = 0.0 if prev is None or t <= prev[0] else (m.swing - prev[1]) / ((t - prev[0]) * 1e-9)
            self.pub_js.publish(joint_state_msg(t, _WITH_SWING, (m.s, m.l, m.swing), (m.ds, m.dl, rate)))
        self.diag.count("published")

    # ------------------------------------------------------------------------------------ sim time
    def _begin_lockstep(self) -> None:
        self.state = _LOCKSTEP
        self._publish()

    def _poll(self) -> None:
        """Steady timer of sim-time mode: wait for the graph, pace (real_time_factor > 0), time out steps."""
        if self.state == _WAIT_GRAPH:
            if self.pub_js.get_subscription_count() > 0 and self.sub_cmd.get_publisher_count() > 0:
                self._begin_lockstep()
            else:
                self.pub_clock.publish(clock_msg(self.t_ns))
            return
        if self.state != _LOCKSTEP:
            return
        if self._answered:
            self._lockstep_step()
        elif time.monotonic_ns() - self._publish_wall > self.lockstep_timeout_ns:
            self.diag.count("missed_steps")
            self._missed_window += 1
            self._expect_seq = None   # whoever answers next (a restarted controller: a new writer)
            self.get_logger().warn("no command within sim_time.command_timeout: stepping with the held command",
                                   throttle_duration_sec=1.0)
            self._lockstep_step()

    def _lockstep_step(self) -> None:
        with self.monitor.at(None):   # the sim-time period is dt by construction; wall pacing is the graph's
            if self._step(self.t_ns):
                self.t_ns += self.dt_ns
                self._publish()

    # ----------------------------------------------------------------------------------- real time
    def _tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        if now == 0 or self.state == _FAULT:
            return   # use_sim_time and no /clock yet, or stopped
        with self.monitor.at(now):
            if self.origin is None:
                # the state of the first tick is stamped on the timer's phase (the tick it was scheduled for), not
                # with the time it came: a first tick that came late would otherwise move the grid at the second
                # (below) and every consumer's stamp grid with it (issue 12)
                until = self.timer.time_until_next_call()
                late = self.dt_ns - until if until is not None and 0 < until <= self.dt_ns else 0
                self.origin = self.t_ns = now - late
                self._publish()
                return
            since = now - (self.origin + self.k * self.dt_ns)
            if since < self.dt_ns // 2:
                self.diag.count("clock_backwards" if since < 0 else "duplicate_ticks")
                return
            n = since // self.dt_ns
            if n == 0:
                # timers fire late, never early: an on-time tick less than dt after the last state means the
                # first tick (the origin) was late; learn the timer's phase
                self.origin -= self.dt_ns - since
                n = 1
            if n > self.params["max_catch_up"]:
                skip = n - self.params["max_catch_up"]
                self.diag.count("skipped_periods", skip)
                self.origin += skip * self.dt_ns
                n -= skip
            self.diag.count("catch_up_steps", n - 1)
            for _ in range(n):
                if not self._step(self.origin + self.k * self.dt_ns):
                    return
            self.t_ns = self.origin + self.k * self.dt_ns
            self._publish()

    # ------------------------------------------------------------------------------------- gust
    def _on_apply_gust(self, request, response):
        a, d = self.params["gust.amplitude"], self.params["gust.duration"]
        if a == 0.0:
            response.success, response.message = False, "gust.amplitude is 0 N: set it first"
            return response
        self.gust = Gust(self.plant.t, d, a)   # from the start of the next step on (plant time, s since start)
        self.diag.count("gusts")
        response.success = True
        response.message = f"gust of {a:g} N for {d:g} s from t = {self.plant.t:.3f} s after the start"
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------------------------- diagnostics
    def _diag_extra(self):
        missed, self._missed_window = self._missed_window, 0
        writers = self.sub_cmd.get_publisher_count()
        if self.state == _FAULT:
            self.diag.status(ERROR, f"plant fault, simulation stopped: {self.fault}")
        elif writers > 1:
            self.diag.status(ERROR, f"{writers} publishers on the command topic: "
                             + ("their commands reach the drives" if not self.sim_mode else
                                "the lockstep ignores all but the controller's"))
        elif self.stopped:
            self.diag.status(WARN, "no valid command within driver.command_timeout: drives commanded to zero")
        elif missed:
            self.diag.status(WARN, f"{missed} lockstep steps timed out (sim_time.command_timeout)")
        elif self.state == _WAIT_GRAPH:
            self.diag.status(OK, "waiting for a /joint_states subscriber and a command publisher")
        else:
            self.diag.status(OK, "running in " + ("sim time (clock source)" if self.sim_mode else "real time"))
        _, y, _ = self.plant.true_state
        u = self._cmd or (0.0, 0.0)
        return [("mode", "sim time" if self.sim_mode else "real time"),
                ("command publishers", str(writers)),
                ("time since start [s]", f"{self.plant.t:.3f}"),
                ("held command [m/s]", f"{u[0]:.4f}, {u[1]:.4f}"), ("swing phi [rad]", f"{y[2]:.5f}"),
                ("gust", "none" if self.gust is None else f"{self.gust.amplitude:g} N from {self.gust.start:.3f} s "
                                                           f"for {self.gust.duration:g} s")]


def main(args=None) -> int:
    return run_node(CraneSimNode, args)


if __name__ == "__main__":
    sys.exit(main())
