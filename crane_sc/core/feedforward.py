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

__all__ = ["FeedforwardSample", "FeedforwardStream", "StreamBase"]


@dataclass(frozen=True, slots=True)
class FeedforwardSample:
    """Feedforward for the interval [t_k, t_k + dt) (SI units): the one record of this interface, from the solver's
    step through sc_feedforward's message (crane_sc.nodes.conversions.feedforward_msg / feedforward_from_msg) to the
    feedback controller's matching (advanced to an estimate's stamp: the same record at that stamp)."""

    t_ns: int           #: t_k in integer ns (the node clock; offline: round(t_k * 1e9))
    u: tuple            #: u_d = (u_s, u_l) in m/s to hold over [t_k, t_k+1)
    y: tuple            #: y_d(t_k) = (s, l, phi)
    v: tuple            #: v_d(t_k)
    dv: tuple           #: (v_d,k+1 - v_d,k) / dt, Eq. 49
    rope_force: float   #: F_S(t_k+1) in N
    iterations: int = 0     #: Newton iterations of the step (0: not from a solver here, e.g. a decoded message)
    residual: float = 0.0   #: ||F||_max after the step (Eq. 35)

    @property
    def t(self) -> float:
        """t_k in s."""
        return self.t_ns * 1e-9


class StreamBase:
    """Bookkeeping of every feedforward stream (this module's and those of crane_sc.core.baselines): the period
    ``dt`` in s, the time ``t`` = t_k of the last point (None while stopped), ``running`` and ``stop()``.

    A subclass sets ``_t`` in ``start`` and ``advance`` and calls ``stop()`` on a failure.
    """

    _what = "feedforward stream"  #: subject of the 'not started' error

    def __init__(self, dt: float):
        self._dt = dt
        self._t = None

    @property
    def dt(self) -> float:
        return self._dt

    @property
    def running(self) -> bool:
        return self._t is not None

    @property
    def t(self) -> float | None:
        """Time t_k of the last point (the next sample will be for [t_k, t_k+1)); None when stopped."""
        return self._t

    def stop(self) -> None:
        """Forget the motion; the next use needs ``start`` (after a fault or a stop)."""
        self._t = None

    def _require_running(self) -> None:
        if self._t is None:
            raise SolverError(f"{self._what} not started")


class FeedforwardStream(StreamBase):
    """Wraps a servo-constraint solver for use one step ahead in a loop running at the solver's dt (a planar one,
    or a bridge crane's: crane_sc.core.bridge.solvers, with (5, 3) references and 3-input records)."""

    def __init__(self, solver: ServoConstraintSolver):
        super().__init__(solver.dt)
        self.solver = solver
        self._last = None  # StepResult at t_k

    def start(self, t0: float, ref0) -> None:
        """(Re)start at t0 from the consistent state of the reference sample ref0 = z_d(t0) (5, 2)."""
        self.stop()
        self._last = self.solver.reset(t0, ref0)
        self._t = self._last.t

    def advance(self, ref_next, t_ns: int | None = None) -> FeedforwardSample:
        """Step to t_k + dt with ref_next = z_d(t_k + dt); returns the feedforward for [t_k, t_k + dt), stamped
        ``t_ns`` (the caller's integer clock of t_k; default round(t_k * 1e9): far from zero, a float time in s
        cannot carry every ns).

        On SolverError the stream stops (``running`` becomes False) and the error propagates: the caller must
        bring the crane to a safe stop and restart from a consistent reference.
        """
        self._require_running()
        prev = self._last
        try:
            nxt = self.solver.step(ref_next)
        except (SolverError, ValueError):
            self.stop()
            raise
        idt = 1.0 / self.solver.dt
        dv = tuple((b - a) * idt for a, b in zip(prev.v, nxt.v))
        if not all(map(math.isfinite, dv)):
            self.stop()
            raise SolverError("non-finite desired acceleration")
        self._last, self._t = nxt, nxt.t
        return FeedforwardSample(int(round(prev.t * 1e9)) if t_ns is None else int(t_ns), nxt.u, prev.y, prev.v, dv,
                                 nxt.rope_force, nxt.iterations, nxt.residual)
