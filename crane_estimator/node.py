"""swing_estimator node: /joint_states, /rope_force and the drives' velocity command -> the UKF of
crane_estimator.ukf -> /crane/state_estimate (s, l, phi and rates) and /crane/load_estimate (Eq. 50).

Triggered by /joint_states (the driver's rate): predict with the command the drives held since the previous
measurement, then update with s, l (and s', l' with ``use_velocity``) and the rope force of the same stamp.

- Command: each period [t - dt, t) is predicted with the latest valid /velocity_controller/commands [u_s, u_l]
  (for a measurement stamped a period or more before the clock, a delayed link: the latest that arrived before
  t, the one the drives held then), clipped to the velocity limits as the drives do; none yet, or older than
  ``command_timeout`` at the start of the period: u = 0 (the driver's watchdog stopped the drives, judged as
  crane_sim does). The drive acceleration limits of the process model are ``limits.accel_*``, the same rows the
  simulated drives use (keep them equal on a real crane).
- Stamps: a gap of n dt (within ``stamp_tolerance``) predicts n times (lost messages); a duplicate, a gap off
  the dt grid, a stamp going backwards or one later than clock + ``future_tolerance`` is dropped and counted;
  ``resync_after`` such drops in a row (a restarted driver) or a gap above ``max_gap`` re-initialise the filter.
- Rope force: the latest /rope_force is fused if its stamp is within ``rope_force_tolerance`` of the joint-state
  stamp, else the update runs without it (counted). A force that is not finite, not newer than the latest one or
  later than clock + ``future_tolerance`` is dropped (``rope_force_invalid``).
- Start: the first valid measurement resets the filter at (s, l, phi = 0), v = (s', l', 0) (the load hangs
  still: ``initial.at_rest``). EstimatorDivergedError: nothing is published for that measurement, the next one
  re-initialises the filter (swing uncertainty ``initial.swing_std``), /diagnostics reports ERROR for the window.
  A missing estimate makes the feedback controller stop the crane (its staleness watchdog).
"""
from __future__ import annotations

import dataclasses
import inspect
import sys
from collections import deque

from geometry_msgs.msg import PointStamped, WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from crane_sc.core.params import SensorNoise
from crane_sc.interfaces import MEASURED_JOINTS
from crane_sc.nodes.base import CraneNode
from crane_sc.nodes.conversions import (MessageError, command_from_msg, estimate_msg, joint_state_from_msg,
                                        point_msg, rope_force_from_msg, seconds_ns)
from crane_sc.nodes.diagnostics import ERROR, OK, NodeDiagnostics, rejection_counters
from crane_sc.nodes.parameters import (CRANE_SPECS, DIAGNOSTICS_SPEC, LIMIT_SPECS, NodeParameters, ParamSpec,
                                       crane_params, dt_ns, limits, read_only, topic_spec)
from crane_sc.nodes.qos import publisher_qos, subscription_qos
from crane_sc.nodes.runner import run_node

from .ukf import EstimatorDivergedError, MeasurementNoise, SwingEstimator

#: the estimator's default measurement noise: the simulated laboratory crane's sensors
LAB_NOISE = MeasurementNoise.from_sensors(SensorNoise())

__all__ = ["SwingEstimatorNode", "SPECS", "main", "estimator_from_params"]

