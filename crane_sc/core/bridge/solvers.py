"""Servo-constraints of the bridge crane in space: GC3 and RC3 with (linear) implicit Euler (Sect. 3-4 in space).

As for the planar crane (crane_sc.core.solvers.base), every step solves F(x_{k+1}; x_k, r_d(t_{k+1}), dt) = 0 with
all derivatives as backward differences (Eq. 32), Newton from x_k; ``newton_max = 1`` is the linear implicit Euler
scheme run in real time. The input u_{k+1} found at t_{k+1} is held over [t_k, t_{k+1}) (solve one step ahead).

GC3, unknowns x = [v, y, u] (5 + 5 + 3), with r = M (v - v_k)/dt + k - q - B u (crane_sc.core.bridge.model):

    F[0:5]   = (y - y_k)/dt - v                                     (Eq. 23)
    F[5:7]   = D^T r,  D = [d1 d2] spanning the null space of C = dh/dy (C D = 0, Eq. 22, 24):
               d1 = (-l cos phi_y, -l sin phi_x sin phi_y, l sin phi_x, cos phi_x, 0)  (the planar D when phi_y = 0)
               d2 = (0, -l, l sin phi_y, 0, cos phi_y)
    F[7:10]  = r''(y, v, M^-1 (q - k + B u)) - r_d''                (Eq. 25: the model's load acceleration)
    F[10:13] = h(y) - r_d                                           (Eq. 26)

RC3, unknowns x = [s_x', s_y', l', s_x, s_y, l, u_x, u_y, u_l, lambda] (the servo-constraints substituted into the
redundant-coordinate model, Eq. 28-30 in space; index 3 without a projection):

    F[0:3] = (y_a - y_a,k)/dt - v_a,   F[3:6] = tau (v_a - v_a,k)/dt + v_a - u,
    F[6:9] = r_d'' - g e_z - 2 (r_d - (s_x, s_y, 0)) lambda,   F[9] = |r_d - (s_x, s_y, 0)|^2 - l^2.

The Jacobian is the complex-step derivative of the residual, J[:, j] = Im F(x + i h e_j) / h with h = 1e-30: exact
to round-off like an analytic one (no difference is taken), all columns in one vectorised evaluation, and nothing
derived by hand - the redundant coordinates' point about extending servo-constraints to larger systems carried
over to the Jacobian. In the x-z plane both solvers give the planar GC3 / RC3 solution to round-off.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..solvers.base import SolverDivergedError, SolverError, check_solver_settings
from .flatness import bridge_flat_state
from .model import BridgeParams, accelerations, generalized_from_load, load_acceleration, load_position, rope_force

__all__ = ["BridgeStep", "BridgeSolution", "BridgeGC3Solver", "BridgeRC3Solver", "make_bridge_solver"]

_H = 1e-30   # complex step: far below round-off of every entry, and no cancellation in Im F


@dataclass(frozen=True)
class BridgeStep:
    """Solution of one step at time t (SI units, orders of crane_sc.core.bridge)."""

    t: float             #: s
    u: tuple             #: (u_x, u_y, u_l) in m/s
    y: tuple             #: (s_x, s_y, l, phi_x, phi_y)
    v: tuple             #: y'
    rope_force: float    #: F_S in N
    iterations: int      #: Newton iterations used
    residual: float      #: ||F||_max after the last iteration


@dataclass(frozen=True)
class BridgeSolution:
    """A whole trajectory solved offline; row k is the solution at t_k (row 0: the consistent start)."""

    t: np.ndarray
    u: np.ndarray           #: (N, 3)
    y: np.ndarray           #: (N, 5)
    v: np.ndarray           #: (N, 5)
    rope_force: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    formulation: str
    dt: float

    def zoh_input(self, t: float) -> tuple:
        """The input to hold at time t: u_{k+1} over [t_k, t_{k+1})."""
        k = min(max(int(math.floor((t - self.t[0]) / self.dt + 1e-9)) + 1, 1), len(self.t) - 1)
        return tuple(self.u[k])


class _BridgeSolver:
    """One implicit-Euler step at a time (``reset``, ``step``) or a whole trajectory (``solve``)."""

    name, n = "base", 0
    max_swing, max_speed = 1.2, 20.0   # rad, m/s: beyond them the scheme diverged or the reference jumped

    def __init__(self, params: BridgeParams, dt: float, newton_max: int = 1, tol: float = 1e-9):
        if not isinstance(params, BridgeParams):
            raise TypeError("params must be a BridgeParams")
        self.p = params
        self.dt, self.newton_max, self.tol = check_solver_settings(dt, newton_max, tol)
        self._x = self._xk = np.zeros(self.n)
        self._ref, self.t = None, None
        self._probe = 1j * _H * np.eye(self.n)

    def reset(self, t: float, ref) -> BridgeStep:
        """Start at time t from the consistent state of the (5, 3) reference sample (the flat parameterisation)."""
        self._ref = np.array(ref, dtype=float)
        self._x = np.array(self._pack(bridge_flat_state(self._ref, self.p)), dtype=float)
        self.t = float(t)
        return self._result(0, 0.0)

    def step(self, ref) -> BridgeStep:
        """Advance one step dt to t + dt, enforcing the reference sample ``ref`` = r_d(t + dt) (5, 3)."""
        if self.t is None:
            raise SolverError("solver not initialised: call reset() first")
        ref = np.asarray(ref, dtype=float)
        if ref.shape != (5, 3) or not np.all(np.isfinite(ref)):
            raise ValueError(f"reference sample must be a finite (5, 3) array, got shape {ref.shape}")
        self._ref, self._xk = ref, self._x
        x, it = self._x, 0
        F = self._residual(x)
        res = float(np.max(np.abs(F)))
        while it < self.newton_max and not res < self.tol:
            J = self._residual(x[:, None] + self._probe).imag / _H
            try:
                x = x - np.linalg.solve(J, F)
            except np.linalg.LinAlgError as exc:
                raise SolverDivergedError(f"{self.name}: singular Newton matrix at t = {self.t + self.dt:.4f} s") \
                    from exc
            it += 1
            F = self._residual(x)
            res = float(np.max(np.abs(F)))
        if not (math.isfinite(res) and np.all(np.isfinite(x))):
            raise SolverDivergedError(f"{self.name}: non-finite solution at t = {self.t + self.dt:.4f} s")
        xk = self._xk
        self._x, self.t = x, self.t + self.dt
        out = self._result(it, res)
        speed = max(max(map(abs, out.u)), abs(out.v[0]), abs(out.v[1]), abs(out.v[2]))
        if not (max(abs(out.y[3]), abs(out.y[4])) < self.max_swing and out.y[2] > 0.0 and speed < self.max_speed):
            self._x, self.t = xk, self.t - self.dt
            raise SolverDivergedError(
                f"{self.name}: implausible solution at t = {self.t + self.dt:.4f} s (desired swing "
                f"({out.y[3]:.3g}, {out.y[4]:.3g}) rad, rope length {out.y[2]:.3g} m, speed {speed:.3g} m/s): the "
                "scheme diverged or the reference jumped")
        return out

    def solve(self, trajectory, t_end: float | None = None, t0: float = 0.0) -> BridgeSolution:
        """Solve ``trajectory`` (``sample(t)`` -> (5, 3), ``tf``) from t0 to t_end (default tf)."""
        t_end = trajectory.tf if t_end is None else t_end
        n_steps = int(round((t_end - t0) / self.dt))
        rows = [self.reset(t0, trajectory.sample(t0))]
        rows += [self.step(trajectory.sample(t0 + k * self.dt)) for k in range(1, n_steps + 1)]
        return BridgeSolution(t0 + self.dt * np.arange(n_steps + 1), np.array([r.u for r in rows]),
                              np.array([r.y for r in rows]), np.array([r.v for r in rows]),
                              np.array([r.rope_force for r in rows]), np.array([r.iterations for r in rows]),
                              np.array([r.residual for r in rows]), self.name, self.dt)

    # subclass API: x as a (n,) real array or (n, n) complex columns (the Jacobian's probes)
    def _pack(self, fs) -> list:
        raise NotImplementedError

    def _residual(self, x) -> np.ndarray:
        raise NotImplementedError

    def _result(self, iterations: int, residual: float) -> BridgeStep:
        raise NotImplementedError


class BridgeGC3Solver(_BridgeSolver):
    """Index-3 projected servo-constraints in generalized coordinates, in space (module docstring)."""

    name, n = "gc3", 13

    def _pack(self, fs):
        return [*fs.v, *fs.y, *fs.u]

    def _residual(self, x):
        p, dt, xk, ref = self.p, self.dt, self._xk, self._ref
        v, y, u = x[0:5], x[5:10], x[10:13]
        a = [(v[i] - xk[i]) / dt for i in range(5)]
        l, dl, dpx, dpy = y[2], v[2], v[3], v[4]
        sx, cx, sy, cy = np.sin(y[3]), np.cos(y[3]), np.sin(y[4]), np.cos(y[4])
        r = (p.tau_x * a[0] + v[0] - u[0], p.tau_y * a[1] + v[1] - u[1], p.tau_l * a[2] + v[2] - u[2],
             cx * a[0] + l * cy * a[3] + 2.0 * dl * cy * dpx - 2.0 * l * sy * dpx * dpy + p.g * sx,
             -sx * sy * a[0] + cy * a[1] + l * a[4] + 2.0 * dl * dpy + l * cy * sy * dpx * dpx + p.g * cx * sy)
        acc = load_acceleration(y, v, accelerations(y, v, u, p))
        pos = load_position(y)
        rows = [(y[i] - xk[5 + i]) / dt - v[i] for i in range(5)]
        rows += [-l * cy * r[0] - l * sx * sy * r[1] + l * sx * r[2] + cx * r[3],
                 -l * r[1] + l * sy * r[2] + cy * r[4]]
        rows += [acc[i] - ref[2, i] for i in range(3)] + [pos[i] - ref[0, i] for i in range(3)]
        return np.array(rows)

    def _result(self, iterations, residual):
        x = self._x.tolist()
        v, y, u = tuple(x[0:5]), tuple(x[5:10]), tuple(x[10:13])
        return BridgeStep(self.t, u, y, v, float(rope_force(y, v, u, self.p)), iterations, residual)


class BridgeRC3Solver(_BridgeSolver):
    """Index-3 servo-constraints in redundant coordinates, in space (module docstring)."""

    name, n = "rc3", 10

    def _pack(self, fs):
        return [*fs.v[0:3], *fs.y[0:3], *fs.u, -fs.rope_force / (2.0 * self.p.load_mass * fs.y[2])]

    def _residual(self, x):
        p, dt, xk, ref = self.p, self.dt, self._xk, self._ref
        lam, (rx, ry, rz), (ax, ay, az) = x[9], ref[0], ref[2]
        wx, wy = rx - x[3], ry - x[4]
        taus = (p.tau_x, p.tau_y, p.tau_l)
        rows = [(x[3 + i] - xk[3 + i]) / dt - x[i] for i in range(3)]
        rows += [taus[i] * ((x[i] - xk[i]) / dt) + x[i] - x[6 + i] for i in range(3)]
        rows += [ax - 2.0 * wx * lam, ay - 2.0 * wy * lam, az - p.g - 2.0 * rz * lam,
                 wx * wx + wy * wy + rz * rz - x[5] * x[5]]
        return np.array(rows)

    def _result(self, iterations, residual):
        x, ref = self._x.tolist(), self._ref
        y, v = generalized_from_load(ref[0].tolist(), ref[1].tolist(), x[3:5], x[0:2])
        return BridgeStep(self.t, tuple(x[6:9]), y, v, -2.0 * self.p.load_mass * x[9] * x[5], iterations, residual)


def make_bridge_solver(name: str, params: BridgeParams, dt: float, newton_max: int = 1, tol: float = 1e-9):
    """``gc3`` or ``rc3`` for the bridge crane."""
    classes = {"gc3": BridgeGC3Solver, "rc3": BridgeRC3Solver}
    if name not in classes:
        raise ValueError(f"unknown bridge-crane formulation {name!r}; choose one of {sorted(classes)}")
    return classes[name](params, dt, newton_max, tol)
