"""The swing_estimator node's parameters without ROS: the spec table and the objects they build.

``SPECS`` declares every parameter (crane_estimator.node declares them with rclpy; crane_sc.embedded and the tests
read them without ROS); ``estimator_from_params`` and ``settings_from_params`` build the SwingEstimator and the
EstimatorRuntime settings of a set of values, so the node and every other user of them run the same filter.
"""
from __future__ import annotations

import inspect

from crane_sc.core.params import SensorNoise
from crane_sc.nodes.parameters import (CRANE_SPECS, DIAGNOSTICS_SPEC, DRIVER_SPECS, LIMIT_SPECS, NETWORK_SPECS,
                                       REALTIME_SPECS, ParamSpec, crane_params, dt_ns, limits, read_only, seconds_ns,
                                       topic_spec)

from .runtime import EstimatorSettings, rope_force_range
from .ukf import NODE_LEAN_STD, NODE_TAU_RATE, ROPE_FORCE_RELATIVE, MeasurementNoise, ProcessNoise, SwingEstimator
from .weighing import WeighingSettings

__all__ = ["SPECS", "RETIRED", "LAB_NOISE", "validate", "estimator_from_params", "measurement_noise",
           "settings_from_params"]

#: the estimator's default measurement noise: the simulated laboratory crane's sensors
LAB_NOISE = MeasurementNoise.from_sensors(SensorNoise())
#: parameters of earlier releases in other units: a params file that still sets them is refused with the new name
RETIRED = {"process_noise.s": "process_noise.drive_accel_s", "process_noise.l": "process_noise.drive_accel_l",
           "process_noise.phi": "process_noise.load_accel (m/s^2 on the load, not rad/s^2)",
           "measurement_noise.rope_force": "measurement_noise.rope_force_relative (a fraction of m g, not N)"}

