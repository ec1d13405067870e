"""GC5: servo-constraints in generalized coordinates, index 5 (Eq. 17-19), for comparison.

Unknowns x = [s', l', phi', s, l, phi, u_s, u_l]:

    F[0:3] = (y - y_k)/dt - v                       (Eq. 17)
    F[3:6] = M (v - v_k)/dt - (q - k) - B u         (Eq. 18, i.e. Eq. 7)
    F[6:8] = h(y) - z_d                             (Eq. 19)

The input follows from the fourth backward difference of z_d, so the residual left by the Newton tolerance is
amplified by about 1/dt^4. Worse, the discrete swing recursion of this scheme has a root outside the unit circle
while hoisting fast: once l' < -g dt / 8 the solution grows without bound. ``step`` refuses to continue there
(``SolverDivergedError``) instead of returning garbage.
"""
from __future__ import annotations

from .base import ServoConstraintSolver, SolverDivergedError
from .gc3 import gc_dynamics_rows, gc_pack, gc_result

__all__ = ["GC5Solver"]


class GC5Solver(ServoConstraintSolver):
    """Index-5 servo-constraint formulation in generalized coordinates (Sect. 3.1)."""

    name = "gc5"
    n = 8

    def _pack(self, fs):
        return gc_pack(fs)

    def _result(self, iterations, residual):
        return gc_result(self, iterations, residual)

    def _check_stable(self):
        dl = self._xk[1]
        if dl < -self.p.g * self.dt / 8.0:
            raise SolverDivergedError(
                f"gc5: unstable while hoisting at t = {self.t:.3f} s (rope speed {dl:.3f} m/s < -g dt/8 = "
                f"{-self.p.g * self.dt / 8.0:.4f} m/s); use gc3, rc3 or rc5")

    def _init_jacobian(self, J):
        idt = 1.0 / self.dt
        for i in range(3):
            J[i, i] = -1.0
            J[i, 3 + i] = idt
        J[3, 0] = self.p.tau_s * idt + 1.0
        J[3, 6] = -1.0
        J[4, 1] = self.p.tau_l * idt + 1.0
        J[4, 7] = -1.0
        J[6, 3] = 1.0

    def _residual(self, x):
        dt, xk = self.dt, self._xk
        (r0, r1, r2), _, sp, cp = gc_dynamics_rows(x, xk, dt, self.p)
        zd = self._ref[0]
        return [(x[3] - xk[3]) / dt - x[0], (x[4] - xk[4]) / dt - x[1], (x[5] - xk[5]) / dt - x[2],
                r0, r1, r2, x[3] + x[4] * sp - zd[0], x[4] * cp - zd[1]]

    def _jacobian(self, x, J):
        dt = self.dt
        _, (a0, a1, a2), sp, cp = gc_dynamics_rows(x, self._xk, dt, self.p)
        ds, dl, dphi, s, l, phi = x[:6]
        J[5, 0] = cp / dt
        J[5, 1] = 2.0 * dphi
        J[5, 2] = l / dt + 2.0 * dl
        J[5, 4] = a2
        J[5, 5] = -sp * a0 + self.p.g * cp
        J[6, 4], J[6, 5] = sp, l * cp
        J[7, 4], J[7, 5] = cp, -l * sp
