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

    def _pack(self, fs, x):
        ref = self._ref
        x[0:2] = fs.v[0:2]
        x[2:4] = ref[1]
        x[4:6] = fs.y[0:2]
        x[6:8] = ref[0]
        x[8:10] = fs.u
        x[10] = -fs.rope_force / (2.0 * self.p.load_mass * fs.y[1])

    def _result(self, iterations, residual):
        x = [float(c) for c in self._x]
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

    def _residual(self, x, F):
        p, dt, xk = self.p, self.dt, self._xk
        ds, dl, dx2, dz2, s, l, x2, z2, us, ul, lam = x
        for i in range(4):
            F[i] = (x[4 + i] - xk[4 + i]) / dt - x[i]
        F[4] = p.tau_s * (ds - xk[0]) / dt + ds - us
        F[5] = p.tau_l * (dl - xk[1]) / dt + dl - ul
        F[6] = (dx2 - xk[2]) / dt - 2.0 * (x2 - s) * lam
        F[7] = (dz2 - xk[3]) / dt - p.g - 2.0 * z2 * lam
        F[8] = z2 * z2 + (x2 - s) ** 2 - l * l
        zx, zz = self._ref[0]
        F[9] = x2 - zx
        F[10] = z2 - zz

    def _jacobian(self, x, J):
        s, l, x2, z2, lam = x[4], x[5], x[6], x[7], x[10]
        J[6, 4], J[6, 6], J[6, 10] = 2.0 * lam, -2.0 * lam, -2.0 * (x2 - s)
        J[7, 7], J[7, 10] = -2.0 * lam, -2.0 * z2
        J[8, 4], J[8, 5], J[8, 6], J[8, 7] = -2.0 * (x2 - s), -2.0 * l, 2.0 * (x2 - s), 2.0 * z2
