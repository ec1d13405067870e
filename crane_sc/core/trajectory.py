"""Desired load trajectories z_d(t) = (x2, z2)(t) with exact time derivatives up to order 4 (Sect. 6).

A trajectory is a geometric path p(sigma), parameterised by arc length sigma in m (Eq. 51), composed with the
timing law sigma(t) of Eq. 52. ``sample(t)`` returns a (5, 2) array: rows are z, z', z'', z''', z'''' in
m, m/s, ..., m/s^4; columns are x2 (horizontal) and z2 (vertical, pointing down). Before t = 0 and after
t = tf the load is at rest at the end points.

Classes
-------
LinePath, SemicirclePath : geometric paths with derivatives d^k p / d sigma^k, k = 0..4
PathTrajectory           : path + timing law Eq. 52 (the paper's trajectories)
RestToRestPolyline       : several waypoints, each segment C4-smooth and at rest at the waypoints
ReplanTrajectory         : degree-9 polynomial from an arbitrary current reference (z..z'''') to rest at a goal
Stationary               : the load held at rest at one point
Shifted                  : a trajectory started at a later time
"""
from __future__ import annotations

import math

import numpy as np

from .timing import timing_law, timing_law_many

__all__ = [
    "LinePath", "SemicirclePath", "PathTrajectory", "RestToRestPolyline", "ReplanTrajectory", "Shifted", "Stationary",
    "line", "semicircle", "paper_trajectory", "PAPER_TRAJECTORIES", "TrajectoryError",
]


class TrajectoryError(ValueError):
    """A trajectory definition that cannot be built (bad numbers, zero length, wrong shapes)."""


def point_array(p, what: str, axes: str = "x, z") -> np.ndarray:
    """``p`` as a finite point with one coordinate per name in ``axes`` (m), or TrajectoryError."""
    n = len(axes.split(","))
    try:
        a = np.asarray(p, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise TrajectoryError(f"{what} must be a point ({axes}) in m, got {p!r}") from exc
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise TrajectoryError(f"{what} must be a finite point ({axes}) in m, got {p!r}")
    return a


def _point(p, what: str):
    a = point_array(p, what)
    return float(a[0]), float(a[1])


def _positive(x, what: str) -> float:
    try:
        x = float(x)
    except (TypeError, ValueError) as exc:
        raise TrajectoryError(f"{what} must be a number, got {x!r}") from exc
    if not (math.isfinite(x) and x > 0.0):
        raise TrajectoryError(f"{what} must be positive and finite, got {x!r}")
    return x


class LinePath:
    """Straight path p(sigma) = p0 + sigma / sigma_t (pf - p0) of Eq. 51."""

    def __init__(self, p0, pf):
        self.p0, self.pf = _point(p0, "p0"), _point(pf, "pf")
        dx, dz = self.pf[0] - self.p0[0], self.pf[1] - self.p0[1]
        self.length = math.hypot(dx, dz)
        if self.length < 1e-9:
            raise TrajectoryError(f"start and goal coincide ({self.p0}); nothing to move")
        self._e = (dx / self.length, dz / self.length)

    def derivatives(self, sigma: float):
        """(p, p', p'', p''', p'''') with respect to arc length."""
        e = self._e
        return ((self.p0[0] + sigma * e[0], self.p0[1] + sigma * e[1]), e, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))

    def derivatives_many(self, sigma) -> np.ndarray:
        """derivatives for an array of arc lengths: (5, 2, N)."""
        sigma = np.asarray(sigma, dtype=float)
        out = np.zeros((5, 2, sigma.size))
        for i in range(2):
            out[0, i] = self.p0[i] + sigma * self._e[i]
            out[1, i] = self._e[i]
        return out


