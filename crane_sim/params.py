"""The crane_sim node's parameters without ROS: the spec table and the simulated plant they configure.

``SPECS`` declares every parameter (crane_sim.node declares them with rclpy; the tests and offline tools read them
without ROS); ``plant_config_from_params`` and ``initial_state`` give the plant the node simulates.
"""
from __future__ import annotations

import dataclasses

from crane_sc.core.params import CraneParams, SensorNoise
from crane_sc.nodes.parameters import (CRANE_SPECS, DIAGNOSTICS_SPEC, DRIVER_SPECS, LIMIT_SPECS, NETWORK_SPECS,
                                       REALTIME_SPECS, SENSOR_SPECS, ParamSpec, crane_params, dt_ns, limits, read_only,
                                       seconds_ns, topic_spec)

from .plant import CranePlant, PlantConfig
from .runtime import PlantRuntime
from .wind import LAB_DRAG_AREA, WindSettings

__all__ = ["SPECS", "validate", "sensors", "plant_params", "plant_config_from_params", "initial_state",
           "wind_settings"]

SPECS = (
    ParamSpec("rate_hz", 100.0, "driver rate in Hz: the command is held over dt = 1/rate_hz and the sensors are "
              "published every dt", (1.0, 1000.0), read_only=True),
    ParamSpec("plant.tau_s", 0.0, "true trolley drive time constant in s; 0 = crane.tau_s (set it to simulate "
              "a model mismatch)", (0.0, 1.0), read_only=True),
    ParamSpec("plant.tau_l", 0.0, "true winch drive time constant in s; 0 = crane.tau_l", (0.0, 1.0),
              read_only=True),
    ParamSpec("plant.g", 0.0, "true gravitational acceleration in m/s^2; 0 = crane.g", (0.0, 9.9), read_only=True),
    ParamSpec("plant.load_mass", 0.0, "true load mass in kg; 0 = crane.load_mass", (0.0, 1e5), read_only=True),
    ParamSpec("plant.substeps", 10, "RK4 steps per period dt", (1, 1000), read_only=True),
    ParamSpec("initial_load.x", 15.0, "initial load position x2 in m; the trolley starts above it (plus "
              "initial.trolley_error)", (-100.0, 100.0), read_only=True),
    ParamSpec("initial_load.z", 4.0, "initial load position z2 in m (down) = initial rope length l0",
              (0.1, 100.0), read_only=True),
    ParamSpec("initial.trolley_error", 0.0, "initial trolley offset in m: s0 = initial_load.x + this (paper "
              "trajectory 2: 0.5 m)", (-100.0, 100.0), read_only=True),
    ParamSpec("initial.phi", 0.0, "initial swing angle phi0 in rad (s0, l0 as above)", (-1.5, 1.5),
              read_only=True),
    ParamSpec("initial.dphi", 0.0, "initial swing rate phi0' in rad/s", (-10.0, 10.0), read_only=True),
    ParamSpec("sensor_noise", True, "add the sensors' noise and quantisation (sensors.*) to /joint_states and "
              "/rope_force; false: ideal sensors", read_only=True),
    *SENSOR_SPECS,
    ParamSpec("swing_sensor", False, "the crane has a swing sensor: /joint_states also carries joint swing, the "
              "rope angle phi in rad (noise sensors.swing) and its rate by finite difference in rad/s",
              read_only=True),
    ParamSpec("noise_seed", 0, "seed of the sensor noise (same seed, same noise)", (0, 2 ** 31 - 1),
              read_only=True),
    ParamSpec("wind.enabled", False, "wind on the load (crane_sim.wind: mean, Dryden turbulence, drag against the "
              "load's velocity); changeable at run time: the turbulence starts again from wind.seed"),
    ParamSpec("wind.mean", 0.0, "mean wind speed in m/s along +x", (-50.0, 50.0)),
    ParamSpec("wind.turbulence", 0.0, "Dryden turbulence intensity: std / mean speed (e.g. 0.15)", (0.0, 2.0)),
    ParamSpec("wind.length_scale", 50.0, "Dryden length scale in m", (0.1, 10000.0)),
    ParamSpec("wind.drag_area", LAB_DRAG_AREA, "c_d A of the load in m^2 (default: the lab load's)", (0.0, 1000.0)),
    ParamSpec("wind.air_density", 1.225, "air density in kg/m^3", (0.5, 2.0)),
    ParamSpec("wind.seed", 0, "seed of the turbulence", (0, 2 ** 31 - 1)),
    ParamSpec("gust.start", -1.0, "s after the simulation start at which a scheduled gust begins; < 0: none",
              (-1.0, 1e6), read_only=True),
    ParamSpec("gust.duration", 1.0, "duration of a gust in s (scheduled or from ~/apply_gust)", (1e-3, 600.0)),
    ParamSpec("gust.amplitude", 0.0, "horizontal force on the load during a gust in N, + along +x",
              (-1e4, 1e4)),
    ParamSpec("max_catch_up", 10, "real-time mode: periods one late timer tick may step (more are skipped and "
              "counted)", (1, 1000), read_only=True),
    ParamSpec("sim_time.publish_clock", False, "true: be the clock source, publish /clock and run in lockstep "
              "with the commands; false: step on a timer of the node clock", read_only=True),
    ParamSpec("sim_time.start", 1.0, "first /clock value in s, > 0 (rclpy reads time 0 as 'no clock yet'); "
              "rounded up to a multiple of dt so that the other nodes' dt grids line up with it", (1e-3, 1e6),
              read_only=True),
    ParamSpec("sim_time.command_timeout", 0.5, "wall s to wait for a new command after publishing the "
              "measurements; then the plant steps with the held command (missed step)", (1e-3, 60.0)),
    ParamSpec("sim_time.real_time_factor", 0.0, "0: step as soon as the graph answers; > 0: at most this many "
              "simulated seconds per wall second", (0.0, 1000.0), read_only=True),
    ParamSpec("sim_time.wait_for_graph", True, "before the first step wait for a /joint_states subscriber and a "
              "command publisher (publishing /clock t_0 meanwhile)", read_only=True),
    DIAGNOSTICS_SPEC, *REALTIME_SPECS,
    *CRANE_SPECS, *read_only(LIMIT_SPECS), *DRIVER_SPECS, *NETWORK_SPECS,   # the plant is built once
    topic_spec("commands"), topic_spec("joint_states"), topic_spec("rope_force"), topic_spec("true_state"),
    topic_spec("clock"), topic_spec("limits"), topic_spec("diagnostics"),
)

