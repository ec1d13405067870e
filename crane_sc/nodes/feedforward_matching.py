"""Pairing a state estimate with the feedforward sample of its period, without ROS (feedback_controller).

One command per state estimate (the estimator runs at the driver's rate). The estimate stamped t is paired with
the feedforward sample that covers it, the one with stamp t_ff in (t - dt - tol, t + tol] (it holds u_d for
[t_ff, t_ff + dt), Sect. 4). When the grids are offset (real time: driver and generator clocks are not aligned) the
desired state is advanced to t with the sample's constant desired acceleration dv over the interval (Eq. 49):

    y_d(t) = y_d + v_d tau + dv tau^2 / 2,   v_d(t) = v_d + dv tau,   tau = t - t_ff in [0, dt),

and the interval quantities u_d and dv, which belong to [t_ff, t_ff + dt) while the command is held over
[t, t + dt), are shifted by tau with the backward difference of the previous sample (stamp t_ff - dt):
u_d(t) = u_d + (tau / dt) (u_d - u_d,prev), likewise dv. Without it the feedforward acts tau late, and a
whole period late costs about 12 mm of load error on trajectory 1 instead of 1.5 mm (README, `crane-sc feedforward`).

Arrival order is free: if the estimate arrives first and its sample may still come (sim time: both are stamped
t_k; the one of t_k - dt is on the edge of the window), the estimate waits and the command is computed when the
sample arrives (trigger on whichever of the two arrives last). A newer estimate replaces one still waiting (counted
as ``unanswered``). If the covering sample is missing from the stream (a later one arrived: the generator skipped
a tick), the sample before the gap is advanced, up to ``input_timeout`` before t.

Times are integer ns on the node clock; physical values SI with y = (s, l, phi).
"""
from __future__ import annotations

from collections import deque

from ..core.feedforward import FeedforwardSample
from ..interfaces import Rejected

__all__ = ["FeedforwardBuffer", "InputRejected", "advance", "MATCH", "WAIT", "NONE"]

MATCH, WAIT, NONE = "match", "wait", "none"


class InputRejected(Rejected):
    """An input dropped by the feedback supervisor (its stamp)."""

    KINDS = ("stamp_future", "stamp_duplicate", "stamp_backwards", "stamp_stale")


def advance(ff: FeedforwardSample, t_ns: int, prev=None, dt_ns: int | None = None) -> FeedforwardSample:
    """The sample ``ff`` advanced to t_ns >= ff.t_ns: the same record, stamped t_ns; u and dv shifted with the
    previous sample ``prev`` (stamp ff.t_ns - dt_ns) when given (module docstring)."""
    tau = (t_ns - ff.t_ns) * 1e-9
    if tau == 0.0:
        return ff
    y = tuple(float(a + tau * (b + 0.5 * tau * c)) for a, b, c in zip(ff.y, ff.v, ff.dv))
    v = tuple(float(b + tau * c) for b, c in zip(ff.v, ff.dv))
    u, dv = ff.u, ff.dv
    if prev is not None:
        r = (t_ns - ff.t_ns) / dt_ns
        u = tuple(float(a + r * (a - b)) for a, b in zip(ff.u, prev.u))
        dv = tuple(float(a + r * (a - b)) for a, b in zip(ff.dv, prev.dv))
    return FeedforwardSample(t_ns, u, y, v, dv, ff.rope_force)


class FeedforwardBuffer:
    """The last ``size`` feedforward samples, stamps strictly increasing."""

    def __init__(self, size: int = 16):
        self._buf = deque(maxlen=size)

    def clear(self) -> None:
        self._buf.clear()

    @property
    def newest(self):
        return self._buf[-1] if self._buf else None

    def add(self, ff) -> None:
        if self._buf and ff.t_ns <= self._buf[-1].t_ns:
            kind = "stamp_duplicate" if ff.t_ns == self._buf[-1].t_ns else "stamp_backwards"
            raise InputRejected(kind, f"feedforward stamp {ff.t_ns * 1e-9:.6f} s is not after the previous "
                                      f"{self._buf[-1].t_ns * 1e-9:.6f} s")
        self._buf.append(ff)

    def select(self, t_ns: int, dt_ns: int, tol_ns: int, reach_ns: int = 0):
        """(MATCH, sample) | (WAIT, None) | (NONE, None) for an estimate stamped t_ns (module docstring).

        ``reach_ns``: when the sample covering t is missing from the stream (a later one arrived already: the
        generator skipped a tick), an older sample up to this far before t is used, advanced to t."""
        cover = None
        for ff in reversed(self._buf):
            if ff.t_ns <= t_ns + tol_ns:
                cover = ff
                break
        newest = self.newest
        if cover is not None and cover.t_ns > t_ns - dt_ns + tol_ns:
            return MATCH, cover
        if cover is not None and cover.t_ns > t_ns - dt_ns - tol_ns:
            # one period before: the sample stamped t is due unless a later one arrived already (it was lost)
            return (MATCH, cover) if newest.t_ns > t_ns + tol_ns else (WAIT, None)
        if newest is None or newest.t_ns > t_ns + tol_ns:
            if cover is not None and t_ns - cover.t_ns <= reach_ns:
                return MATCH, cover  # a gap in the feedforward stream: extrapolate the sample before it
            return NONE, None        # no feedforward, or the estimate is older than the buffer
        return WAIT, None            # the feedforward stream lags behind the estimate

    def recent(self, n: int, dt_ns: int, tol_ns: int) -> list:
        """The newest samples, at most ``n``, with consecutive stamps (dt apart within tol_ns), oldest first."""
        out = []
        for ff in reversed(self._buf):
            if out and abs(out[-1].t_ns - ff.t_ns - dt_ns) > tol_ns:
                break
            out.append(ff)
            if len(out) == n:
                break
        return out[::-1]

    def before(self, ff, dt_ns: int, tol_ns: int):
        """The sample one period before ``ff`` (None if it was not received)."""
        for other in reversed(self._buf):
            if other.t_ns < ff.t_ns - dt_ns - tol_ns:
                return None
            if abs(other.t_ns - (ff.t_ns - dt_ns)) <= tol_ns:
                return other
        return None
