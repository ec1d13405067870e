"""Planar overhead-crane model with first-order velocity actuators (Sect. 2 of the paper).

Generalized coordinates (Eq. 1) y = [s, l, phi], v = y', inputs u = [u_s, u_l] (Eq. 2). z points down.

Eq. 7, written as M(y) v' + k(y, v) = q(y) + B u (Eq. 5):

    [[tau_s, 0, 0], [0, tau_l, 0], [cos(phi), 0, l]] v' + [s', l', 2 phi' l'] = [0, 0, -g sin(phi)] + [I2; 0] u

Output (Eq. 8): z = h(y) = [x2, z2] = [s + l sin(phi), l cos(phi)].

Redundant coordinates (Eq. 12-14) y_r = [s, l, x2, z2]:
    x2'' = 2 (x2 - s) lambda,  z2'' = g + 2 z2 lambda,  z2^2 + (x2 - s)^2 - l^2 = 0,
with the rope force F_S = -2 m lambda l (> 0 for a hanging load, lambda < 0).

Scalar functions use ``math`` on purpose: these are evaluated once per control step on 3-vectors, where
numpy's per-call overhead would dominate. ``accelerations``, ``drive_accelerations``, ``swing_rhs`` and the
rope-force functions also take numpy rows (y = (s, l, phi) with each entry an array, one column per sample):
the UKF evaluates all its sigma points in one call.
"""
from __future__ import annotations

import math

import numpy as np

from .params import CraneParams

__all__ = [
    "drive_speed_lags", "mass_matrix", "forces", "accelerations", "drive_accelerations", "output", "load_state",
    "rope_force_from_lambda", "generalized_from_load", "rope_force", "rope_force_from_accelerations", "swing_rhs",
]


def _trig(phi):
    """(sin, cos) of ``math`` for a scalar angle, of numpy for an array of angles."""
    return (np.sin, np.cos) if isinstance(phi, np.ndarray) else (math.sin, math.cos)


def mass_matrix(y, p: CraneParams) -> np.ndarray:
    """M(y) of Eq. 7 (not symmetric because of the actuator models, but non-singular for l > 0)."""
    return np.array([[p.tau_s, 0.0, 0.0], [0.0, p.tau_l, 0.0], [math.cos(y[2]), 0.0, y[1]]])


def forces(y, v, p: CraneParams) -> np.ndarray:
    """q - k of Eq. 7: [-s', -l', -g sin(phi) - 2 phi' l']."""
    return np.array([-v[0], -v[1], -p.g * math.sin(y[2]) - 2.0 * v[2] * v[1]])


def accelerations(y, v, u, p: CraneParams):
    """v' = M^-1 (q - k + B u) of Eq. 7, solved in closed form. Returns a tuple (s'', l'', phi'')."""
    dds, ddl = drive_accelerations(v, u, p)
    return dds, ddl, swing_rhs(y, v, dds, p)


def drive_accelerations(v, u, p: CraneParams, accel_limits=None):
    """(s'', l'') = ((u_s - s') / tau_s, (u_l - l') / tau_l) of the drives (Eq. 3, 4), in m/s^2.

    ``accel_limits`` (|s''| max, |l''| max) in m/s^2 clips them as the drives' torque limits do (the simulated
    crane and the UKF's process model); None: pure Eq. 7.
    """
    dds = (u[0] - v[0]) / p.tau_s
    ddl = (u[1] - v[1]) / p.tau_l
    if accel_limits is not None:
        a_s, a_l = accel_limits
        if isinstance(dds, np.ndarray) or isinstance(ddl, np.ndarray):
            return np.minimum(np.maximum(dds, -a_s), a_s), np.minimum(np.maximum(ddl, -a_l), a_l)
        return min(max(dds, -a_s), a_s), min(max(ddl, -a_l), a_l)
    return dds, ddl


def drive_speed_lags(p: CraneParams, accel_limits) -> tuple:
    """(trolley, hoist) in m/s: how far a first-order drive's speed lags its command while it accelerates at its
    limit (tau a, Eq. 3, 4). A drive that gets its commands is within this of them (plus the speed noise); one
    whose driver's watchdog stopped it is not. The estimator and the controller's supervisor judge "do the drives
    follow?" from it, each with its own margin."""
    return p.tau_s * accel_limits[0], p.tau_l * accel_limits[1]


def swing_rhs(y, v, dds, p: CraneParams) -> float:
    """phi'' from the third row of Eq. 7 for a given trolley acceleration s''."""
    sin, cos = _trig(y[2])
    return (-p.g * sin(y[2]) - 2.0 * v[2] * v[1] - cos(y[2]) * dds) / y[1]


def output(y):
    """Load position z = h(y) = (x2, z2) of Eq. 8 (z down)."""
    return y[0] + y[1] * math.sin(y[2]), y[1] * math.cos(y[2])


def load_state(y, v):
    """Load position and velocity (x2, z2, x2', z2') from the generalized state (Eq. 8 and its derivative)."""
    sp, cp = math.sin(y[2]), math.cos(y[2])
    return (y[0] + y[1] * sp, y[1] * cp,
            v[0] + v[1] * sp + y[1] * cp * v[2], v[1] * cp - y[1] * sp * v[2])


def rope_force_from_lambda(lam: float, l: float, p: CraneParams) -> float:
    """Rope force F_S = -2 m lambda l in N (Eq. 13, 14)."""
    return -2.0 * p.load_mass * lam * l


def rope_force(y, v, u, p: CraneParams) -> float:
    """Rope force F_S in N from the generalized state and input (load acceleration along the rope).

    The load acceleration follows from Eq. 7 and Eq. 8; F_S = m sqrt(x2''^2 + (g - z2'')^2) with the sign of
    (g - z2'') - the rope can only pull, so a negative value flags an infeasible (slack-rope) state.
    """
    dds, ddl = drive_accelerations(v, u, p)
    return rope_force_from_accelerations(y, v, dds, ddl, p)


def rope_force_from_accelerations(y, v, dds, ddl, p: CraneParams) -> float:
    """Rope force F_S in N for given drive accelerations s'', l'' (m/s^2), e.g. clipped ones (see rope_force)."""
    sin, cos = _trig(y[2])
    sp, cp = sin(y[2]), cos(y[2])
    l, dl, dphi = y[1], v[1], v[2]
    ddphi = (-p.g * sp - 2.0 * dphi * dl - cp * dds) / l   # swing_rhs, sharing sin and cos
    ddx2 = dds + ddl * sp + 2.0 * dl * cp * dphi + l * (cp * ddphi - sp * dphi * dphi)
    ddz2 = ddl * cp - 2.0 * dl * sp * dphi - l * (sp * ddphi + cp * dphi * dphi)
    # Along the rope direction e = (sin phi, cos phi) pointing from trolley to load: m a.e = m g cos phi - F_S
    return p.load_mass * (p.g * cp - (ddx2 * sp + ddz2 * cp))


def generalized_from_load(x2, z2, dx2, dz2, s, ds):
    """Generalized state (y, v) from load position/velocity and trolley position/velocity (Eq. 8, 12).

    This is the post-processing that the RC formulations need to hand y_d, v_d to the feedback (Sect. 3.2).
    """
    dx = x2 - s
    l = math.hypot(dx, z2)
    phi = math.atan2(dx, z2)
    ddx = dx2 - ds
    dl = (dx * ddx + z2 * dz2) / l
    dphi = (ddx * z2 - dx * dz2) / (l * l)
    return (s, l, phi), (ds, dl, dphi)
