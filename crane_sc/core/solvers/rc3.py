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
from .base import ServoConstraintSolver, StepResult

__all__ = ["RC3Solver"]


class RC3Solver(ServoConstraintSolver):
    """Index-3 servo-constraint formulation in redundant coordinates (Sect. 3.2)."""

    name = "rc3"
    n = 7

    def _pack(self, fs):
        return [*fs.v[0:2], *fs.y[0:2], *fs.u, -fs.rope_force / (2.0 * self.p.load_mass * fs.y[1])]

    def _result(self, iterations, residual):
        x = self._x
        (zx, zz), (dzx, dzz) = self._ref[0], self._ref[1]
        y, v = generalized_from_load(zx, zz, dzx, dzz, x[2], x[0])
        return StepResult(self.t, (x[4], x[5]), y, v, rope_force_from_lambda(x[6], x[3], self.p),
                          iterations, residual)

    def _init_jacobian(self, J):
        idt, p = 1.0 / self.dt, self.p
        J[0, 0], J[0, 2] = -1.0, idt
        J[1, 1], J[1, 3] = -1.0, idt
        J[2, 0], J[2, 4] = p.tau_s * idt + 1.0, -1.0
        J[3, 1], J[3, 5] = p.tau_l * idt + 1.0, -1.0

    def _residual(self, x):
        p, dt, xk = self.p, self.dt, self._xk
        ds, dl, s, l, us, ul, lam = x
        (zx, zz), (ax, az) = self._ref[0], self._ref[2]
        return [(s - xk[2]) / dt - ds, (l - xk[3]) / dt - dl,
                p.tau_s * (ds - xk[0]) / dt + ds - us, p.tau_l * (dl - xk[1]) / dt + dl - ul,
                ax - 2.0 * (zx - s) * lam, az - p.g - 2.0 * zz * lam, zz * zz + (zx - s) ** 2 - l * l]

    def _jacobian(self, x, J):
        s, l, lam = x[2], x[3], x[6]
        zx, zz = self._ref[0]
        J[4, 2], J[4, 6] = 2.0 * lam, -2.0 * (zx - s)
        J[5, 6] = -2.0 * zz
        J[6, 2], J[6, 3] = -2.0 * (zx - s), -2.0 * l
