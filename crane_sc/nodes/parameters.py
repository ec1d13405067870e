"""Node parameters from one spec table per node: declaration, ranges, read-only flags and validation.

Each node lists its parameters as ``ParamSpec`` rows (name, default, description with SI unit, range, choices,
read-only). ``NodeParameters`` declares them with ParameterDescriptors (rclpy then refuses wrong types, values out
of range and changes of read-only parameters with a reason), checks string choices and the node's cross-field
rule (one ``validate(values)`` function) at start-up and on every run-time change; a refused change returns
``SetParametersResult(successful=False, reason=...)`` to the caller. Accepted changes reach the node through
``on_change(changed)``.

Shared rows: CRANE_SPECS (Table 1), LIMIT_SPECS (Table 2), DIAGNOSTICS_SPEC and ``topic_spec(key)`` for topic
names; ``read_only(specs)`` makes shared rows read-only for a node that builds its model from them once;
``crane_params(values)`` and ``limits(values)`` build the core dataclasses (their checks are the cross-field rules);
``dt_ns(values)`` is the node period 1/rate_hz in integer ns.
YAML note: a float parameter needs a float literal (``100.0``, not ``100``), else rclpy refuses the type.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..core.control.lqr import Deviations
from ..core.params import CraneParams, Limits, ParameterError, SensorNoise
from ..interfaces import topic

__all__ = ["ParamSpec", "NodeParameters", "ConfigurationError", "topic_spec", "read_only", "CRANE_SPECS",
           "SENSOR_SPECS", "LQR_SPECS", "LIMIT_SPECS", "lqr_tuning", "float_list", "file_values", "DRIVER_SPECS",
           "NETWORK_SPECS", "REALTIME_SPECS", "DIAGNOSTICS_SPEC", "crane_params", "limits", "dt_ns", "seconds_ns",
           "spec_values"]


class ConfigurationError(ValueError):
    """The node's parameters are inconsistent; the message says which and why."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its type is the type of ``default`` (bool, int, float or str)."""

    name: str
    default: object
    description: str          #: meaning and SI unit
    range: tuple | None = None    #: (min, max), inclusive, for int / float
    choices: tuple | None = None  #: allowed values of a str parameter
    read_only: bool = False

    def descriptor(self):
        """The rcl_interfaces ParameterDescriptor (imported here: the spec tables and ``spec_values`` work without
        ROS, e.g. for crane_sc.embedded)."""
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
        d = ParameterDescriptor(name=self.name, description=self.description, read_only=self.read_only)
        if self.range is not None:
            lo, hi = self.range
            if isinstance(self.default, float):
                d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
            else:
                d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        if self.choices is not None:
            d.additional_constraints = "one of: " + ", ".join(self.choices)
        return d

    def check(self, value) -> str | None:
        """Reason why ``value`` is refused (checks the descriptor cannot express), or None."""
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name} must be finite, got {value!r}"
        if self.choices is not None and value not in self.choices:
            return f"{self.name} must be one of {list(self.choices)}, got {value!r}"
        return None


def topic_spec(key: str) -> ParamSpec:
    """Read-only ``topics.<key>`` parameter holding the name of topic ``key`` (crane_sc.interfaces)."""
    t = topic(key)
    return ParamSpec(f"topics.{key}", t.name, f"topic name of {t.msg_type}: {t.contents}", read_only=True)


def read_only(specs) -> tuple:
    """``specs`` with every row read-only (a node that builds its model from them once)."""
    return tuple(replace(s, read_only=True) for s in specs)


#: Period of every node's /diagnostics (crane_sc.nodes.diagnostics.NodeDiagnostics).
DIAGNOSTICS_SPEC = ParamSpec("diagnostics.period", 1.0, "period of /diagnostics in s (steady clock)", (0.05, 60.0),
                             read_only=True)

#: Physical parameters (Table 1); read-only at run time (the solver and models are built from them once).
CRANE_SPECS = (
    ParamSpec("crane.tau_s", 0.03, "trolley actuator time constant tau_s in s (Eq. 3, Table 1)", (1e-4, 1.0),
              read_only=True),
    ParamSpec("crane.tau_l", 0.02, "winch actuator time constant tau_l in s (Eq. 4, Table 1)", (1e-4, 1.0),
              read_only=True),
    ParamSpec("crane.g", 9.80665, "gravitational acceleration g in m/s^2", (9.7, 9.9), read_only=True),
    ParamSpec("crane.load_mass", 12.9, "load mass m in kg (rope force F_S = -2 m lambda l)", (0.01, 1e5),
              read_only=True),
)

