"""Spatial overhead-crane model: bridge, trolley and hoist drives, a point-mass load swinging in two directions.

Generalized coordinates y = [s_x, s_y, l, phi_x, phi_y], v = y', inputs u = [u_x, u_y, u_l] (package docstring for
the axes and angles). The rope's unit vector and its partial derivatives are

    n   = (sin phi_x cos phi_y, sin phi_y, cos phi_x cos phi_y),
    n_x = dn/dphi_x = (cos phi_x cos phi_y, 0, -sin phi_x cos phi_y),
    n_y = dn/dphi_y = (-sin phi_x sin phi_y, cos phi_y, -cos phi_x sin phi_y),

and the load is at r = (s_x, s_y, 0) + l n (the output h(y), as Eq. 8 of the planar crane). The drives are those
of Eq. 3, 4 per axis: tau_x s_x'' + s_x' = u_x, tau_y s_y'' + s_y' = u_y, tau_l l'' + l' = u_l. The rope force
is along the rope, so Newton's law m r'' = m g e_z - F_S n projected onto the two directions the rope can swing
in, (r'' - g e_z) . n_x = 0 and (r'' - g e_z) . n_y = 0, gives (the first divided by cos phi_y)

    cos phi_x s_x'' + l cos phi_y phi_x'' + 2 l' cos phi_y phi_x' - 2 l sin phi_y phi_x' phi_y' + g sin phi_x = 0,
    -sin phi_x sin phi_y s_x'' + cos phi_y s_y'' + l phi_y'' + 2 l' phi_y' + l cos phi_y sin phi_y phi_x'^2
        + g cos phi_x sin phi_y = 0,

the two swing rows of M(y) v' + k(y, v) = q(y) + B u (Eq. 5 in space). With phi_y = 0 the first is the third row
of Eq. 7; the rope force is F_S = m (g e_z - r'') . n = m (g cos phi_x cos phi_y - sin phi_x cos phi_y s_x''
- sin phi_y s_y'' - l'' + l (cos^2 phi_y phi_x'^2 + phi_y'^2)).

In redundant coordinates (Eq. 12-14 in space): x2'' = 2 (x2 - s_x) lambda, y2'' = 2 (y2 - s_y) lambda,
z2'' = g + 2 z2 lambda, (x2 - s_x)^2 + (y2 - s_y)^2 + z2^2 - l^2 = 0, F_S = -2 m lambda l.

The functions take plain numbers or numpy arrays (also complex: the solvers' Jacobian is a complex-step one).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..params import G_STANDARD, CraneParams, ParameterError

__all__ = ["BRIDGE_STATE_NAMES", "BRIDGE_INPUT_NAMES", "BRIDGE_JOINT_NAMES", "BridgeParams", "rope_frame",
           "load_position", "accelerations", "load_acceleration", "rope_force", "generalized_from_load",
           "projected_angles", "SWING_SENSOR_KINDS", "swing_reading"]

#: what a rope-angle sensor of the bridge crane reads: ``cardan`` a two-axis gimbal (phi_x, phi_y), ``projected`` one
#: encoder per direction (the rope's angle in the x-z and in the y-z plane: atan2(n_x, n_z), atan2(n_y, n_z))
SWING_SENSOR_KINDS = ("cardan", "projected")

#: Order of the generalized coordinates y (and of v = y').
BRIDGE_STATE_NAMES = ("s_x", "s_y", "l", "phi_x", "phi_y")
#: Order of the inputs u: the drives' reference velocities in m/s.
BRIDGE_INPUT_NAMES = ("u_x", "u_y", "u_l")
#: ros2_control joint names of the drives, in the order of u.
BRIDGE_JOINT_NAMES = ("bridge", "trolley", "hoist")


@dataclass(frozen=True)
class BridgeParams:
    """Physical parameters of the bridge crane, SI units."""

    tau_x: float = 0.03      #: bridge drive time constant in s (along the runway, x)
    tau_y: float = 0.03      #: trolley drive time constant in s (along the girder, y)
    tau_l: float = 0.02      #: hoist drive time constant in s
    g: float = G_STANDARD    #: gravitational acceleration in m/s^2
    load_mass: float = 12.9  #: load mass m in kg (only in the rope force)

    def __post_init__(self) -> None:
        for name in ("tau_x", "tau_y", "tau_l", "g", "load_mass"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0.0:
                raise ParameterError(f"BridgeParams.{name} must be a finite number > 0, got {v!r}")

    @classmethod
    def from_planar(cls, p: CraneParams, tau_y: float | None = None) -> "BridgeParams":
        """The bridge crane whose x axis is the planar crane ``p`` (tau_x = tau_s); tau_y defaults to tau_s."""
        return cls(p.tau_s, p.tau_s if tau_y is None else tau_y, p.tau_l, p.g, p.load_mass)

    def planar(self, axis: str = "x") -> CraneParams:
        """The planar crane of one horizontal axis (``x``: the bridge, ``y``: the trolley)."""
        if axis not in ("x", "y"):
            raise ParameterError(f"axis must be 'x' or 'y', got {axis!r}")
        return CraneParams(self.tau_x if axis == "x" else self.tau_y, self.tau_l, self.g, self.load_mass)

    def with_(self, **changes) -> "BridgeParams":
        return replace(self, **changes)


def rope_frame(phi_x, phi_y):
    """(n, n_x, n_y, (sin phi_x, cos phi_x, sin phi_y, cos phi_y)): the rope's unit vector, its derivatives with
    respect to the two angles (module docstring) as 3-tuples, and the trigonometric values."""
    sx, cx, sy, cy = np.sin(phi_x), np.cos(phi_x), np.sin(phi_y), np.cos(phi_y)
    return ((sx * cy, sy, cx * cy), (cx * cy, 0.0 * sx, -sx * cy), (-sx * sy, cy, -cx * sy), (sx, cx, sy, cy))


def load_position(y):
    """r = h(y) = (s_x, s_y, 0) + l n: the load's position (x2, y2, z2) in m."""
    n = rope_frame(y[3], y[4])[0]
    return y[0] + y[2] * n[0], y[1] + y[2] * n[1], y[2] * n[2]