_UKF_DEFAULTS = {k: p.default for k, p in inspect.signature(SwingEstimator).parameters.items()}
_ACC = _UKF_DEFAULTS["accel_std"]
SPECS = (
    ParamSpec("rate_hz", 100.0, "rate of /joint_states in Hz; dt = 1/rate_hz is the filter period (one predict "
              "per period)", (1.0, 1000.0), read_only=True),
    ParamSpec("use_velocity", False, "also fuse the joint velocities s', l' in m/s of /joint_states",
              read_only=True),
    ParamSpec("process_noise.s", _ACC[0], "std of the white trolley acceleration in m/s^2 (UKF process noise)",
              (1e-9, 100.0), read_only=True),
    ParamSpec("process_noise.l", _ACC[1], "std of the white rope acceleration in m/s^2 (UKF process noise)",
              (1e-9, 100.0), read_only=True),
    ParamSpec("process_noise.phi", _ACC[2], "std of the white swing acceleration in rad/s^2; small = trust the "
              "swing model near rest (see crane_estimator.ukf)", (1e-9, 100.0), read_only=True),
    ParamSpec("measurement_noise.s", LAB_NOISE.s, "std of the trolley position s in m", (1e-9, 1.0),
              read_only=True),
    ParamSpec("measurement_noise.l", LAB_NOISE.l, "std of the rope length l in m", (1e-9, 1.0), read_only=True),
    ParamSpec("measurement_noise.rope_force", LAB_NOISE.rope_force, "std of the rope force F_S in N",
              (1e-6, 1e4), read_only=True),
    ParamSpec("measurement_noise.ds", LAB_NOISE.ds, "std of the trolley velocity s' in m/s", (1e-9, 10.0),
              read_only=True),
    ParamSpec("measurement_noise.dl", LAB_NOISE.dl, "std of the rope velocity l' in m/s", (1e-9, 10.0),
              read_only=True),
    ParamSpec("initial.at_rest", True, "the load hangs still at the first measurement: start at phi = 0 with the "
              "filter's tight default uncertainty; false: phi = 0 with std initial.swing_std", read_only=True),
    ParamSpec("initial.swing_std", 0.05, "initial std of phi in rad when the swing is unknown (initial.at_rest "
              "false, and every re-initialisation)", (1e-6, 1.0), read_only=True),
    ParamSpec("initial.swing_rate_std", 0.05, "initial std of phi' in rad/s when the swing is unknown",
              (1e-6, 10.0), read_only=True),
    ParamSpec("stamp_tolerance", 1e-3, "s: a /joint_states stamp gap must be n dt within this, else it is dropped "
              "(off grid); covers the driver's update-loop jitter", (0.0, 0.1)),
    ParamSpec("rope_force_tolerance", 2e-3, "s: the latest /rope_force is fused if its stamp is this close to "
              "the /joint_states stamp, else the update runs without rope force", (0.0, 0.1)),
    ParamSpec("future_tolerance", 0.05, "s: /joint_states stamped later than the node clock plus this are "
              "dropped", (0.0, 10.0)),
    ParamSpec("max_gap", 0.5, "s: a stamp gap up to this is bridged by repeated predicts; a longer one "
              "re-initialises the filter", (0.0, 60.0)),
    ParamSpec("resync_after", 10, "consecutive /joint_states dropped as off grid or backwards after which the "
              "next one re-initialises the filter (restarted driver or simulation)", (1, 100000)),
    ParamSpec("command_timeout", 0.03, "s without a velocity command after which the drives are taken as "
              "stopped (u = 0 in predict), like the driver watchdog; default 3 periods", (1e-3, 60.0)),
    ParamSpec("joint_states_timeout", 0.05, "s without /joint_states before /diagnostics reports it stale",
              (1e-3, 60.0)),
    ParamSpec("rope_force_timeout", 0.05, "s without /rope_force before /diagnostics reports it stale",
              (1e-3, 60.0)),
    DIAGNOSTICS_SPEC,
    *CRANE_SPECS, *read_only(LIMIT_SPECS),   # the filter is built once
    topic_spec("joint_states"), topic_spec("rope_force"), topic_spec("commands"), topic_spec("state_estimate"),
    topic_spec("load_estimate"), topic_spec("diagnostics"),
)

_DROP_KINDS = ("names", "size", "nonfinite", "no_clock", "stamp_future", "stamp_duplicate", "stamp_backwards",
               "stamp_off_grid")
_COUNTERS = ("received", "published", "predicts", "bridged_predicts", "updates_without_force", "resets",
             "reinit_gap", "resyncs", *rejection_counters("dropped", _DROP_KINDS), "rope_forces",
             "rope_force_invalid", "commands", "commands_invalid", "commands_clipped", "command_timeouts")