class SemicirclePath:
    """Half circle of radius R from p0 to p0 + (2 R direction, 0).

    ``over_top=True`` goes through the smaller z (upwards, z points down) as in the paper's trajectory 3.
    """

    def __init__(self, p0, radius, direction: int = 1, over_top: bool = True):
        self.p0 = _point(p0, "p0")
        self.radius = _positive(radius, "radius")
        if direction not in (1, -1):
            raise TrajectoryError(f"direction must be +1 or -1, got {direction!r}")
        self.direction = direction
        self.over_top = bool(over_top)
        self.centre = (self.p0[0] + direction * self.radius, self.p0[1])
        self.pf = (self.p0[0] + 2.0 * direction * self.radius, self.p0[1])
        self.length = math.pi * self.radius

    def derivatives(self, sigma: float):
        # angle a runs 0..pi; p = c + R (-dir cos a, -side sin a), side = +1 over the top (smaller z)
        r = self.radius
        d = float(self.direction)
        side = 1.0 if self.over_top else -1.0
        a = sigma / r
        ca, sa = math.cos(a), math.sin(a)
        out = [(self.centre[0] - d * r * ca, self.centre[1] - side * r * sa)]
        # d^k/da^k of (cos, sin): k=1 (-sin, cos), k=2 (-cos, -sin), k=3 (sin, -cos), k=4 (cos, sin)
        dc = ((-sa, ca), (-ca, -sa), (sa, -ca), (ca, sa))
        scale = 1.0
        for k in range(4):
            scale /= r
            out.append((-d * r * scale * dc[k][0], -side * r * scale * dc[k][1]))
        return tuple(out)

    def derivatives_many(self, sigma) -> np.ndarray:
        """derivatives for an array of arc lengths: (5, 2, N)."""
        r, d = self.radius, float(self.direction)
        side = 1.0 if self.over_top else -1.0
        a = np.asarray(sigma, dtype=float) / r
        ca, sa = np.cos(a), np.sin(a)
        out = np.empty((5, 2, a.size))
        out[0, 0], out[0, 1] = self.centre[0] - d * r * ca, self.centre[1] - side * r * sa
        dc = ((-sa, ca), (-ca, -sa), (sa, -ca), (ca, sa))
        scale = 1.0
        for k in range(4):
            scale /= r
            out[k + 1, 0], out[k + 1, 1] = -d * r * scale * dc[k][0], -side * r * scale * dc[k][1]
        return out


def _compose(path_derivs, sig):
    """Faa di Bruno up to order 4: time derivatives of p(sigma(t)) from d^k p/d sigma^k and sigma^(k)(t)."""
    (p0, p1, p2, p3, p4) = path_derivs
    s1, s2, s3, s4 = sig[1], sig[2], sig[3], sig[4]
    out = np.empty((5, 2))
    for i in range(2):
        out[0, i] = p0[i]
        out[1, i] = p1[i] * s1
        out[2, i] = p2[i] * s1 * s1 + p1[i] * s2
        out[3, i] = p3[i] * s1 ** 3 + 3.0 * p2[i] * s1 * s2 + p1[i] * s3
        out[4, i] = (p4[i] * s1 ** 4 + 6.0 * p3[i] * s1 * s1 * s2
                     + p2[i] * (3.0 * s2 * s2 + 4.0 * s1 * s3) + p1[i] * s4)
    return out


