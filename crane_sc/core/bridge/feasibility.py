"""Feasibility of a load path in space against the bridge crane's limits, and the shortest feasible time.

As for the planar crane (crane_sc.core.feasibility, whose report and violation types this uses): the trajectory is
sampled and the exact flat parameterisation (crane_sc.core.bridge.flatness) gives every drive's position, speed,
acceleration and input, both swing angles and their rates and the rope force in closed form, so a plan is judged
before the crane moves. ``bridge_min_transition_time`` bisects the transition time (feasibility is monotone in tf
for the paths of crane_sc.core.bridge.trajectory: speeds, accelerations and swing shrink as tf grows).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..feasibility import FeasibilityReport, InfeasibleTrajectoryError, Violation, _evaluate, check_below_trolley
from ..params import ParameterError
from .flatness import bridge_flat_states
from .model import BridgeParams

__all__ = ["BridgeLimits", "check_bridge_trajectory", "bridge_min_transition_time"]


@dataclass(frozen=True)
class BridgeLimits:
    """Admissible ranges of the bridge crane, SI units; speeds and accelerations per drive (bridge, trolley, hoist)
    are symmetric bounds of |.|."""

    runway: tuple = (0.0, 40.0)      #: bridge position s_x in m (the runway's end stops)
    girder: tuple = (0.0, 20.0)      #: trolley position s_y in m (the girder's end stops)
    rope: tuple = (2.0, 20.0)        #: rope length l in m (the SMC per axis is singular near 1.5 m: Table 3)
    speed: tuple = (2.0, 2.0, 2.0)   #: |u|, |s'| in m/s per drive
    accel: tuple = (3.0, 3.0, 5.0)   #: |s''| in m/s^2 per drive
    swing: float = 0.3               #: |phi_x|, |phi_y| in rad
    swing_rate: float = 0.5          #: |phi_x'|, |phi_y'| in rad/s
    min_rope_force: float = 0.0      #: F_S > this, N

    def __post_init__(self) -> None:
        for name in ("runway", "girder", "rope"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ParameterError(f"BridgeLimits.{name} must be a finite range (lo < hi), got {(lo, hi)!r}")
        if self.rope[0] <= 0.0:
            raise ParameterError("BridgeLimits.rope must be positive lengths")
        for name in ("speed", "accel"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(c) and c > 0.0 for c in v):
                raise ParameterError(f"BridgeLimits.{name} must be three positive numbers, got {v!r}")
        if not (0.0 < self.swing < 0.5 * math.pi and 0.0 < self.swing_rate < math.inf):
            raise ParameterError("BridgeLimits.swing must be in (0, pi/2) rad and swing_rate positive")
        if not (math.isfinite(self.min_rope_force) and self.min_rope_force >= 0.0):
            raise ParameterError(f"BridgeLimits.min_rope_force must be >= 0 N, got {self.min_rope_force!r}")


def _sym(c):
    return (-c, c)


_TABLE = (
    ("s_x", "m", lambda L: L.runway), ("s_y", "m", lambda L: L.girder), ("l", "m", lambda L: L.rope),
    ("phi_x", "rad", lambda L: _sym(L.swing)), ("phi_y", "rad", lambda L: _sym(L.swing)),
    ("ds_x", "m/s", lambda L: _sym(L.speed[0])), ("ds_y", "m/s", lambda L: _sym(L.speed[1])),
    ("dl", "m/s", lambda L: _sym(L.speed[2])),
    ("dphi_x", "rad/s", lambda L: _sym(L.swing_rate)), ("dphi_y", "rad/s", lambda L: _sym(L.swing_rate)),
    ("u_x", "m/s", lambda L: _sym(L.speed[0])), ("u_y", "m/s", lambda L: _sym(L.speed[1])),
    ("u_l", "m/s", lambda L: _sym(L.speed[2])),
    ("dds_x", "m/s^2", lambda L: _sym(L.accel[0])), ("dds_y", "m/s^2", lambda L: _sym(L.accel[1])),
    ("ddl", "m/s^2", lambda L: _sym(L.accel[2])),
    ("rope_force", "N", lambda L: (L.min_rope_force, math.inf)),
)
_STATE = ("s_x", "s_y", "l", "phi_x", "phi_y")


def check_bridge_trajectory(trajectory, params: BridgeParams, limits: BridgeLimits,
                            dt: float = 0.01) -> FeasibilityReport:
    """Check a (5, 3) sampler with ``tf`` against ``limits``, sampled every ``dt`` s from 0 to tf."""
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"sampling step dt must be positive, got {dt!r}")
    t = np.linspace(0.0, trajectory.tf, max(int(math.ceil(trajectory.tf / dt)), 1) + 1)
    refs = np.stack([np.asarray(trajectory.sample(tk), dtype=float) for tk in t])
    if refs.shape != (t.size, 5, 3) or not np.all(np.isfinite(refs)):
        raise ValueError("the trajectory's samples must be finite (5, 3) arrays (r and four derivatives)")
    check_below_trolley(t, refs[:, 0, 2])
    fs = bridge_flat_states(refs, params)
    series = {name: fs["y"][:, i] for i, name in enumerate(_STATE)}
    series.update({"d" + name: fs["v"][:, i] for i, name in enumerate(_STATE)})
    series.update(dds_x=fs["dv"][:, 0], dds_y=fs["dv"][:, 1], ddl=fs["dv"][:, 2], u_x=fs["u"][:, 0],
                  u_y=fs["u"][:, 1], u_l=fs["u"][:, 2], rope_force=fs["rope_force"])
    return _evaluate(t, series, limits, nan_is_slack=True, table=_TABLE)


def bridge_min_transition_time(make_trajectory, params: BridgeParams, limits: BridgeLimits, dt: float = 0.01,
                               tf_max: float = 600.0, resolution: float = 0.05):
    """Shortest tf (s, a multiple of dt) for which ``make_trajectory(tf)`` is feasible, and its report;
    InfeasibleTrajectoryError if none up to ``tf_max`` is (a goal outside the crane's reach)."""
    def ok(tf):
        rep = check_bridge_trajectory(make_trajectory(tf), params, limits, dt)
        return rep.ok, rep
    # at rest the trolley is above the load and the rope as long as its depth: an end outside the crane's reach is
    # infeasible at every tf (without this the doubling would sample up to tf_max)
    traj = make_trajectory(1.0)
    for tk, r in ((0.0, traj.sample(0.0)[0]), (traj.tf, traj.sample(traj.tf)[0])):
        for name, value, (lo, hi) in (("s_x", r[0], limits.runway), ("s_y", r[1], limits.girder),
                                      ("l", r[2], limits.rope)):
            if not lo <= value <= hi:
                rep = FeasibilityReport([Violation(name, "m", (lo, hi), float(value), tk,
                                                   float(max(value - hi, lo - value)))])
                raise InfeasibleTrajectoryError(rep, f"an end of the path is outside the crane's reach: {rep}")
    hi = 1.0
    good, rep_hi = ok(hi)
    while not good:
        if hi >= tf_max:
            raise InfeasibleTrajectoryError(rep_hi, f"no transition time up to {tf_max:g} s is feasible: {rep_hi}")
        hi = min(2.0 * hi, tf_max)
        good, rep_hi = ok(hi)
    lo = 0.1
    while hi - lo > resolution:
        mid = 0.5 * (lo + hi)
        good, rep = ok(mid)
        hi, lo, rep_hi = (mid, lo, rep) if good else (hi, mid, rep_hi)
    tf = round(math.ceil(hi / dt - 1e-9) * dt, 9)
    if tf != hi:
        rep_hi = ok(tf)[1]
    return tf, rep_hi