_UKF_DEFAULTS = {k: p.default for k, p in inspect.signature(SwingEstimator).parameters.items()}
_RUNTIME_DEFAULTS = EstimatorSettings(dt_ns=10_000_000)
_WEIGH_OVERLOAD = WeighingSettings(rated_mass=0.0).overload
_PN = _UKF_DEFAULTS["process_noise"]
SPECS = (
    ParamSpec("rate_hz", 100.0, "rate of /joint_states in Hz; dt = 1/rate_hz is the filter period (one predict "
              "per period)", (1.0, 1000.0), read_only=True),
    ParamSpec("use_velocity", False, "also fuse the joint velocities s', l' in m/s of /joint_states",
              read_only=True),
    ParamSpec("swing_sensor", False, "the crane has a swing sensor: fuse the rope angle phi (rad) of joint swing in "
              "/joint_states when a sample carries it (it removes the rope force's sign ambiguity and makes the "
              "disturbance force observable)", read_only=True),
    ParamSpec("disturbance.lean_std", NODE_LEAN_STD,
              "rad: with swing_sensor, estimate the horizontal force on the load "
              "(wind) as a Gauss-Markov state whose stationary std is the lean it causes, a_d = g x this "
              "(crane_estimator.ukf; without the swing sensor it is not observable and not estimated); published on "
              "topics.disturbance_estimate. 0: not estimated", (0.0, 0.5), read_only=True),
    ParamSpec("disturbance.time_constant", _PN.disturbance_time, "s: correlation time of the estimated disturbance "
              "(a steady wind is followed; without evidence it returns to zero)", (0.1, 3600.0), read_only=True),
    ParamSpec("process_noise.drive_accel_s", _PN.drive_accel[0], "m/s^2: std of the white trolley acceleration "
              "besides the drive model (UKF process noise); small: a velocity drive follows its command, and a "
              "large value turns encoder noise into a phantom swing (see crane_estimator.ukf)", (1e-9, 100.0),
              read_only=True),
    ParamSpec("process_noise.drive_accel_l", _PN.drive_accel[1], "m/s^2: the same for the hoist", (1e-9, 100.0),
              read_only=True),
    ParamSpec("process_noise.load_accel", _PN.load_accel, "m/s^2: std of the white horizontal acceleration of the "
              "load (wind, pushes): the swing's process noise is this / l; small = trust the swing model near rest "
              "(see crane_estimator.ukf)", (1e-9, 100.0), read_only=True),
    ParamSpec("process_noise.mass_rate", _PN.mass_rate, "1/sqrt(s): random walk of the filter's load-mass ratio "
              "(estimated mass / crane.load_mass; see crane_estimator.ukf)", (1e-9, 1.0), read_only=True),
    ParamSpec("process_noise.mass_std", _PN.mass_std, "initial std of the load-mass ratio: how far crane.load_mass "
              "may be off (a fraction)", (1e-6, 1.0), read_only=True),
    ParamSpec("process_noise.tau_rate", NODE_TAU_RATE, "1/sqrt(s): track the drives' time constants on line, a "
              "random walk of their ratios to crane.tau_s, tau_l (drives that differ from their data sheet; see "
              "crane_estimator.ukf); 0: use crane.tau_s, tau_l as they are (the paper's filter, and the offline "
              "loop's default)", (0.0, 1.0), read_only=True),
    ParamSpec("process_noise.tau_std", _PN.tau_std, "initial std of those ratios (a fraction)", (1e-6, 1.0),
              read_only=True),
    ParamSpec("measurement_noise.s", LAB_NOISE.s, "std of the trolley position s in m", (1e-9, 1.0),
              read_only=True),
    ParamSpec("measurement_noise.l", LAB_NOISE.l, "std of the rope length l in m", (1e-9, 1.0), read_only=True),
    ParamSpec("measurement_noise.rope_force_relative", ROPE_FORCE_RELATIVE, "std of the rope force F_S as a "
              "fraction of the load's weight m g (crane.load_mass): the same setting weighs the load cell alike for "
              "13 kg and 40 t", (1e-7, 1.0), read_only=True),
    ParamSpec("measurement_noise.ds", LAB_NOISE.ds, "std of the trolley velocity s' in m/s", (1e-9, 10.0),
              read_only=True),
    ParamSpec("measurement_noise.dl", LAB_NOISE.dl, "std of the rope velocity l' in m/s", (1e-9, 10.0),
              read_only=True),
    ParamSpec("measurement_noise.swing", LAB_NOISE.swing, "std of the swing sensor's rope angle in rad "
              "(swing_sensor)", (1e-9, 1.0), read_only=True),
    ParamSpec("load.weigh", True, "weigh the load at rest from the rope force and use the weighed mass in the swing "
              "model (crane_estimator.weighing; a load picked up or crane.load_mass not exact)", read_only=True),
    ParamSpec("load.rated_mass", 0.0, "kg: the crane's rated load; a weighed load above load.overload times it is an "
              "overload (swing unverified: the controller does not move it); 0: no rating, no overload check",
              (0.0, 1e6), read_only=True),
    ParamSpec("load.overload", _WEIGH_OVERLOAD,
              "fraction of load.rated_mass above which a weighed load is an overload (hoists' "
              "overload cut-outs: 1.1)", (1.0, 10.0), read_only=True),
    ParamSpec("load.min_mass", 0.0, "kg: a weighed mass below this is no load on the hook (the mass in use stays)",
              (0.0, 1e6), read_only=True),
    ParamSpec("initial.at_rest", _RUNTIME_DEFAULTS.at_rest_first,
              "the load hangs still at the first measurement: start at phi = 0 with the "
              "filter's tight default uncertainty; false: phi = 0 with std initial.swing_std", read_only=True),
    ParamSpec("initial.swing_std", _RUNTIME_DEFAULTS.unknown_std[2],
              "initial std of phi in rad when the swing is unknown (initial.at_rest "
              "false, and every re-initialisation)", (1e-6, 1.0), read_only=True),
    ParamSpec("initial.swing_rate_std", _RUNTIME_DEFAULTS.unknown_std[5],
              "initial std of phi' in rad/s when the swing is unknown",
              (1e-6, 10.0), read_only=True),
    ParamSpec("stamp_tolerance", _RUNTIME_DEFAULTS.stamp_tol_ns * 1e-9,
              "s: a /joint_states stamp gap must be n dt within this, else it is dropped "
              "(off grid); covers the driver's update-loop jitter", (0.0, 0.1)),
    ParamSpec("rope_force_tolerance", _RUNTIME_DEFAULTS.force_tol_ns * 1e-9,
              "s: a /rope_force is fused with the /joint_states whose stamp is this "
              "close, whichever arrives first", (0.0, 0.1)),
    ParamSpec("future_tolerance", _RUNTIME_DEFAULTS.future_ns * 1e-9,
              "s: /joint_states stamped later than the node clock plus this are "
              "dropped", (0.0, 10.0)),
    ParamSpec("max_gap", _RUNTIME_DEFAULTS.max_gap_ns * 1e-9,
              "s: a stamp gap up to this is bridged by repeated predicts; a longer one "
              "re-initialises the filter", (0.0, 60.0)),
    ParamSpec("resync_time", _RUNTIME_DEFAULTS.resync_ns * 1e-9, "s with only off-grid or backward /joint_states "
              "(none on the grid) after which the next one re-initialises the filter (a restarted driver or "
              "simulation); a flood of off-grid messages between on-grid ones is only dropped", (0.0, 60.0)),
    ParamSpec("predict_missing", _RUNTIME_DEFAULTS.max_predictions, "late or lost /joint_states: periods in a "
              "row whose predicted estimate is published at the deadline (real time); 0: none", (0, 100), read_only=True),
    ParamSpec("deadline_grace", 0.005, "s after dt past the previous /joint_states (steady clock) at which the "
              "next counts as late", (0.0, 1.0), read_only=True),
    ParamSpec("gate_sigma", _RUNTIME_DEFAULTS.gate, "outlier gate: s, l further than this many sigma of the "
              "innovation (and gate_floor) from the prediction are not fused", (1.0, 1e6)),
    ParamSpec("gate_floor", _RUNTIME_DEFAULTS.gate_floor, "m: s, l closer than this to the prediction are never "
              "outliers (drives that differ from the model leave persistent innovations of millimetres)",
              (0.0, 10.0)),
    ParamSpec("outlier_limit", _RUNTIME_DEFAULTS.outlier_limit, "measurements in a row outside the gate after which "
              "the filter re-initialises from the measurement (swing unknown)", (1, 100000)),
    ParamSpec("rope_force_margin", 0.2, "plausible rope force: what the load can produce within the limits "
              "(Eq. 7), widened by this fraction of m g and 6 load-cell sigma; outside it is rejected", (0.0, 10.0),
              read_only=True),
    ParamSpec("rope_force_fault_time", _RUNTIME_DEFAULTS.force_fault_ns * 1e-9, "s without a plausible rope force "
              "while /joint_states arrive: load-cell fault, the swing estimate is unverified (the controller "
              "stops)", (0.01, 60.0)),
    ParamSpec("joint_states_timeout", 0.05, "s without /joint_states before /diagnostics reports it stale",
              (1e-3, 60.0)),
    ParamSpec("rope_force_timeout", 0.05, "s without /rope_force before /diagnostics reports it stale",
              (1e-3, 60.0)),
    DIAGNOSTICS_SPEC, *REALTIME_SPECS,
    *CRANE_SPECS, *read_only(LIMIT_SPECS), *DRIVER_SPECS, *NETWORK_SPECS,   # the filter is built once
    topic_spec("joint_states"), topic_spec("rope_force"), topic_spec("commands"), topic_spec("state_estimate"),
    topic_spec("load_estimate"), topic_spec("disturbance_estimate"), topic_spec("drive_estimate"), topic_spec("limits"),
    topic_spec("diagnostics"),
)

