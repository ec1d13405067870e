"""feedback_controller node: feedforward + state estimate -> velocity command (Sect. 5, Eq. 37-49).

Subscribes /crane/feedforward (u_d, y_d, v_d, v_d' per period, sc_feedforward) and /crane/state_estimate
(swing_estimator, with the estimate's standard deviations in effort); publishes /velocity_controller/commands
[u_s, u_l] in m/s, one command per period, computed by crane_sc.core.control.FeedbackLaw (``mode`` sc: u = u_d;
lqr: u = u_d - K [y~; v~], K scheduled on the desired rope length; smc: Eq. 42), velocity-, rate- and
travel-limited. The state machine (matching, tracking / stopping / stopped, watchdog, supervision, swing-aware
stops, damping) is crane_sc.nodes.feedback_supervisor; this module is its ROS surface.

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

Drives (``drives.use_estimate``): /crane/drive_estimate gives the time constants the estimator identified; the SMC's
drive inverse takes them (FeedbackLaw.set_drive_time_constants), the model's when none is fresh.
"""
from __future__ import annotations

import sys
import time

import numpy as np
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from ..core.control import (DAMP_Q, DAMP_R, MODES, ControllerConfigError, FeedbackLaw, LQRController,
                            SlidingModeController)
from .base import CraneNode
from .conversions import (MessageError, command_msg, disturbance_from_msg, drive_from_msg, estimate_from_msg,
                          estimate_std_from_msg, feedforward_from_msg, seconds_ns)
from .diagnostics import ERROR, OK, WARN, NodeDiagnostics, rejection_counters
from .limits_sync import DRIVE_NODES, LimitsBoard, limit_values
from .feedback_supervisor import (STOPPED, STOPPING, TRACKING, DampSettings, EnableTolerances, FeedbackSupervisor,
                                  InputRejected, Supervision)
from .parameters import (CRANE_SPECS, DIAGNOSTICS_SPEC, DRIVER_SPECS, LIMIT_SPECS, LQR_SPECS, REALTIME_SPECS,
                         NodeParameters, ParamSpec, crane_params, dt_ns, float_list, limits, lqr_tuning,
                         topic_spec)
from .qos import publisher_qos, subscription_qos
from .runner import run_node

__all__ = ["FeedbackController", "SPECS", "build_law", "main"]

