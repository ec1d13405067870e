"""Analytic flatness inverse of the bridge crane: the reference the spatial servo-constraint solvers are checked
against (the spatial form of crane_sc.core.flatness).

The load position r = (x2, y2, z2) is a flat output. Newton's law m r'' = m g e_z - F_S n puts the rope along
w = g e_z - r'', so with |w| > 0 and w_z > 0 (the load does not fall faster than gravity: a taut rope)

    n = w / |w|,   F_S = m |w|,   l = z2 |w| / w_z,   (s_x, s_y) = (x2, y2) - l (n_x, n_y),
    phi_x = atan2(w_x, w_z),   phi_y = atan2(w_y, sqrt(w_x^2 + w_z^2)),
    u = (tau_x s_x'' + s_x', tau_y s_y'' + s_y', tau_l l'' + l'),

so the input needs r up to its 4th derivative, like the planar inverse. The derivatives of the states are
carried as second-order Taylor jets (value, first, second time derivative) through the few operations above.
In the x-z plane (y2 constant) this is crane_sc.core.flatness.flat_state.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import BridgeParams

__all__ = ["BridgeFlatState", "bridge_flat_state", "bridge_flat_states"]


@dataclass(frozen=True)
class BridgeFlatState:
    """Everything the flat parameterisation gives at one instant (SI units, orders of crane_sc.core.bridge)."""

    u: tuple       #: (u_x, u_y, u_l) in m/s
    y: tuple       #: (s_x, s_y, l, phi_x, phi_y)
    v: tuple       #: y'
    dv: tuple      #: y''
    rope_force: float  #: F_S in N


# second-order jets (f, f', f''), of numbers or of arrays (one entry per sample) ------------------------------
def _mul(a, b):
    return a[0] * b[0], a[1] * b[0] + a[0] * b[1], a[2] * b[0] + 2.0 * a[1] * b[1] + a[0] * b[2]


def _div(a, b):
    q0 = a[0] / b[0]
    q1 = (a[1] - q0 * b[1]) / b[0]
    return q0, q1, (a[2] - 2.0 * q1 * b[1] - q0 * b[2]) / b[0]


def _add(a, b):
    return a[0] + b[0], a[1] + b[1], a[2] + b[2]


def _sub(a, b):
    return a[0] - b[0], a[1] - b[1], a[2] - b[2]


def _sqrt(a):
    r0 = np.sqrt(a[0])
    r1 = a[1] / (2.0 * r0)
    return r0, r1, (a[2] - 2.0 * r1 * r1) / (2.0 * r0)


def _atan2(a, b):
    d = a[0] * a[0] + b[0] * b[0]
    n = b[0] * a[1] - a[0] * b[1]
    dn, dd = b[0] * a[2] - a[0] * b[2], 2.0 * (a[0] * a[1] + b[0] * b[1])
    return np.arctan2(a[0], b[0]), n / d, (dn * d - n * dd) / (d * d)


def _jets(r, w, p: BridgeParams):
    """(the jets of (s_x, s_y, l, phi_x, phi_y), u, F_S) from the jets of the load position ``r`` and of
    w = g e_z - r'' (three each; of numbers or of arrays)."""
    hxz = _sqrt(_add(_mul(w[0], w[0]), _mul(w[2], w[2])))
    norm = _sqrt(_add(_mul(hxz, hxz), _mul(w[1], w[1])))
    length = _div(_mul(r[2], norm), w[2])
    s_x = _sub(r[0], _div(_mul(length, w[0]), norm))
    s_y = _sub(r[1], _div(_mul(length, w[1]), norm))
    phi_x, phi_y = _atan2(w[0], w[2]), _atan2(w[1], hxz)
    jets = (s_x, s_y, length, phi_x, phi_y)
    u = tuple(tau * j[2] + j[1] for tau, j in zip((p.tau_x, p.tau_y, p.tau_l), jets[:3]))
    return jets, u, p.load_mass * norm[0]


def bridge_flat_state(ref, p: BridgeParams) -> BridgeFlatState:
    """Inputs, states, their derivatives and the rope force from a (5, 3) reference sample (r and four
    derivatives)."""
    ref = np.asarray(ref, dtype=float)
    if ref.shape != (5, 3) or not np.all(np.isfinite(ref)):
        raise ValueError(f"reference must be a finite (5, 3) array, got shape {ref.shape}")
    r = [tuple(float(c) for c in ref[0:3, i]) for i in range(3)]          # jets of x2, y2, z2
    w = [tuple(-float(c) for c in ref[2:5, i]) for i in range(3)]         # jets of g e_z - r''
    w[2] = (p.g + w[2][0], w[2][1], w[2][2])
    if not w[2][0] > 0.0:
        raise ValueError(f"infeasible reference: vertical load acceleration {ref[2, 2]:.4g} m/s^2 >= g (slack rope)")
    jets, u, force = _jets(r, w, p)
    return BridgeFlatState(tuple(float(c) for c in u), tuple(float(j[0]) for j in jets),
                           tuple(float(j[1]) for j in jets), tuple(float(j[2]) for j in jets), float(force))


def bridge_flat_states(refs, p: BridgeParams) -> dict:
    """bridge_flat_state for (N, 5, 3) samples at once: arrays y, v, dv (N, 5), u (N, 3), rope_force (N,). Where
    the load would fall faster than gravity (a slack rope) everything is NaN but the rope force, which is then
    -m |r'' - g e_z| (what the feasibility check reports)."""
    refs = np.asarray(refs, dtype=float)
    if refs.ndim != 3 or refs.shape[1:] != (5, 3) or not np.all(np.isfinite(refs)):
        raise ValueError(f"references must be finite (N, 5, 3) samples, got shape {refs.shape}")
    slack = ~(p.g - refs[:, 2, 2] > 0.0)
    r = [tuple(refs[:, k, i] for k in range(3)) for i in range(3)]
    w = [tuple(-refs[:, k, i] for k in (2, 3, 4)) for i in range(3)]
    w[2] = (np.where(slack, np.nan, p.g + w[2][0]), w[2][1], w[2][2])
    with np.errstate(invalid="ignore"):
        jets, u, force = _jets(r, w, p)
    taut = p.load_mass * np.linalg.norm(refs[:, 2] - np.array([0.0, 0.0, p.g]), axis=1)
    return dict(y=np.column_stack([j[0] for j in jets]), v=np.column_stack([j[1] for j in jets]),
                dv=np.column_stack([j[2] for j in jets]), u=np.column_stack(u),
                rope_force=np.where(slack, -taut, force))
