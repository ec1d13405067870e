"""Feedforward streams of the methods a crane engineer would pick instead of servo-constraints.

Each stream has the interface of :class:`crane_sc.core.feedforward.FeedforwardStream` (``start(t0, ref0)``,
``advance(ref_next) -> FeedforwardSample``, ``running``, ``stop()``, ``dt``, ``t``), so a control loop or a
node can swap them: the sample for [t_k, t_k+1) carries the input u to hold over that interval, the desired
state y_d(t_k), v_d(t_k) and dv = (v_d,k+1 - v_d,k) / dt (Eq. 49), which the LQR (Eq. 39) and the SMC (Eq. 42)
need.

FlatnessStream - the analytic flatness inverse u_flat (crane_sc.core.flatness, [10] of the paper).
ShapedStream   - ZV / ZVD input shaping (crane_sc.core.shaping) of the rest-to-rest axis velocity profiles,
                 with the desired state from the nominal model Eq. 7 driven by the shaped input.

Both only see the reference samples z_d(t_k) (z .. z'''', (5, 2)) the loop hands them. Values between two
samples come from the two-point Hermite interpolant of degree 9 that matches z .. z'''' at both ends
(``HermiteMidpoint``): its error at the midpoint is O(dt^6) in z'''', far below anything that matters here.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import BPoly

from . import model
from .control.saturation import check_dt
from .feedforward import FeedforwardSample, StreamBase
from .flatness import flat_state
from .params import CraneParams
from .shaping import CausalShaper, make_shaper, pendulum_period
from .solvers import SolverError

__all__ = ["HermiteMidpoint", "FlatnessStream", "ShapedStream", "REST_TOL"]

#: |z'|, .., |z''''| below this (m/s, .., m/s^4) count as rest for starting a shaped motion
REST_TOL = 1e-9


def _check_ref(ref) -> np.ndarray:
    r = np.asarray(ref, dtype=float)
    if r.shape != (5, 2) or not np.all(np.isfinite(r)):
        raise ValueError(f"reference sample must be a finite (5, 2) array (z .. z''''), got shape {r.shape}")
    return r


class HermiteMidpoint:
    """z .. z'''' at t_k + dt/2 from the samples at t_k and t_k+1: a fixed linear map, built once with
    ``scipy.interpolate.BPoly.from_derivatives`` on unit data (the interpolant is linear in its data)."""

    def __init__(self, dt: float):
        self.dt = check_dt(dt, error=ValueError)
        basis = np.eye(10)
        self._w = np.empty((5, 10))
        for j in range(10):
            bp = BPoly.from_derivatives([0.0, self.dt], [basis[j, :5], basis[j, 5:]])
            self._w[:, j] = [bp(0.5 * self.dt, nu=k) for k in range(5)]

    def __call__(self, ref_a, ref_b) -> np.ndarray:
        return self._w @ np.vstack([ref_a, ref_b])


class _Stream(StreamBase):
    """StreamBase with the crane parameters and the mid-period reference interpolant."""

    def __init__(self, params: CraneParams, dt: float):
        if not isinstance(params, CraneParams):
            raise TypeError("params must be a CraneParams")
        super().__init__(check_dt(dt, error=ValueError))
        self._what = type(self).__name__
        self.params = params
        self._mid = HermiteMidpoint(self._dt)


class FlatnessStream(_Stream):
    """Flatness feedforward u_flat, held over [t_k, t_k+1) (zero-order hold).

    Sample time: u_flat is evaluated at the middle of the hold interval, t_k + dt/2. A drive integrates its
    command (Eq. 3, 4: v' = (u - v) / tau), so what a held value must reproduce is the mean of the smooth
    u_flat over the interval; the midpoint rule gets that mean to O(dt^2) with an error that is symmetric and
    does not accumulate into a time shift, whereas the value at an end point of the interval is the mean
    shifted by dt/2 - a half-period lead or lag of the whole motion. On trajectory 1 at dt = 10 ms, u_flat(t_k+1)
    held gives 6.2 mm load error, u_flat(t_k + dt/2) gives 2 um (measured in test/unit/test_baselines.py).
    The midpoint reference comes from the Hermite interpolant of the two samples.

    The desired state is the flat state at t_k (exact for the continuous motion), dv the difference of the flat
    velocities at t_k+1 and t_k; the rope force is F_S(t_k+1). A slack-rope reference (z2'' >= g) stops the
    stream with a SolverError, as a servo-constraint solver failure would.
    """

    def start(self, t0: float, ref0) -> None:
        """(Re)start at t0 (s) from the reference sample ref0 = z_d(t0); any state of motion is fine."""
        if not math.isfinite(t0):
            raise ValueError(f"start time must be finite, got {t0!r}")
        self.stop()
        self._ref = _check_ref(ref0)
        self._fs = self._flat(self._ref)
        self._t = float(t0)

    def _flat(self, ref):
        try:
            return flat_state(ref, self.params)
        except ValueError as exc:
            self.stop()
            raise SolverError(f"flatness feedforward: {exc}") from exc

    def advance(self, ref_next) -> FeedforwardSample:
        """Feedforward for [t_k, t_k+1) from ref_next = z_d(t_k+1)."""
        self._require_running()
        ref_next = _check_ref(ref_next)
        u = self._flat(self._mid(self._ref, ref_next)).u
        fs = self._flat(ref_next)
        prev = self._fs
        dv = tuple((b - a) / self._dt for a, b in zip(prev.v, fs.v))
        out = FeedforwardSample(int(round(self._t * 1e9)), u, prev.y, prev.v, dv, fs.rope_force, 0, 0.0)
        self._ref, self._fs, self._t = ref_next, fs, self._t + self._dt
        return out


class ShapedStream(_Stream):
    """ZV or ZVD input shaping of the rest-to-rest axis velocity profiles, with a consistent desired state.

    Unshaped command: the load's own velocity profile, u_0 = (x2'(t), z2'(t)), used as trolley and hoist
    velocity reference. At rest the rope hangs vertically (phi = 0, s = x2, l = z2), so these profiles move the
    trolley and the rope exactly from the start to the goal of a rest-to-rest motion, and they are what a crane's
    own motion planner or a speed-profile generator hands the drives. The alternative - the trolley and rope
    paths of the flat solution - already contains the anti-sway compensation (it is the flatness inverse without
    the drive terms), so shaping it would compensate twice and merely delay a motion that swings nowhere. The
    drive lag (tau ~ 30 ms against a period of 3-7 s) is not compensated, as in industrial practice; the
    desired state below contains it.

    Shaping: u = sum_i A_i u_0(t - t_i) with the ZV / ZVD impulses for the pendulum period T = 2 pi sqrt(l/g)
    (crane_sc.core.shaping). While hoisting, the period changes along the motion. The shaper is fixed for the
    whole motion and designed for one rope length ``rope_length`` (m); ``None`` uses the rope length at
    ``start`` (all a shaper knows when it is not told the goal), crane_sc.analysis.compare passes the mean of
    the start and goal rope lengths. A period that follows the current rope length (each sample scattered onto
    its own impulse times, which keeps the travelled distance exact) was tried and swung more: on trajectory 1
    (l from 4 to 7 m) residual swing ZV 1.63 deg and ZVD 1.12 deg, against 0.86 and 0.27 deg for the fixed
    shaper at the mean length (0.86 and 0.05 deg at the goal length, which in turn is worse when raising). The unshaped velocity is sampled at mid-period (the same zero-order-hold argument as
    for :class:`FlatnessStream`). ZV lengthens the motion by T/2, ZVD by T (``extension``).

    Desired state: the nominal model Eq. 7 (crane_sc.core.model.accelerations) integrated with
    ``scipy.integrate.solve_ivp`` under the held, shaped input from rest at the start, so y_d, v_d, dv and the
    rope force are consistent with u; feedback around it corrects only what the model does not predict. The
    load then does not follow z_d(t) during the motion (it lags and swings); only the rest-to-rest goal is met.
    """

    def __init__(self, params: CraneParams, dt: float, shaper: str = "zv", rope_length: float | None = None,
                 zeta: float = 0.0, rtol: float = 1e-9):
        super().__init__(params, dt)
        if rope_length is not None and not (math.isfinite(rope_length) and rope_length > 0.0):
            raise ValueError(f"design rope length must be a positive length in m, got {rope_length!r}")
        self.kind, self.design_length, self.zeta, self.rtol = shaper.lower(), rope_length, float(zeta), rtol
        make_shaper(self.kind, 1.0, self.zeta)  # validates kind and zeta now, not at start
        self.shaper = None

    @property
    def extension(self) -> float:
        """Time by which the shaper lengthens the motion (s); known after ``start``."""
        return math.nan if self.shaper is None else self.shaper.duration

    def start(self, t0: float, ref0) -> None:
        """Start at t0 (s) with the load at rest at ref0 = z_d(t0) (raises ValueError if it is moving)."""
        if not math.isfinite(t0):
            raise ValueError(f"start time must be finite, got {t0!r}")
        self.stop()
        ref0 = _check_ref(ref0)
        if np.max(np.abs(ref0[1:])) > REST_TOL:
            raise ValueError("a shaped motion must start from rest (the shaper needs the command's past); "
                             f"got z' .. z'''' up to {np.max(np.abs(ref0[1:])):.3g}")
        if ref0[0, 1] <= 0.0:
            raise ValueError(f"the load must hang below the trolley (z2 > 0), got z2 = {ref0[0, 1]!r} m")
        length = self.design_length if self.design_length is not None else float(ref0[0, 1])
        self.shaper = make_shaper(self.kind, pendulum_period(length, self.params.g), self.zeta)
        self._causal = CausalShaper(self.shaper, self._dt)
        self._ref = ref0
        self._x = np.array([ref0[0, 0], ref0[0, 1], 0.0, 0.0, 0.0, 0.0])
        self._t = float(t0)

    def _rhs(self, _t, x, u):
        return (x[3], x[4], x[5], *model.accelerations(x[:3], x[3:], u, self.params))

    def advance(self, ref_next) -> FeedforwardSample:
        """Feedforward for [t_k, t_k+1) from ref_next = z_d(t_k+1)."""
        self._require_running()
        ref_next = _check_ref(ref_next)
        u0 = self._mid(self._ref, ref_next)[1]
        u = tuple(self._causal.push(u0).tolist())
        x0 = self._x
        sol = solve_ivp(self._rhs, (0.0, self._dt), x0, method="DOP853", rtol=self.rtol, atol=1e-12, args=(u,))
        x1 = sol.y[:, -1]
        if not sol.success or not np.all(np.isfinite(x1)) or x1[1] <= 0.0:
            t = self._t
            self.stop()
            raise SolverError(f"shaped stream: nominal model integration failed at t = {t:.3f} s")
        dv = tuple(((x1[3:] - x0[3:]) / self._dt).tolist())
        y0, v0 = tuple(x0[:3].tolist()), tuple(x0[3:].tolist())
        rope = model.rope_force(x1[:3], x1[3:], u, self.params)
        out = FeedforwardSample(int(round(self._t * 1e9)), u, y0, v0, dv, rope, sol.nfev, 0.0)
        self._ref, self._x, self._t = ref_next, x1, self._t + self._dt
        return out
