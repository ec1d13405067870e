"""Physical parameters, kinematic limits and the state order of the crane model (one place for each fact).

The numbers are those of the paper's laboratory crane: Table 1 (physical parameters) and Table 2
(admissible kinematic ranges). The rail range is a configuration value: the paper's own trajectories 1 and 2
put the trolley at s in [11, 15] m, outside Table 2's s in [0, 13] m, so the shipped default rail range is
[0, 20] m (see README, "Rail range").
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

__all__ = [
    "STATE_NAMES", "JOINT_NAMES", "SWING_JOINT", "INPUT_NAMES", "G_STANDARD", "TRAVEL_MARGIN",
    "CraneParams", "Limits", "SensorNoise", "ParameterError", "check_vector", "check_dt",
]

#: Order of the generalized coordinates y = [s, l, phi] (Eq. 1); v = y' uses the same order.
STATE_NAMES = ("s", "l", "phi")
#: ros2_control joint names of the actuated coordinates, in the order of the input u = [u_s, u_l] (Eq. 2).
JOINT_NAMES = ("trolley", "hoist")
#: Joint name of the (unactuated) swing angle phi, used on the simulator's truth topic.
SWING_JOINT = "swing"
#: Order of the inputs u (Eq. 2): reference velocities of trolley and rope.
INPUT_NAMES = ("u_s", "u_l")
#: Standard gravity in m/s^2.
G_STANDARD = 9.80665
#: Distance in m the controller's travel guard keeps from the rail and rope ends (limits.s, limits.l): goals closer
#: to an end cannot be reached, so the trajectory generator refuses them.
TRAVEL_MARGIN = 0.05


class ParameterError(ValueError):
    """A physical parameter, limit or tuning value that makes no physical or numerical sense."""


def check_vector(x, n: int, name: str, error: type = ParameterError) -> tuple:
    """Return ``x`` as a tuple of ``n`` finite Python floats, or raise ``error`` (an exception class).

    Accepts any sequence (tuple, list, 1-D numpy array). Plain Python on purpose: it runs on every command and
    measurement, and for a few floats it costs a tenth of numpy's asarray-and-check.
    """
    try:
        size = len(x)
        out = tuple(float(c) for c in x) if size == n else None
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be a sequence of {n} numbers, got {x!r}") from exc
    if out is None:
        raise error(f"{name} must have {n} entries, got {size}")
    for c in out:
        if not math.isfinite(c):
            raise error(f"{name} contains a non-finite value: {out!r}")
    return out


def check_dt(dt, error: type = ParameterError) -> float:
    """Control period in s: finite and in (0, 1] s, else raise ``error`` (an exception class)."""
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or not 0.0 < dt <= 1.0:
        raise error(f"control period dt must be in (0, 1] s, got {dt!r}")
    return float(dt)


def _check_finite(obj) -> None:
    for f in fields(obj):
        val = getattr(obj, f.name)
        vals = val if isinstance(val, tuple) else (val,)
        for x in vals:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise ParameterError(f"{type(obj).__name__}.{f.name} must be finite numbers, got {val!r}")


@dataclass(frozen=True)
class CraneParams:
    """Physical parameters of the crane (Table 1), SI units."""

    tau_s: float = 0.03      #: trolley actuator time constant in s (Eq. 3)
    tau_l: float = 0.02      #: winch actuator time constant in s (Eq. 4)
    g: float = G_STANDARD    #: gravitational acceleration in m/s^2
    load_mass: float = 12.9  #: load mass m in kg (only used for the rope force F_S = -2 m lambda l)

    def __post_init__(self) -> None:
        _check_finite(self)
        for name in ("tau_s", "tau_l", "g", "load_mass"):
            if getattr(self, name) <= 0.0:
                raise ParameterError(f"CraneParams.{name} must be > 0, got {getattr(self, name)!r}")

    def with_(self, **changes) -> "CraneParams":
        """Copy with some fields changed (validated again)."""
        return replace(self, **changes)


@dataclass(frozen=True)
class Limits:
    """Admissible kinematic ranges (Table 2), SI units. Each range is (min, max).

    ``s`` (the rail) defaults to (0, 20) m instead of Table 2's (0, 13) m so that the paper's own
    trajectories 1 and 2 (trolley at s in [11, 15] m) are admissible.
    """

    phi: tuple = (-0.2, 0.2)     #: swing angle in rad
    dphi: tuple = (-0.25, 0.25)  #: swing angular velocity in rad/s
    l: tuple = (3.0, 12.0)       #: rope length in m
    dl: tuple = (-2.0, 2.0)      #: rope velocity in m/s
    s: tuple = (0.0, 20.0)       #: trolley position (rail range) in m
    ds: tuple = (-3.0, 3.0)      #: trolley velocity in m/s
    min_rope_force: float = 0.0  #: smallest admissible rope force F_S in N (the paper demands F_S > 0)
    #: largest trolley / hoist acceleration the command may ask for, m/s^2 (command rate limit)
    accel: tuple = field(default=(3.0, 3.0))

    def __post_init__(self) -> None:
        _check_finite(self)
        for name in ("phi", "dphi", "l", "dl", "s", "ds"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ParameterError(f"Limits.{name} must satisfy min < max, got {(lo, hi)!r}")
        for name in ("dphi", "dl", "ds"):
            lo, hi = getattr(self, name)
            if not lo < 0.0 < hi:
                raise ParameterError(f"Limits.{name} must contain 0 (rest), got {(lo, hi)!r}")
        if self.l[0] <= 0.0:
            raise ParameterError(f"Limits.l must be positive rope lengths, got {self.l!r}")
        if len(self.accel) != 2 or min(self.accel) <= 0.0:
            raise ParameterError(f"Limits.accel must be two positive accelerations, got {self.accel!r}")
        if self.min_rope_force < 0.0:
            raise ParameterError("Limits.min_rope_force must be >= 0 N")

    @property
    def velocity(self) -> tuple:
        """Velocity ranges of the actuated joints in input order (u_s, u_l), m/s."""
        return (self.ds, self.dl)

    def with_(self, **changes) -> "Limits":
        return replace(self, **changes)


@dataclass(frozen=True)
class SensorNoise:
    """Sensors of the crane: white-noise standard deviation and quantisation step of each channel (SI units).

    The default is the simulated laboratory crane: absolute encoders on trolley and winch (s, l), their
    velocities as joint_state_broadcaster publishes them, and the load cell in the rope (F_S).
    """

    s: float = 5e-4            #: trolley position noise, m
    l: float = 5e-4            #: rope length noise, m
    ds: float = 2e-3           #: trolley velocity noise, m/s
    dl: float = 2e-3           #: rope velocity noise, m/s
    rope_force: float = 1.0    #: load cell noise, N
    s_resolution: float = 1e-4           #: encoder resolution, m
    l_resolution: float = 1e-4           #: encoder resolution, m
    rope_force_resolution: float = 0.1   #: load cell resolution, N
    swing: float = 1e-3        #: rope-angle (swing sensor) noise, rad, where the crane has one

    def __post_init__(self) -> None:
        _check_finite(self)
        for f in fields(self):
            if getattr(self, f.name) < 0.0:
                raise ParameterError(f"SensorNoise.{f.name} must be >= 0, got {getattr(self, f.name)!r}")