#: Kinematic limits (Table 2; rail range widened to [0, 20] m so the paper's trajectories 1, 2 are admissible).
LIMIT_SPECS = (
    ParamSpec("limits.s_min", 0.0, "rail: smallest trolley position s in m", (-100.0, 100.0)),
    ParamSpec("limits.s_max", 20.0, "rail: largest trolley position s in m", (-100.0, 100.0)),
    ParamSpec("limits.l_min", 3.0, "shortest rope length l in m (Table 2)", (0.1, 100.0)),
    ParamSpec("limits.l_max", 12.0, "longest rope length l in m (Table 2)", (0.1, 100.0)),
    ParamSpec("limits.phi_max", 0.2, "largest |swing angle phi| in rad (Table 2)", (0.001, 1.0)),
    ParamSpec("limits.dphi_max", 0.25, "largest |swing rate phi'| in rad/s (Table 2)", (0.001, 10.0)),
    ParamSpec("limits.ds_max", 3.0, "largest |trolley velocity s'| in m/s (Table 2)", (0.001, 10.0)),
    ParamSpec("limits.dl_max", 2.0, "largest |rope velocity l'| in m/s (Table 2)", (0.001, 10.0)),
    ParamSpec("limits.accel_s_max", 3.0, "largest |trolley acceleration s''| in m/s^2", (0.001, 100.0)),
    ParamSpec("limits.accel_l_max", 3.0, "largest |rope acceleration l''| in m/s^2", (0.001, 100.0)),
    ParamSpec("limits.min_rope_force", 0.0, "smallest admissible rope force F_S in N (paper: F_S > 0)",
              (0.0, 1e6)),
    # What the machine can do (end stops, drive ratings): read-only; the operating limits above must lie within.
    ParamSpec("hardware.s_min", 0.0, "rail end stop (low) in m; limits.s_min must not be below", (-100.0, 100.0),
              read_only=True),
    ParamSpec("hardware.s_max", 20.0, "rail end stop (high) in m; limits.s_max must not be above",
              (-100.0, 100.0), read_only=True),
    ParamSpec("hardware.l_min", 3.0, "shortest rope the winch allows in m", (0.1, 100.0), read_only=True),
    ParamSpec("hardware.l_max", 12.0, "longest rope the winch allows in m", (0.1, 100.0), read_only=True),
    ParamSpec("hardware.ds_max", 3.0, "trolley drive rating |s'| in m/s", (0.001, 10.0), read_only=True),
    ParamSpec("hardware.dl_max", 2.0, "winch drive rating |l'| in m/s", (0.001, 10.0), read_only=True),
    ParamSpec("hardware.accel_s_max", 3.0, "trolley drive rating |s''| in m/s^2", (0.001, 100.0), read_only=True),
    ParamSpec("hardware.accel_l_max", 3.0, "winch drive rating |l''| in m/s^2", (0.001, 100.0), read_only=True),
)

_SENSORS = SensorNoise()
#: The sensors of a simulated crane (crane_sim; the defaults are the laboratory crane's, SensorNoise).
SENSOR_SPECS = (
    ParamSpec("sensors.s", _SENSORS.s, "std of the white noise of the trolley position s in m", (0.0, 1.0),
              read_only=True),
    ParamSpec("sensors.l", _SENSORS.l, "std of the noise of the rope length l in m", (0.0, 1.0), read_only=True),
    ParamSpec("sensors.ds", _SENSORS.ds, "std of the noise of the trolley velocity s' in m/s", (0.0, 10.0),
              read_only=True),
    ParamSpec("sensors.dl", _SENSORS.dl, "std of the noise of the rope velocity l' in m/s", (0.0, 10.0),
              read_only=True),
    ParamSpec("sensors.rope_force", _SENSORS.rope_force, "std of the load cell's noise in N", (0.0, 1e6),
              read_only=True),
    ParamSpec("sensors.s_resolution", _SENSORS.s_resolution, "trolley encoder resolution in m (0: none)",
              (0.0, 1.0), read_only=True),
    ParamSpec("sensors.l_resolution", _SENSORS.l_resolution, "rope-length encoder resolution in m (0: none)",
              (0.0, 1.0), read_only=True),
    ParamSpec("sensors.rope_force_resolution", _SENSORS.rope_force_resolution, "load cell resolution in N "
              "(0: none)", (0.0, 1e6), read_only=True),
    ParamSpec("sensors.swing", _SENSORS.swing, "std of the noise of the swing sensor (rope angle, joint swing) in "
              "rad, where the crane has one", (0.0, 1.0), read_only=True),
)

