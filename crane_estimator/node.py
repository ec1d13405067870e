"""swing_estimator node: /joint_states, /rope_force and the drives' velocity command -> the UKF of
crane_estimator.ukf -> /crane/state_estimate (s, l, phi and rates, with their standard deviations in effort) and
/crane/load_estimate (Eq. 50).

A thin adapter: the policy (stamp grid, pairing the rope force with its joint state, the outlier gate, the
plausible rope-force range, predictions through late or lost measurements, re-initialisation, foreign commands,
the side of the swing) is crane_estimator.runtime.EstimatorRuntime; this module declares the parameters, converts
messages and publishes what the runtime returns.

- Triggered by /joint_states (the driver's rate): predict with the command the drives held since the previous
  measurement, then update with s, l (and s', l' with ``use_velocity``) and the rope force of the same stamp.
- Late or lost /joint_states (real time only): a steady-clock deadline ``dt + deadline_grace`` after the previous
  one publishes the predicted estimate of that period, at most ``predict_missing`` in a row; then nothing is
  published and the controller's watchdog stops the crane. Under use_sim_time the clock source decides when a
  period passes (crane_sim's lockstep waits for every measurement), so there are no deadlines.
- /crane/state_estimate effort = the 1-sigma uncertainties of (s, l, phi) in m, m, rad; the swing's includes an
  unresolved side of the swing, and is crane_estimator.runtime.UNKNOWN_SWING_STD while the swing is unverified
  (a second command publisher, a load-cell fault). The feedback controller tracks and damps only on a known swing.
- The load is weighed at rest (``load.*``; crane_estimator.weighing): the weighed mass replaces crane.load_mass in
  the swing model, an overload of load.rated_mass makes the swing unverified; both on /diagnostics.
- A swing sensor (``swing_sensor``): the rope angle of joint ``swing`` in /joint_states is fused when present (a
  sample without it, or with a non-finite one, is fused without it and counted); everything works without it.
- The horizontal force on the load (``disturbance.lean_std`` > 0; crane_estimator.ukf): a state of the filter,
  observable only with the swing sensor, published on /crane/disturbance_estimate with the estimate and on
  /diagnostics; the feedback controller holds the leaned load on the path with it.
- Every event (fault, re-initialisation, resolved swing) is logged once; a fault publishes /diagnostics at once.
"""
from __future__ import annotations

import math
import sys

from geometry_msgs.msg import PointStamped, Vector3Stamped, WrenchStamped
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from crane_sc.core.params import SWING_JOINT
from crane_sc.interfaces import MEASURED_JOINTS, rejection_kinds
from crane_sc.nodes.base import CraneNode, RuntimeEvents
from crane_sc.nodes.conversions import (MessageError, command_from_msg, disturbance_msg, drive_msg, estimate_msg,
                                        joint_position, joint_sample, point_msg, publication_sequence,
                                        rope_force_from_msg, seconds_ns)
from crane_sc.nodes.diagnostics import ERROR, OK, WARN, NodeDiagnostics, rejection_counters
from crane_sc.nodes.limits_sync import LimitsBoard, limit_values
from crane_sc.nodes.parameters import ConfigurationError, NodeParameters, dt_ns
from crane_sc.nodes.peers import SIM_TIME_OFF, PeerBoard
from crane_sc.nodes.qos import publisher_qos, subscription_qos
from crane_sc.nodes.runner import run_node

from .params import (NODE_TAU_RATE, RETIRED, SPECS, estimator_from_params, measurement_noise,  # noqa: F401
                     settings_from_params, validate)
from .runtime import COUNTERS, EstimatorRuntime, MeasurementRejected

__all__ = ["SwingEstimatorNode", "SPECS", "RETIRED", "main", "estimator_from_params", "measurement_noise",
           "settings_from_params"]

#: joint_states dropped: invalid messages, no clock yet (sim time), the runtime's stamp checks
_DROP_KINDS = rejection_kinds(MessageError, "no_clock", MeasurementRejected)
#: /joint_states ages at arrival (ms) beyond which a window's samples tell of a clock offset (_clock_check): all
#: stamped ahead of this host's clock by more than this ...
CLOCK_AHEAD_MS = 5.0
#: ... or all older than this (two periods: the loop would answer a measurement that old a period late)
CLOCK_BEHIND_MS = 20.0
_COUNTERS = (*COUNTERS, *rejection_counters("dropped", _DROP_KINDS), "rope_force_invalid", "commands_invalid")


