"""Simulated overhead crane: Eq. 7 of the paper plus the realism a controller must survive (ROS-free).

The true plant integrates Eq. 7 (crane_sc.core.model) with the velocity command u = (u_s, u_l) held over one
control period dt (zero-order hold, like a ros2_control velocity interface), and returns what a real driver
publishes: trolley position s, rope length l, their velocities (joint_state_broadcaster) and the rope force
(load cell), with optional white noise and quantisation.

Horizontal disturbance force F_d (N, +x) on the load: ``disturbance`` (a function of time, e.g. a Gust) plus the
drag of ``wind`` against the load's velocity (crane_sim.wind: mean, Dryden turbulence, a discrete gust). With e = (sin phi, cos phi) the rope direction (trolley to
load, z down) and t = (cos phi, -sin phi) the tangential direction, the load acceleration (Eq. 8 differentiated
twice) has the components

    a . t = s'' cos(phi) + l phi'' + 2 l' phi',     a . e = s'' sin(phi) + l'' - l phi'^2,

and Newton's law m a = m g e_z - F_S e + F_d e_x projected on t and e gives

    l phi'' = -g sin(phi) - 2 l' phi' - s'' cos(phi) + F_d cos(phi) / m      (third row of Eq. 7 + F_d),
    F_S = m (g cos(phi) - a . e) + F_d sin(phi)                               (rope force, N).

Drives: the command is clipped to the velocity limits, and each drive's acceleration (u - v) / tau (Eq. 3, 4)
is clipped to its acceleration limit (torque limit). End stops: when s or l reaches a stop, the axis stops
inelastically; for the trolley the impulse conserves the tangential load velocity,
cos(phi) Delta s' + l Delta phi' = 0, so the load swings on. The axis stays blocked while the command pushes
into the stop.

Integration: fixed-step classic RK4 with ``substeps`` per period (verified against solve_ivp DOP853 in
test/unit/test_plant.py); the right-hand side is smooth inside a period unless a limit switches.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional, Union

import numpy as np

from crane_sc.core import model
from crane_sc.core.params import CraneParams, Limits, SensorNoise, check_vector
from crane_sc.core.records import Measurement  # noqa: F401 - what step() returns (re-exported)

from .wind import Wind, WindSettings

__all__ = ["PlantError", "SensorChannel", "Gust", "PlantConfig", "Measurement", "CranePlant"]


class PlantError(ValueError):
    """Bad plant configuration, initial state or command; or a non-finite simulation result."""


def _num(x, what: str, lo: float = -math.inf, strict: bool = False) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)):
        raise PlantError(f"{what} must be a number, got {x!r}")
    x = float(x)
    if not math.isfinite(x) or x < lo or (strict and x == lo):
        raise PlantError(f"{what} must be finite and {'>' if strict else '>='} {lo}, got {x!r}")
    return x


def _vec(x, n: int, what: str) -> tuple:
    """``x`` as ``n`` finite floats, else PlantError."""
    return check_vector(x, n, what, error=PlantError)


def _range(r, what: str) -> tuple:
    lo, hi = _vec(r, 2, what)
    if not lo < hi:
        raise PlantError(f"{what} must satisfy min < max, got {r!r}")
    return lo, hi


@dataclass(frozen=True)
class SensorChannel:
    """Additive white noise, then quantisation, of one measured channel (unit of the channel)."""

    std: float = 0.0         #: noise standard deviation (m, m/s or N)
    resolution: float = 0.0  #: quantisation step (m, m/s or N); 0: no quantisation

    def __post_init__(self) -> None:
        _num(self.std, "SensorChannel.std", 0.0)
        _num(self.resolution, "SensorChannel.resolution", 0.0)

    def measure(self, x: float, rng: np.random.Generator) -> float:
        if self.std > 0.0:
            x += self.std * float(rng.standard_normal())
        if self.resolution > 0.0:
            x = self.resolution * math.floor(x / self.resolution + 0.5)
        return x


@dataclass(frozen=True)
class Gust:
    """Constant horizontal force on the load during [start, start + duration)."""

    start: float = 0.0      #: s
    duration: float = 1.0   #: s
    amplitude: float = 0.0  #: N, positive along +x (the rail direction)

    def __post_init__(self) -> None:
        _num(self.start, "Gust.start")
        _num(self.duration, "Gust.duration", 0.0, strict=True)
        _num(self.amplitude, "Gust.amplitude")

    def __call__(self, t: float) -> float:
        return self.amplitude if self.start <= t < self.start + self.duration else 0.0


_LIM = Limits()


@dataclass(frozen=True)
class PlantConfig:
    """Everything that makes the simulated crane differ from the ideal Eq. 7 (SI units)."""

    params: CraneParams = field(default_factory=CraneParams)  #: true physical parameters (Table 1)
    dt: float = 0.01     #: control period in s (command held over dt)
    substeps: int = 10   #: RK4 steps per period (1 ms at dt = 10 ms)
    s_sensor: SensorChannel = SensorChannel()      #: trolley position s, m
    l_sensor: SensorChannel = SensorChannel()      #: rope length l, m
    ds_sensor: SensorChannel = SensorChannel()     #: trolley velocity s', m/s
    dl_sensor: SensorChannel = SensorChannel()     #: rope velocity l', m/s
    force_sensor: SensorChannel = SensorChannel()  #: rope force F_S, N
    #: rope angle phi of a swing sensor (an encoder at the rope's suspension), rad; None: the crane has none
    swing_sensor: Optional[SensorChannel] = None
    #: command saturation ((u_s min, max), (u_l min, max)) in m/s; None: off
    velocity_limits: Optional[tuple] = _LIM.velocity
    #: drive acceleration limits (|s''| max, |l''| max) in m/s^2; None: off
    accel_limits: Optional[tuple] = _LIM.accel
    rail: Optional[tuple] = _LIM.s        #: trolley end stops (min, max) in m; None: none
    rope: Optional[tuple] = _LIM.l        #: rope-length end stops (min, max) in m; None: none
    #: horizontal force on the load in N: None, a Gust, or a callable f(t) -> N
    disturbance: Union[None, Gust, Callable[[float], float]] = None
    #: wind on the load (crane_sim.wind: drag against the load's velocity), on top of ``disturbance``; None: none
    wind: Optional[WindSettings] = None
    seed: Optional[int] = 0               #: measurement-noise seed (None: nondeterministic)

    def __post_init__(self) -> None:
        if not isinstance(self.params, CraneParams):
            raise PlantError("PlantConfig.params must be a CraneParams")
        _num(self.dt, "PlantConfig.dt in s", 0.0, strict=True)
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, int) or not 1 <= self.substeps <= 1000:
            raise PlantError(f"PlantConfig.substeps must be an integer in [1, 1000], got {self.substeps!r}")
        for name in ("s_sensor", "l_sensor", "ds_sensor", "dl_sensor", "force_sensor"):
            if not isinstance(getattr(self, name), SensorChannel):
                raise PlantError(f"PlantConfig.{name} must be a SensorChannel")
        if self.swing_sensor is not None and not isinstance(self.swing_sensor, SensorChannel):
            raise PlantError("PlantConfig.swing_sensor must be None or a SensorChannel")
        if self.velocity_limits is not None:
            if not isinstance(self.velocity_limits, (tuple, list)) or len(self.velocity_limits) != 2:
                raise PlantError("PlantConfig.velocity_limits must be ((lo, hi) of u_s, (lo, hi) of u_l) in m/s")
            for r, n in zip(self.velocity_limits, ("u_s", "u_l")):
                lo, hi = _range(r, f"velocity limits of {n}")
                if not lo <= 0.0 <= hi:
                    raise PlantError(f"velocity limits of {n} must contain 0, got {r!r}")
        if self.accel_limits is not None and min(_vec(self.accel_limits, 2, "accel_limits")) <= 0.0:
            raise PlantError(f"PlantConfig.accel_limits must be two positive accelerations, got {self.accel_limits!r}")
        if self.rail is not None:
            _range(self.rail, "PlantConfig.rail")
        if self.rope is not None and _range(self.rope, "PlantConfig.rope")[0] <= 0.0:
            raise PlantError("PlantConfig.rope end stops must be positive lengths")
        if self.disturbance is not None and not callable(self.disturbance):
            raise PlantError("PlantConfig.disturbance must be None, a Gust or a callable f(t) -> N")
        if self.wind is not None and not isinstance(self.wind, WindSettings):
            raise PlantError("PlantConfig.wind must be None or a crane_sim.wind.WindSettings")

    @classmethod
    def for_crane(cls, params: Optional[CraneParams] = None, limits: Optional[Limits] = None, dt: float = 0.01,
                  sensors: Optional[SensorNoise] = SensorNoise(), seed: Optional[int] = 0, swing_sensor: bool = False,
                  **kw) -> "PlantConfig":
        """A crane with true ``params``, drive limits and end stops from ``limits`` and ``sensors`` noise
        (None: ideal sensors), with a swing sensor if ``swing_sensor``; the default is the simulated laboratory
        crane."""
        limits = limits or Limits()
        ch = {}
        if sensors is not None:
            ch = dict(s_sensor=SensorChannel(sensors.s, sensors.s_resolution),
                      l_sensor=SensorChannel(sensors.l, sensors.l_resolution),
                      ds_sensor=SensorChannel(sensors.ds), dl_sensor=SensorChannel(sensors.dl),
                      force_sensor=SensorChannel(sensors.rope_force, sensors.rope_force_resolution))
        if swing_sensor:
            ch["swing_sensor"] = SensorChannel(0.0 if sensors is None else sensors.swing)
        return cls(params=params or CraneParams(), dt=dt, velocity_limits=limits.velocity, accel_limits=limits.accel,
                   rail=limits.s, rope=limits.l, seed=seed, **ch, **kw)


def end_stop(pos: float, speed: float, command: float, stop) -> tuple:
    """One axis at an inelastic end stop ``stop`` = (min, max): (position, speed, blocked, hit). At or beyond a stop
    the axis is held there, a speed into it is lost (hit), and the axis stays blocked while its drive's command
    pushes into the stop; within the range nothing changes (planar and bridge plants alike)."""
    side = 1.0 if pos >= stop[1] else (-1.0 if pos <= stop[0] else 0.0)
    if side == 0.0:
        return pos, speed, False, False
    hit = speed * side > 0.0
    if hit:
        speed = 0.0
    return (stop[1] if side > 0.0 else stop[0]), speed, (command - speed) * side > 0.0, hit


class CranePlant:
    """The simulated crane. ``reset`` first, then ``step(u)`` once per period."""

    def __init__(self, config: Optional[PlantConfig] = None):
        self.config = PlantConfig() if config is None else config
        if not isinstance(self.config, PlantConfig):
            raise PlantError("config must be a PlantConfig")
        c = self.config
        self._rng = np.random.default_rng(c.seed)
        self._vlim = None if c.velocity_limits is None else tuple(tuple(map(float, r)) for r in c.velocity_limits)
        self._alim = None if c.accel_limits is None else tuple(map(float, c.accel_limits))
        self._stops = (None if c.rail is None else tuple(map(float, c.rail)),
                       None if c.rope is None else tuple(map(float, c.rope)))
        self._fd = c.disturbance if c.disturbance is not None else (lambda t: 0.0)
        self._wind = None if c.wind is None else Wind(c.wind, c.dt)
        self._x = None        # [s, l, phi, s', l', phi']
        self._t0, self._n = 0.0, 0  # time = t0 + n dt, without round-off accumulating over hours
        self._force = None    # true rope force at the current state, N (computed once per period by _measure)
        self._u = (0.0, 0.0)  # command actually applied by the drives (after saturation), m/s
        self._blocked = [False, False]

    # ------------------------------------------------------------------------------------- set-up
    def reset(self, y0, v0=(0.0, 0.0, 0.0), t0: float = 0.0) -> Measurement:
        """Place the crane at y0 = (s, l, phi), v0 = (s', l', phi') at time t0 (s); the drives hold v0."""
        y0, v0, t0 = _vec(y0, 3, "y0 = (s, l, phi)"), _vec(v0, 3, "v0"), _num(t0, "t0 in s")
        if not 0.0 < y0[1]:
            raise PlantError(f"rope length must be > 0 m, got {y0[1]!r}")
        if not abs(y0[2]) < 0.5 * math.pi:
            raise PlantError(f"swing angle must be in (-pi/2, pi/2) rad, got {y0[2]!r}")
        for i, name in ((0, "trolley position"), (1, "rope length")):
            r = self._stops[i]
            if r is not None and not r[0] <= y0[i] <= r[1]:
                raise PlantError(f"{name} {y0[i]!r} m is outside the end stops {r!r}")
        self._x = list(y0 + v0)
        self._t0, self._n = t0, 0
        if self._wind is not None:
            self._wind.reset(t0)
        self._u = (v0[0], v0[1])
        self._blocked = [False, False]
        return self._measure()

    def set_wind(self, settings: Optional[WindSettings]) -> None:
        """Switch the wind on (``settings``: its turbulence starts now, from its seed) or off (None), between two
        steps (crane_sim's wind.* parameters at run time)."""
        if settings is not None and not isinstance(settings, WindSettings):
            raise PlantError("wind must be None or a crane_sim.wind.WindSettings")
        self._wind = None if settings is None else Wind(settings, self.config.dt)
        if self._wind is not None:
            self._wind.reset(self.t if self._x is not None else 0.0)

    # ------------------------------------------------------------------------------------ stepping
    def step(self, u) -> Measurement:
        """Hold the velocity command u = (u_s, u_l) (m/s) over one period dt; measurement at t + dt."""
        if self._x is None:
            raise PlantError("plant not initialised: call reset() first")
        u = list(_vec(u, 2, "command u = (u_s, u_l) in m/s"))
        if self._vlim is not None:
            for i in range(2):
                u[i] = min(max(u[i], self._vlim[i][0]), self._vlim[i][1])
        u = tuple(u)
        c = self.config
        h = c.dt / c.substeps
        x = list(self._x)
        t = t_k = self.t
        for k in range(c.substeps):
            self._apply_stops(x, u)
            k1 = self._rhs(t, x, u)
            k2 = self._rhs(t + 0.5 * h, [a + 0.5 * h * b for a, b in zip(x, k1)], u)
            k3 = self._rhs(t + 0.5 * h, [a + 0.5 * h * b for a, b in zip(x, k2)], u)
            k4 = self._rhs(t + h, [a + h * b for a, b in zip(x, k3)], u)
            x = [a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
            t = t_k + (k + 1) * h
        self._apply_stops(x, u)
        if not all(math.isfinite(a) for a in x) or not x[1] > 0.0:
            t = self._t0 + (self._n + 1) * c.dt
            raise PlantError(f"simulation produced an invalid state at t = {t:.4f} s: {x!r}")
        self._x, self._u = x, u
        self._n += 1
        return self._measure()

    def _drive_accel(self, x, u):
        """(s'', l'') of Eq. 3, 4, clipped to the acceleration limits and to zero at a blocking end stop."""
        dds, ddl = model.drive_accelerations(x[3:5], u, self.config.params, self._alim)
        blocked = self._blocked
        return 0.0 if blocked[0] else dds, 0.0 if blocked[1] else ddl

    def _force_x(self, t, x) -> float:
        """The horizontal force on the load in N (+x): ``disturbance`` plus the wind's drag (module docstring)."""
        f = self._fd(t)
        if self._wind is not None:
            sp, cp = math.sin(x[2]), math.cos(x[2])
            f += self._wind.force(t, x[3] + x[4] * sp + x[1] * cp * x[5])   # x2' of Eq. 8
        return f

    def _rhs(self, t, x, u):
        p = self.config.params
        dds, ddl = self._drive_accel(x, u)
        y, v = x[0:3], x[3:6]
        ddphi = model.swing_rhs(y, v, dds, p) + self._force_x(t, x) * math.cos(x[2]) / (p.load_mass * x[1])
        return (x[3], x[4], x[5], dds, ddl, ddphi)

    def _apply_stops(self, x, u) -> None:
        """Inelastic end stops (end_stop); a trolley impact keeps the load's tangential velocity."""
        for i in range(2):
            r = self._stops[i]
            if r is None:
                continue
            speed = x[i + 3]
            x[i], x[i + 3], self._blocked[i], hit = end_stop(x[i], speed, u[i], r)
            if hit and i == 0:
                x[5] += math.cos(x[2]) * speed / x[1]

    # -------------------------------------------------------------------------------- evaluation
    @property
    def t(self) -> float:
        """Simulation time in s."""
        return self._t0 + self._n * self.config.dt

    @property
    def true_state(self):
        """(t, y, v): time in s, y = (s, l, phi) in m, m, rad, v = y'. For evaluation only."""
        self._check_ready()
        return self.t, tuple(self._x[0:3]), tuple(self._x[3:6])

    @property
    def applied_command(self) -> tuple:
        """The command (u_s, u_l) in m/s the drives held over the last period (after saturation)."""
        return self._u

    @property
    def true_rope_force(self) -> float:
        """Rope force F_S in N at the current state (disturbance included)."""
        self._check_ready()
        return self._force

    @property
    def true_disturbance(self) -> float:
        """The horizontal force on the load in N (+x) at the current state (gusts and wind). For evaluation only."""
        self._check_ready()
        return self._fd_now

    def load_position(self) -> tuple:
        """True load position (x2, z2) in m, z down (Eq. 8)."""
        self._check_ready()
        return model.output(self._x[0:3])

    def _check_ready(self) -> None:
        if self._x is None:
            raise PlantError("plant not initialised: call reset() first")

    def _measure(self) -> Measurement:
        """Sample the sensors at the current state; also stores the true rope force of that state."""
        c, x, rng, t = self.config, self._x, self._rng, self.t
        dds, ddl = self._drive_accel(x, self._u)
        self._fd_now = self._force_x(t, x)
        self._force = (model.rope_force_from_accelerations(x[0:3], x[3:6], dds, ddl, c.params)
                       + self._fd_now * math.sin(x[2]))
        return Measurement(s=c.s_sensor.measure(x[0], rng), l=c.l_sensor.measure(x[1], rng),
                           ds=c.ds_sensor.measure(x[3], rng), dl=c.dl_sensor.measure(x[4], rng),
                           rope_force=c.force_sensor.measure(self._force, rng),
                           swing=None if c.swing_sensor is None else c.swing_sensor.measure(x[2], rng),
                           t_ns=round(t * 1e9))
