"""RC5: servo-constraints appended to the redundant-coordinate model, index 5 (Eq. 13-15, 27), for comparison.

Unknowns x = [s', l', x2', z2', s, l, x2, z2, u_s, u_l, lambda]:

    F[0:4]  = (y_r - y_r,k)/dt - v_r                  (Eq. 17)
    F[4:8]  = Eq. 13 with backward differences          (Eq. 18; rows 4-5 are the drives)
    F[8]    = z2^2 + (x2 - s)^2 - l^2                  (Eq. 14)
    F[9:11] = (x2, z2) - z_d                            (Eq. 27)

The load acceleration is the second backward difference of z_d here, so rounding is amplified like GC5's.
"""
from __future__ import annotations

from ..model import generalized_from_load, rope_force_from_lambda
from .base import ServoConstraintSolver, StepResult, _lambda0

__all__ = ["RC5Solver"]


class RC5Solver(ServoConstraintSolver):
    """Index-5 servo-constraint formulation in redundant coordinates (Sect. 3.2)."""

    name = "rc5"
    n = 11

    def _pack(self, fs):
        ref = self._ref
        return [*fs.v[0:2], *ref[1], *fs.y[0:2], *ref[0], *fs.u, _lambda0(fs, self.p)]

    def _result(self, iterations, residual):
        x = self._x
        y, v = generalized_from_load(x[6], x[7], x[2], x[3], x[4], x[0])
        return StepResult(self.t, (x[8], x[9]), y, v, rope_force_from_lambda(x[10], x[5], self.p),
                          iterations, residual)

    def _init_jacobian(self, J):
        idt = 1.0 / self.dt
        self._init_kinematics(J, 4)   # Eq. 17
        self._init_drive(J, 4, 8)     # Eq. 18, drive rows
        J[6, 2] = idt                 # Eq. 18, load rows: (x2' - x2'_k)/dt, (z2' - z2'_k)/dt
        J[7, 3] = idt
        J[9, 6] = 1.0                 # Eq. 27
        J[10, 7] = 1.0

    def _residual(self, x):
        dt, xk = self.dt, self._xk
        dx2, dz2, s, l, x2, z2, lam = x[2], x[3], x[4], x[5], x[6], x[7], x[10]
        zx, zz = self._ref[0]
        return [*self._kinematic_rows(x, 4), *self._drive_rows(x, 8),
                (dx2 - xk[2]) / dt - 2.0 * (x2 - s) * lam, (dz2 - xk[3]) / dt - self.p.g - 2.0 * z2 * lam,
                z2 * z2 + (x2 - s) ** 2 - l * l, x2 - zx, z2 - zz]

    def _jacobian(self, x, J):
        s, l, x2, z2, lam = x[4], x[5], x[6], x[7], x[10]
        J[6, 4], J[6, 6], J[6, 10] = 2.0 * lam, -2.0 * lam, -2.0 * (x2 - s)
        J[7, 7], J[7, 10] = -2.0 * lam, -2.0 * z2
        J[8, 4], J[8, 5], J[8, 6], J[8, 7] = -2.0 * (x2 - s), -2.0 * l, 2.0 * (x2 - s), 2.0 * z2
