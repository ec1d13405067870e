"""The servo-constraint feedforward driven by the /crane/reference stream, without ROS (the sc_feedforward logic).

Each reference message k carries z_d at t_k, t_k + dt, t_k + 2 dt (z, z', z''). Normal operation: one implicit
Euler step (Sect. 4) to t_{k+1} with point 1 through crane_sc.core.feedforward.FeedforwardStream (the same object
the offline closed loop uses); its input u_{k+1} is applied from t_k (zero-order hold) and published with the
desired state y_d(t_k), v_d(t_k) it is compared with, and (v_d,k+1 - v_d,k)/dt (Eq. 49).

Recovery rules (the state machine of ``ReferenceFollower``):
- START (first message, or after a stream anomaly): reset the solver from point 0 (consistent initial values from
  the flat parameterisation, exact at rest or moving; jerk and snap by finite differences of the three
  accelerations), then step with point 1 and publish.
- RUNNING: stamp t_k = previous + dt -> step with point 1; previous + 2 dt (one message lost) -> bridge: step with
  point 0, then point 1. Point 0 must continue the previous message (its point 1, or point 2 after a loss) to
  ``JUMP_TOL``: a reference that jumps (the generator re-synchronised to where the crane stopped, or garbage)
  restarts the solver from point 0 instead of asking it for the impossible motion (kind 'discontinuity'). A duplicate stamp is dropped. A stamp off the dt grid, going backwards or jumping by more
  than 2 dt is dropped and sends the stream to START (the next message restarts it).
- FAULT (after a SolverError): nothing is published (the feedback controller's watchdog stops the crane) until a
  reference whose three points are all at rest (z' = z'' = 0) arrives; that one restarts the solver as in START.
  A solver failure means the motion itself was the problem, so it must not be resumed mid-way.
Dropped messages raise ReferenceRejected with a ``kind`` for the node's counters; the stream state is unchanged
unless stated above.
"""
from __future__ import annotations

import math
import numpy as np

from ..core.feedforward import FeedforwardSample, FeedforwardStream
from ..core.records import ReferenceSample
from ..interfaces import Rejected
from ..core.solvers import SolverError

__all__ = ["ReferenceFollower", "ReferenceRejected", "sample_from_points",
           "START", "RUNNING", "FAULT"]

START, RUNNING, FAULT = "start", "running", "fault"
#: |z'|, |z''| below this (m/s, m/s^2) count as rest (the generator sends exact zeros at rest)
REST_TOL = 1e-12
#: largest difference (m, m/s, m/s^2) between a message's point 0 and the previous message's sample of that time
JUMP_TOL = 1e-6


class ReferenceRejected(Rejected):
    """A reference message that was dropped (stamps, a reference the solver cannot start from or must not
    resume)."""

    KINDS = ("stamp_duplicate", "stamp_backwards", "stamp_jump", "stamp_off_grid", "waiting_for_rest", "infeasible")


def sample_from_points(points, dt: float, j: int) -> np.ndarray:
    """(5, 2) sample at point j of a (3, 3, 2) reference: z, z', z'' from the message, z''' and z'''' by finite
    differences of the accelerations (one-sided second order at j = 0, central at j = 1)."""
    a0, a1, a2 = points[0][2], points[1][2], points[2][2]
    out = np.empty((5, 2))
    out[0:3] = points[j]
    if j == 0:
        out[3] = (-3.0 * a0 + 4.0 * a1 - a2) / (2.0 * dt)
    elif j == 1:
        out[3] = (a2 - a0) / (2.0 * dt)
    else:
        raise ValueError("finite differences are defined for points 0 and 1 only")
    out[4] = (a2 - 2.0 * a1 + a0) / (dt * dt)
    return out


def _at_rest(points) -> bool:
    return not np.any(np.abs(np.asarray(points)[:, 1:, :]) > REST_TOL)


