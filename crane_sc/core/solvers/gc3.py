"""GC3: servo-constraints in generalized coordinates, projected to index 3 (Eq. 21-26).

Unknowns x = [s', l', phi', s, l, phi, u_s, u_l] (Eq. 34). With D = [-l, l sin(phi), cos(phi)] (C D = 0,
Eq. 22) and r = M (v - v_k)/dt - (q - k) - B u (Eq. 7 discretised with Eq. 32):

    F[0:3] = (y - y_k)/dt - v                          (Eq. 23, base._GCSolver)
    F[3]   = D^T r                                     (Eq. 24)
    F[4:6] = C M^-1 (q - k + B u) + C' v - z_d''       (Eq. 25)
    F[6:8] = h(y) - z_d                                (Eq. 26, base._GCSolver)

Eq. 25 is the load acceleration. Written out it is (A - g cos(phi)) (sin(phi), cos(phi)) + (0, g) with the
radial acceleration A = sin(phi) s'' + l'' - l phi'^2: u enters only through the scalar A, which is why
C M^-1 B has rank 1 and the projection with D is needed to determine u.
"""
from __future__ import annotations

from .base import _GCSolver

__all__ = ["GC3Solver"]


class GC3Solver(_GCSolver):
    """Index-3 projected servo-constraint formulation in generalized coordinates (Sect. 3.1)."""

    name = "gc3"

    def _rows(self, x, dyn):
        p = self.p
        (r0, r1, r2), _, sp, cp = dyn
        ds, dl, dphi, l, us, ul = x[0], x[1], x[2], x[4], x[6], x[7]
        zdd = self._ref[2]
        ga = sp * (us - ds) / p.tau_s + (ul - dl) / p.tau_l - l * dphi * dphi - p.g * cp
        return -l * r0 + l * sp * r1 + cp * r2, sp * ga - zdd[0], cp * ga + p.g - zdd[1]

    def _rows_jacobian(self, x, dyn, J):
        p, idt = self.p, 1.0 / self.dt
        (r0, r1, r2), (a0, a2), sp, cp = dyn
        ds, dl, dphi, l, us, ul = x[0], x[1], x[2], x[4], x[6], x[7]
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
