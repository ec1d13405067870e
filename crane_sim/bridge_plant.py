"""The simulated bridge crane (issue 15): the spatial model of crane_sc.core.bridge.model integrated with RK4 under
a held velocity command, with what makes a real crane differ from the model - drive saturation and torque limits,
end stops on runway, girder and rope, a horizontal force on the load, noisy sensors.

The same conventions as the planar CranePlant (crane_sim.plant): ``reset`` places the crane, ``step(u)`` holds
u = (u_x, u_y, u_l) over one period and returns the measurement at its end; end stops are inelastic (the axis
stops, its drive is blocked while it pushes into the stop); the true state is there for evaluation only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from crane_sc.core.bridge.model import (SWING_SENSOR_KINDS, BridgeParams, accelerations, load_position, rope_force,
                                        swing_reading)
from crane_sc.core.bridge.records import BridgeMeasurement

from .plant import PlantError, SensorChannel, _num, _range, _vec, end_stop

__all__ = ["BridgePlantConfig", "BridgePlant"]


@dataclass(frozen=True)
class BridgePlantConfig:
    """Everything that makes the simulated bridge crane differ from the ideal model (SI units)."""

    params: BridgeParams = field(default_factory=BridgeParams)   #: true physical parameters
    dt: float = 0.01       #: control period in s
    substeps: int = 10     #: RK4 steps per period
    position_sensor: SensorChannel = SensorChannel()   #: bridge and trolley positions, m
    l_sensor: SensorChannel = SensorChannel()          #: rope length, m
    speed_sensor: SensorChannel = SensorChannel()      #: drive speeds (bridge, trolley, hoist), m/s
    force_sensor: SensorChannel = SensorChannel()      #: rope force, N
    #: the rope-angle sensor's noise, rad; None: the crane has none
    swing_sensor: Optional[SensorChannel] = None
    #: what it reads (crane_sc.core.bridge.model.SWING_SENSOR_KINDS): a two-axis gimbal (phi_x, phi_y) or one encoder
    #: per direction (the rope's angle in each vertical plane)
    swing_kind: str = "cardan"
    velocity_limits: Optional[tuple] = (2.0, 2.0, 2.0)   #: |u| max per drive in m/s; None: off
    accel_limits: Optional[tuple] = (3.0, 3.0, 5.0)      #: |s''| max per drive in m/s^2; None: off
    runway: Optional[tuple] = (0.0, 40.0)   #: bridge end stops (x) in m; None: none
    girder: Optional[tuple] = (0.0, 20.0)   #: trolley end stops (y) in m; None: none
    rope: Optional[tuple] = (1.0, 20.0)     #: rope-length end stops in m; None: none
    #: horizontal force on the load in N: None or a callable f(t) -> (F_x, F_y)
    disturbance: Optional[Callable[[float], tuple]] = None
    seed: Optional[int] = 0

    def __post_init__(self) -> None:
        if not isinstance(self.params, BridgeParams):
            raise PlantError("BridgePlantConfig.params must be a BridgeParams")
        _num(self.dt, "BridgePlantConfig.dt in s", 0.0, strict=True)
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, int) or not 1 <= self.substeps <= 1000:
            raise PlantError(f"BridgePlantConfig.substeps must be an integer in [1, 1000], got {self.substeps!r}")
        for name in ("velocity_limits", "accel_limits"):
            lim = getattr(self, name)
            if lim is not None and min(_vec(lim, 3, name)) <= 0.0:
                raise PlantError(f"BridgePlantConfig.{name} must be three positive numbers, got {lim!r}")
        for name in ("runway", "girder", "rope"):
            if getattr(self, name) is not None:
                _range(getattr(self, name), f"BridgePlantConfig.{name}")
        if self.rope is not None and self.rope[0] <= 0.0:
            raise PlantError("BridgePlantConfig.rope end stops must be positive lengths")
        if self.swing_kind not in SWING_SENSOR_KINDS:
            raise PlantError(f"BridgePlantConfig.swing_kind must be one of {SWING_SENSOR_KINDS}, got "
                             f"{self.swing_kind!r}")
        if self.disturbance is not None and not callable(self.disturbance):
            raise PlantError("BridgePlantConfig.disturbance must be None or a callable f(t) -> (F_x, F_y)")


class BridgePlant:
    """The simulated bridge crane. ``reset`` first, then ``step(u)`` once per period."""

    def __init__(self, config: Optional[BridgePlantConfig] = None):
        self.config = c = BridgePlantConfig() if config is None else config
        if not isinstance(c, BridgePlantConfig):
            raise PlantError("config must be a BridgePlantConfig")
        self._rng = np.random.default_rng(c.seed)
        self._stops = (c.runway, c.girder, c.rope)
        self._y = self._v = None
        self._t0, self._n = 0.0, 0
        self._u = (0.0, 0.0, 0.0)
        self._blocked = [False, False, False]

    def reset(self, y0, v0=(0.0,) * 5, t0: float = 0.0) -> BridgeMeasurement:
        """Place the crane at y0 = (s_x, s_y, l, phi_x, phi_y), v0 = y0' at time t0 in s; the drives hold v0."""
        y0, v0, t0 = _vec(y0, 5, "y0 = (s_x, s_y, l, phi_x, phi_y)"), _vec(v0, 5, "v0"), _num(t0, "t0 in s")
        if not y0[2] > 0.0 or not max(abs(y0[3]), abs(y0[4])) < 0.5 * math.pi:
            raise PlantError(f"rope length must be > 0 m and the swing angles within (-pi/2, pi/2), got {y0!r}")
        for i, name in enumerate(("bridge position", "trolley position", "rope length")):
            r = self._stops[i]
            if r is not None and not r[0] <= y0[i] <= r[1]:
                raise PlantError(f"{name} {y0[i]!r} m is outside the end stops {tuple(r)!r}")
        self._y, self._v = list(y0), list(v0)
        self._t0, self._n = t0, 0
        self._u, self._blocked = tuple(v0[0:3]), [False, False, False]
        return self._measure()

    def step(self, u) -> BridgeMeasurement:
        """Hold u = (u_x, u_y, u_l) in m/s over one period; the measurement at its end."""
        if self._y is None:
            raise PlantError("plant not initialised: call reset() first")
        u = _vec(u, 3, "command u = (u_x, u_y, u_l) in m/s")
        c = self.config
        if c.velocity_limits is not None:
            u = tuple(min(max(a, -lim), lim) for a, lim in zip(u, c.velocity_limits))
        h, y, v, t_k = c.dt / c.substeps, np.array(self._y), np.array(self._v), self.t
        for k in range(c.substeps):
            self._apply_stops(y, v, u)
            t = t_k + k * h
            k1 = self._rhs(t, y, v, u)
            k2 = self._rhs(t + 0.5 * h, y + 0.5 * h * k1[0], v + 0.5 * h * k1[1], u)
            k3 = self._rhs(t + 0.5 * h, y + 0.5 * h * k2[0], v + 0.5 * h * k2[1], u)
            k4 = self._rhs(t + h, y + h * k3[0], v + h * k3[1], u)
            y = y + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            v = v + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        self._apply_stops(y, v, u)
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(v)) and y[2] > 0.0):
            raise PlantError(f"simulation produced an invalid state at t = {t_k + c.dt:.4f} s: {y.tolist()!r}")
        self._y, self._v, self._u = y.tolist(), v.tolist(), u
        self._n += 1
        return self._measure()

    def _force(self, t: float):
        """(f_x, f_y) in m/s^2: the disturbance force per unit load mass, or None."""
        d = self.config.disturbance
        if d is None:
            return None
        fx, fy = d(t)
        m = self.config.params.load_mass
        return fx / m, fy / m

    def _rhs(self, t, y, v, u):
        c = self.config
        if any(self._blocked):   # an axis blocked at its stop stands: its drive does not accelerate it
            u = [v[i] if self._blocked[i] else u[i] for i in range(3)]
        return v, np.array(accelerations(y, v, u, c.params, c.accel_limits, self._force(t)), dtype=float)

    def _apply_stops(self, y, v, u) -> None:
        """Inelastic end stops (crane_sim.plant.end_stop) on runway, girder and rope."""
        for i in range(3):
            if self._stops[i] is not None:
                y[i], v[i], self._blocked[i], _ = end_stop(y[i], v[i], u[i], self._stops[i])

    @property
    def t(self) -> float:
        return self._t0 + self._n * self.config.dt

    @property
    def applied_command(self) -> tuple:
        """The command (u_x, u_y, u_l) in m/s the drives held over the last period (after their speed limits)."""
        return self._u

    @property
    def true_state(self):
        """(t, y, v) for evaluation only."""
        if self._y is None:
            raise PlantError("plant not initialised: call reset() first")
        return self.t, tuple(self._y), tuple(self._v)

    def load_position(self) -> tuple:
        """True load position (x2, y2, z2) in m, z down."""
        return tuple(float(c) for c in load_position(self._y))

    def _measure(self) -> BridgeMeasurement:
        c, y, v, rng = self.config, self._y, self._v, self._rng
        u = [v[i] if self._blocked[i] else self._u[i] for i in range(3)]
        self.true_rope_force = float(rope_force(y, v, u, c.params, c.accel_limits, self._force(self.t)))
        ps, vs = c.position_sensor, c.speed_sensor
        return BridgeMeasurement(
            s=(ps.measure(y[0], rng), ps.measure(y[1], rng)), l=c.l_sensor.measure(y[2], rng),
            ds=(vs.measure(v[0], rng), vs.measure(v[1], rng)), dl=vs.measure(v[2], rng),
            rope_force=c.force_sensor.measure(self.true_rope_force, rng),
            swing=None if c.swing_sensor is None else tuple(
                c.swing_sensor.measure(float(a), rng) for a in swing_reading(y[3], y[4], c.swing_kind)),
            t_ns=round(self.t * 1e9))
