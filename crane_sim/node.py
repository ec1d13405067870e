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
    are ignored and counted as ``foreign_commands`` / ``stale_commands`` / ``extra_commands``) or
    ``sim_time.command_timeout`` of wall time (a missed step: the plant steps with the held command, then resyncs
    the answers: crane_sim.runtime). With ``sim_time.real_time_factor`` 0 the step happens in the command callback
    (as fast as the graph answers), else a steady timer paces it to at most that factor. Nothing blocks the
    executor. Before the first step it waits (``sim_time.wait_for_graph``) for a /joint_states subscriber and a
    command publisher, publishing /clock t_0 so that the other nodes have a time.

Driver watchdog: without a valid command for ``driver.command_timeout`` (node time base: sim time in sim-time mode) the
drives are commanded to zero; the drive acceleration limits bring them to rest. Disturbance: a gust (constant
horizontal force on the load) scheduled by ``gust.*`` or started at once by the Trigger service ``~/apply_gust``.

A thin adapter: the policy (hold, watchdog, stamp grid and catch-up, the lockstep's answer rule, plant faults) is
crane_sim.runtime.PlantRuntime; this module declares the parameters, converts messages and publishes.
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
from crane_sc.nodes.base import CraneNode, RuntimeEvents
from crane_sc.nodes.conversions import (MessageError, clock_msg, command_from_msg, estimate_msg, joint_state_msg,
                                        publication_sequence, seconds_ns, wrench_msg)
from crane_sc.nodes.diagnostics import ERROR, OK, WARN, NodeDiagnostics, rejection_counters
from crane_sc.nodes.limits_sync import LimitsBoard, limit_values
from crane_sc.nodes.parameters import ConfigurationError, NodeParameters, dt_ns
from crane_sc.nodes.peers import SIM_TIME_OFF, PeerBoard, watched_qos
from crane_sc.nodes.qos import publisher_qos, subscription_qos
from crane_sc.nodes.runner import run_node

from .params import (SPECS, initial_state, plant_config_from_params, plant_params,  # noqa: F401 - re-exported
                     validate, wind_settings)
from .plant import CranePlant, Gust
from .runtime import COUNTERS, FAULT, WAIT_GRAPH, PlantRuntime

#: /joint_states of a crane with a swing sensor
_WITH_SWING = tuple(MEASURED_JOINTS) + (SWING_JOINT,)

__all__ = ["CraneSimNode", "SPECS", "main", "plant_params", "plant_config_from_params", "initial_state",
           "wind_settings"]

_COUNTERS = ("published", "commands_received", *rejection_counters("invalid_commands", MessageError.KINDS),
             *COUNTERS, "gusts", "foreign_publisher_events")


class CraneSimNode(RuntimeEvents, CraneNode):
    """Velocity command -> simulated crane -> /joint_states, /rope_force, /crane_sim/true_state (and /clock)."""

    def __init__(self, **node_kwargs):
        super().__init__("crane_sim", **node_kwargs)
        self.runtime = None
        self.params = NodeParameters(self, SPECS, validate=validate, on_change=self._on_params)
        v = self.params.values
        sim_mode = v["sim_time.publish_clock"]
        if sim_mode and self.get_parameter("use_sim_time").value:
            raise ConfigurationError("crane_sim: sim_time.publish_clock and use_sim_time are both true; the clock "
                                     "source cannot follow /clock")
        self.dt_ns = dt_ns(v)
        a, g0 = v["gust.amplitude"], v["gust.start"]
        self.gust = Gust(g0, v["gust.duration"], a) if g0 >= 0.0 and a != 0.0 else None
        plant = CranePlant(plant_config_from_params(v, self._disturbance))
        self.runtime = PlantRuntime(plant, plant.reset(*initial_state(v)), self.dt_ns,
                                seconds_ns(v["driver.command_timeout"]), v["max_catch_up"],
                                seconds_ns(v["sim_time.command_timeout"]),
                                t0_ns=seconds_ns(v["sim_time.start"]) if sim_mode else None,
                                rearm_on_zero=v["driver.rearm_on_zero"])
        self._swing_prev = None   # (stamp, angle) of the swing sensor's last reading (its rate by difference)
        self._foreign_writers = False
        self.rtf = v["sim_time.real_time_factor"]

        self.board = LimitsBoard(self, v["topics.limits"], limit_values(v), listen=False)   # the drives'
        # the measurements offer DDS's deadline and liveliness; the command is watched with them (crane_sc.nodes.peers)
        net = (v["network.deadline"], v["network.lease"])
        self.pub_js = self.create_publisher(JointState, v["topics.joint_states"],
                                            watched_qos(publisher_qos("joint_states"), *net))
        self.pub_force = self.create_publisher(WrenchStamped, v["topics.rope_force"],
                                               watched_qos(publisher_qos("rope_force"), *net))
        self.pub_truth = self.create_publisher(JointState, v["topics.true_state"], publisher_qos("true_state"))
        self.peers = PeerBoard(self, *net, self._on_peer, off=SIM_TIME_OFF if sim_mode else None)
        self.cmd_watch = self.peers.watch("commands", "controller", Float64MultiArray, v["topics.commands"],
                                          self._on_command, subscription_qos("commands"))
        self.create_service(Trigger, "~/apply_gust", self._on_apply_gust)
        self.diag = NodeDiagnostics(self, v["topics.diagnostics"], _COUNTERS, v["diagnostics.period"],
                                    extra=self._diag_extra)
        self.diag.counters.update(self.runtime.counts)
        self.runtime.counts = self.diag.counters   # one dict: the runtime counts, diagnostics publishes
        self.monitor = self.diag.loop("step", self.dt_ns * 1e-9)
        steady = RclClock(clock_type=ClockType.STEADY_TIME)
        if sim_mode:
            self.pub_clock = self.create_publisher(Clock, v["topics.clock"], publisher_qos("clock"))
            self.answer_time = self.diag.stats("lockstep answer time [ms]")
            if not v["sim_time.wait_for_graph"]:
                self._begin_lockstep()
            period = self.dt_ns * 1e-9 / self.rtf if self.rtf > 0.0 else 0.01
            self.timer = self.create_timer(period, self._poll, clock=steady)
        else:
            self.timer = self.create_timer(self.dt_ns * 1e-9, self._tick)
        self.get_logger().info(f"simulated crane at dt = {self.dt_ns * 1e-6:g} ms, "
                               + (f"clock source from t = {self.runtime.t_ns * 1e-9:g} s (real-time factor "
                                  f"{self.rtf or 'unlimited'})" if sim_mode else "real time")
                               + f", start y0 = {tuple(round(c, 4) for c in initial_state(v)[0])}")

    # the runtime's state, for the tests and the diagnostics
    sub_cmd = property(lambda self: self.cmd_watch.sub)   # (made again if the controller offers no DDS watch)
    plant = property(lambda self: self.runtime.plant)
    sim_mode = property(lambda self: self.runtime.sim_mode)
    state = property(lambda self: self.runtime.state)
    t_ns = property(lambda self: self.runtime.t_ns)
    k = property(lambda self: self.runtime.k)
    stopped = property(lambda self: self.runtime.stopped)

    def _on_params(self, changed: dict) -> None:
        v = self.params.values
        if self.runtime is None:
            return
        self.runtime.configure(seconds_ns(v["driver.command_timeout"]), seconds_ns(v["sim_time.command_timeout"]),
                               v["driver.rearm_on_zero"])
        if any(k.startswith("wind.") for k in changed):
            self.plant.set_wind(wind_settings(v))
            self.get_logger().info("wind " + (f"on: {v['wind.mean']:g} m/s, turbulence {v['wind.turbulence']:g}"
                                              if v["wind.enabled"] else "off"))

    def _disturbance(self, t: float) -> float:
        gust = self.gust
        return 0.0 if gust is None else gust(t)

    # ------------------------------------------------------------------------------ command
    def _on_command(self, msg: Float64MultiArray, info) -> None:
        self.diag.count("commands_received")
        writers = self.sub_cmd.get_publisher_count()
        rt = self.runtime
        if writers > 1 and not self._foreign_writers:
            # a ros2_control velocity controller obeys every writer; so does this driver in real time (the lockstep
            # ignores the others), but a second commander of the drives is a fault, reported at once
            self.diag.count("foreign_publisher_events")
            self.get_logger().error(f"{writers} publishers on {self.sub_cmd.topic_name}: "
                                    + ("their commands reach the drives" if not rt.sim_mode else
                                       "the lockstep ignores all but the controller's"))
            self.diag.status(ERROR, f"{writers} publishers on the command topic")
            self.diag.publish()
        self._foreign_writers = writers > 1
        answers = False
        if rt.sim_mode:
            # (an RMW without sequence numbers or source timestamps reports UINT64_MAX / 0: the rule is then
            # "first command after the measurements")
            answers = rt.answers(publication_sequence(info), info.get("source_timestamp") or None)
            if answers:
                self.answer_time.add(rt.answer_wait_ns(time.monotonic_ns()) * 1e-6)
        try:
            u = command_from_msg(msg)
        except MessageError as exc:
            self.diag.reject("invalid_commands", exc.kind, f"command ignored: {exc}")
            u = None
        rt.on_command(self.get_clock().now().nanoseconds if not rt.sim_mode else 0, u, answers, time.monotonic_ns())
        if answers and self.rtf == 0.0 and not rt.resyncing:   # (resyncing: the poll steps, runtime docstring)
            self._lockstep_step()

    def _publish(self) -> None:
        rt = self.runtime
        t, m = rt.t_ns, rt.measurement
        if rt.sim_mode:
            rt.published(time.monotonic_ns(), time.time_ns())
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
        self.runtime.begin_lockstep()
        self._publish()

    def _poll(self) -> None:
        """Steady timer of sim-time mode: wait for the graph, pace (real_time_factor > 0), time out steps."""
        rt = self.runtime
        if rt.state == WAIT_GRAPH:
            if self.pub_js.get_subscription_count() > 0 and self.sub_cmd.get_publisher_count() > 0:
                self._begin_lockstep()
            else:
                self.pub_clock.publish(clock_msg(rt.t_ns))
            return
        with self.monitor.at(None):   # the sim-time period is dt by construction; wall pacing is the graph's
            if rt.on_poll(time.monotonic_ns()):
                self._publish()
        self._events()

    def _lockstep_step(self) -> None:
        with self.monitor.at(None):
            if self.runtime.lockstep_step():
                self._publish()
        self._events()

    # ----------------------------------------------------------------------------------- real time
    def _tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        if now == 0:
            return   # use_sim_time and no /clock yet
        late = 0
        if self.runtime.origin is None:
            until = self.timer.time_until_next_call()
            late = self.dt_ns - until if until is not None and 0 < until <= self.dt_ns else 0
        with self.monitor.at(now):
            if self.runtime.on_tick(now, late):
                self._publish()
        self._events()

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
        rt = self.runtime
        missed, rt.missed_window = rt.missed_window, 0
        writers = self.sub_cmd.get_publisher_count()
        if rt.state == FAULT:
            self.diag.status(ERROR, f"plant fault, simulation stopped: {rt.fault}")
        elif writers > 1:
            self.diag.status(ERROR, f"{writers} publishers on the command topic: "
                             + ("their commands reach the drives" if not rt.sim_mode else
                                "the lockstep ignores all but the controller's"))
        elif rt.stopped:
            self.diag.status(WARN, "no valid command within driver.command_timeout: drives commanded to zero"
                             + ("; DDS: the controller is lost" if self.peers.lost else ""))
        elif missed:
            self.diag.status(WARN, f"{missed} lockstep steps timed out (sim_time.command_timeout)")
        elif rt.state == WAIT_GRAPH:
            self.diag.status(OK, "waiting for a /joint_states subscriber and a command publisher")
        else:
            self.diag.status(OK, "running in " + ("sim time (clock source)" if rt.sim_mode else "real time"))
        _, y, _ = self.plant.true_state
        u = rt.cmd or (0.0, 0.0)
        out = []
        self.peers.report(out)
        return out + [("mode", "sim time" if rt.sim_mode else "real time"),
                ("command publishers", str(writers)),
                ("time since start [s]", f"{self.plant.t:.3f}"),
                ("held command [m/s]", f"{u[0]:.4f}, {u[1]:.4f}"), ("swing phi [rad]", f"{y[2]:.5f}"),
                ("gust", "none" if self.gust is None else f"{self.gust.amplitude:g} N from {self.gust.start:.3f} s "
                                                           f"for {self.gust.duration:g} s")]


def main(args=None) -> int:
    return run_node(CraneSimNode, args)


if __name__ == "__main__":
    sys.exit(main())