def _clip(a, lim: float):
    """a within [-lim, lim]: numpy on the estimator's rows of sigma points, plain Python on numbers (the plant's
    RK4 calls it 120 times a period)."""
    return np.clip(a, -lim, lim) if isinstance(a, np.ndarray) else min(max(a, -lim), lim)


def accelerations(y, v, u, p: BridgeParams, accel_limits=None, force=None):
    """v' = M^-1 (q - k + B u) in closed form: (s_x'', s_y'', l'', phi_x'', phi_y'').

    ``accel_limits`` (|s_x''|, |s_y''|, |l''| max) in m/s^2 clip the drives' accelerations as their torque limits do
    (the simulated crane); ``force`` (f_x, f_y) in m/s^2 is a horizontal force on the load per unit mass (wind,
    a push), which enters the swing rows as f . n_x / cos phi_y and f . n_y (None: none; pure model)."""
    l, (dsx, dsy, dl, dpx, dpy) = y[2], v
    sx, cx, sy, cy = rope_frame(y[3], y[4])[3]
    ax, ay, al = (u[0] - dsx) / p.tau_x, (u[1] - dsy) / p.tau_y, (u[2] - dl) / p.tau_l
    if accel_limits is not None:
        ax, ay, al = (_clip(a, lim) for a, lim in zip((ax, ay, al), accel_limits))
    fx = fy = 0.0
    if force is not None:
        fx, fy = force
    ddpx = -(cx * (ax - fx) + 2.0 * dl * cy * dpx - 2.0 * l * sy * dpx * dpy + p.g * sx) / (l * cy)
    ddpy = -(-sx * sy * (ax - fx) + cy * (ay - fy) + 2.0 * dl * dpy + l * cy * sy * dpx * dpx + p.g * cx * sy) / l
    return ax, ay, al, ddpx, ddpy


