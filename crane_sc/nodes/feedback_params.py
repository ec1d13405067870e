"""The feedback_controller node's parameters without ROS: the spec table and the objects they build.

``SPECS`` declares every parameter (crane_sc.nodes.feedback_controller declares them with rclpy; crane_sc.embedded
and the tests read them without ROS); ``build_law`` builds the FeedbackLaw and ``supervisor_settings`` the
FeedbackSupervisor settings of a set of values, so the node and every other user of them run the same controller.
"""
from __future__ import annotations

import inspect

import numpy as np

from ..core.control import (DAMP_Q, DAMP_R, MODES, ControllerConfigError, FeedbackLaw, LQRController,
                            SlidingModeController)
from .feedback_supervisor import DampSettings, EnableTolerances, Supervision
from .parameters import (CRANE_SPECS, DIAGNOSTICS_SPEC, DRIVER_SPECS, LIMIT_SPECS, LQR_SPECS, NETWORK_SPECS,
                         REALTIME_SPECS, ParamSpec, crane_params, dt_ns, float_list, limits, lqr_tuning, seconds_ns,
                         topic_spec)

__all__ = ["SPECS", "LAW_KEYS", "MAX_GAINS", "build_law", "damping_report", "tolerances", "supervisor_settings"]

# the defaults are the runtime objects' own (one place for each): the supervisor's tolerances and bounds, the law's
_TOL, _SUP, _DAMP = EnableTolerances(), Supervision(), DampSettings()
_LAW = {k: p.default for k, p in inspect.signature(FeedbackLaw).parameters.items()}
SPECS = (
    ParamSpec("rate_hz", 100.0, "control rate in Hz; dt = 1/rate_hz must equal the feedforward's (rate limit "
              "per period, watchdog tick)", (1.0, 1000.0), read_only=True),
    ParamSpec("mode", "lqr", "feedback law: sc (u = u_d), lqr (SC+LQR, Eq. 37-39) or smc (Eq. 40-49); "
              "changeable only while stopped", choices=MODES),
    ParamSpec("autostart", False, "start tracking by itself as soon as the inputs are fresh and consistent "
              "(once; after a stop ~/enable is needed)", read_only=True),
    ParamSpec("lifecycle.start", "active", "the lifecycle state the node brings itself to at start: active "
              "(configured and activated, what `ros2 run` alone needs; tracking still waits for ~/enable unless "
              "autostart), inactive (configured; the lifecycle's activate or ~/enable activates it) or unconfigured "
              "(a lifecycle manager configures it)", choices=("active", "inactive", "unconfigured"), read_only=True),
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
    ParamSpec("enable.max_position_error", _TOL.position,
              "largest |s - s_d|, |l - l_d| in m from which tracking may start",
              (0.0, 100.0)),
    ParamSpec("enable.max_angle_error", _TOL.angle, "largest |phi - phi_d| in rad from which tracking may start",
              (0.0, 3.2)),
    ParamSpec("enable.max_velocity_error", _TOL.velocity, "largest |s' - s'_d|, |l' - l'_d| in m/s to start tracking",
              (0.0, 100.0)),
    ParamSpec("enable.max_swing_rate_error", _TOL.swing_rate, "largest |phi' - phi'_d| in rad/s to start tracking",
              (0.0, 100.0)),
    ParamSpec("enable.max_swing_std", _TOL.swing_std, "largest std of the estimated swing angle in rad (effort of "
              "/crane/state_estimate) to start tracking, and to damp; beyond it while moving the crane stops (the "
              "swing is unknown: a re-initialised estimator, foreign commands, a load-cell fault)", (1e-6, 10.0)),
    ParamSpec("supervision.max_tracking_error", _SUP.max_tracking_error,
              "m: the estimated load position further than this from "
              "the desired one stops the crane (ramp: the plan no longer describes it)", (0.001, 100.0)),
    ParamSpec("supervision.max_saturation_time", _SUP.max_saturation_ns * 1e-9,
              "s of saturated tracking commands in a row after which the "
              "crane stops (it cannot follow the plan within the limits)", (0.01, 60.0)),
    ParamSpec("supervision.coast", True, "a period without a state estimate (a late or lost one): command the "
              "feedforward plus the last feedback correction (the driver never waits); false with a lockstep "
              "simulator as the clock source (crane_sim sim_time.publish_clock), which waits for every answer"),
    ParamSpec("stop.swing_aware", _SUP.swing_aware_stop,
              "stop a moving crane along a stop trajectory of the load from its desired "
              "state (servo-constraint feedforward, within the limits; the load ends at rest) where the inputs "
              "allow it; false: always the velocity ramp (it leaves the load swinging)"),
    ParamSpec("damp.probe_distance", _DAMP.probe_distance,
              "m: ~/damp with the side of the swing unknown first moves the load this "
              "far and back, swing-free (servo-constraint feedforward), so that the trolley's acceleration shows it",
              (0.005, 2.0)),
    ParamSpec("damp.rest_speed", _DAMP.rest_speed,
              "m/s: ~/damp reports the load at rest once the peak speed of its swing "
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
              "stale (drives.timeout): crane.tau_s, tau_l. Off by default: it removes most of a drive mismatch "
              "(lab, drives x1.5: 150 -> 8-10 mm in the graph) but costs the identification's transient on drives "
              "as modelled (offline 1.9 instead of 1.1 mm; README, robustness)"),
    ParamSpec("drives.timeout", 0.5, "s: a drive estimate older than this is not used", (0.001, 60.0)),
    ParamSpec("integral.gain", _LAW["integral_gain"],
              "1/s: integral action on the estimated load position (lqr, smc): the trolley's "
              "reference moves by gain x the integral of the load's horizontal error; 0: off", (0.0, 10.0)),
    ParamSpec("integral.limit", _LAW["integral_limit"],
              "m: largest trolley reference shift of the integral action (anti-windup; it "
              "does not integrate while the command is limited either)", (0.0, 100.0)),
    ParamSpec("lqr.grid_step", _LAW["grid_step"],
              "rope-length spacing in m of the precomputed LQR gains (scheduled on the "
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
    *CRANE_SPECS, *LIMIT_SPECS, *DRIVER_SPECS, *NETWORK_SPECS,
    topic_spec("feedforward"), topic_spec("state_estimate"), topic_spec("disturbance_estimate"),
    topic_spec("drive_estimate"), topic_spec("commands"),
    topic_spec("limits"), topic_spec("diagnostics"), topic_spec("controller_state"),
)

#: Parameters the feedback law is built from: they change only while stopped.
LAW_KEYS = tuple(s.name for s in SPECS if s.name == "mode" or s.name in ("damp.q_diag", "damp.r_diag")
                  or s.name.split(".")[0] in ("lqr", "smc", "limits", "crane", "driver", "integral"))
#: most LQR gains of the rope-length grid (lqr.grid_step): about 6 ms of Riccati solution each
MAX_GAINS = 250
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


def tolerances(v: dict) -> EnableTolerances:
    return EnableTolerances(v["enable.max_position_error"], v["enable.max_angle_error"],
                            v["enable.max_velocity_error"], v["enable.max_swing_rate_error"],
                            v["enable.max_swing_std"])


def supervisor_settings(v: dict, sim_time: bool = False) -> dict:
    """FeedbackSupervisor.configure arguments of the parameter values ``v`` (the run-time changeable ones);
    ``sim_time``: periods without a command are judged on the estimates' stamps (Supervision.stamp_clock)."""
    dt = dt_ns(v)
    return dict(input_timeout_ns=seconds_ns(v["input_timeout"]), future_tol_ns=seconds_ns(v["stamp_future_tolerance"]),
                tolerances=tolerances(v), hold_when_stopped=v["hold_when_stopped"], damp_swing=v["stop.damp_swing"],
                driver_timeout_ns=seconds_ns(v["driver.command_timeout"]),
                supervision=Supervision(v["supervision.max_tracking_error"],
                                        seconds_ns(v["supervision.max_saturation_time"]), v["stop.swing_aware"],
                                        dt // 2 if v["supervision.coast"] else None, stamp_clock=sim_time),
                damp=DampSettings(probe_distance=v["damp.probe_distance"], rest_speed=v["damp.rest_speed"]))