#: The feedback controller's LQR weights (feedback_controller; crane_sc.cranes reads them from crane files).
LQR_SPECS = (
    ParamSpec("lqr.q_diag", [1000.0] * 6, "LQR state weights (Eq. 37, Table 3: 1000) on [s, l, phi, s', l', phi'] "
              "errors in SI units (m, rad, m/s, rad/s), >= 0"),
    ParamSpec("lqr.r_diag", [100.0] * 2, "LQR input weights (Eq. 37, Table 3: 100) on [u_s, u_l] in m/s, > 0"),
    ParamSpec("lqr.weights", "table3", "LQR weights: table3 (lqr.q_diag, lqr.r_diag: the paper's) or deviations "
              "(Bryson's rule from lqr.deviation.*: the same intent on every rope length; see "
              "crane_sc.core.control.lqr)", choices=("table3", "deviations")),
    ParamSpec("lqr.deviation.position", [0.01, 0.01], "m: allowed deviations of s and l (lqr.weights deviations)"),
    ParamSpec("lqr.deviation.speed", [0.1, 0.1], "m/s: allowed deviations of s' and l'"),
    ParamSpec("lqr.deviation.sway", 0.01, "m: allowed sideways offset of the load from below the trolley (phi = "
              "sway / l)", (1e-6, 10.0)),
    ParamSpec("lqr.deviation.sway_speed", 0.02, "m/s: allowed sideways speed of the load (phi' = sway_speed / l)",
              (1e-6, 10.0)),
    ParamSpec("lqr.deviation.correction", [0.1, 0.1], "m/s: allowed feedback corrections of u_s, u_l"),
)

#: The crane driver's command watchdog: one fact that feedback_controller, swing_estimator and crane_sim share.
#: How long a drive may run on a held command: long enough that no single late or lost command (a busy control PC,
#: one lost packet) stops a moving crane, short enough that a dead controller stops it within a fraction of the
#: load's swing period (3.4-7 s); at full speed it adds command_timeout x ds_max to the stopping distance, which
#: the controller's travel guard includes.
DRIVER_SPECS = (
    ParamSpec("driver.command_timeout", 0.1, "s: the driver's command watchdog: without a new command for this "
              "long the drives are commanded to zero (crane_sim does; a real driver must, docs/real_crane.md); the "
              "controller's stop ramp and travel guard and the estimator's predictions assume it", (0.001, 10.0)),
    ParamSpec("driver.rearm_on_zero", False, "true: after its watchdog stopped the drives the driver takes "
              "commands again only once a zero command came (as a drive enable that needs its setpoint at zero): "
              "nothing sent before a lost link moves the crane when it comes back; but a control PC that misses "
              "command_timeout once then stops the crane hard (docs/deployment.md). crane_sim does what this says; "
              "the estimator predicts the same"),
)

#: DDS's watch of the peer on the command and measurement topics (crane_sc.nodes.peers): what the publishers offer
#: and the watching subscriptions request. Read-only: QoS is fixed when an endpoint is created.
NETWORK_SPECS = (
    ParamSpec("network.deadline", 0.05, "s: the longest normal gap between two samples of the command and "
              "measurement topics (5 periods at 100 Hz): crane_sc's publishers offer it as the DDS deadline, the "
              "driver's and the estimator's subscriptions request it and count each longer gap on /diagnostics; "
              "0: none", (0.0, 10.0), read_only=True),
    ParamSpec("network.lease", 0.3, "s: DDS liveliness lease (automatic) of the same publishers and subscriptions: "
              "a peer not heard of for this long is reported lost on /diagnostics (a cut link, a killed host); "
              "0: none. A subscription whose publisher offers neither (a ros2_control driver) is made again "
              "without both", (0.0, 60.0), read_only=True),
)