class PathTrajectory:
    """A geometric path traversed with the timing law of Eq. 52 in transition time tf (s)."""

    def __init__(self, path, tf: float, name: str = ""):
        self.path = path
        self.tf = _positive(tf, "transition time tf")
        self.name = name or type(path).__name__
        self.start = path.derivatives(0.0)[0]
        self.goal = path.derivatives(path.length)[0]

    def sample(self, t: float) -> np.ndarray:
        """(5, 2) array of z_d and its first four time derivatives at time t (s)."""
        sig = timing_law(t, self.tf, self.path.length)
        return _compose(self.path.derivatives(sig[0]), sig)

    def samples(self, t) -> np.ndarray:
        """``sample`` for an array of times: (N, 5, 2) (Faa di Bruno on arrays)."""
        s0, s1, s2, s3, s4 = timing_law_many(t, self.tf, self.path.length)
        p0, p1, p2, p3, p4 = self.path.derivatives_many(s0)
        out = np.empty((s0.size, 5, 2))
        out[:, 0] = p0.T
        out[:, 1] = (p1 * s1).T
        out[:, 2] = (p2 * s1 * s1 + p1 * s2).T
        out[:, 3] = (p3 * s1 ** 3 + 3.0 * p2 * s1 * s2 + p1 * s3).T
        out[:, 4] = (p4 * s1 ** 4 + 6.0 * p3 * s1 * s1 * s2 + p2 * (3.0 * s2 * s2 + 4.0 * s1 * s3) + p1 * s4).T
        return out

    def with_tf(self, tf: float) -> "PathTrajectory":
        return PathTrajectory(self.path, tf, self.name)


class Stationary:
    """The load at rest at ``point`` (x, z) in m for all times (tf = 0)."""

    def __init__(self, point, name: str = "hold"):
        self.start = self.goal = _point(point, "point")
        self.tf, self.name = 0.0, name
        self._sample = np.zeros((5, 2))
        self._sample[0] = self.start

    def sample(self, t: float) -> np.ndarray:
        return self._sample.copy()


class Shifted:
    """``traj`` started at time ``t0`` (s): sample(t) = traj.sample(t - t0)."""

    def __init__(self, traj, t0: float):
        self.traj, self.t0 = traj, float(t0)
        self.tf = self.t0 + traj.tf
        self.start, self.goal, self.name = traj.start, traj.goal, getattr(traj, "name", "")

    def sample(self, t: float) -> np.ndarray:
        return self.traj.sample(t - self.t0)


def segment_durations(segments, durations, speed: float) -> list:
    """Each segment's time in s: ``durations`` (one positive number per segment) or its length at the mean
    ``speed`` in m/s (a polyline's legs, planar or in space)."""
    if durations is None:
        speed = _positive(speed, "speed")
        durations = [seg.length / speed for seg in segments]
    if len(durations) != len(segments):
        raise TrajectoryError(f"need {len(segments)} segment durations, got {len(durations)}")
    return [_positive(d, "segment duration") for d in durations]


class RestToRestPolyline:
    """Straight segments through waypoints, each with the timing law of Eq. 52: the load stops at each
    waypoint, so the whole trajectory is C4-smooth. ``durations`` gives each segment's time in s (default:
    proportional to length with the given mean ``speed`` in m/s)."""

    def __init__(self, waypoints, durations=None, speed: float = 0.3, name: str = "polyline"):
        pts = [_point(p, f"waypoint {i}") for i, p in enumerate(waypoints)]
        if len(pts) < 2:
            raise TrajectoryError("a polyline needs at least two waypoints")
        segs = [LinePath(a, b) for a, b in zip(pts[:-1], pts[1:])]
        self.segments = []
        t0 = 0.0
        for seg, dur in zip(segs, segment_durations(segs, durations, speed)):
            self.segments.append(Shifted(PathTrajectory(seg, dur), t0))
            t0 += dur
        self.tf, self.name = t0, name
        self.start, self.goal = pts[0], pts[-1]
        self._starts = [s.t0 for s in self.segments]

    def sample(self, t: float) -> np.ndarray:
        i = int(np.searchsorted(self._starts, t, side="right")) - 1
        return self.segments[max(i, 0)].sample(t)


