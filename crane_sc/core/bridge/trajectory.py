"""Load paths in space for the bridge crane: straight lines, circular arcs in any plane and rest-to-rest waypoint
polylines, each traversed with the planar crane's timing law (Eq. 52, crane_sc.core.timing): C4-smooth, at rest at
both ends, hoisting while travelling wherever the path changes z. Samples are (5, 3) arrays: r = (x2, y2, z2) and
its first four time derivatives (z down)."""
from __future__ import annotations

import math

import numpy as np

from ..timing import timing_law
from ..trajectory import TrajectoryError, _positive, point_array, segment_durations

__all__ = ["LinePath3", "ArcPath3", "PathTrajectory3", "Polyline3", "line3"]


def _point3(p, what: str) -> np.ndarray:
    return point_array(p, what, "x, y, z")


class LinePath3:
    """Straight path r(sigma) = p0 + sigma e from p0 to pf (arc length sigma in m)."""

    def __init__(self, p0, pf):
        self.p0, self.pf = _point3(p0, "p0"), _point3(pf, "pf")
        d = self.pf - self.p0
        self.length = float(np.linalg.norm(d))
        if self.length < 1e-9:
            raise TrajectoryError(f"start and goal coincide ({self.p0.tolist()}); nothing to move")
        self._e = d / self.length

    def derivatives(self, sigma: float) -> np.ndarray:
        """(5, 3): r and its first four derivatives with respect to arc length."""
        out = np.zeros((5, 3))
        out[0], out[1] = self.p0 + sigma * self._e, self._e
        return out


class ArcPath3:
    """Circular arc from ``p0`` about ``centre``, turning by ``angle`` rad (right-handed about ``axis``) in the plane
    through p0 and the centre normal to ``axis``: any plane, so also a vertical arc (hoisting) or a tilted one."""

    def __init__(self, p0, centre, axis, angle: float):
        self.p0, self.centre, k = _point3(p0, "p0"), _point3(centre, "centre"), _point3(axis, "axis")
        if not (math.isfinite(angle) and abs(angle) > 1e-9):
            raise TrajectoryError(f"arc angle must be a finite non-zero number of rad, got {angle!r}")
        kn = float(np.linalg.norm(k))
        rv = self.p0 - self.centre
        self.radius = float(np.linalg.norm(rv))
        if kn < 1e-12 or self.radius < 1e-9:
            raise TrajectoryError("an arc needs a non-zero axis and a start point away from the centre")
        k = k / kn
        if abs(float(rv @ k)) > 1e-9 * max(1.0, self.radius):
            raise TrajectoryError("the arc's start point must lie in the plane through the centre normal to the axis")
        self._e1, self._e2 = rv / self.radius, np.cross(k, rv / self.radius)
        self._sign = 1.0 if angle > 0.0 else -1.0
        self.length = self.radius * abs(angle)
        self.pf = self.derivatives(self.length)[0]

    def derivatives(self, sigma: float) -> np.ndarray:
        a = self._sign * sigma / self.radius
        ca, sa = math.cos(a), math.sin(a)
        # d^k/da^k of (cos, sin): (-sin, cos), (-cos, -sin), (sin, -cos), (cos, sin); da/dsigma = sign / R
        trig = ((ca, sa), (-sa, ca), (-ca, -sa), (sa, -ca), (ca, sa))
        out = np.empty((5, 3))
        for k, (c, s) in enumerate(trig):
            scale = self.radius * (self._sign / self.radius) ** k
            out[k] = scale * (c * self._e1 + s * self._e2)
        out[0] += self.centre
        return out


class PathTrajectory3:
    """A spatial path traversed with the timing law of Eq. 52 in transition time tf (s)."""

    def __init__(self, path, tf: float, name: str = ""):
        self.path, self.tf = path, _positive(tf, "transition time tf")
        self.name = name or type(path).__name__
        self.start, self.goal = path.derivatives(0.0)[0], path.derivatives(path.length)[0]

    def sample(self, t: float) -> np.ndarray:
        """(5, 3): r_d and its first four time derivatives at time t (Faa di Bruno up to order 4)."""
        s0, s1, s2, s3, s4 = timing_law(t, self.tf, self.path.length)
        p = self.path.derivatives(s0)
        out = np.empty((5, 3))
        out[0] = p[0]
        out[1] = p[1] * s1
        out[2] = p[2] * s1 * s1 + p[1] * s2
        out[3] = p[3] * s1 ** 3 + 3.0 * p[2] * s1 * s2 + p[1] * s3
        out[4] = p[4] * s1 ** 4 + 6.0 * p[3] * s1 * s1 * s2 + p[2] * (3.0 * s2 * s2 + 4.0 * s1 * s3) + p[1] * s4
        return out


class Polyline3:
    """Straight segments through waypoints, each rest to rest with the timing law (the load stops at each waypoint,
    so the whole trajectory is C4-smooth); ``durations`` per segment in s, or proportional to length at ``speed``."""

    def __init__(self, waypoints, durations=None, speed: float = 0.3, name: str = "polyline3"):
        pts = [_point3(p, f"waypoint {i}") for i, p in enumerate(waypoints)]
        if len(pts) < 2:
            raise TrajectoryError("a polyline needs at least two waypoints")
        segs = [LinePath3(a, b) for a, b in zip(pts[:-1], pts[1:])]
        self.segments, self._starts, t0 = [], [], 0.0
        for seg, dur in zip(segs, segment_durations(segs, durations, speed)):
            self.segments.append(PathTrajectory3(seg, dur))
            self._starts.append(t0)
            t0 += dur
        self.tf, self.name, self.start, self.goal = t0, name, pts[0], pts[-1]

    def sample(self, t: float) -> np.ndarray:
        i = max(int(np.searchsorted(self._starts, t, side="right")) - 1, 0)
        return self.segments[i].sample(t - self._starts[i])


def line3(p0, pf, tf: float, name: str = "line3") -> PathTrajectory3:
    """The load from p0 to pf (x, y, z in m) on a straight line in tf seconds, at rest at both ends."""
    return PathTrajectory3(LinePath3(p0, pf), tf, name)
