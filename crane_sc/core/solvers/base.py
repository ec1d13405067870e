"""Implicit-Euler / Newton machinery shared by all servo-constraint formulations (Sect. 4 of the paper).

Every formulation collects its DAE in F(x_{k+1}; x_k, z_d(t_{k+1}), dt) = 0 (Eq. 31-33) with the unknowns
x = [v, y, u, lambda] (Eq. 34) and an analytic Jacobian J_F = dF/dx (Eq. 36). Each step starts Newton from
the previous solution x_k; ``newton_max = 1`` is the linear implicit Euler scheme the paper runs in real time,
larger values iterate until ||F||_max < tol (Eq. 35).

Time alignment: the input u_{k+1} found at t_{k+1} acts like the input over [t_k, t_{k+1}) of a plant (it is
a backward difference). A real-time caller therefore solves one step ahead and applies u_{k+1} from t_k on
(zero-order hold); applying it one step late costs an order of magnitude in tracking accuracy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..flatness import flat_state
from ..model import rope_force
from ..params import CraneParams

__all__ = ["SolverError", "SolverDivergedError", "StepResult", "FeedforwardSolution", "ServoConstraintSolver",
           "check_solver_settings"]


class SolverError(RuntimeError):
    """The servo-constraint solution cannot be trusted; the caller must stop the crane safely."""


class SolverDivergedError(SolverError):
    """Newton diverged, the result is not finite, or the discrete scheme is unstable for this motion."""


@dataclass
class StepResult:
    """Solution of one step at time t (SI units)."""

    t: float             #: time t_{k+1} of the solution point in s
    u: tuple             #: feedforward input (u_s, u_l) in m/s
    y: tuple             #: desired generalized coordinates (s, l, phi) in m, m, rad
    v: tuple             #: desired generalized velocities (s', l', phi')
    rope_force: float    #: rope force F_S in N
    iterations: int      #: Newton iterations used
    residual: float      #: ||F||_max after the last iteration (Eq. 35)


@dataclass
class FeedforwardSolution:
    """A whole trajectory solved offline; row k is the solution point at t_k (row 0: consistent start)."""

    t: np.ndarray           #: (N,) s
    u: np.ndarray           #: (N, 2) m/s
    y: np.ndarray           #: (N, 3)
    v: np.ndarray           #: (N, 3)
    rope_force: np.ndarray  #: (N,) N
    iterations: np.ndarray  #: (N,) int
    residual: np.ndarray    #: (N,)
    formulation: str
    dt: float

    def zoh_input(self, t: float) -> tuple:
        """The input to hold at time t: u_{k+1} over [t_k, t_{k+1}) (see module docstring)."""
        k = int(math.floor((t - self.t[0]) / self.dt + 1e-9)) + 1
        k = min(max(k, 1), len(self.t) - 1)
        return tuple(self.u[k])


def check_solver_settings(dt, newton_max, tol) -> tuple:
    """(dt, newton_max, tol) of an implicit-Euler solver, or ValueError: dt in (0, 1] s, newton_max an integer in
    [1, 100], tol > 0 (planar and spatial solvers alike)."""
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or not 0.0 < dt <= 1.0:
        raise ValueError(f"step size dt must be in (0, 1] s, got {dt!r}")
    if isinstance(newton_max, bool) or not isinstance(newton_max, int) or not 1 <= newton_max <= 100:
        raise ValueError(f"newton_max must be an integer in [1, 100], got {newton_max!r}")
    if not (math.isfinite(tol) and tol > 0.0):
        raise ValueError(f"Newton tolerance must be positive, got {tol!r}")
    return float(dt), newton_max, float(tol)


class ServoConstraintSolver:
    """Base class: one implicit-Euler step at a time, or a whole trajectory.

    Subclasses define ``name``, ``n`` (number of unknowns), ``_residual(x) -> F``, ``_jacobian(x, J)``,
    ``_pack(flat_state) -> x`` and ``_result``. The per-step data the residual needs (previous solution,
    reference, dt) is in ``self._xk``, ``self._ref`` and ``self.dt``. x, x_k and F are plain Python lists of
    floats: element-wise arithmetic on numpy scalars costs several times more at these sizes, and only the
    Newton matrix J (a preallocated array) goes to LAPACK.

    Every formulation orders x as m velocities, then the m matching coordinates (s', l' first), then the
    inputs: the backward-difference rows and the drive rows below are written once for all of them.
    """

    name = "base"
    n = 0
    # Plausibility bounds: a desired swing (rad) or a desired speed / input (m/s) beyond these is no crane
    # motion but a diverged scheme or a jump in the reference; it is refused, never returned.
    max_swing = 1.2
    max_speed = 20.0

    def __init__(self, params: CraneParams, dt: float, newton_max: int = 1, tol: float = 1e-9):
        if not isinstance(params, CraneParams):
            raise TypeError("params must be a CraneParams")
        self.p = params
        self.dt, self.newton_max, self.tol = check_solver_settings(dt, newton_max, tol)
        self._x = [0.0] * self.n
        self._xk = [0.0] * self.n
        self._J = np.zeros((self.n, self.n))
        self._ref = None
        self.t = None
        self._init_jacobian(self._J)

    # ----------------------------------------------------------------------------------------- set-up
    def _init_jacobian(self, J) -> None:
        """Fill the constant entries of J once (the per-step entries are set by ``_jacobian``)."""

    def reset(self, t: float, ref) -> StepResult:
        """Start at time t from the consistent state of the reference sample ``ref`` (5, 2).

        The consistent initial values come from the flat parameterisation (exact for any reference state,
        at rest or moving), so a re-planned trajectory can be picked up without a transient.
        """
        ref = np.asarray(ref, dtype=float)
        if ref.shape != (5, 2) or not np.all(np.isfinite(ref)):
            raise ValueError(f"reference must be a finite (5, 2) array, got shape {ref.shape}")
        fs = flat_state(ref, self.p)
        self._ref = ref.tolist()
        self._x = [float(c) for c in self._pack(fs)]
        self.t = float(t)
        return self._result(0, 0.0)

    # ------------------------------------------------------------------------------------------ step
    def step(self, ref) -> StepResult:
        """Advance one step dt to t + dt, enforcing the reference sample ``ref`` = z_d(t + dt) (5, 2)."""
        if self.t is None:
            raise SolverError("solver not initialised: call reset() first")
        ref_l = ref.tolist() if isinstance(ref, np.ndarray) else [list(r) for r in ref]
        if len(ref_l) != 5 or any(len(r) != 2 for r in ref_l):
            raise ValueError("reference sample must have shape (5, 2)")
        if not all(math.isfinite(c) for r in ref_l for c in r):
            raise ValueError("reference sample contains NaN or inf")
        self._ref = ref_l
        self._xk = xk = self._x
        self._check_stable()
        J, solve, tol = self._J, np.linalg.solve, self.tol
        x = xk
        it = 0
        F = self._residual(x)
        res = max(map(abs, F))
        while it < self.newton_max and not res < tol:
            self._jacobian(x, J)
            try:
                dx = solve(J, F).tolist()
            except np.linalg.LinAlgError as exc:
                raise SolverDivergedError(f"{self.name}: singular Newton matrix at t = {self.t + self.dt:.4f} s") from exc
            x = [a - b for a, b in zip(x, dx)]
            it += 1
            F = self._residual(x)
            res = max(map(abs, F))
        if not (math.isfinite(res) and all(map(math.isfinite, x))):
            raise SolverDivergedError(f"{self.name}: non-finite solution at t = {self.t + self.dt:.4f} s")
        self._x = x
        self.t += self.dt
        result = self._result(it, res)
        speed = max(abs(result.u[0]), abs(result.u[1]), abs(result.v[0]), abs(result.v[1]))
        if not (abs(result.y[2]) < self.max_swing and result.y[1] > 0.0 and speed < self.max_speed):
            self._x = xk
            self.t -= self.dt
            raise SolverDivergedError(
                f"{self.name}: implausible solution at t = {self.t + self.dt:.4f} s (desired swing "
                f"{result.y[2]:.3g} rad, rope length {result.y[1]:.3g} m, speed {speed:.3g} m/s): the scheme "
                f"diverged or the reference jumped")
        return result

    def _check_stable(self) -> None:
        """Hook for a-priori instability guards of a formulation (see GC5)."""

    # ------------------------------------------------------------------------------------- offline
    def solve(self, trajectory, t_end: float | None = None, t0: float = 0.0) -> FeedforwardSolution:
        """Solve ``trajectory`` (anything with ``sample(t)`` and ``tf``) from t0 to t_end (default tf)."""
        t_end = trajectory.tf if t_end is None else t_end
        n_steps = int(round((t_end - t0) / self.dt))
        rows = [self.reset(t0, trajectory.sample(t0))]
        for k in range(1, n_steps + 1):
            rows.append(self.step(trajectory.sample(t0 + k * self.dt)))
        return FeedforwardSolution(
            t=t0 + self.dt * np.arange(n_steps + 1), u=np.array([r.u for r in rows]),
            y=np.array([r.y for r in rows]), v=np.array([r.v for r in rows]),
            rope_force=np.array([r.rope_force for r in rows]),
            iterations=np.array([r.iterations for r in rows]),
            residual=np.array([r.residual for r in rows]), formulation=self.name, dt=self.dt)

    # -------------------------------------------------------------------------------- shared rows
    def _kinematic_rows(self, x, m: int) -> list:
        """(y - y_k)/dt - v for the velocities x[0:m] and their coordinates x[m:2m] (Eq. 17, 23, 28)."""
        dt, xk, rows = self.dt, self._xk, []
        for i in range(m):   # a plain loop: cheaper than a comprehension's frame at these sizes
            rows.append((x[m + i] - xk[m + i]) / dt - x[i])
        return rows

    def _init_kinematics(self, J, m: int) -> None:
        """Constant Jacobian of ``_kinematic_rows`` (rows 0 .. m-1)."""
        idt = 1.0 / self.dt
        for i in range(m):
            J[i, i], J[i, m + i] = -1.0, idt

    def _drive_rows(self, x, iu: int) -> tuple:
        """Drives (Eq. 3, 4: first two rows of Eq. 7) with backward differences, tau (v - v_k)/dt + v - u,
        for (s', l') = x[0:2] and (u_s, u_l) = x[iu:iu + 2]."""
        p, dt, xk = self.p, self.dt, self._xk
        ds, dl = x[0], x[1]
        return (p.tau_s * ((ds - xk[0]) / dt) + ds - x[iu], p.tau_l * ((dl - xk[1]) / dt) + dl - x[iu + 1])

    def _init_drive(self, J, row: int, iu: int) -> None:
        """Jacobian of ``_drive_rows`` placed in rows ``row``, ``row + 1`` (constant)."""
        idt, p = 1.0 / self.dt, self.p
        J[row, 0], J[row, iu] = p.tau_s * idt + 1.0, -1.0
        J[row + 1, 1], J[row + 1, iu + 1] = p.tau_l * idt + 1.0, -1.0

    # ------------------------------------------------------------------------------- subclass API
    def _pack(self, fs) -> list:
        raise NotImplementedError

    def _result(self, iterations: int, residual: float) -> StepResult:
        raise NotImplementedError

    def _residual(self, x) -> list:
        raise NotImplementedError

    def _jacobian(self, x, J) -> None:
        raise NotImplementedError


def _lambda0(fs, p: CraneParams) -> float:
    """Lagrange multiplier of a consistent start (RC3, RC5) from its rope force: F_S = -2 m lambda l (Eq. 13, 14)."""
    return -fs.rope_force / (2.0 * p.load_mass * fs.y[1])


class _GCSolver(ServoConstraintSolver):
    """Rows shared by the generalized-coordinate formulations GC3 and GC5 (Sect. 3.1).

    Unknowns x = [s', l', phi', s, l, phi, u_s, u_l] (Eq. 34):

        F[0:3] = (y - y_k)/dt - v          (Eq. 17, 23)
        F[3:6] = the formulation's rows     (``_rows``, ``_rows_jacobian``)
        F[6:8] = h(y) - z_d                 (Eq. 19, 26)

    Both build rows 3-5 from the residual of Eq. 7 discretised with Eq. 32, r = M (v - v_k)/dt - (q - k) - B u
    (``_dynamics``), evaluated once per residual or Jacobian.
    """

    n = 8

    def _pack(self, fs):
        return [*fs.v, *fs.y, *fs.u]

    def _result(self, iterations, residual):
        x = self._x
        y, v, u = (x[3], x[4], x[5]), (x[0], x[1], x[2]), (x[6], x[7])
        return StepResult(self.t, u, y, v, rope_force(y, v, u, self.p), iterations, residual)

    def _dynamics(self, x):
        """(r, (s'', phi''), sin(phi), cos(phi)): r = M (v - v_k)/dt - (q - k) - B u of Eq. 7 (three rows) and
        the backward differences of s' and phi' it uses."""
        dt, xk = self.dt, self._xk
        ds, dl, dphi, l, phi = x[0], x[1], x[2], x[4], x[5]
        r0, r1 = self._drive_rows(x, 6)
        a0, a2 = (ds - xk[0]) / dt, (dphi - xk[2]) / dt
        sp, cp = math.sin(phi), math.cos(phi)
        r2 = cp * a0 + l * a2 + self.p.g * sp + 2.0 * dphi * dl
        return (r0, r1, r2), (a0, a2), sp, cp

    def _init_jacobian(self, J):
        self._init_kinematics(J, 3)
        J[6, 3] = 1.0

    def _residual(self, x):
        dyn = self._dynamics(x)
        sp, cp = dyn[2], dyn[3]
        zd = self._ref[0]
        return [*self._kinematic_rows(x, 3), *self._rows(x, dyn), x[3] + x[4] * sp - zd[0], x[4] * cp - zd[1]]

    def _jacobian(self, x, J):
        dyn = self._dynamics(x)
        self._rows_jacobian(x, dyn, J)
        sp, cp, l = dyn[2], dyn[3], x[4]
        J[6, 4], J[6, 5] = sp, l * cp
        J[7, 4], J[7, 5] = cp, -l * sp

    def _rows(self, x, dyn) -> tuple:
        """F[3:6] from x and ``_dynamics(x)``."""
        raise NotImplementedError

    def _rows_jacobian(self, x, dyn, J) -> None:
        """The non-constant entries of J[3:6]."""
        raise NotImplementedError