#: Real-time scheduling of the node's executor thread (crane_sc.nodes.realtime; applied by run_node at start).
REALTIME_SPECS = (
    ParamSpec("realtime.priority", 0, "SCHED_FIFO priority 1-99 of the executor thread only (not the DDS "
              "threads), bounded by RLIMIT_RTTIME and realtime.cpu_budget; 0: normal scheduling (needs root or "
              "CAP_SYS_NICE)", (0, 99), read_only=True),
    ParamSpec("realtime.cpu_budget", 0.5, "share of a core the real-time executor thread may use (two 1 s windows "
              "above it: back to normal scheduling)", (0.01, 1.0), read_only=True),
)

#: operating limit -> (hardware limit, sense): the operating range must lie inside what the machine can do
_WITHIN_HARDWARE = {"limits.s_min": ("hardware.s_min", 1), "limits.s_max": ("hardware.s_max", -1),
                    "limits.l_min": ("hardware.l_min", 1), "limits.l_max": ("hardware.l_max", -1),
                    "limits.ds_max": ("hardware.ds_max", -1), "limits.dl_max": ("hardware.dl_max", -1),
                    "limits.accel_s_max": ("hardware.accel_s_max", -1),
                    "limits.accel_l_max": ("hardware.accel_l_max", -1)}


def seconds_ns(seconds: float) -> int:
    """A duration in s (a parameter) as integer ns, rounded to the nearest ns."""
    return int(round(seconds * 1e9))


def _coerce(spec: ParamSpec, value):
    """``value`` as the type of the spec's default (an int where a float is declared is taken: rclpy refuses it
    in a params file, a Python caller means the number), or a reason why not."""
    want = type(spec.default)
    if want is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value), None
    if want is list:
        if not isinstance(value, (list, tuple)) or not value:
            return None, f"{spec.name} must be a non-empty list, got {value!r}"
        kind = type(spec.default[0]) if spec.default else None
        if kind is float:
            if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
                return None, f"{spec.name} must be a list of numbers, got {value!r}"
            return [float(x) for x in value], None
        return list(value), None
    if type(value) is not want:
        return None, f"{spec.name} must be of type {want.__name__}, got {value!r} ({type(value).__name__})"
    return value, None


def spec_values(specs, given: dict | None = None, where: str = "parameters", validate=None) -> dict:
    """The values ``name -> value`` of ``specs`` without ROS: the defaults, replaced by ``given``, each checked as
    the node checks it (type, range, choices, finite; ``validate(values)`` the node's cross-field rule). Unknown
    names and refused values raise ConfigurationError naming ``where``."""
    table = {s.name: s for s in specs}
    values = {s.name: (list(s.default) if isinstance(s.default, list) else s.default) for s in specs}
    for name, value in (given or {}).items():
        spec = table.get(name)
        if spec is None:
            raise ConfigurationError(f"{where}: unknown parameter {name!r}")
        value, reason = _coerce(spec, value)
        if reason is None and spec.range is not None and not spec.range[0] <= value <= spec.range[1]:
            reason = f"{name} = {value!r} is outside [{spec.range[0]}, {spec.range[1]}]"
        reason = reason or spec.check(value)
        if reason:
            raise ConfigurationError(f"{where}: {reason}")
        values[name] = value
    if validate is not None:
        try:
            validate(values)
        except ValueError as exc:
            raise ConfigurationError(f"{where}: {exc}") from exc
    return values


def dt_ns(values: dict) -> int:
    """The period dt = 1/``rate_hz`` in integer ns (rounded): the exact grid of stamps and timers."""
    return int(round(1e9 / values["rate_hz"]))


def crane_params(values: dict) -> CraneParams:
    """CraneParams from ``crane.*`` values (raises ParameterError, a ValueError, with the reason)."""
    return CraneParams(tau_s=values["crane.tau_s"], tau_l=values["crane.tau_l"], g=values["crane.g"],
                       load_mass=values["crane.load_mass"])


def float_list(values, n: int, name: str) -> list:
    """``values`` (a list parameter) as ``n`` finite floats, else ValueError naming ``name``."""
    vals = [float(x) for x in values]
    if len(vals) != n or not all(map(math.isfinite, vals)):
        raise ValueError(f"{name} must be {n} finite numbers, got {vals}")
    return vals


def file_values(doc, node: str) -> dict:
    """The flat ``name -> value`` a node gets from a parsed params file ``doc``: its ``/**`` section, then its own
    (which wins); sections that are not mappings give nothing."""
    def flat(d, prefix=""):
        for k, v in (d if isinstance(d, dict) else {}).items():
            if isinstance(v, dict):
                yield from flat(v, f"{prefix}{k}.")
            else:
                yield prefix + str(k), v
    out = {}
    for section in ("/**", node):
        sec = doc.get(section) if isinstance(doc, dict) else None
        out.update(flat(sec.get("ros__parameters") if isinstance(sec, dict) else None))
    return out


