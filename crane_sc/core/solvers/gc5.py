"""GC5: servo-constraints in generalized coordinates, index 5 (Eq. 17-19), for comparison.

Unknowns x = [s', l', phi', s, l, phi, u_s, u_l]:

    F[0:3] = (y - y_k)/dt - v                       (Eq. 17, base._GCSolver)
    F[3:6] = M (v - v_k)/dt - (q - k) - B u         (Eq. 18, i.e. Eq. 7)
    F[6:8] = h(y) - z_d                             (Eq. 19, base._GCSolver)

The input follows from the fourth backward difference of z_d, so the residual left by the Newton tolerance is
amplified by about 1/dt^4. Worse, the discrete swing recursion of this scheme has a root outside the unit circle
while hoisting fast: once l' < -g dt / 8 the solution grows without bound. ``step`` refuses to continue there
(``SolverDivergedError``) instead of returning garbage.
"""
from __future__ import annotations

from .base import SolverDivergedError, _GCSolver

__all__ = ["GC5Solver"]


class GC5Solver(_GCSolver):
    """Index-5 servo-constraint formulation in generalized coordinates (Sect. 3.1)."""

    name = "gc5"

    def _check_stable(self):
        dl = self._xk[1]
        if dl < -self.p.g * self.dt / 8.0:
            raise SolverDivergedError(
                f"gc5: unstable while hoisting at t = {self.t:.3f} s (rope speed {dl:.3f} m/s < -g dt/8 = "
                f"{-self.p.g * self.dt / 8.0:.4f} m/s); use gc3, rc3 or rc5")

    def _init_jacobian(self, J):
        super()._init_jacobian(J)
        self._init_drive(J, 3, 6)   # rows 3, 4 of Eq. 18

    def _rows(self, x, dyn):
        return dyn[0]

    def _rows_jacobian(self, x, dyn, J):
        _, (a0, a2), sp, cp = dyn
        dl, dphi, l = x[1], x[2], x[4]
        dt = self.dt
        # Eq. 18, third row: cos(phi) s'' + l phi'' + g sin(phi) + 2 phi' l'
        J[5, 0] = cp / dt
        J[5, 1] = 2.0 * dphi
        J[5, 2] = l / dt + 2.0 * dl
        J[5, 4] = a2
        J[5, 5] = -sp * a0 + self.p.g * cp
