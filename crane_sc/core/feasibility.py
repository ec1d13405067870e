"""Feasibility of a planned load trajectory against the kinematic limits (Table 2) and F_S > 0 (Sect. 3.2).

The check samples the trajectory and evaluates the exact flat parameterisation (crane_sc.core.flatness): the
desired generalized state, its derivatives, the feedforward input and the rope force follow from z_d(t) in closed
form, so no integration is needed to know in advance whether the crane can do what is asked. ``check_solution``
applies the same limits to a servo-constraint solution instead.

``min_transition_time`` answers "as fast as allowed": the shortest tf for which the trajectory is feasible.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .flatness import flat_states
from .params import CraneParams, Limits

__all__ = ["Violation", "FeasibilityReport", "InfeasibleTrajectoryError", "check_trajectory", "check_solution",
           "min_transition_time", "check_below_trolley"]


class InfeasibleTrajectoryError(ValueError):
    """A trajectory or goal that violates a limit; ``report`` says which, where and by how much."""

    def __init__(self, report: "FeasibilityReport", message: str | None = None):
        super().__init__(message or str(report))
        self.report = report


@dataclass(frozen=True)
class Violation:
    """The worst violation of one limit: quantity, limit range, worst value, when, and by how much."""

    quantity: str
    unit: str
    bounds: tuple
    value: float
    t: float
    excess: float

    def __str__(self) -> str:
        lo, hi = self.bounds
        return (f"{self.quantity} = {self.value:.4g} {self.unit} at t = {self.t:.2f} s outside "
                f"[{lo:.4g}, {hi:.4g}] {self.unit} by {self.excess:.4g} {self.unit}")


@dataclass
class FeasibilityReport:
    """Result of a feasibility check; ``ok`` is True when no limit is violated."""

    violations: list = field(default_factory=list)
    peaks: dict = field(default_factory=dict)  #: quantity -> (min, max) reached

    @property
    def ok(self) -> bool:
        return not self.violations

    def __str__(self) -> str:
        if self.ok:
            return "feasible: all kinematic limits and F_S > 0 hold"
        return "infeasible: " + "; ".join(str(v) for v in self.violations)


# quantity name, unit, how to get the (lo, hi) limit from Limits
_LIMITS = (
    ("s", "m", lambda L: L.s), ("l", "m", lambda L: L.l), ("phi", "rad", lambda L: L.phi),
    ("ds", "m/s", lambda L: L.ds), ("dl", "m/s", lambda L: L.dl), ("dphi", "rad/s", lambda L: L.dphi),
    ("u_s", "m/s", lambda L: L.ds), ("u_l", "m/s", lambda L: L.dl),
    ("dds", "m/s^2", lambda L: (-L.accel[0], L.accel[0])), ("ddl", "m/s^2", lambda L: (-L.accel[1], L.accel[1])),
    ("rope_force", "N", lambda L: (L.min_rope_force, math.inf)),
)


def _evaluate(t, series: dict, limits, nan_is_slack: bool = False, table=_LIMITS) -> FeasibilityReport:
    """The report of ``series`` (quantity -> values at times ``t``) against ``limits`` read through ``table``
    (quantity, unit, limits -> (lo, hi)). ``nan_is_slack``: NaN marks a sample where the rope is slack and the state
    is undefined (flat_states); it is reported by the rope force only. Otherwise a non-finite value is itself a
    violation (a diverged solution)."""
    report = FeasibilityReport()
    t = np.asarray(t)
    for name, unit, get in table:
        if name not in series:
            continue
        vals = np.asarray(series[name], dtype=float)
        lo, hi = get(limits)
        tt = t
        if nan_is_slack:
            finite = np.isfinite(vals)
            if not np.any(finite):
                continue
            vals, tt = vals[finite], t[finite]
        report.peaks[name] = (float(np.min(vals)), float(np.max(vals)))
        over = np.maximum(vals - hi, lo - vals)
        if name == "rope_force":
            over = np.where(vals <= lo, np.maximum(lo - vals, 1e-12), over)  # F_S > min is strict
        if not np.all(np.isfinite(vals)):
            k = int(np.argmax(~np.isfinite(vals)))
            report.violations.append(Violation(name, unit, (lo, hi), float(vals[k]), float(tt[k]), math.inf))
        elif np.max(over) > 0.0:
            k = int(np.argmax(over))
            report.violations.append(Violation(name, unit, (lo, hi), float(vals[k]), float(tt[k]), float(over[k])))
    return report


def check_trajectory(trajectory, params: CraneParams, limits: Limits, dt: float = 0.01) -> FeasibilityReport:
    """Check a trajectory (``sample(t)``, ``tf``) against ``limits``, sampled every ``dt`` s from 0 to tf (all
    samples at once through ``samples(t)`` where the trajectory has it)."""
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"sampling step dt must be positive, got {dt!r}")
    n = max(int(math.ceil(trajectory.tf / dt)), 1)
    t = np.linspace(0.0, trajectory.tf, n + 1)
    many = getattr(trajectory, "samples", None)
    refs = many(t) if many is not None else np.stack([trajectory.sample(ti) for ti in t])
    check_below_trolley(t, refs[:, 0, 1])
    return _evaluate(t, flat_states(refs, params), limits, nan_is_slack=True)


def check_below_trolley(t, z2) -> None:
    """InfeasibleTrajectoryError at the first sample whose load depth ``z2`` (m, z down) is not below the trolley:
    no rope length and no swing reach it (planar and spatial plans alike)."""
    below = np.asarray(z2) <= 0.0
    if np.any(below):
        i = int(np.argmax(below))
        z, ti = float(z2[i]), float(t[i])
        raise InfeasibleTrajectoryError(FeasibilityReport([Violation("z2", "m", (0.0, math.inf), z, ti, -z)]),
                                        f"the load must hang below the trolley (z2 > 0, z down); z2 = {z:.3g} m "
                                        f"at t = {ti:.2f} s")


def check_solution(solution, limits: Limits) -> FeasibilityReport:
    """Apply the same limits to a servo-constraint FeedforwardSolution (as the paper's F_S > 0 check)."""
    y, v, u = solution.y, solution.v, solution.u
    dv = np.vstack([np.zeros((1, 3)), np.diff(v, axis=0) / solution.dt])
    series = {"s": y[:, 0], "l": y[:, 1], "phi": y[:, 2], "ds": v[:, 0], "dl": v[:, 1], "dphi": v[:, 2],
              "u_s": u[:, 0], "u_l": u[:, 1], "dds": dv[:, 0], "ddl": dv[:, 1], "rope_force": solution.rope_force}
    return _evaluate(solution.t, series, limits)


def min_transition_time(make_trajectory, params: CraneParams, limits: Limits, dt: float = 0.01,
                        tf_min: float = 0.1, tf_max: float = 600.0, resolution: float = 0.05):
    """Shortest transition time tf (s) for which ``make_trajectory(tf)`` is feasible, and its report.

    Velocities, accelerations, swing and the deviation of the trolley from below the load all shrink as tf
    grows, so feasibility is monotone in tf for the paths built here and bisection applies. The result is rounded
    up to a multiple of ``dt`` (at least ``resolution`` s accuracy). A path that is infeasible even at ``tf_max``
    (e.g. the goal lies outside the rail or rope range) raises InfeasibleTrajectoryError with that report.
    """
    if not (0.0 < tf_min < tf_max):
        raise ValueError("need 0 < tf_min < tf_max")
    hi = max(tf_min, 1.0)
    rep_hi = check_trajectory(make_trajectory(hi), params, limits, dt)
    while not rep_hi.ok:
        if hi >= tf_max:
            raise InfeasibleTrajectoryError(rep_hi, f"no transition time up to {tf_max:g} s is feasible: {rep_hi}")
        hi = min(2.0 * hi, tf_max)
        rep_hi = check_trajectory(make_trajectory(hi), params, limits, dt)
    lo = tf_min
    if check_trajectory(make_trajectory(lo), params, limits, dt).ok:
        hi = lo
    while hi - lo > resolution:
        mid = 0.5 * (lo + hi)
        rep = check_trajectory(make_trajectory(mid), params, limits, dt)
        if rep.ok:
            hi, rep_hi = mid, rep
        else:
            lo = mid
    tf = round(math.ceil(hi / dt - 1e-9) * dt, 9)
    if tf != hi:
        rep_hi = check_trajectory(make_trajectory(tf), params, limits, dt)
    return tf, rep_hi