def load_acceleration(y, v, a):
    """r'' = (s_x'', s_y'', 0) + l'' n + 2 l' n' + l n'' for the accelerations ``a`` = v' (a 3-tuple)."""
    l, dl, dpx, dpy = y[2], v[2], v[3], v[4]
    sx, cx, sy, cy = rope_frame(y[3], y[4])[3]
    ax, ay, al, ddpx, ddpy = a
    # n' and n'' written out from n = (sx cy, sy, cx cy)
    dn = (cx * cy * dpx - sx * sy * dpy, cy * dpy, -sx * cy * dpx - cx * sy * dpy)
    ddn = (-sx * cy * (dpx * dpx + dpy * dpy) - 2.0 * cx * sy * dpx * dpy + cx * cy * ddpx - sx * sy * ddpy,
           -sy * dpy * dpy + cy * ddpy,
           -cx * cy * (dpx * dpx + dpy * dpy) + 2.0 * sx * sy * dpx * dpy - sx * cy * ddpx - cx * sy * ddpy)
    n = (sx * cy, sy, cx * cy)
    return (ax + al * n[0] + 2.0 * dl * dn[0] + l * ddn[0], ay + al * n[1] + 2.0 * dl * dn[1] + l * ddn[1],
            al * n[2] + 2.0 * dl * dn[2] + l * ddn[2])


def rope_force(y, v, u, p: BridgeParams, accel_limits=None, force=None):
    """F_S = m (g e_z + f - r'') . n in N (> 0: a taut rope); ``accel_limits``, ``force`` as in accelerations
    (also on rows of states: the estimator's sigma points)."""
    a = accelerations(y, v, u, p, accel_limits, force)
    l, dpx, dpy = y[2], v[3], v[4]
    sx, cx, sy, cy = rope_frame(y[3], y[4])[3]
    fx, fy = (0.0, 0.0) if force is None else force
    return p.load_mass * (p.g * cx * cy + sx * cy * (fx - a[0]) + sy * (fy - a[1]) - a[2]
                          + l * (cy * cy * dpx * dpx + dpy * dpy))


def generalized_from_load(r, dr, s, ds):
    """(y, v) in generalized coordinates from the load's position and velocity ``r``, ``dr`` and the trolley's
    ``s`` = (s_x, s_y), ``ds``: the rope length from the rope vector, the angles from its direction (RC3's
    desired state for the feedback)."""
    w = (r[0] - s[0], r[1] - s[1], r[2])
    dw = (dr[0] - ds[0], dr[1] - ds[1], dr[2])
    l = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    dl = (w[0] * dw[0] + w[1] * dw[1] + w[2] * dw[2]) / l
    hxz = w[0] * w[0] + w[2] * w[2]
    phi_x, phi_y = math.atan2(w[0], w[2]), math.asin(max(-1.0, min(1.0, w[1] / l)))
    dpx = (w[2] * dw[0] - w[0] * dw[2]) / hxz
    dpy = (dw[1] * l - w[1] * dl) / (l * math.sqrt(hxz))   # d/dt asin(w_y / l), cos phi_y = sqrt(hxz) / l
    return (s[0], s[1], l, phi_x, phi_y), (ds[0], ds[1], dl, dpx, dpy)


def projected_angles(y, v) -> tuple:
    """((theta_x, theta_y), (theta_x', theta_y')): the rope's angles in the x-z and the y-z plane, what one
    rope-angle encoder per axis reads (theta_x = phi_x; theta_y = atan2(n_y, n_z) differs from phi_y off the
    axes)."""
    (n, nx, ny, _) = rope_frame(y[3], y[4])
    dn = [nx[i] * v[3] + ny[i] * v[4] for i in range(3)]
    out, rates = [], []
    for a in (0, 1):
        d = n[a] ** 2 + n[2] ** 2
        out.append(math.atan2(n[a], n[2]))
        rates.append((n[2] * dn[a] - n[a] * dn[2]) / d)
    return tuple(out), tuple(rates)


def swing_reading(phi_x, phi_y, kind: str = "cardan"):
    """The rope-angle sensor's two readings for the swing (phi_x, phi_y) (numbers or rows): the Cardan angles
    themselves, or the rope's angle in each vertical plane (SWING_SENSOR_KINDS)."""
    if kind == "cardan":
        return phi_x, phi_y
    if kind != "projected":
        raise ValueError(f"swing sensor kind must be one of {SWING_SENSOR_KINDS}, got {kind!r}")
    return phi_x, np.arctan2(np.sin(phi_y), np.cos(phi_x) * np.cos(phi_y))