class ReplanTrajectory:
    """Degree-9 polynomial per axis from an arbitrary reference state (z, z', .., z'''' at t = 0) to rest at
    ``goal`` at t = tf: C4-continuous with the reference it replaces, so the feedforward stays smooth. The planar
    crane's (5, 2) references, or the bridge crane's (5, 3) with a goal (x, y, z)."""

    def __init__(self, initial, goal, tf: float, name: str = "replan"):
        init = np.asarray(initial, dtype=float)
        if init.ndim != 2 or init.shape not in ((5, 2), (5, 3)) or not np.all(np.isfinite(init)):
            raise TrajectoryError(f"initial reference must be a finite (5, 2) or (5, 3) array, got shape "
                                  f"{init.shape}")
        dims = init.shape[1]
        self.goal = _point(goal, "goal") if dims == 2 else tuple(map(float, point_array(goal, "goal", "x, y, z")))
        self.tf = _positive(tf, "transition time tf")
        self.start = tuple(float(c) for c in init[0])
        self.name = name
        # p(r) = sum c_j r^j, r = t/tf; conditions p^(k)(0) = tf^k z^(k)(0), p(1) = goal, p^(k)(1) = 0, k = 1..4
        n = 10
        a = np.zeros((n, n))
        for k in range(5):
            a[k, k] = math.factorial(k)
            for j in range(k, n):
                a[5 + k, j] = math.factorial(j) / math.factorial(j - k)
        self._coef = np.empty((n, dims))
        for i in range(dims):
            rhs = np.zeros(n)
            rhs[:5] = [init[k, i] * self.tf ** k for k in range(5)]
            rhs[5] = self.goal[i]
            self._coef[:, i] = np.linalg.solve(a, rhs)
        self._deriv = [self._coef]
        for _ in range(4):
            c = self._deriv[-1]
            self._deriv.append(c[1:] * np.arange(1, len(c))[:, None])

    def sample(self, t: float) -> np.ndarray:
        r = min(max(t / self.tf, 0.0), 1.0)
        out = np.empty((5, len(self.goal)))
        for k in range(5):
            out[k] = np.polynomial.polynomial.polyval(r, self._deriv[k]) / self.tf ** k
        if t >= self.tf:
            out[1:] = 0.0
            out[0] = self.goal
        return out

    def samples(self, t) -> np.ndarray:
        """``sample`` for an array of times: (N, 5, 2)."""
        t = np.asarray(t, dtype=float)
        r = np.clip(t / self.tf, 0.0, 1.0)
        out = np.empty((t.size, 5, len(self.goal)))
        for k in range(5):
            out[:, k] = np.polynomial.polynomial.polyval(r, self._deriv[k]).T / self.tf ** k
        end = t >= self.tf
        out[end, 1:] = 0.0
        out[end, 0] = self.goal
        return out


def line(p0, pf, tf: float, name: str = "line") -> PathTrajectory:
    return PathTrajectory(LinePath(p0, pf), tf, name)


def semicircle(p0, radius: float, tf: float, direction: int = 1, over_top: bool = True,
               name: str = "semicircle") -> PathTrajectory:
    return PathTrajectory(SemicirclePath(p0, radius, direction, over_top), tf, name)


#: The paper's trajectories (Sect. 6), load positions (x, z) in m, times in s.
PAPER_TRAJECTORIES = {
    "paper1": dict(kind="line", p0=(15.0, 4.0), pf=(11.0, 7.0), tf=10.0, trolley_error=0.0),
    "paper2": dict(kind="line", p0=(11.0, 4.5), pf=(15.0, 6.0), tf=15.0, trolley_error=0.5),
    "paper3": dict(kind="semicircle", p0=(9.65, 4.5), radius=0.95, tf=9.0, trolley_error=0.0),
}


def paper_trajectory(name: str, tf: float | None = None) -> PathTrajectory:
    """Trajectory 1, 2 or 3 of Sect. 6 by name ('paper1', 'paper2', 'paper3')."""
    try:
        d = PAPER_TRAJECTORIES[name]
    except KeyError:
        raise TrajectoryError(f"unknown paper trajectory {name!r}; choose from {sorted(PAPER_TRAJECTORIES)}")
    tf = d["tf"] if tf is None else tf
    if d["kind"] == "line":
        return line(d["p0"], d["pf"], tf, name)
    return semicircle(d["p0"], d["radius"], tf, name=name)
