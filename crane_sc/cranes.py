"""The cranes crane_sc ships, and crane files: what the offline tools need from a node parameters file.

A crane is described once, in the node parameters file the graph runs with (config/*.yaml): its physical
parameters (``crane.*``), limits (``limits.*``, ``hardware.*``), the simulated sensors (crane_sim's ``sensors.*``),
the estimator's noise (swing_estimator's ``measurement_noise.*``, ``process_noise.*``), the start of the load
(crane_sim's ``initial_load.*``), the load's drag area (crane_sim's ``wind.drag_area``) and the LQR weights
(feedback_controller's ``lqr.*``). ``load_crane`` reads the same file for ``crane-sc simulate`` and
``crane-sc feedforward``, so the offline loop and the nodes run one configuration. Keys a file leaves out keep the
nodes' defaults.

Shipped: ``lab`` (config/crane_sc.yaml, the paper's laboratory crane) and ``industrial``
(config/industrial_crane.yaml, a 5 t overhead crane; the file states its values' sources).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from pathlib import Path

import yaml

from crane_estimator.ukf import NODE_LEAN_STD, NODE_TAU_RATE, ROPE_FORCE_RELATIVE, MeasurementNoise, ProcessNoise
from crane_sim.wind import LAB_DRAG_AREA

from .core.params import CraneParams, Limits, ParameterError, SensorNoise
from .nodes.parameters import (CRANE_SPECS, LIMIT_SPECS, LQR_SPECS, SENSOR_SPECS, crane_params, file_values, limits,
                               lqr_tuning)

__all__ = ["SHIPPED", "Crane", "crane_file", "load_crane"]

#: shipped crane name -> file in config/
SHIPPED = {"lab": "crane_sc.yaml", "industrial": "industrial_crane.yaml"}

_ESTIMATOR_DEFAULTS = {"measurement_noise.s": None, "measurement_noise.l": None, "measurement_noise.ds": None,
                       "measurement_noise.dl": None, "measurement_noise.rope_force_relative": ROPE_FORCE_RELATIVE,
                       "process_noise.drive_accel_s": ProcessNoise().drive_accel[0],
                       "process_noise.drive_accel_l": ProcessNoise().drive_accel[1],
                       "process_noise.load_accel": ProcessNoise().load_accel,
                       "process_noise.mass_rate": ProcessNoise().mass_rate,
                       "process_noise.mass_std": ProcessNoise().mass_std, "measurement_noise.swing": None,
                       "process_noise.tau_rate": NODE_TAU_RATE,
                       "process_noise.tau_std": ProcessNoise().tau_std,
                       "disturbance.lean_std": NODE_LEAN_STD, "disturbance.time_constant": ProcessNoise().disturbance_time}


@dataclass(frozen=True)
class Crane:
    """One crane configuration (SI units); ``measurement_noise`` and ``process_noise`` are the estimator's."""

    name: str
    path: Path
    params: CraneParams
    limits: Limits
    sensors: SensorNoise
    measurement_noise: MeasurementNoise
    process_noise: ProcessNoise
    start: tuple          #: initial load position (x, z) in m
    lqr: dict             #: the feedback controller's LQR weights (LQRController keywords: Q, R or deviations)
    drag_area: float      #: c_d A of the load in m^2 (crane_sim's wind.drag_area)
    #: the crane has a swing sensor (crane_sim's and swing_estimator's swing_sensor); process_noise then has the
    #: disturbance state of disturbance_lean, as the swing_estimator node builds it (not without the sensor)
    swing_sensor: bool = False
    integral_gain: float = 0.0       #: 1/s, the feedback controller's integral.gain
    disturbance_lean: float = 0.0    #: rad, the swing_estimator's disturbance.lean_std

    def process_noise_for(self, swing_sensor: bool) -> ProcessNoise:
        """The estimator's process noise with or without a swing sensor: the disturbance state (of
        ``disturbance_lean``) only with one - without, the force is not observable (crane_estimator.ukf)."""
        std = self.params.g * self.disturbance_lean if swing_sensor else 0.0
        return dataclasses.replace(self.process_noise, disturbance_std=std)


def crane_file(name_or_path: str) -> Path:
    """The file of a shipped crane (``lab``, ``industrial``) or the path given; FileNotFoundError if none."""
    if name_or_path in SHIPPED:
        from .bringup.processes import params_file   # the config/ matching the code that runs
        path = params_file().parent / SHIPPED[name_or_path]
    else:
        path = Path(name_or_path)
    if not path.is_file():
        raise FileNotFoundError(f"crane file {path} not found (shipped cranes: {', '.join(SHIPPED)})")
    return path


def load_crane(name_or_path: str) -> Crane:
    """The crane of a shipped name or a node parameters file (module docstring); ParameterError with the reason
    for values that make no sense, FileNotFoundError for a missing file."""
    path = crane_file(name_or_path)
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ParameterError(f"{path}: not a YAML parameters file ({exc})") from exc
    if not isinstance(doc, dict):
        raise ParameterError(f"{path}: not a node parameters file (no node sections)")
    defaults = {s.name: s.default for s in (*CRANE_SPECS, *LIMIT_SPECS, *SENSOR_SPECS)}
    sim = {**defaults, **file_values(doc, "crane_sim")}
    est = {**defaults, **_ESTIMATOR_DEFAULTS, **file_values(doc, "swing_estimator")}
    try:
        params, lim = crane_params(est), limits(est)
        sensors = SensorNoise(**{f.name: float(sim["sensors." + f.name]) for f in fields(SensorNoise)})
        base = MeasurementNoise.from_sensors(sensors)
        noise = MeasurementNoise(
            **{k: float(est[f"measurement_noise.{k}"] if est[f"measurement_noise.{k}"] is not None else
                        getattr(base, k)) for k in ("s", "l", "ds", "dl", "swing")},
            rope_force=1.0).with_rope_force_relative(est["measurement_noise.rope_force_relative"],
                                                     params.load_mass * params.g)
        pn = ProcessNoise(drive_accel=(float(est["process_noise.drive_accel_s"]),
                                       float(est["process_noise.drive_accel_l"])),
                          load_accel=float(est["process_noise.load_accel"]),
                          mass_rate=float(est["process_noise.mass_rate"]),
                          mass_std=float(est["process_noise.mass_std"]),
                          tau_rate=float(est["process_noise.tau_rate"]), tau_std=float(est["process_noise.tau_std"]),
                          disturbance_time=float(est["disturbance.time_constant"]))
        start = (float(sim.get("initial_load.x", 15.0)), float(sim.get("initial_load.z", 4.0)))
        ctrl = file_values(doc, "feedback_controller")
        lqr = lqr_tuning({**{s.name: s.default for s in LQR_SPECS}, **ctrl})
        drag_area = float(sim.get("wind.drag_area", LAB_DRAG_AREA))
        swing_sensor = bool(sim.get("swing_sensor", False)) and bool(est.get("swing_sensor", False))
        integral_gain = float(ctrl.get("integral.gain", 0.0))
        lean = float(est["disturbance.lean_std"])
        if swing_sensor:   # as the swing_estimator node builds its filter
            pn = dataclasses.replace(pn, disturbance_std=params.g * lean)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{path}: {exc}") from exc
    name = next((n for n, f in SHIPPED.items() if f == path.name), path.stem)
    return Crane(name, path, params, lim, sensors, noise, pn, start, lqr, drag_area, swing_sensor, integral_gain, lean)