def validate(v: dict) -> None:
    crane_params(v)
    limits(v)
    half = 0.5 / v["rate_hz"]
    for key in ("stamp_tolerance", "rope_force_tolerance"):
        if not v[key] < half:
            raise ValueError(f"{key} = {v[key]:g} s must be below dt/2 = {half:g} s")


def measurement_noise(v: dict) -> MeasurementNoise:
    """The UKF's measurement noise of parameter values ``v`` (the rope force's in N from its fraction of m g)."""
    p = crane_params(v)
    return MeasurementNoise(s=v["measurement_noise.s"], l=v["measurement_noise.l"], ds=v["measurement_noise.ds"],
                            dl=v["measurement_noise.dl"], swing=v["measurement_noise.swing"],
                            rope_force=1.0).with_rope_force_relative(
        v["measurement_noise.rope_force_relative"], p.load_mass * p.g)


def estimator_from_params(v: dict) -> SwingEstimator:
    """The SwingEstimator the node runs for parameter values ``v`` (also what tests compare with)."""
    p = crane_params(v)
    pn = ProcessNoise(drive_accel=(v["process_noise.drive_accel_s"], v["process_noise.drive_accel_l"]),
                      load_accel=v["process_noise.load_accel"], mass_rate=v["process_noise.mass_rate"],
                      mass_std=v["process_noise.mass_std"], tau_rate=v["process_noise.tau_rate"],
                      tau_std=v["process_noise.tau_std"],
                      disturbance_std=p.g * v["disturbance.lean_std"] if v["swing_sensor"] else 0.0,
                      disturbance_time=v["disturbance.time_constant"])
    return SwingEstimator(p, dt_ns(v) * 1e-9, process_noise=pn, measurement_noise=measurement_noise(v),
                          use_velocity=v["use_velocity"], accel_limits=limits(v).accel, swing_sensor=v["swing_sensor"])