SPECS = (
    ParamSpec("rate_hz", 100.0, "control rate in Hz; dt = 1/rate_hz must equal the feedforward's (rate limit "
              "per period, watchdog tick)", (1.0, 1000.0), read_only=True),
    ParamSpec("mode", "lqr", "feedback law: sc (u = u_d), lqr (SC+LQR, Eq. 37-39) or smc (Eq. 40-49); "
              "changeable only while stopped", choices=MODES),
    ParamSpec("autostart", False, "start tracking by itself as soon as the inputs are fresh and consistent "
              "(once; after a stop ~/enable is needed)", read_only=True),
    ParamSpec("hold_when_stopped", True, "keep publishing zero commands while stopped (feeds the driver's command "
              "watchdog and the simulator's lockstep); false: silent once the ramp reached zero"),
    ParamSpec("stop.damp_swing", True, "after a stop from tracking, once the command ramped to zero and while "
              "estimates arrive: hold the trolley and hoist where they came to rest and damp the swing with the "
              "feedback law (lqr, smc; sc has no feedback); false: hold zero velocity, the swing stays"),
    ParamSpec("input_timeout", 0.1, "s (node clock) after which a state estimate or feedforward counts as stale: "
              "tracking stops. Until then the command of each period goes on from the feedforward (and the "
              "estimator predicts through late measurements), so no single late or lost sample stops a moving "
              "crane; as driver.command_timeout it is part of the stopping distance the travel guard keeps",
              (0.001, 10.0)),
    ParamSpec("stamp_tolerance", 1e-6, "s a stamp may lie off the matching grid (feedforward window "
              "(t - dt - tol, t + tol] of an estimate stamped t)", (0.0, 0.1), read_only=True),
    ParamSpec("stamp_future_tolerance", 0.05, "s an input stamp may lie ahead of the node clock before it is "
              "dropped", (0.0, 10.0)),
    ParamSpec("enable.max_position_error", 0.05, "largest |s - s_d|, |l - l_d| in m from which tracking may start",
              (0.0, 100.0)),
    ParamSpec("enable.max_angle_error", 0.05, "largest |phi - phi_d| in rad from which tracking may start",
              (0.0, 3.2)),
    ParamSpec("enable.max_velocity_error", 0.05, "largest |s' - s'_d|, |l' - l'_d| in m/s to start tracking",
              (0.0, 100.0)),
    ParamSpec("enable.max_swing_rate_error", 0.1, "largest |phi' - phi'_d| in rad/s to start tracking",
              (0.0, 100.0)),
    ParamSpec("enable.max_swing_std", 0.01, "largest std of the estimated swing angle in rad (effort of "
              "/crane/state_estimate) to start tracking, and to damp; beyond it while moving the crane stops (the "
              "swing is unknown: a re-initialised estimator, foreign commands, a load-cell fault)", (1e-6, 10.0)),
    ParamSpec("supervision.max_tracking_error", 0.25, "m: the estimated load position further than this from "
              "the desired one stops the crane (ramp: the plan no longer describes it)", (0.001, 100.0)),
    ParamSpec("supervision.max_saturation_time", 0.5, "s of saturated tracking commands in a row after which the "
              "crane stops (it cannot follow the plan within the limits)", (0.01, 60.0)),
    ParamSpec("supervision.coast", True, "a period without a state estimate (a late or lost one): command the "
              "feedforward plus the last feedback correction (the driver never waits); false with a lockstep "
              "simulator as the clock source (crane_sim sim_time.publish_clock), which waits for every answer"),
    ParamSpec("stop.swing_aware", True, "stop a moving crane along a stop trajectory of the load from its desired "
              "state (servo-constraint feedforward, within the limits; the load ends at rest) where the inputs "
              "allow it; false: always the velocity ramp (it leaves the load swinging)"),
    ParamSpec("damp.probe_distance", 0.1, "m: ~/damp with the side of the swing unknown first moves the load this "
              "far and back, swing-free (servo-constraint feedforward), so that the trolley's acceleration shows it",
              (0.005, 2.0)),
    ParamSpec("damp.rest_speed", 0.01, "m/s: ~/damp reports the load at rest once the peak speed of its swing "
              "and its speed stay below this for 1 s (below trajectory_generator resync.max_speed)", (1e-4, 1.0)),
    ParamSpec("damp.q_diag", list(DAMP_Q), "state weights of the damping LQR (damped hold, ~/damp; Eq. 37) on "
              "[s, l, phi, s', l', phi'] errors in SI units, >= 0; default: swing damping ratio 0.5-0.75 over the "
              "rope range (Table 3's tracking weights give 0.04-0.16)"),
    ParamSpec("damp.r_diag", list(DAMP_R), "input weights of the damping LQR on [u_s, u_l] in m/s, > 0"),
    *LQR_SPECS,
    ParamSpec("disturbance.compensate", True, "hold the leaned load on the path with the estimated horizontal "
              "force (topics.disturbance_estimate, from a swing_estimator with disturbance.lean_std > 0); no "
              "estimate: nothing changes"),
    ParamSpec("disturbance.timeout", 0.5, "s: a disturbance estimate older than this is not used (a_d = 0)",
              (0.001, 60.0)),
    ParamSpec("drives.use_estimate", False, "smc: take the drives' time constants the estimator identified "
              "(topics.drive_estimate) into the law's drive inverse, each within 0.25-4 x crane.tau_*; none or "
              "stale (drives.timeout): crane.tau_s, tau_l. Off by default: offline it removes most of a drive "
              "mismatch, but in the node graph one run in nine ended 0.1 m off (README, robustness)"),
    ParamSpec("drives.timeout", 0.5, "s: a drive estimate older than this is not used", (0.001, 60.0)),
    ParamSpec("integral.gain", 0.0, "1/s: integral action on the estimated load position (lqr, smc): the trolley's "
              "reference moves by gain x the integral of the load's horizontal error; 0: off", (0.0, 10.0)),
    ParamSpec("integral.limit", 0.5, "m: largest trolley reference shift of the integral action (anti-windup; it "
              "does not integrate while the command is limited either)", (0.0, 100.0)),
    ParamSpec("lqr.grid_step", 0.1, "rope-length spacing in m of the precomputed LQR gains (scheduled on the "
              "desired rope length)", (0.001, 10.0)),
    ParamSpec("smc.theta_a", [1.0, 0.0, 0.0, 1.0], "SMC Theta_a (Eq. 40), 2x2 row-major, dimensionless "
              "(Table 3: I2)"),
    ParamSpec("smc.lambda_a", [0.5, 0.0, 0.0, 0.5], "SMC Lambda_a (Eq. 40), 2x2 row-major in 1/s "
              "(Table 3: 0.5 I2)"),
    ParamSpec("smc.theta_u", [1.5, 0.0], "SMC Theta_u (Eq. 40) in m (Table 3: [1.5, 0])"),
    ParamSpec("smc.lambda_u", [-5.0, 0.0], "SMC Lambda_u (Eq. 40) in m/s (Table 3: [-5, 0])"),
    ParamSpec("smc.kappa", [1.0, 1.0], "SMC reaching gains kappa (Eq. 42) in m/s^2, > 0 (Table 3: [1, 1])"),
    ParamSpec("smc.phi", [1.0, 0.0, 0.0, 1.0], "SMC boundary layer Phi (Eq. 42), 2x2 row-major in m/s, symmetric "
              "positive definite (Table 3: I2)"),
    DIAGNOSTICS_SPEC, *REALTIME_SPECS,
    *CRANE_SPECS, *LIMIT_SPECS, *DRIVER_SPECS,
    topic_spec("feedforward"), topic_spec("state_estimate"), topic_spec("disturbance_estimate"),
    topic_spec("drive_estimate"), topic_spec("commands"),
    topic_spec("limits"), topic_spec("diagnostics"),
)