def sensors(v: dict) -> SensorNoise:
    """The simulated sensors of parameter values ``v`` (``sensors.*``)."""
    return SensorNoise(**{f.name: v["sensors." + f.name] for f in dataclasses.fields(SensorNoise)})


def plant_params(v: dict) -> CraneParams:
    """True physical parameters: ``plant.*``, where 0 means the shared ``crane.*`` value."""
    return CraneParams(**{k: (v["plant." + k] or v["crane." + k]) for k in ("tau_s", "tau_l", "g", "load_mass")})



def plant_config_from_params(v: dict, disturbance=None) -> PlantConfig:
    """The PlantConfig the node simulates for parameter values ``v`` (sensors.*, limits.* end stops)."""
    return PlantConfig.for_crane(plant_params(v), limits(v), dt_ns(v) * 1e-9,
                                 sensors(v) if v["sensor_noise"] else None, seed=v["noise_seed"],
                                 substeps=v["plant.substeps"], disturbance=disturbance, wind=wind_settings(v),
                                 swing_sensor=v["swing_sensor"])


def initial_state(v: dict) -> tuple:
    """(y0, v0): y0 = (initial_load.x + initial.trolley_error, initial_load.z, initial.phi), v0 = (0, 0, dphi)."""
    return ((v["initial_load.x"] + v["initial.trolley_error"], v["initial_load.z"], v["initial.phi"]),
            (0.0, 0.0, v["initial.dphi"]))


def offline_driver(v: dict, lockstep_timeout_ns: int, t0_ns: int = 0):
    """crane_sim's driver for parameter values ``v`` without ROS, in lockstep from ``t0_ns``: the plant reset to
    ``initial_state(v)``, its first state published; ``answer(u)`` steps it with the controller's command
    (crane_sc.analysis.graph_loop and the offline side of the graph's equivalence test)."""
    plant = CranePlant(plant_config_from_params(v))
    driver = PlantRuntime(plant, plant.reset(*initial_state(v)), dt_ns(v), seconds_ns(v["driver.command_timeout"]),
                          v["max_catch_up"], lockstep_timeout_ns, t0_ns=t0_ns,
                          rearm_on_zero=v["driver.rearm_on_zero"])
    driver.begin_lockstep()
    driver.published(0, 0)   # (offline the answer is the controller's next command by construction)
    return driver


def wind_settings(v: dict) -> WindSettings | None:
    """The wind of parameter values ``v`` (``wind.*``), None while wind.enabled is false."""
    if not v["wind.enabled"]:
        return None
    return WindSettings(mean=v["wind.mean"], turbulence=v["wind.turbulence"], length_scale=v["wind.length_scale"],
                        drag_area=v["wind.drag_area"], air_density=v["wind.air_density"], seed=v["wind.seed"])


def validate(v: dict) -> None:
    crane_params(v)
    lim = limits(v)
    plant_params(v)
    wind_settings(v)
    (s0, l0, _), _ = initial_state(v)
    if not (lim.s[0] <= s0 <= lim.s[1] and lim.l[0] <= l0 <= lim.l[1]):
        raise ValueError(f"initial trolley position {s0:g} m / rope length {l0:g} m outside limits.s {lim.s} / "
                         f"limits.l {lim.l}")