def settings_from_params(v: dict) -> EstimatorSettings:
    """The EstimatorRuntime settings of parameter values ``v``."""
    std = list(_UKF_DEFAULTS["initial_std"])
    std[2], std[5] = v["initial.swing_std"], v["initial.swing_rate_std"]
    lim = limits(v)
    return EstimatorSettings(
        dt_ns=dt_ns(v), stamp_tol_ns=seconds_ns(v["stamp_tolerance"]), force_tol_ns=seconds_ns(v["rope_force_tolerance"]),
        future_ns=seconds_ns(v["future_tolerance"]), max_gap_ns=seconds_ns(v["max_gap"]),
        resync_ns=seconds_ns(v["resync_time"]), command_timeout_ns=seconds_ns(v["driver.command_timeout"]),
        rearm_on_zero=v["driver.rearm_on_zero"],
        max_predictions=v["predict_missing"], gate=v["gate_sigma"], gate_floor=v["gate_floor"],
        outlier_limit=v["outlier_limit"],
        force_range=_force_range(v, lim),
        force_fault_ns=seconds_ns(v["rope_force_fault_time"]), velocity_limits=lim.velocity,
        at_rest_first=v["initial.at_rest"], unknown_std=tuple(std), weighing=_weighing(v))


def _weighing(v: dict) -> WeighingSettings | None:
    if not v["load.weigh"]:
        return None
    return WeighingSettings(rated_mass=v["load.rated_mass"], overload=v["load.overload"], min_mass=v["load.min_mass"])


def _force_range(v: dict, lim) -> tuple:
    """The rope forces the load can produce (rope_force_range); with weighing, of every load from load.min_mass (if
    set, else crane.load_mass) to 1.25 x the rated (an overload is weighed and reported as one, not taken for a
    load-cell fault)."""
    p, noise = crane_params(v), measurement_noise(v).rope_force
    if not v["load.weigh"]:
        return rope_force_range(p, lim, noise, v["rope_force_margin"])
    heaviest = max(p.load_mass, 1.25 * v["load.rated_mass"])
    lightest = p.with_(load_mass=v["load.min_mass"]) if v["load.min_mass"] > 0.0 else p   # (no floor given: the model)
    return (rope_force_range(lightest, lim, noise, v["rope_force_margin"])[0],
            rope_force_range(p.with_(load_mass=heaviest), lim, noise, v["rope_force_margin"])[1])