def lqr_tuning(values: dict) -> dict:
    """LQRController keywords from feedback_controller's ``lqr.*`` values: Q, R of lqr.q_diag, lqr.r_diag (the
    paper's Table 3) or ``deviations`` (Bryson's rule) of lqr.deviation.* (lqr.weights); ValueError with the
    reason (ControllerConfigError is one)."""
    if values["lqr.weights"] == "deviations":
        f = lambda key, n: tuple(float_list(values[key], n, key))  # noqa: E731
        return dict(deviations=Deviations(position=f("lqr.deviation.position", 2), speed=f("lqr.deviation.speed", 2),
                                          sway=float(values["lqr.deviation.sway"]),
                                          sway_speed=float(values["lqr.deviation.sway_speed"]),
                                          correction=f("lqr.deviation.correction", 2)))
    return dict(Q=np.diag(float_list(values["lqr.q_diag"], 6, "lqr.q_diag")),
                R=np.diag(float_list(values["lqr.r_diag"], 2, "lqr.r_diag")))


def limits(values: dict) -> Limits:
    """Limits from ``limits.*`` values (raises ParameterError, a ValueError, with the reason), checked against
    the ``hardware.*`` ratings when the node declares them: a limit wider than the machine is refused."""
    for key, (hw, sense) in _WITHIN_HARDWARE.items():
        if hw in values and sense * (values[key] - values[hw]) < 0.0:
            raise ParameterError(f"{key} = {values[key]:g} is beyond the hardware limit {hw} = {values[hw]:g}")
    sym = lambda key: (-values[key], values[key])  # noqa: E731 - symmetric ranges of Table 2
    return Limits(phi=sym("limits.phi_max"), dphi=sym("limits.dphi_max"),
                  l=(values["limits.l_min"], values["limits.l_max"]), dl=sym("limits.dl_max"),
                  s=(values["limits.s_min"], values["limits.s_max"]), ds=sym("limits.ds_max"),
                  min_rope_force=values["limits.min_rope_force"],
                  accel=(values["limits.accel_s_max"], values["limits.accel_l_max"]))


class NodeParameters:
    """Declare ``specs`` on ``node`` and keep their current values in ``values`` (name -> value).

    ``validate(values)`` raises ValueError with a reason when the combination is inconsistent; it runs at
    start-up (ConfigurationError) and before every run-time change (the change is refused). ``on_change``
    receives the dict of accepted changes after they are set.
    """

    def __init__(self, node, specs, validate=None, on_change=None):
        self._specs = {s.name: s for s in specs}
        if len(self._specs) != len(specs):
            raise ValueError("duplicate parameter names in the spec table")
        self._validate, self._on_change = validate, on_change
        declared = node.declare_parameters("", [(s.name, s.default, s.descriptor()) for s in specs])
        self.values = {p.name: p.value for p in declared}
        reason = self._check(self.values)
        if reason:
            raise ConfigurationError(f"{node.get_name()}: {reason}")
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._on_post_set)

    def __getitem__(self, name: str):
        return self.values[name]

    def _check(self, values: dict) -> str | None:
        for name, spec in self._specs.items():
            reason = spec.check(values[name])
            if reason:
                return reason
        if self._validate is not None:
            try:
                self._validate(values)
            except ValueError as exc:
                return str(exc)
        return None

    def _on_set(self, params):
        from rcl_interfaces.msg import SetParametersResult
        for p in params:
            if p.name == "use_sim_time":
                # the node's clock, every stamp grid and watchdog are set up for one time base (issue 10: a switch
                # at run time stopped the controller for good and froze crane_sim)
                return SetParametersResult(successful=False, reason="use_sim_time is fixed at start (the time "
                                           "base of every stamp and watchdog); restart the node to change it")
        proposed = dict(self.values)
        proposed.update({p.name: p.value for p in params if p.name in self._specs})
        reason = self._check(proposed)
        return SetParametersResult(successful=reason is None, reason=reason or "")

    def _on_post_set(self, params) -> None:
        changed = {p.name: p.value for p in params if p.name in self._specs}
        if not changed:
            return
        self.values.update(changed)
        if self._on_change is not None:
            self._on_change(changed)