def _validate(v: dict) -> None:
    crane_params(v)
    limits(v)
    half = 0.5 / v["rate_hz"]
    for key in ("stamp_tolerance", "rope_force_tolerance"):
        if not v[key] < half:
            raise ValueError(f"{key} = {v[key]:g} s must be below dt/2 = {half:g} s")


def estimator_from_params(v: dict) -> SwingEstimator:
    """The SwingEstimator the node runs for parameter values ``v`` (also what tests compare with)."""
    noise = MeasurementNoise(**{f.name: v["measurement_noise." + f.name]
                                for f in dataclasses.fields(MeasurementNoise)})
    return SwingEstimator(crane_params(v), dt_ns(v) * 1e-9,
                          accel_std=(v["process_noise.s"], v["process_noise.l"], v["process_noise.phi"]),
                          measurement_noise=noise, use_velocity=v["use_velocity"], accel_limits=limits(v).accel)


class SwingEstimatorNode(CraneNode):
    """/joint_states + /rope_force + command -> /crane/state_estimate, /crane/load_estimate."""

    def __init__(self, **node_kwargs):
        super().__init__("swing_estimator", **node_kwargs)
        self.params = NodeParameters(self, SPECS, validate=_validate, on_change=self._on_params)
        v = self.params.values
        self.dt_ns = dt_ns(v)
        self.estimator = estimator_from_params(v)
        self.velocity_limits = limits(v).velocity
        std = list(_UKF_DEFAULTS["initial_std"])
        std[2], std[5] = v["initial.swing_std"], v["initial.swing_rate_std"]
        self.unknown_swing_std = tuple(std)
        self.ready = False          # filter initialised from a measurement
        self.t_prev = None          # stamp of the last processed measurement, ns
        self.initialised = 0        # how many times the filter was (re-)initialised
        self._bad_in_row = 0
        self._force = None          # (stamp ns, F_S N) of the latest valid /rope_force
        self._cmds = deque(maxlen=128)  # (arrival clock ns, command) of the last valid commands
        self._cmd_stale = False
        self._diverged_window = 0

        self.pub_state = self.create_publisher(JointState, v["topics.state_estimate"], publisher_qos("state_estimate"))
        self.pub_load = self.create_publisher(PointStamped, v["topics.load_estimate"], publisher_qos("load_estimate"))
        # rope force before joint states: messages of one stamp ready together are taken in creation order
        self.create_subscription(WrenchStamped, v["topics.rope_force"], self._on_rope_force,
                                 subscription_qos("rope_force"))
        self.create_subscription(Float64MultiArray, v["topics.commands"], self._on_command,
                                 subscription_qos("commands"))
        self.create_subscription(JointState, v["topics.joint_states"], self._on_joint_states,
                                 subscription_qos("joint_states"))
        self.diag = NodeDiagnostics(self, v["topics.diagnostics"], _COUNTERS, v["diagnostics.period"],
                                    extra=self._diag_extra)
        self.diag.status(OK, "waiting for the first /joint_states")
        self.monitor = self.diag.loop("callback", self.dt_ns * 1e-9)
        self.nis = self.diag.stats("NIS", size=256)
        self.js_watch = self.diag.watch("joint_states", v["joint_states_timeout"])
        self.force_watch = self.diag.watch("rope_force", v["rope_force_timeout"])
        self._on_params(v)
        self.get_logger().info(f"UKF at dt = {self.dt_ns * 1e-6:g} ms: {v['topics.joint_states']}, "
                               f"{v['topics.rope_force']}, {v['topics.commands']} -> {v['topics.state_estimate']}")

    def _on_params(self, changed: dict) -> None:
        v = self.params.values
        self.tol_ns, self.force_tol_ns = seconds_ns(v["stamp_tolerance"]), seconds_ns(v["rope_force_tolerance"])
        self.future_ns, self.max_gap_ns = seconds_ns(v["future_tolerance"]), seconds_ns(v["max_gap"])
        self.cmd_timeout_ns, self.resync_after = seconds_ns(v["command_timeout"]), v["resync_after"]
        self.js_watch.timeout_ns = seconds_ns(v["joint_states_timeout"])
        self.force_watch.timeout_ns = seconds_ns(v["rope_force_timeout"])

    # ------------------------------------------------------------------------------------ inputs
    def _on_rope_force(self, msg: WrenchStamped) -> None:
        now = self.get_clock().now().nanoseconds
        try:
            force = rope_force_from_msg(msg)
            if self._force is not None and force[0] <= self._force[0]:
                raise MessageError("timing", f"stamp {force[0] * 1e-9:.6f} s is not after the previous "
                                             f"{self._force[0] * 1e-9:.6f} s")
            if now and force[0] - now > self.future_ns:
                raise MessageError("timing", f"stamp {force[0] * 1e-9:.6f} s is ahead of the clock")
        except MessageError as exc:   # an old or future force must not replace the newest valid one
            self.diag.count("rope_force_invalid")
            self.get_logger().warn(f"rope force dropped: {exc}", throttle_duration_sec=1.0)
            return
        self._force = force
        self.diag.count("rope_forces")
        self.force_watch.touch(now)

    def _on_command(self, msg: Float64MultiArray) -> None:
        try:
            u = command_from_msg(msg)
        except MessageError as exc:
            self.diag.count("commands_invalid")
            self.get_logger().warn(f"velocity command ignored: {exc}", throttle_duration_sec=1.0)
            return
        clipped = tuple(min(max(float(c), lo), hi) for c, (lo, hi) in zip(u, self.velocity_limits))
        if clipped != tuple(u.tolist()):
            self.diag.count("commands_clipped")
        self.diag.count("commands")
        self._cmds.append((self.get_clock().now().nanoseconds, clipped))

    def _held_command(self, t_end: int, now: int, late: bool) -> tuple:
        """The command the drives held over the period [t_end - dt, t_end) (stamps, ns): the newest valid one or,
        for a ``late`` measurement (a delayed link), the latest that arrived before t_end; zero once it was older
        than command_timeout at the start of the period (the driver's watchdog stopped the drives)."""
        if late:
            cmd = next((c for c in reversed(self._cmds) if c[0] < t_end), None)
        else:
            cmd, t_end = (self._cmds[-1] if self._cmds else None), now
        stale = cmd is None or t_end - self.dt_ns - cmd[0] > self.cmd_timeout_ns
        if stale and cmd is not None and not self._cmd_stale:
            self.diag.count("command_timeouts")
            self.get_logger().warn("no velocity command within command_timeout: predicting with u = 0",
                                   throttle_duration_sec=1.0)
        self._cmd_stale = stale
        return (0.0, 0.0) if stale else cmd[1]

    # ------------------------------------------------------------------------------- measurement
    def _on_joint_states(self, msg: JointState) -> None:
        now = self.get_clock().now().nanoseconds
        with self.monitor.at(now):
            self.diag.count("received")
            self.js_watch.touch(now)
            self._handle(msg, now)

    def _drop(self, kind: str, reason: str) -> None:
        if kind in ("stamp_backwards", "stamp_off_grid"):
            self._bad_in_row += 1
            if self.ready and self._bad_in_row >= self.resync_after:
                self.ready = False
                self.diag.count("resyncs")
                reason += f"; {self._bad_in_row} in a row: re-initialising from the next measurement"
        self.diag.reject("dropped", kind, f"joint_states dropped ({kind}): {reason}")

    def _handle(self, msg: JointState, now: int) -> None:
        if now == 0:
            return self._drop("no_clock", "no time yet (use_sim_time and no /clock received)")
        try:
            t, pos, vel = joint_state_from_msg(msg, MEASURED_JOINTS, need_velocity=self.estimator.use_velocity)
        except MessageError as exc:
            return self._drop(exc.kind, str(exc))
        if t - now > self.future_ns:
            return self._drop("stamp_future", f"stamp {t * 1e-9:.6f} s is {(t - now) * 1e-9:.3f} s ahead of the clock")
        if not self.ready:
            return self._initialise(t, pos, vel)
        gap = t - self.t_prev
        n = (gap + self.dt_ns // 2) // self.dt_ns
        if abs(gap) <= self.tol_ns:
            return self._drop("stamp_duplicate", f"stamp {t * 1e-9:.6f} s repeats the previous one")
        if gap < 0:
            return self._drop("stamp_backwards", f"stamp {t * 1e-9:.6f} s is {-gap * 1e-9:.6f} s before the previous")
        if abs(gap - n * self.dt_ns) > self.tol_ns:
            return self._drop("stamp_off_grid", f"gap {gap * 1e-9:.6f} s is not a multiple of dt = "
                                                f"{self.dt_ns * 1e-9:g} s")
        self._bad_in_row = 0
        if gap > self.max_gap_ns:
            self.diag.count("reinit_gap")
            self.get_logger().warn(f"joint_states gap of {gap * 1e-9:.3f} s > max_gap: re-initialising",
                                   throttle_duration_sec=1.0)
            return self._initialise(t, pos, vel)
        z = {"s": float(pos[0]), "l": float(pos[1])}
        if vel is not None:
            z["ds"], z["dl"] = float(vel[0]), float(vel[1])
        if self._force is not None and abs(self._force[0] - t) <= self.force_tol_ns:
            z["rope_force"] = self._force[1]
        else:
            self.diag.count("updates_without_force")
        # late: stamped a period or more before the clock (stamps and clock of one machine, within max_gap)
        late = self.dt_ns - self.tol_ns <= now - t <= self.max_gap_ns
        try:
            for i in range(n):   # the age at the start of each period, as crane_sim judges it
                self.estimator.predict(self._held_command(self.t_prev + (i + 1) * self.dt_ns, now, late))
            self.estimator.update(z)
        except EstimatorDivergedError as exc:
            self.ready = False
            self._diverged_window += 1
            self.diag.count("resets")
            self.get_logger().error(f"estimator diverged, no estimate until re-initialised: {exc}",
                                    throttle_duration_sec=1.0)
            return
        self.diag.count("predicts", n)
        if n > 1:
            self.diag.count("bridged_predicts", n - 1)
        if self.estimator.nis is not None:
            self.nis.add(self.estimator.nis)
        self.t_prev = t
        self._publish(t)

    def _initialise(self, t: int, pos, vel) -> None:
        first_at_rest = self.initialised == 0 and self.params["initial.at_rest"]
        v0 = None if vel is None else (float(vel[0]), float(vel[1]), 0.0)
        self.estimator.reset((float(pos[0]), float(pos[1]), 0.0), v0, None if first_at_rest else self.unknown_swing_std)
        self.ready, self.t_prev, self._bad_in_row = True, t, 0
        self.initialised += 1
        self.get_logger().info(f"filter initialised at t = {t * 1e-9:.3f} s, s = {pos[0]:.4f} m, l = {pos[1]:.4f} m"
                               + ("" if first_at_rest else " (swing unknown)"))
        self._publish(t)

    def _publish(self, t: int) -> None:
        est = self.estimator
        self.pub_state.publish(estimate_msg(t, est.y, est.v))
        x2, z2 = est.load_position()
        self.pub_load.publish(point_msg(t, x2, z2))
        self.diag.count("published")

    # ------------------------------------------------------------------------------- diagnostics
    def _diag_extra(self):
        if self._diverged_window:
            self.diag.status(ERROR, f"filter diverged {self._diverged_window} times in this window; "
                                    + ("re-initialised" if self.ready else "waiting for a measurement"))
            self._diverged_window = 0
        elif self.ready:
            self.diag.status(OK, "estimating")
        elif self.initialised:
            self.diag.status(OK, "re-initialising from the next measurement")
        out = [("NIS expected mean", str(3 + 2 * int(self.estimator.use_velocity))),
               ("initialisations", str(self.initialised)), ("covariance repairs", str(self.estimator.recoveries))]
        if self.ready:
            y, std = self.estimator.y, self.estimator.std
            out += [("phi [rad]", f"{y[2]:.5f}"), ("phi std [rad]", f"{std[2]:.2e}")]
        return out


def main(args=None) -> int:
    return run_node(SwingEstimatorNode, args)


if __name__ == "__main__":
    sys.exit(main())
