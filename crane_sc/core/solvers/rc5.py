"""RC5: servo-constraints appended to the redundant-coordinate model, index 5 (Eq. 13-15, 27), for comparison.

Unknowns x = [s', l', x2', z2', s, l, x2, z2, u_s, u_l, lambda]:

    F[0:4]  = (y_r - y_r,k)/dt - v_r                  (Eq. 17)
    F[4:8]  = Eq. 13 with backward differences          (Eq. 18)
    F[8]    = z2^2 + (x2 - s)^2 - l^2                  (Eq. 14)
    F[9:11] = (x2, z2) - z_d                            (Eq. 27)

The load acceleration is the second backward difference of z_d here, so rounding is amplified like GC5's.
"""
from __future__ import annotations

from ..model import generalized_from_load, rope_force_from_lambda
from .base import ServoConstraintSolver, StepResult

__all__ = ["RC5Solver"]


class RC5Solver(ServoConstraintSolver):
    """Index-5 servo-constraint formulation in redundant coordinates (Sect. 3.2)."""

    name = "rc5"
    n = 11

    def _pack(self, fs):
        ref = self._ref
        return [*fs.v[0:2], *ref[1], *fs.y[0:2], *ref[0], *fs.u,
                -fs.rope_force / (2.0 * self.p.load_mass * fs.y[1])]

    def _result(self, iterations, residual):
        x = self._x
        y, v = generalized_from_load(x[6], x[7], x[2], x[3], x[4], x[0])
        return StepResult(self.t, (x[8], x[9]), y, v, rope_force_from_lambda(x[10], x[5], self.p),
                          iterations, residual)

    def _init_jacobian(self, J):
        idt, p = 1.0 / self.dt, self.p
        for i in range(4):
            J[i, i], J[i, 4 + i] = -1.0, idt
        J[4, 0], J[4, 8] = p.tau_s * idt + 1.0, -1.0
        J[5, 1], J[5, 9] = p.tau_l * idt + 1.0, -1.0
        J[6, 2] = idt
        J[7, 3] = idt
        J[9, 6] = 1.0
        J[10, 7] = 1.0

    def _residual(self, x):
        p, dt, xk = self.p, self.dt, self._xk
        ds, dl, dx2, dz2, s, l, x2, z2, us, ul, lam = x
        zx, zz = self._ref[0]
        return [(s - xk[4]) / dt - ds, (l - xk[5]) / dt - dl, (x2 - xk[6]) / dt - dx2, (z2 - xk[7]) / dt - dz2,
                p.tau_s * (ds - xk[0]) / dt + ds - us, p.tau_l * (dl - xk[1]) / dt + dl - ul,
                (dx2 - xk[2]) / dt - 2.0 * (x2 - s) * lam, (dz2 - xk[3]) / dt - p.g - 2.0 * z2 * lam,
                z2 * z2 + (x2 - s) ** 2 - l * l, x2 - zx, z2 - zz]

    def _jacobian(self, x, J):
        s, l, x2, z2, lam = x[4], x[5], x[6], x[7], x[10]
        J[6, 4], J[6, 6], J[6, 10] = 2.0 * lam, -2.0 * lam, -2.0 * (x2 - s)
        J[7, 7], J[7, 10] = -2.0 * lam, -2.0 * z2
        J[8, 4], J[8, 5], J[8, 6], J[8, 7] = -2.0 * (x2 - s), -2.0 * l, 2.0 * (x2 - s), 2.0 * z2
