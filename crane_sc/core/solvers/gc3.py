"""GC3: servo-constraints in generalized coordinates, projected to index 3 (Eq. 21-26).

Unknowns x = [s', l', phi', s, l, phi, u_s, u_l] (Eq. 34). With D = [-l, l sin(phi), cos(phi)] (C D = 0,
Eq. 22) and r = M (v - v_k)/dt - (q - k) - B u (Eq. 7 discretised with Eq. 32):

    F[0:3] = (y - y_k)/dt - v                          (Eq. 23)
    F[3]   = D^T r                                     (Eq. 24)
    F[4:6] = C M^-1 (q - k + B u) + C' v - z_d''       (Eq. 25)
    F[6:8] = h(y) - z_d                                (Eq. 26)

Eq. 25 is the load acceleration. Written out it is (A - g cos(phi)) (sin(phi), cos(phi)) + (0, g) with the
radial acceleration A = sin(phi) s'' + l'' - l phi'^2: u enters only through the scalar A, which is why
C M^-1 B has rank 1 and the projection with D is needed to determine u.
"""
from __future__ import annotations

import math

from ..model import rope_force
from .base import ServoConstraintSolver, StepResult

__all__ = ["GC3Solver", "gc_pack", "gc_result", "gc_dynamics_rows"]


def gc_pack(fs) -> list:
    return [*fs.v, *fs.y, *fs.u]


def gc_result(solver, iterations, residual) -> StepResult:
    x = solver._x
    y, v, u = (x[3], x[4], x[5]), (x[0], x[1], x[2]), (x[6], x[7])
    return StepResult(solver.t, u, y, v, rope_force(y, v, u, solver.p), iterations, residual)


def gc_dynamics_rows(x, xk, dt, p):
    """r = M (v - v_k)/dt - (q - k) - B u of Eq. 7 (three rows) and the backward differences used."""
    ds, dl, dphi, s, l, phi, us, ul = x
    a0, a1, a2 = (ds - xk[0]) / dt, (dl - xk[1]) / dt, (dphi - xk[2]) / dt
    sp, cp = math.sin(phi), math.cos(phi)
    r0 = p.tau_s * a0 + ds - us
    r1 = p.tau_l * a1 + dl - ul
    r2 = cp * a0 + l * a2 + p.g * sp + 2.0 * dphi * dl
    return (r0, r1, r2), (a0, a1, a2), sp, cp


class GC3Solver(ServoConstraintSolver):
    """Index-3 projected servo-constraint formulation in generalized coordinates (Sect. 3.1)."""

    name = "gc3"
    n = 8

    def _pack(self, fs):
        return gc_pack(fs)

    def _result(self, iterations, residual):
        return gc_result(self, iterations, residual)

    def _init_jacobian(self, J):
        idt = 1.0 / self.dt
        for i in range(3):
            J[i, i] = -1.0
            J[i, 3 + i] = idt
        J[6, 3] = 1.0

    def _residual(self, x):
        p, dt, xk = self.p, self.dt, self._xk
        (r0, r1, r2), _, sp, cp = gc_dynamics_rows(x, xk, dt, p)
        ds, dl, dphi, s, l, phi, us, ul = x
        zd, zdd = self._ref[0], self._ref[2]
        ga = sp * (us - ds) / p.tau_s + (ul - dl) / p.tau_l - l * dphi * dphi - p.g * cp
        return [(s - xk[3]) / dt - ds, (l - xk[4]) / dt - dl, (phi - xk[5]) / dt - dphi,
                -l * r0 + l * sp * r1 + cp * r2,
                sp * ga - zdd[0], cp * ga + p.g - zdd[1],
                s + l * sp - zd[0], l * cp - zd[1]]

    def _jacobian(self, x, J):
        p, dt, xk = self.p, self.dt, self._xk
        (r0, r1, r2), (a0, a1, a2), sp, cp = gc_dynamics_rows(x, xk, dt, p)
        ds, dl, dphi, s, l, phi, us, ul = x
        idt = 1.0 / dt
        # Eq. 24: F3 = -l r0 + l sin(phi) r1 + cos(phi) r2
        J[3, 0] = -l * (p.tau_s * idt + 1.0) + cp * cp * idt
        J[3, 1] = l * sp * (p.tau_l * idt + 1.0) + 2.0 * cp * dphi
        J[3, 2] = cp * (l * idt + 2.0 * dl)
        J[3, 4] = -r0 + sp * r1 + cp * a2
        J[3, 5] = l * cp * r1 - sp * r2 + cp * (-sp * a0 + p.g * cp)
        J[3, 6] = l
        J[3, 7] = -l * sp
        # Eq. 25: F4 = sin(phi) G - x2d'', F5 = cos(phi) G + g - z2d'', G = A - g cos(phi)
        dds = (us - ds) / p.tau_s
        ga = sp * dds + (ul - dl) / p.tau_l - l * dphi * dphi - p.g * cp
        dga = (-sp / p.tau_s, -1.0 / p.tau_l, -2.0 * l * dphi, 0.0, -dphi * dphi, cp * dds + p.g * sp,
               sp / p.tau_s, 1.0 / p.tau_l)
        for j in range(8):
            J[4, j] = sp * dga[j]
            J[5, j] = cp * dga[j]
        J[4, 5] += cp * ga
        J[5, 5] -= sp * ga
        # Eq. 26
        J[6, 4], J[6, 5] = sp, l * cp
        J[7, 4], J[7, 5] = cp, -l * sp