#: Parameters the feedback law is built from: they change only while stopped.
_LAW_KEYS = tuple(s.name for s in SPECS if s.name == "mode" or s.name in ("damp.q_diag", "damp.r_diag")
                  or s.name.split(".")[0] in ("lqr", "smc", "limits", "crane", "driver", "integral"))
#: most LQR gains of the rope-length grid (lqr.grid_step): about 6 ms of Riccati solution each
MAX_GAINS = 250
_DROP_KINDS = ("names", "size", "nonfinite", "timing", "stamp_future", "stamp_duplicate", "stamp_backwards",
               "stamp_stale")
_COUNTERS = ("estimates", "feedforwards", "disturbance_estimates", "disturbance_stale", "drive_estimates",
             *rejection_counters("dropped", _DROP_KINDS), "disturbance_invalid", "drive_invalid")


def build_law(v: dict) -> FeedbackLaw:
    """FeedbackLaw of the parameter values ``v`` (raises ControllerConfigError / ParameterError with the reason)."""
    lqr = lqr_tuning(v)
    m2 = lambda key: np.reshape(float_list(v[key], 4, key), (2, 2))  # noqa: E731
    smc = dict(theta_a=m2("smc.theta_a"), lambda_a=m2("smc.lambda_a"),
               theta_u=float_list(v["smc.theta_u"], 2, "smc.theta_u"),
               lambda_u=float_list(v["smc.lambda_u"], 2, "smc.lambda_u"),
               kappa=float_list(v["smc.kappa"], 2, "smc.kappa"), phi=m2("smc.phi"))
    damp = dict(Q=np.diag(float_list(v["damp.q_diag"], 6, "damp.q_diag")),
                R=np.diag(float_list(v["damp.r_diag"], 2, "damp.r_diag")))
    p, lim, dt = crane_params(v), limits(v), dt_ns(v) * 1e-9
    # the tuning of the other modes is checked too, so that a later mode switch cannot fail
    if v["mode"] != "lqr":
        LQRController(p, lim, dt, **lqr)
    if v["mode"] != "smc":
        SlidingModeController(p, lim, dt, **smc)
    gains = int((lim.l[1] - lim.l[0]) / v["lqr.grid_step"]) + 2
    if gains > MAX_GAINS:
        raise ControllerConfigError(f"lqr.grid_step = {v['lqr.grid_step']:g} m gives {gains} LQR gains over the rope "
                                    f"range {lim.l} m (at most {MAX_GAINS}: each takes a Riccati solution, and the "
                                    "rebuild blocks the controller)")
    # the travel guard brakes as if the last command ran for the driver's watchdog first (a dead controller)
    lag = v["driver.command_timeout"] + 2.0 * dt
    return FeedbackLaw(v["mode"], p, lim, dt, lqr=lqr, smc=smc, schedule=True, grid_step=v["lqr.grid_step"],
                       stop_lag=lag, damp=damp, integral_gain=v["integral.gain"], integral_limit=v["integral.limit"])


_LAW_NAMES = {"track": "tracking", "damp": "damping law"}


def damping_report(law: FeedbackLaw, points: int = 5) -> list:
    """/diagnostics entries: the closed-loop damping ratio of the pendulum mode over the rope range (``points``
    lengths), of the tracking LQR and of the damping law (FeedbackLaw.pendulum_damping)."""
    lo, hi = law.limits.l
    ls = [lo + (hi - lo) * i / (points - 1) for i in range(points)]
    rows = []
    for name, zetas in law.pendulum_damping(ls).items():
        rows.append((f"pendulum damping ratio, {_LAW_NAMES[name]} [at l = " + ", ".join(f"{l:.3g}" for l in ls) + " m]",
                     ", ".join(f"{z:.2f}" for z in zetas)))
    return rows


