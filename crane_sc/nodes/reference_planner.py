"""The trajectory generator's logic without ROS: the plan queue on the node clock and goal / request planning.

``ReferencePlanner`` holds the desired load trajectory z_d(t) as contiguous segments on the node clock (integer
ns) and rest at the last goal; ``sample(t_ns)`` gives the (5, 2) reference (z, z', .., z'''', crane_sc.core
.trajectory). It is thread-safe: the control loop samples it while a worker thread plans and installs.

Planning (pure functions, safe in a worker thread):
- ``plan_goal``: from the current desired state: a straight line with the timing law (Eq. 51, 52) when at rest,
  a degree-9 C4 re-plan (ReplanTrajectory) while moving, so z_d stays four times continuously differentiable.
- ``plan_request``: the paper's trajectories 1-3 and semicircles (grammar: crane_sc.interfaces.REQUEST_GRAMMAR).
- transition time: "min_time" = shortest feasible tf (crane_sc.core.feasibility.min_transition_time) times a
  margin, or "mean_speed" = length / speed; either way the plan is checked on the control grid
  (check_trajectory) and refused with the report's reason when a limit (Table 2, F_S > 0) is violated.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..core import feasibility
from ..core.params import TRAVEL_MARGIN
from ..core.trajectory import PAPER_TRAJECTORIES, ReplanTrajectory, TrajectoryError, line, paper_trajectory, semicircle
from ..interfaces import REQUEST_GRAMMAR

__all__ = ["PlanningOptions", "Plan", "PlanRefused", "ReferencePlanner", "plan_goal", "plan_request", "plan_job",
           "goal_range_reason", "is_at_rest", "rest_sample"]

_NS = 1_000_000_000
#: |z'|, .., |z''''| below this (m/s^k) count as rest: trajectories return exact zeros at rest.
REST_TOL = 1e-12


class PlanRefused(ValueError):
    """A goal or request that is malformed, out of range or infeasible; the message is the reason."""


@dataclass(frozen=True)
class PlanningOptions:
    mode: str = "min_time"        #: "min_time" or "mean_speed"
    mean_speed: float = 0.3       #: m/s, mean load speed along the path in "mean_speed" mode
    tf_min: float = 0.5           #: s, shortest transition time of any plan
    tf_max: float = 120.0         #: s, longest transition time searched / allowed
    time_margin: float = 1.1      #: factor >= 1 applied to the minimum feasible time
    check_dt: float = 0.05        #: s, sampling step of the min-time search (final check on the control dt)
    start_tolerance: float = 1e-3  #: m, a paper trajectory starting farther away gets an approach line first

    def __post_init__(self):
        if self.mode not in ("min_time", "mean_speed"):
            raise ValueError(f"planning mode must be 'min_time' or 'mean_speed', got {self.mode!r}")
        if not 0.0 < self.tf_min < self.tf_max:
            raise ValueError(f"need 0 < planning.tf_min < planning.tf_max, got {self.tf_min}, {self.tf_max}")
        if not self.time_margin >= 1.0:
            raise ValueError("planning.time_margin must be >= 1")


@dataclass
class Plan:
    """Trajectories run one after the other (each rest-to-rest or starting at the current state)."""

    segments: list
    description: str
    plan_id: int = 0

    @property
    def tf(self) -> float:
        return sum(s.tf for s in self.segments)


def rest_sample(position) -> np.ndarray:
    out = np.zeros((5, 2))
    out[0] = position
    return out


def is_at_rest(ref) -> bool:
    return not np.any(np.abs(np.asarray(ref)[1:]) > REST_TOL)


@dataclass
class _Segment:
    start_ns: int
    end_ns: int
    traj: object
    plan_id: int
    last_of_plan: bool
    final: np.ndarray = field(default=None)  # load position after the segment, m


class ReferencePlanner:
    """Desired load trajectory on the node clock; rest at ``position`` (x, z) in m until a plan is installed."""

    def __init__(self, position):
        self._lock = threading.Lock()
        self._segments: list = []
        self._rest = np.asarray(position, dtype=float).copy()

    def sample(self, t_ns: int) -> np.ndarray:
        """(5, 2) reference z_d(t) and its derivatives at clock time t (ns)."""
        with self._lock:
            return self._sample(t_ns)

    def samples(self, t_ns: int, dt_ns: int, n: int = 3) -> np.ndarray:
        """(n, 5, 2): z_d at t, t + dt, .., sampled under one lock (consistent even while a plan is installed)."""
        with self._lock:
            return np.stack([self._sample(t_ns + j * dt_ns) for j in range(n)])

    def _sample(self, t_ns: int) -> np.ndarray:
        rest = self._rest
        for seg in self._segments:
            if t_ns < seg.start_ns:
                return rest_sample(rest)
            if t_ns < seg.end_ns:
                return seg.traj.sample((t_ns - seg.start_ns) * 1e-9)
            rest = seg.final
        return rest_sample(rest)

    def hold(self, position) -> None:
        """Drop every plan and rest at ``position`` (x, z) in m from now on (re-synchronise to the crane)."""
        with self._lock:
            self._segments = []
            self._rest = np.asarray(position, dtype=float).copy()

    def busy(self, t_ns: int) -> bool:
        """True if a plan is running or scheduled at or after t."""
        with self._lock:
            return bool(self._segments) and self._segments[-1].end_ns > t_ns

    def plan_ids(self, t_ns: int) -> list:
        """The ids of the plans running or waiting to start at t (in order)."""
        with self._lock:
            ids = [seg.plan_id for seg in self._segments if seg.end_ns > t_ns]
        return list(dict.fromkeys(ids))

    def install(self, plan: Plan, start_ns: int) -> None:
        """Run ``plan`` from ``start_ns`` on; what was planned from then on is replaced (the caller made the plan
        start from ``sample(start_ns)``, so z_d stays C4)."""
        with self._lock:
            kept = []
            for seg in self._segments:
                if seg.start_ns >= start_ns:
                    continue
                if seg.end_ns > start_ns:   # truncated: superseded, never "finished"
                    seg.end_ns, seg.last_of_plan = start_ns, False
                    seg.final = seg.traj.sample((start_ns - seg.start_ns) * 1e-9)[0]
                kept.append(seg)
            t = start_ns
            for i, traj in enumerate(plan.segments):
                end = t + int(round(traj.tf * _NS))
                kept.append(_Segment(t, end, traj, plan.plan_id, i == len(plan.segments) - 1,
                                     np.asarray(traj.sample(traj.tf)[0], dtype=float)))
                t = end
            self._segments = kept

    def advance(self, t_ns: int) -> list:
        """Forget segments that ended at or before t; returns the ids of plans that finished."""
        finished = []
        with self._lock:
            while self._segments and self._segments[0].end_ns <= t_ns:
                seg = self._segments.pop(0)
                self._rest = seg.final
                if seg.last_of_plan:
                    finished.append(seg.plan_id)
        return finished

    def shift(self, delta_ns: int) -> None:
        """Move every scheduled segment by ``delta_ns`` (the clock jumped; keep z_d continuous in plan time)."""
        with self._lock:
            for seg in self._segments:
                seg.start_ns += delta_ns
                seg.end_ns += delta_ns


# ------------------------------------------------------------------------------------------ planning
def goal_range_reason(goal, limits, margin: float = TRAVEL_MARGIN) -> str | None:
    """Why a load goal (x, z) in m cannot be a rest position (at rest s = x, l = z), or None. ``margin``: the
    controller's travel guard stops the trolley and the hoist this far before the ends of limits.s and limits.l,
    so a goal closer to an end cannot be reached."""
    x, z = goal
    if not (math.isfinite(x) and math.isfinite(z)):
        return f"goal ({x}, {z}) is not finite"
    if not limits.s[0] <= x <= limits.s[1]:
        return (f"goal x = {x:.4g} m outside the rail range [{limits.s[0]:g}, {limits.s[1]:g}] m "
                "(at rest the trolley is above the load)")
    if not limits.l[0] <= z <= limits.l[1]:
        return f"goal z = {z:.4g} m outside the rope range [{limits.l[0]:g}, {limits.l[1]:g}] m (z points down)"
    if not limits.s[0] + margin <= x <= limits.s[1] - margin:
        return (f"goal x = {x:.4g} m within {margin:g} m of a rail end [{limits.s[0]:g}, {limits.s[1]:g}] m: the "
                f"travel guard stops the trolley {margin:g} m before it")
    if not limits.l[0] + margin <= z <= limits.l[1] - margin:
        return (f"goal z = {z:.4g} m within {margin:g} m of an end of the rope range [{limits.l[0]:g}, "
                f"{limits.l[1]:g}] m: the travel guard stops the hoist {margin:g} m before it")
    return None


def check_plan(traj, params, limits, dt) -> None:
    """PlanRefused with the feasibility report unless ``traj`` keeps every limit on the control grid ``dt``."""
    try:
        report = feasibility.check_trajectory(traj, params, limits, dt)
    except (feasibility.InfeasibleTrajectoryError, ValueError) as exc:
        raise PlanRefused(str(exc)) from exc
    if not report.ok:
        raise PlanRefused(f"tf = {traj.tf:.2f} s: {report}")


def _timed(make, length, params, limits, opts: PlanningOptions, dt):
    """``make(tf)`` with tf chosen by ``opts`` and checked on the control grid ``dt``."""
    if opts.mode == "min_time":
        try:
            tf, _ = feasibility.min_transition_time(make, params, limits, dt=opts.check_dt, tf_min=opts.tf_min,
                                                    tf_max=opts.tf_max, resolution=opts.check_dt)
        except feasibility.InfeasibleTrajectoryError as exc:
            raise PlanRefused(str(exc)) from exc
        tf = math.ceil(tf * opts.time_margin / dt - 1e-9) * dt
    else:
        tf = max(opts.tf_min, length / opts.mean_speed)
    if tf > opts.tf_max:
        raise PlanRefused(f"needs tf = {tf:.2f} s > planning.tf_max = {opts.tf_max:g} s")
    traj = make(tf)
    check_plan(traj, params, limits, dt)
    return traj


def plan_goal(initial, goal, params, limits, opts: PlanningOptions, dt: float) -> Plan:
    """Plan from the reference state ``initial`` (5, 2) to rest at ``goal`` (x, z) in m."""
    reason = goal_range_reason(goal, limits)
    if reason:
        raise PlanRefused(reason)
    initial = np.asarray(initial, dtype=float)
    start, goal = (float(initial[0, 0]), float(initial[0, 1])), (float(goal[0]), float(goal[1]))
    length = math.hypot(goal[0] - start[0], goal[1] - start[1])
    moving = not is_at_rest(initial)
    if not moving and length < 1e-6:
        raise PlanRefused(f"the load is already at rest at the goal ({goal[0]:.4g}, {goal[1]:.4g}) m")
    if moving:
        make = lambda tf: ReplanTrajectory(initial, goal, tf, name="replan")  # noqa: E731
    else:
        make = lambda tf: line(start, goal, tf, name="line")  # noqa: E731
    traj = _timed(make, length, params, limits, opts, dt)
    kind = "re-plan while moving" if moving else "line"
    return Plan([traj], f"{kind} from ({start[0]:.3f}, {start[1]:.3f}) to ({goal[0]:.3f}, {goal[1]:.3f}) m "
                        f"in {traj.tf:.2f} s")


def _number(token: str, what: str) -> float:
    try:
        x = float(token)
    except ValueError:
        raise PlanRefused(f"{what} must be a number, got {token!r}") from None
    if not (math.isfinite(x) and x > 0.0):
        raise PlanRefused(f"{what} must be positive and finite, got {token!r}")
    return x


def plan_request(text: str, initial, params, limits, opts: PlanningOptions, dt: float) -> Plan:
    """Plan a /crane/trajectory_request (grammar REQUEST_GRAMMAR) from the reference state ``initial``."""
    tokens = str(text).strip().lower().split()
    if not tokens:
        raise PlanRefused("empty request; grammar:\n" + REQUEST_GRAMMAR)
    initial = np.asarray(initial, dtype=float)
    if not is_at_rest(initial):
        raise PlanRefused("trajectory requests need the load at rest; send a /crane/goal to re-plan while moving")
    start = (float(initial[0, 0]), float(initial[0, 1]))
    kind = tokens[0]
    try:
        if kind in PAPER_TRAJECTORIES:
            if len(tokens) > 2:
                raise PlanRefused(f"'{kind} [TF]' takes at most one argument, got {tokens[1:]}")
            traj = paper_trajectory(kind, _number(tokens[1], "TF") if len(tokens) == 2 else None)
            check_plan(traj, params, limits, dt)
            segments = [traj]
            if math.hypot(traj.start[0] - start[0], traj.start[1] - start[1]) > opts.start_tolerance:
                segments = plan_goal(initial, traj.start, params, limits, opts, dt).segments + segments
            desc = f"{kind} ({traj.tf:g} s)" + (" after an approach line" if len(segments) > 1 else "")
            return Plan(segments, desc)
        if kind == "semicircle":
            if len(tokens) not in (3, 4):
                raise PlanRefused(f"'semicircle R TF [DIR]' needs 2 or 3 arguments, got {tokens[1:]}")
            radius, tf = _number(tokens[1], "R"), _number(tokens[2], "TF")
            direction = 1
            if len(tokens) == 4:
                if tokens[3] not in ("1", "+1", "-1"):
                    raise PlanRefused(f"DIR must be +1 or -1, got {tokens[3]!r}")
                direction = -1 if tokens[3] == "-1" else 1
            traj = semicircle(start, radius, tf, direction=direction, name="semicircle")
            reason = goal_range_reason(traj.goal, limits)
            if reason:
                raise PlanRefused(reason)
            check_plan(traj, params, limits, dt)
            return Plan([traj], f"semicircle R = {radius:g} m, tf = {tf:g} s, direction {direction:+d}")
    except TrajectoryError as exc:
        raise PlanRefused(str(exc)) from exc
    raise PlanRefused(f"unknown request {kind!r}; grammar:\n" + REQUEST_GRAMMAR)


def plan_job(kind: str, what, initial, params, limits, opts: PlanningOptions, dt: float) -> tuple:
    """The planning process's job (crane_sc.nodes.planning_worker): plan a goal (``kind`` "goal", ``what`` the
    load goal (x, z) in m) or a request (``kind`` "request", ``what`` its text) from the reference state
    ``initial``. Returns (plan or None, refusal reason or None, CPU-side planning time in s); a planner bug
    refuses the goal with the exception text instead of killing the worker."""
    t0 = time.perf_counter()
    try:
        if kind == "goal":
            plan = plan_goal(initial, what, params, limits, opts, dt)
        elif kind == "request":
            plan = plan_request(what, initial, params, limits, opts, dt)
        else:
            raise ValueError(f"unknown planning job kind {kind!r}")
        return plan, None, time.perf_counter() - t0
    except PlanRefused as exc:
        return None, str(exc), time.perf_counter() - t0
    except Exception as exc:  # noqa: BLE001 - a planner bug must refuse the goal, not kill the worker
        return None, f"planner error: {exc!r}", time.perf_counter() - t0