class ReferenceFollower:
    """Feed ``solver`` (crane_sc.core.solvers, built with step ``dt_ns``) from reference messages.

    ``stamp_tol_ns``: how far a stamp may lie off the t_prev + n dt grid (the generator stamps an exact grid).
    """

    def __init__(self, solver, dt_ns: int, stamp_tol_ns: int = 1000):
        if abs(solver.dt - dt_ns * 1e-9) > 1e-12:
            raise ValueError(f"solver dt {solver.dt} s differs from the stream dt {dt_ns * 1e-9} s")
        self.solver, self.dt_ns, self.dt, self.tol_ns = solver, int(dt_ns), dt_ns * 1e-9, int(stamp_tol_ns)
        self.stream = FeedforwardStream(solver)
        self.state = START
        self.last_ns = None
        self.fault_reason = ""
        self._ahead = None   # the previous message's points 1 and 2: z_d(t_k+1), z_d(t_k+2)
        # how the last sample came about (sc_feedforward's counters)
        self.steps = 0                # solver steps taken for it (2 when a lost message was bridged)
        self.restarted = False        # the solver was reset from point 0 for it
        self.discontinuity = False    # ... because the reference jumped (see JUMP_TOL)

    def on_reference(self, ref: ReferenceSample) -> FeedforwardSample:
        """Handle the reference of period t_k = ref.t_ns (its rows z, z', z'' of points 0..2; the generator's
        higher derivatives are not used, as they are not on the wire): the feedforward sample for [t_k, t_k+1)
        (SI; y = (s, l, phi)); raises ReferenceRejected or SolverError."""
        t_ns, points = ref.t_ns, ref.points[:, :3]
        if self.state == RUNNING:
            n, off = divmod(t_ns - self.last_ns + self.dt_ns // 2, self.dt_ns)
            off -= self.dt_ns // 2
            if abs(off) > self.tol_ns:
                return self._anomaly("stamp_off_grid", f"stamp {t_ns * 1e-9:.6f} s is {off * 1e-6:.3f} ms off "
                                                       f"the dt = {self.dt * 1e3:g} ms grid")
            if n == 0:
                raise ReferenceRejected("stamp_duplicate", f"duplicate reference stamp {t_ns * 1e-9:.6f} s")
            if n < 0:
                return self._anomaly("stamp_backwards", f"reference stamp went back by {-n} steps")
            if n > 2:
                return self._anomaly("stamp_jump", f"reference stamp jumped by {n} steps ({n - 1} lost)")
            if np.max(np.abs(np.asarray(points[0]) - self._ahead[n - 1])) > JUMP_TOL:
                out = self._start(t_ns, points)   # restart from the new reference (at rest after a resync)
                self.discontinuity = True
                return out
            self.last_ns = t_ns
            self._ahead = np.array(points[1:3])
            try:
                if n == 2:
                    self._step(sample_from_points(points, self.dt, 0), t_ns - self.dt_ns)
                out = self._step(sample_from_points(points, self.dt, 1), t_ns)
            except SolverError as exc:
                self._fault(exc)
            self.steps, self.restarted, self.discontinuity = n, False, False
            return out
        if self.state == FAULT and not _at_rest(points):
            raise ReferenceRejected("waiting_for_rest", f"solver fault ({self.fault_reason}); waiting for a "
                                                        "reference at rest to restart")
        return self._start(t_ns, points)

    # ------------------------------------------------------------------------------------------------
    def _anomaly(self, kind: str, reason: str):
        self.state = START
        raise ReferenceRejected(kind, reason + "; restarting from the next message")

    def _fault(self, exc: Exception):
        self.state, self.fault_reason = FAULT, str(exc)
        raise exc

    def _start(self, t_ns: int, points) -> FeedforwardSample:
        try:
            self.stream.start(t_ns * 1e-9, sample_from_points(points, self.dt, 0))
        except ValueError as exc:   # infeasible reference (slack rope), flat_state refuses it
            raise ReferenceRejected("infeasible", f"cannot start from this reference: {exc}") from exc
        try:
            out = self._step(sample_from_points(points, self.dt, 1), t_ns)
        except SolverError as exc:
            self._fault(exc)
        self.state, self.last_ns = RUNNING, t_ns
        self._ahead = np.array(points[1:3])
        self.steps, self.restarted, self.discontinuity = 1, True, False
        return out

    def _step(self, ref, t_ns: int) -> FeedforwardSample:
        f = self.stream.advance(ref, t_ns)
        if not math.isfinite(f.rope_force):
            self.stream.stop()
            raise SolverError(f"{self.solver.name}: non-finite rope force at t = {f.t + self.dt:.4f} s")
        return f