def _tolerances(v: dict) -> EnableTolerances:
    return EnableTolerances(v["enable.max_position_error"], v["enable.max_angle_error"],
                            v["enable.max_velocity_error"], v["enable.max_swing_rate_error"],
                            v["enable.max_swing_std"])


def _settings(v: dict, sim_time: bool = False) -> dict:
    """FeedbackSupervisor.configure arguments of the parameter values ``v`` (the run-time changeable ones);
    ``sim_time``: periods without a command are judged on the estimates' stamps (Supervision.stamp_clock)."""
    dt = dt_ns(v)
    return dict(input_timeout_ns=seconds_ns(v["input_timeout"]), future_tol_ns=seconds_ns(v["stamp_future_tolerance"]),
                tolerances=_tolerances(v), hold_when_stopped=v["hold_when_stopped"], damp_swing=v["stop.damp_swing"],
                driver_timeout_ns=seconds_ns(v["driver.command_timeout"]),
                supervision=Supervision(v["supervision.max_tracking_error"],
                                        seconds_ns(v["supervision.max_saturation_time"]), v["stop.swing_aware"],
                                        dt // 2 if v["supervision.coast"] else None, stamp_clock=sim_time),
                damp=DampSettings(probe_distance=v["damp.probe_distance"], rest_speed=v["damp.rest_speed"]))


class FeedbackController(CraneNode):
    """/crane/feedforward + /crane/state_estimate -> /velocity_controller/commands (one per estimate)."""

    def __init__(self, **node_kwargs):
        super().__init__("feedback_controller", **node_kwargs)
        self.supervisor = self.board = None
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self._candidate = None     # (law-key values, FeedbackLaw) built by the last successful validation
        self._damping = []         # /diagnostics rows of the law in force (damping_report)
        self.params = NodeParameters(self, SPECS, validate=self._validate, on_change=self._on_params)
        v = self.params.values
        self.dt_ns = dt_ns(v)
        self.supervisor = FeedbackSupervisor(self._take_law(v), self.dt_ns, seconds_ns(v["stamp_tolerance"]),
                                             autostart=v["autostart"], **_settings(v, self._sim_time))

        self.pub = self.create_publisher(Float64MultiArray, v["topics.commands"], publisher_qos("commands"))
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
        self.get_logger().info(f"mode {v['mode']} at {v['rate_hz']:g} Hz: {v['topics.feedforward']} + "
                               f"{v['topics.state_estimate']} -> {v['topics.commands']}; "
                               f"{'autostart' if v['autostart'] else 'disabled until ~/enable'}")

    # ------------------------------------------------------------------------------------- parameters
    def _law_values(self, v: dict) -> tuple:
        return tuple((k, tuple(v[k]) if not isinstance(v[k], (str, bool, int, float)) else v[k])
                     for k in _LAW_KEYS)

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
        if any(k in _LAW_KEYS for k in changed):
            sup.set_law(self._take_law(v))
            self.get_logger().info(f"feedback law rebuilt: mode {v['mode']}")
        sup.configure(**_settings(v, self._sim_time))
        self.watch_est.timeout_ns = self.watch_ff.timeout_ns = sup.timeout_ns
        if any(k.startswith("limits.") for k in changed):
            self.board.publish(limit_values(v))

    # ------------------------------------------------------------------------------------- callbacks
    def _on_estimate(self, msg: JointState) -> None:
        now = self.get_clock().now().nanoseconds
        with self.monitor.at(now):
            self.diag.count("estimates")
            try:
                t_ns, y, v = estimate_from_msg(msg)
                self.supervisor.a_d = self._disturbance_now(now)
                self._drive_model(now)
                cmd = self.supervisor.on_estimate(now, t_ns, y, v, estimate_std_from_msg(msg))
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

    def _report(self) -> None:
        """Log every change of state or reason once (a trip seen in any callback; issue 10, case 12)."""
        sup = self.supervisor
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
        response.success, response.message = self.supervisor.damp(self.get_clock().now().nanoseconds)
        if response.success:   # (rclpy loggers refuse two severities from one call site)
            self.get_logger().info(f"~/damp: {response.message}")
        else:
            self.get_logger().warn(f"~/damp refused: {response.message}")
        self._reported = (self.supervisor.state, self.supervisor.reason)
        return response

    def _srv_enable(self, request, response):
        if not request.data:
            self.supervisor.stop("disabled by ~/enable false")
            response.success, response.message = True, self.supervisor.reason
        else:
            response.success, response.message = self.supervisor.enable(self.get_clock().now().nanoseconds)
        self._reported = (self.supervisor.state, self.supervisor.reason)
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
        return [("mode", self.params["mode"]), ("state", sup.state), ("enabled", str(sup.state == TRACKING)),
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
