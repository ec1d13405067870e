"""Analytic flatness-based feedforward u_flat (the reference of Fig. 2 of the paper; [10] there).

The load position z = (x2, z2) is a flat output. With a = x2'', b = g - z2'' and q = a / b:

    phi = atan2(-a, b),  s = x2 + z2 q,  l = z2 sqrt(1 + q^2),  F_S / m = sqrt(a^2 + b^2) (sign of b),
    u_s = tau_s s'' + s',  u_l = tau_l l'' + l'    (Eq. 3, 4),

so u_flat needs the load trajectory up to its 4th derivative (which the timing law Eq. 52 provides).

Conventions and what this reference is used for: docs/numerics.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import CraneParams

__all__ = ["FlatState", "flat_state", "flat_input", "flat_states"]


@dataclass(frozen=True)
class FlatState:
    """Everything the flat parameterisation gives at one instant (SI units)."""

    u: tuple       #: (u_s, u_l) in m/s
    y: tuple       #: (s, l, phi) in m, m, rad
    v: tuple       #: (s', l', phi')
    dv: tuple      #: (s'', l'', phi'')
    rope_force: float  #: F_S in N (negative: slack rope, infeasible)


def flat_state(ref, p: CraneParams) -> FlatState:
    """Inputs, states, accelerations and rope force from a (5, 2) reference sample (z .. z'''')."""
    (x2, z2), (dx2, dz2), (ax, az), (jx, jz), (sx, sz) = np.asarray(ref, dtype=float).tolist()
    a, b = ax, p.g - az
    da, db, dda, ddb = jx, -jz, sx, -sz
    if not b > 0.0:
        # z2'' >= g: the load would have to fall faster than gravity; the rope goes slack.
        raise ValueError(f"infeasible reference: vertical load acceleration {az:.4g} m/s^2 >= g (slack rope)")
    q = a / b
    dq = (da * b - a * db) / (b * b)
    ddq = (dda * b - a * ddb) / (b * b) - 2.0 * db * dq / b
    s = x2 + z2 * q
    ds = dx2 + dz2 * q + z2 * dq
    dds = ax + az * q + 2.0 * dz2 * dq + z2 * ddq
    w2 = 1.0 + q * q
    w = math.sqrt(w2)
    dw = q * dq / w
    ddw = (dq * dq + q * ddq) / w - (q * dq) ** 2 / (w2 * w)
    l = z2 * w
    dl = dz2 * w + z2 * dw
    ddl = az * w + 2.0 * dz2 * dw + z2 * ddw
    phi = math.atan2(-a, b)
    dphi = -dq / w2
    ddphi = -ddq / w2 + 2.0 * q * dq * dq / (w2 * w2)
    u = (p.tau_s * dds + ds, p.tau_l * ddl + dl)
    return FlatState(u, (s, l, phi), (ds, dl, dphi), (dds, ddl, ddphi), p.load_mass * math.hypot(a, b))


def flat_input(ref, p: CraneParams) -> tuple:
    """u_flat = (u_s, u_l) in m/s for a (5, 2) reference sample."""
    return flat_state(ref, p).u


def flat_states(refs, p: CraneParams) -> dict:
    """flat_state for (N, 5, 2) reference samples at once: arrays s, l, phi, ds, dl, dphi, dds, ddl, ddphi, u_s,
    u_l, rope_force (N each); a sample whose vertical acceleration reaches g (slack rope) gets NaN everywhere but
    in rope_force, which is -m |(x2'', g - z2'')| there (what the feasibility check reports as F_S > 0 violated)."""
    refs = np.asarray(refs, dtype=float)
    x2, z2 = refs[:, 0, 0], refs[:, 0, 1]
    dx2, dz2 = refs[:, 1, 0], refs[:, 1, 1]
    ax, az = refs[:, 2, 0], refs[:, 2, 1]
    jx, jz, sx, sz = refs[:, 3, 0], refs[:, 3, 1], refs[:, 4, 0], refs[:, 4, 1]
    slack = ~(p.g - az > 0.0)
    a, b = ax, np.where(slack, np.nan, p.g - az)
    da, db, dda, ddb = jx, -jz, sx, -sz
    q = a / b
    dq = (da * b - a * db) / (b * b)
    ddq = (dda * b - a * ddb) / (b * b) - 2.0 * db * dq / b
    s = x2 + z2 * q
    ds = dx2 + dz2 * q + z2 * dq
    dds = ax + az * q + 2.0 * dz2 * dq + z2 * ddq
    w2 = 1.0 + q * q
    w = np.sqrt(w2)
    dw = q * dq / w
    ddw = (dq * dq + q * ddq) / w - (q * dq) ** 2 / (w2 * w)
    l = z2 * w
    dl = dz2 * w + z2 * dw
    ddl = az * w + 2.0 * dz2 * dw + z2 * ddw
    phi = np.arctan2(-a, b)
    dphi = -dq / w2
    ddphi = -ddq / w2 + 2.0 * q * dq * dq / (w2 * w2)
    force = np.where(slack, -p.load_mass * np.hypot(ax, p.g - az), p.load_mass * np.hypot(a, b))
    return dict(s=s, l=l, phi=phi, ds=ds, dl=dl, dphi=dphi, dds=dds, ddl=ddl, ddphi=ddphi,
                u_s=p.tau_s * dds + ds, u_l=p.tau_l * ddl + dl, rope_force=force)
