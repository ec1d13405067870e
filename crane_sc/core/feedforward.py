"""One-step-ahead servo-constraint feedforward for a control loop (the object the node and simulator share).

At control time t_k the stream steps the solver to t_{k+1} with z_d(t_{k+1}) and returns what a controller
needs at t_k:

- u_d = u_{k+1}: the implicit-Euler input, to be held over [t_k, t_{k+1}) (it is a backward difference, so it
  belongs to that interval - see crane_sc.core.solvers.base);
- y_d(t_k), v_d(t_k): the desired state at the time of the measurement it is compared with (Eq. 39);
- v_d' = (v_{k+1} - v_k) / dt (Eq. 49): the desired acceleration over the same interval, for SMC (Eq. 42);
- the rope force F_S(t_{k+1}) of the desired motion (the feasibility signal of Sect. 3.2).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .solvers import ServoConstraintSolver, SolverError

__all__ = ["FeedforwardSample", "FeedforwardStream"]


@dataclass(frozen=True)
class FeedforwardSample:
    """Feedforward for the interval [t, t + dt) (SI units)."""

    t: float            #: t_k in s
    u: tuple            #: u_d = (u_s, u_l) in m/s to hold over [t_k, t_k+1)
    y: tuple            #: y_d(t_k) = (s, l, phi)
    v: tuple            #: v_d(t_k)
    dv: tuple           #: (v_d,k+1 - v_d,k) / dt, Eq. 49
    rope_force: float   #: F_S(t_k+1) in N
    iterations: int     #: Newton iterations of the step
    residual: float     #: ||F||_max after the step (Eq. 35)


class FeedforwardStream:
    """Wraps a servo-constraint solver for use one step ahead in a loop running at the solver's dt."""

    def __init__(self, solver: ServoConstraintSolver):
        self.solver = solver
        self._last = None

    @property
    def dt(self) -> float:
        return self.solver.dt

    @property
    def running(self) -> bool:
        return self._last is not None

    @property
    def t(self) -> float | None:
        """Time t_k of the last solution point (the next sample will be for [t_k, t_k+1))."""
        return None if self._last is None else self._last.t

    def start(self, t0: float, ref0) -> None:
        """(Re)start at t0 from the consistent state of the reference sample ref0 = z_d(t0) (5, 2)."""
        self._last = None
        self._last = self.solver.reset(t0, ref0)

    def stop(self) -> None:
        """Forget the solution; the next use needs ``start`` (after a fault or a stop)."""
        self._last = None

    def advance(self, ref_next) -> FeedforwardSample:
        """Step to t_k + dt with ref_next = z_d(t_k + dt); returns the feedforward for [t_k, t_k + dt).

        On SolverError the stream stops (``running`` becomes False) and the error propagates: the caller must
        bring the crane to a safe stop and restart from a consistent reference.
        """
        if self._last is None:
            raise SolverError("feedforward stream not started")
        prev = self._last
        try:
            nxt = self.solver.step(ref_next)
        except (SolverError, ValueError):
            self._last = None
            raise
        idt = 1.0 / self.solver.dt
        dv = tuple((b - a) * idt for a, b in zip(prev.v, nxt.v))
        if not all(map(math.isfinite, dv)):
            self._last = None
            raise SolverError("non-finite desired acceleration")
        self._last = nxt
        return FeedforwardSample(prev.t, nxt.u, prev.y, prev.v, dv, nxt.rope_force, nxt.iterations, nxt.residual)
