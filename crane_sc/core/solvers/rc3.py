"""RC3: servo-constraints substituted into the redundant-coordinate model, index 3 (Eq. 28-30).

Unknowns x = [s', l', s, l, u_s, u_l, lambda] (Eq. 34 with the reduced v_r,a = (s', l')):

    F[0:2] = (y_a - y_a,k)/dt - v_a                           (Eq. 28)
    F[2]   = tau_s (s' - s'_k)/dt + s' - u_s                  (Eq. 29, rows 1-2)
    F[3]   = tau_l (l' - l'_k)/dt + l' - u_l
    F[4]   = x2d'' - 2 (x2d - s) lambda                       (Eq. 29, rows 3-4, now algebraic)
    F[5]   = z2d'' - g - 2 z2d lambda
    F[6]   = z2d^2 + (x2d - s)^2 - l^2                        (Eq. 30)

The rope force is F_S = -2 m lambda l. The desired swing angle and its rate (for feedback) are recovered from
z_d and (s, s') afterwards (Sect. 3.2).
"""
from __future__ import annotations

from ..model import generalized_from_load, rope_force_from_lambda
from .base import ServoConstraintSolver, StepResult, _lambda0

__all__ = ["RC3Solver"]


class RC3Solver(ServoConstraintSolver):
    """Index-3 servo-constraint formulation in redundant coordinates (Sect. 3.2)."""

    name = "rc3"
    n = 7

    def _pack(self, fs):
        return [*fs.v[0:2], *fs.y[0:2], *fs.u, _lambda0(fs, self.p)]

    def _result(self, iterations, residual):
        x = self._x
        (zx, zz), (dzx, dzz) = self._ref[0], self._ref[1]
        y, v = generalized_from_load(zx, zz, dzx, dzz, x[2], x[0])
        return StepResult(self.t, (x[4], x[5]), y, v, rope_force_from_lambda(x[6], x[3], self.p),
                          iterations, residual)

    def _init_jacobian(self, J):
        self._init_kinematics(J, 2)   # Eq. 28
        self._init_drive(J, 2, 4)     # Eq. 29, rows 1-2

    def _residual(self, x):
        s, l, lam = x[2], x[3], x[6]
        (zx, zz), (ax, az) = self._ref[0], self._ref[2]
        return [*self._kinematic_rows(x, 2), *self._drive_rows(x, 4),
                ax - 2.0 * (zx - s) * lam, az - self.p.g - 2.0 * zz * lam, zz * zz + (zx - s) ** 2 - l * l]

    def _jacobian(self, x, J):
        s, l, lam = x[2], x[3], x[6]
        zx, zz = self._ref[0]
        J[4, 2], J[4, 6] = 2.0 * lam, -2.0 * (zx - s)
        J[5, 6] = -2.0 * zz
        J[6, 2], J[6, 3] = -2.0 * (zx - s), -2.0 * l