class SwingEstimatorNode(RuntimeEvents, CraneNode):
    """/joint_states + /rope_force + command -> /crane/state_estimate, /crane/load_estimate."""

    def __init__(self, **node_kwargs):
        super().__init__("swing_estimator", **node_kwargs)
        retired = [f"{old} (now {new})" for old, new in RETIRED.items() if old in self._parameter_overrides]
        if retired:   # (rclpy ignores a value for an undeclared name: it would be lost without a word)
            raise ConfigurationError("swing_estimator: parameters renamed with new units: " + "; ".join(retired))
        self.params = NodeParameters(self, SPECS, validate=validate, on_change=self._on_params)
        v = self.params.values
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self.dt_ns = dt_ns(v)
        self.estimator = estimator_from_params(v)
        self.runtime = EstimatorRuntime(self.estimator, settings_from_params(v))

        self.board = LimitsBoard(self, v["topics.limits"], limit_values(v), listen=False)   # the drive model's
        self.pub_state = self.create_publisher(JointState, v["topics.state_estimate"], publisher_qos("state_estimate"))
        self.pub_load = self.create_publisher(PointStamped, v["topics.load_estimate"], publisher_qos("load_estimate"))
        # the topic exists on every estimator (crane_sc.interfaces); it carries estimates only with the state
        self.pub_dist = self.create_publisher(WrenchStamped, v["topics.disturbance_estimate"],
                                              publisher_qos("disturbance_estimate"))
        self.pub_drive = self.create_publisher(Vector3Stamped, v["topics.drive_estimate"],
                                               publisher_qos("drive_estimate"))
        # rope force before joint states: messages of one stamp ready together are taken in creation order. The
        # driver's measurements are watched by DDS too (crane_sc.nodes.peers): a lost driver host is reported
        self.peers = PeerBoard(self, v["network.deadline"], v["network.lease"], self._on_peer,
                               off=SIM_TIME_OFF if self._sim_time else None)
        self.force_peer = self.peers.watch("rope_force", "driver", WrenchStamped, v["topics.rope_force"],
                                           self._on_rope_force, subscription_qos("rope_force"))
        self.sub_cmd = self.create_subscription(Float64MultiArray, v["topics.commands"], self._on_command,
                                                subscription_qos("commands"))
        self.js_peer = self.peers.watch("joint_states", "driver", JointState, v["topics.joint_states"],
                                        self._on_joint_states, subscription_qos("joint_states"))
        self.diag = NodeDiagnostics(self, v["topics.diagnostics"], _COUNTERS, v["diagnostics.period"],
                                    extra=self._diag_extra)
        self.diag.counters = self.runtime.counts | {k: 0 for k in _COUNTERS if k not in self.runtime.counts}
        self.runtime.counts = self.diag.counters   # one dict: the runtime counts, diagnostics publishes
        self.diag.status(OK, "waiting for the first /joint_states")
        self.monitor = self.diag.loop("callback", self.dt_ns * 1e-9)
        self.nis = self.diag.stats("NIS", size=256)
        # real time: how old each /joint_states is when it arrives (this host's clock - the driver's stamp), the
        # measure of a clock offset between the hosts (_clock_check); sim time: the stamps are the clock
        self.js_age = None if self._sim_time else self.diag.stats("joint_states age at arrival [ms]", size=256)
        self.js_watch = self.diag.watch("joint_states", v["joint_states_timeout"])
        self.force_watch = self.diag.watch("rope_force", v["rope_force_timeout"])
        self._swing_missing_seen = 0   # swing readings missing or invalid, as of the last /diagnostics
        self.deadline = None
        if v["predict_missing"] > 0 and not self._sim_time:
            self.deadline = self.create_timer((self.dt_ns + seconds_ns(v["deadline_grace"])) * 1e-9, self._on_deadline,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))
            self.deadline.cancel()   # armed by the first measurement
        self._on_params(v)
        self.get_logger().info(f"UKF at dt = {self.dt_ns * 1e-6:g} ms: {v['topics.joint_states']}, "
                               f"{v['topics.rope_force']}, {v['topics.commands']} -> {v['topics.state_estimate']}")

    sub_js = property(lambda self: self.js_peer.sub)   # (made again if the driver offers no DDS watch)

    def _on_params(self, changed: dict) -> None:
        v = self.params.values
        self.runtime.cfg = settings_from_params(v)
        self.js_watch.timeout_ns = seconds_ns(v["joint_states_timeout"])
        self.force_watch.timeout_ns = seconds_ns(v["rope_force_timeout"])

    # ------------------------------------------------------------------------------------ inputs
    def _on_rope_force(self, msg: WrenchStamped) -> None:
        now = self.get_clock().now().nanoseconds
        try:
            self.runtime.on_rope_force(now, rope_force_from_msg(msg))
            self.force_watch.touch(now)
        except (MessageError, MeasurementRejected) as exc:   # an old, future or impossible force is not fused
            if getattr(exc, "kind", "") != "implausible":
                self.diag.count("rope_force_invalid")
            self.get_logger().warn(f"rope force dropped: {exc}", throttle_duration_sec=1.0)
        self._events()

    def _on_command(self, msg: Float64MultiArray, info) -> None:
        try:
            u = command_from_msg(msg)
        except MessageError as exc:
            self.diag.count("commands_invalid")
            self.get_logger().warn(f"velocity command ignored: {exc}", throttle_duration_sec=1.0)
            return
        seq = publication_sequence(info)
        self.runtime.on_command(self.get_clock().now().nanoseconds, u, self.sub_cmd.get_publisher_count(), seq)
        self._events()

    def _on_joint_states(self, msg: JointState) -> None:
        now = self.get_clock().now().nanoseconds
        with self.monitor.at(now):
            self.js_watch.touch(now)
            if now == 0:
                self.diag.reject("dropped", "no_clock", "joint_states dropped: no time yet (use_sim_time and no "
                                                        "/clock received)")
                return
            try:
                sample = joint_sample(msg, MEASURED_JOINTS, self.estimator.use_velocity,
                                      self._swing_reading if self.estimator.swing_sensor else None)
                if self.js_age is not None:
                    self.js_age.add((now - sample.t_ns) * 1e-6)
                est = self.runtime.on_joint_states(now, sample)
            except (MessageError, MeasurementRejected) as exc:
                if isinstance(exc, MessageError):   # (the runtime counts what reaches it)
                    self.diag.count("received")
                self.diag.reject("dropped", exc.kind, f"joint_states dropped ({exc.kind}): {exc}")
                self._events()
                return
            if self.deadline is not None:
                self.deadline.reset()   # the next measurement is due dt (+ grace) from now
            if est is not None:
                self._publish(est)
            self._events()

    def _swing_reading(self, msg: JointState) -> float | None:
        """The swing sensor's angle of a sample as read: None if the sample has none, NaN if it is invalid (the
        runtime counts both and fuses the sample without it)."""
        try:
            return joint_position(msg, SWING_JOINT)
        except MessageError as exc:
            self.get_logger().warn(f"swing sensor reading ignored: {exc}", throttle_duration_sec=1.0)
            return math.nan

    def _on_deadline(self) -> None:
        """The next /joint_states is late: publish the predicted estimate of its period (runtime.on_deadline)."""
        est = self.runtime.on_deadline(self.get_clock().now().nanoseconds)
        if est is None:
            self.deadline.cancel()   # no more predictions: re-armed by the next measurement
        else:
            self._publish(est)
        self._events()

    def _publish(self, est) -> None:
        self.pub_state.publish(estimate_msg(est.t_ns, est.y, est.v, est.std))
        x2, z2 = self.estimator.load_position()
        self.pub_load.publish(point_msg(est.t_ns, x2, z2))
        if self.estimator.tracks_drives:
            self.pub_drive.publish(drive_msg(est.t_ns, *self.estimator.identified_time_constants()))
        if self.estimator.disturbance:
            f, f_std = self.estimator.disturbance_force
            self.pub_dist.publish(disturbance_msg(est.t_ns, f, self.estimator.load_mass * self.estimator.p.g, f_std))
        if self.estimator.nis is not None:
            self.nis.add(self.estimator.nis)

    # ------------------------------------------------------------------------------- diagnostics
    def _diag_extra(self):
        rt = self.runtime
        if rt.diverged:
            self.diag.status(ERROR, f"filter diverged {rt.diverged} times in this window; "
                                    + ("re-initialised" if rt.ready else "waiting for a measurement"))
            rt.diverged = 0
        elif rt.foreign:
            self.diag.status(ERROR, "more than one publisher on the command topic: swing estimate unverified")
        elif rt.force_fault:
            self.diag.status(ERROR, f"load cell fault ({rt.force_fault}): swing estimate unverified")
        elif rt.overload:
            self.diag.status(ERROR, f"overload: the load weighs {rt.weigher.weighed:.4g} kg (rated "
                                    f"{rt.weigher.cfg.rated_mass:.4g} kg): swing estimate unverified")
        elif rt.drives_not_following:
            self.diag.status(ERROR, f"{rt.drives_not_following} - commands on {self.sub_cmd.topic_name}: swing "
                                    "estimate unverified")
        elif rt.ready and rt.ambiguous:
            self.diag.status(WARN, "estimating; the swing is unknown (side unresolved: it needs a trolley motion)")
        elif rt.ready:
            self.diag.status(OK, "estimating")
        elif rt.initialised:
            self.diag.status(OK, "re-initialising from the next measurement")
        now = self.get_clock().now().nanoseconds
        js_age = self.js_watch.age(now)
        if self.peers.lost or (js_age is not None and js_age * 1e9 > self.runtime.cfg.command_timeout_ns):
            # the driver's own watchdog has stopped the drives by now, if it runs at all
            gap = f"no {self.sub_js.topic_name} for {js_age:.2f} s" if js_age is not None and js_age > 0.05 else ""
            dds = "DDS: no liveliness of its publisher" if self.peers.lost else ""
            self.diag.status(ERROR, "driver lost: " + "; ".join(t for t in (gap, dds) if t))
        js_writers = self.sub_js.get_publisher_count()
        if js_writers > 1 and self.diag.level == OK:
            self.diag.status(WARN, f"{js_writers} publishers on {self.sub_js.topic_name}")
        missing = self.diag.counters["swing_missing"] + self.diag.counters["swing_invalid"]
        if missing > self._swing_missing_seen and self.diag.level == OK:   # a configured sensor that does not read
            self.diag.status(WARN, f"swing_sensor is set but {missing - self._swing_missing_seen} samples in this "
                                   "window had no valid swing joint: fused without it (the disturbance estimate "
                                   "is blind meanwhile)")
        self._swing_missing_seen = missing
        self._clock_check()
        out = []
        self.peers.report(out)
        out += [("NIS expected mean", str(3 + 2 * int(self.estimator.use_velocity) + int(self.estimator.swing_sensor))),
               ("initialisations", str(rt.initialised)), ("covariance repairs", str(self.estimator.recoveries)),
               ("command publishers", str(self.sub_cmd.get_publisher_count())),
               ("joint_states publishers", str(js_writers)),
               ("plausible rope force [N]", "{:.4g}..{:.4g}".format(*rt.cfg.force_range)),
               ("load mass model [kg]", f"{self.estimator.p.load_mass:.5g}"),
               ("load mass estimate [kg]", f"{self.estimator.load_mass:.5g}"),
               ("load weighed [kg]", "-" if rt.weigher is None or rt.weigher.weighed is None
                else f"{rt.weigher.weighed:.5g}"),
               ("swing sensor", "fused" if self.estimator.swing_sensor else "none")]
        if self.estimator.tracks_drives:
            tau_s, tau_l, sd_s, sd_l = self.estimator.time_constants
            out += [("drive time constants [s]", f"{tau_s:.4g}, {tau_l:.4g}"),
                    ("drive time constants std [s]", f"{sd_s:.2g}, {sd_l:.2g}")]
        if self.estimator.disturbance:
            f, f_std = self.estimator.disturbance_force
            out += [("disturbance force [N]", f"{f:.4g}"), ("disturbance force std [N]", f"{f_std:.3g}")]
        if rt.ready:
            e = rt.estimate()
            out += [("phi [rad]", f"{e.y[2]:.5f}"), ("phi std [rad]", f"{e.std[2]:.2e}"),
                    ("swing", "unverified" if not rt.swing_verified else ("ambiguous" if rt.ambiguous
                                                                         else "known"))]
        return out

    def _clock_check(self) -> None:
        """WARN when this window's /joint_states were all stamped ahead of this host's clock by more than
        CLOCK_AHEAD_MS (no latency makes a sample arrive before its stamp: the clocks disagree; at future_tolerance
        they are dropped), or all arrived more than CLOCK_BEHIND_MS after their stamps (a clock offset or a slow
        link; estimates that old reach the controller late, and at its input_timeout it stops)."""
        a = None if self.js_age is None else self.js_age.summary(reset=False)
        if a is None or self.diag.level != OK:
            return
        if a["max"] < -CLOCK_AHEAD_MS:
            self.diag.status(WARN, f"the driver's stamps are {-a['max']:.0f}-{-a['min']:.0f} ms ahead of this host's "
                                   f"clock: the two clocks disagree (dropped beyond future_tolerance "
                                   f"{self.runtime.cfg.future_ns * 1e-9:g} s; docs/deployment.md, Clocks)")
        elif a["min"] > CLOCK_BEHIND_MS:
            self.diag.status(WARN, f"every /joint_states arrived {a['min']:.0f} ms or more after its stamp: the "
                                   "driver's clock is behind this host's, or the link is slow (docs/deployment.md, "
                                   "Clocks)")

    # compatibility for tests and tools that read these
    @property
    def ready(self) -> bool:
        return self.runtime.ready

    @property
    def initialised(self) -> int:
        return self.runtime.initialised


def main(args=None) -> int:
    return run_node(SwingEstimatorNode, args)


if __name__ == "__main__":
    sys.exit(main())
